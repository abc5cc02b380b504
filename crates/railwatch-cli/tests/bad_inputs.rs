//! Broken images, labels, models and options at the command line: each bad
//! input is named with its problem, the documented exit code is returned
//! (1 an input failed, 2 usage error), nothing panics, and good inputs given
//! alongside are still processed.

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;

use common::*;
use image::{ImageBuffer, Luma, Rgb, RgbImage, Rgba};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn jpeg_bytes(img: &RgbImage) -> Vec<u8> {
    let mut buf = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 95)
        .encode_image(img)
        .unwrap();
    buf
}

/// `jpeg` with an APP1 EXIF segment holding `Orientation = 6` (rotate 90 degrees
/// clockwise to display), little-endian TIFF, right after SOI.
fn exif_rotated(jpeg: &[u8]) -> Vec<u8> {
    let mut tiff = b"II*\0".to_vec();
    tiff.extend_from_slice(&8u32.to_le_bytes());
    tiff.extend_from_slice(&1u16.to_le_bytes());
    tiff.extend_from_slice(&0x0112u16.to_le_bytes());
    tiff.extend_from_slice(&3u16.to_le_bytes());
    tiff.extend_from_slice(&1u32.to_le_bytes());
    tiff.extend_from_slice(&[6, 0, 0, 0]);
    tiff.extend_from_slice(&0u32.to_le_bytes());
    let mut payload = b"Exif\0\0".to_vec();
    payload.extend_from_slice(&tiff);
    let mut out = vec![0xFF, 0xD8, 0xFF, 0xE1];
    out.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&jpeg[2..]);
    out
}

/// Writes the field-tool zoo of images into `dir`: (good ones, bad ones).
fn image_zoo(dir: &Path) -> (Vec<PathBuf>, Vec<PathBuf>) {
    let mut good = Vec::new();
    let one = dir.join("one-pixel.png");
    RgbImage::from_pixel(1, 1, Rgb([9, 9, 9]))
        .save(&one)
        .unwrap();
    good.push(one);
    let deep = dir.join("sixteen-bit.png");
    ImageBuffer::<Rgb<u16>, Vec<u16>>::from_fn(96, 64, |x, y| {
        Rgb([(x * 600) as u16, (y * 900) as u16, 30_000])
    })
    .save(&deep)
    .unwrap();
    good.push(deep);
    let grey = dir.join("grey.jpg");
    ImageBuffer::<Luma<u8>, Vec<u8>>::from_fn(96, 64, |x, y| Luma([((x ^ y) * 3) as u8]))
        .save(&grey)
        .unwrap();
    good.push(grey);
    let rgba = dir.join("alpha.png");
    image::RgbaImage::from_fn(96, 64, |x, y| Rgba([x as u8 * 2, y as u8 * 3, 90, 128]))
        .save(&rgba)
        .unwrap();
    good.push(rgba);
    // Stored 120x80, displayed 80x120.
    good.push(write(
        dir,
        "rotated.jpg",
        &exif_rotated(&jpeg_bytes(&textured(120, 80, 3))),
    ));

    let full = jpeg_bytes(&textured(120, 80, 4));
    let bad = vec![
        write(dir, "zero-bytes.jpg", b""),
        write(dir, "half-copied.jpg", &full[..full.len() / 2]),
        write(
            dir,
            "readme.jpg",
            b"This card holds the flight of 12 May.\n",
        ),
    ];
    (good, bad)
}

#[test]
fn image_zoo_through_floors_bad_ones_named_good_ones_converted() {
    let dir = tempfile::tempdir().unwrap();
    let (good, bad) = image_zoo(dir.path());
    let mut args = vec!["floors".to_string(), "--json".into()];
    args.extend(good.iter().chain(&bad).map(|p| p.display().to_string()));
    let o = run(&args);
    assert_fails(
        &o,
        1,
        &[
            "zero-bytes.jpg",
            "empty",
            "half-copied.jpg",
            "truncated",
            "readme.jpg",
            "3 input(s) failed",
        ],
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), good.len(), "every good image analysed");
    let size = |name: &str| {
        let r = rows
            .iter()
            .find(|r| r["file"].as_str().unwrap().ends_with(name))
            .unwrap_or_else(|| panic!("{name} analysed"));
        (r["width"].as_u64().unwrap(), r["height"].as_u64().unwrap())
    };
    assert_eq!(size("rotated.jpg"), (80, 120), "EXIF orientation honoured");
    assert_eq!(size("one-pixel.png"), (1, 1));
    assert_eq!(size("sixteen-bit.png"), (96, 64));
}

#[test]
fn image_zoo_through_detect_with_a_model() {
    let dir = tempfile::tempdir().unwrap();
    let (good, bad) = image_zoo(dir.path());
    let out = dir.path().join("out");
    let mut args = vec![
        "detect".to_string(),
        "--model".into(),
        trained_model().display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(good.iter().chain(&bad).map(|p| p.display().to_string()));
    let o = run(&args);
    assert_fails(&o, 1, &["zero-bytes.jpg", "half-copied.jpg", "readme.jpg"]);
    let insp: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("inspection.json")).unwrap()).unwrap();
    assert_eq!(insp["summary"]["images"], good.len() as u64);
    assert_eq!(insp["summary"]["failed_inputs"], bad.len() as u64);
    let rotated = insp["images"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["file"].as_str().unwrap().ends_with("rotated.jpg"))
        .unwrap();
    assert_eq!(rotated["width"], 80, "EXIF orientation honoured");
    assert_eq!(rotated["height"], 120);
    assert!(
        out.join("report.html").is_file(),
        "the report is written too"
    );
}

#[test]
fn min_post_px_out_of_the_models_range_is_a_usage_error_naming_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.png");
    textured(64, 48, 1).save(&img).unwrap();
    let model = trained_model().display().to_string();
    for px in ["100000", "0", "-5"] {
        let out = dir.path().join(format!("out{px}"));
        let o = run([
            "detect",
            "--model",
            &model,
            "--min-post-px",
            px,
            "--out",
            s(&out),
            s(&img),
        ]);
        assert_fails(
            &o,
            2,
            &[if px == "100000" {
                "searches posts "
            } else {
                "positive"
            }],
        );
        assert!(!out.exists(), "--min-post-px {px}: nothing written");
    }
    // Within the range: the image is inspected.
    let out = dir.path().join("ok");
    let o = run([
        "detect",
        "--model",
        &model,
        "--min-post-px",
        "1",
        "--no-report",
        "--out",
        s(&out),
        s(&img),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.join("inspection.json").is_file());
}

/// A ground truth with one 64x48 image, written with `bbox` replaced by `bbox_json`.
fn gt_with_box(dir: &Path, name: &str, bbox_json: &str) -> PathBuf {
    write(
        dir,
        name,
        format!(
            r#"{{"images":[{{"id":1,"file_name":"a.png","width":64,"height":48}}],
"annotations":[{{"id":1,"image_id":1,"category_id":1,"bbox":{bbox_json}}}],
"categories":[{{"id":1,"name":"guardrail_post"}}]}}"#
        )
        .as_bytes(),
    )
}

fn eval(gt: &Path, dets: &Path) -> std::process::Output {
    run(["eval", "--data", s(gt), "--detections", s(dets), "--json"])
}

#[test]
fn bad_ground_truth_values_and_records_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let dets = write(
        d,
        "dets.json",
        br#"[{"image_id":1,"category_id":1,"bbox":[10,10,4,20],"score":0.5}]"#,
    );
    let cases: [(&str, &str, &[&str]); 6] = [
        (
            "negative.json",
            "[10, 10, -4, 20]",
            &["annotation 1", "not positive"],
        ),
        (
            "huge.json",
            "[10, 10, 1e39, 20]",
            &["annotation 1", "non-finite"],
        ),
        ("nan.json", "[10, NaN, 4, 20]", &["nan.json:2:"]),
        ("wrong-type.json", "\"10,10,4,20\"", &["`bbox`", "string"]),
        (
            "outside.json",
            "[100, 100, 4, 20]",
            &["outside the 64x48 image"],
        ),
        ("short.json", "[10, 10, 4]", &["`bbox`"]),
    ];
    for (name, bbox, words) in cases {
        let gt = gt_with_box(d, name, bbox);
        let o = eval(&gt, &dets);
        let mut all = vec![name];
        all.extend_from_slice(words);
        assert_fails(&o, 1, &all);
    }
    let missing = write(
        d,
        "missing.json",
        br#"{"images":[{"id":1,"file_name":"a.png","width":64,"height":48}],
            "annotations":[{"id":1,"image_id":1,"category_id":1}],
            "categories":[{"id":1,"name":"guardrail_post"}]}"#,
    );
    assert_fails(
        &eval(&missing, &dets),
        1,
        &["missing.json", "missing field `bbox`"],
    );
    let dup = write(
        d,
        "dup.json",
        br#"{"images":[{"id":1,"file_name":"a.png","width":64,"height":48},
                       {"id":1,"file_name":"b.png","width":64,"height":48}],
            "annotations":[{"id":7,"image_id":1,"category_id":1,"bbox":[1,1,2,8]},
                           {"id":7,"image_id":1,"category_id":1,"bbox":[9,1,2,8]}],
            "categories":[{"id":1,"name":"guardrail_post"}]}"#,
    );
    assert_fails(
        &eval(&dup, &dets),
        1,
        &["dup.json", "duplicate image id", "duplicate annotation id"],
    );
}

#[test]
fn bad_detections_are_named_not_scored() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let gt = gt_with_box(d, "gt.json", "[10, 10, 4, 20]");
    let det = |name: &str, body: &str| write(d, name, format!("[{body}]").as_bytes());
    let cases = [
        (
            det(
                "inf-score.json",
                r#"{"image_id":1,"category_id":1,"bbox":[10,10,4,20],"score":1e39}"#,
            ),
            "score inf is not finite",
        ),
        (
            det(
                "negative.json",
                r#"{"image_id":1,"category_id":1,"bbox":[10,10,-4,20],"score":0.5}"#,
            ),
            "not positive",
        ),
        (
            det(
                "huge-box.json",
                r#"{"image_id":1,"category_id":1,"bbox":[10,10,4,1e39],"score":0.5}"#,
            ),
            "non-finite",
        ),
        (
            det(
                "nan.json",
                r#"{"image_id":1,"category_id":1,"bbox":[10,10,4,20],"score":NaN}"#,
            ),
            "nan.json:1:",
        ),
        (
            det(
                "no-score.json",
                r#"{"image_id":1,"category_id":1,"bbox":[10,10,4,20]}"#,
            ),
            "missing field `score`",
        ),
        (
            det(
                "wrong-type.json",
                r#"{"image_id":"one","category_id":1,"bbox":[10,10,4,20],"score":0.5}"#,
            ),
            "invalid type",
        ),
    ];
    for (path, why) in &cases {
        let name = path.file_name().unwrap().to_str().unwrap();
        assert_fails(&eval(&gt, path), 1, &[name, why]);
    }
    // The same file with sane values is scored (so the refusals above are about the values).
    let ok = det(
        "ok.json",
        r#"{"image_id":1,"category_id":1,"bbox":[10,10,4,20],"score":0.5}"#,
    );
    assert!(eval(&gt, &ok).status.success());
}

/// A YOLO tree: `labels/classes.txt`, `labels/a.txt` with `lines`, `images/a.png` (64x48).
fn yolo_tree(dir: &Path, lines: &str) -> PathBuf {
    let labels = dir.join("labels");
    std::fs::create_dir_all(&labels).unwrap();
    std::fs::create_dir_all(dir.join("images")).unwrap();
    textured(64, 48, 5).save(dir.join("images/a.png")).unwrap();
    std::fs::write(labels.join("classes.txt"), "guardrail_post\n").unwrap();
    std::fs::write(labels.join("a.txt"), lines).unwrap();
    labels
}

#[test]
fn yolo_lines_with_bad_fields_are_named_with_file_and_line() {
    let cases: [(&str, &[&str]); 6] = [
        (
            "0 0.5 0.5 0.1 0.2\n0 0.5 0.5 0.1\n",
            &["a.txt:2", "5 fields", "found 4"],
        ),
        ("0 0.5 0.5 0.1 0.2 0.9 0.1\n", &["a.txt:1", "5 fields"]),
        ("0 nan 0.5 0.1 0.2\n", &["a.txt:1", "cx is not finite"]),
        ("0 0.5 0.5 1e40 0.2\n", &["a.txt:1", "w is not finite"]),
        ("post 0.5 0.5 0.1 0.2\n", &["a.txt:1", "class", "\"post\""]),
        ("0 0.5 0.5 -0.1 0.2\n", &["not positive"]),
    ];
    for (i, (lines, words)) in cases.iter().enumerate() {
        let dir = tempfile::tempdir().unwrap();
        let labels = yolo_tree(dir.path(), lines);
        let out = dir.path().join(format!("out{i}.json"));
        let o = run(["convert", s(&labels), "--to", "coco", "--out", s(&out)]);
        assert_fails(&o, 1, words);
        assert!(!out.exists(), "no output for refused labels");
    }
    // The tree itself is fine with a good line.
    let dir = tempfile::tempdir().unwrap();
    let labels = yolo_tree(dir.path(), "0 0.5 0.5 0.1 0.2\n");
    let out = dir.path().join("ok.json");
    let o = run(["convert", s(&labels), "--to", "coco", "--out", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn labels_in_another_format_than_from_names_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let coco = gt_with_box(d, "gt.json", "[10, 10, 4, 20]");
    for (from, name) in [("voc", "Pascal VOC"), ("yolo", "YOLO"), ("cvat", "CVAT")] {
        let o = run([
            "convert",
            s(&coco),
            "--from",
            from,
            "--to",
            "coco",
            "--out",
            s(&d.join(format!("{from}.json"))),
        ]);
        assert_fails(&o, 1, &["gt.json", name, "COCO"]);
    }
    let labels = yolo_tree(&d.join("y"), "0 0.5 0.5 0.1 0.2\n");
    let o = run([
        "convert",
        s(&labels),
        "--from",
        "coco",
        "--to",
        "voc",
        "--out",
        s(&d.join("voc")),
    ]);
    assert_no_panic(&o);
    assert_ne!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("labels"), "{}", stderr(&o));
}

#[test]
fn model_whose_hog_settings_do_not_fit_its_weights_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.png");
    textured(96, 64, 6).save(&img).unwrap();
    let text = std::fs::read_to_string(trained_model()).unwrap();
    let detect = |model: &Path, detector: &str, out: &str| {
        run([
            "detect",
            "--model",
            s(model),
            "--detector",
            detector,
            "--no-report",
            s(&img),
            "--out",
            s(&dir.path().join(out)),
        ])
    };
    // The model as trained works with both detectors.
    for det in ["svm", "cascade"] {
        let o = detect(trained_model(), det, &format!("ok-{det}"));
        assert!(o.status.success(), "{det}: {}", stderr(&o));
    }
    for (det, field, value) in [
        ("svm", "bins", 12),
        ("svm", "block", 3),
        ("cascade", "bins", 6),
        ("cascade", "block", 1),
    ] {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(v[det]["hog"][field].is_u64(), "{det}.hog.{field} exists");
        v[det]["hog"][field] = value.into();
        let name = format!("edited-{det}-{field}.json");
        let edited = write(dir.path(), &name, v.to_string().as_bytes());
        let o = detect(&edited, det, &format!("o-{det}-{field}"));
        assert_fails(&o, 1, &[name.as_str(), "corrupt", det]);
    }
}

#[test]
fn unwritable_outputs_are_named_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Tests run as root, for whom permissions do not stop a write: a path under a
    // regular file can never be written by anyone.
    let file = write(d, "notes.txt", b"not a folder");
    let gt = gt_with_box(d, "gt.json", "[10, 10, 4, 20]");
    textured(64, 48, 7).save(d.join("a.png")).unwrap();
    let under = |rest: &str| file.join(rest).display().to_string();
    let cases: Vec<Vec<String>> = vec![
        vec![
            "convert".into(),
            s(&gt).into(),
            "--to".into(),
            "coco".into(),
            "--out".into(),
            under("c.json"),
        ],
        vec![
            "convert".into(),
            s(&gt).into(),
            "--to".into(),
            "voc".into(),
            "--out".into(),
            under("voc"),
        ],
        vec![
            "floors".into(),
            s(&d.join("a.png")).into(),
            "--out".into(),
            under("f"),
        ],
        vec![
            "synth".into(),
            "--out".into(),
            under("s"),
            "--train".into(),
            "1".into(),
            "--test".into(),
            "0".into(),
        ],
        vec![
            "train".into(),
            "--data".into(),
            s(&gt).into(),
            "--out".into(),
            under("m.json"),
        ],
        vec![
            "detect".into(),
            "--model".into(),
            trained_model().display().to_string(),
            s(&d.join("a.png")).into(),
            "--out".into(),
            under("out"),
        ],
    ];
    for args in cases {
        let o = run(&args);
        assert_no_panic(&o);
        assert_ne!(o.status.code(), Some(0), "{args:?}");
        let e = stderr(&o);
        assert!(e.contains("notes.txt"), "{args:?}: {e}");
        assert!(
            e.contains("not a folder") || e.contains("Not a directory"),
            "{args:?}: says why: {e}"
        );
        // No error says the same cause twice.
        let first = e.lines().next().unwrap_or("");
        let parts: Vec<&str> = first.split(": ").collect();
        for w in parts.windows(2) {
            assert_ne!(w[0], w[1], "repeated cause in {first:?}");
        }
    }
    assert_eq!(
        std::fs::read(&file).unwrap(),
        b"not a folder",
        "the file is untouched"
    );
}

#[test]
fn a_lower_score_threshold_reports_more_detections() {
    // The threshold is the detector's, not a filter on its output: below the
    // operating threshold it reports windows the default run does not.
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.png");
    textured(160, 120, 3).save(&img).unwrap();
    let model = trained_model();
    let count = |t: Option<&str>, out: &str| {
        let out = dir.path().join(out);
        let mut args = vec![
            "detect".to_string(),
            "--model".into(),
            s(model).into(),
            "--detector".into(),
            "svm".into(),
            "--stages".into(),
            "detector".into(),
            "--no-report".into(),
            s(&img).into(),
            "--out".into(),
            s(&out).into(),
        ];
        if let Some(t) = t {
            args.push(format!("--score-threshold={t}"));
        }
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("detections.json")).unwrap()).unwrap();
        v.as_array().unwrap().len()
    };
    let default = count(None, "default");
    let low = count(Some("-3"), "low");
    let high = count(Some("1000"), "high");
    assert!(
        low > default,
        "{low} detections at -3, {default} at the operating threshold"
    );
    assert_eq!(high, 0);
}

#[test]
fn score_threshold_out_of_range_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.png");
    textured(96, 64, 8).save(&img).unwrap();
    let model = trained_model();
    let detect = |detector: &str, t: &str, out: &str| {
        run([
            "detect",
            "--model",
            s(model),
            "--detector",
            detector,
            "--no-report",
            &format!("--score-threshold={t}"),
            s(&img),
            "--out",
            s(&dir.path().join(out)),
        ])
    };
    for (i, t) in ["NaN", "inf", "-inf", "high"].iter().enumerate() {
        let o = detect("svm", t, &format!("bad{i}"));
        assert_fails(&o, 2, &["score-threshold"]);
    }
    for (i, t) in ["-1", "1000"].iter().enumerate() {
        let o = detect("cascade", t, &format!("range{i}"));
        assert_fails(
            &o,
            2,
            &["--score-threshold", "outside the cascade's score range"],
        );
    }
    // In range for the cascade, and any finite margin for the SVM, is accepted.
    for (det, t) in [("cascade", "0.5"), ("svm", "-1"), ("svm", "2.5")] {
        let o = detect(det, t, &format!("ok-{det}{t}"));
        assert!(o.status.success(), "{det} {t}: {}", stderr(&o));
    }
}

#[test]
fn with_a_second_stage_the_cascade_takes_a_log_odds_threshold() {
    // The second stage's scores are log-odds, negative below even odds: a
    // cascade with one must take any finite threshold, and report by it.
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.png");
    textured(96, 64, 8).save(&img).unwrap();
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(trained_model()).unwrap()).unwrap();
    // A constant second stage: every window the cascade scores at least 0 gets
    // log-odds 0.5.
    m["cascade"]["rescorer"] = serde_json::json!({
        "candidate_threshold": 0.0,
        "threshold": 0.0,
        "config": {"trees": 0, "depth": 1, "learning_rate": 0.1, "bins": 8,
                   "lambda": 1.0, "min_child_hessian": 1.0},
        "features": "base",
        "before_nms": false,
        "model": {"n_features": 34, "base": 0.5, "trees": []}
    });
    let model = dir.path().join("m.json");
    std::fs::write(&model, serde_json::to_vec(&m).unwrap()).unwrap();
    let count = |t: &str, out: &str| {
        let o = run([
            "detect",
            "--model",
            s(&model),
            "--detector",
            "cascade",
            "--stages",
            "detector",
            "--no-report",
            &format!("--score-threshold={t}"),
            s(&img),
            "--out",
            s(&dir.path().join(out)),
        ]);
        assert!(o.status.success(), "{t}: {}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.path().join(out).join("detections.json")).unwrap(),
        )
        .unwrap();
        v.as_array().unwrap().len()
    };
    assert!(count("-1", "low") > 0, "every window is at log-odds 0.5");
    assert_eq!(count("0.75", "high"), 0);
    assert_eq!(count("1000", "higher"), 0);
}

#[test]
fn a_closed_stdout_ends_quietly_not_in_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let gt = gt_with_box(dir.path(), "gt.json", "[10, 10, 4, 20]");
    let dets = write(
        dir.path(),
        "dets.json",
        br#"[{"image_id":1,"category_id":1,"bbox":[10,10,4,20],"score":0.5}]"#,
    );
    // Like `railwatch eval --json | head -c0`: the reader is gone before the output.
    let mut child = railwatch()
        .args(["eval", "--data", s(&gt), "--detections", s(&dets), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert_no_panic(&o);
    assert!(!o.status.success());
}
