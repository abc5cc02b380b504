//! Choosing the ubiquity threshold and the detector-score weight on validation floors.
//!
//! A [`TuneCase`] is one floor's detections with a flag per detection saying
//! whether it is a true post (the caller matches detections to ground truth).
//! [`tune`] grid-searches the threshold (as a quantile of the training gaps'
//! log-densities) and the score weight, scoring each pair by the F1 of the
//! kept detections pooled over all cases ([`evaluate`]). Ties keep the earlier
//! grid point, so the grids are ordered from the most conservative choice.

use railwatch_core::{Detection, FloorLine, VanishingPoint};
use serde::{Deserialize, Serialize};

use crate::model::{quantile, SpacingModel};
use crate::select::select;

/// One validation floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TuneCase {
    pub line: FloorLine,
    pub vp: Option<VanishingPoint>,
    pub dets: Vec<Detection>,
    /// `is_post[i]`: detection `i` matches a labelled post.
    pub is_post: Vec<bool>,
}

/// Counts and rates of kept detections against the flags.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TuneScore {
    pub tp: usize,
    pub fp: usize,
    /// True posts among the candidates that were dropped.
    pub fn_: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

/// The grids searched by [`tune_with`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TuneGrid {
    /// Threshold candidates as quantiles of the training gaps' log-densities.
    pub threshold_quantiles: Vec<f64>,
    /// Score-weight candidates.
    pub score_weights: Vec<f64>,
}

impl Default for TuneGrid {
    fn default() -> Self {
        Self {
            threshold_quantiles: vec![0.02, 0.0, 0.005, 0.01, 0.05, 0.1, 0.2, 0.3],
            score_weights: vec![0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0],
        }
    }
}

/// F1 of the detections `model` keeps, pooled over `cases`.
pub fn evaluate(model: &SpacingModel, cases: &[TuneCase]) -> TuneScore {
    let mut s = TuneScore::default();
    for c in cases {
        let sel = select(model, &c.line, c.vp.as_ref(), &c.dets);
        let mut kept = vec![false; c.dets.len()];
        for &k in &sel.kept {
            kept[k] = true;
        }
        for (i, &k) in kept.iter().enumerate() {
            let t = c.is_post.get(i).copied().unwrap_or(false);
            match (k, t) {
                (true, true) => s.tp += 1,
                (true, false) => s.fp += 1,
                (false, true) => s.fn_ += 1,
                (false, false) => {}
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    s.precision = ratio(s.tp, s.tp + s.fp);
    s.recall = ratio(s.tp, s.tp + s.fn_);
    s.f1 = ratio(2 * s.tp, 2 * s.tp + s.fp + s.fn_);
    s
}

/// [`tune_with`] on the default grid, returning only the tuned model.
pub fn tune(model: &SpacingModel, validation: &[TuneCase]) -> SpacingModel {
    tune_with(model, validation, &TuneGrid::default()).0
}

/// Picks the threshold and score weight with the best F1 on `validation`.
///
/// Returns the model with those two values set, and its score. With no
/// validation cases the model is returned unchanged.
pub fn tune_with(
    model: &SpacingModel,
    validation: &[TuneCase],
    grid: &TuneGrid,
) -> (SpacingModel, TuneScore) {
    let mut best = (model.clone(), evaluate(model, validation));
    if validation.is_empty() {
        return best;
    }
    let lds: Vec<f64> = model
        .training_gaps
        .iter()
        .map(|&g| model.table.log_density(f64::from(g)))
        .collect();
    for &q in &grid.threshold_quantiles {
        let Some(thr) = quantile(&lds, q) else {
            continue;
        };
        for &w in &grid.score_weights {
            let mut m = model.clone();
            m.threshold = thr;
            m.score_weight = w;
            let s = evaluate(&m, validation);
            if s.f1 > best.1.f1 {
                best = (m, s);
            }
        }
    }
    tracing::debug!(
        threshold = best.0.threshold,
        weight = best.0.score_weight,
        f1 = best.1.f1,
        "spacing tuned"
    );
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::fitted;
    use railwatch_core::rng::SplitMix64;
    use railwatch_core::{BBox, DetectorKind, Point};

    /// Regular posts (score ~1) plus random false positives with lower scores.
    fn cases(seed: u64) -> Vec<TuneCase> {
        let mut rng = SplitMix64::new(seed);
        (0..8)
            .map(|_| {
                let module = 40.0 + 20.0 * rng.next_f64() as f32;
                let y = 300.0;
                let mut dets = Vec::new();
                let mut is_post = Vec::new();
                for i in 0..12 {
                    let x = 30.0 + module * i as f32;
                    dets.push(Detection::new(
                        BBox::new(x - 2.0, y - 20.0, 4.0, 20.0),
                        0.8 + 0.4 * rng.next_f32(),
                        DetectorKind::Svm,
                    ));
                    is_post.push(true);
                }
                for _ in 0..6 {
                    let x = 30.0 + module * 11.0 * rng.next_f32();
                    dets.push(Detection::new(
                        BBox::new(x - 2.0, y - 20.0, 4.0, 20.0),
                        0.4 * rng.next_f32(),
                        DetectorKind::Svm,
                    ));
                    is_post.push(false);
                }
                TuneCase {
                    line: FloorLine::new(Point::new(0.0, y), Point::new(1000.0, y), 1.0),
                    vp: None,
                    dets,
                    is_post,
                }
            })
            .collect()
    }

    #[test]
    fn tuning_never_lowers_validation_f1_and_beats_keeping_all() {
        let model = fitted();
        let val = cases(5);
        let before = evaluate(&model, &val);
        let grid = TuneGrid {
            threshold_quantiles: vec![0.02, 0.1],
            score_weights: vec![0.0, 1.0, 5.0],
        };
        let (tuned, after) = tune_with(&model, &val, &grid);
        assert!(after.f1 >= before.f1);
        assert_eq!(evaluate(&tuned, &val), after);
        // Keeping every candidate: precision 12/18.
        let keep_all_f1 = 2.0 * 12.0 / (2.0 * 12.0 + 6.0);
        assert!(after.f1 > keep_all_f1, "{after:?}");
        assert_eq!(tune_with(&model, &[], &grid).0, model);
    }
}
