//! Cascade training (Viola-Jones): stage after stage, each trained on the
//! positives the cascade still accepts and on negatives mined afresh among the
//! windows that pass every stage so far.
//!
//! The loop here is independent of images: negatives come from a
//! [`NegativeSource`]. [`crate::mining`] provides the source that scans HOG
//! pyramids of labelled training images; tests use a fixed pool of vectors.
//!
//! Training stops at the configured stage count, when too few negatives pass
//! the cascade ("negatives ran out"), when the fraction of candidate windows
//! the cascade accepts reaches the overall target, or when a stage cannot be
//! learnt. The reason is reported through [`Progress::message`] and stored in
//! the [`StagesReport`].
//!
//! With [`StageLoopConfig::block_projections`], each stage first fits its
//! block projections on its own positives and negatives
//! ([`crate::projection::fit`]); they become columns after the descriptor's
//! for that stage's boosting, and the cascade's next feature indices.

use railwatch_core::Progress;
use serde::{Deserialize, Serialize};

use crate::cascade::Cascade;
use crate::error::CascadeError;
use crate::features::FeatureMatrix;
use crate::projection::{self, BlockLayout, BlockProjection};
use crate::stage::{train_stage_with_holdout, CascadeStage, StageConfig, StageError};

/// The stage-loop parameters, named after MATLAB's `trainCascadeObjectDetector`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StageLoopConfig {
    /// NumCascadeStages: stages at most.
    pub num_cascade_stages: usize,
    /// Per-stage targets (TruePositiveRate 0.995, FalseAlarmRate 0.5) and boosting.
    pub stage: StageConfig,
    /// NegativeSamplesFactor: negatives per stage = factor x positives.
    pub negative_samples_factor: f64,
    /// Stop once the cascade accepts at most this fraction of the candidate
    /// negative windows (measured when mining the next stage's negatives).
    pub target_false_alarm_rate: f64,
    /// Stop when fewer negatives than this pass the cascade.
    pub min_negatives: usize,
    /// Seed of every random draw.
    pub seed: u64,
    /// Fit block projections for each stage (see [`crate::projection`]) on
    /// descriptors made of these blocks; `None`: single HOG values only.
    pub block_projections: Option<BlockLayout>,
}

impl Default for StageLoopConfig {
    fn default() -> Self {
        Self {
            num_cascade_stages: 20,
            stage: StageConfig::default(),
            negative_samples_factor: 2.0,
            target_false_alarm_rate: 1e-7,
            min_negatives: 20,
            seed: 0x5EED_CA5C,
            block_projections: None,
        }
    }
}

/// Samples per class the projections of a stage are fitted on at most.
const PROJECTION_SAMPLES: usize = 6000;

/// Negatives for one stage.
#[derive(Debug, Clone, Default)]
pub struct MinedNegatives {
    /// Descriptors of the chosen negative windows (all pass the cascade so far).
    pub descriptors: Vec<Vec<f32>>,
    /// Candidate windows examined (not overlapping any labelled box).
    pub examined: u64,
    /// Of those, how many the cascade accepted (the pool the descriptors were drawn from).
    pub passed: u64,
}

/// Where a stage's negatives come from.
pub trait NegativeSource {
    /// Draws up to `wanted` windows that `cascade` accepts and that are not posts,
    /// using `seed` for every random choice.
    ///
    /// # Errors
    /// Whatever reading the windows can fail with.
    fn mine(
        &mut self,
        cascade: &Cascade,
        wanted: usize,
        seed: u64,
    ) -> Result<MinedNegatives, CascadeError>;
}

/// Why training stopped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum StopReason {
    /// The configured number of stages was trained.
    StageCount { stages: usize },
    /// Fewer negatives than needed passed the cascade.
    NegativesExhausted { found: usize, needed: usize },
    /// The cascade's false-alarm rate reached the target.
    FalseAlarmRateReached { rate: f64, target: f64 },
    /// A stage could not be learnt (e.g. no feature separates its samples).
    StageFailed { stage: usize, message: String },
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::StageCount { stages } => write!(f, "trained all {stages} stages"),
            StopReason::NegativesExhausted { found, needed } => write!(
                f,
                "negatives ran out: only {found} windows pass the cascade (wanted {needed})"
            ),
            StopReason::FalseAlarmRateReached { rate, target } => write!(
                f,
                "false-alarm rate {rate:.3e} reached the target {target:.3e}"
            ),
            StopReason::StageFailed { stage, message } => {
                write!(f, "stage {stage} could not be trained: {message}")
            }
        }
    }
}

/// What training one stage found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    /// 1-based stage number.
    pub stage: usize,
    pub weak_learners: usize,
    /// Positives the stage was trained on (those the earlier stages accept).
    pub positives: usize,
    /// Negatives it was trained on.
    pub negatives: usize,
    /// Stage hit rate on its positives.
    pub hit_rate: f64,
    /// Stage false-alarm rate on its negatives.
    pub false_alarm_rate: f64,
    /// Candidate windows examined when mining this stage's negatives.
    pub windows_examined: u64,
    /// Of those, how many the earlier stages accepted.
    pub windows_passed: u64,
    /// Held-out positives that reached the stage (0 without them).
    #[serde(default)]
    pub holdout_positives: usize,
    /// Stage hit rate on them (`None` without them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_hit_rate: Option<f64>,
}

/// The record of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StagesReport {
    pub stages: Vec<StageReport>,
    pub stop: StopReason,
    /// Product of the stage hit rates.
    pub hit_rate: f64,
    /// Product of the stage false-alarm rates.
    pub false_alarm_rate: f64,
    /// Fraction of the held-out positives the whole cascade accepts (`None`
    /// without them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_hit_rate: Option<f64>,
}

/// Trains the stages of a cascade over descriptors of `n_features` values.
///
/// # Arguments
/// * `positives` — descriptors of the positive windows (mirrors and jitter included).
/// * `holdout` — descriptors of held-out positives: never fitted, they only
///   lower each stage's threshold until it also keeps its hit rate on those
///   that reach it (see [`crate::stage::train_stage_with_holdout`]); may be
///   empty.
/// * `negatives` — mines each stage's negatives among the windows the cascade accepts.
///
/// # Errors
/// [`CascadeError::NoPositives`], [`CascadeError::DescriptorLength`] for a
/// descriptor of the wrong length, [`CascadeError::NoNegatives`] when not a
/// single negative exists for the first stage, [`CascadeError::Stage`] when the
/// first stage cannot be trained, or the source's errors.
pub fn train_stages(
    positives: &[Vec<f32>],
    holdout: &[Vec<f32>],
    n_features: usize,
    negatives: &mut dyn NegativeSource,
    cfg: &StageLoopConfig,
    progress: &dyn Progress,
) -> Result<(Cascade, StagesReport), CascadeError> {
    if positives.is_empty() {
        return Err(CascadeError::NoPositives);
    }
    if let Some(p) = positives
        .iter()
        .chain(holdout)
        .find(|p| p.len() != n_features)
    {
        return Err(CascadeError::DescriptorLength {
            expected: n_features,
            got: p.len(),
        });
    }
    if !cfg.negative_samples_factor.is_finite() || cfg.negative_samples_factor <= 0.0 {
        return Err(CascadeError::Config(format!(
            "negative_samples_factor must be positive, got {}",
            cfg.negative_samples_factor
        )));
    }
    let n_features_u32 = u32::try_from(n_features)
        .map_err(|_| CascadeError::Config(format!("{n_features} features is too many")))?;
    let mut cascade = Cascade::new(n_features_u32);
    let mut reports = Vec::new();
    progress.start("cascade stages", cfg.num_cascade_stages as u64);
    let stop = loop {
        let k = cascade.len();
        if k >= cfg.num_cascade_stages {
            break StopReason::StageCount { stages: k };
        }
        let pos: Vec<&Vec<f32>> = positives
            .iter()
            .filter(|p| cascade.accepts(p.as_slice()))
            .collect();
        let held: Vec<&[f32]> = holdout
            .iter()
            .map(Vec::as_slice)
            .filter(|p| cascade.accepts(*p))
            .collect();
        let wanted = ((pos.len() as f64) * cfg.negative_samples_factor).ceil() as usize;
        let stage_seed = cfg.seed ^ (k as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mined = negatives.mine(&cascade, wanted, stage_seed)?;
        if let Some(d) = mined.descriptors.iter().find(|d| d.len() != n_features) {
            return Err(CascadeError::DescriptorLength {
                expected: n_features,
                got: d.len(),
            });
        }
        // The cascade's false-alarm rate on all candidate windows.
        if k > 0 && mined.examined > 0 {
            let far = mined.passed as f64 / mined.examined as f64;
            if far <= cfg.target_false_alarm_rate {
                break StopReason::FalseAlarmRateReached {
                    rate: far,
                    target: cfg.target_false_alarm_rate,
                };
            }
        }
        let found = mined.descriptors.len();
        if found == 0 && k == 0 {
            return Err(CascadeError::NoNegatives);
        }
        if found < cfg.min_negatives.max(1) || pos.is_empty() {
            break StopReason::NegativesExhausted {
                found,
                needed: wanted,
            };
        }
        let mut rows: Vec<&[f32]> = pos.iter().map(|p| p.as_slice()).collect();
        rows.extend(mined.descriptors.iter().map(|d| d.as_slice()));
        let labels: Vec<bool> = (0..rows.len()).map(|i| i < pos.len()).collect();
        // This stage's projections, as columns after the descriptor's.
        let fitted: Vec<BlockProjection> = match cfg.block_projections {
            Some(layout) if layout.len() == n_features => {
                let (p, n) = rows.split_at(pos.len());
                projection::fit(&layout, p, n, PROJECTION_SAMPLES)
            }
            _ => Vec::new(),
        };
        let (ext_rows, ext_held) = (
            projection::with_projections(&rows, &fitted),
            projection::with_projections(&held, &fitted),
        );
        let (rows, held): (Vec<&[f32]>, Vec<&[f32]>) = if fitted.is_empty() {
            (rows, held)
        } else {
            (
                ext_rows.iter().map(Vec::as_slice).collect(),
                ext_held.iter().map(Vec::as_slice).collect(),
            )
        };
        let width = n_features + fitted.len();
        let x = FeatureMatrix::from_rows(&rows, width).ok_or(CascadeError::DescriptorLength {
            expected: width,
            got: 0,
        })?;
        let stage = match train_stage_with_holdout(&x, &labels, &held, &cfg.stage) {
            Ok(s) => s,
            Err(source) if k == 0 => return Err(CascadeError::Stage { stage: 1, source }),
            Err(
                e @ (StageError::NoSplit
                | StageError::EmptyClass { .. }
                | StageError::LabelCount { .. }),
            ) => {
                break StopReason::StageFailed {
                    stage: k + 1,
                    message: e.to_string(),
                }
            }
        };
        let report = StageReport {
            stage: k + 1,
            weak_learners: stage.learners.len(),
            positives: pos.len(),
            negatives: found,
            hit_rate: stage.hit_rate,
            false_alarm_rate: stage.false_alarm_rate,
            windows_examined: mined.examined,
            windows_passed: mined.passed,
            holdout_positives: held.len(),
            holdout_hit_rate: stage.holdout_hit_rate,
        };
        // The stage's projection columns become the cascade's next projections.
        let first = cascade.feature_count();
        let renumber = |f: u32| {
            if f < n_features_u32 {
                f
            } else {
                first + (f - n_features_u32)
            }
        };
        let stage = CascadeStage {
            learners: stage
                .learners
                .iter()
                .map(|t| t.map_features(renumber))
                .collect(),
            ..stage
        };
        cascade.projections.extend(fitted);
        cascade.stages.push(stage);
        let held_out = match report.holdout_hit_rate {
            Some(r) => format!(
                ", {r:.4} on {} held-out positives",
                report.holdout_positives
            ),
            None => String::new(),
        };
        progress.message(&format!(
            "stage {}: {} weak learners, hit rate {:.4} on {} positives{held_out}, false-alarm rate {:.4} on {} negatives; cascade false-alarm rate {:.3e}",
            report.stage,
            report.weak_learners,
            report.hit_rate,
            report.positives,
            report.false_alarm_rate,
            report.negatives,
            cascade.false_alarm_rate()
        ));
        reports.push(report);
        progress.inc(1);
    };
    progress.message(&format!("cascade training stopped: {stop}"));
    progress.finish();
    let holdout_hit_rate = (!holdout.is_empty()).then(|| {
        let kept = holdout
            .iter()
            .filter(|p| cascade.accepts(p.as_slice()))
            .count();
        kept as f64 / holdout.len() as f64
    });
    let report = StagesReport {
        holdout_hit_rate,
        hit_rate: cascade.hit_rate(),
        false_alarm_rate: cascade.false_alarm_rate(),
        stages: reports,
        stop,
    };
    Ok((cascade, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::rng::SplitMix64;
    use railwatch_core::NoProgress;

    /// A fixed pool of negatives; every stage gets all pool members the cascade accepts.
    struct Pool(Vec<Vec<f32>>);

    impl NegativeSource for Pool {
        fn mine(
            &mut self,
            c: &Cascade,
            wanted: usize,
            seed: u64,
        ) -> Result<MinedNegatives, CascadeError> {
            let passing: Vec<&Vec<f32>> =
                self.0.iter().filter(|d| c.accepts(d.as_slice())).collect();
            let pick = SplitMix64::new(seed).sample_indices(passing.len(), wanted);
            Ok(MinedNegatives {
                descriptors: pick.iter().map(|&i| passing[i].clone()).collect(),
                examined: self.0.len() as u64,
                passed: passing.len() as u64,
            })
        }
    }

    /// Positives near a prototype in 12 features, negatives uniform.
    fn problem(seed: u64) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let mut rng = SplitMix64::new(seed);
        let pos = prototype_rows(&mut rng, 300, 0.6);
        let neg = (0..4000)
            .map(|_| (0..12).map(|_| rng.next_f32()).collect())
            .collect();
        (pos, neg)
    }

    /// `n` rows of 12 features, every third uniform in `[low, 1)`, the others in `[0, 1)`.
    fn prototype_rows(rng: &mut SplitMix64, n: usize, low: f32) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                (0..12)
                    .map(|j| {
                        if j % 3 == 0 {
                            low + (1.0 - low) * rng.next_f32()
                        } else {
                            rng.next_f32()
                        }
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn stages_with_block_projections_read_them_as_they_were_trained_on() {
        // 12 features as 2 x 2 blocks of 3 values; the positives are high in
        // every third value, so a block's projection separates them well.
        let (pos, neg) = problem(5);
        let cfg = StageLoopConfig {
            num_cascade_stages: 3,
            negative_samples_factor: 1e6,
            block_projections: Some(BlockLayout {
                block_len: 3,
                blocks_w: 2,
                blocks_h: 2,
            }),
            ..StageLoopConfig::default()
        };
        let mut pool = Pool(neg.clone());
        let (c, report) = train_stages(&pos, &[], 12, &mut pool, &cfg, &NoProgress).unwrap();
        assert_eq!(c.len(), 3);
        // Four single blocks per stage (2 rows: no pairs two rows apart; 2
        // columns: no width pairs), numbered after the descriptor's values.
        assert_eq!(c.projections.len(), 4 * 3);
        assert!(c.feature_bound() > 12, "no tree reads a projection");
        assert!(c.feature_bound() <= c.feature_count());
        // Stage k's trees, read through the cascade, pass exactly the share of
        // the positives reaching it that the stage passed in training.
        for (k, r) in report.stages.iter().enumerate() {
            let reach: Vec<&Vec<f32>> = pos
                .iter()
                .filter(|p| c.evaluate(p.as_slice()).stages_passed >= k)
                .collect();
            let pass = reach
                .iter()
                .filter(|p| c.evaluate(p.as_slice()).stages_passed > k)
                .count();
            assert_eq!(reach.len(), r.positives, "stage {k}");
            assert!(
                (pass as f64 / reach.len() as f64 - r.hit_rate).abs() < 1e-12,
                "stage {k}: {pass} of {} against {}",
                reach.len(),
                r.hit_rate
            );
        }
        // And the model file keeps them.
        let back: Cascade = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert!(back.projections == c.projections, "projections changed");
        let v = &pos[0];
        assert_eq!(back.score(v.as_slice()), c.score(v.as_slice()));
    }

    #[test]
    fn cascade_false_alarm_rate_is_the_product_of_stage_rates_on_the_mining_pool() {
        let (pos, neg) = problem(21);
        let cfg = StageLoopConfig {
            num_cascade_stages: 4,
            // Every stage sees all pool negatives still accepted.
            negative_samples_factor: 1e6,
            ..StageLoopConfig::default()
        };
        let mut pool = Pool(neg.clone());
        let (c, report) = train_stages(&pos, &[], 12, &mut pool, &cfg, &NoProgress).unwrap();
        assert_eq!(c.len(), 4);
        assert_eq!(report.stop, StopReason::StageCount { stages: 4 });
        let accepted = neg.iter().filter(|d| c.accepts(d.as_slice())).count();
        let measured = accepted as f64 / neg.len() as f64;
        assert!(
            (measured - c.false_alarm_rate()).abs() < 1e-12,
            "measured {measured} vs product {}",
            c.false_alarm_rate()
        );
        assert!(measured < 0.5f64.powi(4) * 1.0001);
        // Each stage's hit rate is on the positives the earlier stages kept.
        let kept = pos.iter().filter(|p| c.accepts(p.as_slice())).count();
        assert!((kept as f64 / 300.0 - c.hit_rate()).abs() < 1e-12);
        assert!(c.hit_rate() >= 0.995f64.powi(4));
        // Windows passed when mining stage k+1 = pool members accepted by stages 1..=k.
        for w in report.stages.windows(2) {
            assert_eq!(w[1].windows_passed as usize, w[1].negatives);
            assert!(w[1].negatives < w[0].negatives);
        }
    }

    #[test]
    fn every_stage_keeps_its_hit_rate_on_the_held_out_positives_reaching_it() {
        let (pos, neg) = problem(21);
        // Held-out positives nearer the negatives than the fitted ones.
        let held = prototype_rows(&mut SplitMix64::new(77), 200, 0.45);
        let cfg = StageLoopConfig {
            num_cascade_stages: 4,
            ..StageLoopConfig::default()
        };
        let mut pool = Pool(neg.clone());
        let (c, report) = train_stages(&pos, &held, 12, &mut pool, &cfg, &NoProgress).unwrap();
        assert_eq!(c.len(), 4);
        let tpr = cfg.stage.true_positive_rate;
        for (k, st) in c.stages.iter().enumerate() {
            let reaching: Vec<&Vec<f32>> = held
                .iter()
                .filter(|h| c.stages[..k].iter().all(|s| s.passes(h.as_slice())))
                .collect();
            assert_eq!(report.stages[k].holdout_positives, reaching.len());
            let kept = reaching.iter().filter(|h| st.passes(h.as_slice())).count();
            let rate = kept as f64 / reaching.len() as f64;
            assert!(rate >= tpr, "stage {k}: held-out hit rate {rate}");
            assert_eq!(report.stages[k].holdout_hit_rate, Some(rate));
        }
        let kept = held.iter().filter(|h| c.accepts(h.as_slice())).count();
        assert_eq!(report.holdout_hit_rate, Some(kept as f64 / 200.0));
        assert!(kept as f64 / 200.0 >= tpr.powi(4) - 1e-12);
    }

    #[test]
    fn training_stops_when_negatives_run_out_and_says_why() {
        let (pos, neg) = problem(5);
        let cfg = StageLoopConfig {
            num_cascade_stages: 20,
            min_negatives: 50,
            ..StageLoopConfig::default()
        };
        let mut pool = Pool(neg[..600].to_vec());
        let (c, report) = train_stages(&pos, &[], 12, &mut pool, &cfg, &NoProgress).unwrap();
        match report.stop {
            StopReason::NegativesExhausted { found, .. } => assert!(found < 50),
            ref other => panic!("unexpected stop {other:?}"),
        }
        assert_eq!(report.stages.len(), c.len());
        assert!(c.len() < 20);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut pool = Pool(vec![vec![0.0; 3]]);
        let cfg = StageLoopConfig::default();
        assert!(matches!(
            train_stages(&[], &[], 3, &mut pool, &cfg, &NoProgress),
            Err(CascadeError::NoPositives)
        ));
        assert!(matches!(
            train_stages(&[vec![0.0; 2]], &[], 3, &mut pool, &cfg, &NoProgress),
            Err(CascadeError::DescriptorLength {
                expected: 3,
                got: 2
            })
        ));
    }
}
