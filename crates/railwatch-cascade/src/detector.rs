//! The cascade as a sliding-window post detector: every window of every
//! pyramid level in the detector's scale range goes through the cascade
//! (reading features in place from the level's HOG grid), windows scoring at
//! least the operating threshold become detections, then non-maximum
//! suppression. Same pyramid, NMS and output as the SVM detector.
//!
//! Per level, the cascade is first laid out flat for that level's grid
//! (`LevelCascade`): every split holds the offset of its feature in the
//! grid's block array instead of a descriptor index, so a window's feature
//! read is one load from the window's base, with no offset table in
//! between. A block projection (see [`crate::projection`]) is marked in its
//! split's offset and read as the dot product of its blocks, in place; a
//! cascade without projections runs a loop compiled without that check. The
//! stages, trees and comparisons are the cascade's own, in the same order,
//! so the scores are bit-identical to [`Cascade::score`] on the window
//! (tested).
//!
//! This module does not train; see [`crate::training`].

use image::RgbImage;
use railwatch_core::{Detection, DetectorKind};
use railwatch_detect::hog::HogParams;
use railwatch_detect::nms::{nms, NmsConfig};
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig, PyramidLevel};
use railwatch_detect::regress::BoxRegressor;
use railwatch_detect::rescore::Rescorer;
use railwatch_detect::window::WindowShape;
use railwatch_detect::Detector;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::boost::Node;
use crate::cascade::{Cascade, Evaluation};
use crate::error::CascadeError;
use crate::grid::OffsetTable;
use crate::projection::block_dot_slice;

/// The `left` of a [`FlatNode`] that is a leaf.
const LEAF: u32 = u32::MAX;

/// Marks an offset of a [`LevelCascade`] that is the index of a projection
/// in [`LevelCascade::projections`], not a grid offset.
const PROJECTION: u32 = 1 << 31;

/// A block projection laid out for one grid width: the grid offset of each
/// of its blocks from the window's base, and its weights.
#[derive(Debug, Clone)]
struct LevelProjection {
    offsets: Vec<u32>,
    weights: Vec<f32>,
}

/// A tree node of a [`LevelCascade`]: a split sends a window to `left`
/// when the value at `offset` (the grid value at the window's base plus
/// `offset`, or a [`PROJECTION`]-marked projection) is below `threshold`, else
/// to `right` (indices into [`LevelCascade::nodes`]); a leaf (`left ==
/// LEAF`) outputs `threshold`.
#[derive(Debug, Clone, Copy)]
struct FlatNode {
    offset: u32,
    threshold: f32,
    left: u32,
    right: u32,
}

/// A tree of a [`LevelCascade`].
#[derive(Debug, Clone, Copy)]
enum FlatTree {
    /// A complete depth-2 tree as training makes them (root split, its
    /// left and right splits, then their four leaves in order): its three
    /// features are read at once, without waiting for the root's decision.
    Full2 {
        offsets: [u32; 3],
        thresholds: [f32; 3],
        leaves: [f32; 4],
    },
    /// The same, with a projection among its features (read by
    /// [`LevelCascade::read`]).
    Full2Projected {
        offsets: [u32; 3],
        thresholds: [f32; 3],
        leaves: [f32; 4],
    },
    /// Any other tree: walked from this root in [`LevelCascade::nodes`].
    Nodes(u32),
}

/// A cascade laid out for one grid width (see the module documentation).
#[derive(Debug, Clone)]
pub(crate) struct LevelCascade {
    nodes: Vec<FlatNode>,
    /// Every tree, stage after stage.
    trees: Vec<FlatTree>,
    /// The cascade's projections for this grid width.
    projections: Vec<LevelProjection>,
    /// Per stage: its trees `trees[start..end]` and its threshold.
    stages: Vec<(usize, usize, f32)>,
    /// Grid values per block.
    block_len: usize,
    /// Blocks per grid row.
    blocks_x: usize,
}

/// The output of a complete depth-2 tree whose three split values are `v`:
/// the comparisons of `Tree::eval` (NaN goes right).
#[inline(always)]
fn full2_leaf(v: [f32; 3], thresholds: [f32; 3], leaves: [f32; 4]) -> f32 {
    let i = match (
        v[0] < thresholds[0],
        v[1] < thresholds[1],
        v[2] < thresholds[2],
    ) {
        (true, true, _) => 0,
        (true, false, _) => 1,
        (false, _, true) => 2,
        (false, _, false) => 3,
    };
    leaves[i]
}

/// `Some(Some(tree))` when `nodes` are a complete depth-2 tree in the
/// order training writes them, `Some(None)` when one of its features has no
/// offset, `None` for any other shape.
fn full2(nodes: &[Node], offset: impl Fn(u32) -> Option<u32>) -> Option<Option<FlatTree>> {
    let split = |i: usize, l: u32| match nodes.get(i)? {
        &Node::Split {
            feature,
            threshold,
            left,
            right,
        } if left == l && right == l + 1 => Some((feature, threshold)),
        _ => None,
    };
    let leaf = |i: usize| match nodes.get(i)? {
        &Node::Leaf { value } => Some(value),
        _ => None,
    };
    if nodes.len() != 7 {
        return None;
    }
    let (a, b, c) = (split(0, 1)?, split(1, 3)?, split(2, 5)?);
    let leaves = [leaf(3)?, leaf(4)?, leaf(5)?, leaf(6)?];
    let offsets = [offset(a.0), offset(b.0), offset(c.0)];
    Some(match offsets {
        [Some(x), Some(y), Some(z)] if (x | y | z) & PROJECTION == 0 => Some(FlatTree::Full2 {
            offsets: [x, y, z],
            thresholds: [a.1, b.1, c.1],
            leaves,
        }),
        [Some(x), Some(y), Some(z)] => Some(FlatTree::Full2Projected {
            offsets: [x, y, z],
            thresholds: [a.1, b.1, c.1],
            leaves,
        }),
        _ => None,
    })
}

impl LevelCascade {
    /// `cascade` over the windows whose descriptor offsets are `table`;
    /// `None` when the window does not fit the grid (an empty table) or a
    /// feature is past its descriptor.
    pub(crate) fn new(cascade: &Cascade, table: &OffsetTable) -> Option<Self> {
        if table.is_empty() {
            return None;
        }
        let (block_len, blocks_x) = table.block_layout();
        let n = cascade.n_features;
        // A projection's blocks must lie within the descriptor, or its reads
        // would run into the next window's values (or past the grid).
        if !cascade.projections_valid()
            || cascade
                .projections
                .iter()
                .any(|p| p.block_len() != block_len)
        {
            return None;
        }
        let mut projections = Vec::with_capacity(cascade.projections.len());
        for p in &cascade.projections {
            let offsets = p
                .starts
                .iter()
                .map(|&s| table.offset(s).filter(|o| o & PROJECTION == 0))
                .collect::<Option<Vec<u32>>>()?;
            projections.push(LevelProjection {
                offsets,
                weights: p.weights.clone(),
            });
        }
        let offset = |f: u32| {
            if f < n {
                table.offset(f).filter(|o| o & PROJECTION == 0)
            } else {
                let p = f - n;
                ((p as usize) < projections.len()).then_some(p | PROJECTION)
            }
        };
        let mut nodes = Vec::new();
        let mut trees = Vec::new();
        let mut stages = Vec::with_capacity(cascade.stages.len());
        for st in &cascade.stages {
            let start = trees.len();
            for tree in &st.learners {
                if let Some(t) = full2(tree.nodes(), offset) {
                    trees.push(t?);
                    continue;
                }
                let root = nodes.len() as u32;
                trees.push(FlatTree::Nodes(root));
                for n in tree.nodes() {
                    nodes.push(match *n {
                        Node::Leaf { value } => FlatNode {
                            offset: 0,
                            threshold: value,
                            left: LEAF,
                            right: LEAF,
                        },
                        Node::Split {
                            feature,
                            threshold,
                            left,
                            right,
                        } => FlatNode {
                            offset: offset(feature)?,
                            threshold,
                            left: root + left,
                            right: root + right,
                        },
                    });
                }
            }
            stages.push((start, trees.len(), st.threshold));
        }
        Some(Self {
            nodes,
            trees,
            projections,
            stages,
            block_len,
            blocks_x,
        })
    }

    /// The value at `offset` (a grid offset or a marked projection index) of
    /// the window at `base`.
    #[inline(always)]
    fn read(&self, blocks: &[f32], base: usize, offset: u32) -> f32 {
        if offset & PROJECTION == 0 {
            return blocks[base + offset as usize];
        }
        let p = &self.projections[(offset & !PROJECTION) as usize];
        let l = self.block_len;
        let mut s = 0.0f32;
        for (b, &o) in p.offsets.iter().enumerate() {
            let at = base + o as usize;
            s += block_dot_slice(&p.weights[b * l..(b + 1) * l], &blocks[at..at + l]);
        }
        s
    }

    /// [`Cascade::evaluate`] of the window whose top-left block is `(bx, by)`
    /// of `blocks` (the block array of the grid the cascade was laid out for).
    #[inline]
    pub(crate) fn evaluate(&self, blocks: &[f32], bx: usize, by: usize) -> Evaluation {
        // Without projections the loop is compiled without their reads: the
        // check of each offset's mark cost the plain cascade 16 % more
        // instructions in this loop.
        if self.projections.is_empty() {
            self.evaluate_with::<false>(blocks, bx, by)
        } else {
            self.evaluate_with::<true>(blocks, bx, by)
        }
    }

    /// [`Self::evaluate`]; `PROJECTED` false for a cascade without projections.
    #[inline(always)]
    fn evaluate_with<const PROJECTED: bool>(
        &self,
        blocks: &[f32],
        bx: usize,
        by: usize,
    ) -> Evaluation {
        let base = (by * self.blocks_x + bx) * self.block_len;
        let mut margin = 0.0;
        for (k, &(start, end, threshold)) in self.stages.iter().enumerate() {
            let mut s = 0.0f32;
            for t in &self.trees[start..end] {
                s += match *t {
                    FlatTree::Full2 {
                        offsets,
                        thresholds,
                        leaves,
                    } => full2_leaf(
                        offsets.map(|o| blocks[base + o as usize]),
                        thresholds,
                        leaves,
                    ),
                    FlatTree::Full2Projected {
                        offsets,
                        thresholds,
                        leaves,
                    } if PROJECTED => full2_leaf(
                        offsets.map(|o| self.read(blocks, base, o)),
                        thresholds,
                        leaves,
                    ),
                    // Not made without projections (see `full2`).
                    FlatTree::Full2Projected { .. } => 0.0,
                    FlatTree::Nodes(root) => self.tree::<PROJECTED>(root, blocks, base),
                };
            }
            margin = s - threshold;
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

    /// One tree's output for the window at `base`.
    #[inline(always)]
    fn tree<const PROJECTED: bool>(&self, root: u32, blocks: &[f32], base: usize) -> f32 {
        let mut n = self.nodes[root as usize];
        while n.left != LEAF {
            let v = if PROJECTED {
                self.read(blocks, base, n.offset)
            } else {
                blocks[base + n.offset as usize]
            };
            let i = if v < n.threshold { n.left } else { n.right };
            n = self.nodes[i as usize];
        }
        n.threshold
    }
}

/// Relative tolerance when deciding whether a pyramid level is in the detector's scale range.
const SCALE_TOLERANCE: f32 = 1e-3;

/// A trained boosted-cascade detector. Serialised into the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CascadeDetector {
    /// HOG parameters the pyramid must be built with.
    pub hog: HogParams,
    /// The detection window.
    pub window: WindowShape,
    /// The scales searched.
    pub pyramid: PyramidConfig,
    /// Non-maximum suppression of the windows kept.
    pub nms: NmsConfig,
    /// The classifier.
    pub cascade: Cascade,
    /// Operating point: windows scoring at least this are detections (see
    /// [`Cascade::score_of`]; `cascade.accept_score()` keeps exactly the
    /// windows that pass every stage).
    pub score_threshold: f32,
    /// Place each detection between window positions by fitting a parabola to
    /// its score and its neighbours' (windows step by a whole cell, which is
    /// a large fraction of a thin post's width).
    #[serde(default = "default_true")]
    pub subcell_refine: bool,
    /// Box regression from the window descriptor
    /// (`railwatch_detect::regress`); when present it replaces the sub-cell
    /// refinement.
    #[serde(default)]
    pub regressor: Option<BoxRegressor>,
    /// The second stage (`railwatch_detect::rescore`): when present, windows
    /// scoring at least its candidate threshold are rescored by it and its
    /// threshold decides; `score_threshold` is then only the cascade's own
    /// operating point, kept for the record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rescorer: Option<Rescorer>,
}

fn default_true() -> bool {
    true
}

/// Offset in `[-0.5, 0.5]` of the maximum of the parabola through
/// `(-1, l), (0, c), (1, r)`; 0 when `c` is not above the chord.
fn parabola_peak(l: Option<f32>, c: f32, r: Option<f32>) -> f32 {
    match (l, r) {
        (Some(l), Some(r)) => {
            let d = l - 2.0 * c + r;
            if d < 0.0 {
                (0.5 * (l - r) / d).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        }
        _ => 0.0,
    }
}

impl CascadeDetector {
    /// Checks that the parts fit together: valid HOG and window, a cascade over
    /// the window's descriptor length that reads no feature beyond it, a finite
    /// threshold.
    ///
    /// # Errors
    /// [`CascadeError::Config`] or [`CascadeError::FeatureOutOfRange`] naming the problem.
    pub fn validate(&self) -> Result<(), CascadeError> {
        if let Some(why) = self.hog.problem() {
            return Err(CascadeError::Config(format!(
                "invalid HOG parameters: {why}"
            )));
        }
        if !self.window.is_valid(&self.hog) {
            return Err(CascadeError::Config(format!(
                "window {:?} does not fit HOG parameters {:?}",
                self.window, self.hog
            )));
        }
        if !self.pyramid.is_valid() {
            return Err(CascadeError::Config(format!(
                "invalid pyramid {:?}",
                self.pyramid
            )));
        }
        let len = self.window.descriptor_len(&self.hog);
        if self.cascade.n_features as usize != len {
            return Err(CascadeError::DescriptorLength {
                expected: len,
                got: self.cascade.n_features as usize,
            });
        }
        let bound = self.cascade.feature_bound();
        if bound > self.cascade.feature_count() {
            return Err(CascadeError::FeatureOutOfRange {
                feature: bound - 1,
                n_features: self.cascade.feature_count(),
            });
        }
        if !self.cascade.projections_valid() {
            return Err(CascadeError::Config(format!(
                "a block projection does not lie on whole blocks of the window descriptor of {len} values, or has non-finite weights"
            )));
        }
        if !self.score_threshold.is_finite() {
            return Err(CascadeError::Config(format!(
                "score threshold {} is not finite",
                self.score_threshold
            )));
        }
        if self.rescorer.as_ref().is_some_and(|r| !r.is_valid()) {
            return Err(CascadeError::Config(
                "the second stage (rescorer) does not fit this version's candidate features".into(),
            ));
        }
        if let Some(r) = &self.regressor {
            let want = self.window.descriptor_len(&self.hog);
            if !r.is_valid_for(want) {
                return Err(CascadeError::Config(format!(
                    "box regressor for descriptors of {} values, the window descriptor has {want}",
                    r.dim
                )));
            }
        }
        Ok(())
    }

    /// Reads a detector from JSON and validates it.
    ///
    /// # Errors
    /// [`CascadeError::Config`] for malformed JSON, or what [`Self::validate`] finds.
    pub fn from_json(text: &str) -> Result<Self, CascadeError> {
        let d: CascadeDetector = serde_json::from_str(text)
            .map_err(|e| CascadeError::Config(format!("cascade model JSON: {e}")))?;
        d.validate()?;
        Ok(d)
    }

    /// True when pyramid level `l` lies in this detector's scale range (for
    /// the frame `l` was built from: see `PyramidConfig::min_scale_for`).
    fn uses_level(&self, l: &PyramidLevel) -> bool {
        let frame_h = (l.height as f32 / l.scale_y.max(1e-6)).round() as u32;
        l.scale >= self.pyramid.min_scale_for(frame_h) * (1.0 - SCALE_TOLERANCE)
            && l.scale <= self.pyramid.max_scale * (1.0 + SCALE_TOLERANCE)
    }

    /// Every window of `level` scoring at least `min_score`, before NMS, in image
    /// coordinates. Rows of windows are scored in parallel.
    pub fn level_windows(&self, level: &PyramidLevel, min_score: f32) -> Vec<Detection> {
        let grid = &level.grid;
        if grid.params() != &self.hog {
            return Vec::new();
        }
        let table = OffsetTable::new(&self.window, grid);
        if table.len() != self.cascade.n_features as usize {
            return Vec::new();
        }
        let Some(flat) = LevelCascade::new(&self.cascade, &table) else {
            return Vec::new();
        };
        let (nx, ny) = self.window.positions(grid);
        let n_stages = self.cascade.len();
        // `Cascade::score_at_least` on the flat layout.
        let score_at_least = |cx: usize, cy: usize| {
            let e = flat.evaluate(grid.blocks(), cx, cy);
            let last = e.stages_passed.min(n_stages.saturating_sub(1));
            if last as f32 + 1.0 <= min_score {
                return None;
            }
            let s = self.cascade.score_of(e);
            (s >= min_score).then_some(s)
        };
        let score = |x: usize, y: usize| self.cascade.score_of(flat.evaluate(grid.blocks(), x, y));
        let window = |cx: usize, cy: usize| {
            let s = score_at_least(cx, cy)?;
            if let Some(r) = &self.regressor {
                let runs = self.window.block_runs(grid, cx, cy);
                let b = self.window.object_box(level, cx as f32, cy as f32);
                return Some(Detection::new(
                    r.apply_runs(runs, &b),
                    s,
                    DetectorKind::Cascade,
                ));
            }
            let row = cy + level.band.row_offset;
            let (mut fx, mut fy) = (cx as f32, row as f32);
            if self.subcell_refine {
                let left = cx.checked_sub(1).map(|x| score(x, cy));
                let right = (cx + 1 < nx).then(|| score(cx + 1, cy));
                let up = cy.checked_sub(1).map(|y| score(cx, y));
                let down = (cy + 1 < ny).then(|| score(cx, cy + 1));
                fx += parabola_peak(left, s, right);
                fy += parabola_peak(up, s, down);
            }
            Some(Detection::new(
                self.window.object_box_at_level_row(level, fx, fy),
                s,
                DetectorKind::Cascade,
            ))
        };
        (0..ny)
            .into_par_iter()
            .filter(|&cy| level.band.reports(cy))
            .flat_map_iter(|cy| (0..nx).filter_map(move |cx| window(cx, cy)))
            .collect()
    }

    /// All windows of the pyramid's levels in range scoring at least
    /// `min_score`, before NMS.
    pub fn raw_windows(&self, pyr: &FeaturePyramid, min_score: f32) -> Vec<Detection> {
        if pyr.hog != self.hog || self.validate().is_err() {
            return Vec::new();
        }
        pyr.levels
            .iter()
            .filter(|l| self.uses_level(l))
            .flat_map(|l| self.level_windows(l, min_score))
            .collect()
    }

    /// The cascade score a window needs to go on: the second stage's
    /// candidate threshold when there is one, else the operating threshold.
    pub fn candidate_threshold(&self) -> f32 {
        self.rescorer
            .as_ref()
            .map_or(self.score_threshold, |r| r.candidate_threshold)
    }

    /// Cascade detections at `min_score` instead of the stored threshold
    /// (after NMS, without the second stage).
    pub fn detect_at(&self, pyr: &FeaturePyramid, min_score: f32) -> Vec<Detection> {
        nms(self.raw_windows(pyr, min_score), &self.nms)
    }
}

impl Detector for CascadeDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Cascade
    }

    fn hog(&self) -> &HogParams {
        &self.hog
    }

    fn pyramid_config(&self) -> &PyramidConfig {
        &self.pyramid
    }

    /// Windows scoring at least [`CascadeDetector::score_threshold`], after
    /// NMS, or with a second stage its candidates rescored and kept at its
    /// threshold. A pyramid with other HOG parameters, or an invalid
    /// detector, gives none.
    fn detect_pyramid(&self, img: &RgbImage, pyr: &FeaturePyramid) -> Vec<Detection> {
        self.finish(img, self.raw_windows(pyr, self.candidate_threshold()))
    }

    fn level_detections(&self, level: &PyramidLevel) -> Vec<Detection> {
        if !self.uses_level(level) || self.validate().is_err() {
            return Vec::new();
        }
        self.level_windows(level, self.candidate_threshold())
    }

    fn finish(&self, img: &RgbImage, cands: Vec<Detection>) -> Vec<Detection> {
        railwatch_detect::rescore::finish(self.rescorer.as_ref(), img, cands, &self.nms)
    }

    fn nms_config(&self) -> &NmsConfig {
        &self.nms
    }

    fn window_cells_h(&self) -> usize {
        self.window.cells_h
    }

    fn threshold(&self) -> f32 {
        self.rescorer
            .as_ref()
            .map_or(self.score_threshold, |r| r.threshold)
    }

    fn with_threshold(&self, threshold: f32) -> Box<dyn Detector> {
        let mut d = self.clone();
        match &mut d.rescorer {
            Some(r) => r.threshold = threshold,
            None => d.score_threshold = threshold,
        }
        Box::new(d)
    }
}

#[cfg(test)]
mod tests {
    use super::{parabola_peak, LevelCascade};
    use crate::boost::{Node, Tree};
    use crate::cascade::Cascade;
    use crate::grid::OffsetTable;
    use crate::projection::BlockProjection;
    use crate::stage::CascadeStage;
    use image::{Rgb, RgbImage};
    use railwatch_detect::hog::{HogGrid, HogParams};
    use railwatch_detect::window::WindowShape;

    /// A depth-2 tree over features `a`, `b`, `c` at thresholds `t`.
    fn tree(f: [u32; 3], t: [f32; 3], leaves: [f32; 4]) -> Tree {
        let split = |i: usize, l: u32| Node::Split {
            feature: f[i],
            threshold: t[i],
            left: l,
            right: l + 1,
        };
        let mut nodes = vec![split(0, 1), split(1, 3), split(2, 5)];
        nodes.extend(leaves.map(|value| Node::Leaf { value }));
        Tree::from_nodes(nodes).unwrap()
    }

    #[test]
    fn the_flat_layout_scores_every_window_as_the_cascade_does() {
        let img = RgbImage::from_fn(150, 110, |x, y| {
            Rgb([
                ((x * 7) ^ (y * 3)) as u8,
                ((x * x + 5 * y) % 239) as u8,
                (x * y % 256) as u8,
            ])
        });
        let p = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let g = HogGrid::compute(&img, &p);
        let w = WindowShape::default();
        let n = w.descriptor_len(&p) as u32;
        // Two block projections after the descriptor's features: one block,
        // and two blocks apart.
        let l = p.block_len();
        let projections = vec![
            BlockProjection {
                starts: vec![l as u32],
                weights: (0..l).map(|j| (j as f32 * 0.37).sin()).collect(),
            },
            BlockProjection {
                starts: vec![0, 3 * l as u32],
                weights: (0..2 * l).map(|j| (j as f32 * 0.11).cos() * 0.5).collect(),
            },
        ];
        let n_all = n + projections.len() as u32;
        // Pseudo-random features and thresholds; stages whose thresholds
        // let some windows through several of them.
        let mut k = 1u32;
        let mut next = move || {
            k = k.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            k >> 8
        };
        let stages: Vec<CascadeStage> = (0..5)
            .map(|s| CascadeStage {
                learners: (0..3 + s)
                    .map(|_| {
                        // Now and then a projection.
                        let f = [0; 3].map(|_| {
                            if next() % 5 == 0 {
                                n + next() % (n_all - n)
                            } else {
                                next() % n
                            }
                        });
                        let t = [0.02, 0.05, 0.1].map(|x| x * (1 + next() % 4) as f32);
                        let v = [-0.7, 0.4, -0.2, 0.9].map(|x| x * (1 + next() % 3) as f32 / 2.0);
                        tree(f, t, v)
                    })
                    .collect(),
                threshold: -0.3,
                hit_rate: 1.0,
                false_alarm_rate: 1.0,
                holdout_hit_rate: None,
            })
            .collect();
        let mut stages = stages;
        // Trees of other shapes take the node walk: a stump and a constant.
        let stump = Tree::from_nodes(vec![
            Node::Split {
                feature: 17,
                threshold: 0.08,
                left: 1,
                right: 2,
            },
            Node::Leaf { value: -0.4 },
            Node::Leaf { value: 0.6 },
        ])
        .unwrap();
        let constant = Tree::from_nodes(vec![Node::Leaf { value: 0.05 }]).unwrap();
        stages[0].learners.push(stump.clone());
        stages[1].learners.insert(0, constant);
        stages[2].learners.insert(1, stump);
        stages[3].learners.push(
            Tree::from_nodes(vec![
                Node::Split {
                    feature: n + 1,
                    threshold: 0.05,
                    left: 1,
                    right: 2,
                },
                Node::Leaf { value: -0.3 },
                Node::Leaf { value: 0.5 },
            ])
            .unwrap(),
        );
        let cascade = Cascade {
            n_features: n,
            stages,
            projections,
        };
        assert!(
            cascade.feature_bound() > n,
            "the test must read projections"
        );
        let table = OffsetTable::new(&w, &g);
        let flat = LevelCascade::new(&cascade, &table).unwrap();
        let (nx, ny) = w.positions(&g);
        let mut depth = vec![0usize; cascade.len() + 1];
        for cy in 0..ny {
            for cx in 0..nx {
                let want = cascade.evaluate(&table.window(&g, cx, cy));
                let got = flat.evaluate(g.blocks(), cx, cy);
                assert_eq!(got.stages_passed, want.stages_passed, "({cx}, {cy})");
                assert_eq!(got.margin.to_bits(), want.margin.to_bits(), "({cx}, {cy})");
                depth[got.stages_passed] += 1;
            }
        }
        // The test must see windows stop at several depths.
        assert!(depth.iter().filter(|&&c| c > 0).count() >= 3, "{depth:?}");
        let tiny = HogGrid::compute(&RgbImage::new(12, 12), &p);
        assert!(LevelCascade::new(&cascade, &OffsetTable::new(&w, &tiny)).is_none());
        // A projection reading past the descriptor (a corrupt or foreign model
        // file) is refused, not read out of bounds.
        let mut bad = cascade.clone();
        bad.projections[0].starts = vec![n - 1];
        assert!(!bad.projections_valid());
        assert!(LevelCascade::new(&bad, &table).is_none());
        // So is one whose blocks are not the grid's.
        let mut other = cascade.clone();
        other.projections[0].weights.truncate(l - 1);
        other.projections[0].starts = vec![0];
        assert!(other.projections_valid());
        assert!(LevelCascade::new(&other, &table).is_none());
    }

    #[test]
    fn parabola_peak_lies_towards_the_stronger_neighbour() {
        assert_eq!(parabola_peak(Some(1.0), 2.0, Some(1.0)), 0.0);
        let o = parabola_peak(Some(1.5), 2.0, Some(0.5));
        assert!(o < 0.0 && o > -0.5);
        assert_eq!(parabola_peak(None, 2.0, Some(1.0)), 0.0);
        assert_eq!(parabola_peak(Some(3.0), 2.0, Some(3.0)), 0.0);
    }
}
