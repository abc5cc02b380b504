//! Helpers shared by the CLI test binaries: running `railwatch`, reading its
//! output, and a small model trained once per test binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub fn railwatch() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_railwatch"));
    c.env("RAILWATCH_LOG", "error");
    c
}

/// Runs `railwatch` with `args` (anything path-like or string-like).
pub fn run<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    railwatch().args(args).output().expect("railwatch runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn assert_no_panic(o: &Output) {
    let e = stderr(o);
    assert!(
        !e.contains("panicked") && !e.contains("RUST_BACKTRACE"),
        "railwatch panicked:\n{e}"
    );
}

/// Asserts exit code `code`, no panic, and that stderr mentions every one of `words`.
pub fn assert_fails(o: &Output, code: i32, words: &[&str]) {
    assert_no_panic(o);
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "exit code; stderr:\n{e}");
    for w in words {
        assert!(e.contains(w), "stderr lacks {w:?}:\n{e}");
    }
}

pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Whether the `ffmpeg` program is on PATH (tests that make odd videos need it).
pub fn have_ffmpeg() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// Runs the `ffmpeg` program quietly with `args`; panics when it fails.
pub fn ffmpeg(args: &[&str]) {
    let o = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y"])
        .args(args)
        .output()
        .expect("ffmpeg runs");
    assert!(
        o.status.success(),
        "ffmpeg {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A folder that lives as long as the test binary (under the target's tmp dir).
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small model with both detectors, trained once per test binary with
/// `railwatch synth` + `railwatch train` on four 320x240 easy scenes (a few
/// seconds in a debug build). Returns the model file.
pub fn trained_model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        let dir = scratch("model");
        let data = dir.join("synth");
        let o = run([
            "synth",
            "--out",
            data.to_str().unwrap(),
            "--train",
            "4",
            "--test",
            "0",
            "--width",
            "320",
            "--height",
            "240",
            "--style",
            "easy",
            "--quiet",
        ]);
        assert!(o.status.success(), "synth: {}", stderr(&o));
        let model = dir.join("model.json");
        let o = run([
            "train",
            "--data",
            data.join("train.json").to_str().unwrap(),
            "--folds",
            "2",
            "--out",
            model.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "train: {}", stderr(&o));
        model
    })
}

/// The COCO file of the scenes [`trained_model`] was trained on.
pub fn trained_model_data() -> PathBuf {
    trained_model()
        .parent()
        .unwrap()
        .join("synth")
        .join("train.json")
}

/// A textured 8-bit RGB image (so that the pipeline has gradients to work on).
pub fn textured(w: u32, h: u32, seed: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let v = (x.wrapping_mul(31) ^ y.wrapping_mul(17) ^ seed.wrapping_mul(97)) as u8;
        image::Rgb([v, v / 2 + 60, 255 - v])
    })
}

/// True when `dir` (recursively) holds a temporary file left by an atomic write.
pub fn temporary_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(".tmp") || n.starts_with(".railwatch-"))
            {
                out.push(p);
            }
        }
    }
    out
}
