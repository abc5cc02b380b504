//! Linear SVM trained by dual coordinate descent (Hsieh, Chang, Lin, Keerthi
//! & Sundararajan, ICML 2008: the method of liblinear), on dense `f32` rows.
//!
//! Solves the L2-regularised problem
//! `min_w 0.5 |w|^2 + sum_i C_i loss(y_i w.x_i)` with the hinge (L1) loss
//! `max(0, 1 - m)` or the squared hinge (L2) loss `max(0, 1 - m)^2`, through
//! its dual `min_a 0.5 a'(Q + D)a - sum a`, `0 <= a_i <= U_i` (L1: `U = C`,
//! `D = 0`; L2: `U = inf`, `D_ii = 1 / (2 C_i)`). Each step minimises the
//! dual exactly in one coordinate, visiting coordinates in a random
//! permutation (seeded) each pass; coordinates stuck at a bound are shrunk
//! away and brought back for a final check before stopping. The bias is the
//! weight of an extra constant feature of value [`SvmParams::bias`] (so it
//! is regularised, as in liblinear).
//!
//! This module knows nothing of images or HOG.

use serde::{Deserialize, Serialize};

use crate::rng::SplitMix64;
use crate::simd::{axpy, dot};

/// The loss of the linear SVM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SvmLoss {
    /// Hinge loss `max(0, 1 - m)`.
    L1,
    /// Squared hinge loss `max(0, 1 - m)^2`.
    L2,
}

/// Solver parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SvmParams {
    /// Cost of margin violations of negatives (and, times `pos_weight`, of positives).
    pub c: f32,
    /// Extra weight of positive samples' cost (class imbalance).
    pub pos_weight: f32,
    pub loss: SvmLoss,
    /// Value of the constant bias feature; 0 trains without a bias.
    pub bias: f32,
    /// Stop when the projected-gradient spread falls below this.
    pub eps: f32,
    /// At most this many passes over the data.
    pub max_passes: usize,
    /// Seed of the coordinate permutations.
    pub seed: u64,
}

impl Default for SvmParams {
    fn default() -> Self {
        Self {
            c: 0.01,
            pos_weight: 1.0,
            loss: SvmLoss::L2,
            bias: 1.0,
            eps: 0.1,
            max_passes: 1000,
            seed: 1,
        }
    }
}

/// A trained linear classifier `score(x) = w.x + b`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearModel {
    pub weights: Vec<f32>,
    pub bias: f32,
    /// Passes over the data the solver made.
    pub passes: usize,
    /// True when the stopping tolerance was reached (not the pass limit).
    pub converged: bool,
}

impl LinearModel {
    /// `w.x + b`. `x` must have the model's dimension.
    pub fn score(&self, x: &[f32]) -> f32 {
        dot(&self.weights, x) + self.bias
    }
}

/// Trains a linear SVM on `rows` (`n * dim` values, row-major) with labels
/// `labels[i] = true` for positives.
///
/// Deterministic for a seed. With no samples, or a dimension of 0, the
/// zero model is returned. Labels beyond the rows are ignored.
///
/// ```
/// use railwatch_detect::svm::{train, SvmParams};
/// let rows = [2.0, 0.0, 1.5, 0.5, -2.0, 0.0, -1.0, -1.0];
/// let labels = [true, true, false, false];
/// let m = train(&rows, 2, &labels, &SvmParams { c: 10.0, ..SvmParams::default() });
/// assert!(m.score(&[3.0, 0.0]) > 0.0 && m.score(&[-3.0, 0.0]) < 0.0);
/// ```
pub fn train(rows: &[f32], dim: usize, labels: &[bool], p: &SvmParams) -> LinearModel {
    let n = rows.len().checked_div(dim).unwrap_or(0).min(labels.len());
    let mut w = vec![0f32; dim];
    let mut wb = 0f32; // weight of the bias feature
    if n == 0 {
        return LinearModel {
            weights: w,
            bias: 0.0,
            passes: 0,
            converged: true,
        };
    }
    let bias2 = p.bias * p.bias;
    let y: Vec<f32> = labels[..n]
        .iter()
        .map(|&l| if l { 1.0 } else { -1.0 })
        .collect();
    let cost = |i: usize| {
        if y[i] > 0.0 {
            p.c * p.pos_weight
        } else {
            p.c
        }
    };
    let (upper, diag): (Vec<f32>, Vec<f32>) = (0..n)
        .map(|i| match p.loss {
            SvmLoss::L1 => (cost(i), 0.0),
            SvmLoss::L2 => (f32::INFINITY, 0.5 / cost(i)),
        })
        .unzip();
    let qii: Vec<f32> = (0..n)
        .map(|i| {
            let x = &rows[i * dim..(i + 1) * dim];
            dot(x, x) + bias2 + diag[i]
        })
        .collect();
    let mut alpha = vec![0f32; n];
    let mut active: Vec<usize> = (0..n).collect();
    let mut rng = SplitMix64::new(p.seed);
    // Projected-gradient bounds of the previous pass (for shrinking).
    let mut pg_max_old = f32::INFINITY;
    let mut pg_min_old = f32::NEG_INFINITY;
    let mut passes = 0;
    let mut converged = false;
    while passes < p.max_passes {
        passes += 1;
        rng.shuffle(&mut active);
        let mut pg_max = f32::NEG_INFINITY;
        let mut pg_min = f32::INFINITY;
        let mut k = 0;
        while k < active.len() {
            let i = active[k];
            let x = &rows[i * dim..(i + 1) * dim];
            let g = y[i] * (dot(&w, x) + wb * p.bias) - 1.0 + diag[i] * alpha[i];
            let pg = if alpha[i] == 0.0 {
                if g > pg_max_old {
                    // At the lower bound and pushing further out: shrink.
                    active.swap_remove(k);
                    continue;
                }
                g.min(0.0)
            } else if alpha[i] >= upper[i] {
                if g < pg_min_old {
                    active.swap_remove(k);
                    continue;
                }
                g.max(0.0)
            } else {
                g
            };
            pg_max = pg_max.max(pg);
            pg_min = pg_min.min(pg);
            if pg.abs() > 1e-12 && qii[i] > 0.0 {
                let old = alpha[i];
                alpha[i] = (old - g / qii[i]).clamp(0.0, upper[i]);
                let d = (alpha[i] - old) * y[i];
                if d != 0.0 {
                    axpy(&mut w, x, d);
                    wb += d * p.bias;
                }
            }
            k += 1;
        }
        if active.is_empty() || pg_max - pg_min <= p.eps {
            if active.len() == n {
                converged = true;
                break;
            }
            // Unshrink and check the full problem once more.
            active = (0..n).collect();
            pg_max_old = f32::INFINITY;
            pg_min_old = f32::NEG_INFINITY;
            continue;
        }
        pg_max_old = if pg_max <= 0.0 { f32::INFINITY } else { pg_max };
        pg_min_old = if pg_min >= 0.0 {
            f32::NEG_INFINITY
        } else {
            pg_min
        };
    }
    LinearModel {
        weights: w,
        bias: wb * p.bias,
        passes,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_worked_one_dimensional_cases() {
        // x = +1 (pos), x = -1 (neg), no bias. Dual: min 0.5 s^2 - s, s = a1 + a2, w = s.
        let rows = [1.0, -1.0];
        let labels = [true, false];
        let p = |c: f32, loss| SvmParams {
            c,
            loss,
            bias: 0.0,
            eps: 1e-6,
            ..SvmParams::default()
        };
        // L1, C = 0.25: the box binds, a1 = a2 = 0.25, w = 0.5.
        let m = train(&rows, 1, &labels, &p(0.25, SvmLoss::L1));
        assert!((m.weights[0] - 0.5).abs() < 1e-4, "{m:?}");
        // L1, C = 10: hard margin, w = 1.
        let m = train(&rows, 1, &labels, &p(10.0, SvmLoss::L1));
        assert!((m.weights[0] - 1.0).abs() < 1e-4, "{m:?}");
        // L2, C = 1: primal 0.5 w^2 + 2 C (1 - w)^2 gives w = 4C / (1 + 4C) = 0.8.
        let m = train(&rows, 1, &labels, &p(1.0, SvmLoss::L2));
        assert!((m.weights[0] - 0.8).abs() < 1e-4, "{m:?}");
        assert!(m.converged);
    }

    fn blobs(n: usize, dim: usize, sep: f32, seed: u64) -> (Vec<f32>, Vec<bool>) {
        let mut g = SplitMix64::new(seed);
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        for i in 0..n {
            let pos = i % 3 == 0;
            for d in 0..dim {
                let centre = if d == 0 {
                    if pos {
                        sep
                    } else {
                        -sep
                    }
                } else {
                    0.0
                };
                rows.push(centre + g.symmetric());
            }
            labels.push(pos);
        }
        (rows, labels)
    }

    #[test]
    fn separable_data_reaches_zero_training_error() {
        let (rows, labels) = blobs(300, 10, 1.5, 3);
        for loss in [SvmLoss::L1, SvmLoss::L2] {
            let m = train(
                &rows,
                10,
                &labels,
                &SvmParams {
                    c: 100.0,
                    loss,
                    eps: 1e-3,
                    ..SvmParams::default()
                },
            );
            let errors = (0..300)
                .filter(|&i| (m.score(&rows[i * 10..(i + 1) * 10]) > 0.0) != labels[i])
                .count();
            assert_eq!(errors, 0, "{loss:?}");
            assert!(m.converged);
        }
    }

    #[test]
    fn bias_is_learned_for_offset_data() {
        // Both classes on the positive side of 0: only a bias separates them.
        let rows: Vec<f32> = (0..100).map(|i| if i < 50 { 5.0 } else { 3.0 }).collect();
        let labels: Vec<bool> = (0..100).map(|i| i < 50).collect();
        let m = train(
            &rows,
            1,
            &labels,
            &SvmParams {
                c: 100.0,
                eps: 1e-4,
                ..SvmParams::default()
            },
        );
        assert!(m.score(&[5.0]) > 0.0 && m.score(&[3.0]) < 0.0, "{m:?}");
        assert!(m.bias < 0.0);
    }

    #[test]
    fn deterministic_for_a_seed_and_empty_input_is_zero_model() {
        let (rows, labels) = blobs(200, 6, 0.5, 9);
        let p = SvmParams::default();
        assert_eq!(train(&rows, 6, &labels, &p), train(&rows, 6, &labels, &p));
        let z = train(&[], 4, &[], &p);
        assert_eq!(z.weights, vec![0.0; 4]);
    }
}
