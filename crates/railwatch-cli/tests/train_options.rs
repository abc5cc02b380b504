//! `railwatch train` options that bring other images into training.

mod common;

use common::*;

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
    let o = run([
        "train",
        "--data",
        data.to_str().unwrap(),
        "--detector",
        "svm",
        "--folds",
        "2",
        "--negative-images",
        negs.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--quiet",
    ]);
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
