//! Keyframe extraction on small numbered videos: exact frame numbers, times, and behaviour
//! on truncated, non-video and audio-only files.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use railwatch_core::NoProgress;
use railwatch_video::{
    for_each_keyframe, probe, write_keyframes, KeyframeConfig, KeyframeIndex, VideoError,
};

const FPS: f64 = 10.0;
const N: u64 = 100; // 10 s

fn numbered_video(dir: &Path) -> PathBuf {
    let p = dir.join("numbered.mp4");
    make_video(&p, N, FPS);
    p
}

/// Runs the extraction and checks every returned image shows the frame number it is labelled with.
fn kept(path: &Path, cfg: &KeyframeConfig) -> (Vec<(u64, f64)>, railwatch_video::KeyframeSummary) {
    let mut out = vec![];
    let summary = for_each_keyframe(path, cfg, |kf| {
        assert_eq!((kf.image.width(), kf.image.height()), (W, H));
        assert_eq!(
            read_index(&kf.image),
            kf.index,
            "image content of frame {}",
            kf.index
        );
        out.push((kf.index, kf.time_s));
        Ok::<(), std::io::Error>(())
    })
    .unwrap();
    (out, summary)
}

fn cfg(
    every: u64,
    every_seconds: Option<f64>,
    skip_start_s: f64,
    skip_end_s: f64,
) -> KeyframeConfig {
    KeyframeConfig {
        every,
        every_seconds,
        skip_start_s,
        skip_end_s,
    }
}

#[test]
fn probe_reports_size_rate_length_codec() {
    let dir = tempfile::tempdir().unwrap();
    let info = probe(&numbered_video(dir.path())).unwrap();
    assert_eq!((info.width, info.height), (W, H));
    assert!((info.fps - FPS).abs() < 1e-9, "{info:?}");
    assert_eq!(info.frames, Some(N));
    let d = info.duration_s.unwrap();
    assert!((d - 10.0).abs() < 0.15, "{info:?}");
    assert_eq!(info.codec, "h264");
}

#[test]
fn every_nth_frame_with_skips_returns_exactly_those_frames() {
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let (got, summary) = kept(&v, &cfg(10, None, 2.0, 2.0));
    let frames: Vec<u64> = got.iter().map(|g| g.0).collect();
    assert_eq!(frames, vec![20, 30, 40, 50, 60, 70, 80]);
    for (i, t) in &got {
        assert!((t - *i as f64 / FPS).abs() < 1e-6, "frame {i} at {t}");
    }
    assert_eq!(summary.keyframes, 7);
    assert_eq!(summary.stopped_early, None);
    assert!(summary.warnings.is_empty(), "{:?}", summary.warnings);
    // Decoding stops once past the end window instead of reading the rest.
    assert!(summary.frames_decoded <= 82, "{summary:?}");

    let (all, s) = kept(&v, &cfg(1, None, 0.0, 0.0));
    assert_eq!(all.len() as u64, N);
    assert_eq!(s.frames_decoded, N);
    assert!(all.iter().enumerate().all(|(k, g)| g.0 == k as u64));
}

#[test]
fn every_seconds_picks_one_frame_per_step() {
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let (got, _) = kept(&v, &cfg(1, Some(1.5), 0.0, 0.0));
    let frames: Vec<u64> = got.iter().map(|g| g.0).collect();
    assert_eq!(frames, vec![0, 15, 30, 45, 60, 75, 90]);
    let (got, _) = kept(&v, &cfg(1, Some(2.5), 1.0, 3.0));
    let frames: Vec<u64> = got.iter().map(|g| g.0).collect();
    assert_eq!(frames, vec![10, 35, 60]);
}

#[test]
fn paper_defaults_on_a_clip_shorter_than_the_skips_warn() {
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let (got, s) = kept(&v, &KeyframeConfig::default());
    assert!(got.is_empty());
    assert!(
        s.warnings.iter().any(|w| w.contains("no keyframes")),
        "{:?}",
        s.warnings
    );
}

#[test]
fn truncated_file_gives_the_frames_before_the_cut_and_says_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let bytes = std::fs::read(&v).unwrap();
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (got, s) = kept(&cut, &cfg(5, None, 0.0, 0.0));
    let why = s.stopped_early.clone().expect("a stop reason");
    eprintln!("stop reason: {why}; warnings: {:?}", s.warnings);
    assert!(
        why.contains("cut.mp4") && why.contains("stopped after frame"),
        "{why}"
    );
    assert!(s.frames_decoded > 10 && s.frames_decoded < N, "{s:?}");
    // Every kept frame is a multiple of 5 and shows its own number (checked in `kept`).
    assert!(!got.is_empty());
    assert!(got.iter().all(|g| g.0 % 5 == 0));
    assert_eq!(got.last().unwrap().0 / 5, (s.frames_decoded - 1) / 5);
}

#[test]
fn non_video_and_missing_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let txt = dir.path().join("notes.txt");
    std::fs::write(&txt, "this is not a video, just some words\n".repeat(50)).unwrap();
    let err = probe(&txt).unwrap_err();
    assert!(matches!(err, VideoError::NotAVideo { .. }), "{err:?}");
    assert!(err.to_string().contains("notes.txt"), "{err}");

    let noise = dir.path().join("noise.mp4");
    let bytes: Vec<u8> = (0..20_000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    std::fs::write(&noise, bytes).unwrap();
    let err = probe(&noise).unwrap_err();
    assert!(matches!(err, VideoError::Open { .. }), "{err:?}");
    assert!(err.to_string().contains("noise.mp4"), "{err}");

    let jpg = dir.path().join("photo.jpg");
    image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8, y as u8, 9]))
        .save(&jpg)
        .unwrap();
    let err = probe(&jpg).unwrap_err();
    assert!(matches!(err, VideoError::NotAVideo { .. }), "{err:?}");

    let missing = dir.path().join("nowhere.mp4");
    let err = for_each_keyframe(&missing, &KeyframeConfig::default(), |_| {
        Ok::<(), String>(())
    })
    .unwrap_err();
    assert!(err.to_string().contains("nowhere.mp4"), "{err}");
}

#[test]
fn audio_only_file_says_no_video_stream() {
    if !have_ffmpeg_program() {
        eprintln!("SKIP: the ffmpeg program is needed to make an audio file");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("sound.m4a");
    let ok = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "sine=frequency=440:duration=1",
        ])
        .arg(&a)
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let err = probe(&a).unwrap_err();
    assert!(matches!(err, VideoError::NoVideoStream { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("no video stream") && msg.contains("sound.m4a") && msg.contains("audio"),
        "{msg}"
    );
}

#[test]
fn hevc_in_mov_is_read_with_exact_frame_numbers() {
    if !have_ffmpeg_program() {
        eprintln!("SKIP: the ffmpeg program is needed to make an H.265 file");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let hevc = dir.path().join("numbered_hevc.mov");
    let ok = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&v)
        .args([
            "-c:v",
            "libx265",
            "-x265-params",
            "log-level=error",
            "-crf",
            "20",
            "-tag:v",
            "hvc1",
        ])
        .arg(&hevc)
        .status()
        .unwrap()
        .success();
    assert!(ok);
    assert_eq!(probe(&hevc).unwrap().codec, "hevc");
    let (got, s) = kept(&hevc, &cfg(25, None, 0.0, 0.0));
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![0, 25, 50, 75]
    );
    assert_eq!(s.stopped_early, None);
}

#[test]
fn callback_errors_stop_and_name_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let err = for_each_keyframe(&v, &cfg(10, None, 0.0, 0.0), |kf| {
        if kf.index == 30 {
            Err("disk full".to_string())
        } else {
            Ok(())
        }
    })
    .unwrap_err();
    assert!(
        matches!(err, VideoError::Callback { frame: 30, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("disk full"));
}

#[test]
fn write_keyframes_saves_named_jpegs_and_an_index() {
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let out = dir.path().join("frames");
    let idx = write_keyframes(&v, &out, &cfg(40, None, 0.0, 0.0), &NoProgress).unwrap();
    let names: Vec<&str> = idx.frames.iter().map(|f| f.file.as_str()).collect();
    assert_eq!(
        names,
        vec![
            "frame_000000_t000.00s.jpg",
            "frame_000040_t004.00s.jpg",
            "frame_000080_t008.00s.jpg"
        ]
    );
    for f in &idx.frames {
        let img = image::open(out.join(&f.file)).unwrap().to_rgb8();
        assert_eq!(read_index(&img), f.frame);
    }
    let json: KeyframeIndex =
        serde_json::from_slice(&std::fs::read(out.join("keyframes.json")).unwrap()).unwrap();
    assert_eq!(json, idx);
    assert_eq!(json.fps, FPS);
    // Only the frames and the index: no temporary files left behind.
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 4);
}

#[test]
fn bt709_tagged_video_is_converted_with_the_bt709_matrix() {
    if !have_ffmpeg_program() {
        eprintln!("SKIP: the ffmpeg program is needed to make a BT.709 file");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let v = numbered_video(dir.path());
    let hd = dir.path().join("bt709.mp4");
    let ok = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&v)
        .args(["-vf", "scale=out_color_matrix=bt709:out_range=tv"])
        .args([
            "-colorspace",
            "bt709",
            "-color_primaries",
            "bt709",
            "-color_trc",
            "bt709",
        ])
        .args(["-c:v", "libx264", "-crf", "12"])
        .arg(&hd)
        .status()
        .unwrap()
        .success();
    assert!(ok);
    // FFmpeg's own decoder to RGB honours the BT.709 tag: our frames must match it.
    let reference = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&hd)
        .args([
            "-vf",
            "select=eq(n\\,50)",
            "-frames:v",
            "1",
            "-pix_fmt",
            "rgb24",
            "-f",
            "rawvideo",
            "-",
        ])
        .output()
        .unwrap();
    assert!(reference.status.success());
    let reference = image::RgbImage::from_raw(W, H, reference.stdout).expect("one RGB frame");
    let mut ours = None;
    for_each_keyframe(&hd, &cfg(50, None, 0.0, 0.0), |kf| {
        if kf.index == 50 {
            ours = Some(kf.image);
        }
        Ok::<(), String>(())
    })
    .unwrap();
    let ours = ours.expect("frame 50");
    let diff: f64 = ours
        .as_raw()
        .iter()
        .zip(reference.as_raw())
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .sum::<f64>()
        / ours.as_raw().len() as f64;
    eprintln!("mean |ours - ffmpeg| = {diff:.3}");
    // Decoding this BT.709 clip with the BT.601 matrix differs from the reference by 1.56.
    assert!(
        diff < 1.0,
        "BT.709 frame differs from FFmpeg's conversion by {diff:.3} on average"
    );
}
