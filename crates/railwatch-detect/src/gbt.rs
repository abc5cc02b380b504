//! Gradient-boosted regression trees for a binary decision (logistic loss).
//!
//! A small, dependency-free implementation of second-order gradient boosting
//! (the XGBoost/LightGBM recipe) for tens of features and up to a few hundred
//! thousand samples: features are cut into quantile bins once, each tree is
//! grown level by level from per-node gradient/hessian histograms, leaves
//! take the Newton step `-G / (H + lambda)` shrunk by the learning rate.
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
        let binned: Vec<Vec<u8>> = (0..nf)
            .into_par_iter()
            .map(|f| rows.iter().map(|r| bin_of(&edges[f], r[f])).collect())
            .collect();
        let y: Vec<f64> = labels.iter().map(|&l| if l { 1.0 } else { 0.0 }).collect();
        let mut raw = vec![base as f64; n];
        let mut trees = Vec::with_capacity(cfg.trees);
        let mut grad = vec![0.0f64; n];
        let mut hess = vec![0.0f64; n];
        for _ in 0..cfg.trees {
            for i in 0..n {
                let p = 1.0 / (1.0 + (-raw[i]).exp());
                grad[i] = p - y[i];
                hess[i] = (p * (1.0 - p)).max(1e-12);
            }
            let tree = grow_tree(&binned, &edges, &grad, &hess, cfg);
            for (i, r) in raw.iter_mut().enumerate() {
                *r += tree_value_binned(&tree, &binned, &edges, i) as f64;
            }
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

fn tree_value_binned(tree: &Tree, binned: &[Vec<u8>], edges: &[Vec<f32>], i: usize) -> f32 {
    let mut k = 0usize;
    loop {
        let n = &tree.nodes[k];
        if n.feature == LEAF {
            return n.value;
        }
        let f = n.feature as usize;
        let b = binned[f][i] as usize;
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

/// Grows one tree level by level on the binned features.
fn grow_tree(
    binned: &[Vec<u8>],
    edges: &[Vec<f32>],
    grad: &[f64],
    hess: &[f64],
    cfg: &GbtConfig,
) -> Tree {
    let n = grad.len();
    let mut nodes: Vec<Node> = Vec::new();
    // (node index, the samples in it)
    let mut frontier: Vec<(usize, Vec<u32>)> = vec![(0, (0..n as u32).collect())];
    nodes.push(leaf(0.0));
    for depth in 0..=cfg.depth {
        let mut next = Vec::new();
        for (id, samples) in frontier {
            let (g, h) = samples.iter().fold((0.0, 0.0), |(g, h), &i| {
                (g + grad[i as usize], h + hess[i as usize])
            });
            let split = if depth < cfg.depth {
                best_split(binned, edges, grad, hess, &samples, g, h, cfg)
            } else {
                None
            };
            match split {
                Some(s) => {
                    let (l, r): (Vec<u32>, Vec<u32>) = samples
                        .iter()
                        .partition(|&&i| (binned[s.feature][i as usize] as usize) <= s.bin);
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
                    next.push((li, l));
                    next.push((ri, r));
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

#[allow(clippy::too_many_arguments)]
fn best_split(
    binned: &[Vec<u8>],
    edges: &[Vec<f32>],
    grad: &[f64],
    hess: &[f64],
    samples: &[u32],
    g: f64,
    h: f64,
    cfg: &GbtConfig,
) -> Option<Split> {
    if h < 2.0 * cfg.min_child_hessian {
        return None;
    }
    let parent = g * g / (h + cfg.lambda);
    let per_feature: Vec<Option<Split>> = (0..binned.len())
        .into_par_iter()
        .map(|f| {
            let nb = edges[f].len() + 1;
            if nb < 2 {
                return None;
            }
            let mut hg = vec![0.0f64; nb];
            let mut hh = vec![0.0f64; nb];
            let col = &binned[f];
            for &i in samples {
                let b = col[i as usize] as usize;
                hg[b] += grad[i as usize];
                hh[b] += hess[i as usize];
            }
            let (mut gl, mut hl) = (0.0, 0.0);
            let mut best: Option<Split> = None;
            for b in 0..nb - 1 {
                gl += hg[b];
                hl += hh[b];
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
            best
        })
        .collect();
    per_feature
        .into_iter()
        .flatten()
        .fold(None, |acc: Option<Split>, s| match acc {
            Some(a) if a.gain >= s.gain => Some(a),
            _ => Some(s),
        })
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
        let binned: Vec<Vec<u8>> = (0..3)
            .map(|f| rows.iter().map(|r| bin_of(&edges[f], r[f])).collect())
            .collect();
        for (i, r) in rows.iter().enumerate() {
            for t in &m.trees {
                assert_eq!(t.predict(r), tree_value_binned(t, &binned, &edges, i));
            }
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
