//! Training of the linear-SVM post detector.
//!
//! [`train_svm`]:
//! 1. chooses the window from the training boxes (median aspect, fixed
//!    height in cells) unless given, and the pyramid scales from the post
//!    heights (so every post fills the window's object box at some level);
//! 2. cuts aligned positives (plus mirrors and jitter) and random negatives,
//!    and splits the positives by view into [`SvmTrainConfig::components`]
//!    groups (see [`crate::mixture`]), one template each; every template is
//!    trained against all negatives and a window scores the best template;
//! 3. mines hard negatives on all training images with the middle C of the
//!    grid, round after round, until a round brings fewer than
//!    [`SvmTrainConfig::mining_stop_fraction`] new ones (or the round limit);
//! 4. picks C by k-fold cross-validation with folds *by image*: every fold
//!    model detects posts on its held-out images (full pyramid, NMS) and C is
//!    judged by strict-IoU F1 at the best score threshold over all held-out
//!    images, the threshold being chosen the same way and stored;
//! 5. trains the final model on everything with the chosen C;
//! 6. unless [`SvmTrainConfig::rescore`] is off, trains the second stage
//!    ([`crate::rescore`]) on the final model's candidates on the training
//!    images (or, with [`crate::rescore::CandidateSource::HeldOut`], the
//!    chosen C's fold models' held-out detections), and keeps it when it
//!    beats the SVM's own scores on those candidates.
//!
//! Evaluation uses `railwatch_data::eval`. Deterministic for a seed.

use std::collections::HashSet;

use railwatch_core::{Detection, DetectorKind, LabelledImage, Progress};
use railwatch_data::eval::{best_threshold, ImageEval};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cache::PyramidCache;
use crate::error::DetectError;
use crate::hog::HogParams;
use crate::mining::{
    mine_hard_negatives, positive_samples, random_negatives, SampleConfig, WindowSamples,
};
use crate::mixture::{assign_by_slant, descriptor_slant};
use crate::nms::NmsConfig;
use crate::pyramid::PyramidConfig;
use crate::regress::{fit_box_regressor, BoxRegressor, RegressConfig};
use crate::rescore::{train_rescorer, CandidateSource, RescoreConfig, RescoreReport};
use crate::rng::SplitMix64;
use crate::svm::{train, LinearModel, SvmParams};
use crate::svm_detector::{CvScore, SvmComponent, SvmDetector};
use crate::window::{WindowPos, WindowShape};

/// Everything [`train_svm`] can be told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SvmTrainConfig {
    pub hog: HogParams,
    /// The window; `None` chooses it from the training boxes.
    pub window: Option<WindowShape>,
    /// Window height in cells when choosing the window.
    pub window_cells_h: usize,
    /// Cells of context above and below the post when choosing the window.
    pub window_context: f32,
    /// Cells added on every side of the chosen window (see
    /// [`WindowShape::with_margin`]).
    pub window_margin: usize,
    /// The pyramid; `None` derives it from the post heights.
    pub pyramid: Option<PyramidConfig>,
    /// Levels per octave of a derived pyramid.
    pub scales_per_octave: usize,
    /// Largest upsampling of a derived pyramid.
    pub max_upscale: f32,
    /// A derived pyramid covers the post heights up to the complement of
    /// this quantile (0: up to the tallest post; see
    /// [`PyramidConfig::for_object_heights`] for the slack above it).
    pub height_quantile: f32,
    /// ... and down to this quantile (0: down to the shortest post). The
    /// shortest posts cost the most, as they need the largest levels.
    pub min_height_quantile: f32,
    pub samples: SampleConfig,
    /// Solver parameters; `c` is replaced by the cross-validated choice.
    pub svm: SvmParams,
    /// The values of C tried.
    pub c_grid: Vec<f32>,
    /// Cross-validation folds (by image).
    pub folds: usize,
    /// At most this many hard-negative mining rounds.
    pub mining_rounds: usize,
    /// Stop mining when a round adds fewer new hard negatives than this fraction of all negatives.
    pub mining_stop_fraction: f32,
    /// Windows scoring above this margin are hard-negative candidates.
    pub hard_margin: f32,
    /// Held-out detections are collected down to this score for threshold
    /// selection. Greedy NMS never lets a lower window suppress a higher one,
    /// so the detections above any threshold above the floor are the same for
    /// every floor: the floor only has to lie below the thresholds
    /// cross-validation picks (0.12..0.27 on synthetic scenes) and below the
    /// second stage's candidate floor (the threshold minus its margin).
    pub cv_floor: f32,
    pub nms: NmsConfig,
    /// IoU of the strict match used to judge C and the threshold.
    pub iou: f32,
    /// Bounding-box regression (fitted once on all training images and
    /// used by the cross-validation models too, so that C and the
    /// threshold are judged on the boxes the detector will report).
    pub regress: RegressConfig,
    /// Share of the training positives above the operating threshold that
    /// early rejection may lose (see [`SvmDetector::fit_early_reject_with`]).
    pub early_loss: f32,
    /// Templates of the mixture (1: a single template). The positives are
    /// split by view into this many equal groups (see [`crate::mixture`]);
    /// fewer are trained when a group would hold fewer than
    /// [`Self::min_component_positives`].
    pub components: usize,
    /// Smallest number of positive windows a mixture component is trained on.
    pub min_component_positives: usize,
    /// The second stage that rescores the SVM's candidates (see [`crate::rescore`]).
    pub rescore: RescoreConfig,
    /// Bytes of the training images' HOG cell histograms kept between the
    /// passes over them (see [`crate::cache`]); what does not fit is
    /// recomputed. Changes the training time only, never the model.
    pub pyramid_cache_bytes: usize,
}

impl Default for SvmTrainConfig {
    fn default() -> Self {
        Self {
            // Levels above 1x from the image at half the scale with 2-px
            // cells (`HogParams::half_cells_from`). Strict F1 of the SVM /
            // cascade trained on d1080 (tested on d1080, d1080h) and on 30
            // 1280x720 scenes (seed 31, tested on 12): upsampling 0.608 /
            // 0.616, 0.457 / 0.456, 0.611 / 0.630 (means 0.559 / 0.567);
            // from 1x 0.622 / 0.641, 0.463 / 0.468, 0.609 / 0.618 (0.565 /
            // 0.576); from 1.3x 0.556 / 0.566, from 1.5x 0.560 / 0.561 (means).
            // Those were measured before crops upsampled by less than 1e-4
            // took half cells too; with that, the d1080 cascade gives 0.645 /
            // 0.470 (the SVM is unchanged).
            hog: HogParams {
                cell: 4,
                half_cells_from: Some(1.0),
                ..HogParams::default()
            },
            window: None,
            // Measured on synthetic 1080p scenes (examples/train_eval.rs):
            // 10 cells (posts 32 px tall in the window) detect far better
            // than 6 (strict F1 0.50 vs 0.31), at about 3x the cost. Two
            // cells of context (the rail above the post, the slab below)
            // instead of one, same post size: held-out F1 0.569 -> 0.608
            // (default style) and 0.486 -> 0.498 (hard style).
            window_cells_h: 12,
            window_context: 2.0,
            // A cell more on every side, measured as the cascade's (session
            // 23; three draws): strict F1 0.660 / 0.542 -> 0.665 / 0.556, but
            // false posts on 75 real frames of finished facades 242 -> 292
            // and the template twice as long to correlate.
            window_margin: 0,
            pyramid: None,
            scales_per_octave: 4,
            max_upscale: 2.0,
            // 30 synthetic 1080p scenes: posts 21..95 px tall; the 1 % and 99 %
            // quantiles (24.5..94.6 px) shrink the pyramid from 9.8 to 6.9
            // image areas.
            height_quantile: 0.01,
            min_height_quantile: PyramidConfig::MIN_HEIGHT_QUANTILE,
            samples: SampleConfig::default(),
            svm: SvmParams::default(),
            // C = 0.003, the smallest value of the earlier grid 0.003..0.1, won every
            // cross-validation on synthetic scenes: the grid now reaches lower.
            // (A mixture of three templates chose 0.01; a grid shifted to
            // 0.001..0.03 mined with C = 0.01 and lost 0.016 test F1.)
            c_grid: vec![0.0003, 0.001, 0.003, 0.01],
            folds: 3,
            mining_rounds: 3,
            mining_stop_fraction: 0.05,
            hard_margin: -1.0,
            // -1.0 before: the same models on 30 and 50 scenes, and 0.8x the
            // cross-validation detection time.
            cv_floor: -0.6,
            nms: NmsConfig::default(),
            iou: 0.5,
            regress: RegressConfig::default(),
            // No loss: examples/early_reject.rs (railwatch crate) on 10 synthetic
            // 1080p test scenes gave strict F1 0.506 at 0 (0.57x the time of no
            // rejection), 0.508 at 0.03 (0.54x) and 0.497 at 0.1 (0.28x), but on
            // small scenes (the bars test below) 0.03 halved the recall: the
            // positives it gives up are the jittered ones, which stand for the
            // misaligned windows detection actually sees.
            early_loss: 0.0,
            // One template. Three templates by view (measured, docs/MEASUREMENTS.md detector
            // figures) raised held-out strict F1 on 30 synthetic 1080p training
            // scenes from 0.506 to 0.521 (default style) and 0.376 to 0.384
            // (hard style), recall on posts between rails slanting 20-30 degrees
            // 0.17 -> 0.29, at 1.1-1.4x the detector time in alternated
            // one-thread runs; but on the demo's 16 training images at 1280x720
            // (982 posts) they lowered test F1 from 0.539 to 0.469 (CV F1 0.379
            // -> 0.357): a third of a small training set per template is too
            // little. A latent step (each positive moved to its best template,
            // retrained) lowered F1 to about 0.47 / 0.34.
            components: 1,
            min_component_positives: 200,
            rescore: RescoreConfig::default(),
            // 50 1080p scenes hold about 1.5 GiB.
            pyramid_cache_bytes: 3 << 30,
        }
    }
}

/// One hard-negative mining round.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MiningRound {
    /// Hard negatives added (new windows).
    pub added: usize,
    /// False-positive windows above the margin in all images.
    pub false_positives: usize,
    /// Negatives in the training set after the round.
    pub negatives: usize,
}

/// What [`train_svm`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub images: usize,
    pub posts: usize,
    /// Posts not used (too small, or window leaving the image).
    pub skipped_posts: usize,
    /// Positive windows (with mirrors and jitter).
    pub positives: usize,
    pub random_negatives: usize,
    pub hard_negatives: usize,
    pub rounds: Vec<MiningRound>,
    pub window: WindowShape,
    pub pyramid: PyramidConfig,
    /// Cross-validation result per C.
    pub cv: Vec<CvScore>,
    pub chosen_c: f32,
    pub threshold: f32,
    /// Solver passes of the final model (the most of its templates).
    pub final_passes: usize,
    /// Positive windows per template of the mixture (one entry for a single template).
    #[serde(default)]
    pub component_positives: Vec<usize>,
    /// The second stage's training (`None` when it is switched off).
    #[serde(default)]
    pub rescore: Option<RescoreReport>,
}

/// Trains a linear-SVM detector on `images` (see the module documentation).
///
/// # Errors
/// [`DetectError::NoTrainingData`] when there are no images or no usable
/// posts; [`DetectError::InvalidConfig`] for an empty C grid, invalid HOG
/// parameters or an invalid given window/pyramid.
pub fn train_svm(
    images: &[LabelledImage],
    cfg: &SvmTrainConfig,
    progress: &dyn Progress,
) -> Result<(SvmDetector, TrainReport), DetectError> {
    validate_config(cfg)?;
    if images.is_empty() {
        return Err(DetectError::NoTrainingData("no training images".into()));
    }
    let hog = cfg.hog;
    let usable: Vec<_> = images
        .iter()
        .flat_map(|i| i.posts.iter())
        .filter(|b| b.is_valid() && b.h >= cfg.samples.min_post_height)
        .copied()
        .collect();
    if usable.is_empty() {
        return Err(DetectError::NoTrainingData(format!(
            "no post of at least {} px height in {} images",
            cfg.samples.min_post_height,
            images.len()
        )));
    }
    let window = match cfg.window {
        Some(w) => w,
        None => WindowShape::from_boxes(&usable, cfg.window_cells_h, cfg.window_context)
            .map(|w| w.with_margin(cfg.window_margin).for_blocks(&hog))
            .ok_or_else(|| {
                DetectError::InvalidConfig(format!(
                    "no window of {} cells with {} cells of context",
                    cfg.window_cells_h, cfg.window_context
                ))
            })?,
    };
    if !window.is_valid(&hog) {
        return Err(DetectError::InvalidConfig(format!(
            "window {window:?} is invalid"
        )));
    }
    let pyramid = match cfg.pyramid {
        Some(p) => p,
        None => derived_pyramid(cfg, &window, &usable),
    };
    progress.message(&format!(
        "window {}x{} cells (aspect {:.3}), scales {:.3}..{:.3}",
        window.cells_w, window.cells_h, window.aspect, pyramid.min_scale, pyramid.max_scale
    ));

    // Positives and random negatives.
    progress.start("positives", 0);
    let (pos, skipped) = positive_samples(images, &hog, &window, &cfg.samples);
    progress.finish();
    if pos.is_empty() {
        return Err(DetectError::NoTrainingData(format!(
            "all {} posts were skipped (too small or at the image border)",
            usable.len()
        )));
    }
    let parts = split_by_view(&pos, &hog, cfg);
    if parts.len() > 1 {
        progress.message(&format!(
            "{} templates by view, positives {:?}",
            parts.len(),
            parts.iter().map(WindowSamples::len).collect::<Vec<_>>()
        ));
    }
    let pyramids = PyramidCache::new(images.len(), hog, pyramid, cfg.pyramid_cache_bytes);
    progress.start("random negatives", images.len() as u64);
    let neg_parts: Vec<WindowSamples> = images
        .par_iter()
        .enumerate()
        .map(|(i, li)| {
            let pyr = pyramids.pyramid(i, &li.image);
            let n = random_negatives(li, i, &pyr, &window, &cfg.samples);
            progress.inc(1);
            n
        })
        .collect();
    progress.finish();
    let mut neg = WindowSamples::new(pos.dim);
    for n in &neg_parts {
        neg.extend(n);
    }
    let random_count = neg.len();

    // Hard-negative mining with the middle C.
    let mut grid = cfg.c_grid.clone();
    grid.sort_by(f32::total_cmp);
    grid.dedup();
    let c_mid = grid[grid.len() / 2];
    let params_for = |c: f32| SvmParams { c, ..cfg.svm };
    let mut seen: HashSet<(usize, WindowPos)> = HashSet::new();
    let mut rounds = Vec::new();
    for round in 0..cfg.mining_rounds {
        let m = fit(&parts, &neg, &params_for(c_mid));
        let det = assemble(&hog, &window, &pyramid, cfg, &m, params_for(c_mid), 0.0);
        progress.start(
            &format!("hard negatives, round {}", round + 1),
            images.len() as u64,
        );
        let score = |g: &crate::hog::HogGrid| det.score_map(g).scores;
        let hn = mine_hard_negatives(
            images,
            &pyramids,
            &window,
            &cfg.samples,
            cfg.hard_margin,
            &score,
            progress,
        );
        progress.finish();
        let mut added = 0;
        for k in 0..hn.samples.len() {
            let key = (hn.samples.image[k], hn.positions[k]);
            if seen.insert(key) {
                neg.push(hn.samples.row(k), hn.samples.image[k]);
                added += 1;
            }
        }
        rounds.push(MiningRound {
            added,
            false_positives: hn.total_false_positives,
            negatives: neg.len(),
        });
        progress.message(&format!(
            "mining round {}: {added} new hard negatives ({} false positives above margin)",
            round + 1,
            hn.total_false_positives
        ));
        if (added as f32) < cfg.mining_stop_fraction * neg.len() as f32 {
            break;
        }
    }

    progress.start("box regression", 0);
    let regressor = fit_box_regressor(images, &hog, &window, &cfg.regress);
    progress.finish();
    if let Some(r) = &regressor {
        progress.message(&format!("box regressor fitted on {} windows", r.samples));
    }

    // Cross-validation over C, folds by image.
    let (cv, held_out) = cross_validate(
        images,
        &parts,
        &neg,
        &grid,
        cfg,
        &Geometry {
            hog: &hog,
            window: &window,
            pyramids: &pyramids,
            regressor: regressor.as_ref(),
        },
        progress,
    );
    let (best_index, best) = cv
        .iter()
        .copied()
        .enumerate()
        .fold(None::<(usize, CvScore)>, |b, (i, s)| match b {
            Some(b) if b.1.f1 >= s.f1 => Some(b),
            _ => Some((i, s)),
        })
        .ok_or_else(|| DetectError::InvalidConfig("empty C grid".into()))?;
    progress.message(&format!(
        "chosen C = {} (CV F1 {:.3}, threshold {:.3})",
        best.c, best.f1, best.threshold
    ));

    // Final model.
    let params = params_for(best.c);
    let m = fit(&parts, &neg, &params);
    let mut det = assemble(&hog, &window, &pyramid, cfg, &m, params, best.threshold);
    det.cv = cv.clone();
    det.regressor = regressor;
    let mut rescore = None;
    if cfg.rescore.enabled {
        progress.start("second stage", 0);
        let floor = (best.threshold - cfg.rescore.margin).max(cfg.cv_floor);
        let cands: Vec<Vec<Detection>> = match cfg.rescore.source {
            CandidateSource::HeldOut => held_out
                .iter()
                .map(|per_c| {
                    per_c[best_index]
                        .dets
                        .iter()
                        .map(|&(b, s)| Detection::new(b, s, DetectorKind::Svm))
                        .collect()
                })
                .collect(),
            CandidateSource::InSample => images
                .par_iter()
                .enumerate()
                .map(|(i, li)| {
                    let pyr = pyramids.pyramid(i, &li.image);
                    det.windows_with_threshold(&pyr, floor)
                })
                .collect(),
        };
        let (r, rep) = train_rescorer(images, &cands, &det.nms, floor, &cfg.rescore, cfg.iou);
        progress.finish();
        progress.message(&rep.summary("SVM"));
        det.rescorer = r;
        rescore = Some(rep);
    }
    // Early rejection keeps every training positive the first stage passes on.
    let rows: Vec<&[f32]> = (0..pos.len()).map(|i| pos.row(i)).collect();
    let operating = det.threshold;
    det.threshold = det.candidate_threshold();
    det.fit_all_early_reject(&rows, cfg.early_loss);
    det.threshold = operating;
    det.validate()?;
    let report = TrainReport {
        images: images.len(),
        posts: images.iter().map(|i| i.posts.len()).sum(),
        skipped_posts: skipped,
        positives: pos.len(),
        random_negatives: random_count,
        hard_negatives: neg.len() - random_count,
        rounds,
        window,
        pyramid,
        cv,
        chosen_c: best.c,
        threshold: best.threshold,
        final_passes: m.iter().map(|m| m.passes).max().unwrap_or(0),
        component_positives: parts.iter().map(WindowSamples::len).collect(),
        rescore,
    };
    Ok((det, report))
}

fn validate_config(cfg: &SvmTrainConfig) -> Result<(), DetectError> {
    if !cfg.hog.is_valid() {
        return Err(DetectError::InvalidConfig(format!(
            "HOG parameters {:?}",
            cfg.hog
        )));
    }
    if cfg.c_grid.is_empty() || cfg.c_grid.iter().any(|c| !(c.is_finite() && *c > 0.0)) {
        return Err(DetectError::InvalidConfig(format!(
            "C grid {:?} must be non-empty and positive",
            cfg.c_grid
        )));
    }
    if let Some(p) = cfg.pyramid {
        if !p.is_valid() {
            return Err(DetectError::InvalidConfig(format!("pyramid {p:?}")));
        }
    }
    Ok(())
}

fn derived_pyramid(
    cfg: &SvmTrainConfig,
    window: &WindowShape,
    posts: &[railwatch_core::BBox],
) -> PyramidConfig {
    let (min_h, max_h) = PyramidConfig::height_range(
        posts.iter().map(|b| b.h),
        cfg.min_height_quantile,
        cfg.height_quantile,
    );
    let mut p = PyramidConfig::for_object_heights(
        window.object_height_px(cfg.hog.cell),
        min_h,
        max_h,
        cfg.scales_per_octave,
    );
    p.max_scale = p.max_scale.min(cfg.max_upscale);
    p.min_scale = p.min_scale.min(p.max_scale);
    p
}

/// The positives split into mixture components by view (see
/// [`crate::mixture`]): `cfg.components` groups, or as many as keep
/// [`SvmTrainConfig::min_component_positives`] in each (at least one).
fn split_by_view(pos: &WindowSamples, hog: &HogParams, cfg: &SvmTrainConfig) -> Vec<WindowSamples> {
    let per = cfg.min_component_positives.max(1);
    let k = cfg.components.clamp(1, (pos.len() / per).max(1));
    let slants: Vec<f32> = (0..pos.len())
        .map(|i| descriptor_slant(pos.row(i), hog))
        .collect();
    let assign = assign_by_slant(&slants, k);
    let mut parts = vec![WindowSamples::new(pos.dim); k];
    for (i, &c) in assign.iter().enumerate() {
        parts[c].push(pos.row(i), pos.image[i]);
    }
    parts
}

/// Trains one template per group of positives, each against all negatives
/// (in parallel).
fn fit(parts: &[WindowSamples], neg: &WindowSamples, p: &SvmParams) -> Vec<LinearModel> {
    parts
        .par_iter()
        .map(|pos| {
            let mut rows = Vec::with_capacity(pos.data.len() + neg.data.len());
            rows.extend_from_slice(&pos.data);
            rows.extend_from_slice(&neg.data);
            let mut labels = vec![true; pos.len()];
            labels.resize(pos.len() + neg.len(), false);
            train(&rows, neg.dim, &labels, p)
        })
        .collect()
}

fn assemble(
    hog: &HogParams,
    window: &WindowShape,
    pyramid: &PyramidConfig,
    cfg: &SvmTrainConfig,
    m: &[LinearModel],
    svm: SvmParams,
    threshold: f32,
) -> SvmDetector {
    SvmDetector {
        hog: *hog,
        window: *window,
        pyramid: *pyramid,
        weights: m[0].weights.clone(),
        bias: m[0].bias,
        threshold,
        nms: cfg.nms,
        subcell: true,
        svm,
        samples: cfg.samples,
        cv: Vec::new(),
        early: None,
        regressor: None,
        rescorer: None,
        components: m[1..]
            .iter()
            .map(|m| SvmComponent {
                weights: m.weights.clone(),
                bias: m.bias,
                early: None,
            })
            .collect(),
    }
}

/// What every cross-validation model shares.
struct Geometry<'a> {
    hog: &'a HogParams,
    window: &'a WindowShape,
    pyramids: &'a PyramidCache,
    regressor: Option<&'a BoxRegressor>,
}

/// Strict-F1 cross-validation of every C in `grid`, and the held-out
/// detections it judged: `[image][C]`, down to [`SvmTrainConfig::cv_floor`].
fn cross_validate(
    images: &[LabelledImage],
    parts: &[WindowSamples],
    neg: &WindowSamples,
    grid: &[f32],
    cfg: &SvmTrainConfig,
    geo: &Geometry,
    progress: &dyn Progress,
) -> (Vec<CvScore>, Vec<Vec<ImageEval>>) {
    let (hog, window, pyramid) = (geo.hog, geo.window, geo.pyramids.config());
    let n = images.len();
    let k = cfg.folds.clamp(1, n.max(1));
    // Fold of every image: a seeded shuffle dealt round-robin.
    let mut order: Vec<usize> = (0..n).collect();
    SplitMix64::new(cfg.samples.seed ^ 0xF01D).shuffle(&mut order);
    let mut fold = vec![0usize; n];
    for (rank, &i) in order.iter().enumerate() {
        fold[i] = rank % k;
    }
    // With one fold there is no held-out data: evaluate in-sample.
    let held_out = |f: usize, img: usize| k > 1 && fold[img] == f;
    progress.start("cross-validation: training", (k * grid.len()) as u64);
    let jobs: Vec<(usize, usize)> = (0..k)
        .flat_map(|f| (0..grid.len()).map(move |c| (f, c)))
        .collect();
    let models: Vec<SvmDetector> = jobs
        .par_iter()
        .map(|&(f, c)| {
            let p: Vec<WindowSamples> = parts
                .iter()
                .map(|pos| pos.filter_images(|i| !held_out(f, i)))
                .collect();
            let q = neg.filter_images(|i| !held_out(f, i));
            let params = SvmParams {
                c: grid[c],
                ..cfg.svm
            };
            let m = fit(&p, &q, &params);
            progress.inc(1);
            let mut d = assemble(hog, window, pyramid, cfg, &m, params, cfg.cv_floor);
            d.regressor = geo.regressor.cloned();
            d
        })
        .collect();
    progress.finish();
    progress.start("cross-validation: detecting", n as u64);
    // evals[i][c]: held-out detections of image i by the fold model with C = grid[c].
    let evals: Vec<Vec<ImageEval>> = images
        .par_iter()
        .enumerate()
        .map(|(i, li)| {
            let pyr = geo.pyramids.pyramid(i, &li.image);
            let f = fold[i];
            let out = (0..grid.len())
                .map(|c| {
                    let d = models[f * grid.len() + c].detect_with_threshold(&pyr, cfg.cv_floor);
                    ImageEval {
                        gt: li.posts.clone(),
                        ignored: li.ignored.clone(),
                        dets: d.iter().map(|d| (d.bbox, d.score)).collect(),
                    }
                })
                .collect();
            progress.inc(1);
            out
        })
        .collect();
    progress.finish();
    let scores = (0..grid.len())
        .map(|c| {
            let per: Vec<ImageEval> = evals.iter().map(|e| e[c].clone()).collect();
            let (t, m) = best_threshold(&per, cfg.iou);
            // No true positive at any threshold: fall back to the SVM's own boundary.
            let threshold = if m.strict.tp == 0 { 0.0 } else { t };
            CvScore {
                c: grid[c],
                f1: m.strict.f1,
                precision: m.strict.precision,
                recall: m.strict.recall,
                threshold,
            }
        })
        .collect();
    (scores, evals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detector::Detector;
    use image::{Rgb, RgbImage};
    use railwatch_core::{BBox, NoProgress};
    use railwatch_data::eval::evaluate;

    /// A textured scene with dark posts on a light slab band, posts 4 x 20 px.
    fn scene(seed: u64, w: u32, h: u32) -> LabelledImage {
        let mut g = SplitMix64::new(seed);
        let mut img = RgbImage::from_fn(w, h, |x, y| {
            let v = ((x / 3 + y / 5) % 23) as u8 + (((x * 13) ^ (y * 29)) % 17) as u8;
            Rgb([120 + v, 125 + v, 130 + v])
        });
        let mut posts = Vec::new();
        let rows = h / 50;
        for r in 0..rows {
            let y0 = 12 + r * 50;
            let mut x = 10 + g.below(20) as u32;
            while x + 10 < w {
                let (pw, ph) = (3 + g.below(3) as u32, 18 + g.below(6) as u32);
                for y in y0..y0 + ph {
                    for xx in x..x + pw {
                        img.put_pixel(xx, y, Rgb([35, 30, 25]));
                    }
                }
                // A rail on top, and distractor speckles.
                posts.push(BBox::new(x as f32, y0 as f32, pw as f32, ph as f32));
                x += 24 + g.below(16) as u32;
            }
            for xx in 0..w {
                img.put_pixel(xx, y0 + 26, Rgb([60, 60, 60]));
            }
        }
        LabelledImage {
            image_id: seed,
            image: img,
            posts,
            ignored: Vec::new(),
        }
    }

    /// Strict F1 of `det` on a scene it was not trained on.
    fn held_out_f1(det: &SvmDetector) -> f64 {
        let test = scene(99, 240, 160);
        let dets = det.detect(&test.image);
        let m = evaluate(
            &[ImageEval {
                gt: test.posts.clone(),
                ignored: vec![],
                dets: dets.iter().map(|d| (d.bbox, d.score)).collect(),
            }],
            0.5,
        );
        m.strict.f1
    }

    /// The training scenes and a small, fast configuration for them.
    fn bars_setup(mining_rounds: usize) -> (Vec<LabelledImage>, SvmTrainConfig) {
        let train: Vec<LabelledImage> = (0..6).map(|s| scene(s, 240, 160)).collect();
        let cfg = SvmTrainConfig {
            c_grid: vec![0.01, 0.1],
            window_cells_h: 6,
            window_context: 1.0,
            mining_rounds,
            // Levels a fifth apart, as the default: the largest maps the
            // shortest bars (18 px) and no level has one below it.
            scales_per_octave: 4,
            ..SvmTrainConfig::default()
        };
        (train, cfg)
    }

    #[test]
    fn trains_a_detector_that_finds_bars() {
        let (train, cfg) = bars_setup(2);
        let (det, rep) = train_svm(&train, &cfg, &NoProgress).unwrap();
        det.validate().unwrap();
        assert_eq!(rep.cv.len(), 2);
        assert!(rep.positives > 0 && rep.hard_negatives > 0);
        let f1 = held_out_f1(&det);
        assert!(f1 > 0.6, "F1 {f1} / report {rep:?}");
        // Deterministic.
        let (det2, _) = train_svm(&train, &cfg, &NoProgress).unwrap();
        assert_eq!(det, det2);
    }

    #[test]
    fn a_mixture_trains_one_template_per_view_group_and_finds_bars() {
        let (train, base) = bars_setup(1);
        let cfg = SvmTrainConfig {
            components: 3,
            min_component_positives: 20,
            ..base
        };
        let (det, rep) = train_svm(&train, &cfg, &NoProgress).unwrap();
        det.validate().unwrap();
        assert_eq!(det.template_count(), 3);
        assert_eq!(rep.component_positives.len(), 3);
        assert_eq!(rep.component_positives.iter().sum::<usize>(), rep.positives);
        assert!(det.components.iter().all(|c| c.weights != det.weights));
        let f1 = held_out_f1(&det);
        assert!(f1 > 0.6, "F1 {f1} / report {rep:?}");
        // Too few positives for three groups of the minimum size: one template.
        let one = SvmTrainConfig {
            min_component_positives: rep.positives,
            ..cfg
        };
        let (det1, _) = train_svm(&train, &one, &NoProgress).unwrap();
        assert_eq!(det1.template_count(), 1);
    }

    #[test]
    fn rejects_empty_training_sets() {
        let cfg = SvmTrainConfig::default();
        assert!(matches!(
            train_svm(&[], &cfg, &NoProgress),
            Err(DetectError::NoTrainingData(_))
        ));
        let mut s = scene(1, 100, 60);
        s.posts.clear();
        assert!(matches!(
            train_svm(&[s], &cfg, &NoProgress),
            Err(DetectError::NoTrainingData(_))
        ));
        let bad = SvmTrainConfig {
            c_grid: vec![],
            ..SvmTrainConfig::default()
        };
        assert!(matches!(
            train_svm(&[scene(1, 100, 60)], &bad, &NoProgress),
            Err(DetectError::InvalidConfig(_))
        ));
    }
}
