//! Detection evaluation: strict (PASCAL VOC) and loose (the paper's) matching.
//!
//! Two ways of counting are computed side by side, on the same detections:
//!
//! * **strict** — PASCAL VOC. Per image, detections are taken in descending
//!   score order (equal scores in input order) and each is matched to the
//!   still-unmatched counted ground-truth box with the highest IoU, if that IoU
//!   is at least the threshold (and positive). A detection that matches no
//!   counted box but overlaps a don't-care box with IoU at least the threshold
//!   is *dropped*: neither true nor false positive. Precision, recall, F1, the
//!   all-point interpolated average precision (VOC2010 onwards) and the
//!   precision–recall curve are reported.
//! * **loose** — the paper's (Li et al., eqs. 2–3): a detection is a true
//!   positive when it shares any positive-area region with a counted box, a
//!   detection touching only don't-care boxes is dropped, and a counted box is
//!   a false negative when no detection intersects it. Loose `tp` counts
//!   detections, loose recall counts ground-truth boxes hit, so several
//!   detections on one post are all true positives.
//!
//! Conventions: a ratio with an empty denominator is 0 (no detections gives
//! precision 0; no ground truth gives recall 0). A NaN score ranks below every
//! other score. This module also matches predicted missing posts to labelled
//! ones ([`match_points`]) and predicted unprotected edges to labelled open
//! spans ([`match_segments`]). It does not run detectors or read files other than
//! through [`evaluate_dataset`]'s in-memory [`Dataset`].

use std::collections::HashMap;

use railwatch_core::dataset::POST_CATEGORY;
use railwatch_core::{BBox, Dataset, Point};
use serde::{Deserialize, Serialize};

use crate::error::{DataError, MAX_LISTED};
use crate::results::CocoResult;

/// Ground truth and detections of one image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImageEval {
    /// Boxes that count (recall is measured on them).
    pub gt: Vec<BBox>,
    /// Don't-care boxes: detections on them are neither right nor wrong.
    pub ignored: Vec<BBox>,
    /// Detections with their scores (larger is more confident).
    pub dets: Vec<(BBox, f32)>,
}

/// One point of the strict precision–recall curve: the metrics when every
/// detection with score `>= score` is kept.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PrPoint {
    pub score: f32,
    pub precision: f64,
    pub recall: f64,
}

/// Strict (PASCAL VOC) results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrictMetrics {
    /// Detections matched one-to-one to a counted box.
    pub tp: usize,
    /// Detections matching nothing (including duplicates of a matched box).
    pub fp: usize,
    /// Counted boxes no detection was matched to.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// Counted ground-truth boxes.
    pub n_gt: usize,
    /// Detections given (including dropped ones).
    pub n_det: usize,
    /// Detections dropped because they matched a don't-care box.
    pub n_dropped: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// All-point interpolated average precision (VOC2010+).
    pub ap: f64,
    /// Precision and recall at each distinct score, highest score first.
    pub curve: Vec<PrPoint>,
}

/// Loose (the paper's) results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LooseMetrics {
    /// Detections intersecting at least one counted box.
    pub tp: usize,
    /// Detections intersecting no box at all.
    pub fp: usize,
    /// Counted boxes no detection intersects.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// Counted boxes some detection intersects.
    pub gt_hit: usize,
    pub n_gt: usize,
    pub n_det: usize,
    /// Detections intersecting only don't-care boxes.
    pub n_dropped: usize,
    /// `tp / (tp + fp)`.
    pub precision: f64,
    /// `gt_hit / n_gt`.
    pub recall: f64,
    pub f1: f64,
}

/// Strict and loose metrics of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalMetrics {
    /// The IoU threshold of the strict matching.
    pub iou: f32,
    pub n_images: usize,
    pub strict: StrictMetrics,
    pub loose: LooseMetrics,
}

/// `num / den`, or 0 for an empty denominator.
fn ratio(num: usize, den: usize) -> f64 {
    if den == 0 {
        0.0
    } else {
        num as f64 / den as f64
    }
}

fn f1_of(p: f64, r: f64) -> f64 {
    if p + r <= 0.0 {
        0.0
    } else {
        2.0 * p * r / (p + r)
    }
}

/// The score used for ranking: NaN ranks lowest, and `-0.0` equals `0.0`.
fn rank_key(s: f32) -> f32 {
    if s.is_nan() {
        f32::NEG_INFINITY
    } else {
        s + 0.0
    }
}

/// What strict matching made of one detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Tp,
    Fp,
    Dropped,
}

/// True when `a` and `b` overlap enough for a strict match.
fn strict_hit(a: &BBox, b: &BBox, iou: f32) -> bool {
    let v = a.iou(b);
    v > 0.0 && v >= iou
}

/// Strict matching of one image: `(rank key, outcome)` per detection, in rank order.
fn match_strict(img: &ImageEval, iou: f32) -> Vec<(f32, Outcome)> {
    match_strict_gt(img, iou).0
}

/// [`match_strict`], also saying which ground-truth boxes were matched.
fn match_strict_gt(img: &ImageEval, iou: f32) -> (Vec<(f32, Outcome)>, Vec<bool>) {
    let mut order: Vec<usize> = (0..img.dets.len()).collect();
    // Stable sort: equal scores keep input order, so ties are deterministic.
    order.sort_by(|&a, &b| rank_key(img.dets[b].1).total_cmp(&rank_key(img.dets[a].1)));
    let mut taken = vec![false; img.gt.len()];
    let mut out = Vec::with_capacity(order.len());
    for i in order {
        let (det, score) = img.dets[i];
        let mut best: Option<(usize, f32)> = None;
        for (g, gt) in img.gt.iter().enumerate() {
            if taken[g] {
                continue;
            }
            let v = det.iou(gt);
            if v > 0.0 && v >= iou && best.is_none_or(|(_, bv)| v > bv) {
                best = Some((g, v));
            }
        }
        let outcome = if let Some((g, _)) = best {
            taken[g] = true;
            Outcome::Tp
        } else if img.ignored.iter().any(|ig| strict_hit(&det, ig, iou)) {
            Outcome::Dropped
        } else {
            Outcome::Fp
        };
        out.push((rank_key(score), outcome));
    }
    (out, taken)
}

/// Strict recall of the ground-truth boxes whose height lies in `[min_h, max_h)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeightBin {
    pub min_h: f32,
    pub max_h: f32,
    /// Ground-truth boxes of this height.
    pub n_gt: usize,
    /// Of those, matched one-to-one at the IoU threshold.
    pub tp: usize,
    pub recall: f64,
}

/// Strict recall by ground-truth box height: one bin per interval between
/// consecutive `edges` (sorted; heights outside the first and last edge are
/// not counted), with the same one-to-one matching as [`evaluate`]. Small
/// objects are where sliding-window detectors lose most; this says how much.
///
/// ```
/// use railwatch_core::BBox;
/// use railwatch_data::eval::{recall_by_height, ImageEval};
/// let img = ImageEval {
///     gt: vec![BBox::new(0.0, 0.0, 4.0, 20.0), BBox::new(50.0, 0.0, 10.0, 60.0)],
///     ignored: vec![],
///     dets: vec![(BBox::new(50.0, 0.0, 10.0, 60.0), 0.9)],
/// };
/// let bins = recall_by_height(&[img], 0.5, &[0.0, 40.0, 1000.0]);
/// assert_eq!((bins[0].n_gt, bins[0].tp), (1, 0));
/// assert_eq!((bins[1].n_gt, bins[1].tp, bins[1].recall), (1, 1, 1.0));
/// ```
pub fn recall_by_height(images: &[ImageEval], iou: f32, edges: &[f32]) -> Vec<HeightBin> {
    let mut bins: Vec<HeightBin> = edges
        .windows(2)
        .map(|e| HeightBin {
            min_h: e[0],
            max_h: e[1],
            n_gt: 0,
            tp: 0,
            recall: 0.0,
        })
        .collect();
    for img in images {
        let (_, taken) = match_strict_gt(img, iou);
        for (g, hit) in img.gt.iter().zip(taken) {
            if let Some(b) = bins.iter_mut().find(|b| g.h >= b.min_h && g.h < b.max_h) {
                b.n_gt += 1;
                b.tp += usize::from(hit);
            }
        }
    }
    for b in &mut bins {
        b.recall = ratio(b.tp, b.n_gt);
    }
    bins
}

/// Cumulative strict counts at each distinct score, highest first: `(score, tp, fp)`.
fn strict_steps(images: &[ImageEval], iou: f32) -> Vec<(f32, usize, usize)> {
    let mut all: Vec<(f32, bool)> = images
        .iter()
        .flat_map(|img| match_strict(img, iou))
        .filter(|(_, o)| *o != Outcome::Dropped)
        .map(|(s, o)| (s, o == Outcome::Tp))
        .collect();
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut steps: Vec<(f32, usize, usize)> = Vec::new();
    let (mut tp, mut fp) = (0usize, 0usize);
    for (i, &(s, is_tp)) in all.iter().enumerate() {
        if is_tp {
            tp += 1;
        } else {
            fp += 1;
        }
        let last_of_group = all.get(i + 1).is_none_or(|next| next.0 != s);
        if last_of_group {
            steps.push((s, tp, fp));
        }
    }
    steps
}

fn strict_metrics(images: &[ImageEval], iou: f32) -> StrictMetrics {
    let n_gt: usize = images.iter().map(|i| i.gt.len()).sum();
    let n_det: usize = images.iter().map(|i| i.dets.len()).sum();
    let steps = strict_steps(images, iou);
    let (tp, fp) = steps.last().map_or((0, 0), |&(_, tp, fp)| (tp, fp));
    let curve: Vec<PrPoint> = steps
        .iter()
        .map(|&(score, tp, fp)| PrPoint {
            score,
            precision: ratio(tp, tp + fp),
            recall: ratio(tp, n_gt),
        })
        .collect();
    // All-point interpolation: precision at recall r is the best precision at any recall >= r.
    let mut ap = 0.0;
    let mut best_p = 0.0f64;
    let mut prev_r = 0.0;
    let mut interp = vec![0.0f64; curve.len()];
    for (k, pt) in curve.iter().enumerate().rev() {
        best_p = best_p.max(pt.precision);
        interp[k] = best_p;
    }
    for (pt, p) in curve.iter().zip(&interp) {
        ap += (pt.recall - prev_r) * p;
        prev_r = pt.recall;
    }
    let precision = ratio(tp, tp + fp);
    let recall = ratio(tp, n_gt);
    StrictMetrics {
        tp,
        fp,
        fn_: n_gt - tp,
        n_gt,
        n_det,
        n_dropped: n_det - tp - fp,
        precision,
        recall,
        f1: f1_of(precision, recall),
        ap: ap.clamp(0.0, 1.0),
        curve,
    }
}

fn loose_metrics(images: &[ImageEval]) -> LooseMetrics {
    let (mut tp, mut fp, mut dropped, mut hit, mut n_gt, mut n_det) = (0, 0, 0, 0, 0, 0);
    for img in images {
        n_gt += img.gt.len();
        n_det += img.dets.len();
        for (d, _) in &img.dets {
            if img.gt.iter().any(|g| d.intersects(g)) {
                tp += 1;
            } else if img.ignored.iter().any(|g| d.intersects(g)) {
                dropped += 1;
            } else {
                fp += 1;
            }
        }
        hit += img
            .gt
            .iter()
            .filter(|g| img.dets.iter().any(|(d, _)| d.intersects(g)))
            .count();
    }
    let precision = ratio(tp, tp + fp);
    let recall = ratio(hit, n_gt);
    LooseMetrics {
        tp,
        fp,
        fn_: n_gt - hit,
        gt_hit: hit,
        n_gt,
        n_det,
        n_dropped: dropped,
        precision,
        recall,
        f1: f1_of(precision, recall),
    }
}

/// Evaluates detections against ground truth, strictly (IoU `>= iou`) and loosely.
///
/// `iou` is the strict matching threshold (0.5 for VOC); a match always needs
/// positive overlap, even with `iou <= 0`. Every detection given is counted:
/// filter by score first to evaluate an operating point.
///
/// # Example
/// ```
/// use railwatch_core::BBox;
/// use railwatch_data::eval::{evaluate, ImageEval};
/// let img = ImageEval {
///     gt: vec![BBox::new(0.0, 0.0, 10.0, 40.0)],
///     ignored: vec![],
///     dets: vec![(BBox::new(1.0, 0.0, 10.0, 40.0), 0.9), (BBox::new(50.0, 0.0, 10.0, 40.0), 0.2)],
/// };
/// let m = evaluate(&[img], 0.5);
/// assert_eq!((m.strict.tp, m.strict.fp, m.strict.fn_), (1, 1, 0));
/// assert_eq!(m.strict.precision, 0.5);
/// ```
pub fn evaluate(images: &[ImageEval], iou: f32) -> EvalMetrics {
    EvalMetrics {
        iou,
        n_images: images.len(),
        strict: strict_metrics(images, iou),
        loose: loose_metrics(images),
    }
}

/// The score threshold that maximises strict F1, and the metrics of the detections it keeps.
///
/// Detections with score `>= threshold` are kept. Because strict matching
/// takes detections in score order, the matching of the kept ones does not
/// depend on the others, so every threshold is read off one sorted pass
/// (O(n log n)). Among equally good thresholds the highest is returned. When no
/// threshold gives a true positive, the returned threshold lies above every
/// score (nothing is kept; `f32::MAX` when there are no scores).
pub fn best_threshold(images: &[ImageEval], iou: f32) -> (f32, EvalMetrics) {
    let n_gt: usize = images.iter().map(|i| i.gt.len()).sum();
    let steps = strict_steps(images, iou);
    let mut best: Option<(f32, f64)> = None;
    for &(score, tp, fp) in &steps {
        let f1 = ratio(2 * tp, 2 * tp + fp + (n_gt - tp));
        if f1 > 0.0 && best.is_none_or(|(_, bf)| f1 > bf) {
            best = Some((score, f1));
        }
    }
    let threshold = match best {
        Some((s, _)) => s,
        None => steps.first().map_or(f32::MAX, |&(s, _, _)| next_above(s)),
    };
    let kept: Vec<ImageEval> = images
        .iter()
        .map(|img| ImageEval {
            gt: img.gt.clone(),
            ignored: img.ignored.clone(),
            dets: img
                .dets
                .iter()
                .copied()
                .filter(|&(_, s)| rank_key(s) >= threshold)
                .collect(),
        })
        .collect();
    (threshold, evaluate(&kept, iou))
}

/// The smallest finite `f32` above `s` (`f32::MAX` stays).
fn next_above(s: f32) -> f32 {
    if s >= f32::MAX {
        f32::MAX
    } else if s == f32::NEG_INFINITY {
        f32::MIN
    } else if s == 0.0 {
        f32::from_bits(1)
    } else if s > 0.0 {
        f32::from_bits(s.to_bits() + 1)
    } else {
        f32::from_bits(s.to_bits() - 1)
    }
}

/// Builds the per-image evaluation input from a COCO ground truth and results list.
///
/// Images are in the ground truth's order. Only the `guardrail_post`
/// category counts, in the ground truth and in the detections; annotations
/// flagged `iscrowd` or `ignore` are don't-care boxes.
///
/// # Errors
/// [`DataError::NoPostCategory`] when the ground truth has no `guardrail_post`
/// category, [`DataError::UnknownImages`] naming the image ids of detections
/// that are not in the ground truth.
pub fn images_for_eval(gt: &Dataset, dets: &[CocoResult]) -> Result<Vec<ImageEval>, DataError> {
    let cat = gt
        .categories
        .iter()
        .find(|c| c.name == POST_CATEGORY)
        .map(|c| c.id)
        .ok_or_else(|| DataError::NoPostCategory {
            name: POST_CATEGORY.to_string(),
        })?;
    let index: HashMap<u64, usize> = gt
        .images
        .iter()
        .enumerate()
        .map(|(i, im)| (im.id, i))
        .collect();
    let mut out = vec![ImageEval::default(); gt.images.len()];
    for a in gt.annotations.iter().filter(|a| a.category_id == cat) {
        if let Some(&i) = index.get(&a.image_id) {
            if a.is_ignored() {
                out[i].ignored.push(a.bbox);
            } else {
                out[i].gt.push(a.bbox);
            }
        }
    }
    let mut unknown: Vec<u64> = Vec::new();
    let mut n_unknown = 0;
    for d in dets {
        match index.get(&d.image_id) {
            Some(&i) => {
                if d.category_id == cat {
                    out[i].dets.push((d.bbox, d.score));
                }
            }
            None => {
                n_unknown += 1;
                if unknown.len() < MAX_LISTED && !unknown.contains(&d.image_id) {
                    unknown.push(d.image_id);
                }
            }
        }
    }
    if n_unknown > 0 {
        return Err(DataError::UnknownImages {
            count: n_unknown,
            ids: unknown,
        });
    }
    Ok(out)
}

/// Evaluates a COCO results list against a COCO ground truth (see [`images_for_eval`], [`evaluate`]).
///
/// # Errors
/// As [`images_for_eval`].
pub fn evaluate_dataset(
    gt: &Dataset,
    dets: &[CocoResult],
    iou: f32,
) -> Result<EvalMetrics, DataError> {
    Ok(evaluate(&images_for_eval(gt, dets)?, iou))
}

/// Result of matching predicted missing posts to labelled ones.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PointMatch {
    pub tp: usize,
    pub fp: usize,
    #[serde(rename = "fn")]
    pub fn_: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

impl PointMatch {
    fn from_counts(tp: usize, fp: usize, fn_: usize) -> Self {
        let precision = ratio(tp, tp + fp);
        let recall = ratio(tp, tp + fn_);
        PointMatch {
            tp,
            fp,
            fn_,
            precision,
            recall,
            f1: f1_of(precision, recall),
        }
    }
}

impl std::iter::Sum for PointMatch {
    /// Pools the counts of several images and recomputes the ratios.
    fn sum<I: Iterator<Item = PointMatch>>(iter: I) -> Self {
        let (tp, fp, fn_) = iter.fold((0, 0, 0), |(a, b, c), m| (a + m.tp, b + m.fp, c + m.fn_));
        PointMatch::from_counts(tp, fp, fn_)
    }
}

/// Matches predicted missing-post boxes to labelled ones by their centres.
///
/// A prediction hits a labelled box when its centre lies within one post
/// height (the labelled box's height) of the labelled centre. Pairs are
/// assigned one-to-one, closest first (ties by index). Sum several images'
/// results with `.sum()` to pool their counts.
///
/// # Example
/// ```
/// use railwatch_core::BBox;
/// use railwatch_data::eval::match_points;
/// let gt = [BBox::new(100.0, 50.0, 8.0, 30.0)];
/// let pred = [BBox::new(110.0, 55.0, 8.0, 30.0), BBox::new(400.0, 50.0, 8.0, 30.0)];
/// let m = match_points(&pred, &gt);
/// assert_eq!((m.tp, m.fp, m.fn_), (1, 1, 0));
/// ```
pub fn match_points(pred: &[BBox], gt: &[BBox]) -> PointMatch {
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (g, gb) in gt.iter().enumerate() {
        let radius = gb.h.abs();
        for (p, pb) in pred.iter().enumerate() {
            let d = pb.center().distance(gb.center());
            if d <= radius {
                pairs.push((d, g, p));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut g_used = vec![false; gt.len()];
    let mut p_used = vec![false; pred.len()];
    let mut tp = 0;
    for (_, g, p) in pairs {
        if !g_used[g] && !p_used[p] {
            g_used[g] = true;
            p_used[p] = true;
            tp += 1;
        }
    }
    PointMatch::from_counts(tp, pred.len() - tp, gt.len() - tp)
}

/// Result of matching predicted unprotected edges to labelled open spans, by length.
///
/// Lengths are in pixels along the segments. Precision is the share of the
/// predicted length that lies on a labelled open span, recall the share of the
/// labelled open-span length that a prediction covers.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SegmentMatch {
    pub predicted_px: f64,
    pub predicted_on_truth_px: f64,
    pub truth_px: f64,
    pub truth_covered_px: f64,
}

impl SegmentMatch {
    pub fn precision(&self) -> f64 {
        if self.predicted_px > 0.0 {
            self.predicted_on_truth_px / self.predicted_px
        } else {
            0.0
        }
    }

    pub fn recall(&self) -> f64 {
        if self.truth_px > 0.0 {
            self.truth_covered_px / self.truth_px
        } else {
            0.0
        }
    }

    /// Harmonic mean of [`Self::precision`] and [`Self::recall`] (0 when both are).
    pub fn f1(&self) -> f64 {
        f1_of(self.precision(), self.recall())
    }
}

impl std::ops::AddAssign for SegmentMatch {
    /// Pools the lengths of another image.
    fn add_assign(&mut self, o: SegmentMatch) {
        self.predicted_px += o.predicted_px;
        self.predicted_on_truth_px += o.predicted_on_truth_px;
        self.truth_px += o.truth_px;
        self.truth_covered_px += o.truth_covered_px;
    }
}

/// Distance from `p` to the segment `s`.
fn to_segment(p: Point, s: &[Point; 2]) -> f32 {
    let (dx, dy) = (s[1].x - s[0].x, s[1].y - s[0].y);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p.x - s[0].x) * dx + (p.y - s[0].y) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(Point::new(s[0].x + t * dx, s[0].y + t * dy))
}

/// Length of `from` (sampled every `step` pixels) lying within `tol` pixels of some segment of `to`,
/// leaving out what lies within `tol` of `skip` and of no segment of `to`.
fn length_near(
    from: &[[Point; 2]],
    to: &[[Point; 2]],
    skip: &[[Point; 2]],
    tol: f32,
    step: f32,
) -> (f64, f64) {
    let (mut total, mut near) = (0.0f64, 0.0f64);
    for s in from {
        let len = s[0].distance(s[1]);
        if !len.is_finite() || len <= 0.0 {
            continue;
        }
        let n = (len / step).ceil().max(1.0) as usize;
        let piece = f64::from(len) / n as f64;
        for i in 0..n {
            let t = (i as f32 + 0.5) / n as f32;
            let p = Point::new(
                s[0].x + t * (s[1].x - s[0].x),
                s[0].y + t * (s[1].y - s[0].y),
            );
            if to.iter().any(|q| to_segment(p, q) <= tol) {
                near += piece;
            } else if skip.iter().any(|q| to_segment(p, q) <= tol) {
                continue;
            }
            total += piece;
        }
    }
    (total, near)
}

/// Matches predicted unprotected edges to labelled open spans of one image by
/// length: a point of a predicted edge is right when it lies within `tol_px`
/// of a labelled open span, a point of a labelled span is found when it lies
/// within `tol_px` of a prediction (both sampled every 4 px).
///
/// ```
/// use railwatch_core::Point;
/// use railwatch_data::eval::match_segments;
///
/// let truth = [[Point::new(0.0, 100.0), Point::new(400.0, 100.0)]];
/// // Half of it found, plus as much again on an enclosed floor.
/// let pred = [
///     [Point::new(0.0, 103.0), Point::new(200.0, 103.0)],
///     [Point::new(0.0, 300.0), Point::new(200.0, 300.0)],
/// ];
/// let m = match_segments(&pred, &truth, 8.0);
/// assert!((m.precision() - 0.5).abs() < 0.01);
/// // The tolerance reaches a few pixels past the found half.
/// assert!(m.recall() > 0.5 && m.recall() < 0.53);
/// ```
pub fn match_segments(pred: &[[Point; 2]], truth: &[[Point; 2]], tol_px: f32) -> SegmentMatch {
    match_segments_with(pred, truth, &[], tol_px)
}

/// [`match_segments`] with don't-care segments (open spans of lines nobody
/// can trace): predicted length within `tol_px` of one and of no labelled
/// open span counts neither as right nor as wrong.
pub fn match_segments_with(
    pred: &[[Point; 2]],
    truth: &[[Point; 2]],
    dont_care: &[[Point; 2]],
    tol_px: f32,
) -> SegmentMatch {
    const STEP_PX: f32 = 4.0;
    let (predicted_px, predicted_on_truth_px) =
        length_near(pred, truth, dont_care, tol_px, STEP_PX);
    let (truth_px, truth_covered_px) = length_near(truth, pred, &[], tol_px, STEP_PX);
    SegmentMatch {
        predicted_px,
        predicted_on_truth_px,
        truth_px,
        truth_covered_px,
    }
}

#[cfg(test)]
mod tests;
