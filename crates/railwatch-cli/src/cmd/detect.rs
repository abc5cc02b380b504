//! `railwatch detect`: inspect images, folders, COCO files or videos and write the results.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use railwatch::batch::{self, BatchOptions};
use railwatch::core::{DetectorKind, Progress, Stage};
use railwatch::model::Model;
use railwatch::pipeline::{Pipeline, PipelineOptions};

use crate::args::{DetectArgs, DetectorArg, StagesArg};
use crate::progress::Bars;
use crate::{usage, Outcome};

pub fn stage(s: StagesArg) -> Stage {
    match s {
        StagesArg::Detector => Stage::Detector,
        StagesArg::Floors => Stage::Floors,
        StagesArg::Spacing => Stage::Spacing,
    }
}

/// Ctrl-C sets the returned flag; the batch stops before its next image.
pub fn cancel_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    let _ = ctrlc::set_handler(move || {
        if f.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\ninterrupted: finishing the images in progress and writing what is done (Ctrl-C again to abort)");
    });
    flag
}

/// Refuses a `--score-threshold` outside the scores the chosen detector can give.
///
/// With a second stage (what `railwatch train` fits by default) a detector's
/// scores are the second stage's log-odds: any finite value. A cascade without
/// one scores the stages passed plus a logistic margin term, in `[0, stages]`:
/// a threshold outside that keeps nothing, or every window of the image before
/// suppression. SVM scores are signed margins: any finite value.
fn check_threshold(model: &Model, detector: DetectorKind, t: f32) -> anyhow::Result<()> {
    if let (DetectorKind::Cascade, Some(c)) = (detector, &model.cascade) {
        let stages = c.cascade.stages.len() as f32;
        if c.rescorer.is_none() && !(0.0..=stages).contains(&t) {
            usage!(
                "--score-threshold {t} is outside the cascade's score range 0 to {stages} \
                 (stages passed plus a margin term); this model's operating threshold is {:.3}",
                c.score_threshold
            );
        }
    }
    Ok(())
}

pub fn run(a: DetectArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    let detector = match a.detector {
        DetectorArg::Cascade => DetectorKind::Cascade,
        DetectorArg::Svm => DetectorKind::Svm,
        DetectorArg::Both => {
            usage!("--detector both is for training; detect runs one detector: cascade or svm")
        }
    };
    if let Some(t) = a.score_threshold {
        if !t.is_finite() {
            usage!("--score-threshold must be a finite number, got {t}");
        }
    }
    if let Some(f) = a.focal_px {
        if !(f > 0.0 && f.is_finite()) {
            usage!("--focal-px must be positive, got {f}");
        }
    }
    let keyframes = super::keyframes::config(a.every, a.every_seconds, a.skip_start, a.skip_end)?;
    let mut inputs = a.inputs.clone();
    if let Some(d) = &a.data {
        inputs.push(d.clone());
    }
    let model = super::load_model(&a.model, a.min_post_px)?;
    if let Some(t) = a.score_threshold {
        check_threshold(&model, detector, t)?;
    }
    let opts = PipelineOptions {
        detector,
        last_stage: stage(a.stages),
        score_threshold: a.score_threshold,
        focal_px: a.focal_px,
    };
    let pipeline = Pipeline::new(&model, opts, &a.model)?;
    super::check_out_dir(&a.out, &inputs, a.overwrite)?;
    let expanded = railwatch::inputs::expand(&inputs, None);
    if expanded.inputs.is_empty() {
        for f in &expanded.failures {
            eprintln!("failed: {}: {}", f.input, f.error);
        }
        anyhow::bail!("no images or videos to inspect");
    }
    let mut bopts = BatchOptions::new(a.out.clone());
    bopts.annotate = !a.no_report;
    bopts.keyframes = keyframes;
    let cancel = cancel_flag();
    let (mut result, builder) = batch::run(&pipeline, &expanded.inputs, &bopts, bars, &cancel);
    result.failures.splice(0..0, expanded.failures);
    result.summary.failed_inputs = result.failures.len();
    batch::write_results(&a.out, &result)?;
    let gt = expanded.datasets.first();
    if let Some(builder) = builder {
        let names: Vec<String> = inputs.iter().map(|p| p.display().to_string()).collect();
        let ctx = railwatch::reporting::ReportContext {
            model: &model,
            model_path: &a.model,
            opts: pipeline.options(),
            table: None,
            gt,
            inputs: &names,
        };
        let report = railwatch::reporting::finish(builder, &result, &ctx)?;
        bars.message(&format!("report: {}", report.display()));
    }
    let s = &result.summary;
    println!(
        "{} images: {} posts, {} missing posts, {} unprotected edges ({:.0} ms per image); results in {}",
        s.images,
        s.posts,
        s.missing_posts,
        s.unprotected_edges,
        s.ms_per_image,
        a.out.display()
    );
    if result.cancelled {
        eprintln!("interrupted: {} images finished and written", s.images);
    }
    let failed: Vec<String> = result
        .failures
        .iter()
        .map(|f| format!("{}: {}", f.input, f.error))
        .collect();
    if result.cancelled && failed.is_empty() {
        return Ok(Outcome::PartialFailure);
    }
    super::report_failures(&failed)
}
