//! Refits only the cascade's second stage (`railwatch_detect::rescore`) of a
//! trained model file, on the candidates the model's cascade finds in the
//! labelled images given, keeping everything else. Given images the cascade
//! was not trained on, it shows what held-out candidates would give the
//! second stage, without training the cascade again.
//!
//! `cargo run --release -p railwatch --example refit_rescorer -- MODEL DATA.json OUT`
//!
//! The candidates are the windows scoring at least the second stage's
//! candidate threshold, from one pyramid per image, as `railwatch train`
//! takes them; the second stage's settings are the cascade's training
//! defaults, or
//! `TREES=n DEPTH=d` for other boosted trees.

use std::path::PathBuf;

use railwatch::model::Model;
use railwatch::training::load_labelled;
use railwatch_cascade::CascadeTrainConfig;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::NoProgress;
use railwatch_data::LoadOptions;
use railwatch_detect::pyramid::FeaturePyramid;
use railwatch_detect::rescore::train_rescorer;
use rayon::prelude::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 {
        return Err("usage: refit_rescorer MODEL DATA.json OUT".into());
    }
    let mut model = Model::load(&PathBuf::from(&args[0]))?;
    let ds = railwatch_data::format::load_any(args[1].as_ref(), None, &LoadOptions::default())?;
    let (images, _) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    let det = model.cascade.as_mut().ok_or("the model has no cascade")?;
    let min_score = det.candidate_threshold();
    let windows: Vec<_> = images
        .par_iter()
        .map(|li| {
            let pyr = FeaturePyramid::build(&li.image, &det.hog, &det.pyramid);
            det.raw_windows(&pyr, min_score)
        })
        .collect();
    let mut cfg = CascadeTrainConfig::default().rescore;
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<usize>().ok());
    if let Some(t) = env("TREES") {
        cfg.gbt.trees = t;
    }
    if let Some(d) = env("DEPTH") {
        cfg.gbt.depth = d;
    }
    let (r, rep) = train_rescorer(&images, &windows, &det.nms, min_score, &cfg, 0.5);
    eprintln!("{}", rep.summary("cascade"));
    det.rescorer = r;
    model.save(&PathBuf::from(&args[2]))?;
    Ok(())
}
