//! Choosing the ubiquity threshold and the detector-score weight on validation floors.
//!
//! A [`TuneCase`] is one floor's detections with a flag per detection saying
//! whether it is a true post (the caller matches detections to ground truth).
//! [`tune`] grid-searches the threshold (as a quantile of the training gaps'
//! log-densities) and the score weight, scoring each pair by the F1 of the
//! kept detections pooled over all cases ([`evaluate`]). Ties keep the earlier
//! grid point, so the grids are ordered from the most conservative choice.
//!
//! [`tune_detector`] tunes one detector's [`DetectorTuning`] (threshold, score
//! weight, a score above which detections are always kept, and a smallest floor
//! the stage acts on) the same way, but scores image-level F1 and keeps, among
//! near-best grid points, the one that drops the fewest detections.

use railwatch_core::{Detection, FloorLine, VanishingPoint};
use serde::{Deserialize, Serialize};

use crate::model::{quantile, DetectorTuning, SpacingModel};
use crate::select::{protected, select};
use railwatch_core::DetectorKind;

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

/// The grids searched by [`tune_detector`], on top of [`TuneGrid`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DetectorGrid {
    pub base: TuneGrid,
    /// `keep_score` candidates as quantiles of the cases' detection scores
    /// (`None`: no keep rule; 0 keeps everything, i.e. the stage does nothing).
    pub keep_quantiles: Vec<Option<f64>>,
    /// `min_dets` candidates.
    pub min_dets: Vec<usize>,
    /// Among grid points within this much F1 of the best, the one keeping the
    /// most detections wins: removing a detection is the riskier choice on
    /// images the detector was not trained on. The detections tuned on are the
    /// detector's own training images, where it is more right than anywhere
    /// else; measured with an SVM trained on 30 synthetic 1080p scenes
    /// (`stage_eval` with `STAGE_EVAL_TOLS`), held-out spacing-row F1 on 10
    /// default / 10 hard-style scenes: 0.001: 0.581 / 0.435; 0.003: 0.587 /
    /// 0.439; 0.005: 0.585 / 0.440; 0.01: 0.586 / 0.443 (floors row: 0.581 /
    /// 0.446). The most conservative of these is the default.
    pub f1_tolerance: f64,
}

impl Default for DetectorGrid {
    fn default() -> Self {
        Self {
            base: TuneGrid::default(),
            keep_quantiles: vec![
                Some(0.0),
                Some(0.25),
                Some(0.5),
                Some(0.75),
                Some(0.9),
                None,
            ],
            min_dets: vec![2, 4, 6],
            f1_tolerance: 0.01,
        }
    }
}

/// Tunes threshold, score weight, keep score and smallest floor for `kind`'s
/// detections on `validation` (cases holding that detector's detections).
///
/// Returns the tuning and its score; the grid's conservative choice is
/// described at [`DetectorGrid::f1_tolerance`]. With no cases the model's
/// current parameters for `kind` come back.
///
/// `outside` holds the counts the selection cannot change (true and false
/// detections on no case's floor, labelled posts never detected); they are
/// added to every grid point's counts so that F1 is the image-level F1.
pub fn tune_detector(
    model: &SpacingModel,
    kind: DetectorKind,
    validation: &[TuneCase],
    outside: &TuneScore,
    grid: &DetectorGrid,
) -> (DetectorTuning, TuneScore) {
    let current = model.tuning_for(kind);
    if validation.is_empty() {
        return (current, TuneScore::default());
    }
    let lds: Vec<f64> = model
        .training_gaps
        .iter()
        .map(|&g| model.table.log_density(f64::from(g)))
        .collect();
    let scores: Vec<f64> = validation
        .iter()
        .flat_map(|c| c.dets.iter().map(|d| f64::from(d.score)))
        .collect();
    let mut points: Vec<(DetectorTuning, TuneScore)> = Vec::new();
    let mut m = model.clone();
    for &q in &grid.base.threshold_quantiles {
        let Some(threshold) = quantile(&lds, q) else {
            continue;
        };
        for &score_weight in &grid.base.score_weights {
            // The chain does not depend on the keep rules: run the DP once, add them after.
            let mut t = DetectorTuning {
                detector: kind,
                threshold,
                score_weight,
                keep_score: None,
                min_dets: 0,
                missing_evidence_ratio: current.missing_evidence_ratio,
                recover_score: current.recover_score,
                min_responsibility: current.min_responsibility,
            };
            m.set_tuning(t);
            let chains: Vec<Vec<bool>> = validation
                .iter()
                .map(|c| {
                    let mut k = vec![false; c.dets.len()];
                    for i in select(&m, &c.line, c.vp.as_ref(), &c.dets).kept {
                        k[i] = true;
                    }
                    k
                })
                .collect();
            for &kq in &grid.keep_quantiles {
                t.keep_score = match kq {
                    Some(q) => match quantile(&scores, q) {
                        Some(s) => Some(s as f32),
                        None => continue,
                    },
                    None => None,
                };
                for &min_dets in &grid.min_dets {
                    t.min_dets = min_dets;
                    let kept: Vec<Vec<bool>> = validation
                        .iter()
                        .zip(&chains)
                        .map(|(c, ch)| {
                            ch.iter()
                                .zip(&c.dets)
                                .map(|(&k, d)| k || protected(&t, c.dets.len(), d.score))
                                .collect()
                        })
                        .collect();
                    points.push((t, score_kept(validation, &kept, outside)));
                }
            }
        }
    }
    let best_f1 = points.iter().map(|p| p.1.f1).fold(0.0f64, f64::max);
    let chosen = points
        .iter()
        .filter(|p| p.1.f1 >= best_f1 - grid.f1_tolerance)
        .fold(None::<&(DetectorTuning, TuneScore)>, |acc, p| match acc {
            Some(a) if a.1.tp + a.1.fp >= p.1.tp + p.1.fp => Some(a),
            _ => Some(p),
        })
        .copied()
        .unwrap_or((current, TuneScore::default()));
    tracing::debug!(?kind, tuning = ?chosen.0, f1 = chosen.1.f1, "spacing tuned for a detector");
    chosen
}

/// F1 of the detections `model` keeps, pooled over `cases`.
pub fn evaluate(model: &SpacingModel, cases: &[TuneCase]) -> TuneScore {
    let kept: Vec<Vec<bool>> = cases
        .iter()
        .map(|c| {
            let mut k = vec![false; c.dets.len()];
            for i in select(model, &c.line, c.vp.as_ref(), &c.dets).kept {
                k[i] = true;
            }
            k
        })
        .collect();
    score_kept(cases, &kept, &TuneScore::default())
}

/// Counts of `kept[c][i]` (detection `i` of case `c` kept) against the flags.
/// `base`'s counts are added first.
fn score_kept(cases: &[TuneCase], kept: &[Vec<bool>], base: &TuneScore) -> TuneScore {
    let mut s = TuneScore {
        tp: base.tp,
        fp: base.fp,
        fn_: base.fn_,
        ..Default::default()
    };
    for (c, kept) in cases.iter().zip(kept) {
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

    #[test]
    fn detector_tuning_switches_the_stage_off_when_it_cannot_help() {
        let model = fitted();
        let grid = DetectorGrid {
            base: TuneGrid {
                threshold_quantiles: vec![0.02, 0.1],
                score_weights: vec![0.0, 1.0],
            },
            ..Default::default()
        };
        // Regular posts with random false positives: selection helps, and the tuning
        // is stored under the detector's kind only.
        let val = cases(5);
        let none = TuneScore::default();
        let (t, s) = tune_detector(&model, DetectorKind::Svm, &val, &none, &grid);
        let keep_all_f1 = 2.0 * 12.0 / (2.0 * 12.0 + 6.0);
        assert!(s.f1 > keep_all_f1, "{t:?} {s:?}");
        let mut m = model.clone();
        m.set_tuning(t);
        assert_eq!(evaluate(&m, &val), s);
        assert_eq!(m.tuning_for(DetectorKind::Cascade).keep_score, None);
        // Every detection true, half the posts missing at random: dropping can only hurt,
        // and the chosen tuning keeps every detection.
        let mut rng = SplitMix64::new(9);
        let all_true: Vec<TuneCase> = val
            .iter()
            .map(|c| {
                let mut c = c.clone();
                let keep: Vec<bool> = c
                    .is_post
                    .iter()
                    .map(|&p| p && rng.next_f64() < 0.5)
                    .collect();
                c.dets = c
                    .dets
                    .iter()
                    .zip(&keep)
                    .filter(|(_, k)| **k)
                    .map(|(d, _)| *d)
                    .collect();
                c.is_post = vec![true; c.dets.len()];
                c
            })
            .collect();
        let (t, s) = tune_detector(&model, DetectorKind::Svm, &all_true, &none, &grid);
        assert_eq!(s.fn_, 0, "{t:?} {s:?}");
    }
}
