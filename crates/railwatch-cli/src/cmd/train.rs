//! `railwatch train`: detectors, floor tolerance and spacing model into one model file.

use railwatch::core::{DetectorKind, Progress};
use railwatch::training::{self, TrainOptions};

use crate::args::{DetectorArg, TrainArgs};
use crate::progress::Bars;
use crate::{usage, Outcome};

pub fn run(a: TrainArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    if a.folds < 2 {
        usage!("--folds must be at least 2, got {}", a.folds);
    }
    if !(1..=8).contains(&a.svm_components) {
        usage!(
            "--svm-components must be between 1 and 8, got {}",
            a.svm_components
        );
    }
    if let Some(f) = a.focal_px {
        if !(f > 0.0 && f.is_finite()) {
            usage!("--focal-px must be positive, got {f}");
        }
    }
    super::check_out_file(&a.out, a.overwrite)?;
    super::check_writable(&a.out)?;
    let opts = railwatch::data::coco::LoadOptions {
        images_dir: a.images.clone(),
        check_files: true,
    };
    let loaded = railwatch::data::load_any(&a.data, None, &opts)?;
    for w in &loaded.warnings {
        bars.message(&format!("warning: {w}"));
    }
    let detectors = match a.detector {
        DetectorArg::Cascade => vec![DetectorKind::Cascade],
        DetectorArg::Svm => vec![DetectorKind::Svm],
        DetectorArg::Both => vec![DetectorKind::Cascade, DetectorKind::Svm],
    };
    let topts = TrainOptions {
        detectors,
        folds: a.folds,
        seed: a.seed,
        svm_components: a.svm_components,
        scales_per_octave: a.scales_per_octave.into(),
        second_stage: !a.no_second_stage,
        degraded_copies: a.degraded_copies,
        cascade_candidate_depth: a.cascade_candidate_depth.into(),
        cascade_stage_holdout: a.cascade_stage_holdout,
        cascade_block_projections: a.cascade_block_projections,
        focal_px: a.focal_px,
        hog_features: a.hog.into(),
        window_margin: a.window_margin.map(usize::from),
        enclosed_images: a.enclosed_images.clone(),
        negative_images: a.negative_images.clone(),
        ..Default::default()
    };
    let out = training::train(&loaded.dataset, &a.data, &topts, bars)?;
    out.model.save(&a.out)?;
    let t = &out.model.training;
    bars.message(&format!(
        "trained on {} images ({} posts); model written to {}",
        t.images,
        t.posts,
        a.out.display()
    ));
    for (part, secs) in &t.seconds {
        bars.message(&format!("  {part}: {:.1} s", secs.as_f64().unwrap_or(0.0)));
    }
    let failed: Vec<String> = out
        .failures
        .iter()
        .map(|f| format!("{}: {}", f.input, f.error))
        .collect();
    super::report_failures(&failed)
}
