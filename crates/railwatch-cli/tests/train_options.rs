//! `railwatch train` options: other images brought into training, and the
//! detectors' features.

mod common;

use common::*;

/// `railwatch train --detector svm --folds 2` on `data` into `model`, with
/// `extra` arguments.
fn train_svm(
    data: &std::path::Path,
    model: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "train",
        "--data",
        data.to_str().unwrap(),
        "--detector",
        "svm",
        "--folds",
        "2",
        "--out",
        model.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(args)
}

/// `--negative-images`: every readable image joins the detectors' training
/// set as an image without posts; an unreadable one is reported by name,
/// with exit code 1, and the model is still written.
#[test]
fn negative_images_join_the_detectors_training_and_a_bad_one_is_reported() {
    let data = trained_model_data();
    let dir = scratch("negatives");
    let negs = dir.join("negatives");
    std::fs::create_dir_all(&negs).unwrap();
    for k in 0..2 {
        textured(320, 240, k)
            .save(negs.join(format!("facade{k}.png")))
            .unwrap();
    }
    write(&negs, "broken.jpg", b"\xff\xd8\xff\xe0 not a jpeg");
    let model = dir.join("m.json");
    let o = train_svm(
        &data,
        &model,
        &["--negative-images", negs.to_str().unwrap()],
    );
    assert_fails(&o, 1, &["broken.jpg"]);
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&model).expect("the model is written")).unwrap();
    // Four labelled scenes for every stage, plus two post-free images for the detector.
    assert_eq!(m["training"]["images"], 4, "{}", m["training"]);
    assert_eq!(m["training"]["reports"]["svm"]["images"], 6);
    assert_eq!(
        m["training"]["reports"]["svm"]["posts"], m["training"]["posts"],
        "the negative images add no posts"
    );
}

/// `--hog felzenszwalb`: the detector is trained on Felzenszwalb features
/// (31 values per 3-cell block, on a window one cell larger on every side),
/// the model is written as format version 3, and it loads and detects.
#[test]
fn felzenszwalb_features_are_trained_stored_and_used() {
    let data = trained_model_data();
    let dir = scratch("fhog");
    let model = dir.join("m.json");
    let o = train_svm(&data, &model, &["--hog", "felzenszwalb"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(m["format_version"], 3);
    let hog = &m["svm"]["hog"];
    assert_eq!(hog["features"], "felzenszwalb", "{hog}");
    assert_eq!(
        (hog["bins"].as_u64(), hog["block"].as_u64()),
        (Some(18), Some(3))
    );
    assert_eq!(hog["signed"], true);
    let out = dir.join("out");
    let o = run([
        "detect",
        "--model",
        model.to_str().unwrap(),
        "--detector",
        "svm",
        "--data",
        data.to_str().unwrap(),
        "--no-report",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("detections.json").is_file());
}
