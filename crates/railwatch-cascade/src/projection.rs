//! Block projections: cascade features that weigh whole HOG blocks at once.
//!
//! A single HOG value (one orientation bin of one cell, normalised by one
//! block) says little on its own; Zhu, Yeh, Cheng and Avidan ("Fast human
//! detection using a cascade of histograms of oriented gradients", CVPR 2006)
//! made each weak learner a linear classifier on a whole block. Here, each
//! stage fits one direction per *region* of the window — a block, two blocks
//! one above the other, or the blocks across the window's width — by
//! Fisher's linear discriminant of the stage's positives against its
//! negatives ([`fit`]), and each projection becomes one more feature after the
//! descriptor's: feature `n_features + p` of a window is projection `p` of
//! its descriptor ([`Projected`]). The stage's boosted trees then split on
//! projections and single values alike.
//!
//! A projection sums block by block, each block's values in eight lanes
//! added in a fixed order ([`BlockProjection::apply`]), so that the
//! detector's in-place reading of the grid gives bit-identical values.
//!
//! What it does not do: it does not fit a direction per weak learner (one
//! per region and stage, from unweighted samples), and regions are unions of
//! the grid's blocks, not blocks of other sizes.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::features::FeatureSource;

/// A linear function of some blocks of a window descriptor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockProjection {
    /// Descriptor index of the first value of each block of the region.
    pub starts: Vec<u32>,
    /// Weights, `block_len` per block in the order of `starts`.
    pub weights: Vec<f32>,
}

/// Values per lane group of a projection's sums (see the module documentation).
pub(crate) const LANES: usize = 8;

/// `sum(w[j] * x(j))` over one block, accumulated in [`LANES`] lanes
/// (`j % LANES`) that are then added pairwise.
#[inline]
pub(crate) fn block_dot(w: &[f32], x: impl Fn(usize) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    for (j, &wj) in w.iter().enumerate() {
        acc[j % LANES] += wj * x(j);
    }
    reduce(acc)
}

/// [`block_dot`] of a block stored contiguously.
#[inline]
pub(crate) fn block_dot_slice(w: &[f32], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (wc, wr) = w.split_at(w.len() - w.len() % LANES);
    let (xc, xr) = x[..w.len()].split_at(wc.len());
    for (a, b) in wc.chunks_exact(LANES).zip(xc.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += a[l] * b[l];
        }
    }
    for (l, (a, b)) in wr.iter().zip(xr).enumerate() {
        acc[l] += a * b;
    }
    reduce(acc)
}

#[inline]
fn reduce(a: [f32; LANES]) -> f32 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

impl BlockProjection {
    /// Values per block.
    pub fn block_len(&self) -> usize {
        self.weights.len() / self.starts.len().max(1)
    }

    /// The projection of one descriptor: the blocks' sums added in order.
    #[inline]
    pub fn apply<S: FeatureSource + ?Sized>(&self, x: &S) -> f32 {
        let l = self.block_len();
        let mut s = 0.0f32;
        for (b, &start) in self.starts.iter().enumerate() {
            s += block_dot(&self.weights[b * l..(b + 1) * l], |j| {
                x.value(start + j as u32)
            });
        }
        s
    }

    /// True when every block starts at a multiple of the block length and
    /// lies within descriptors of `n_features` values, and every weight is
    /// finite.
    pub fn is_valid(&self, n_features: u32) -> bool {
        let n = self.starts.len();
        if n == 0 || self.weights.is_empty() || self.weights.len() % n != 0 {
            return false;
        }
        let l = (self.weights.len() / n) as u64;
        self.weights.iter().all(|w| w.is_finite())
            && self
                .starts
                .iter()
                .all(|&s| u64::from(s) % l == 0 && u64::from(s) + l <= u64::from(n_features))
    }
}

/// A sample read with projections after its own features: feature
/// `n_features + p` is `projections[p]` of it.
#[derive(Debug, Clone, Copy)]
pub struct Projected<'a, S: ?Sized> {
    pub x: &'a S,
    pub n_features: u32,
    pub projections: &'a [BlockProjection],
}

impl<S: FeatureSource + ?Sized> FeatureSource for Projected<'_, S> {
    #[inline]
    fn value(&self, f: u32) -> f32 {
        if f < self.n_features {
            self.x.value(f)
        } else {
            self.projections
                .get((f - self.n_features) as usize)
                .map_or(0.0, |p| p.apply(self.x))
        }
    }
}

/// Each row of `rows` followed by its values of `projections` (the columns
/// a stage's boosting sees); empty when there are no projections.
pub fn with_projections(rows: &[&[f32]], projections: &[BlockProjection]) -> Vec<Vec<f32>> {
    if projections.is_empty() {
        return Vec::new();
    }
    rows.iter()
        .map(|r| {
            let mut v = Vec::with_capacity(r.len() + projections.len());
            v.extend_from_slice(r);
            v.extend(projections.iter().map(|p| p.apply(*r)));
            v
        })
        .collect()
}

/// How a window descriptor is made of blocks: `blocks_w x blocks_h` blocks
/// of `block_len` values, row after row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlockLayout {
    pub block_len: usize,
    pub blocks_w: usize,
    pub blocks_h: usize,
}

impl BlockLayout {
    /// Descriptor length.
    pub fn len(&self) -> usize {
        self.block_len * self.blocks_w * self.blocks_h
    }

    /// True for a layout without blocks.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The regions fitted, as the descriptor indices of their blocks' first
    /// values: every block; every pair of blocks two rows apart (blocks
    /// overlap by a cell, so these share none: a region 2 cells wide and 4
    /// tall); and every pair of the leftmost and rightmost block of a row
    /// (the window's whole width, 2 cells tall).
    pub fn regions(&self) -> Vec<Vec<u32>> {
        let at = |bx: usize, by: usize| ((by * self.blocks_w + bx) * self.block_len) as u32;
        let mut r = Vec::new();
        for by in 0..self.blocks_h {
            for bx in 0..self.blocks_w {
                r.push(vec![at(bx, by)]);
            }
        }
        for by in 0..self.blocks_h.saturating_sub(2) {
            for bx in 0..self.blocks_w {
                r.push(vec![at(bx, by), at(bx, by + 2)]);
            }
        }
        if self.blocks_w >= 3 {
            for by in 0..self.blocks_h {
                r.push(vec![at(0, by), at(self.blocks_w - 1, by)]);
            }
        }
        r
    }
}

/// Shrinkage of the within-class scatter towards its mean variance: `S +
/// SHRINK * tr(S) / d * I`. HOG values of neighbouring bins and of the
/// blocks that share a cell are strongly correlated; without it the
/// discriminant fits noise directions of a few thousand samples.
const SHRINK: f64 = 0.1;

/// Fisher's discriminant direction of each region of `layout` (see
/// [`BlockLayout::regions`]) for `positives` against `negatives`, each class
/// thinned to at most `max_per_class` samples taken evenly. Directions are
/// scaled to unit length and point towards the positives. A region whose
/// scatter cannot be factored (no samples) is left out.
pub fn fit(
    layout: &BlockLayout,
    positives: &[&[f32]],
    negatives: &[&[f32]],
    max_per_class: usize,
) -> Vec<BlockProjection> {
    let thin = |v: &[&[f32]]| -> Vec<usize> {
        let n = v.len();
        let k = n.min(max_per_class.max(1));
        (0..k).map(|i| i * n / k.max(1)).collect()
    };
    let (ip, ineg) = (thin(positives), thin(negatives));
    if ip.is_empty() || ineg.is_empty() {
        return Vec::new();
    }
    let l = layout.block_len;
    layout
        .regions()
        .into_par_iter()
        .filter_map(|starts| {
            let d = starts.len() * l;
            let gather = |x: &[f32], out: &mut Vec<f64>| {
                out.clear();
                for &s in &starts {
                    out.extend(x[s as usize..s as usize + l].iter().map(|&v| f64::from(v)));
                }
            };
            let stats = |idx: &[usize], set: &[&[f32]]| {
                let mut mean = vec![0.0f64; d];
                let mut scatter = vec![0.0f64; d * d];
                let mut v = Vec::with_capacity(d);
                for &i in idx {
                    gather(set[i], &mut v);
                    for (m, x) in mean.iter_mut().zip(&v) {
                        *m += x;
                    }
                }
                let n = idx.len() as f64;
                mean.iter_mut().for_each(|m| *m /= n);
                for &i in idx {
                    gather(set[i], &mut v);
                    for (x, m) in v.iter_mut().zip(&mean) {
                        *x -= m;
                    }
                    for a in 0..d {
                        let va = v[a];
                        let row = &mut scatter[a * d..a * d + a + 1];
                        for (s, vb) in row.iter_mut().zip(&v[..=a]) {
                            *s += va * vb;
                        }
                    }
                }
                scatter.iter_mut().for_each(|s| *s /= n);
                (mean, scatter)
            };
            let (mp, sp) = stats(&ip, positives);
            let (mn, sn) = stats(&ineg, negatives);
            // Lower triangle of the pooled scatter, shrunk.
            let mut s: Vec<f64> = sp.iter().zip(&sn).map(|(a, b)| 0.5 * (a + b)).collect();
            let trace: f64 = (0..d).map(|a| s[a * d + a]).sum();
            let ridge = SHRINK * trace / d as f64 + 1e-12;
            for a in 0..d {
                s[a * d + a] += ridge;
            }
            let diff: Vec<f64> = mp.iter().zip(&mn).map(|(a, b)| a - b).collect();
            let w = cholesky_solve(&mut s, d, &diff)?;
            let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(norm.is_finite() && norm > 0.0) {
                return None;
            }
            Some(BlockProjection {
                starts,
                weights: w.iter().map(|x| (x / norm) as f32).collect(),
            })
        })
        .collect()
}

/// Solves `S x = b` for the symmetric positive definite `S` whose lower
/// triangle is in `s` (`d x d`, row-major; overwritten by its Cholesky
/// factor). `None` when `S` is not positive definite.
fn cholesky_solve(s: &mut [f64], d: usize, b: &[f64]) -> Option<Vec<f64>> {
    for j in 0..d {
        let mut diag = s[j * d + j];
        for k in 0..j {
            diag -= s[j * d + k] * s[j * d + k];
        }
        if diag.is_nan() || diag <= 0.0 {
            return None;
        }
        let ljj = diag.sqrt();
        s[j * d + j] = ljj;
        for i in j + 1..d {
            let mut v = s[i * d + j];
            for k in 0..j {
                v -= s[i * d + k] * s[j * d + k];
            }
            s[i * d + j] = v / ljj;
        }
    }
    // L y = b, then L^T x = y.
    let mut y = b.to_vec();
    for i in 0..d {
        for k in 0..i {
            y[i] -= s[i * d + k] * y[k];
        }
        y[i] /= s[i * d + i];
    }
    for i in (0..d).rev() {
        for k in i + 1..d {
            y[i] -= s[k * d + i] * y[k];
        }
        y[i] /= s[i * d + i];
    }
    Some(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::rng::SplitMix64;

    #[test]
    fn in_place_sums_equal_the_sample_sums_bit_for_bit() {
        let mut rng = SplitMix64::new(3);
        let mut r = || (rng.next_u64() % 10_000) as f32 / 7919.0;
        for l in [5usize, 8, 36] {
            let w: Vec<f32> = (0..l).map(|_| r() - 0.6).collect();
            let x: Vec<f32> = (0..l).map(|_| r()).collect();
            assert_eq!(block_dot(&w, |j| x[j]), block_dot_slice(&w, &x));
        }
    }

    #[test]
    fn the_discriminant_points_along_the_separating_values() {
        // 2 x 2 blocks of 3 values; the positives are higher in value 1 of
        // the top-left block, everything else is noise.
        let layout = BlockLayout {
            block_len: 3,
            blocks_w: 2,
            blocks_h: 2,
        };
        let mut rng = SplitMix64::new(9);
        let mut sample = |shift: f32| -> Vec<f32> {
            let mut v: Vec<f32> = (0..12)
                .map(|_| (rng.next_u64() % 1000) as f32 / 1000.0)
                .collect();
            v[1] += shift;
            v
        };
        let pos: Vec<Vec<f32>> = (0..400).map(|_| sample(1.0)).collect();
        let neg: Vec<Vec<f32>> = (0..400).map(|_| sample(0.0)).collect();
        let p: Vec<&[f32]> = pos.iter().map(Vec::as_slice).collect();
        let n: Vec<&[f32]> = neg.iter().map(Vec::as_slice).collect();
        let proj = fit(&layout, &p, &n, 1000);
        // 4 blocks; no pairs two rows apart in 2 rows; no width pairs under 3 columns.
        assert_eq!(proj.len(), 4);
        let first = &proj[0];
        assert_eq!(first.starts, vec![0]);
        assert!(first.weights[1] > 0.9, "{:?}", first.weights);
        assert!(proj.iter().all(|q| q.is_valid(12)));
        // It separates: every positive projects above the negatives' mean.
        let mean_neg = n.iter().map(|x| first.apply(*x)).sum::<f32>() / n.len() as f32;
        let above = p.iter().filter(|x| first.apply(**x) > mean_neg).count();
        assert!(above > 390, "{above}");
    }

    #[test]
    fn regions_cover_blocks_pairs_and_rows() {
        let layout = BlockLayout {
            block_len: 36,
            blocks_w: 3,
            blocks_h: 11,
        };
        let r = layout.regions();
        assert_eq!(r.len(), 33 + 27 + 11);
        assert!(r.iter().flatten().all(|&s| s as usize + 36 <= layout.len()));
        assert_eq!(r[33], vec![0, 6 * 36]);
        assert_eq!(r[33 + 27], vec![0, 2 * 36]);
    }

    #[test]
    fn a_projected_sample_reads_its_own_values_then_its_projections() {
        let proj = vec![BlockProjection {
            starts: vec![2],
            weights: vec![1.0, 2.0],
        }];
        let x = [1.0f32, 2.0, 3.0, 4.0];
        let s = Projected {
            x: &x[..],
            n_features: 4,
            projections: &proj,
        };
        assert_eq!(s.value(1), 2.0);
        assert_eq!(s.value(4), 3.0 + 8.0);
        assert!(!proj[0].is_valid(3));
        assert!(proj[0].is_valid(4));
        // Blocks start at multiples of their length.
        let odd = BlockProjection {
            starts: vec![1],
            weights: vec![1.0, 2.0],
        };
        assert!(!odd.is_valid(4));
    }
}
