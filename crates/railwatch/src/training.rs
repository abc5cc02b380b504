//! Training everything a [`Model`] holds from one labelled data set.
//!
//! [`train`] decodes the training images once, then
//! 1. trains the detectors asked for (linear SVM with cross-validated C and
//!    threshold; boosted cascade with per-stage negative mining), on the
//!    labelled images plus any images known to hold no post
//!    ([`TrainOptions::negative_images`]), and lets them also search every
//!    frame for posts taller than the training ones
//!    ([`TrainOptions::tallest_post_frame_share`]);
//! 2. finds the floor lines of every training image and fits the floor
//!    filter's tolerance to the labelled posts' feet;
//! 3. fits the spacing mixture to the gaps between neighbouring labelled posts
//!    on each floor, then tunes its threshold and score weight on the
//!    detections the trained detector makes on the training images: for a
//!    detector with a second stage, those its second stage's cross-validation
//!    scored with trees fitted without each image
//!    ([`RescoreReport::out_of_fold`](railwatch_detect::rescore::RescoreReport::out_of_fold)),
//!    because the final trees score their own training images far better than
//!    new ones.
//!
//! The algorithms live in their crates; this module only sequences them and
//! records what each reported in [`TrainingRecord`](crate::model::TrainingRecord).

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use railwatch_core::image_io::{self, DecodeLimits};
use railwatch_core::{BBox, Dataset, DetectorKind, FloorLine, LabelledImage, Progress};
use railwatch_floors::{FloorAnalysis, FloorParams};

use crate::inputs::Failure;
use crate::model::Model;

/// `hog` with its blocks holding `features`: for Felzenszwalb features, 18
/// signed bins and 3-cell blocks on the same cells (and the same pyramid
/// levels with half-size cells).
fn with_features(
    hog: railwatch_detect::hog::HogParams,
    features: railwatch_detect::hog::HogFeatures,
) -> railwatch_detect::hog::HogParams {
    use railwatch_detect::hog::{HogFeatures, HogParams};
    match features {
        HogFeatures::DalalTriggs => hog,
        HogFeatures::Felzenszwalb => HogParams {
            half_cells_from: hog.half_cells_from,
            ..HogParams::felzenszwalb(hog.cell)
        },
    }
}

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Detectors to train.
    pub detectors: Vec<DetectorKind>,
    /// Cross-validation folds (by image).
    pub folds: usize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Templates of the SVM's mixture by view (1: a single template).
    pub svm_components: usize,
    /// Pyramid levels per octave of both detectors' derived pyramids.
    pub scales_per_octave: usize,
    /// Train the detectors' second stage (see `railwatch_detect::rescore`).
    pub second_stage: bool,
    /// Blurred, hazy and noisy copies of every positive (see
    /// `railwatch_detect::augment`), for both detectors.
    pub degraded_copies: usize,
    /// The cascade's second stage rescores the windows that reach its last
    /// `cascade_candidate_depth + 1` stages (see
    /// `railwatch_cascade::CascadeTrainConfig::calibration_depth`).
    pub cascade_candidate_depth: usize,
    /// Fraction of the images whose posts only set the cascade's stage
    /// thresholds (see
    /// `railwatch_cascade::CascadeTrainConfig::stage_holdout_fraction`).
    pub cascade_stage_holdout: f64,
    /// Block projections as cascade features (see
    /// `railwatch_cascade::CascadeTrainConfig::block_projections`).
    pub cascade_block_projections: bool,
    /// Camera focal length in pixels, when known.
    pub focal_px: Option<f32>,
    /// What both detectors' HOG blocks hold (see
    /// `railwatch_detect::hog::HogFeatures`); Felzenszwalb features take
    /// 18 signed bins and 3-cell blocks on the detectors' own cells.
    pub hog_features: railwatch_detect::hog::HogFeatures,
    /// Cells added on every side of both detectors' windows; `None` keeps
    /// each detector's own default (see `window_margin` in
    /// `railwatch_cascade::CascadeTrainConfig` and
    /// `railwatch_detect::SvmTrainConfig`).
    pub window_margin: Option<usize>,
    /// Image decoding limits.
    pub limits: DecodeLimits,
    /// Images known to hold no unprotected edge (finished facades, fully
    /// guarded floors): the open spans the spacing stage finds in them are
    /// negative examples for the unprotected-edge classifier.
    pub enclosed_images: Vec<PathBuf>,
    /// Images known to hold no post: all their windows are negatives for
    /// the detectors (not used by the floors or spacing models).
    pub negative_images: Vec<PathBuf>,
    /// The trained detectors also search every frame for posts up to this
    /// share of its height, beyond the training posts' heights (see
    /// [`Model::search_tall_posts`]; 0 leaves them at the training heights).
    pub tallest_post_frame_share: f32,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            detectors: vec![DetectorKind::Cascade, DetectorKind::Svm],
            folds: 3,
            seed: 1,
            svm_components: railwatch_detect::SvmTrainConfig::default().components,
            scales_per_octave: railwatch_detect::SvmTrainConfig::default().scales_per_octave,
            second_stage: railwatch_detect::SvmTrainConfig::default().rescore.enabled,
            degraded_copies: railwatch_detect::SvmTrainConfig::default()
                .samples
                .photometric
                .copies,
            cascade_candidate_depth: railwatch_cascade::CascadeTrainConfig::default()
                .calibration_depth,
            cascade_stage_holdout: railwatch_cascade::CascadeTrainConfig::default()
                .stage_holdout_fraction,
            cascade_block_projections: railwatch_cascade::CascadeTrainConfig::default()
                .block_projections,
            focal_px: None,
            hog_features: railwatch_detect::hog::HogFeatures::DalalTriggs,
            window_margin: None,
            limits: DecodeLimits::default(),
            enclosed_images: Vec::new(),
            negative_images: Vec::new(),
            tallest_post_frame_share: railwatch_detect::PyramidConfig::TALLEST_POST_FRAME_SHARE,
        }
    }
}

/// Why training could not produce a model.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{data}: no usable training images ({failed} failed to load)")]
    NoImages { data: String, failed: usize },
    #[error("{data}: no labelled posts to train on")]
    NoPosts { data: String },
    #[error("svm training failed: {0}")]
    Svm(String),
    #[error("cascade training failed: {0}")]
    Cascade(String),
    #[error("spacing model: {0}")]
    Spacing(String),
}

/// A trained model and the training images that could not be used.
#[derive(Debug)]
pub struct TrainOutput {
    pub model: Model,
    pub failures: Vec<Failure>,
}

/// Decodes every image of `ds` with its boxes; images that fail are listed, not fatal.
pub fn load_labelled(
    ds: &Dataset,
    limits: &DecodeLimits,
    progress: &dyn Progress,
) -> (Vec<LabelledImage>, Vec<Failure>) {
    progress.start("loading images", ds.images.len() as u64);
    let loaded: Vec<Result<LabelledImage, Failure>> = ds
        .images
        .par_iter()
        .map(|rec| {
            let path = ds.image_path(rec);
            let r = image_io::load_rgb(&path, limits)
                .map_err(|e| Failure::new(&path, e))
                .map(|image| {
                    let (posts, ignored) = ds.boxes_of(rec.id);
                    LabelledImage {
                        image_id: rec.id,
                        image,
                        posts,
                        ignored,
                    }
                });
            progress.inc(1);
            r
        })
        .collect();
    progress.finish();
    split_loaded(loaded)
}

/// The images that loaded and the failures, each in input order.
fn split_loaded(loaded: Vec<Result<LabelledImage, Failure>>) -> (Vec<LabelledImage>, Vec<Failure>) {
    let mut images = Vec::new();
    let mut failures = Vec::new();
    for r in loaded {
        match r {
            Ok(i) => images.push(i),
            Err(f) => failures.push(f),
        }
    }
    (images, failures)
}

/// Decodes the images of `paths` (files, folders or COCO files, as
/// [`crate::inputs::expand`] reads them) as labelled images without posts,
/// with ids counting down from `last_id` (ids no data set uses); what cannot
/// be read, and videos, are returned as failures. `what` names the images in
/// the failure of a video ("enclosed images").
fn load_unlabelled(
    paths: &[PathBuf],
    limits: &DecodeLimits,
    last_id: u64,
    what: &str,
) -> (Vec<LabelledImage>, Vec<Failure>) {
    let expanded = crate::inputs::expand(paths, None);
    let mut failures = expanded.failures;
    let mut files = Vec::new();
    for input in expanded.inputs {
        match input {
            crate::inputs::Input::Image { path, .. } => files.push(path),
            crate::inputs::Input::Video { path } => failures.push(Failure::new(
                &path,
                format!("a video is not read as {what}: extract its frames with `railwatch keyframes` first"),
            )),
        }
    }
    let loaded: Vec<Result<LabelledImage, Failure>> = files
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            let image = image_io::load_rgb(f, limits).map_err(|e| Failure::new(f, e))?;
            Ok(LabelledImage {
                image_id: last_id - k as u64,
                image,
                posts: Vec::new(),
                ignored: Vec::new(),
            })
        })
        .collect();
    let (images, unreadable) = split_loaded(loaded);
    failures.extend(unreadable);
    (images, failures)
}

/// Ids of enclosed images count down from here, those of negative images
/// from [`NEGATIVE_IDS`]: no data set numbers its images this high.
const ENCLOSED_IDS: u64 = u64::MAX;
/// See [`ENCLOSED_IDS`].
const NEGATIVE_IDS: u64 = u64::MAX / 2;

/// Trains a model; see the module documentation.
///
/// # Errors
/// [`TrainError`] when nothing can be trained (no images, no posts) or a part fails.
pub fn train(
    ds: &Dataset,
    data_path: &Path,
    opts: &TrainOptions,
    progress: &dyn Progress,
) -> Result<TrainOutput, TrainError> {
    let data = data_path.display().to_string();
    let (images, mut failures) = load_labelled(ds, &opts.limits, progress);
    if images.is_empty() {
        return Err(TrainError::NoImages {
            data,
            failed: failures.len(),
        });
    }
    let n_posts: usize = images.iter().map(|i| i.posts.len()).sum();
    if n_posts == 0 {
        return Err(TrainError::NoPosts { data });
    }
    let mut floor_params = FloorParams::default();

    // Floors first: they are cheap and the spacing stage needs them.
    let t = Instant::now();
    progress.start("finding floors", images.len() as u64);
    let analyze = |li: &LabelledImage| {
        let a = railwatch_floors::analyze(&li.image, &floor_params, opts.focal_px).unwrap_or_else(
            |e| {
                tracing::warn!("image {}: floor analysis failed: {e}", li.image_id);
                FloorAnalysis::default()
            },
        );
        progress.inc(1);
        a
    };
    let analyses: Vec<FloorAnalysis> = images.par_iter().map(analyze).collect();
    progress.finish();
    let (enclosed, enclosed_failures) = load_unlabelled(
        &opts.enclosed_images,
        &opts.limits,
        ENCLOSED_IDS,
        "enclosed images",
    );
    failures.extend(enclosed_failures);
    progress.start(
        "finding floors on the enclosed images",
        enclosed.len() as u64,
    );
    let enclosed_analyses: Vec<FloorAnalysis> = enclosed.par_iter().map(analyze).collect();
    progress.finish();
    let samples: Vec<(Vec<FloorLine>, Vec<BBox>)> = analyses
        .iter()
        .zip(&images)
        .map(|(a, li)| (a.floors.clone(), li.posts.clone()))
        .collect();
    let tolerance = railwatch_floors::fit_tolerance(&samples);
    progress.message(&format!(
        "floor filter tolerance: {:.3} x box height + {:.1} px (drops {:.1} % of training posts)",
        tolerance.k,
        tolerance.c,
        100.0 * tolerance.loss(&samples)
    ));
    floor_params.tolerance = tolerance;
    let floors_s = t.elapsed().as_secs_f64();

    let (negatives, negative_failures) = load_unlabelled(
        &opts.negative_images,
        &opts.limits,
        NEGATIVE_IDS,
        "negative images",
    );
    failures.extend(negative_failures);
    if !negatives.is_empty() {
        progress.message(&format!(
            "{} images without posts: negatives for the detectors",
            negatives.len()
        ));
    }
    // The detectors learn from the labelled images and the post-free ones;
    // floors and spacing from the labelled ones only.
    let detector_images: Cow<'_, [LabelledImage]> = if negatives.is_empty() {
        Cow::Borrowed(&images)
    } else {
        Cow::Owned(images.iter().cloned().chain(negatives).collect())
    };

    let mut model = Model::new(floor_params);
    let rec = &mut model.training;
    rec.data = data;
    rec.images = images.len();
    rec.posts = n_posts;
    rec.seed = opts.seed;
    rec.folds = opts.folds;
    rec.frame_height = {
        let mut h: Vec<u32> = images.iter().map(|li| li.image.height()).collect();
        h.sort_unstable();
        h.get(h.len() / 2).copied()
    };
    rec.seconds.insert("floors".into(), floors_s.into());

    // Per detector with a second stage: its out-of-fold candidates of the
    // labelled images, for tuning the spacing stage.
    let mut out_of_fold = Vec::new();
    if opts.detectors.contains(&DetectorKind::Svm) {
        let t = Instant::now();
        let mut cfg = railwatch_detect::SvmTrainConfig {
            folds: opts.folds,
            components: opts.svm_components,
            scales_per_octave: opts.scales_per_octave,
            ..Default::default()
        };
        cfg.samples.seed = opts.seed;
        cfg.samples.photometric.copies = opts.degraded_copies;
        cfg.rescore.enabled = opts.second_stage;
        cfg.hog = with_features(cfg.hog, opts.hog_features);
        cfg.window_margin = opts.window_margin.unwrap_or(cfg.window_margin);
        let (svm, mut report) = railwatch_detect::train_svm(&detector_images, &cfg, progress)
            .map_err(|e| TrainError::Svm(e.to_string()))?;
        out_of_fold.push((
            DetectorKind::Svm,
            take_out_of_fold(&mut report.rescore, images.len()),
        ));
        model
            .training
            .seconds
            .insert("svm".into(), t.elapsed().as_secs_f64().into());
        model.training.reports.insert(
            "svm".into(),
            serde_json::to_value(&report).unwrap_or_default(),
        );
        model.svm = Some(svm);
    }
    if opts.detectors.contains(&DetectorKind::Cascade) {
        let t = Instant::now();
        let mut cfg = railwatch_cascade::CascadeTrainConfig::default();
        cfg.rescore.enabled = opts.second_stage;
        cfg.samples.seed = opts.seed;
        cfg.samples.photometric.copies = opts.degraded_copies;
        cfg.calibration_depth = opts.cascade_candidate_depth;
        cfg.stage_holdout_fraction = opts.cascade_stage_holdout;
        cfg.block_projections = opts.cascade_block_projections;
        cfg.scales_per_octave = opts.scales_per_octave;
        cfg.hog = with_features(cfg.hog, opts.hog_features);
        cfg.window_margin = opts.window_margin.unwrap_or(cfg.window_margin);
        let (cascade, mut report) =
            railwatch_cascade::train_cascade(&detector_images, &cfg, progress)
                .map_err(|e| TrainError::Cascade(e.to_string()))?;
        out_of_fold.push((
            DetectorKind::Cascade,
            take_out_of_fold(&mut report.rescore, images.len()),
        ));
        model
            .training
            .seconds
            .insert("cascade".into(), t.elapsed().as_secs_f64().into());
        model.training.reports.insert(
            "cascade".into(),
            serde_json::to_value(&report).unwrap_or_default(),
        );
        model.cascade = Some(cascade);
    }

    model.search_tall_posts(opts.tallest_post_frame_share);
    let t = Instant::now();
    let known = out_of_fold
        .into_iter()
        .filter_map(|(kind, all)| {
            crate::spacing_stage::DetectorRun::from_candidates(&model, kind, all?)
        })
        .collect();
    let spacing = crate::spacing_stage::fit_spacing(
        ds,
        &images,
        &analyses,
        &model,
        known,
        (enclosed, enclosed_analyses),
        progress,
    )
    .map_err(TrainError::Spacing)?;
    model
        .training
        .seconds
        .insert("spacing".into(), t.elapsed().as_secs_f64().into());
    model.spacing = Some(spacing);
    model.training.created_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    Ok(TrainOutput { model, failures })
}

/// A second stage's out-of-fold candidates of the first `n` training images
/// (the labelled ones; post-free images follow them), taken out of its
/// report; `None` without a second stage or when they do not cover them.
fn take_out_of_fold(
    report: &mut Option<railwatch_detect::rescore::RescoreReport>,
    n: usize,
) -> Option<Vec<Vec<railwatch_core::Detection>>> {
    let mut all = std::mem::take(&mut report.as_mut()?.out_of_fold);
    (all.len() >= n).then(|| {
        all.truncate(n);
        all
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::{BBox, Detection};
    use railwatch_detect::rescore::RescoreReport;

    fn report(images: usize) -> Option<RescoreReport> {
        let det = Detection::new(BBox::new(1.0, 2.0, 3.0, 4.0), 0.5, DetectorKind::Cascade);
        Some(RescoreReport {
            candidates: images,
            positive_candidates: images,
            cv_f1: 1.0,
            cv_precision: 1.0,
            cv_recall: 1.0,
            first_stage_f1: 0.5,
            threshold: 0.0,
            used: true,
            out_of_fold: vec![vec![det]; images],
        })
    }

    #[test]
    fn out_of_fold_candidates_cover_the_labelled_images_only() {
        // Two labelled images, then a post-free one.
        let mut r = report(3);
        let oof = take_out_of_fold(&mut r, 2).unwrap();
        assert_eq!(oof.len(), 2);
        // Taken out of the report, not copied.
        assert!(r.unwrap().out_of_fold.is_empty());
        // Too few to cover the labelled images, or no second stage: none.
        assert!(take_out_of_fold(&mut report(1), 2).is_none());
        assert!(take_out_of_fold(&mut None, 2).is_none());
    }
}
