//! Gentle AdaBoost of small regression trees (decision stumps or depth-2 trees)
//! over binned single-value HOG features.
//!
//! Each round fits a weak learner `f` to the labels `y = ±1` by weighted least
//! squares (each leaf outputs the weighted mean of `y` in it, in `[-1, 1]`),
//! adds it to the strong score `F`, and reweights `w *= exp(-y f(x))`
//! (Friedman, Hastie & Tibshirani 2000, "Gentle AdaBoost").
//!
//! Speed comes from two tricks: features are quantised once into at most 256
//! bins ([`BinnedFeatures`]), so a split search is one histogram pass per
//! feature; and *weight trimming* searches splits only on the heaviest samples
//! carrying `1 - trim_fraction` of the weight (leaf values still use every
//! sample). Of a split node's two children only the smaller is counted; the
//! larger one's histograms are the parent's minus the smaller's.
//! Everything is deterministic: sums are sequential per feature and ties go
//! to the lower feature index.
//!
//! This module knows nothing of stages, thresholds or images.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::features::{BinnedFeatures, FeatureSource};

/// Parameters of the boosting rounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BoostConfig {
    /// Depth of each weak learner: 1 = decision stump, 2 = two-level tree.
    pub max_depth: u8,
    /// Lowest-weight samples summing to this fraction of the weight are left
    /// out of the split search (0 disables trimming).
    pub trim_fraction: f64,
    /// A split must leave at least this fraction of the node's weight on each side.
    pub min_leaf_weight_fraction: f64,
}

impl Default for BoostConfig {
    fn default() -> Self {
        Self {
            max_depth: 1,
            trim_fraction: 0.05,
            min_leaf_weight_fraction: 1e-4,
        }
    }
}

/// A node of a [`Tree`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Node {
    /// Go to `left` when `value(feature) < threshold`, else to `right`
    /// (indices into the tree's node list).
    Split {
        feature: u32,
        threshold: f32,
        left: u32,
        right: u32,
    },
    /// Output this value.
    Leaf { value: f32 },
}

/// A weak learner: a small regression tree whose root is node 0.
///
/// Deserialisation checks the node links (see [`Tree::from_nodes`]), so a
/// tree read from a model file cannot loop or index out of range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TreeNodes", into = "TreeNodes")]
pub struct Tree {
    nodes: Vec<Node>,
}

/// The serialised form of a [`Tree`].
#[derive(Serialize, Deserialize)]
struct TreeNodes {
    nodes: Vec<Node>,
}

impl TryFrom<TreeNodes> for Tree {
    type Error = String;
    fn try_from(t: TreeNodes) -> Result<Self, String> {
        Tree::from_nodes(t.nodes).ok_or_else(|| {
            "invalid tree: empty, or a child index that is out of range or not after its parent"
                .to_string()
        })
    }
}

impl From<Tree> for TreeNodes {
    fn from(t: Tree) -> Self {
        TreeNodes { nodes: t.nodes }
    }
}

impl Tree {
    /// A tree from its nodes (root first). Returns `None` when a child index is
    /// out of range or does not point forward (which would allow cycles).
    pub fn from_nodes(nodes: Vec<Node>) -> Option<Self> {
        if nodes.is_empty() {
            return None;
        }
        for (i, n) in nodes.iter().enumerate() {
            if let Node::Split { left, right, .. } = *n {
                let ok = |c: u32| (c as usize) > i && (c as usize) < nodes.len();
                if !ok(left) || !ok(right) {
                    return None;
                }
            }
        }
        Some(Self { nodes })
    }

    /// The nodes, root first.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// The tree's output for one sample; reads only the features on its path.
    #[inline]
    pub fn eval<S: FeatureSource + ?Sized>(&self, x: &S) -> f32 {
        let mut i = 0usize;
        loop {
            match self.nodes[i] {
                Node::Leaf { value } => return value,
                Node::Split {
                    feature,
                    threshold,
                    left,
                    right,
                } => {
                    i = if x.value(feature) < threshold {
                        left
                    } else {
                        right
                    } as usize;
                }
            }
        }
    }

    /// Every feature the tree may read.
    pub fn features(&self) -> impl Iterator<Item = u32> + '_ {
        self.nodes.iter().filter_map(|n| match n {
            Node::Split { feature, .. } => Some(*feature),
            Node::Leaf { .. } => None,
        })
    }

    /// The same tree reading feature `map(f)` wherever it read `f`.
    pub fn map_features(&self, map: impl Fn(u32) -> u32) -> Tree {
        Tree {
            nodes: self
                .nodes
                .iter()
                .map(|n| match *n {
                    Node::Split {
                        feature,
                        threshold,
                        left,
                        right,
                    } => Node::Split {
                        feature: map(feature),
                        threshold,
                        left,
                        right,
                    },
                    leaf => leaf,
                })
                .collect(),
        }
    }

    /// Largest feature index read plus one (0 for a constant tree).
    pub fn feature_bound(&self) -> u32 {
        self.features().map(|f| f + 1).max().unwrap_or(0)
    }
}

/// A split chosen on bins during training.
#[derive(Debug, Clone, Copy)]
struct BinSplit {
    feature: usize,
    /// Samples with `bin <= cut` go left.
    cut: u8,
    gain: f64,
}

/// Training state of one boosted classifier: samples, labels, weights and the
/// running strong score of every sample.
#[derive(Debug, Clone)]
pub struct Booster<'a> {
    x: &'a BinnedFeatures,
    y: Vec<f32>,
    w: Vec<f64>,
    scores: Vec<f32>,
    cfg: BoostConfig,
}

impl<'a> Booster<'a> {
    /// Starts boosting on `x` with labels `positive[i]`. Initial weights give
    /// each class half of the total mass (classes are usually unbalanced).
    ///
    /// # Panics
    /// When `positive.len() != x.n_samples()` (a programming error).
    pub fn new(x: &'a BinnedFeatures, positive: &[bool], cfg: BoostConfig) -> Self {
        assert_eq!(positive.len(), x.n_samples(), "one label per sample");
        let n_pos = positive.iter().filter(|&&p| p).count().max(1) as f64;
        let n_neg = positive.iter().filter(|&&p| !p).count().max(1) as f64;
        let w = positive
            .iter()
            .map(|&p| if p { 0.5 / n_pos } else { 0.5 / n_neg })
            .collect();
        Self {
            x,
            y: positive
                .iter()
                .map(|&p| if p { 1.0 } else { -1.0 })
                .collect(),
            w,
            scores: vec![0.0; positive.len()],
            cfg,
        }
    }

    /// The strong score `F(x_i)` of every sample so far.
    pub fn scores(&self) -> &[f32] {
        &self.scores
    }

    /// The current sample weights (summing to 1).
    pub fn weights(&self) -> &[f64] {
        &self.w
    }

    /// Fits one weak learner, adds it to the scores and reweights the samples.
    /// Returns `None` when no split reduces the weighted error (e.g. every
    /// feature is constant); the state is then unchanged.
    pub fn round(&mut self) -> Option<Tree> {
        let search = self.trimmed_indices();
        let wy: Vec<f64> = self
            .w
            .iter()
            .zip(&self.y)
            .map(|(&w, &y)| w * f64::from(y))
            .collect();
        // Grow the structure on the trimmed samples.
        let mut splits: Vec<(usize, BinSplit)> = Vec::new(); // (node index, split)
        let mut nodes: Vec<Option<BinSplit>> = Vec::new();
        let mut children: Vec<(u32, u32)> = Vec::new();
        let max_depth = self.cfg.max_depth.max(1);
        // (node, its samples, its depth, its histograms when already known)
        type Item = (usize, Vec<usize>, u8, Option<Histograms>);
        let mut frontier: Vec<Item> = vec![(0, search, 0, None)];
        nodes.push(None);
        children.push((0, 0));
        while let Some((node, idx, depth, hists)) = frontier.pop() {
            if depth >= max_depth {
                continue;
            }
            let hists = hists.unwrap_or_else(|| self.histograms(&idx, &wy));
            let Some(s) = self.best_split(&hists, &idx, &wy) else {
                continue;
            };
            nodes[node] = Some(s);
            splits.push((node, s));
            let col = self.x.column(s.feature);
            let (l, r): (Vec<usize>, Vec<usize>) = idx.iter().partition(|&&i| col[i] <= s.cut);
            let li = nodes.len();
            nodes.push(None);
            children.push((0, 0));
            let ri = nodes.len();
            nodes.push(None);
            children.push((0, 0));
            children[node] = (li as u32, ri as u32);
            // Children that may split get histograms: the smaller child's
            // counted, the larger one's the parent's minus it.
            let (hl, hr) = if depth + 1 < max_depth {
                if l.len() <= r.len() {
                    let hl = self.histograms(&l, &wy);
                    let hr = hists.minus(&hl);
                    (Some(hl), Some(hr))
                } else {
                    let hr = self.histograms(&r, &wy);
                    (Some(hists.minus(&hr)), Some(hr))
                }
            } else {
                (None, None)
            };
            // Depth-first, left first, so child indices always point forward.
            frontier.push((ri, r, depth + 1, hr));
            frontier.push((li, l, depth + 1, hl));
        }
        if splits.is_empty() {
            return None;
        }
        // Leaf values on all samples.
        let route = |i: usize| -> usize {
            let mut n = 0usize;
            while let Some(s) = nodes[n] {
                n = if self.x.column(s.feature)[i] <= s.cut {
                    children[n].0
                } else {
                    children[n].1
                } as usize;
            }
            n
        };
        let leaf_of: Vec<usize> = (0..self.y.len()).map(route).collect();
        let mut sw = vec![0.0f64; nodes.len()];
        let mut swy = vec![0.0f64; nodes.len()];
        for (i, &leaf) in leaf_of.iter().enumerate() {
            sw[leaf] += self.w[i];
            swy[leaf] += wy[i];
        }
        let tree_nodes: Vec<Node> = nodes
            .iter()
            .enumerate()
            .map(|(n, s)| match s {
                Some(s) => Node::Split {
                    feature: s.feature as u32,
                    threshold: self.x.edges(s.feature)[s.cut as usize],
                    left: children[n].0,
                    right: children[n].1,
                },
                None => Node::Leaf {
                    value: if sw[n] > 0.0 {
                        (swy[n] / sw[n]) as f32
                    } else {
                        0.0
                    },
                },
            })
            .collect();
        let tree = Tree::from_nodes(tree_nodes)?;
        let leaf_value = |n: usize| match tree.nodes()[n] {
            Node::Leaf { value } => value,
            Node::Split { .. } => 0.0,
        };
        let mut total = 0.0f64;
        for (i, &leaf) in leaf_of.iter().enumerate() {
            let f = leaf_value(leaf);
            self.scores[i] += f;
            self.w[i] *= f64::from(-self.y[i] * f).exp();
            total += self.w[i];
        }
        if total > 0.0 {
            self.w.iter_mut().for_each(|w| *w /= total);
        }
        Some(tree)
    }

    /// Indices of the heaviest samples holding `1 - trim_fraction` of the weight,
    /// in increasing index order.
    fn trimmed_indices(&self) -> Vec<usize> {
        let n = self.w.len();
        if self.cfg.trim_fraction <= 0.0 {
            return (0..n).collect();
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_unstable_by(|&a, &b| self.w[b].total_cmp(&self.w[a]).then(a.cmp(&b)));
        let total: f64 = self.w.iter().sum();
        let keep_mass = (1.0 - self.cfg.trim_fraction.min(1.0)) * total;
        let mut acc = 0.0;
        let mut k = 0;
        while k < n && (acc < keep_mass || k == 0) {
            acc += self.w[order[k]];
            k += 1;
        }
        order.truncate(k);
        order.sort_unstable();
        order
    }

    /// The histograms of the samples `idx`, every feature (in parallel over features).
    fn histograms(&self, idx: &[usize], wy: &[f64]) -> Histograms {
        // The samples' (w, wy) in `idx` order, gathered once for all features.
        let weights: Vec<[f64; 2]> = idx.iter().map(|&i| [self.w[i], wy[i]]).collect();
        Histograms(
            (0..self.x.n_features())
                .into_par_iter()
                .map(|f| {
                    let nb = self.x.edges(f).len() + 1;
                    histogram(self.x.column(f), idx, &weights, nb)
                })
                .collect(),
        )
    }

    /// The best split of the samples `idx`, whose histograms are `hists`,
    /// over all features, by reduction of the weighted squared error; `None`
    /// when no split helps.
    fn best_split(&self, hists: &Histograms, idx: &[usize], wy: &[f64]) -> Option<BinSplit> {
        let tot_w: f64 = idx.iter().map(|&i| self.w[i]).sum();
        let tot_wy: f64 = idx.iter().map(|&i| wy[i]).sum();
        if tot_w <= 0.0 {
            return None;
        }
        let base = tot_wy * tot_wy / tot_w;
        let min_w = self.cfg.min_leaf_weight_fraction * tot_w;
        let best = hists
            .0
            .par_iter()
            .enumerate()
            .filter_map(|(f, hist)| {
                let nb = hist.len();
                if nb < 2 {
                    return None;
                }
                let (mut lw, mut lwy) = (0.0, 0.0);
                let mut best: Option<BinSplit> = None;
                for (cut, h) in hist[..nb - 1].iter().enumerate() {
                    lw += h[0];
                    lwy += h[1];
                    let (rw, rwy) = (tot_w - lw, tot_wy - lwy);
                    if lw < min_w || rw < min_w || lw <= 0.0 || rw <= 0.0 {
                        continue;
                    }
                    let gain = lwy * lwy / lw + rwy * rwy / rw - base;
                    if best.is_none_or(|b| gain > b.gain) {
                        best = Some(BinSplit {
                            feature: f,
                            cut: cut as u8,
                            gain,
                        });
                    }
                }
                best
            })
            .reduce_with(|a, b| {
                if b.gain > a.gain || (b.gain == a.gain && b.feature < a.feature) {
                    b
                } else {
                    a
                }
            })?;
        (best.gain > 1e-12 * tot_w).then_some(best)
    }
}

/// Per feature, the summed `(w, wy)` of a node's samples in each of the
/// feature's bins.
struct Histograms(Vec<Vec<[f64; 2]>>);

impl Histograms {
    /// `self - other`, bin by bin: a node's histograms minus one child's
    /// are the other child's.
    fn minus(&self, other: &Histograms) -> Histograms {
        Histograms(
            self.0
                .par_iter()
                .zip(&other.0)
                .map(|(a, b)| {
                    a.iter()
                        .zip(b)
                        .map(|(x, y)| [x[0] - y[0], x[1] - y[1]])
                        .collect()
                })
                .collect(),
        )
    }
}

/// Summed `(w, wy)` in each of the first `nb` bins of the samples `idx` of
/// one feature column.
///
/// Even and odd samples go to two histograms, added at the end, so that runs
/// of samples in one bin do not wait on each other's additions.
fn histogram(col: &[u8], idx: &[usize], weights: &[[f64; 2]], nb: usize) -> Vec<[f64; 2]> {
    let mut h = [[[0.0f64; 2]; 256]; 2];
    let mut pairs = idx.chunks_exact(2).zip(weights.chunks_exact(2));
    for (i, w) in &mut pairs {
        let (a, b) = (col[i[0]] as usize, col[i[1]] as usize);
        h[0][a][0] += w[0][0];
        h[0][a][1] += w[0][1];
        h[1][b][0] += w[1][0];
        h[1][b][1] += w[1][1];
    }
    if idx.len() % 2 == 1 {
        let (i, w) = (idx[idx.len() - 1], weights[idx.len() - 1]);
        let a = col[i] as usize;
        h[0][a][0] += w[0];
        h[0][a][1] += w[1];
    }
    let [even, odd] = &h;
    even.iter()
        .zip(odd)
        .take(nb)
        .map(|(e, o)| [e[0] + o[0], e[1] + o[1]])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{BinningConfig, FeatureMatrix};
    use railwatch_core::rng::SplitMix64;

    /// Two-class data: feature 2 separates the classes at 0.5 (with 5% label
    /// noise), the other features are noise.
    fn data(n: usize, seed: u64) -> (FeatureMatrix, Vec<bool>) {
        let mut rng = SplitMix64::new(seed);
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        for _ in 0..n {
            let row: Vec<f32> = (0..6)
                .map(|_| (rng.next_u64() % 1000) as f32 / 1000.0)
                .collect();
            let truth = row[2] > 0.5;
            let noisy = rng.below(20) == 0;
            labels.push(truth != noisy);
            rows.push(row);
        }
        (FeatureMatrix::from_rows(&rows, 6).unwrap(), labels)
    }

    #[test]
    fn a_childs_histograms_by_subtraction_equal_the_direct_count() {
        let (m, y) = data(1001, 4);
        let b = BinnedFeatures::new(&m, &BinningConfig::default());
        let boost = Booster::new(&b, &y, BoostConfig::default());
        let wy: Vec<f64> = boost
            .w
            .iter()
            .zip(&boost.y)
            .map(|(&w, &y)| w * f64::from(y))
            .collect();
        let all: Vec<usize> = (0..1001).collect();
        let (l, r): (Vec<usize>, Vec<usize>) = all.iter().partition(|&&i| i % 3 == 0);
        let parent = boost.histograms(&all, &wy);
        let direct = boost.histograms(&r, &wy);
        let derived = parent.minus(&boost.histograms(&l, &wy));
        assert_eq!(direct.0.len(), 6);
        for (a, d) in direct.0.iter().zip(&derived.0) {
            assert_eq!(a.len(), d.len());
            for (x, z) in a.iter().zip(d) {
                assert!((x[0] - z[0]).abs() < 1e-12 && (x[1] - z[1]).abs() < 1e-12);
            }
        }
        // Each feature's bins hold all the weight of its samples.
        let total: f64 = r.iter().map(|&i| boost.w[i]).sum();
        for h in &direct.0 {
            assert!((h.iter().map(|e| e[0]).sum::<f64>() - total).abs() < 1e-12);
        }
    }

    #[test]
    fn first_stump_finds_the_informative_feature_and_threshold() {
        let (m, y) = data(2000, 1);
        let b = BinnedFeatures::new(&m, &BinningConfig::default());
        let mut boost = Booster::new(&b, &y, BoostConfig::default());
        let t = boost.round().unwrap();
        match t.nodes()[0] {
            Node::Split {
                feature, threshold, ..
            } => {
                assert_eq!(feature, 2);
                assert!((threshold - 0.5).abs() < 0.03, "threshold {threshold}");
            }
            Node::Leaf { .. } => panic!("no split"),
        }
        // Leaves are weighted means of y: inside [-1, 1], of opposite signs.
        let lo = t.eval(&[0.0, 0.0, 0.1, 0.0, 0.0, 0.0][..]);
        let hi = t.eval(&[0.0, 0.0, 0.9, 0.0, 0.0, 0.0][..]);
        assert!((-1.0..0.0).contains(&lo) && (0.0..=1.0).contains(&hi));
        let w: f64 = boost.weights().iter().sum();
        assert!((w - 1.0).abs() < 1e-9);
    }

    #[test]
    fn boosting_reduces_training_error_and_is_deterministic() {
        // An xor-like target a stump cannot fit alone: needs several rounds or depth 2.
        let mut rng = SplitMix64::new(3);
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for _ in 0..1500 {
            let r: Vec<f32> = (0..4)
                .map(|_| (rng.next_u64() % 997) as f32 / 997.0)
                .collect();
            y.push((r[0] > 0.5) != (r[1] > 0.5));
            rows.push(r);
        }
        let m = FeatureMatrix::from_rows(&rows, 4).unwrap();
        let b = BinnedFeatures::new(&m, &BinningConfig::default());
        let err = |scores: &[f32]| {
            scores
                .iter()
                .zip(&y)
                .filter(|(&s, &p)| (s > 0.0) != p)
                .count() as f64
                / y.len() as f64
        };
        let cfg = BoostConfig {
            max_depth: 2,
            ..BoostConfig::default()
        };
        let mut a = Booster::new(&b, &y, cfg);
        let trees: Vec<Tree> = (0..10).filter_map(|_| a.round()).collect();
        assert!(err(a.scores()) < 0.05, "depth-2 error {}", err(a.scores()));
        // Scores equal the sum of the trees evaluated on raw values.
        for i in (0..y.len()).step_by(97) {
            let s: f32 = trees.iter().map(|t| t.eval(&m.row(i))).sum();
            assert!((s - a.scores()[i]).abs() < 1e-4);
        }
        let mut again = Booster::new(&b, &y, cfg);
        let trees2: Vec<Tree> = (0..10).filter_map(|_| again.round()).collect();
        assert_eq!(trees, trees2);
    }

    #[test]
    fn constant_features_give_no_learner() {
        let m = FeatureMatrix::from_rows(&[vec![1.0], vec![1.0], vec![1.0]], 1).unwrap();
        let b = BinnedFeatures::new(&m, &BinningConfig::default());
        let mut boost = Booster::new(&b, &[true, false, true], BoostConfig::default());
        assert!(boost.round().is_none());
        assert!(Tree::from_nodes(vec![Node::Split {
            feature: 0,
            threshold: 0.0,
            left: 0,
            right: 1
        }])
        .is_none());
        let bad = r#"{"nodes":[{"split":{"feature":0,"threshold":0.5,"left":0,"right":0}}]}"#;
        assert!(serde_json::from_str::<Tree>(bad).is_err());
    }
}
