//! Gradient-boosted regression trees for a binary decision (logistic loss).
//!
//! A small, dependency-free implementation of second-order gradient boosting
//! (the XGBoost/LightGBM recipe) for tens of features and up to a few hundred
//! thousand samples: features are cut into quantile bins once, each tree is
//! grown level by level from per-node gradient/hessian histograms (one pass
//! over the smaller child's samples; the larger child's is its parent's
//! minus the smaller's), leaves take the Newton step `-G / (H + lambda)`
//! shrunk by the learning rate.
//! The model predicts a log-odds score; larger means "positive".
//!
//! What it does not do: multi-class, missing values (NaN is treated as the
//! smallest value), sample weights, early stopping on a validation set. It
//! serves the second-stage rescoring of [`crate::rescore`], not general ML.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Training settings of [`Gbt::fit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GbtConfig {
    /// Number of trees.
    pub trees: usize,
    /// Depth of every tree (a depth-`d` tree has up to `2^d` leaves).
    pub depth: usize,
    /// Shrinkage applied to every leaf value.
    pub learning_rate: f32,
    /// Quantile bins per feature (at most 256).
    pub bins: usize,
    /// L2 penalty on leaf values (the `lambda` of XGBoost).
    pub lambda: f64,
    /// Smallest summed hessian a child may have (guards against leaves of a handful of samples).
    pub min_child_hessian: f64,
}

impl Default for GbtConfig {
    fn default() -> Self {
        Self {
            trees: 150,
            depth: 4,
            learning_rate: 0.1,
            bins: 64,
            lambda: 1.0,
            min_child_hessian: 2.0,
        }
    }
}

/// One node of a [`Tree`]: an internal split or, when `feature` is
/// [`LEAF`], a leaf holding `value`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// The feature split on, or [`LEAF`].
    pub feature: u32,
    /// Samples with `x[feature] <= threshold` go to `left`, others to `right`.
    pub threshold: f32,
    /// Index of the left child in [`Tree::nodes`].
    pub left: u32,
    /// Index of the right child.
    pub right: u32,
    /// The leaf's contribution to the log-odds (0 for internal nodes).
    pub value: f32,
}

/// Marks a leaf in [`Node::feature`].
pub const LEAF: u32 = u32::MAX;

/// A regression tree; node 0 is the root.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tree {
    pub nodes: Vec<Node>,
}

impl Tree {
    /// The leaf value `x` falls into.
    pub fn predict(&self, x: &[f32]) -> f32 {
        let mut i = 0usize;
        loop {
            let n = &self.nodes[i];
            if n.feature == LEAF {
                return n.value;
            }
            let v = x.get(n.feature as usize).copied().unwrap_or(0.0);
            i = if v <= n.threshold || v.is_nan() {
                n.left as usize
            } else {
                n.right as usize
            };
        }
    }

    /// True when every child index points forward inside the tree and every
    /// split names a feature below `n_features` (what a loaded model must hold).
    pub fn is_valid(&self, n_features: usize) -> bool {
        !self.nodes.is_empty()
            && self.nodes.iter().enumerate().all(|(i, n)| {
                n.feature == LEAF
                    || ((n.feature as usize) < n_features
                        && (n.left as usize) > i
                        && (n.right as usize) > i
                        && (n.left as usize) < self.nodes.len()
                        && (n.right as usize) < self.nodes.len()
                        && n.threshold.is_finite())
            })
    }
}

/// A trained ensemble: `base + sum of tree values` is the log-odds of "positive".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gbt {
    /// Length of the feature vectors it was trained on.
    pub n_features: usize,
    /// The starting log-odds (of the training set's positive rate).
    pub base: f32,
    pub trees: Vec<Tree>,
}

impl Gbt {
    /// The log-odds score of one feature vector.
    pub fn predict(&self, x: &[f32]) -> f32 {
        self.base + self.trees.iter().map(|t| t.predict(x)).sum::<f32>()
    }

    /// True when the model can score vectors of length `n_features`.
    pub fn is_valid_for(&self, n_features: usize) -> bool {
        self.n_features == n_features
            && self.base.is_finite()
            && self.trees.iter().all(|t| t.is_valid(n_features))
    }

    /// Fits the ensemble to `rows` (all of one length) labelled by `labels`.
    ///
    /// Deterministic: no sampling. With no positive or no negative the
    /// ensemble is a constant (no trees).
    ///
    /// # Panics
    /// When `rows` and `labels` differ in length or the rows differ in length.
    pub fn fit(rows: &[Vec<f32>], labels: &[bool], cfg: &GbtConfig) -> Gbt {
        assert_eq!(rows.len(), labels.len(), "one label per row");
        let n = rows.len();
        let nf = rows.first().map_or(0, Vec::len);
        assert!(rows.iter().all(|r| r.len() == nf), "rows of one length");
        let pos = labels.iter().filter(|&&l| l).count();
        if pos == 0 || pos == n {
            let base = if pos == 0 { -10.0 } else { 10.0 };
            return Gbt {
                n_features: nf,
                base,
                trees: Vec::new(),
            };
        }
        let p0 = pos as f64 / n as f64;
        let base = (p0 / (1.0 - p0)).ln() as f32;
        let bins = cfg.bins.clamp(2, 256);
        let edges: Vec<Vec<f32>> = (0..nf)
            .into_par_iter()
            .map(|f| quantile_edges(rows.iter().map(|r| r[f]), bins))
            .collect();
        let binned = Binned::new(rows, &edges);
        let y: Vec<f64> = labels.iter().map(|&l| if l { 1.0 } else { 0.0 }).collect();
        let mut raw = vec![base as f64; n];
        let mut trees = Vec::with_capacity(cfg.trees);
        let mut grad = vec![0.0f64; n];
        let mut hess = vec![0.0f64; n];
        for _ in 0..cfg.trees {
            (&mut grad, &mut hess, &raw, &y)
                .into_par_iter()
                .for_each(|(g, h, &r, &y)| {
                    let p = 1.0 / (1.0 + (-r).exp());
                    *g = p - y;
                    *h = (p * (1.0 - p)).max(1e-12);
                });
            let tree = grow_tree(&binned, &edges, &grad, &hess, cfg);
            raw.par_iter_mut().enumerate().for_each(|(i, r)| {
                *r += tree_value_binned(&tree, binned.row(i), &edges) as f64;
            });
            trees.push(tree);
        }
        Gbt {
            n_features: nf,
            base,
            trees,
        }
    }
}

/// Up to `bins - 1` increasing cut points at quantiles of `values`.
fn quantile_edges(values: impl Iterator<Item = f32>, bins: usize) -> Vec<f32> {
    let mut v: Vec<f32> = values
        .map(|x| if x.is_nan() { f32::MIN } else { x })
        .collect();
    v.sort_by(f32::total_cmp);
    let mut edges: Vec<f32> = Vec::with_capacity(bins);
    for k in 1..bins {
        let q = v[(k * v.len() / bins).min(v.len() - 1)];
        if edges.last().is_none_or(|&e| q > e) {
            edges.push(q);
        }
    }
    // The largest value needs no cut above it.
    if edges.last().is_some_and(|&e| e >= v[v.len() - 1]) {
        edges.pop();
    }
    edges
}

/// The bin of `x`: the number of cut points below it, so `x <= edges[b]` for bin `b`.
fn bin_of(edges: &[f32], x: f32) -> u8 {
    let x = if x.is_nan() { f32::MIN } else { x };
    edges.partition_point(|&e| e < x) as u8
}

/// The features of every sample as bin numbers, row-major (one row of
/// `n_features` bytes per sample), with where each feature's bins start in a
/// [`Histogram`].
struct Binned {
    bins: Vec<u8>,
    nf: usize,
    /// `offsets[f]..offsets[f + 1]` are feature `f`'s bins in a histogram.
    offsets: Vec<usize>,
}

impl Binned {
    fn new(rows: &[Vec<f32>], edges: &[Vec<f32>]) -> Self {
        let nf = edges.len();
        let mut bins = vec![0u8; rows.len() * nf];
        bins.par_chunks_mut(nf.max(1))
            .zip(rows)
            .for_each(|(out, r)| {
                for (f, o) in out.iter_mut().enumerate() {
                    *o = bin_of(&edges[f], r[f]);
                }
            });
        let mut offsets = Vec::with_capacity(nf + 1);
        offsets.push(0);
        for e in edges {
            offsets.push(offsets.last().copied().unwrap_or(0) + e.len() + 1);
        }
        Self { bins, nf, offsets }
    }

    fn row(&self, i: usize) -> &[u8] {
        &self.bins[i * self.nf..(i + 1) * self.nf]
    }

    fn n_bins(&self) -> usize {
        self.offsets.last().copied().unwrap_or(0)
    }
}

/// Summed gradient and hessian per bin of every feature, laid out by
/// [`Binned::offsets`].
#[derive(Clone)]
struct Histogram(Vec<[f64; 2]>);

/// Samples per chunk of [`Histogram::of`]; fixed, so that sums do not depend
/// on how rayon splits the work (results are deterministic).
const HIST_CHUNK: usize = 8192;

impl Histogram {
    /// The histogram of `samples`: chunks of [`HIST_CHUNK`] samples are
    /// counted in parallel, one pass over each sample's row of bins, and
    /// summed in chunk order.
    fn of(binned: &Binned, grad: &[f64], hess: &[f64], samples: &[u32]) -> Self {
        let count = |chunk: &[u32]| {
            let mut h = vec![[0.0f64; 2]; binned.n_bins()];
            for &i in chunk {
                let i = i as usize;
                let (g, hs) = (grad[i], hess[i]);
                for (&b, &off) in binned.row(i).iter().zip(&binned.offsets) {
                    let e = &mut h[off + b as usize];
                    e[0] += g;
                    e[1] += hs;
                }
            }
            h
        };
        if samples.len() <= HIST_CHUNK {
            return Self(count(samples));
        }
        let parts: Vec<Vec<[f64; 2]>> = samples.par_chunks(HIST_CHUNK).map(count).collect();
        let mut parts = parts.into_iter();
        let mut h = parts.next().unwrap_or_default();
        for p in parts {
            for (a, b) in h.iter_mut().zip(&p) {
                a[0] += b[0];
                a[1] += b[1];
            }
        }
        Self(h)
    }

    /// The node's summed gradient and hessian (over the first feature's
    /// bins); `None` for an empty histogram (no features, or a node at the
    /// last depth, which gets none).
    fn totals(&self, binned: &Binned) -> Option<(f64, f64)> {
        let first = self.0.get(..*binned.offsets.get(1)?)?;
        Some(
            first
                .iter()
                .fold((0.0, 0.0), |(g, h), e| (g + e[0], h + e[1])),
        )
    }

    /// `self - other`: the histogram of a node's other child.
    fn minus(&self, other: &Histogram) -> Self {
        Self(
            self.0
                .iter()
                .zip(&other.0)
                .map(|(a, b)| [a[0] - b[0], a[1] - b[1]])
                .collect(),
        )
    }
}

fn tree_value_binned(tree: &Tree, row: &[u8], edges: &[Vec<f32>]) -> f32 {
    let mut k = 0usize;
    loop {
        let n = &tree.nodes[k];
        if n.feature == LEAF {
            return n.value;
        }
        let f = n.feature as usize;
        let b = row[f] as usize;
        // Split thresholds are cut points, so the bin decides exactly.
        let left = b < edges[f].len() && edges[f][b] <= n.threshold;
        k = if left { n.left } else { n.right } as usize;
    }
}

struct Split {
    feature: usize,
    bin: usize,
    gain: f64,
}

/// Grows one tree level by level on the binned features. Only the smaller
/// child of a split is counted into a histogram; the larger one's is its
/// parent's minus the smaller's.
fn grow_tree(
    binned: &Binned,
    edges: &[Vec<f32>],
    grad: &[f64],
    hess: &[f64],
    cfg: &GbtConfig,
) -> Tree {
    let n = grad.len();
    let mut nodes: Vec<Node> = Vec::new();
    let all: Vec<u32> = (0..n as u32).collect();
    let root = Histogram::of(binned, grad, hess, &all);
    // (node index, the samples in it, their histogram)
    let mut frontier: Vec<(usize, Vec<u32>, Histogram)> = vec![(0, all, root)];
    nodes.push(leaf(0.0));
    for depth in 0..=cfg.depth {
        let mut next = Vec::new();
        for (id, samples, hist) in frontier {
            let (g, h) = hist.totals(binned).unwrap_or_else(|| {
                samples.iter().fold((0.0, 0.0), |(g, h), &i| {
                    (g + grad[i as usize], h + hess[i as usize])
                })
            });
            let split = if depth < cfg.depth {
                best_split(&hist, binned, edges, g, h, cfg)
            } else {
                None
            };
            match split {
                Some(s) => {
                    let (l, r): (Vec<u32>, Vec<u32>) = samples
                        .iter()
                        .partition(|&&i| (binned.row(i as usize)[s.feature] as usize) <= s.bin);
                    let (li, ri) = (nodes.len(), nodes.len() + 1);
                    nodes.push(leaf(0.0));
                    nodes.push(leaf(0.0));
                    nodes[id] = Node {
                        feature: s.feature as u32,
                        threshold: edges[s.feature][s.bin],
                        left: li as u32,
                        right: ri as u32,
                        value: 0.0,
                    };
                    // Children at the last depth become leaves: no histogram needed.
                    let (hl, hr) = if depth + 1 < cfg.depth {
                        if l.len() <= r.len() {
                            let hl = Histogram::of(binned, grad, hess, &l);
                            let hr = hist.minus(&hl);
                            (hl, hr)
                        } else {
                            let hr = Histogram::of(binned, grad, hess, &r);
                            (hist.minus(&hr), hr)
                        }
                    } else {
                        (Histogram(Vec::new()), Histogram(Vec::new()))
                    };
                    next.push((li, l, hl));
                    next.push((ri, r, hr));
                }
                None => {
                    nodes[id] = leaf((-g / (h + cfg.lambda)) as f32 * cfg.learning_rate);
                }
            }
        }
        if next.is_empty() {
            break;
        }
        frontier = next;
    }
    Tree { nodes }
}

fn leaf(value: f32) -> Node {
    Node {
        feature: LEAF,
        threshold: 0.0,
        left: 0,
        right: 0,
        value,
    }
}

/// The best split of a node with histogram `hist` and sums `g`, `h`.
/// Features are tried in order and the first of equal gains wins.
fn best_split(
    hist: &Histogram,
    binned: &Binned,
    edges: &[Vec<f32>],
    g: f64,
    h: f64,
    cfg: &GbtConfig,
) -> Option<Split> {
    if h < 2.0 * cfg.min_child_hessian {
        return None;
    }
    let parent = g * g / (h + cfg.lambda);
    let mut best: Option<Split> = None;
    for (f, e) in edges.iter().enumerate() {
        let nb = e.len() + 1;
        if nb < 2 {
            continue;
        }
        let bins = &hist.0[binned.offsets[f]..binned.offsets[f] + nb];
        let (mut gl, mut hl) = (0.0, 0.0);
        for (b, bin) in bins[..nb - 1].iter().enumerate() {
            gl += bin[0];
            hl += bin[1];
            let (gr, hr) = (g - gl, h - hl);
            if hl < cfg.min_child_hessian || hr < cfg.min_child_hessian {
                continue;
            }
            let gain = gl * gl / (hl + cfg.lambda) + gr * gr / (hr + cfg.lambda) - parent;
            if gain > 1e-9 && best.as_ref().is_none_or(|s| gain > s.gain) {
                best = Some(Split {
                    feature: f,
                    bin: b,
                    gain,
                });
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn xor_data(n: usize) -> (Vec<Vec<f32>>, Vec<bool>) {
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as f32) / (1u64 << 31) as f32
        };
        for _ in 0..n {
            let (a, b, noise) = (next(), next(), next());
            rows.push(vec![a, b, noise]);
            labels.push((a > 0.5) != (b > 0.5));
        }
        (rows, labels)
    }

    #[test]
    fn learns_xor_which_no_linear_model_can() {
        let (rows, labels) = xor_data(2000);
        let m = Gbt::fit(&rows, &labels, &GbtConfig::default());
        let (test, tl) = xor_data(500);
        let right = test
            .iter()
            .zip(&tl)
            .filter(|(r, &l)| (m.predict(r) > 0.0) == l)
            .count();
        assert!(right as f64 / 500.0 > 0.95, "accuracy {right}/500");
        assert!(m.is_valid_for(3));
        assert!(!m.is_valid_for(4));
    }

    #[test]
    fn binned_and_raw_predictions_agree() {
        let (rows, labels) = xor_data(600);
        let cfg = GbtConfig {
            trees: 5,
            ..GbtConfig::default()
        };
        let m = Gbt::fit(&rows, &labels, &cfg);
        let edges: Vec<Vec<f32>> = (0..3)
            .map(|f| quantile_edges(rows.iter().map(|r| r[f]), cfg.bins))
            .collect();
        let binned = Binned::new(&rows, &edges);
        for (i, r) in rows.iter().enumerate() {
            for t in &m.trees {
                assert_eq!(t.predict(r), tree_value_binned(t, binned.row(i), &edges));
            }
        }
    }

    #[test]
    fn a_histogram_by_subtraction_equals_the_direct_count() {
        // More samples than one chunk, so the parallel sum is exercised.
        let (rows, _) = xor_data(HIST_CHUNK * 2 + 100);
        let edges: Vec<Vec<f32>> = (0..3)
            .map(|f| quantile_edges(rows.iter().map(|r| r[f]), 64))
            .collect();
        let binned = Binned::new(&rows, &edges);
        let grad: Vec<f64> = (0..rows.len()).map(|i| (i % 7) as f64 - 3.0).collect();
        let hess: Vec<f64> = (0..rows.len()).map(|i| 0.1 + (i % 3) as f64).collect();
        let all: Vec<u32> = (0..rows.len() as u32).collect();
        let (left, right): (Vec<u32>, Vec<u32>) =
            all.iter().partition(|&&i| rows[i as usize][0] < 0.3);
        let parent = Histogram::of(&binned, &grad, &hess, &all);
        let l = Histogram::of(&binned, &grad, &hess, &left);
        let r = Histogram::of(&binned, &grad, &hess, &right);
        let by_subtraction = parent.minus(&l);
        assert_eq!(r.0.len(), binned.n_bins());
        for (a, b) in r.0.iter().zip(&by_subtraction.0) {
            assert!((a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6);
        }
        // Every sample lands once per feature.
        let total_h: f64 = hess.iter().sum();
        for f in 0..3 {
            let h: f64 = parent.0[binned.offsets[f]..binned.offsets[f + 1]]
                .iter()
                .map(|e| e[1])
                .sum();
            assert!((h - total_h).abs() < 1e-6 * total_h);
        }
    }

    #[test]
    fn one_class_gives_a_constant_model() {
        let rows = vec![vec![1.0], vec![2.0]];
        let m = Gbt::fit(&rows, &[true, true], &GbtConfig::default());
        assert!(m.trees.is_empty());
        assert!(m.predict(&[0.0]) > 0.0);
    }

    #[test]
    fn a_corrupt_tree_is_invalid() {
        let t = Tree {
            nodes: vec![Node {
                feature: 0,
                threshold: 0.0,
                left: 0,
                right: 5,
                value: 0.0,
            }],
        };
        assert!(!t.is_valid(1));
    }
}
