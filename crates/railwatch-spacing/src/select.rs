//! Step 3b: choose, per floor, the detections whose spacing is most plausible.
//!
//! The detections of one floor are ordered along its line ([`crate::gaps`]).
//! A chain `i_1 < ... < i_k` scores
//!
//! ```text
//! Σ_j w · score(i_j)  +  Σ_j pair(gap(i_j, i_{j+1}) / module)
//! ```
//!
//! where `pair(g)` is the model's ubiquity of the normalised gap `g`, except
//! that gaps below the smallest plausible gap are **forbidden** (two posts that
//! close are never both kept), and gaps of `break_min_gap` modules or more (a
//! long open span between two guarded runs) cost at most `break_penalty`. The
//! empty chain scores 0. The best chain is found exactly by dynamic
//! programming in `O(n²)` ([`select_fixed_module`]).
//!
//! # The module of a floor
//! Normalising by the median gap of the detections themselves is circular
//! (false positives shrink it), so [`select`] searches the module instead:
//! every gap between a detection and its next `neighbours` along the line that
//! lies in `module_min_h..module_max_h` post heights is a candidate one-module
//! gap (the post is 1.07 m tall, the module 2.0–2.4 m, i.e. up to 2.25 post
//! heights face-on and less when foreshortened; the default upper end, 3, leaves
//! room for boxes cut short by occlusion). Candidates are thinned to a
//! log-spaced set and the DP runs for each; the module with the best objective
//! wins. With a true module `m`, a chain of `n` real posts scores `n·u(1)`,
//! whereas `2m` can keep only every other post and `m/2` sees the real gaps as
//! doubles, so the search lands on `m` unless false positives dominate.
//!
//! Grouping detections by floor is [`group_by_floor`].

use railwatch_core::{Detection, FloorLine, VanishingPoint};
use serde::{Deserialize, Serialize};

use crate::gaps::{median, ordered_positions, LineFrame};
use crate::model::{DetectorTuning, SpacingModel};

/// Parameters of the selection. Stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SelectConfig {
    /// Normalised gap (modules) from which a gap counts as a break between runs.
    pub break_min_gap: f64,
    /// Largest cost of a break (log-density units).
    pub break_penalty: f64,
    /// Candidate module range, in post heights.
    pub module_min_h: f64,
    pub module_max_h: f64,
    /// Module assumed, in post heights, when no candidate gap is in range.
    pub module_fallback_h: f64,
    /// Each detection pairs with this many following ones for module candidates.
    pub neighbours: usize,
    /// Relative spacing of the thinned module candidates.
    pub module_step: f64,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            break_min_gap: 3.5,
            break_penalty: 4.0,
            module_min_h: 0.35,
            module_max_h: 3.0,
            module_fallback_h: 1.8,
            neighbours: 3,
            module_step: 0.02,
        }
    }
}

/// The outcome of [`select`] on one floor.
///
/// `kept` is the dynamic programme's chain, plus the detections the
/// detector's [`crate::model::DetectorTuning`] protects (a score of at least
/// `keep_score`, or every detection of a floor with fewer than `min_dets`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Indices into the input detections, in order along the line.
    pub kept: Vec<usize>,
    /// The floor's module (one post gap) in image pixels at the line's midpoint.
    pub module_px: f32,
    /// The objective of the kept chain.
    pub objective: f64,
    /// Normalised gaps between consecutive kept detections.
    pub gaps: Vec<f32>,
}

/// Pair term of the objective for a normalised gap; `None` when forbidden.
fn pair(model: &SpacingModel, threshold: f64, g_min: f64, g: f64) -> Option<f64> {
    if g < g_min {
        return None;
    }
    let u = model.table.ubiquity(g, threshold);
    Some(if g >= model.select.break_min_gap {
        u.max(-model.select.break_penalty)
    } else {
        u
    })
}

/// The best chain for fixed normalised positions (`pos` ascending) and scores.
///
/// Returns the kept indices (into `pos`) and the objective (0 for the empty chain).
/// This is the exact DP; [`select`] calls it once per module candidate.
pub fn select_fixed_module(model: &SpacingModel, pos: &[f64], scores: &[f32]) -> (Vec<usize>, f64) {
    dp(
        model,
        model.threshold,
        model.score_weight,
        model.smallest_plausible_gap(),
        pos,
        scores,
    )
}

/// [`select_fixed_module`] with the threshold, weight and smallest gap given.
fn dp(
    model: &SpacingModel,
    threshold: f64,
    w: f64,
    g_min: f64,
    pos: &[f64],
    scores: &[f32],
) -> (Vec<usize>, f64) {
    let n = pos.len().min(scores.len());
    let mut best = vec![0.0f64; n];
    let mut prev = vec![usize::MAX; n];
    for j in 0..n {
        let mut b = 0.0; // j is the first kept
        let mut p = usize::MAX;
        for i in 0..j {
            if let Some(t) = pair(model, threshold, g_min, pos[j] - pos[i]) {
                let v = best[i] + t;
                if v > b {
                    b = v;
                    p = i;
                }
            }
        }
        best[j] = b + w * f64::from(scores[j]);
        prev[j] = p;
    }
    let mut end = usize::MAX;
    let mut top = 0.0;
    for (j, &b) in best.iter().enumerate() {
        if b > top {
            top = b;
            end = j;
        }
    }
    let mut kept = Vec::new();
    while end != usize::MAX {
        kept.push(end);
        end = prev[end];
    }
    kept.reverse();
    (kept, top)
}

/// Whether a detection scoring `score` on a floor of `n` detections is kept
/// whatever the dynamic programme says.
pub(crate) fn protected(t: &DetectorTuning, n: usize, score: f32) -> bool {
    n < t.min_dets || t.keep_score.is_some_and(|s| score >= s)
}

/// Candidate module lengths (in frame units) from the gaps between near neighbours.
fn module_candidates(cfg: &SelectConfig, u: &[f64], h_u: f64) -> Vec<f64> {
    let lo = cfg.module_min_h * h_u;
    let hi = cfg.module_max_h * h_u;
    let mut c: Vec<f64> = Vec::new();
    for i in 0..u.len() {
        for j in i + 1..u.len().min(i + 1 + cfg.neighbours.max(1)) {
            let d = u[j] - u[i];
            if d >= lo && d <= hi {
                c.push(d);
            }
        }
    }
    c.sort_by(f64::total_cmp);
    let step = 1.0 + cfg.module_step.max(1e-3);
    let mut thin: Vec<f64> = Vec::new();
    for d in c {
        if thin.last().is_none_or(|&l| d > l * step) {
            thin.push(d);
        }
    }
    thin
}

/// Picks the detections of one floor whose spacing is most plausible.
///
/// The parameters are those of the first detection's detector
/// ([`SpacingModel::tuning_for`]).
///
/// `dets` are the detections assigned to `line` (see [`group_by_floor`]); `vp`
/// the floor's horizontal vanishing point, used when the model normalises
/// with [`crate::Normalisation::Rectified`]. The module is searched as the
/// module docs describe. Detections whose foot lies beyond the vanishing point
/// are never kept.
///
/// ```
/// # use railwatch_spacing::*;
/// # use railwatch_core::{BBox, Detection, DetectorKind, FloorLine, Point};
/// # let model = railwatch_spacing::doc_model();
/// let line = FloorLine::new(Point::new(0.0, 100.0), Point::new(800.0, 100.0), 1.0);
/// let mut dets: Vec<Detection> = (0..10)
///     .map(|i| Detection::new(BBox::new(50.0 + 45.0 * i as f32, 80.0, 4.0, 20.0), 1.0, DetectorKind::Svm))
///     .collect();
/// dets.push(Detection::new(BBox::new(120.0, 80.0, 4.0, 20.0), 1.0, DetectorKind::Svm)); // a false positive
/// let sel = select(&model, &line, None, &dets);
/// assert_eq!(sel.kept, (0..10).collect::<Vec<_>>());
/// assert!((sel.module_px - 45.0).abs() < 2.0);
/// ```
pub fn select(
    model: &SpacingModel,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    dets: &[Detection],
) -> Selection {
    let frame = LineFrame::new(line, vp, model.normalisation);
    let boxes: Vec<_> = dets.iter().map(|d| d.bbox).collect();
    let ordered = ordered_positions(&frame, &boxes);
    let u: Vec<f64> = ordered.iter().map(|&(_, u)| u).collect();
    let scores: Vec<f32> = ordered.iter().map(|&(i, _)| dets[i].score).collect();
    let heights: Vec<f64> = ordered
        .iter()
        .map(|&(i, uu)| f64::from(dets[i].bbox.h) / frame.px_per_u(uu))
        .collect();
    let h_u = median(&heights).unwrap_or(1.0).max(1e-6);
    let mut cands = module_candidates(&model.select, &u, h_u);
    if cands.is_empty() {
        cands.push(model.select.module_fallback_h * h_u);
    }
    let tuning = model.tuning_for(
        dets.first()
            .map_or(railwatch_core::DetectorKind::Cascade, |d| d.detector),
    );
    let g_min = model
        .table
        .smallest_plausible(tuning.threshold)
        .unwrap_or(f64::INFINITY);
    let mut best: Option<(f64, f64, Vec<usize>)> = None;
    for &m in &cands {
        let k = model.module / m;
        let pos: Vec<f64> = u.iter().map(|x| x * k).collect();
        let (kept, obj) = dp(
            model,
            tuning.threshold,
            tuning.score_weight,
            g_min,
            &pos,
            &scores,
        );
        if best.as_ref().is_none_or(|b| obj > b.0) {
            best = Some((obj, m, kept));
        }
    }
    let (objective, m, mut kept_o) = best.unwrap_or((0.0, cands[0], Vec::new()));
    // Protected detections join the chain (`kept_o` indexes `ordered`, ascending).
    let protect = |o: usize| protected(&tuning, dets.len(), scores[o]);
    if (0..ordered.len()).any(protect) {
        let mut keep = vec![false; ordered.len()];
        for &o in &kept_o {
            keep[o] = true;
        }
        kept_o = (0..ordered.len())
            .filter(|&o| keep[o] || protect(o))
            .collect();
    }
    let k = model.module / m;
    let gaps = kept_o
        .windows(2)
        .map(|w| ((u[w[1]] - u[w[0]]) * k) as f32)
        .collect();
    Selection {
        kept: kept_o.iter().map(|&o| ordered[o].0).collect(),
        module_px: (m * frame.px_per_u(0.0)) as f32,
        objective,
        gaps,
    }
}

/// Assigns each detection to the floor line nearest its box's bottom centre.
///
/// A detection farther than `max_dist(det)` pixels from every line, or whose
/// foot lies outside every line's visible extent (with a margin of half the box
/// width), is assigned to none. Returns, per floor, the indices of its
/// detections in input order.
pub fn group_by_floor<F: Fn(&Detection) -> f32>(
    dets: &[Detection],
    floors: &[FloorLine],
    max_dist: F,
) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); floors.len()];
    for (i, d) in dets.iter().enumerate() {
        let p = d.bbox.bottom_center();
        let limit = max_dist(d);
        let mut best: Option<(usize, f32)> = None;
        for (f, l) in floors.iter().enumerate() {
            let len = l.length().max(1e-6);
            let t = l.param_of(p);
            let margin = 0.5 * d.bbox.w / len;
            if t < -margin || t > 1.0 + margin {
                continue;
            }
            let dist = l.distance_to(p);
            if dist <= limit && best.is_none_or(|(_, bd)| dist < bd) {
                best = Some((f, dist));
            }
        }
        if let Some((f, _)) = best {
            out[f].push(i);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::fitted;
    use proptest::prelude::*;
    use railwatch_core::{BBox, DetectorKind, Point};

    fn brute(model: &SpacingModel, pos: &[f64], scores: &[f32]) -> f64 {
        let n = pos.len();
        let g_min = model.smallest_plausible_gap();
        let mut top = 0.0f64;
        for mask in 1u32..(1 << n) {
            let idx: Vec<usize> = (0..n).filter(|i| mask & (1 << i) != 0).collect();
            let mut v: f64 = idx
                .iter()
                .map(|&i| model.score_weight * f64::from(scores[i]))
                .sum();
            let mut ok = true;
            for w in idx.windows(2) {
                match pair(model, model.threshold, g_min, pos[w[1]] - pos[w[0]]) {
                    Some(t) => v += t,
                    None => ok = false,
                }
            }
            if ok {
                top = top.max(v);
            }
        }
        top
    }

    fn det(x: f32, y: f32, score: f32) -> Detection {
        Detection::new(
            BBox::new(x - 2.0, y - 30.0, 4.0, 30.0),
            score,
            DetectorKind::Cascade,
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn dp_is_optimal_against_brute_force(
            raw in prop::collection::vec((0.0f64..8.0, -1.0f32..2.0), 1..=10),
            w in 0.0f64..2.0,
        ) {
            let mut model = fitted();
            model.score_weight = w;
            let mut raw = raw;
            raw.sort_by(|a, b| a.0.total_cmp(&b.0));
            let pos: Vec<f64> = raw.iter().map(|r| r.0).collect();
            let sc: Vec<f32> = raw.iter().map(|r| r.1).collect();
            let (kept, obj) = select_fixed_module(&model, &pos, &sc);
            let b = brute(&model, &pos, &sc);
            prop_assert!((obj - b).abs() < 1e-9, "dp {} brute {}", obj, b);
            // The returned chain really scores the objective.
            let mut v: f64 = kept.iter().map(|&i| w * f64::from(sc[i])).sum();
            for k in kept.windows(2) {
                v += pair(&model, model.threshold, model.smallest_plausible_gap(), pos[k[1]] - pos[k[0]]).unwrap();
            }
            prop_assert!((v - obj).abs() < 1e-9);
        }

        #[test]
        fn never_keeps_two_closer_than_the_smallest_plausible_gap(
            xs in prop::collection::vec((0.0f32..900.0, 0.0f32..3.0), 0..40),
            w in 0.0f64..3.0,
        ) {
            let mut model = fitted();
            model.score_weight = w;
            let line = FloorLine::new(Point::new(0.0, 200.0), Point::new(1000.0, 200.0), 1.0);
            let dets: Vec<Detection> = xs.iter().map(|&(x, s)| det(x, 200.0, s)).collect();
            let sel = select(&model, &line, None, &dets);
            let g_min = model.smallest_plausible_gap();
            for g in &sel.gaps {
                prop_assert!(f64::from(*g) >= g_min - 1e-6, "gap {} < {}", g, g_min);
            }
            prop_assert!(sel.kept.windows(2).all(|k| dets[k[0]].bbox.x < dets[k[1]].bbox.x + 1e-3));
        }
    }

    #[test]
    fn select_drops_false_positives_between_regular_posts() {
        let model = fitted();
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1200.0, 300.0), 1.0);
        let mut dets: Vec<Detection> = (0..14)
            .map(|i| det(40.0 + 60.0 * i as f32, 300.0, 1.0))
            .collect();
        // Two false positives at a third of a module and a missing post (index 7 removed).
        dets.remove(7);
        dets.push(det(40.0 + 60.0 * 2.0 + 20.0, 300.0, 1.0));
        dets.push(det(40.0 + 60.0 * 10.0 + 25.0, 300.0, 1.0));
        let sel = select(&model, &line, None, &dets);
        assert_eq!(sel.kept, (0..13).collect::<Vec<_>>(), "{sel:?}");
        assert!((sel.module_px - 60.0).abs() < 1.5, "{}", sel.module_px);
        assert!(
            sel.gaps.iter().any(|&g| (g - 2.0).abs() < 0.05),
            "the double gap is kept"
        );
    }

    #[test]
    fn grouping_picks_the_nearest_floor_within_reach() {
        let floors = [
            FloorLine::new(Point::new(0.0, 100.0), Point::new(500.0, 100.0), 1.0),
            FloorLine::new(Point::new(0.0, 200.0), Point::new(500.0, 210.0), 1.0),
        ];
        let dets = [
            det(50.0, 103.0, 1.0),
            det(50.0, 195.0, 1.0),
            det(50.0, 150.0, 1.0),
            det(700.0, 100.0, 1.0),
        ];
        let g = group_by_floor(&dets, &floors, |d| 0.5 * d.bbox.h);
        assert_eq!(g, vec![vec![0], vec![1]]);
    }

    #[test]
    fn protected_detections_are_kept_whatever_their_gaps() {
        let mut model = fitted();
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1200.0, 300.0), 1.0);
        let mut dets: Vec<Detection> = (0..10)
            .map(|i| det(40.0 + 60.0 * i as f32, 300.0, 0.5))
            .collect();
        dets.push(det(40.0 + 60.0 * 2.0 + 20.0, 300.0, 0.9)); // confident, off the module
        dets.push(det(40.0 + 60.0 * 6.0 + 25.0, 300.0, 0.1)); // weak, off the module
        let plain = select(&model, &line, None, &dets);
        assert!(
            !plain.kept.contains(&10) && !plain.kept.contains(&11),
            "{plain:?}"
        );
        let t = model.tuning_for(DetectorKind::Cascade);
        model.set_tuning(crate::model::DetectorTuning {
            keep_score: Some(0.8),
            ..t
        });
        let sel = select(&model, &line, None, &dets);
        assert!(sel.kept.contains(&10) && !sel.kept.contains(&11), "{sel:?}");
        assert_eq!(sel.gaps.len() + 1, sel.kept.len());
        // A floor with fewer detections than `min_dets` is left alone.
        model.set_tuning(crate::model::DetectorTuning { min_dets: 20, ..t });
        assert_eq!(select(&model, &line, None, &dets).kept.len(), dets.len());
        // Another detector's tuning does not apply.
        let svm: Vec<Detection> = dets
            .iter()
            .map(|d| Detection::new(d.bbox, d.score, DetectorKind::Svm))
            .collect();
        assert_eq!(select(&model, &line, None, &svm).kept, plain.kept);
    }
}
