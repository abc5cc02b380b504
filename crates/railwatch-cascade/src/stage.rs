//! One stage of the cascade: Gentle AdaBoost weak learners added until the
//! stage keeps `true_positive_rate` of its positives while passing at most
//! `false_alarm_rate` of its negatives.
//!
//! After each new weak learner the stage threshold is set from the sorted
//! positive scores so that exactly the allowed number of positives falls
//! below it; the stage is done when its false-alarm rate at that threshold is
//! low enough, or when the cap on weak learners is hit (then the rate reached
//! is recorded and the cascade trainer decides what to do).
//!
//! With held-out positives ([`train_stage_with_holdout`]: posts of images
//! whose posts the learners never see), the threshold is the lower of the
//! two: the stage keeps `true_positive_rate` of its training positives and of
//! the held-out ones. A stage fitted on a few dozen scenes scores the posts
//! of those scenes higher than those of new ones, so a threshold set on its
//! own positives alone rejects more than its share of new scenes' posts, and
//! twenty stages compound that.
//!
//! This module does not choose the stage's samples; see [`crate::train`].

use serde::{Deserialize, Serialize};

use crate::boost::{BoostConfig, Booster, Tree};
use crate::features::{BinnedFeatures, BinningConfig, FeatureMatrix, FeatureSource};

/// Targets and limits of one stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StageConfig {
    /// Fraction of the stage's positives it must pass (MATLAB's TruePositiveRate).
    pub true_positive_rate: f64,
    /// Largest fraction of the stage's negatives it may pass (MATLAB's FalseAlarmRate).
    pub false_alarm_rate: f64,
    /// Weak learners per stage at most.
    pub max_weak_learners: usize,
    /// The weak learners and their training.
    pub boost: BoostConfig,
    /// Feature quantisation for the split search.
    pub binning: BinningConfig,
}

impl Default for StageConfig {
    fn default() -> Self {
        Self {
            true_positive_rate: 0.995,
            false_alarm_rate: 0.5,
            max_weak_learners: 64,
            // Depth-2 trees: on synthetic scenes they reach the stage targets with
            // about half the learners of stumps and train faster.
            boost: BoostConfig {
                max_depth: 2,
                ..BoostConfig::default()
            },
            binning: BinningConfig::default(),
        }
    }
}

/// A trained stage: a boosted sum of trees and the threshold it must reach.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CascadeStage {
    /// The weak learners, summed in this order.
    pub learners: Vec<Tree>,
    /// A window passes when its sum is `>= threshold`.
    pub threshold: f32,
    /// Fraction of the stage's training positives that pass.
    pub hit_rate: f64,
    /// Fraction of the stage's training negatives that pass.
    pub false_alarm_rate: f64,
    /// Fraction of the held-out positives that pass (`None` without them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_hit_rate: Option<f64>,
}

impl CascadeStage {
    /// The stage's boosted score for one sample (before the threshold).
    #[inline]
    pub fn score<S: FeatureSource + ?Sized>(&self, x: &S) -> f32 {
        let mut s = 0.0f32;
        for t in &self.learners {
            s += t.eval(x);
        }
        s
    }

    /// True when the sample passes this stage.
    pub fn passes<S: FeatureSource + ?Sized>(&self, x: &S) -> bool {
        self.score(x) >= self.threshold
    }
}

/// Why a stage cannot be trained.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StageError {
    #[error("stage training needs positives and negatives (got {positives} positives, {negatives} negatives)")]
    EmptyClass { positives: usize, negatives: usize },
    #[error("labels ({labels}) and samples ({samples}) differ in number")]
    LabelCount { labels: usize, samples: usize },
    #[error("no feature separates the stage's samples (all features constant)")]
    NoSplit,
}

/// Trains one stage on the samples of `x` labelled by `positive`.
///
/// # Errors
/// [`StageError`] when a class is empty, the label count is wrong, or no weak
/// learner can be fitted at all.
pub fn train_stage(
    x: &FeatureMatrix,
    positive: &[bool],
    cfg: &StageConfig,
) -> Result<CascadeStage, StageError> {
    train_stage_with_holdout(x, positive, &[], cfg)
}

/// [`train_stage`], with the threshold also keeping `true_positive_rate` of
/// the held-out positives `holdout` (descriptors the learners are not fitted
/// on; see the module documentation). With `holdout` empty it is
/// [`train_stage`].
///
/// # Errors
/// As [`train_stage`].
pub fn train_stage_with_holdout(
    x: &FeatureMatrix,
    positive: &[bool],
    holdout: &[&[f32]],
    cfg: &StageConfig,
) -> Result<CascadeStage, StageError> {
    if positive.len() != x.n_samples() {
        return Err(StageError::LabelCount {
            labels: positive.len(),
            samples: x.n_samples(),
        });
    }
    let n_pos = positive.iter().filter(|&&p| p).count();
    let n_neg = positive.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return Err(StageError::EmptyClass {
            positives: n_pos,
            negatives: n_neg,
        });
    }
    let binned = BinnedFeatures::new(x, &cfg.binning);
    let mut booster = Booster::new(&binned, positive, cfg.boost);
    // Positives allowed to fall below the threshold.
    let allowed_misses = misses_allowed(cfg.true_positive_rate, n_pos);
    let holdout_misses = misses_allowed(cfg.true_positive_rate, holdout.len());
    // The held-out positives' partial sums, one learner added per round.
    let mut held = vec![0.0f32; holdout.len()];
    let mut held_sorted = Vec::with_capacity(holdout.len());
    let mut learners = Vec::new();
    let mut stage = None;
    while learners.len() < cfg.max_weak_learners.max(1) {
        let Some(t) = booster.round() else { break };
        for (s, h) in held.iter_mut().zip(holdout) {
            *s += t.eval(*h);
        }
        learners.push(t);
        let scores = booster.scores();
        let mut pos: Vec<f32> = scores
            .iter()
            .zip(positive)
            .filter_map(|(&s, &p)| p.then_some(s))
            .collect();
        pos.sort_unstable_by(f32::total_cmp);
        let mut threshold = pos[allowed_misses];
        let mut holdout_hit_rate = None;
        if !held.is_empty() {
            held_sorted.clear();
            held_sorted.extend_from_slice(&held);
            held_sorted.sort_unstable_by(f32::total_cmp);
            threshold = threshold.min(held_sorted[holdout_misses]);
            let kept = held.iter().filter(|&&s| s >= threshold).count();
            holdout_hit_rate = Some(kept as f64 / held.len() as f64);
        }
        let hits = pos.iter().filter(|&&s| s >= threshold).count();
        let alarms = scores
            .iter()
            .zip(positive)
            .filter(|(&s, &p)| !p && s >= threshold)
            .count();
        let far = alarms as f64 / n_neg as f64;
        stage = Some((threshold, hits as f64 / n_pos as f64, far, holdout_hit_rate));
        if far <= cfg.false_alarm_rate {
            break;
        }
    }
    let (threshold, hit_rate, false_alarm_rate, holdout_hit_rate) =
        stage.ok_or(StageError::NoSplit)?;
    Ok(CascadeStage {
        learners,
        threshold,
        hit_rate,
        false_alarm_rate,
        holdout_hit_rate,
    })
}

/// Positives of `n` that may fall below a threshold keeping
/// `true_positive_rate` of them (at most `n - 1`).
fn misses_allowed(true_positive_rate: f64, n: usize) -> usize {
    let m = (((1.0 - true_positive_rate.clamp(0.0, 1.0)) * n as f64) + 1e-9).floor() as usize;
    m.min(n.saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::rng::SplitMix64;

    /// Positives: features 0 and 3 high on average; negatives: uniform. Overlapping.
    fn blobs(n_pos: usize, n_neg: usize, seed: u64) -> (FeatureMatrix, Vec<bool>) {
        let mut rng = SplitMix64::new(seed);
        let mut u = move || (rng.next_u64() % 10_000) as f32 / 10_000.0;
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for i in 0..n_pos + n_neg {
            let p = i < n_pos;
            let mut r: Vec<f32> = (0..8).map(|_| u()).collect();
            if p {
                r[0] = 0.5 + 0.5 * r[0];
                r[3] = 0.4 + 0.6 * r[3];
            }
            rows.push(r);
            y.push(p);
        }
        (FeatureMatrix::from_rows(&rows, 8).unwrap(), y)
    }

    #[test]
    fn stage_meets_its_hit_rate_on_its_training_positives() {
        let (m, y) = blobs(600, 1200, 11);
        let cfg = StageConfig::default();
        let st = train_stage(&m, &y, &cfg).unwrap();
        let (mut hits, mut alarms) = (0usize, 0usize);
        for (i, &p) in y.iter().enumerate() {
            let pass = st.passes(&m.row(i));
            if p && pass {
                hits += 1;
            }
            if !p && pass {
                alarms += 1;
            }
        }
        let hit_rate = hits as f64 / 600.0;
        let far = alarms as f64 / 1200.0;
        assert!(hit_rate >= cfg.true_positive_rate, "hit rate {hit_rate}");
        assert!(far <= cfg.false_alarm_rate, "false alarms {far}");
        // The recorded rates are the ones measured by evaluating the stage.
        assert_eq!(st.hit_rate, hit_rate);
        assert_eq!(st.false_alarm_rate, far);
        assert!(st.learners.len() < cfg.max_weak_learners);
    }

    #[test]
    fn held_out_positives_of_another_look_keep_the_hit_rate_too() {
        let (m, y) = blobs(600, 1200, 11);
        let cfg = StageConfig::default();
        let plain = train_stage(&m, &y, &cfg).unwrap();
        // Held-out posts that look weaker than the fitted ones: feature 0 lower.
        let mut rng = SplitMix64::new(3);
        let mut u = move || (rng.next_u64() % 10_000) as f32 / 10_000.0;
        let held: Vec<Vec<f32>> = (0..300)
            .map(|_| {
                let mut r: Vec<f32> = (0..8).map(|_| u()).collect();
                r[0] = 0.3 + 0.5 * r[0];
                r[3] = 0.4 + 0.6 * r[3];
                r
            })
            .collect();
        let rows: Vec<&[f32]> = held.iter().map(Vec::as_slice).collect();
        let plain_kept = rows.iter().filter(|r| plain.passes(**r)).count();
        assert!(
            (plain_kept as f64) < cfg.true_positive_rate * 300.0,
            "the fixture must be one a plain stage loses: {plain_kept} of 300 kept"
        );
        let st = train_stage_with_holdout(&m, &y, &rows, &cfg).unwrap();
        let kept = rows.iter().filter(|r| st.passes(**r)).count();
        let rate = kept as f64 / 300.0;
        assert!(rate >= cfg.true_positive_rate, "held-out hit rate {rate}");
        assert_eq!(st.holdout_hit_rate, Some(rate));
        // Still its own hit rate on the fitted positives, measured as recorded.
        let hits = (0..600).filter(|&i| st.passes(&m.row(i))).count();
        assert!(st.hit_rate >= cfg.true_positive_rate);
        assert_eq!(st.hit_rate, hits as f64 / 600.0);
        // Without held-out positives it is the plain stage.
        assert_eq!(train_stage_with_holdout(&m, &y, &[], &cfg).unwrap(), plain);
        assert_eq!(plain.holdout_hit_rate, None);
    }

    #[test]
    fn weak_learner_cap_is_respected_and_rates_recorded() {
        // Inseparable classes: the cap stops the stage above the target rate.
        let (m, mut y) = blobs(400, 400, 5);
        let mut rng = SplitMix64::new(9);
        for v in y.iter_mut() {
            *v = rng.below(2) == 0;
        }
        let cfg = StageConfig {
            max_weak_learners: 3,
            ..StageConfig::default()
        };
        let st = train_stage(&m, &y, &cfg).unwrap();
        assert_eq!(st.learners.len(), 3);
        assert!(st.false_alarm_rate > cfg.false_alarm_rate);
        assert!(st.hit_rate >= cfg.true_positive_rate);
    }

    #[test]
    fn empty_class_is_an_error() {
        let (m, _) = blobs(3, 0, 1);
        let err = train_stage(&m, &[true, true, true], &StageConfig::default()).unwrap_err();
        assert!(matches!(err, StageError::EmptyClass { negatives: 0, .. }));
    }
}
