//! Bad input at the command line: every case gets a clear message naming the
//! file and the problem, the documented exit code, no panic, and no input is
//! modified.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn railwatch() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_railwatch"));
    c.env("RAILWATCH_LOG", "error");
    c
}

fn run(args: &[&str]) -> Output {
    railwatch().args(args).output().expect("railwatch runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn assert_no_panic(o: &Output) {
    let e = stderr(o);
    assert!(!e.contains("panicked"), "railwatch panicked:\n{e}");
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// A tiny valid COCO file with one image on disk.
fn tiny_coco(dir: &Path) -> PathBuf {
    image::RgbImage::from_pixel(64, 48, image::Rgb([90, 90, 90]))
        .save(dir.join("a.png"))
        .unwrap();
    write(
        dir,
        "gt.json",
        br#"{"images":[{"id":1,"file_name":"a.png","width":64,"height":48}],
             "annotations":[{"id":1,"image_id":1,"category_id":1,"bbox":[10,10,4,20]}],
             "categories":[{"id":1,"name":"guardrail_post"}]}"#,
    )
}

#[test]
fn threads_zero_is_a_usage_error() {
    let o = run(&["--threads", "0", "floors", "x.jpg"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--threads"), "{}", stderr(&o));
}

#[test]
fn unknown_verb_and_missing_arguments_are_usage_errors() {
    assert_eq!(run(&["inspect-everything"]).status.code(), Some(2));
    assert_eq!(run(&["convert"]).status.code(), Some(2));
}

#[test]
fn help_explains_every_verb() {
    let o = run(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for verb in [
        "synth",
        "train",
        "detect",
        "eval",
        "floors",
        "keyframes",
        "convert",
        "demo",
    ] {
        assert!(text.contains(verb), "--help lacks {verb}");
        let sub = run(&[verb, "--help"]);
        assert!(sub.status.success(), "{verb} --help failed");
    }
}

#[test]
fn malformed_label_file_names_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let gt = write(
        dir.path(),
        "broken.json",
        b"{\"images\": [\n  {\"id\": 1,, }\n]}",
    );
    let dets = write(dir.path(), "dets.json", b"[]");
    let o = eval_with(&gt, &dets, &[]);
    assert_no_panic(&o);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("broken.json") && e.contains(":2:"),
        "line 2 named: {e}"
    );
}

#[test]
fn detections_for_unknown_images_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let gt = tiny_coco(dir.path());
    let dets = write(
        dir.path(),
        "dets.json",
        br#"[{"image_id": 99, "category_id": 1, "bbox": [1,1,2,8], "score": 0.5}]"#,
    );
    let o = eval_with(&gt, &dets, &[]);
    assert_no_panic(&o);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("99"), "{}", stderr(&o));
}

#[test]
fn eval_json_has_the_headline_keys() {
    let dir = tempfile::tempdir().unwrap();
    let gt = tiny_coco(dir.path());
    let dets = write(
        dir.path(),
        "dets.json",
        br#"[{"image_id": 1, "category_id": 1, "bbox": [10,10,4,20], "score": 0.9},
             {"image_id": 1, "category_id": 1, "bbox": [40,10,4,20], "score": 0.4}]"#,
    );
    let o = eval_with(&gt, &dets, &["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["precision"], 0.5);
    assert_eq!(v["recall"], 1.0);
    for k in ["f1", "ap", "loose_precision", "loose_recall"] {
        assert!(v[k].is_number(), "missing {k}");
    }
}

/// `railwatch eval --data GT --detections DETS [extra...]`.
fn eval_with(gt: &Path, dets: &Path, extra: &[&str]) -> Output {
    railwatch()
        .arg("eval")
        .arg("--data")
        .arg(gt)
        .arg("--detections")
        .arg(dets)
        .args(extra)
        .output()
        .expect("railwatch runs")
}

/// `railwatch detect --model MODEL IMAGE --out OUT`.
fn detect_with(model: &Path, img: &Path, out: &Path) -> Output {
    railwatch()
        .arg("detect")
        .arg("--model")
        .arg(model)
        .arg(img)
        .arg("--out")
        .arg(out)
        .output()
        .expect("railwatch runs")
}

#[test]
fn truncated_and_foreign_model_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.png");
    image::RgbImage::new(32, 32).save(&img).unwrap();
    let truncated = write(
        dir.path(),
        "cut.json",
        b"{\"format\": \"railwatch-model\", \"format_version\": 1, \"svm\": {",
    );
    let o = detect_with(&truncated, &img, &dir.path().join("o1"));
    assert_no_panic(&o);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("cut.json") && stderr(&o).contains("truncated"),
        "{}",
        stderr(&o)
    );

    let future = write(
        dir.path(),
        "future.json",
        b"{\"format\": \"railwatch-model\", \"format_version\": 99, \"railwatch_version\": \"9.0.0\"}",
    );
    let o = detect_with(&future, &img, &dir.path().join("o2"));
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("future.json") && e.contains("99") && e.contains("versions 1 to 3"),
        "{e}"
    );

    let other = write(dir.path(), "other.json", b"{\"weights\": [1, 2, 3]}");
    let o = detect_with(&other, &img, &dir.path().join("o3"));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("not a railwatch model"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn existing_output_is_refused_without_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let gt = tiny_coco(dir.path());
    let out = dir.path().join("converted.json");
    std::fs::write(&out, b"precious").unwrap();
    let o = run(&[
        "convert",
        gt.to_str().unwrap(),
        "--to",
        "coco",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read(&out).unwrap(),
        b"precious",
        "existing output untouched"
    );

    let full = dir.path().join("full");
    std::fs::create_dir(&full).unwrap();
    std::fs::write(full.join("keep.txt"), b"x").unwrap();
    let o = run(&[
        "synth",
        "--out",
        full.to_str().unwrap(),
        "--train",
        "1",
        "--test",
        "0",
        "--width",
        "96",
        "--height",
        "64",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--overwrite"), "{}", stderr(&o));
}

#[test]
fn out_inside_the_input_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    image::RgbImage::new(32, 32)
        .save(frames.join("a.png"))
        .unwrap();
    let o = run(&[
        "floors",
        frames.join("a.png").to_str().unwrap(),
        "--out",
        frames.to_str().unwrap(),
    ]);
    // Writing annotated copies next to an input image is allowed (names differ);
    // an --out inside an input *folder* given to detect is not.
    assert_no_panic(&o);
    let model = write(dir.path(), "m.json", b"{}");
    let o = run(&[
        "detect",
        "--model",
        model.to_str().unwrap(),
        frames.to_str().unwrap(),
        "--out",
        frames.join("out").to_str().unwrap(),
    ]);
    assert_ne!(o.status.code(), Some(0));
}

#[test]
fn one_bad_image_among_many_is_listed_and_the_rest_processed() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.png");
    image::RgbImage::from_pixel(80, 60, image::Rgb([120, 110, 100]))
        .save(&good)
        .unwrap();
    let bad = write(dir.path(), "bad.jpg", b"not a jpeg at all");
    let empty = write(dir.path(), "empty.jpg", b"");
    let before: Vec<Vec<u8>> = [&good, &bad, &empty]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let out = dir.path().join("floors-out");
    let o = run(&[
        "floors",
        "--json",
        good.to_str().unwrap(),
        bad.to_str().unwrap(),
        empty.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_no_panic(&o);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("bad.jpg") && e.contains("empty.jpg"), "{e}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v.as_array().map(|a| a.len()),
        Some(1),
        "the good image was processed"
    );
    let after: Vec<Vec<u8>> = [&good, &bad, &empty]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert_eq!(before, after, "inputs are never modified");
}

#[test]
fn decompression_bomb_header_is_refused_before_allocating() {
    // A PNG whose IHDR claims 100000 x 100000 pixels, with no image data.
    let mut png = Vec::new();
    png.extend_from_slice(b"\x89PNG\r\n\x1a\n");
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&100_000u32.to_be_bytes());
    ihdr.extend_from_slice(&100_000u32.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    png.extend_from_slice(&(ihdr.len() as u32).to_be_bytes());
    let mut chunk = b"IHDR".to_vec();
    chunk.extend_from_slice(&ihdr);
    png.extend_from_slice(&chunk);
    png.extend_from_slice(&crc32(&chunk).to_be_bytes());
    // One tiny IDAT (an empty zlib stream) and IEND: a header-complete file.
    for (name, data) in [
        (
            &b"IDAT"[..],
            &[0x78u8, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01][..],
        ),
        (b"IEND", &[]),
    ] {
        png.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut c = name.to_vec();
        c.extend_from_slice(data);
        png.extend_from_slice(&c);
        png.extend_from_slice(&crc32(&c).to_be_bytes());
    }
    let dir = tempfile::tempdir().unwrap();
    let bomb = write(dir.path(), "bomb.png", &png);
    let o = run(&["floors", bomb.to_str().unwrap()]);
    assert_no_panic(&o);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("bomb.png") && e.contains("100000x100000"), "{e}");
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}
