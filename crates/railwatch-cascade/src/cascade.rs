//! The attentional cascade: stages evaluated in order, a window rejected as
//! soon as one stage's boosted score falls below its threshold.
//!
//! Most background windows fail the first stage or two, so they cost only
//! those stages' few feature reads. A window's *score* orders windows by how
//! deep they got and then by the margin at the last stage evaluated:
//! `score = k + logistic(margin_k)` where `k` is the index of the last stage
//! evaluated (the rejecting one, or the last stage for a window that passes
//! all). So a window passing every stage of an `n`-stage cascade scores in
//! `[n - 0.5, n)`, one rejected by stage `k` scores in `(k, k + 0.5)`.
//!
//! This module holds the classifier only; the sliding-window detector around it
//! is [`crate::detector`], training is [`crate::train`].

use serde::{Deserialize, Serialize};

use crate::features::FeatureSource;
use crate::projection::{BlockProjection, Projected};
use crate::stage::CascadeStage;

/// A trained cascade over window descriptors of `n_features` values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cascade {
    /// Length of the window descriptor the features index into.
    pub n_features: u32,
    /// The stages, evaluated in this order.
    pub stages: Vec<CascadeStage>,
    /// Features after the descriptor's: feature `n_features + p` is
    /// projection `p` of the descriptor (see [`crate::projection`]). Empty
    /// for cascades of single HOG values (and model files from before).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub projections: Vec<BlockProjection>,
}

/// How far a window got through the cascade.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Number of stages the window passed (all of them when it is accepted).
    pub stages_passed: usize,
    /// Stage score minus threshold at the last stage evaluated (negative when rejected).
    pub margin: f32,
}

/// `1 / (1 + e^-m)`: maps a stage margin into `(0, 1)`, `0.5` at the threshold.
fn logistic(m: f32) -> f32 {
    1.0 / (1.0 + (-m).exp())
}

impl Cascade {
    /// An empty cascade (accepts everything) over descriptors of `n_features` values.
    pub fn new(n_features: u32) -> Self {
        Self {
            n_features,
            stages: Vec::new(),
            projections: Vec::new(),
        }
    }

    /// The cascade's stages `from..` with every projection (a projection's
    /// feature index does not depend on the stage that fitted it).
    pub fn stages_from(&self, from: usize) -> Cascade {
        Cascade {
            n_features: self.n_features,
            stages: self.stages[from.min(self.stages.len())..].to_vec(),
            projections: self.projections.clone(),
        }
    }

    /// Number of features the trees may read: the descriptor's and the projections.
    pub fn feature_count(&self) -> u32 {
        self.n_features
            .saturating_add(u32::try_from(self.projections.len()).unwrap_or(u32::MAX))
    }

    /// True when every projection reads within the descriptor.
    pub fn projections_valid(&self) -> bool {
        self.projections.iter().all(|p| p.is_valid(self.n_features))
    }

    /// Number of stages.
    pub fn len(&self) -> usize {
        self.stages.len()
    }

    /// True when there are no stages.
    pub fn is_empty(&self) -> bool {
        self.stages.is_empty()
    }

    /// Runs the stages in order and stops at the first that rejects the sample:
    /// a sample rejected by stage `k` reads only the features of stages `0..=k`.
    #[inline]
    pub fn evaluate<S: FeatureSource + ?Sized>(&self, x: &S) -> Evaluation {
        if self.projections.is_empty() {
            self.evaluate_features(x)
        } else {
            self.evaluate_features(&Projected {
                x,
                n_features: self.n_features,
                projections: &self.projections,
            })
        }
    }

    /// [`Self::evaluate`] of a sample whose projections `x` reads itself.
    #[inline]
    fn evaluate_features<S: FeatureSource + ?Sized>(&self, x: &S) -> Evaluation {
        let mut margin = 0.0;
        for (k, st) in self.stages.iter().enumerate() {
            margin = st.score(x) - st.threshold;
            if margin < 0.0 {
                return Evaluation {
                    stages_passed: k,
                    margin,
                };
            }
        }
        Evaluation {
            stages_passed: self.stages.len(),
            margin,
        }
    }

    /// True when the sample passes every stage.
    pub fn accepts<S: FeatureSource + ?Sized>(&self, x: &S) -> bool {
        self.evaluate(x).stages_passed == self.stages.len()
    }

    /// The detection score of an evaluation (see the module documentation).
    pub fn score_of(&self, e: Evaluation) -> f32 {
        let last = e.stages_passed.min(self.stages.len().saturating_sub(1));
        last as f32 + logistic(e.margin)
    }

    /// `score_of(evaluate(x))`.
    pub fn score<S: FeatureSource + ?Sized>(&self, x: &S) -> f32 {
        self.score_of(self.evaluate(x))
    }

    /// [`Self::score`] when it is at least `min_score`, else `None`. A window
    /// rejected by a stage too early to reach `min_score` costs no logistic.
    #[inline]
    pub fn score_at_least<S: FeatureSource + ?Sized>(&self, x: &S, min_score: f32) -> Option<f32> {
        let e = self.evaluate(x);
        let last = e.stages_passed.min(self.stages.len().saturating_sub(1));
        // score_of(e) < last + 1.
        if last as f32 + 1.0 <= min_score {
            return None;
        }
        let s = self.score_of(e);
        (s >= min_score).then_some(s)
    }

    /// The lowest score of a window that passes every stage (`n - 0.5`).
    pub fn accept_score(&self) -> f32 {
        self.stages.len().saturating_sub(1) as f32 + 0.5
    }

    /// Product of the stages' training hit rates.
    pub fn hit_rate(&self) -> f64 {
        self.stages.iter().map(|s| s.hit_rate).product()
    }

    /// Product of the stages' training false-alarm rates: the cascade's
    /// false-alarm rate on the windows it was trained on.
    pub fn false_alarm_rate(&self) -> f64 {
        self.stages.iter().map(|s| s.false_alarm_rate).product()
    }

    /// Largest feature index any stage reads, plus one.
    pub fn feature_bound(&self) -> u32 {
        self.stages
            .iter()
            .flat_map(|s| s.learners.iter().map(|t| t.feature_bound()))
            .max()
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boost::{Node, Tree};
    use std::cell::RefCell;

    /// A sample that records every feature read.
    struct Counting<'a> {
        values: &'a [f32],
        reads: RefCell<Vec<u32>>,
    }

    impl FeatureSource for Counting<'_> {
        fn value(&self, f: u32) -> f32 {
            self.reads.borrow_mut().push(f);
            self.values[f as usize]
        }
    }

    fn stump(feature: u32, threshold: f32) -> Tree {
        Tree::from_nodes(vec![
            Node::Split {
                feature,
                threshold,
                left: 1,
                right: 2,
            },
            Node::Leaf { value: -1.0 },
            Node::Leaf { value: 1.0 },
        ])
        .unwrap()
    }

    fn stage(features: &[u32], threshold: f32) -> CascadeStage {
        CascadeStage {
            learners: features.iter().map(|&f| stump(f, 0.5)).collect(),
            threshold,
            hit_rate: 0.99,
            false_alarm_rate: 0.5,
            holdout_hit_rate: None,
        }
    }

    fn three_stages() -> Cascade {
        Cascade {
            n_features: 10,
            projections: Vec::new(),
            stages: vec![
                stage(&[0, 1], 1.5),
                stage(&[2, 3, 4], 0.5),
                stage(&[5, 6, 7], 0.5),
            ],
        }
    }

    #[test]
    fn window_rejected_by_stage_one_reads_only_stage_one_features() {
        let c = three_stages();
        // Feature 0 low: stage 1 sums to 0 < 1.5.
        let mut v = [1.0f32; 10];
        v[0] = 0.0;
        let x = Counting {
            values: &v,
            reads: RefCell::new(Vec::new()),
        };
        let e = c.evaluate(&x);
        assert_eq!(e.stages_passed, 0);
        assert_eq!(*x.reads.borrow(), vec![0, 1]);
        // An accepted window reads every stage's features once.
        let all = [1.0f32; 10];
        let y = Counting {
            values: &all,
            reads: RefCell::new(Vec::new()),
        };
        assert!(c.accepts(&y));
        assert_eq!(*y.reads.borrow(), vec![0, 1, 2, 3, 4, 5, 6, 7]);
    }

    #[test]
    fn score_at_least_agrees_with_score() {
        let c = three_stages();
        let mut samples = vec![[1.0f32; 10], [0.0f32; 10]];
        for k in 0..8 {
            let mut v = [1.0f32; 10];
            v[k] = 0.0;
            samples.push(v);
        }
        for v in &samples {
            let s = c.score(&v[..]);
            for min in [0.0, 0.4, 0.99, 1.0, 1.3, 2.0, 2.5, 2.9, 3.0] {
                let want = (s >= min).then_some(s);
                assert_eq!(c.score_at_least(&v[..], min), want, "{v:?} at {min}");
            }
        }
    }

    #[test]
    fn score_orders_by_depth_then_margin() {
        let c = three_stages();
        let mut deep = [1.0f32; 10];
        deep[5] = 0.0; // last stage sum 1 >= 0.5: still passes
        let mut mid = [1.0f32; 10];
        mid[2] = 0.0;
        mid[3] = 0.0; // stage 2 sum -1 < 0.5: rejected at stage index 1
        let s_all = c.score(&[1.0f32; 10][..]);
        let s_deep = c.score(&deep[..]);
        let s_mid = c.score(&mid[..]);
        let s_first = c.score(&[0.0f32; 10][..]);
        assert!(s_all > s_deep && s_deep >= c.accept_score());
        assert!(s_mid < c.accept_score() && s_mid > 1.0 && s_mid < 1.5);
        assert!(s_first < s_mid && s_first < 0.5);
        assert_eq!(c.feature_bound(), 8);
    }

    #[test]
    fn serde_round_trip_keeps_every_decision() {
        let c = three_stages();
        let text = serde_json::to_string(&c).unwrap();
        let back: Cascade = serde_json::from_str(&text).unwrap();
        assert_eq!(back, c);
        let v = [0.2f32, 0.7, 0.9, 0.1, 0.8, 0.6, 0.4, 0.9, 0.0, 0.0];
        assert_eq!(back.score(&v[..]), c.score(&v[..]));
    }
}
