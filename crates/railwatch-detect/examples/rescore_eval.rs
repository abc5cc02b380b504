//! The second stage ([`rescore`]) outside training, for choosing its
//! settings: runs the model's SVM below its threshold on the training and
//! test images (in-sample candidates on the training images, as `train_svm`
//! uses by default), trains the trees with [`train_rescorer`] and prints the
//! strict F1 on the test images of the SVM alone and rescored, and how often
//! the trees split on each feature.
//!
//! ```sh
//! cargo run --release -p railwatch-detect --example rescore_eval -- \
//!     MODEL TRAIN.json TEST.json [MARGIN=0.5] [CACHE_DIR=rescore-cache] [TREES=150] [DEPTH=4]
//! ```
//! The windows before non-maximum suppression are cached in CACHE_DIR
//! (delete it after changing the model); a cache made with a larger margin
//! serves smaller margins. `FEATURES=base` trains on the base features only
//! (default: the configuration's, base + support); `BEFORE_NMS=0` rescores
//! the survivors of NMS instead of every window (default: the configuration's,
//! before).

use std::path::{Path, PathBuf};
use std::time::Instant;

use railwatch_core::{Dataset, Detection, LabelledImage};
use railwatch_data::eval::{best_threshold, evaluate, EvalMetrics, ImageEval};
use railwatch_data::{coco, LoadOptions};
use railwatch_detect::gbt::{GbtConfig, LEAF};
use railwatch_detect::nms::nms;
use railwatch_detect::rescore::{finish, train_rescorer, FeatureSet, RescoreConfig, Rescorer};
use railwatch_detect::{Detector, FeaturePyramid, SvmDetector};
use rayon::prelude::*;

struct Split {
    images: Vec<LabelledImage>,
    /// Windows before NMS.
    windows: Vec<Vec<Detection>>,
    /// Their NMS output.
    cands: Vec<Vec<Detection>>,
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() < 3 {
        eprintln!(
            "usage: rescore_eval MODEL TRAIN.json TEST.json [MARGIN] [CACHE] [TREES] [DEPTH]"
        );
        std::process::exit(2);
    }
    let margin: f32 = a.get(3).and_then(|v| v.parse().ok()).unwrap_or(0.5);
    let cache = PathBuf::from(a.get(4).map_or("rescore-cache", String::as_str));
    let cfg = RescoreConfig {
        margin,
        gbt: GbtConfig {
            trees: a.get(5).and_then(|v| v.parse().ok()).unwrap_or(150),
            depth: a.get(6).and_then(|v| v.parse().ok()).unwrap_or(4),
            ..GbtConfig::default()
        },
        features: match std::env::var("FEATURES").as_deref() {
            Ok("base") => FeatureSet::Base,
            _ => RescoreConfig::default().features,
        },
        before_nms: match std::env::var("BEFORE_NMS").as_deref() {
            Ok("0") => false,
            Ok("1") => true,
            _ => RescoreConfig::default().before_nms,
        },
        ..RescoreConfig::default()
    };
    let text = std::fs::read_to_string(&a[0]).expect("model file");
    let v: serde_json::Value = serde_json::from_str(&text).expect("model JSON");
    let mut svm: SvmDetector = serde_json::from_value(v["svm"].clone()).expect("svm field");
    svm.rescorer = None;
    let low = svm.threshold - margin;
    let det = svm.with_threshold(low);
    std::fs::create_dir_all(&cache).expect("cache dir");
    let train = split(Path::new(&a[1]), det.as_ref(), &cache.join("train.json"));
    let test = split(Path::new(&a[2]), det.as_ref(), &cache.join("test.json"));

    let t = Instant::now();
    let (r, rep) = train_rescorer(&train.images, &train.windows, &svm.nms, low, &cfg, 0.5);
    eprintln!("{rep:?} in {:.1} s", t.elapsed().as_secs_f64());
    let Some(r) = r else {
        eprintln!("the second stage did not beat the SVM's scores");
        return;
    };
    type Score<'a> =
        &'a (dyn Fn(&LabelledImage, &[Detection], &[Detection]) -> Vec<Detection> + Sync);
    let evals = |score: Score| -> Vec<ImageEval> {
        test.images
            .par_iter()
            .zip(&test.cands)
            .zip(&test.windows)
            .map(|((li, c), w)| ImageEval {
                gt: li.posts.clone(),
                ignored: li.ignored.clone(),
                dets: score(li, c, w).iter().map(|d| (d.bbox, d.score)).collect(),
            })
            .collect()
    };
    let keep = |e: &[ImageEval], t: f32| -> EvalMetrics {
        let kept: Vec<ImageEval> = e
            .iter()
            .map(|e| ImageEval {
                dets: e.dets.iter().copied().filter(|&(_, s)| s >= t).collect(),
                ..e.clone()
            })
            .collect();
        evaluate(&kept, 0.5)
    };
    let first = evals(&|_, c, _| c.to_vec());
    // Every candidate with its rescored log-odds: the second stage as
    // detection runs it (before or after NMS), with no threshold.
    let all = Rescorer {
        threshold: f32::NEG_INFINITY,
        ..r.clone()
    };
    let second = evals(&|li, _, w| finish(Some(&all), &li.image, w.to_vec(), &svm.nms));
    println!("| test, strict IoU 0.5 | P | R | F1 | AP |");
    println!("| --- | ---: | ---: | ---: | ---: |");
    let row = |name: &str, m: &EvalMetrics| {
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} |",
            m.strict.precision, m.strict.recall, m.strict.f1, m.strict.ap
        )
    };
    row("SVM at its threshold", &keep(&first, svm.threshold));
    row(
        "SVM, best threshold on test",
        &best_threshold(&first, 0.5).1,
    );
    row("rescored, CV threshold", &keep(&second, r.threshold));
    row(
        "rescored, best threshold on test",
        &best_threshold(&second, 0.5).1,
    );
    let names = r.features.names();
    let mut uses = vec![0usize; names.len()];
    for t in &r.model.trees {
        for nd in t.nodes.iter().filter(|n| n.feature != LEAF) {
            uses[nd.feature as usize] += 1;
        }
    }
    let mut ranked: Vec<(usize, &str)> = uses.iter().copied().zip(names).collect();
    ranked.sort_by_key(|&(n, _)| std::cmp::Reverse(n));
    eprintln!("splits per feature: {ranked:?}");
}

fn load(path: &Path) -> Dataset {
    coco::load(path, &LoadOptions::default())
        .expect("label file")
        .dataset
}

fn split(path: &Path, det: &dyn Detector, cache: &Path) -> Split {
    let ds = load(path);
    let cands: Vec<Vec<Detection>> = match std::fs::read_to_string(cache) {
        Ok(t) => serde_json::from_str(&t).expect("cache"),
        Err(_) => {
            let t = Instant::now();
            let c: Vec<Vec<Detection>> = ds
                .images
                .par_iter()
                .map(|r| {
                    let img = image::open(ds.image_path(r)).expect("image").to_rgb8();
                    let mut w = Vec::new();
                    FeaturePyramid::for_each_level(&img, det.hog(), det.pyramid_config(), |l| {
                        w.extend(det.level_detections(l))
                    });
                    w
                })
                .collect();
            eprintln!(
                "{}: candidates in {:.1} s",
                path.display(),
                t.elapsed().as_secs_f64()
            );
            std::fs::write(cache, serde_json::to_string(&c).unwrap()).expect("write cache");
            c
        }
    };
    // A cache made with a larger margin serves smaller ones too.
    let low = det.threshold();
    let windows: Vec<Vec<Detection>> = cands
        .into_iter()
        .map(|c| c.into_iter().filter(|d| d.score >= low).collect())
        .collect();
    let cands = windows
        .iter()
        .map(|w| nms(w.clone(), det.nms_config()))
        .collect();
    let images = ds
        .images
        .par_iter()
        .map(|r| {
            let (posts, ignored) = ds.boxes_of(r.id);
            LabelledImage {
                image_id: r.id,
                image: image::open(ds.image_path(r)).expect("image").to_rgb8(),
                posts,
                ignored,
            }
        })
        .collect();
    Split {
        images,
        windows,
        cands,
    }
}
