//! The linear-SVM sliding-window post detector.
//!
//! Scoring a pyramid level correlates the weight template with the block
//! grid: the template is `blocks_h` rows of `blocks_w` blocks; the window at
//! cell `(cx, cy)` scores `bias + sum_r w_r . grid_row(cy + r)[cx ..]`
//! (computed for many windows at once by [`crate::template`]; the plain
//! per-window dot products remain as [`SvmDetector::score_map_per_window`],
//! the benchmarks' baseline). Windows scoring at least the threshold that are
//! local maxima of their level's score map become candidates; their
//! position is refined to sub-cell precision by fitting a parabola through
//! the score and its two neighbours in x and in y (posts are a few pixels
//! wide, a cell step is not precise enough for IoU 0.5), then candidates of
//! all levels go through [`nms`].
//!
//! At the operating threshold most windows are rejected long before their
//! last block row: with an [`EarlyReject`] table (Felzenszwalb, Girshick and
//! McAllester's cascade of partial scores, 2010) the rows are added in order
//! of decreasing weight norm and a window stops as soon as its partial sum
//! falls below the smallest partial sum any training positive above the
//! threshold had at that step. Training positives are therefore never lost;
//! a window that is rejected scores `-inf` in the score map. Detection at a
//! threshold below the operating one scores every window in full.
//!
//! A detector may hold a *mixture* of templates ([`SvmDetector::components`]
//! besides the main one; Felzenszwalb et al.'s root mixtures): a window
//! scores the largest of its templates' scores. Training gives each template
//! the posts of one view (flat rails, or rails slanting one way or the other
//! on a side facade, see [`crate::mixture`]); every template is correlated
//! with the same HOG grid, each with its own early-rejection table (three
//! templates took 1.1-1.4x one template's detector stage at 1080p: the
//! pyramid is most of it and most windows are rejected early).
//!
//! Training lives in [`crate::train`].

use railwatch_core::{BBox, Detection, DetectorKind};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::detector::Detector;
use crate::error::DetectError;
use crate::hog::{HogGrid, HogParams};
use crate::mining::SampleConfig;
use crate::nms::{nms, NmsConfig};
use crate::pyramid::{FeaturePyramid, PyramidConfig, PyramidLevel};
use crate::regress::BoxRegressor;
use crate::rescore::Rescorer;
use crate::simd::dot;
use crate::svm::SvmParams;
use crate::template::{correlate, PlanarGrid, Rejection, Template};
use crate::window::WindowShape;
use image::RgbImage;

/// Cross-validated detection quality of one value of C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CvScore {
    pub c: f32,
    /// Strict-IoU F1 over all held-out images at the best threshold.
    pub f1: f64,
    pub precision: f64,
    pub recall: f64,
    /// The score threshold giving that F1.
    pub threshold: f32,
}

/// A trained linear-SVM detector. Serialised into model files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvmDetector {
    pub hog: HogParams,
    pub window: WindowShape,
    pub pyramid: PyramidConfig,
    /// Template, laid out as the window descriptor ([`WindowShape::descriptor`]).
    pub weights: Vec<f32>,
    pub bias: f32,
    /// Operating threshold on `w.x + b`.
    pub threshold: f32,
    pub nms: NmsConfig,
    /// Refine window positions to sub-cell precision (see the module documentation).
    #[serde(default = "yes")]
    pub subcell: bool,
    /// The solver parameters of the final model (including the chosen C).
    pub svm: SvmParams,
    /// How training windows were drawn.
    pub samples: SampleConfig,
    /// Cross-validation results, one per C tried.
    pub cv: Vec<CvScore>,
    /// Partial-score thresholds for early rejection (see the module
    /// documentation); `None` scores every window in full.
    #[serde(default)]
    pub early: Option<EarlyReject>,
    /// Box regression from the window descriptor (see [`crate::regress`]);
    /// when present it replaces the sub-cell refinement.
    #[serde(default)]
    pub regressor: Option<BoxRegressor>,
    /// Further templates of a mixture (the main one is `weights`, `bias`,
    /// `early`); a window scores the largest of all. Empty for one template.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub components: Vec<SvmComponent>,
    /// The second stage (see [`crate::rescore`]): when present, windows
    /// scoring at least its candidate threshold are rescored by it and its
    /// threshold decides; [`Self::threshold`] is then only the first stage's
    /// own operating point, kept for the record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rescorer: Option<Rescorer>,
}

/// One further template of a mixture [`SvmDetector`]. Stored in model files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvmComponent {
    /// Template, laid out as the window descriptor.
    pub weights: Vec<f32>,
    pub bias: f32,
    /// This template's early-rejection table (see [`EarlyReject`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub early: Option<EarlyReject>,
}

/// A template of an [`SvmDetector`], borrowed.
#[derive(Debug, Clone, Copy)]
struct TemplateRef<'a> {
    weights: &'a [f32],
    bias: f32,
    early: Option<&'a EarlyReject>,
}

/// Early-rejection table of an [`SvmDetector`]: the template's block rows in
/// the order they are added, and the threshold the partial sum must reach
/// after each of them but the last. Stored in model files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EarlyReject {
    /// Block rows of the template, in evaluation order (a permutation).
    pub order: Vec<usize>,
    /// `thresholds[k]`: smallest allowed `bias + sum` over rows `order[..=k]`.
    pub thresholds: Vec<f32>,
    /// The operating threshold the table was fitted for.
    pub for_threshold: f32,
}

fn yes() -> bool {
    true
}

/// Float sums of the same terms in another order differ in the last bits:
/// the margin early rejection leaves around a value `t`.
fn slack(t: f32) -> f32 {
    1e-4 * (1.0 + t.abs())
}

/// Scores of every window position of one level, row-major `ny x nx`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreMap {
    pub nx: usize,
    pub ny: usize,
    pub scores: Vec<f32>,
}

impl ScoreMap {
    /// Score at `(cx, cy)`.
    pub fn at(&self, cx: usize, cy: usize) -> f32 {
        self.scores[cy * self.nx + cx]
    }
}

impl SvmDetector {
    /// Checks that the parts fit together: valid HOG parameters, window,
    /// pyramid, and a template of the window's descriptor length.
    ///
    /// # Errors
    /// [`DetectError::InvalidModel`] naming the first mismatch.
    pub fn validate(&self) -> Result<(), DetectError> {
        if let Some(why) = self.hog.problem() {
            return Err(DetectError::InvalidModel(format!(
                "invalid HOG parameters: {why}"
            )));
        }
        if !self.window.is_valid(&self.hog) {
            return Err(DetectError::InvalidModel(format!(
                "window {:?} does not fit HOG blocks of {} cells",
                self.window, self.hog.block
            )));
        }
        if !self.pyramid.is_valid() {
            return Err(DetectError::InvalidModel(format!(
                "invalid pyramid {:?}",
                self.pyramid
            )));
        }
        let want = self.window.descriptor_len(&self.hog);
        if self.weights.len() != want {
            return Err(DetectError::InvalidModel(format!(
                "{} weights, the window descriptor has {want}",
                self.weights.len()
            )));
        }
        if let Some(r) = &self.regressor {
            if !r.is_valid_for(want) {
                return Err(DetectError::InvalidModel(format!(
                    "box regressor for descriptors of {} values, the window descriptor has {want}",
                    r.dim
                )));
            }
        }
        if let Some(r) = &self.rescorer {
            if !r.is_valid() {
                return Err(DetectError::InvalidModel(
                    "the second stage (rescorer) does not fit this version's candidate features"
                        .into(),
                ));
            }
        }
        let bh = self.window.blocks_h(&self.hog);
        for (k, t) in self.templates().enumerate() {
            if t.weights.len() != want {
                return Err(DetectError::InvalidModel(format!(
                    "template {k} has {} weights, the window descriptor has {want}",
                    t.weights.len()
                )));
            }
            if !t.weights.iter().all(|w| w.is_finite()) || !t.bias.is_finite() {
                return Err(DetectError::InvalidModel(format!(
                    "template {k} has a non-finite weight or bias"
                )));
            }
            if let Some(e) = t.early {
                let mut seen = vec![false; bh];
                let perm = e.order.len() == bh
                    && e.order
                        .iter()
                        .all(|&r| r < bh && !std::mem::replace(&mut seen[r], true));
                if !perm
                    || e.thresholds.len() + 1 != bh.max(1)
                    || e.thresholds.iter().any(|t| t.is_nan())
                {
                    return Err(DetectError::InvalidModel(format!(
                        "early-rejection table of template {k} does not fit a window of {bh} block rows"
                    )));
                }
            }
        }
        if !self.weights.iter().all(|w| w.is_finite())
            || !self.bias.is_finite()
            || !self.threshold.is_finite()
        {
            return Err(DetectError::InvalidModel(
                "non-finite weight, bias or threshold".into(),
            ));
        }
        Ok(())
    }

    /// `w.x + b` of the window at cell `(cx, cy)` of `grid` (must fit, see
    /// [`WindowShape::positions`]).
    /// With a mixture, the largest score of its templates.
    pub fn score_window(&self, grid: &HogGrid, cx: usize, cy: usize) -> f32 {
        let p = grid.params();
        let bw = self.window.blocks_w(p);
        let run = bw * p.block_len();
        self.templates()
            .map(|t| {
                let mut s = t.bias;
                for r in 0..self.window.blocks_h(p) {
                    s += dot(
                        &t.weights[r * run..(r + 1) * run],
                        grid.block_run(cx, cy + r, bw),
                    );
                }
                s
            })
            .fold(f32::NEG_INFINITY, f32::max)
    }

    /// The main template, then the further components of a mixture.
    fn templates(&self) -> impl Iterator<Item = TemplateRef<'_>> {
        std::iter::once(TemplateRef {
            weights: &self.weights,
            bias: self.bias,
            early: self.early.as_ref(),
        })
        .chain(self.components.iter().map(|c| TemplateRef {
            weights: &c.weights,
            bias: c.bias,
            early: c.early.as_ref(),
        }))
    }

    /// True when every template has the window descriptor's length.
    fn templates_fit(&self) -> bool {
        let want = self.window.descriptor_len(&self.hog);
        self.templates().all(|t| t.weights.len() == want)
    }

    /// Number of templates (1 without a mixture).
    pub fn template_count(&self) -> usize {
        1 + self.components.len()
    }

    /// The score map of one grid: every window position, in parallel over rows
    /// (see [`crate::template`]). With a mixture, the largest score of the
    /// templates at each position.
    pub fn score_map(&self, grid: &HogGrid) -> ScoreMap {
        self.correlate_all(grid, |_| None)
    }

    /// [`Self::score_map`] computed the plain way, one dot product per window
    /// and block row: the baseline the benchmarks compare the vectorised
    /// correlation with. Same scores up to the order of float additions.
    pub fn score_map_per_window(&self, grid: &HogGrid) -> ScoreMap {
        let (nx, ny) = self.window.positions(grid);
        if nx == 0 || ny == 0 || grid.params() != &self.hog {
            return ScoreMap {
                nx: 0,
                ny: 0,
                scores: Vec::new(),
            };
        }
        let mut scores = vec![f32::NEG_INFINITY; nx * ny];
        let p = grid.params();
        let l = p.block_len();
        let run = self.window.blocks_w(p) * l;
        let bh = self.window.blocks_h(p);
        for t in self.templates() {
            scores.par_chunks_mut(nx).enumerate().for_each(|(cy, row)| {
                let mut acc = vec![t.bias; nx];
                for r in 0..bh {
                    let wr = &t.weights[r * run..(r + 1) * run];
                    let g = grid.block_row(cy + r);
                    for (cx, s) in acc.iter_mut().enumerate() {
                        *s += dot(wr, &g[cx * l..cx * l + run]);
                    }
                }
                for (s, a) in row.iter_mut().zip(acc) {
                    *s = s.max(a);
                }
            });
        }
        ScoreMap { nx, ny, scores }
    }

    /// The early-rejection table of template `t` to use at `threshold`, if any applies.
    fn early_of<'a>(&self, t: &TemplateRef<'a>, threshold: f32) -> Option<&'a EarlyReject> {
        t.early.filter(|e| {
            threshold >= e.for_threshold && e.order.len() == self.window.blocks_h(&self.hog)
        })
    }

    /// [`Self::score_map`] with early rejection: windows rejected by `early`
    /// (the main template's table; further templates of a mixture use their
    /// own) score `-inf`; the others get their full score.
    pub fn score_map_early(&self, grid: &HogGrid, early: &EarlyReject) -> ScoreMap {
        let own: Vec<Option<&EarlyReject>> = self.templates().map(|t| t.early).collect();
        self.correlate_all(grid, |k| if k == 0 { Some(early) } else { own[k] })
    }

    /// Scores at `threshold`: each template with its early-rejection table
    /// when the table applies at that threshold.
    fn score_map_at(&self, grid: &HogGrid, threshold: f32) -> ScoreMap {
        let tables: Vec<Option<&EarlyReject>> = self
            .templates()
            .map(|t| self.early_of(&t, threshold))
            .collect();
        self.correlate_all(grid, |k| tables[k])
    }

    /// Correlates every template with `grid` (template `k` with early
    /// rejection table `early(k)`) and keeps the largest score per window.
    fn correlate_all<'e>(
        &self,
        grid: &HogGrid,
        early: impl Fn(usize) -> Option<&'e EarlyReject>,
    ) -> ScoreMap {
        let empty = ScoreMap {
            nx: 0,
            ny: 0,
            scores: Vec::new(),
        };
        let p = grid.params();
        if p != &self.hog || self.window.positions(grid).0 == 0 {
            return empty;
        }
        let planar = PlanarGrid::new(grid);
        let mut out: Option<ScoreMap> = None;
        for (k, tr) in self.templates().enumerate() {
            let t = Template {
                weights: tr.weights,
                bias: tr.bias,
                blocks_w: self.window.blocks_w(p),
                blocks_h: self.window.blocks_h(p),
                block_len: p.block_len(),
            };
            let reject = early(k).map(|e| Rejection {
                order: &e.order,
                thresholds: &e.thresholds,
            });
            let (nx, ny, scores) = correlate(&planar, &t, reject.as_ref());
            if nx * ny == 0 {
                return empty;
            }
            match &mut out {
                None => out = Some(ScoreMap { nx, ny, scores }),
                Some(m) => {
                    for (a, b) in m.scores.iter_mut().zip(scores) {
                        *a = a.max(b);
                    }
                }
            }
        }
        out.unwrap_or(empty)
    }

    /// Fits the early-rejection table for the current weights and operating
    /// threshold from training positive descriptors (window descriptor
    /// layout). Rows go by decreasing weight norm; each threshold is the
    /// smallest partial sum of the positives scoring at least the operating
    /// threshold. `None` when no positive reaches it.
    pub fn fit_early_reject<'a>(
        &self,
        positives: impl Iterator<Item = &'a [f32]>,
    ) -> Option<EarlyReject> {
        self.fit_early_reject_with(positives, 0.0)
    }

    /// [`Self::fit_early_reject`] allowing a share `loss` (in `[0, 0.5]`) of
    /// those positives to be rejected: each step's threshold is the
    /// `loss / steps` quantile of the partial sums of the positives still
    /// alive, so at most about `loss` of them are rejected in all. Outliers
    /// among the training positives (a post half hidden by a column, a
    /// mislabelled box) otherwise set thresholds that reject almost nothing.
    pub fn fit_early_reject_with<'a>(
        &self,
        positives: impl Iterator<Item = &'a [f32]>,
        loss: f32,
    ) -> Option<EarlyReject> {
        let main = TemplateRef {
            weights: &self.weights,
            bias: self.bias,
            early: None,
        };
        self.fit_template_early(&main, positives, loss)
    }

    /// Fits every template's early-rejection table (the main one's and each
    /// mixture component's) with [`Self::fit_early_reject_with`]'s rule. A
    /// training positive scoring at least the threshold under some template
    /// is kept by that template's table, so none is lost to the mixture.
    pub fn fit_all_early_reject(&mut self, positives: &[&[f32]], loss: f32) {
        self.early = self.fit_early_reject_with(positives.iter().copied(), loss);
        let tables: Vec<Option<EarlyReject>> = self
            .components
            .iter()
            .map(|c| {
                let t = TemplateRef {
                    weights: &c.weights,
                    bias: c.bias,
                    early: None,
                };
                self.fit_template_early(&t, positives.iter().copied(), loss)
            })
            .collect();
        for (c, e) in self.components.iter_mut().zip(tables) {
            c.early = e;
        }
    }

    fn fit_template_early<'a>(
        &self,
        t: &TemplateRef<'_>,
        positives: impl Iterator<Item = &'a [f32]>,
        loss: f32,
    ) -> Option<EarlyReject> {
        let p = &self.hog;
        let bh = self.window.blocks_h(p);
        let run = self.window.blocks_w(p) * p.block_len();
        if bh == 0 || t.weights.len() != bh * run {
            return None;
        }
        let w = t.weights;
        let norm = |r: usize| dot(&w[r * run..(r + 1) * run], &w[r * run..(r + 1) * run]);
        let mut order: Vec<usize> = (0..bh).collect();
        order.sort_by(|&a, &b| norm(b).total_cmp(&norm(a)));
        // Partial sums of every positive above the operating threshold.
        let mut partials: Vec<Vec<f32>> = Vec::new();
        for d in positives.filter(|d| d.len() == bh * run) {
            let mut s = t.bias;
            let mut row = Vec::with_capacity(bh);
            for &r in &order {
                s += dot(&w[r * run..(r + 1) * run], &d[r * run..(r + 1) * run]);
                row.push(s);
            }
            // Detection sums in another order: a window scoring exactly the
            // threshold there may fall a hair short here.
            if s >= self.threshold - slack(self.threshold) {
                partials.push(row);
            }
        }
        if partials.is_empty() {
            return None;
        }
        let per_step = (loss.clamp(0.0, 0.5) as f64 / (bh - 1).max(1) as f64).max(0.0);
        let mut alive: Vec<&Vec<f32>> = partials.iter().collect();
        let mut thresholds = Vec::with_capacity(bh.saturating_sub(1));
        for k in 0..bh.saturating_sub(1) {
            let mut v: Vec<f32> = alive.iter().map(|row| row[k]).collect();
            v.sort_by(f32::total_cmp);
            let t = v[((per_step * v.len() as f64).floor() as usize).min(v.len() - 1)];
            alive.retain(|row| row[k] >= t);
            thresholds.push(t - slack(t));
        }
        Some(EarlyReject {
            order,
            thresholds,
            for_threshold: self.threshold,
        })
    }

    /// Detections of one level scoring at least `threshold` (before NMS).
    pub fn level_candidates(&self, level: &PyramidLevel, threshold: f32) -> Vec<Detection> {
        let map = self.score_map_at(&level.grid, threshold);
        // A rejected neighbour (-inf) is scored in full for the sub-cell fit.
        let full = |cx: usize, cy: usize| {
            let v = map.at(cx, cy);
            if v == f32::NEG_INFINITY {
                self.score_window(&level.grid, cx, cy)
            } else {
                v
            }
        };
        let mut out = Vec::new();
        let (nx, ny) = (map.nx, map.ny);
        for cy in (0..ny).filter(|&cy| level.band.reports(cy)) {
            for cx in 0..nx {
                let s = map.at(cx, cy);
                if s.is_nan() || s < threshold || !is_local_max(&map, cx, cy) {
                    continue;
                }
                if let Some(r) = &self.regressor {
                    let runs = self.window.block_runs(&level.grid, cx, cy);
                    let b =
                        r.apply_runs(runs, &self.window.object_box(level, cx as f32, cy as f32));
                    out.push(Detection::new(b, s, DetectorKind::Svm));
                    continue;
                }
                let row = cy + level.band.row_offset;
                let (mut fx, mut fy) = (cx as f32, row as f32);
                if self.subcell {
                    if cx > 0 && cx + 1 < nx {
                        fx += parabola_peak(full(cx - 1, cy), s, full(cx + 1, cy));
                    }
                    if cy > 0 && cy + 1 < ny {
                        fy += parabola_peak(full(cx, cy - 1), s, full(cx, cy + 1));
                    }
                }
                let b: BBox = self.window.object_box_at_level_row(level, fx, fy);
                out.push(Detection::new(b, s, DetectorKind::Svm));
            }
        }
        out
    }

    /// The first-stage score a window needs to go on: the second stage's
    /// candidate threshold when there is one, else the operating threshold.
    pub fn candidate_threshold(&self) -> f32 {
        self.rescorer
            .as_ref()
            .map_or(self.threshold, |r| r.candidate_threshold)
    }

    /// First-stage detections of the whole pyramid at `threshold` instead of
    /// the stored operating threshold, after NMS and without the second
    /// stage (used for threshold selection).
    pub fn detect_with_threshold(&self, pyr: &FeaturePyramid, threshold: f32) -> Vec<Detection> {
        nms(self.windows_with_threshold(pyr, threshold), &self.nms)
    }

    /// The windows of every level scoring at least `threshold` on the SVM's
    /// own scale, before non-maximum suppression (what the second stage's
    /// support features are computed from).
    pub fn windows_with_threshold(&self, pyr: &FeaturePyramid, threshold: f32) -> Vec<Detection> {
        if pyr.hog != self.hog || !self.templates_fit() {
            return Vec::new();
        }
        pyr.levels
            .iter()
            .flat_map(|l| self.level_candidates(l, threshold))
            .collect()
    }
}

/// True when no 8-neighbour scores higher (ties keep the first in raster order).
fn is_local_max(m: &ScoreMap, cx: usize, cy: usize) -> bool {
    let s = m.at(cx, cy);
    for dy in -1i64..=1 {
        for dx in -1i64..=1 {
            if dx == 0 && dy == 0 {
                continue;
            }
            let (x, y) = (cx as i64 + dx, cy as i64 + dy);
            if x < 0 || y < 0 || x >= m.nx as i64 || y >= m.ny as i64 {
                continue;
            }
            let o = m.at(x as usize, y as usize);
            // Strictly higher neighbours win; equal ones only if earlier in raster order.
            if o > s || (o == s && (dy < 0 || (dy == 0 && dx < 0))) {
                return false;
            }
        }
    }
    true
}

/// Offset in `[-0.5, 0.5]` of the peak of the parabola through `(-1, a)`, `(0, b)`, `(1, c)`.
fn parabola_peak(a: f32, b: f32, c: f32) -> f32 {
    let den = a - 2.0 * b + c;
    if den < 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

impl Detector for SvmDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Svm
    }

    fn hog(&self) -> &HogParams {
        &self.hog
    }

    fn pyramid_config(&self) -> &PyramidConfig {
        &self.pyramid
    }

    fn detect_pyramid(&self, img: &RgbImage, pyr: &FeaturePyramid) -> Vec<Detection> {
        // The windows before NMS: `finish` applies it, after a second stage
        // that rescores every window.
        let cands = self.windows_with_threshold(pyr, self.candidate_threshold());
        self.finish(img, cands)
    }

    fn level_detections(&self, level: &PyramidLevel) -> Vec<Detection> {
        if level.grid.params() != &self.hog || !self.templates_fit() {
            return Vec::new();
        }
        self.level_candidates(level, self.candidate_threshold())
    }

    fn finish(&self, img: &RgbImage, cands: Vec<Detection>) -> Vec<Detection> {
        crate::rescore::finish(self.rescorer.as_ref(), img, cands, &self.nms)
    }

    fn nms_config(&self) -> &NmsConfig {
        &self.nms
    }

    fn window_cells_h(&self) -> usize {
        self.window.cells_h
    }

    fn threshold(&self) -> f32 {
        self.rescorer
            .as_ref()
            .map_or(self.threshold, |r| r.threshold)
    }

    fn with_threshold(&self, threshold: f32) -> Box<dyn Detector> {
        let mut d = self.clone();
        match &mut d.rescorer {
            Some(r) => r.threshold = threshold,
            None => d.threshold = threshold,
        }
        Box::new(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pyramid::LevelBuffers;
    use image::{Rgb, RgbImage};

    fn model(hog: HogParams, window: WindowShape, weights: Vec<f32>) -> SvmDetector {
        SvmDetector {
            hog,
            window,
            pyramid: PyramidConfig {
                min_scale: 1.0,
                max_scale: 1.0,
                scales_per_octave: 1,
                approx_levels: 0,
                frame_min_scale_px: None,
            },
            weights,
            bias: -0.5,
            threshold: 0.0,
            nms: NmsConfig::default(),
            subcell: true,
            svm: SvmParams::default(),
            samples: SampleConfig::default(),
            cv: Vec::new(),
            early: None,
            regressor: None,
            components: Vec::new(),
            rescorer: None,
        }
    }

    #[test]
    fn levels_built_in_bands_give_the_candidates_of_whole_levels() {
        let img = RgbImage::from_fn(200, 150, |x, y| {
            Rgb([
                ((x * 5) ^ (y * 3)) as u8,
                (y * 7 + x) as u8,
                (x * y % 251) as u8,
            ])
        });
        let hog = HogParams {
            cell: 4,
            half_cells_from: Some(1.0),
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let n = w.descriptor_len(&hog);
        let weights: Vec<f32> = (0..n).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1).collect();
        let mut m = model(hog, w, weights);
        // Levels at 1.6x (half-size cells), 1x and below.
        m.pyramid = PyramidConfig {
            min_scale: 0.5,
            max_scale: 1.6,
            scales_per_octave: 2,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        m.threshold = -0.5;
        let mut buffers = LevelBuffers::default();
        let whole = m.candidates_banded(&img, &mut buffers, usize::MAX);
        // 8 KiB of blocks, about one block row: bands then own a window's
        // height of window rows each, so every level taller than that is split.
        let banded = m.candidates_banded(&img, &mut buffers, 8 << 10);
        assert!(whole.len() > 20, "{} candidates", whole.len());
        let first_diff = whole.iter().zip(&banded).position(|(a, b)| a != b);
        assert_eq!(
            (banded.len(), first_diff),
            (whole.len(), None),
            "{:?}",
            first_diff.map(|i| (&whole[i], &banded[i]))
        );
    }

    #[test]
    fn score_map_equals_descriptor_dot_products() {
        let img = RgbImage::from_fn(64, 48, |x, y| {
            Rgb([((x * 5) ^ (y * 3)) as u8, (y * 7) as u8, 9])
        });
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let n = w.descriptor_len(&hog);
        let weights: Vec<f32> = (0..n).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1).collect();
        let m = model(hog, w, weights.clone());
        m.validate().unwrap();
        let g = HogGrid::compute(&img, &hog);
        let map = m.score_map(&g);
        assert_eq!((map.nx, map.ny), w.positions(&g));
        let plain = m.score_map_per_window(&g);
        assert_eq!((plain.nx, plain.ny), (map.nx, map.ny));
        for (a, b) in map.scores.iter().zip(&plain.scores) {
            assert!((a - b).abs() < 1e-4);
        }
        for (cx, cy) in [(0, 0), (3, 2), (map.nx - 1, map.ny - 1)] {
            let d = w.descriptor(&g, cx, cy);
            let want: f32 = d.iter().zip(&weights).map(|(a, b)| a * b).sum::<f32>() + m.bias;
            assert!((map.at(cx, cy) - want).abs() < 1e-4);
            assert!((m.score_window(&g, cx, cy) - want).abs() < 1e-4);
        }
    }

    #[test]
    fn early_rejection_keeps_every_training_positive_and_exact_scores() {
        let img = RgbImage::from_fn(96, 80, |x, y| {
            Rgb([
                ((x * 13) ^ (y * 7)) as u8,
                ((x * y) % 251) as u8,
                (x * 3) as u8,
            ])
        });
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let n = w.descriptor_len(&hog);
        let weights: Vec<f32> = (0..n)
            .map(|i| ((i * 53 % 17) as f32 - 8.0) * 0.05)
            .collect();
        let mut m = model(hog, w, weights);
        let pyr = FeaturePyramid::build(&img, &hog, &m.pyramid);
        let g = &pyr.levels[0].grid;
        let full = m.score_map(g);
        let mut sorted = full.scores.clone();
        sorted.sort_by(f32::total_cmp);
        // Between two scores: a window scoring exactly the threshold would be
        // kept or not by the order of the float additions.
        let i = sorted.len() * 9 / 10;
        m.threshold = 0.5 * (sorted[i - 1] + sorted[i]);
        let pos: Vec<Vec<f32>> = (0..full.ny)
            .flat_map(|cy| (0..full.nx).map(move |cx| (cx, cy)))
            .filter(|&(cx, cy)| full.at(cx, cy) >= m.threshold)
            .map(|(cx, cy)| w.descriptor(g, cx, cy))
            .collect();
        m.early = m.fit_early_reject(pos.iter().map(|v| v.as_slice()));
        m.validate().unwrap();
        let e = m.score_map_early(g, m.early.as_ref().unwrap());
        let mut rejected = 0;
        for (a, b) in full.scores.iter().zip(&e.scores) {
            if *a >= m.threshold {
                assert!((a - b).abs() < 1e-4, "positive lost: {a} vs {b}");
            }
            if b.is_finite() {
                assert!((a - b).abs() < 1e-4);
            } else {
                rejected += 1;
            }
        }
        assert!(rejected > 0, "nothing was rejected early");
        // Detection at the operating threshold finds the same windows either way.
        let lvl = |m: &SvmDetector| m.level_candidates(&pyr.levels[0], m.threshold);
        let with = lvl(&m);
        m.early = None;
        let without = lvl(&m);
        // Same windows; scores differ only by the order of the float sums.
        assert_eq!(with.len(), without.len());
        for (a, b) in with.iter().zip(&without) {
            assert!((a.score - b.score).abs() < 1e-4 && a.bbox.iou(&b.bbox) > 0.999);
        }
    }

    #[test]
    fn level_by_level_detection_equals_the_whole_pyramid() {
        let img = RgbImage::from_fn(120, 90, |x, y| {
            Rgb([
                ((x * 11) ^ (y * 5)) as u8,
                ((x + y) * 3) as u8,
                (y * 2) as u8,
            ])
        });
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let n = w.descriptor_len(&hog);
        let weights: Vec<f32> = (0..n)
            .map(|i| ((i * 29 % 13) as f32 - 6.0) * 0.05)
            .collect();
        let mut m = model(hog, w, weights);
        m.pyramid = PyramidConfig {
            min_scale: 0.5,
            max_scale: 1.5,
            scales_per_octave: 3,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        m.threshold = -0.3;
        let pyr = FeaturePyramid::build(&img, &hog, &m.pyramid);
        assert!(pyr.levels.len() >= 4);
        let whole = m.detect_pyramid(&img, &pyr);
        assert!(!whole.is_empty());
        assert_eq!(m.detect(&img), whole);
    }

    #[test]
    fn a_second_stage_decides_from_candidates_below_the_first_threshold() {
        use crate::gbt::{Gbt, GbtConfig};
        use crate::rescore::{Rescorer, N_FEATURES};
        let img = RgbImage::from_fn(120, 90, |x, y| {
            Rgb([((x * 11) ^ (y * 5)) as u8, ((x + y) * 3) as u8, 40])
        });
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let weights: Vec<f32> = (0..w.descriptor_len(&hog))
            .map(|i| ((i * 29 % 13) as f32 - 6.0) * 0.05)
            .collect();
        let mut m = model(hog, w, weights);
        m.threshold = 1e9;
        assert!(m.detect(&img).is_empty());
        // A constant second stage scoring every candidate 1.0.
        let constant = |base: f32| Rescorer {
            candidate_threshold: -0.3,
            threshold: 0.0,
            config: GbtConfig::default(),
            features: crate::rescore::FeatureSet::Base,
            before_nms: false,
            model: Gbt {
                n_features: N_FEATURES,
                base,
                trees: Vec::new(),
            },
        };
        m.rescorer = Some(constant(1.0));
        m.validate().unwrap();
        let first = SvmDetector {
            threshold: -0.3,
            rescorer: None,
            ..m.clone()
        };
        let cands = first.detect(&img);
        assert!(!cands.is_empty());
        let dets = m.detect(&img);
        assert_eq!(dets.len(), cands.len());
        assert!(dets.iter().all(|d| d.score == 1.0));
        assert_eq!(m.threshold(), 0.0);
        // The operating threshold now applies to the second stage's scores.
        assert!(m.with_threshold(1.5).detect(&img).is_empty());
        m.rescorer = Some(constant(-1.0));
        assert!(m.detect(&img).is_empty());
        assert_eq!(m.with_threshold(-2.0).detect(&img).len(), cands.len());
        // A second stage before NMS sees every window, from a whole pyramid too.
        let mut before = constant(1.0);
        before.before_nms = true;
        before.features = crate::rescore::FeatureSet::Support;
        before.model.n_features = before.features.n_features();
        m.rescorer = Some(before);
        m.validate().unwrap();
        let pyr = FeaturePyramid::build(&img, &hog, &m.pyramid);
        assert_eq!(m.detect_pyramid(&img, &pyr), m.detect(&img));
    }

    #[test]
    fn validate_rejects_a_foreign_early_rejection_table() {
        let hog = HogParams::default();
        let w = WindowShape::default();
        let mut m = model(hog, w, vec![0.1; w.descriptor_len(&hog)]);
        m.early = Some(EarlyReject {
            order: vec![0, 0, 1, 2, 3],
            thresholds: vec![0.0; 4],
            for_threshold: 0.0,
        });
        assert!(matches!(m.validate(), Err(DetectError::InvalidModel(_))));
    }

    #[test]
    fn a_mixture_scores_the_best_of_its_templates_and_early_rejection_keeps_its_positives() {
        let img = RgbImage::from_fn(96, 80, |x, y| {
            Rgb([
                ((x * 7) ^ (y * 11)) as u8,
                ((x + 2 * y) * 5) as u8,
                (x * y % 200) as u8,
            ])
        });
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let n = w.descriptor_len(&hog);
        let wa: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.05)
            .collect();
        let wb: Vec<f32> = (0..n).map(|i| ((i * 17 % 7) as f32 - 3.0) * 0.07).collect();
        let g = HogGrid::compute(&img, &hog);
        let a = model(hog, w, wa.clone());
        let mut b = model(hog, w, wb.clone());
        // Bias b so that each template wins about half of the windows.
        let (ra, rb) = (a.score_map(&g), b.score_map(&g));
        let mut d: Vec<f32> = ra
            .scores
            .iter()
            .zip(&rb.scores)
            .map(|(x, y)| x - y)
            .collect();
        d.sort_by(f32::total_cmp);
        b.bias += d[d.len() / 2];
        let mut mix = model(hog, w, wa);
        mix.components.push(SvmComponent {
            weights: wb,
            bias: b.bias,
            early: None,
        });
        mix.validate().unwrap();
        assert_eq!(mix.template_count(), 2);
        let (ma, mb, mm) = (a.score_map(&g), b.score_map(&g), mix.score_map(&g));
        let plain = mix.score_map_per_window(&g);
        let mut from_b = 0;
        for i in 0..mm.scores.len() {
            let want = ma.scores[i].max(mb.scores[i]);
            assert!((mm.scores[i] - want).abs() < 1e-4);
            assert!((plain.scores[i] - want).abs() < 1e-4);
            from_b += usize::from(mb.scores[i] > ma.scores[i]);
        }
        assert!(
            from_b > 0 && from_b < mm.scores.len(),
            "one template wins everywhere"
        );
        let (cx, cy) = (2, 3);
        assert!((mix.score_window(&g, cx, cy) - mm.at(cx, cy)).abs() < 1e-4);

        // Early rejection fitted on the windows above the threshold keeps them all.
        let mut sorted = mm.scores.clone();
        sorted.sort_by(f32::total_cmp);
        let i = sorted.len() * 8 / 10;
        mix.threshold = 0.5 * (sorted[i - 1] + sorted[i]);
        let pos: Vec<Vec<f32>> = (0..mm.ny)
            .flat_map(|cy| (0..mm.nx).map(move |cx| (cx, cy)))
            .filter(|&(cx, cy)| mm.at(cx, cy) >= mix.threshold)
            .map(|(cx, cy)| w.descriptor(&g, cx, cy))
            .collect();
        let rows: Vec<&[f32]> = pos.iter().map(|v| v.as_slice()).collect();
        mix.fit_all_early_reject(&rows, 0.0);
        assert!(mix.early.is_some() && mix.components[0].early.is_some());
        mix.validate().unwrap();
        let fast = mix.score_map_at(&g, mix.threshold);
        let mut rejected = 0;
        for (full, fast) in mm.scores.iter().zip(&fast.scores) {
            if *full >= mix.threshold {
                assert!(
                    (full - fast).abs() < 1e-4,
                    "positive lost: {full} vs {fast}"
                );
            }
            rejected += usize::from(*fast == f32::NEG_INFINITY);
        }
        assert!(rejected > 0, "nothing was rejected early");
    }

    #[test]
    fn validate_rejects_a_component_of_the_wrong_length() {
        let hog = HogParams::default();
        let w = WindowShape::default();
        let mut m = model(hog, w, vec![0.1; w.descriptor_len(&hog)]);
        m.components.push(SvmComponent {
            weights: vec![0.1; 5],
            bias: 0.0,
            early: None,
        });
        assert!(matches!(m.validate(), Err(DetectError::InvalidModel(_))));
    }

    #[test]
    fn validate_rejects_wrong_template_length() {
        let m = model(HogParams::default(), WindowShape::default(), vec![0.0; 3]);
        assert!(matches!(m.validate(), Err(DetectError::InvalidModel(_))));
    }

    #[test]
    fn parabola_peak_finds_the_vertex() {
        // y = -(x - 0.25)^2 at -1, 0, 1.
        let f = |x: f32| -(x - 0.25) * (x - 0.25);
        assert!((parabola_peak(f(-1.0), f(0.0), f(1.0)) - 0.25).abs() < 1e-6);
        assert_eq!(parabola_peak(1.0, 0.0, 1.0), 0.0);
    }

    #[test]
    fn serde_round_trip() {
        let m = model(HogParams::default(), WindowShape::default(), vec![0.5; 360]);
        let s = serde_json::to_string(&m).unwrap();
        let back: SvmDetector = serde_json::from_str(&s).unwrap();
        assert_eq!(back, m);
    }
}
