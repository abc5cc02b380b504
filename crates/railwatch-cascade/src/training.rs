//! `train_cascade`: from labelled images to a [`CascadeDetector`] with its
//! operating threshold.
//!
//! 1. The window shape comes from the posts' median aspect, the pyramid's
//!    scale range from their heights (both can be fixed in the config).
//! 2. Positives: every post cut out exactly, mirrored and jittered
//!    (`railwatch_detect::mining::positive_samples`).
//! 3. Stages: [`crate::train::train_stages`] with negatives mined afresh per
//!    stage from the training images' pyramids ([`PyramidNegatives`]).
//! 4. Operating point: windows that reach the last few stages are detected on
//!    the calibration images (a held-out fold, or the training images when the
//!    fold is empty) and the score threshold maximising strict F1 is kept
//!    (`railwatch_data::eval::best_threshold`).
//! 5. Unless switched off, the second stage (`railwatch_detect::rescore`)
//!    is trained on those candidate windows of every image and kept when it
//!    beats the cascade's own scores.
//!
//! This module does not read files; the caller decodes the images.

use std::borrow::Cow;
use std::time::Instant;

use railwatch_core::{BBox, LabelledImage, Progress};
use railwatch_data::eval::{best_threshold, ImageEval};
use railwatch_detect::hog::HogParams;
use railwatch_detect::mining::{positive_samples, SampleConfig};
use railwatch_detect::nms::{nms, NmsConfig};
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig};
use railwatch_detect::regress::{fit_box_regressor, RegressConfig};
use railwatch_detect::rescore::{train_rescorer, RescoreConfig, RescoreReport};
use railwatch_detect::window::WindowShape;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::detector::CascadeDetector;
use crate::error::CascadeError;
use crate::mining::{NegativeRule, PyramidKeeping, PyramidNegatives};
use crate::projection::BlockLayout;
use crate::stage::StageConfig;
use crate::train::{train_stages, StageLoopConfig, StagesReport};

/// Everything `train_cascade` needs besides the images. Stored with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CascadeTrainConfig {
    /// HOG parameters of the features.
    pub hog: HogParams,
    /// Detection window height in cells (when `window` is not given).
    pub window_cells_h: usize,
    /// Cells between the post box and the window's top and bottom.
    pub window_context: f32,
    /// Cells added on every side of the window chosen from
    /// `window_cells_h` and `window_context` (see
    /// [`WindowShape::with_margin`]): more of the post's surroundings.
    pub window_margin: usize,
    /// A fixed window instead of one derived from the posts.
    pub window: Option<WindowShape>,
    /// A fixed scale range instead of one derived from the post heights.
    pub pyramid: Option<PyramidConfig>,
    /// Pyramid levels per octave when the range is derived.
    pub scales_per_octave: usize,
    /// Upper bound of a derived scale range: posts so small that they would
    /// need larger levels are not searched (a level costs the square of its
    /// scale in windows scored and grid memory).
    pub max_scale_cap: f32,
    /// A derived pyramid covers the post heights up to the complement of
    /// this quantile (0: up to the tallest post, plus the slack of
    /// `PyramidConfig::for_object_heights`).
    pub height_quantile: f32,
    /// ... and down to this quantile (0: down to the shortest post, which
    /// needs the largest and slowest levels).
    pub min_height_quantile: f32,
    /// Positive sampling (mirrors, jitter, smallest post) and the negative-box rule.
    pub samples: SampleConfig,
    /// Which windows may be negatives (IoU rule plus post-column exclusion).
    pub negatives: NegativeRule,
    /// Fraction of the training images (every k-th, counted from the first)
    /// whose posts the stages' learners are not fitted on: they only lower
    /// each stage's threshold until the stage also keeps its hit rate on
    /// them, so that the stages keep the posts of scenes they have not seen
    /// (see [`crate::stage`]). Their windows are still negatives, and every
    /// later step (box regression, threshold, second stage) uses all images.
    /// 0 fits and thresholds on every image's posts.
    pub stage_holdout_fraction: f64,
    /// The stage loop: MATLAB's NumCascadeStages 20, FalseAlarmRate 0.5,
    /// NegativeSamplesFactor 2, but TruePositiveRate 0.99 (MATLAB: 0.995).
    pub stages: StageLoopConfig,
    /// Non-maximum suppression of the trained detector.
    pub nms: NmsConfig,
    /// Fraction of the images (every k-th) held out to choose the score
    /// threshold; 0 chooses it on the training images.
    pub calibration_fraction: f64,
    /// IoU of the strict matching used to choose the threshold.
    pub calibration_iou: f32,
    /// Windows rejected by at most this many of the last stages are candidates
    /// when choosing the threshold (0: only windows passing every stage).
    pub calibration_depth: usize,
    /// Keep the training pyramids in memory between stages (much faster than
    /// rebuilding them every round).
    pub cache_pyramids: bool,
    /// Of the kept pyramids, whole ones (cells and blocks: five times the
    /// cells) are kept up to this many bytes; the other images keep their
    /// cell histograms only (about 48 MB per 1080p image with the default
    /// window), and their blocks are normalised again when a round scans
    /// them. After a few stages each image keeps only its alive windows'
    /// descriptors anyway (see [`crate::mining`]). Changes the training time
    /// and memory only, never the cascade.
    pub full_pyramid_bytes: usize,
    /// Bounding-box regression, fitted on the training images (not the
    /// calibration fold) before the threshold is chosen.
    pub regress: RegressConfig,
    /// The second stage that rescores the cascade's candidates (windows
    /// reaching the last `calibration_depth + 1` stages; the margin is not used).
    pub rescore: RescoreConfig,
    /// Offer each stage's trees block projections as features besides
    /// single HOG values (see [`crate::projection`]). Off: on the d50m
    /// draws of seeds 15 and 17 the cascade's strict F1 on four unseen sets
    /// rose by 0.004 on average (-0.002 to +0.011), its training took 2.2x
    /// as long and its window scoring 9.7x (a projection is a dot product of
    /// 36 or 72 values, and the first stage's trees chose them for 12 of
    /// their 15 splits).
    pub block_projections: bool,
}

impl Default for CascadeTrainConfig {
    fn default() -> Self {
        Self {
            // 4-px cells and a 12-cell window (10 cells of post): the window
            // grid steps a tenth of the post height, about one post width, so
            // thin posts are placed well enough for IoU 0.5. On synthetic
            // scenes (cascade_eval --train 16 --test 8, 1080p) held-out strict
            // F1 rose from 0.25 (8-px cells, 8-cell window) to 0.34.
            hog: HogParams {
                cell: 4,
                // As the SVM's (see `SvmTrainConfig::default`).
                half_cells_from: Some(1.0),
                ..HogParams::default()
            },
            window_cells_h: 12,
            // One cell of context (a 10-cell post). Two (an 8-cell post, as
            // the SVM's window) tied on cascade_eval --train 24 --test 10
            // (strict F1 0.376 vs 0.378, detection 988 vs 827 ms) but lost on
            // `railwatch eval` with 30 training scenes (seed 11): 0.453 ->
            // 0.439 on the default style, 0.312 -> 0.268 on the hard style.
            window_context: 1.0,
            // One cell more on every side (6 x 14 cells around the same
            // 10-cell post): trained on 50 mixed-style scenes (three draws),
            // strict F1 on four unseen sets (means, default / hard style)
            // 0.690 / 0.562 -> 0.708 / 0.591, the full pipeline 0.700 /
            // 0.575 -> 0.716 / 0.607, and false posts on 75 real frames of
            // finished facades 231 -> 190, for about the same time per frame
            // (session 23).
            window_margin: 1,
            window: None,
            pyramid: None,
            scales_per_octave: 4,
            max_scale_cap: 2.0,
            height_quantile: 0.01,
            min_height_quantile: PyramidConfig::MIN_HEIGHT_QUANTILE,
            samples: SampleConfig::default(),
            negatives: NegativeRule::default(),
            // Per-stage hit rate 0.99 instead of MATLAB's 0.995: stages need
            // fewer learners (training 216 -> 116 s, detection faster) and the
            // calibration-fold F1 rose 0.34 -> 0.36 (held-out test F1 0.34 ->
            // 0.33, within the noise of 8 images) on cascade_eval --train 16 --test 8.
            stages: StageLoopConfig {
                stage: StageConfig {
                    true_positive_rate: 0.99,
                    ..StageConfig::default()
                },
                ..StageLoopConfig::default()
            },
            stage_holdout_fraction: 0.0,
            nms: NmsConfig::default(),
            // 0.2 before: the stages then learnt from 24 of the 30 d1080 scenes.
            // With all 30 (and the second stage choosing the operating point
            // as before), strict F1 on the 10 default / 10 hard-style test
            // scenes went 0.583 -> 0.616 and 0.430 -> 0.456.
            calibration_fraction: 0.0,
            calibration_iou: 0.5,
            calibration_depth: 2,
            cache_pyramids: true,
            // 50 1080p scenes, whole pyramids for all (13.5 GB peak) against
            // none (6.2 GB): 107.2 and 108.8 s of cascade training.
            full_pyramid_bytes: 0,
            regress: RegressConfig::default(),
            // The SVM's trees (150 of depth 4), also for many candidates.
            // `RescoreConfig::larger` with 250 trees of depth 6 from 50 000
            // candidates raised the cascade's strict F1 on unseen synthetic
            // scenes (three 50-scene training draws, four test sets: 11 of
            // 12 up, mean +0.009, AP +0.022), but its false posts on the 75
            // real frames of finished facades went 33 -> 59: the larger
            // trees learn more of what only our renderer draws, and a false
            // post on an open edge hides it.
            rescore: RescoreConfig::default(),
            block_projections: false,
        }
    }
}

/// The record of a `train_cascade` run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CascadeReport {
    /// Per-stage figures and why training stopped.
    pub stages: StagesReport,
    pub train_images: usize,
    pub calibration_images: usize,
    /// Positive windows (with mirrors and jitter).
    pub positives: usize,
    /// Posts that gave no positive (too small, or window leaving the image).
    pub skipped_posts: usize,
    pub window: WindowShape,
    pub pyramid: PyramidConfig,
    /// The chosen operating threshold.
    pub score_threshold: f32,
    /// Strict precision, recall and F1 at that threshold on the calibration images.
    pub calibration_precision: f64,
    pub calibration_recall: f64,
    pub calibration_f1: f64,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// The second stage's training (`None` when it is switched off).
    #[serde(default)]
    pub rescore: Option<RescoreReport>,
}

/// Trains a boosted HOG cascade on labelled images and chooses its operating point.
///
/// Progress goes to `progress`: one step per stage, a message per stage with
/// its hit rate and false-alarm rate, the stop reason, and the threshold chosen.
///
/// # Errors
/// [`CascadeError::NoPositives`] when no image has a usable post,
/// [`CascadeError::Config`] for an invalid configuration, and the stage
/// loop's errors (see [`train_stages`]).
pub fn train_cascade(
    images: &[LabelledImage],
    cfg: &CascadeTrainConfig,
    progress: &dyn Progress,
) -> Result<(CascadeDetector, CascadeReport), CascadeError> {
    let t0 = Instant::now();
    if let Some(why) = cfg.hog.problem() {
        return Err(CascadeError::Config(format!(
            "invalid HOG parameters: {why}"
        )));
    }
    if !(0.0..0.9).contains(&cfg.stage_holdout_fraction) {
        return Err(CascadeError::Config(format!(
            "stage_holdout_fraction {} outside [0, 0.9)",
            cfg.stage_holdout_fraction
        )));
    }
    if !(0.0..0.9).contains(&cfg.calibration_fraction) {
        return Err(CascadeError::Config(format!(
            "calibration_fraction {} outside [0, 0.9)",
            cfg.calibration_fraction
        )));
    }
    let (train, calib) = split_off(
        images,
        calibration_fold(images.len(), cfg.calibration_fraction),
    );
    let posts: Vec<BBox> = train
        .iter()
        .flat_map(|li| li.posts.iter().copied())
        .filter(|b| b.is_valid() && b.h >= cfg.samples.min_post_height)
        .collect();
    if posts.is_empty() {
        return Err(CascadeError::NoPositives);
    }
    let window = match cfg.window {
        Some(w) => w,
        None => WindowShape::from_boxes(&posts, cfg.window_cells_h, cfg.window_context)
            .map(|w| w.with_margin(cfg.window_margin).for_blocks(&cfg.hog))
            .ok_or_else(|| {
                CascadeError::Config(format!(
                    "no window of {} cells with {} cells of context fits the posts",
                    cfg.window_cells_h, cfg.window_context
                ))
            })?,
    };
    if !window.is_valid(&cfg.hog) {
        return Err(CascadeError::Config(format!(
            "window {window:?} does not fit HOG parameters {:?}",
            cfg.hog
        )));
    }
    let pyramid = match cfg.pyramid {
        Some(p) => p,
        None => {
            let (lo, hi) = PyramidConfig::height_range(
                posts.iter().map(|b| b.h),
                cfg.min_height_quantile,
                cfg.height_quantile,
            );
            let mut p = PyramidConfig::for_object_heights(
                window.object_height_px(cfg.hog.cell),
                lo,
                hi,
                cfg.scales_per_octave,
            );
            if cfg.max_scale_cap.is_finite() && cfg.max_scale_cap > 0.0 {
                p.max_scale = p.max_scale.min(cfg.max_scale_cap);
                p.min_scale = p.min_scale.min(p.max_scale);
            }
            p
        }
    };
    if !pyramid.is_valid() {
        return Err(CascadeError::Config(format!("invalid pyramid {pyramid:?}")));
    }
    progress.message(&format!(
        "cascade: {} training images, {} calibration images, window {}x{} cells, scales {:.3}..{:.3}",
        train.len(),
        calib.len(),
        window.cells_w,
        window.cells_h,
        pyramid.min_scale,
        pyramid.max_scale
    ));

    // The posts of every k-th training image only set the stage thresholds.
    let (fit_images, holdout_images) = split_off(
        &train,
        every_kth(train.len(), cfg.stage_holdout_fraction, true),
    );
    let (pos, skipped_posts) = positive_samples(&fit_images, &cfg.hog, &window, &cfg.samples);
    let n_features = window.descriptor_len(&cfg.hog);
    let positives: Vec<Vec<f32>> = (0..pos.len()).map(|i| pos.row(i).to_vec()).collect();
    drop(pos);
    if positives.is_empty() {
        return Err(CascadeError::NoPositives);
    }
    let (held, held_skipped) = positive_samples(&holdout_images, &cfg.hog, &window, &cfg.samples);
    let holdout: Vec<Vec<f32>> = (0..held.len()).map(|i| held.row(i).to_vec()).collect();
    drop(held);
    drop(fit_images);
    drop(holdout_images);
    progress.message(&format!(
        "cascade: {} positive windows, {} held out for the stage thresholds ({} posts skipped)",
        positives.len(),
        holdout.len(),
        skipped_posts + held_skipped
    ));

    let mut source = PyramidNegatives::new(
        &train,
        cfg.hog,
        pyramid,
        window,
        cfg.negatives,
        PyramidKeeping {
            cache: cfg.cache_pyramids,
            full_bytes: cfg.full_pyramid_bytes,
        },
    );
    let (full, cells, _) = source.kept();
    progress.message(&format!(
        "cascade: {full} training pyramids kept whole, {cells} as cell histograms ({:.1} GB)",
        source.kept_bytes() as f64 / 1e9
    ));
    let mut loop_cfg = cfg.stages;
    if cfg.block_projections {
        loop_cfg.block_projections = Some(BlockLayout {
            block_len: cfg.hog.block_len(),
            blocks_w: window.blocks_w(&cfg.hog),
            blocks_h: window.blocks_h(&cfg.hog),
        });
    }
    let (cascade, stages) = train_stages(
        &positives,
        &holdout,
        n_features,
        &mut source,
        &loop_cfg,
        progress,
    )?;
    let mut det = CascadeDetector {
        hog: cfg.hog,
        window,
        pyramid,
        nms: cfg.nms,
        score_threshold: cascade.accept_score(),
        cascade,
        subcell_refine: true,
        regressor: fit_box_regressor(&train, &cfg.hog, &window, &cfg.regress),
        rescorer: None,
    };

    // Operating point.
    let min_score = det.cascade.len().saturating_sub(1 + cfg.calibration_depth) as f32;
    drop(source);
    // Every image's windows reaching the last few stages, from one pyramid
    // each: the calibration fold's (without one, the training images') after
    // NMS choose the threshold, and all of them are the second stage's
    // candidates (the training images in-sample, see `CandidateSource`).
    progress.start("cascade threshold", 0);
    let windows: Vec<Vec<railwatch_core::Detection>> = images
        .par_iter()
        .map(|li| {
            let pyr = FeaturePyramid::build(&li.image, &det.hog, &det.pyramid);
            det.raw_windows(&pyr, min_score)
        })
        .collect();
    let in_calib = calibration_fold(images.len(), cfg.calibration_fraction);
    let evals: Vec<ImageEval> = images
        .iter()
        .zip(&windows)
        .enumerate()
        .filter(|(i, _)| calib.is_empty() || in_calib(*i))
        .map(|(_, (li, w))| image_eval(li, nms(w.clone(), &det.nms)))
        .collect();
    let (threshold, metrics) = best_threshold(&evals, cfg.calibration_iou);
    let any_tp = metrics.strict.tp > 0;
    if any_tp {
        det.score_threshold = threshold.max(min_score);
    }
    let mut rescore = None;
    if cfg.rescore.enabled {
        progress.start("second stage", 0);
        let (r, rep) = train_rescorer(
            images,
            &windows,
            &det.nms,
            min_score,
            &cfg.rescore,
            cfg.calibration_iou,
        );
        progress.finish();
        progress.message(&rep.summary("cascade"));
        det.rescorer = r;
        rescore = Some(rep);
    }
    progress.message(&format!(
        "cascade: score threshold {:.4} ({}): strict IoU {} precision {:.3} recall {:.3} F1 {:.3} on {} {} images",
        det.score_threshold,
        if any_tp { "best F1" } else { "no true positive; all stages" },
        cfg.calibration_iou,
        metrics.strict.precision,
        metrics.strict.recall,
        metrics.strict.f1,
        evals.len(),
        if calib.is_empty() { "training" } else { "held-out" }
    ));
    progress.finish();
    det.validate()?;
    let report = CascadeReport {
        stages,
        train_images: train.len(),
        calibration_images: calib.len(),
        positives: positives.len(),
        skipped_posts,
        window,
        pyramid,
        score_threshold: det.score_threshold,
        calibration_precision: metrics.strict.precision,
        calibration_recall: metrics.strict.recall,
        calibration_f1: metrics.strict.f1,
        seconds: t0.elapsed().as_secs_f64(),
        rescore,
    };
    Ok((det, report))
}

/// The evaluation input of one image.
fn image_eval(li: &LabelledImage, dets: Vec<railwatch_core::Detection>) -> ImageEval {
    ImageEval {
        gt: li.posts.clone(),
        ignored: li.ignored.clone(),
        dets: dets.into_iter().map(|d| (d.bbox, d.score)).collect(),
    }
}

/// Whether image `i` of `n` is one of every k-th image (k = round(1 /
/// fraction), at least 2), counted from image `k - 1` (the calibration
/// fold) or, with `from_first`, from image 0 (the stage holdout, so that the
/// two folds differ when their fractions are equal); none for a fraction of
/// 0 or fewer than two images.
fn every_kth(n: usize, fraction: f64, from_first: bool) -> impl Fn(usize) -> bool {
    let k = if fraction <= 0.0 || n < 2 {
        usize::MAX
    } else {
        ((1.0 / fraction).round() as usize).max(2)
    };
    let r = if from_first { 0 } else { k.wrapping_sub(1) };
    move |i| k != usize::MAX && i % k == r
}

/// The calibration fold of `fraction` (see [`every_kth`]).
fn calibration_fold(n: usize, fraction: f64) -> impl Fn(usize) -> bool {
    every_kth(n, fraction, false)
}

/// Splits `images` into those not picked by `picked` and those picked (by
/// index); the first borrows `images` when none is picked.
fn split_off(
    images: &[LabelledImage],
    picked: impl Fn(usize) -> bool,
) -> (Cow<'_, [LabelledImage]>, Vec<LabelledImage>) {
    if !(0..images.len()).any(&picked) {
        return (Cow::Borrowed(images), Vec::new());
    }
    let (mut rest, mut part) = (Vec::new(), Vec::new());
    for (i, li) in images.iter().enumerate() {
        if picked(i) {
            part.push(li.clone());
        } else {
            rest.push(li.clone());
        }
    }
    (Cow::Owned(rest), part)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Rgb, RgbImage};
    use railwatch_core::rng::SplitMix64;
    use railwatch_core::NoProgress;
    use railwatch_detect::{Detector, LevelBuffers};

    /// Textured background, dark vertical posts 5 px wide and 24 px tall on
    /// two rails, plus bright horizontal rails as distractors.
    fn scene(seed: u64) -> LabelledImage {
        let (w, h) = (240u32, 140u32);
        let mut rng = SplitMix64::new(seed);
        let mut img = RgbImage::from_fn(w, h, |x, y| {
            let v = ((x.wrapping_mul(73) ^ y.wrapping_mul(151)) % 50) as u8;
            Rgb([140 + v, 135 + v, 120 + v / 2])
        });
        let mut posts = Vec::new();
        for row in 0..2 {
            let y0 = 20 + row * 64;
            let mut x = 12 + rng.below(10) as u32;
            while x + 8 < w {
                for yy in y0..y0 + 24 {
                    for xx in x..x + 5 {
                        img.put_pixel(xx, yy, Rgb([35, 30, 40]));
                    }
                }
                posts.push(BBox::new(x as f32, y0 as f32, 5.0, 24.0));
                x += 28 + rng.below(12) as u32;
            }
            for xx in 0..w {
                img.put_pixel(xx, y0 + 4, Rgb([230, 230, 220]));
            }
        }
        LabelledImage {
            image_id: seed,
            image: img,
            posts,
            ignored: vec![],
        }
    }

    fn small_config() -> CascadeTrainConfig {
        CascadeTrainConfig {
            hog: HogParams {
                cell: 4,
                ..HogParams::default()
            },
            window_cells_h: 8,
            window_context: 1.0,
            // The small scenes leave little room around their posts.
            window_margin: 0,
            // Every post is 24 px tall, the window's object height: two
            // levels around it (what the derived range was when it also had
            // a slack below the shortest post), not a single one.
            pyramid: Some(PyramidConfig {
                min_scale: 1.0 / 1.1,
                max_scale: 1.0 / 0.9,
                scales_per_octave: 4,
                approx_levels: 0,
                frame_min_scale_px: None,
            }),
            stages: StageLoopConfig {
                num_cascade_stages: 6,
                ..StageLoopConfig::default()
            },
            samples: SampleConfig {
                jitter_copies: 1,
                ..SampleConfig::default()
            },
            ..CascadeTrainConfig::default()
        }
    }

    #[test]
    fn trained_cascade_finds_the_posts_of_an_unseen_scene() {
        let train: Vec<LabelledImage> = (1..=3).map(scene).collect();
        let (det, report) = train_cascade(&train, &small_config(), &NoProgress).unwrap();
        assert!(!det.cascade.is_empty());
        assert_eq!(report.stages.stages.len(), det.cascade.len());
        assert!(
            report.calibration_f1 > 0.8,
            "calibration F1 {}",
            report.calibration_f1
        );
        let test = scene(99);
        let dets = det.detect(&test.image);
        let eval = ImageEval {
            gt: test.posts.clone(),
            ignored: vec![],
            dets: dets.iter().map(|d| (d.bbox, d.score)).collect(),
        };
        let m = railwatch_data::eval::evaluate(&[eval], 0.5);
        assert!(
            m.strict.f1 > 0.8,
            "test F1 {} ({:?})",
            m.strict.f1,
            (m.strict.tp, m.strict.fp, m.strict.fn_)
        );
        assert!(dets.iter().all(|d| d.score >= det.score_threshold));
        // The model survives a JSON round trip with identical detections.
        let back = CascadeDetector::from_json(&serde_json::to_string(&det).unwrap()).unwrap();
        assert_eq!(back.detect(&test.image), dets);
        // Levels built in bands of 8 window rows (a 16 KiB limit; the whole
        // scale-1 level holds 280 KB of blocks) give the same candidates.
        let mut buffers = LevelBuffers::default();
        let whole = det.candidates_banded(&test.image, &mut buffers, usize::MAX);
        let banded = det.candidates_banded(&test.image, &mut buffers, 16 << 10);
        assert!(
            whole.len() >= test.posts.len(),
            "{} candidates",
            whole.len()
        );
        assert_eq!(banded, whole);
    }

    #[test]
    fn levels_for_tall_frames_find_posts_taller_than_any_trained_one() {
        let train: Vec<LabelledImage> = (1..=3).map(scene).collect();
        let (mut det, _) = train_cascade(&train, &small_config(), &NoProgress).unwrap();
        // An unseen scene 2.5 times as large: 60 px posts, beyond the trained
        // levels (posts of 22-27 px).
        let small = scene(99);
        let (w, h) = small.image.dimensions();
        let img = image::imageops::resize(
            &small.image,
            w * 5 / 2,
            h * 5 / 2,
            image::imageops::FilterType::Triangle,
        );
        let gt: Vec<BBox> = small.posts.iter().map(|b| b.scaled(2.5)).collect();
        let f1 = |det: &CascadeDetector| {
            let eval = ImageEval {
                gt: gt.clone(),
                ignored: vec![],
                dets: det.detect(&img).iter().map(|d| (d.bbox, d.score)).collect(),
            };
            railwatch_data::eval::evaluate(&[eval], 0.5).strict.f1
        };
        let before = f1(&det);
        assert!(before < 0.2, "F1 {before} without the tall-frame levels");
        // Levels down to 125 / 350 = 0.36 for this 350 px tall frame: the
        // window's 24 px object height maps posts up to 67 px.
        det.pyramid.frame_min_scale_px = Some(125.0);
        let after = f1(&det);
        assert!(
            after > 0.6,
            "F1 {after} with the tall-frame levels (before: {before})"
        );
    }

    #[test]
    fn mining_from_the_alive_windows_gives_the_cascade_of_full_scans() {
        // With cached pyramids each round evaluates only the new stage on the
        // windows earlier stages accepted; without, every round rescans all.
        let train: Vec<LabelledImage> = (1..=3).map(scene).collect();
        let base = CascadeTrainConfig {
            stages: StageLoopConfig {
                num_cascade_stages: 6,
                target_false_alarm_rate: 0.0,
                ..StageLoopConfig::default()
            },
            ..small_config()
        };
        let cached = train_cascade(&train, &base, &NoProgress).unwrap();
        let cfg = CascadeTrainConfig {
            cache_pyramids: false,
            ..base
        };
        let rescanned = train_cascade(&train, &cfg, &NoProgress).unwrap();
        // Whole pyramids instead of cell histograms: the same again.
        let whole = CascadeTrainConfig {
            full_pyramid_bytes: usize::MAX,
            ..base.clone()
        };
        let whole = train_cascade(&train, &whole, &NoProgress).unwrap();
        assert_eq!(whole.0.cascade, cached.0.cascade);
        // Two stages: the second and the last round (which stops training) mine the alive windows.
        assert!(
            cached.0.cascade.len() >= 2,
            "{} stages",
            cached.0.cascade.len()
        );
        assert_eq!(cached.1.stages.stop, rescanned.1.stages.stop);
        assert_eq!(cached.0.cascade, rescanned.0.cascade);
        let examined = |r: &CascadeReport| -> Vec<(u64, u64)> {
            r.stages
                .stages
                .iter()
                .map(|s| (s.windows_examined, s.windows_passed))
                .collect()
        };
        assert_eq!(examined(&cached.1), examined(&rescanned.1));
        assert_eq!(examined(&whole.1), examined(&cached.1));
    }

    #[test]
    fn every_way_of_keeping_the_pyramids_mines_the_same_negatives() {
        use crate::cascade::Cascade;
        use crate::train::NegativeSource;
        // A trained cascade, and a sequence of cascades to mine for that does
        // not only append stages: the sources must start over.
        let train: Vec<LabelledImage> = (1..=2).map(scene).collect();
        let base = CascadeTrainConfig {
            stages: StageLoopConfig {
                num_cascade_stages: 4,
                target_false_alarm_rate: 0.0,
                ..StageLoopConfig::default()
            },
            ..small_config()
        };
        let trained = train_cascade(&train, &base, &NoProgress).unwrap().0;
        let (window, pyramid, n) = (trained.window, trained.pyramid, trained.cascade.n_features);
        let full = trained.cascade.stages.clone();
        assert!(full.len() >= 2, "{} stages", full.len());
        let prefix = |k: usize| Cascade {
            n_features: n,
            stages: full[..k].to_vec(),
            projections: Vec::new(),
        };
        // After its first stage few windows are left (kept as descriptors);
        // then a first stage that passes everything: all are back.
        let mut changed = prefix(1);
        changed.stages[0].threshold = f32::MIN;
        let sequence = [prefix(0), prefix(1), changed, prefix(1), prefix(full.len())];
        let mine_all = |keep: PyramidKeeping| {
            let mut src =
                PyramidNegatives::new(&train, base.hog, pyramid, window, base.negatives, keep);
            sequence
                .iter()
                .map(|c| {
                    let m = src.mine(c, 50, 3).unwrap();
                    ((m.descriptors, m.examined, m.passed), src.kept().2)
                })
                .unzip::<_, _, Vec<_>, Vec<_>>()
        };
        let (rebuilt, _) = mine_all(PyramidKeeping {
            cache: false,
            full_bytes: 0,
        });
        let (cells, as_windows) = mine_all(PyramidKeeping {
            cache: true,
            full_bytes: 0,
        });
        let (whole, _) = mine_all(PyramidKeeping {
            cache: true,
            full_bytes: usize::MAX,
        });
        // Images went over to their windows' descriptors after the first
        // stage, back to their histograms for the changed one, and over again.
        assert_eq!(as_windows, [0, 2, 0, 2, 2]);
        let passed: Vec<u64> = rebuilt.iter().map(|r| r.2).collect();
        eprintln!("windows passed: {passed:?}");
        assert!(passed[0] > passed[1] && passed[1] > 0, "{passed:?}");
        assert_eq!((passed[2], passed[3]), (passed[0], passed[1]));
        assert_eq!(cells, rebuilt);
        assert_eq!(whole, rebuilt);
    }

    #[test]
    fn images_without_posts_are_an_error() {
        let mut li = scene(1);
        li.posts.clear();
        assert!(matches!(
            train_cascade(&[li], &small_config(), &NoProgress),
            Err(CascadeError::NoPositives)
        ));
    }
}
