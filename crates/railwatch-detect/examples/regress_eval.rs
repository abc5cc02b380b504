//! Measures box regression on a trained SVM detector.
//!
//! `cargo run --release -p railwatch-detect --example regress_eval -- MODEL.json TRAIN.json TEST.json...`
//!
//! Fits a [`BoxRegressor`] on the training labels for the model's SVM
//! (`MODEL.json` is a railwatch model file), then reports strict IoU 0.5
//! precision, recall and F1 on each test set at the model's threshold and at
//! the best threshold, without and with the regressor.

use std::path::Path;
use std::time::Instant;

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_core::LabelledImage;
use railwatch_data::eval::{best_threshold, evaluate, ImageEval};
use railwatch_detect::{fit_box_regressor, Detector, FeaturePyramid, RegressConfig, SvmDetector};

fn load(path: &str) -> Vec<LabelledImage> {
    let p = Path::new(path);
    let mut ds = railwatch_data::coco::from_str(&std::fs::read_to_string(p).expect("read"), p)
        .expect("parse");
    ds.root = p.parent().unwrap_or(Path::new(".")).to_path_buf();
    ds.images
        .iter()
        .map(|r| {
            let (posts, ignored) = ds.boxes_of(r.id);
            LabelledImage {
                image_id: r.id,
                image: load_rgb(&ds.image_path(r), &DecodeLimits::default()).expect("image"),
                posts,
                ignored,
            }
        })
        .collect()
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    assert!(
        a.len() >= 3,
        "usage: regress_eval MODEL.json TRAIN.json TEST.json..."
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&a[0]).expect("model")).expect("json");
    let mut det: SvmDetector = serde_json::from_value(v["svm"].clone()).expect("svm part");
    det.early = None;
    let train = load(&a[1]);
    let t = Instant::now();
    let r = fit_box_regressor(&train, &det.hog, &det.window, &RegressConfig::default())
        .expect("regressor");
    eprintln!(
        "fitted on {} windows in {:.1} s",
        r.samples,
        t.elapsed().as_secs_f64()
    );
    for test in &a[2..] {
        let set = load(test);
        let pyrs: Vec<FeaturePyramid> = set
            .iter()
            .map(|li| FeaturePyramid::build(&li.image, det.hog(), det.pyramid_config()))
            .collect();
        for with in [false, true] {
            let mut d = det.clone();
            d.regressor = with.then(|| r.clone());
            let evals: Vec<ImageEval> = set
                .iter()
                .zip(&pyrs)
                .map(|(li, p)| ImageEval {
                    gt: li.posts.clone(),
                    ignored: li.ignored.clone(),
                    dets: d
                        .detect_with_threshold(p, -1.0)
                        .iter()
                        .map(|x| (x.bbox, x.score))
                        .collect(),
                })
                .collect();
            let at: Vec<ImageEval> = evals
                .iter()
                .map(|e| ImageEval {
                    dets: e
                        .dets
                        .iter()
                        .copied()
                        .filter(|x| x.1 >= det.threshold)
                        .collect(),
                    ..e.clone()
                })
                .collect();
            let m = evaluate(&at, 0.5);
            let (bt, b) = best_threshold(&evals, 0.5);
            println!(
                "{test} regressor {with}: at model threshold P {:.3} R {:.3} F1 {:.3} | best threshold {bt:.3}: P {:.3} R {:.3} F1 {:.3}, AP {:.3}",
                m.strict.precision, m.strict.recall, m.strict.f1,
                b.strict.precision, b.strict.recall, b.strict.f1, m.strict.ap
            );
        }
    }
}
