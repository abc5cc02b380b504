//! Refits only one detector's second stage (`railwatch_detect::rescore`; the
//! cascade's unless `svm` is given) of a trained model file, on the
//! candidates the model's detector finds in the labelled images given,
//! keeping everything else. Given images the detector was not trained on, it
//! shows what held-out candidates would give the second stage, without
//! training the detector again.
//!
//! `cargo run --release -p railwatch --example refit_rescorer -- MODEL DATA.json OUT [cascade|svm]`
//!
//! The candidates are the windows scoring at least the second stage's
//! candidate threshold, from one pyramid per image, as `railwatch train`
//! takes them (for the SVM, in-sample, its default); the second stage's
//! settings are that detector's training defaults, or `TREES=n DEPTH=d` for
//! other boosted trees whatever the number of candidates. The spacing stage
//! is not refitted.

use std::path::PathBuf;

use railwatch::model::Model;
use railwatch::training::load_labelled;
use railwatch_cascade::CascadeTrainConfig;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::{Detection, LabelledImage, NoProgress};
use railwatch_data::LoadOptions;
use railwatch_detect::hog::HogParams;
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig};
use railwatch_detect::rescore::train_rescorer;
use railwatch_detect::SvmTrainConfig;
use rayon::prelude::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 && args.len() != 4 {
        return Err("usage: refit_rescorer MODEL DATA.json OUT [cascade|svm]".into());
    }
    let mut model = Model::load(&PathBuf::from(&args[0]))?;
    let ds = railwatch_data::format::load_any(args[1].as_ref(), None, &LoadOptions::default())?;
    let (images, _) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    let svm = args.get(3).is_some_and(|a| a == "svm");
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<usize>().ok());
    let mut cfg = if svm {
        SvmTrainConfig::default().rescore
    } else {
        CascadeTrainConfig::default().rescore
    };
    if let Some(t) = env("TREES") {
        cfg.gbt.trees = t;
        cfg.larger = None;
    }
    if let Some(d) = env("DEPTH") {
        cfg.gbt.depth = d;
        cfg.larger = None;
    }
    if svm {
        let det = model.svm.as_mut().ok_or("the model has no SVM")?;
        let floor = det
            .rescorer
            .as_ref()
            .ok_or("the SVM has no second stage to refit")?
            .candidate_threshold;
        let windows = candidates(&images, &det.hog, &det.pyramid, |p| {
            det.windows_with_threshold(p, floor)
        });
        let (r, rep) = train_rescorer(&images, &windows, &det.nms, floor, &cfg, 0.5);
        eprintln!("{}", rep.summary("SVM"));
        det.rescorer = r;
    } else {
        let det = model.cascade.as_mut().ok_or("the model has no cascade")?;
        let min_score = det.candidate_threshold();
        let windows = candidates(&images, &det.hog, &det.pyramid, |p| {
            det.raw_windows(p, min_score)
        });
        let (r, rep) = train_rescorer(&images, &windows, &det.nms, min_score, &cfg, 0.5);
        eprintln!("{}", rep.summary("cascade"));
        det.rescorer = r;
    }
    model.save(&PathBuf::from(&args[2]))?;
    Ok(())
}

/// `windows` of each image's pyramid.
fn candidates(
    images: &[LabelledImage],
    hog: &HogParams,
    pyramid: &PyramidConfig,
    windows: impl Fn(&FeaturePyramid) -> Vec<Detection> + Sync,
) -> Vec<Vec<Detection>> {
    images
        .par_iter()
        .map(|li| windows(&FeaturePyramid::build(&li.image, hog, pyramid)))
        .collect()
}
