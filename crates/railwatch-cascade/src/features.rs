//! Training samples as a column-major matrix of single HOG values, and its
//! quantised (binned) form used by the split search.
//!
//! A *feature* is one entry of a window's HOG descriptor: one orientation bin
//! of one cell, normalised by one block — exactly one value the HOG grid
//! stores. Features are numbered in descriptor order, so feature `f` of a
//! window is `descriptor[f]`.
//!
//! This module does not compute HOG and knows nothing of images; it only holds
//! numbers, bins them, and defines [`FeatureSource`], the one way a weak
//! learner reads a value (from a matrix row here, from a HOG grid window at
//! detection time).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Something a weak learner can read feature values from: one sample.
pub trait FeatureSource {
    /// The value of feature `f` (descriptor index) of this sample.
    fn value(&self, f: u32) -> f32;
}

/// A dense descriptor is a sample.
impl FeatureSource for [f32] {
    #[inline]
    fn value(&self, f: u32) -> f32 {
        self[f as usize]
    }
}

/// `n_samples` x `n_features` values stored column by column
/// (`data[f * n_samples + i]` is feature `f` of sample `i`).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMatrix {
    n_samples: usize,
    n_features: usize,
    data: Vec<f32>,
}

/// One row of a [`FeatureMatrix`], readable as a [`FeatureSource`].
#[derive(Debug, Clone, Copy)]
pub struct MatrixRow<'a> {
    matrix: &'a FeatureMatrix,
    row: usize,
}

impl FeatureSource for MatrixRow<'_> {
    #[inline]
    fn value(&self, f: u32) -> f32 {
        self.matrix.get(self.row, f as usize)
    }
}

impl FeatureMatrix {
    /// Builds the matrix from descriptors given row by row, all of length
    /// `n_features`. Returns `None` when a row has another length.
    pub fn from_rows<R: AsRef<[f32]> + Sync>(rows: &[R], n_features: usize) -> Option<Self> {
        if rows.iter().any(|r| r.as_ref().len() != n_features) {
            return None;
        }
        let n = rows.len();
        let mut data = vec![0.0f32; n * n_features];
        data.par_chunks_mut(n.max(1))
            .enumerate()
            .for_each(|(f, col)| {
                for (i, v) in col.iter_mut().enumerate() {
                    *v = rows[i].as_ref()[f];
                }
            });
        if n == 0 {
            data.clear();
        }
        Some(Self {
            n_samples: n,
            n_features,
            data,
        })
    }

    /// Number of samples (rows).
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// Number of features (columns).
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Feature `f` of sample `i`.
    #[inline]
    pub fn get(&self, i: usize, f: usize) -> f32 {
        self.data[f * self.n_samples + i]
    }

    /// All samples' values of feature `f`.
    pub fn column(&self, f: usize) -> &[f32] {
        &self.data[f * self.n_samples..(f + 1) * self.n_samples]
    }

    /// Sample `i` as a [`FeatureSource`].
    pub fn row(&self, i: usize) -> MatrixRow<'_> {
        MatrixRow {
            matrix: self,
            row: i,
        }
    }
}

/// How features are quantised before the split search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BinningConfig {
    /// Bins per feature (2..=256): cut points are taken at this many quantiles.
    pub bins: usize,
    /// At most this many samples (evenly strided) are sorted to find the quantiles.
    pub quantile_sample: usize,
}

impl Default for BinningConfig {
    fn default() -> Self {
        Self {
            bins: 64,
            quantile_sample: 4096,
        }
    }
}

/// A [`FeatureMatrix`] quantised feature by feature.
///
/// Feature `f` has increasing cut points `edges[f]`; a value `v` falls in bin
/// `#{e in edges[f] : e <= v}`. So "bin <= j" is exactly "v < edges\[f\]\[j\]",
/// and a split found on bins is applied to raw values with that comparison,
/// with no quantisation at detection time.
#[derive(Debug, Clone)]
pub struct BinnedFeatures {
    n_samples: usize,
    bins: Vec<u8>,
    edges: Vec<Vec<f32>>,
}

impl BinnedFeatures {
    /// Quantises every column of `m` at its quantiles (see [`BinningConfig`]).
    pub fn new(m: &FeatureMatrix, cfg: &BinningConfig) -> Self {
        let n = m.n_samples();
        let nbins = cfg.bins.clamp(2, 256);
        let stride = n.div_ceil(cfg.quantile_sample.max(1)).max(1);
        let per_feature: Vec<(Vec<f32>, Vec<u8>)> = (0..m.n_features())
            .into_par_iter()
            .map(|f| {
                let col = m.column(f);
                let mut sample: Vec<f32> = col.iter().step_by(stride).copied().collect();
                sample.sort_unstable_by(f32::total_cmp);
                let mut edges: Vec<f32> = Vec::with_capacity(nbins - 1);
                if let (Some(&lo), Some(_)) = (sample.first(), sample.last()) {
                    for j in 1..nbins {
                        let e = sample[j * sample.len() / nbins];
                        // An edge at the minimum would leave bin 0 empty.
                        if e > lo && edges.last().is_none_or(|&l| e > l) {
                            edges.push(e);
                        }
                    }
                }
                let bins = col
                    .iter()
                    .map(|&v| edges.partition_point(|&e| e <= v) as u8)
                    .collect();
                (edges, bins)
            })
            .collect();
        let mut bins = Vec::with_capacity(n * m.n_features());
        let mut edges = Vec::with_capacity(m.n_features());
        for (e, b) in per_feature {
            edges.push(e);
            bins.extend_from_slice(&b);
        }
        Self {
            n_samples: n,
            bins,
            edges,
        }
    }

    /// Number of samples.
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// Number of features.
    pub fn n_features(&self) -> usize {
        self.edges.len()
    }

    /// The bins of feature `f` for all samples.
    #[inline]
    pub fn column(&self, f: usize) -> &[u8] {
        &self.bins[f * self.n_samples..(f + 1) * self.n_samples]
    }

    /// Cut points of feature `f` (bin count is `edges(f).len() + 1`).
    pub fn edges(&self, f: usize) -> &[f32] {
        &self.edges[f]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_is_column_major_and_rejects_ragged_rows() {
        let rows = vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]];
        let m = FeatureMatrix::from_rows(&rows, 3).unwrap();
        assert_eq!(m.column(1), &[2.0, 5.0]);
        assert_eq!(m.row(1).value(2), 6.0);
        assert!(FeatureMatrix::from_rows(&[vec![1.0], vec![1.0, 2.0]], 1).is_none());
    }

    #[test]
    fn bin_order_matches_raw_threshold_comparison() {
        let rows: Vec<Vec<f32>> = (0..500)
            .map(|i| vec![((i * 37) % 101) as f32 * 0.01, 0.5])
            .collect();
        let m = FeatureMatrix::from_rows(&rows, 2).unwrap();
        let b = BinnedFeatures::new(
            &m,
            &BinningConfig {
                bins: 16,
                quantile_sample: 100,
            },
        );
        let edges = b.edges(0);
        assert!(!edges.is_empty() && edges.len() <= 15);
        assert!(edges.windows(2).all(|w| w[0] < w[1]));
        for i in 0..500 {
            let v = m.get(i, 0);
            let bin = b.column(0)[i] as usize;
            for (j, &e) in edges.iter().enumerate() {
                assert_eq!(
                    bin <= j,
                    v < e,
                    "sample {i} value {v} bin {bin} edge {j}={e}"
                );
            }
        }
        // A constant feature has no cut point.
        assert!(b.edges(1).is_empty());
        assert!(b.column(1).iter().all(|&x| x == 0));
    }
}
