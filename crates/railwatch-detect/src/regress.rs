//! Bounding-box regression: where, inside a detection window, the post really is.
//!
//! A window steps by one HOG cell and its object box has one fixed aspect
//! (the training median), but posts differ in width (steel tubes, timber,
//! perspective) by a factor of two and a thin post is only a few pixels wide:
//! a box one cell off, or of the median width on a wide post, fails IoU 0.5
//! although it sits on the post. As in Felzenszwalb et al.'s deformable part
//! models (2010), a linear map from the window's HOG descriptor predicts the
//! labelled box relative to the window's box:
//!
//! - `tx = (label centre x - box centre x) / box height`,
//! - `ty = (label centre y - box centre y) / box height`,
//! - `tw = ln(label width / box width)`, `th = ln(label height / box height)`.
//!
//! [`fit_box_regressor`] learns it by ridge regression from windows cut
//! around the training labels with random shifts and scales as large as a
//! sliding window's placement error (half a cell, half a pyramid step), and
//! their mirror images. Predictions are clamped to the range seen in training.
//!
//! This module neither scores nor suppresses windows.

use nalgebra::{DMatrix, DVector};
use railwatch_core::{BBox, LabelledImage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::hog::HogParams;
use crate::mining::descriptor_for_box;
use crate::rng::SplitMix64;
use crate::window::WindowShape;

/// How [`fit_box_regressor`] draws its samples. Stored in model files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RegressConfig {
    /// Fit a regressor at all.
    pub enabled: bool,
    /// Randomly placed windows per labelled post (each also mirrored).
    pub samples_per_post: usize,
    /// Largest horizontal shift, in window cells.
    pub shift_x_cells: f32,
    /// Largest vertical shift, in window cells.
    pub shift_y_cells: f32,
    /// Largest relative scale change of the window.
    pub scale: f32,
    /// Ridge penalty relative to the mean feature variance.
    pub ridge: f64,
    /// Posts shorter than this (pixels) are not used.
    pub min_post_height: f32,
    pub seed: u64,
}

impl Default for RegressConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            samples_per_post: 4,
            shift_x_cells: 0.75,
            shift_y_cells: 0.75,
            scale: 0.12,
            ridge: 0.05,
            min_post_height: 6.0,
            seed: 17,
        }
    }
}

/// A fitted box regressor. Stored in model files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxRegressor {
    /// Descriptor length it applies to.
    pub dim: usize,
    /// Four rows of `dim` weights: `tx`, `ty`, `tw`, `th` (see the module documentation).
    pub weights: Vec<f32>,
    pub bias: [f32; 4],
    /// Smallest and largest value of each target seen in training.
    pub range: [[f32; 2]; 4],
    /// Training samples used.
    pub samples: usize,
}

impl BoxRegressor {
    /// True when the weights fit descriptors of length `dim` and are finite.
    pub fn is_valid_for(&self, dim: usize) -> bool {
        self.dim == dim
            && self.weights.len() == 4 * dim
            && self.weights.iter().all(|w| w.is_finite())
            && self.bias.iter().all(|b| b.is_finite())
    }

    /// The box the window with descriptor `desc` and object box `b` predicts.
    /// Returns `b` unchanged for a descriptor of the wrong length.
    pub fn apply(&self, desc: &[f32], b: &BBox) -> BBox {
        self.apply_runs(std::iter::once(desc), b)
    }

    /// [`Self::apply`] to the descriptor made of `runs` one after the other
    /// (a window's block rows read straight from its HOG grid, see
    /// [`crate::WindowShape::descriptor_into`]), without copying them.
    /// Returns `b` unchanged when the runs do not add up to the regressor's
    /// length.
    pub fn apply_runs<'r>(&self, runs: impl IntoIterator<Item = &'r [f32]>, b: &BBox) -> BBox {
        if self.weights.len() != 4 * self.dim {
            return *b;
        }
        let d = self.dim;
        let mut acc = [0f32; 4];
        let mut at = 0;
        for run in runs {
            if at + run.len() > d {
                return *b;
            }
            let w = std::array::from_fn(|k| &self.weights[k * d + at..k * d + at + run.len()]);
            let part = crate::simd::dot4(w, run);
            for (a, p) in acc.iter_mut().zip(part) {
                *a += p;
            }
            at += run.len();
        }
        if at != d {
            return *b;
        }
        let mut t = [0f32; 4];
        for (k, tk) in t.iter_mut().enumerate() {
            let v = self.bias[k] + acc[k];
            *tk = v.clamp(self.range[k][0], self.range[k][1]);
        }
        let cx = b.x + 0.5 * b.w + t[0] * b.h;
        let cy = b.y + 0.5 * b.h + t[1] * b.h;
        let w = b.w * t[2].exp();
        let h = b.h * t[3].exp();
        BBox::new(cx - 0.5 * w, cy - 0.5 * h, w, h)
    }
}

/// Fits a [`BoxRegressor`] for `window` on the labelled posts of `images`
/// (see the module documentation). `None` when regression is disabled or
/// fewer samples than twice the descriptor length could be cut.
pub fn fit_box_regressor(
    images: &[LabelledImage],
    hog: &HogParams,
    window: &WindowShape,
    cfg: &RegressConfig,
) -> Option<BoxRegressor> {
    if !cfg.enabled || !window.is_valid(hog) {
        return None;
    }
    let dim = window.descriptor_len(hog);
    let cell_frac_x = |b: &BBox| hog.cell as f32 / window.scale_for(hog.cell, b);
    let parts: Vec<(Vec<f32>, Vec<[f32; 4]>)> = images
        .par_iter()
        .enumerate()
        .map(|(i, li)| {
            let mut rng = SplitMix64::stream(cfg.seed, i as u64);
            let (mut x, mut t) = (Vec::new(), Vec::new());
            for g in li
                .posts
                .iter()
                .filter(|g| g.is_valid() && g.h >= cfg.min_post_height)
            {
                for _ in 0..cfg.samples_per_post {
                    // A window box of the window's aspect, placed with a sliding window's error.
                    let s = 1.0 + cfg.scale * rng.symmetric();
                    let h = g.h * s;
                    let w = window.aspect * h;
                    let cell = cell_frac_x(&BBox::new(0.0, 0.0, w, h));
                    let cx = g.x + 0.5 * g.w + cfg.shift_x_cells * cell * rng.symmetric();
                    let cy = g.y + 0.5 * g.h + cfg.shift_y_cells * cell * rng.symmetric();
                    let b = BBox::new(cx - 0.5 * w, cy - 0.5 * h, w, h);
                    let target = |mirror: bool| {
                        let dx = (g.x + 0.5 * g.w - cx) / h;
                        [
                            if mirror { -dx } else { dx },
                            (g.y + 0.5 * g.h - cy) / h,
                            (g.w / w).ln(),
                            (g.h / h).ln(),
                        ]
                    };
                    for m in [false, true] {
                        if let Some(d) = descriptor_for_box(&li.image, &b, hog, window, m) {
                            x.extend_from_slice(&d);
                            t.push(target(m));
                        }
                    }
                }
            }
            (x, t)
        })
        .collect();
    let n: usize = parts.iter().map(|p| p.1.len()).sum();
    if n < 2 * dim {
        return None;
    }
    let mut xs = Vec::with_capacity(n * dim);
    let mut ts = Vec::with_capacity(n);
    for (x, t) in parts {
        xs.extend(x);
        ts.extend(t);
    }
    ridge(&xs, &ts, dim, cfg.ridge)
}

/// Ridge regression of the four targets on centred features, solved by
/// Cholesky on the `dim x dim` normal equations.
fn ridge(xs: &[f32], ts: &[[f32; 4]], dim: usize, ridge: f64) -> Option<BoxRegressor> {
    let n = ts.len();
    let mut mean = vec![0f64; dim];
    for row in xs.chunks_exact(dim) {
        for (m, &v) in mean.iter_mut().zip(row) {
            *m += v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut tmean = [0f64; 4];
    for t in ts {
        for k in 0..4 {
            tmean[k] += t[k] as f64 / n as f64;
        }
    }
    let (g, xty) = normal_equations(xs, &mean, ts, &tmean, dim);
    let mean_var = (0..dim).map(|i| g[(i, i)]).sum::<f64>() / dim as f64;
    let mut a = g;
    for i in 0..dim {
        a[(i, i)] += ridge * mean_var.max(1e-12);
    }
    let chol = a.cholesky()?;
    let w = chol.solve(&xty);
    let mut weights = vec![0f32; 4 * dim];
    let mut bias = [0f32; 4];
    let mut range = [[f32::INFINITY, f32::NEG_INFINITY]; 4];
    for k in 0..4 {
        let col: DVector<f64> = w.column(k).into_owned();
        let mut b = tmean[k];
        for i in 0..dim {
            weights[k * dim + i] = col[i] as f32;
            b -= col[i] * mean[i];
        }
        bias[k] = b as f32;
    }
    for t in ts {
        for k in 0..4 {
            range[k][0] = range[k][0].min(t[k]);
            range[k][1] = range[k][1].max(t[k]);
        }
    }
    let out = BoxRegressor {
        dim,
        weights,
        bias,
        range,
        samples: n,
    };
    out.is_valid_for(dim).then_some(out)
}

/// Rows of the design matrix per block of [`normal_equations`].
const GRAM_BLOCK: usize = 256;

/// `X^T X` (`dim x dim`) and `X^T Y` (`dim x 4`) of the centred samples
/// `X = xs - mean`, `Y = ts - tmean`.
///
/// The rows are taken [`GRAM_BLOCK`] at a time and transposed, so that each
/// entry of a block's Gram matrix is one contiguous SIMD dot product; the
/// lower triangle is spread over the rayon pool by rows and mirrored at the
/// end. Blocks are summed in `f64`. (nalgebra's single-threaded `tr_mul`
/// took about 18 s for the 30 000 x 1 188 samples of 50 training scenes.)
fn normal_equations(
    xs: &[f32],
    mean: &[f64],
    ts: &[[f32; 4]],
    tmean: &[f64; 4],
    dim: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = ts.len();
    let mut g = vec![0f64; dim * dim];
    let mut xty = DMatrix::<f64>::zeros(dim, 4);
    let mut cols = vec![0f32; dim * GRAM_BLOCK];
    for start in (0..n).step_by(GRAM_BLOCK) {
        let m = GRAM_BLOCK.min(n - start);
        let cols = &mut cols[..dim * m];
        for r in 0..m {
            let row = &xs[(start + r) * dim..(start + r + 1) * dim];
            for (c, (&v, &mu)) in row.iter().zip(mean).enumerate() {
                cols[c * m + r] = v - mu as f32;
            }
        }
        let cols = &*cols;
        g.par_chunks_mut(dim).enumerate().for_each(|(i, gi)| {
            let ci = &cols[i * m..(i + 1) * m];
            for (j, gij) in gi[..=i].iter_mut().enumerate() {
                *gij += crate::simd::dot(ci, &cols[j * m..(j + 1) * m]) as f64;
            }
        });
        for k in 0..4 {
            let y: Vec<f32> = ts[start..start + m]
                .iter()
                .map(|t| t[k] - tmean[k] as f32)
                .collect();
            for c in 0..dim {
                xty[(c, k)] += crate::simd::dot(&cols[c * m..(c + 1) * m], &y) as f64;
            }
        }
    }
    let g = DMatrix::from_fn(dim, dim, |i, j| {
        if j <= i {
            g[i * dim + j]
        } else {
            g[j * dim + i]
        }
    });
    (g, xty)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_equations_match_a_direct_sum() {
        // More rows than one block, and a dimension that is not a multiple of 8.
        let (n, dim) = (GRAM_BLOCK * 2 + 37, 11);
        let mut rng = SplitMix64::new(5);
        let xs: Vec<f32> = (0..n * dim).map(|_| rng.next_f32() * 3.0 - 1.0).collect();
        let ts: Vec<[f32; 4]> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.next_f32()))
            .collect();
        let mean: Vec<f64> = (0..dim).map(|c| 0.1 * c as f64).collect();
        let tmean = [0.5, 0.25, 0.0, -0.5];
        let (g, xty) = normal_equations(&xs, &mean, &ts, &tmean, dim);
        for i in 0..dim {
            for j in 0..dim {
                let want: f64 = (0..n)
                    .map(|r| {
                        (xs[r * dim + i] as f64 - mean[i]) * (xs[r * dim + j] as f64 - mean[j])
                    })
                    .sum();
                assert!(
                    (g[(i, j)] - want).abs() < 1e-3 * want.abs().max(1.0),
                    "g[{i},{j}]"
                );
            }
            for k in 0..4 {
                let want: f64 = (0..n)
                    .map(|r| (xs[r * dim + i] as f64 - mean[i]) * (ts[r][k] as f64 - tmean[k]))
                    .sum();
                assert!(
                    (xty[(i, k)] - want).abs() < 1e-3 * want.abs().max(1.0),
                    "xty[{i},{k}]"
                );
            }
        }
    }

    #[test]
    fn ridge_recovers_a_linear_map() {
        // t_k = a_k . x + b_k exactly; a small ridge must recover it closely.
        let dim = 6;
        let n = 400;
        let mut rng = SplitMix64::new(3);
        let a: Vec<f32> = (0..4 * dim).map(|_| rng.symmetric()).collect();
        let b = [0.1f32, -0.2, 0.3, 0.0];
        let mut xs = Vec::new();
        let mut ts = Vec::new();
        for _ in 0..n {
            let x: Vec<f32> = (0..dim).map(|_| rng.symmetric()).collect();
            let mut t = [0f32; 4];
            for k in 0..4 {
                t[k] = b[k] + (0..dim).map(|i| a[k * dim + i] * x[i]).sum::<f32>();
            }
            xs.extend(x);
            ts.push(t);
        }
        let r = ridge(&xs, &ts, dim, 1e-6).unwrap();
        for (w, want) in r.weights.iter().zip(&a) {
            assert!((w - want).abs() < 1e-2, "{w} vs {want}");
        }
        for (got, want) in r.bias.iter().zip(&b) {
            assert!((got - want).abs() < 1e-2);
        }
    }

    #[test]
    fn apply_moves_and_resizes_by_the_targets() {
        let r = BoxRegressor {
            dim: 1,
            weights: vec![0.0; 4],
            bias: [0.1, 0.0, (2.0f32).ln(), 0.0],
            range: [[-1.0, 1.0]; 4],
            samples: 0,
        };
        let b = BBox::new(10.0, 20.0, 4.0, 40.0);
        let out = r.apply(&[1.0], &b);
        // Centre moves by 0.1 * 40 = 4 px, width doubles, height stays.
        assert!((out.center().x - 16.0).abs() < 1e-4);
        assert!((out.w - 8.0).abs() < 1e-4 && (out.h - 40.0).abs() < 1e-4);
        assert_eq!(r.apply(&[1.0, 2.0], &b), b, "wrong descriptor length");
    }

    #[test]
    fn runs_give_the_box_of_the_whole_descriptor() {
        let dim = 45;
        let r = BoxRegressor {
            dim,
            weights: (0..4 * dim)
                .map(|i| ((i as f32) * 0.37).sin() * 0.01)
                .collect(),
            bias: [0.01, -0.02, 0.05, -0.03],
            range: [[-1.0, 1.0]; 4],
            samples: 1,
        };
        let desc: Vec<f32> = (0..dim).map(|i| (i as f32 * 0.11).cos()).collect();
        let b = BBox::new(10.0, 20.0, 5.0, 30.0);
        let whole = r.apply(&desc, &b);
        let split = r.apply_runs([&desc[..9], &desc[9..30], &desc[30..]], &b);
        for (u, v) in [
            (whole.x, split.x),
            (whole.y, split.y),
            (whole.w, split.w),
            (whole.h, split.h),
        ] {
            assert!((u - v).abs() < 1e-4, "{whole:?} vs {split:?}");
        }
        assert_ne!(whole, b);
        // Runs that do not add up to the length leave the box alone.
        assert_eq!(r.apply_runs([&desc[..9]], &b), b);
        assert_eq!(r.apply_runs([&desc[..], &desc[..1]], &b), b);
    }

    #[test]
    fn predictions_are_clamped_to_the_training_range() {
        let r = BoxRegressor {
            dim: 1,
            weights: vec![100.0, 0.0, 0.0, 0.0],
            bias: [0.0; 4],
            range: [[-0.2, 0.2], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
            samples: 0,
        };
        let out = r.apply(&[1.0], &BBox::new(0.0, 0.0, 4.0, 10.0));
        assert!((out.center().x - (2.0 + 0.2 * 10.0)).abs() < 1e-4);
    }
}
