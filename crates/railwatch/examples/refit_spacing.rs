//! Refits only the spacing model of a trained model file, keeping its
//! detectors and floor tolerance, so that a change to the spacing stage or its
//! tuning can be measured without retraining the detectors.
//!
//! `cargo run --release -p railwatch --example refit_spacing -- MODEL TRAIN.json OUT`
//!
//! The floors are found with the model's own floor parameters (no focal
//! length), as `railwatch train` does; no enclosed images are used. The
//! detectors run on the training images with their final second stages
//! (training tunes on the second stages' out-of-fold candidates instead,
//! which this example does not have).

use std::path::PathBuf;

use railwatch::model::Model;
use railwatch::spacing_stage::fit_spacing;
use railwatch::training::load_labelled;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::NoProgress;
use railwatch_data::LoadOptions;
use railwatch_floors::FloorAnalysis;
use rayon::prelude::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 {
        return Err("usage: refit_spacing MODEL TRAIN.json OUT".into());
    }
    let mut model = Model::load(&PathBuf::from(&args[0]))?;
    let ds = railwatch_data::format::load_any(args[1].as_ref(), None, &LoadOptions::default())?;
    let (images, _) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    let analyses: Vec<FloorAnalysis> = images
        .par_iter()
        .map(|li| railwatch_floors::analyze(&li.image, &model.floors, None).unwrap_or_default())
        .collect();
    let spacing = fit_spacing(
        &ds.dataset,
        &images,
        &analyses,
        &model,
        Vec::new(),
        (Vec::new(), Vec::new()),
        &NoProgress,
    )?;
    model.spacing = Some(spacing);
    model.save(&PathBuf::from(&args[2]))?;
    Ok(())
}
