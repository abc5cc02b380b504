//! Broken flight videos through `railwatch keyframes` and `railwatch detect`:
//! a clear error naming the file (or a partial result with the reason), a
//! non-zero exit, no panic. The odd files are made with the `ffmpeg` program;
//! each test is skipped, with a message, when it is absent.

mod common;

use std::path::{Path, PathBuf};

use common::*;

/// Sampling options that keep frames of a short clip (no take-off/landing skips).
const SAMPLE: [&str; 6] = ["--every", "5", "--skip-start", "0", "--skip-end", "0"];

/// A 4 s, 10 fps, 160x120 test-pattern clip; `faststart` puts the index first.
fn clip(dir: &Path, name: &str, codec: &str, faststart: bool) -> PathBuf {
    let p = dir.join(name);
    let mut args = vec![
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=160x120:rate=10:duration=4",
        "-c:v",
        codec,
        "-pix_fmt",
        "yuv420p",
    ];
    if faststart {
        args.extend(["-movflags", "+faststart"]);
    }
    args.push(p.to_str().unwrap());
    ffmpeg(&args);
    p
}

fn keyframes(video: &Path, out: &Path) -> std::process::Output {
    let mut args = vec![
        "keyframes".to_string(),
        video.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(SAMPLE.iter().map(|s| s.to_string()));
    run(args)
}

fn cut(src: &Path, dst: &Path, keep: f64) -> PathBuf {
    let bytes = std::fs::read(src).unwrap();
    let n = (bytes.len() as f64 * keep) as usize;
    std::fs::write(dst, &bytes[..n]).unwrap();
    dst.to_path_buf()
}

macro_rules! need_ffmpeg {
    () => {
        if !have_ffmpeg() {
            eprintln!("SKIP: the ffmpeg program is needed to make the test videos");
            return;
        }
    };
}

#[test]
fn truncated_mp4_with_index_at_the_end_cannot_be_opened() {
    need_ffmpeg!();
    let dir = tempfile::tempdir().unwrap();
    let full = clip(dir.path(), "full.mp4", "mpeg4", false);
    let cut = cut(&full, &dir.path().join("half-copied.mp4"), 0.5);
    let o = keyframes(&cut, &dir.path().join("k"));
    assert_fails(&o, 1, &["half-copied.mp4", "cannot open"]);
    // The cause is said once, not repeated by each error layer.
    let e = stderr(&o);
    assert!(e.matches("Invalid data found").count() <= 1, "{e}");
}

#[test]
fn truncated_mp4_with_index_first_gives_the_frames_before_the_cut() {
    need_ffmpeg!();
    let dir = tempfile::tempdir().unwrap();
    let full = clip(dir.path(), "full.mp4", "mpeg4", true);
    let cut = cut(&full, &dir.path().join("cut.mp4"), 0.5);
    let out = dir.path().join("k");
    let o = keyframes(&cut, &out);
    assert_fails(&o, 1, &["cut.mp4", "read only partly"]);
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("keyframes.json")).unwrap()).unwrap();
    let frames = index["frames"].as_array().unwrap();
    assert!(
        !frames.is_empty() && frames.len() < 8,
        "some but not all of the 8 keyframes: {}",
        frames.len()
    );
    for f in frames {
        let p = out.join(f["file"].as_str().unwrap());
        railwatch::core::image_io::load_rgb(&p, &Default::default())
            .unwrap_or_else(|e| panic!("keyframe complete: {e}"));
    }
}

#[test]
fn audio_only_file_has_no_video_stream() {
    need_ffmpeg!();
    let dir = tempfile::tempdir().unwrap();
    let audio = dir.path().join("sound.mp4");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "sine=frequency=440:duration=1",
        "-c:a",
        "aac",
        audio.to_str().unwrap(),
    ]);
    let o = keyframes(&audio, &dir.path().join("k"));
    assert_fails(&o, 1, &["sound.mp4", "no video stream"]);
}

#[test]
fn unknown_codec_and_garbage_are_named() {
    need_ffmpeg!();
    let dir = tempfile::tempdir().unwrap();
    let garbage = write(
        dir.path(),
        "garbage.mp4",
        &(0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect::<Vec<_>>(),
    );
    let o = keyframes(&garbage, &dir.path().join("k1"));
    assert_fails(&o, 1, &["garbage.mp4"]);

    // An H.264 MP4 whose sample entry is renamed to an unknown four-character code:
    // the container opens, but no decoder exists for the stream.
    let probe = std::process::Command::new("ffmpeg")
        .args(["-hide_banner", "-encoders"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("libx264"))
        .unwrap_or(false);
    if !probe {
        eprintln!("SKIP (unknown codec part): this ffmpeg has no libx264 encoder");
        return;
    }
    let avc = clip(dir.path(), "avc.mp4", "libx264", true);
    let mut bytes = std::fs::read(&avc).unwrap();
    let mut renamed = 0;
    for i in 0..bytes.len().saturating_sub(4) {
        if &bytes[i..i + 4] == b"avc1" {
            bytes[i..i + 4].copy_from_slice(b"zzzz");
            renamed += 1;
        }
    }
    assert!(renamed > 0, "found the sample entry");
    let odd = write(dir.path(), "odd-codec.mp4", &bytes);
    let o = keyframes(&odd, &dir.path().join("k2"));
    assert_fails(&o, 1, &["odd-codec.mp4", "not supported"]);
}

#[test]
fn detect_lists_every_bad_video_and_still_inspects_the_good_image() {
    need_ffmpeg!();
    let dir = tempfile::tempdir().unwrap();
    let full = clip(dir.path(), "full.mp4", "mpeg4", false);
    let cut = cut(&full, &dir.path().join("half-copied.mp4"), 0.5);
    let audio = dir.path().join("sound.m4a");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "sine=duration=1",
        audio.to_str().unwrap(),
    ]);
    let garbage = write(
        dir.path(),
        "garbage.mp4",
        b"\x00\x00\x00\x18ftypmp42 and then nothing",
    );
    let good = dir.path().join("good.png");
    textured(160, 120, 1).save(&good).unwrap();
    let out = dir.path().join("out");
    let mut args: Vec<String> = vec![
        "detect".into(),
        "--model".into(),
        trained_model().display().to_string(),
        "--detector".into(),
        "svm".into(),
        "--no-report".into(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(SAMPLE.iter().map(|s| s.to_string()));
    for p in [&cut, &audio, &garbage, &good] {
        args.push(p.display().to_string());
    }
    let o = run(args);
    assert_fails(
        &o,
        1,
        &[
            "half-copied.mp4",
            "sound.m4a",
            "garbage.mp4",
            "3 input(s) failed",
        ],
    );
    let insp: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("inspection.json")).unwrap()).unwrap();
    assert_eq!(insp["summary"]["images"], 1, "the good image was inspected");
    assert_eq!(insp["failures"].as_array().map(|a| a.len()), Some(3));
}
