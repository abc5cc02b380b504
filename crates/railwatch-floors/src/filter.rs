//! The floor filter: a detection is kept only when the bottom of its box is near
//! a detected floor line, with a tolerance that grows with the box height
//! (`k * box_h + c` below the line, `k_above * box_h + c` above it when the
//! tolerance is asymmetric), fitted on labelled posts so that few true posts are
//! lost, or when it stands in a row of three or more detections whose feet
//! lie on one line (a slab edge the line detector missed, see [`in_row`]).
//!
//! Distances are vertical (posts are vertical): `bottom.y - floor.y_at(bottom.x)`,
//! each floor taken as its infinite line. It does not find the floors.

use railwatch_core::{BBox, Detection, FloorLine, Stage};
use serde::{Deserialize, Serialize};

/// How far (pixels) a box bottom may be from a floor: `k * box_h + c`, or, when
/// `asymmetric`, `k * box_h + c` below the line and `k_above * box_h + c` above.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FloorTolerance {
    /// Share of the box height (below the line when `asymmetric`).
    pub k: f32,
    /// Constant part, pixels (floor-line localisation).
    pub c: f32,
    /// Share of the box height allowed above the line (box bottom higher in the
    /// image than the line); used only when `asymmetric`.
    pub k_above: f32,
    /// Whether `k_above` applies above the line (model files written before it
    /// existed load as symmetric).
    pub asymmetric: bool,
}

impl Default for FloorTolerance {
    /// About the paper's 10 px for a 60 px post.
    fn default() -> Self {
        Self {
            k: 0.13,
            c: 2.0,
            k_above: 0.13,
            asymmetric: false,
        }
    }
}

impl FloorTolerance {
    /// A symmetric tolerance `k * box_h + c`.
    pub fn symmetric(k: f32, c: f32) -> Self {
        Self {
            k,
            c,
            k_above: k,
            asymmetric: false,
        }
    }

    /// The larger of the two one-sided tolerances for a box of height `box_h`,
    /// pixels (for callers that only know unsigned distances).
    pub fn tol_px(&self, box_h: f32) -> f32 {
        let k = if self.asymmetric {
            self.k.max(self.k_above)
        } else {
            self.k
        };
        k * box_h.max(0.0) + self.c
    }

    /// Whether a box bottom `signed` pixels below a floor line (negative:
    /// above it) is within tolerance for a box of height `box_h`.
    pub fn admits(&self, signed: f32, box_h: f32) -> bool {
        let k = if self.asymmetric && signed < 0.0 {
            self.k_above
        } else {
            self.k
        };
        signed.abs() <= k * box_h.max(0.0) + self.c
    }

    /// Whether `bbox` stands on one of `floors` within this tolerance (with no
    /// floors at all, nothing can be judged: `true`).
    pub fn stands_on(&self, bbox: &BBox, floors: &[FloorLine]) -> bool {
        if floors.is_empty() {
            return true;
        }
        let b = bbox.bottom_center();
        floors
            .iter()
            .any(|f| f.y_at(b.x).is_some_and(|y| self.admits(b.y - y, bbox.h)))
    }

    /// Share of labelled posts (in `[0, 1]`) this tolerance would drop; posts in
    /// images without floors are not counted (the filter keeps everything there).
    pub fn loss(&self, samples: &[(Vec<FloorLine>, Vec<BBox>)]) -> f32 {
        let (mut lost, mut n) = (0usize, 0usize);
        for (floors, posts) in samples {
            for b in posts {
                if nearest_floor(b, floors).is_some() {
                    n += 1;
                    if !self.stands_on(b, floors) {
                        lost += 1;
                    }
                }
            }
        }
        if n == 0 {
            0.0
        } else {
            lost as f32 / n as f32
        }
    }
}

/// The floor nearest to the bottom centre of `bbox` and the vertical distance to it.
///
/// Returns the index into `floors` and the distance in pixels, or `None` when there
/// is no usable (non-vertical) floor.
pub fn nearest_floor(bbox: &BBox, floors: &[FloorLine]) -> Option<(usize, f32)> {
    let b = bbox.bottom_center();
    floors
        .iter()
        .enumerate()
        .filter_map(|(i, f)| f.y_at(b.x).map(|y| (i, (b.y - y).abs())))
        .filter(|(_, d)| d.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Splits detections into those standing on a floor (kept, `stage` set to
/// [`Stage::Floors`]) and those that do not (removed, stage unchanged).
///
/// A detection far from every floor line is still kept when it stands in a
/// row (see [`in_row`]): guardrail posts stand in rows along slab edges, so
/// three or more detections whose feet lie on one straight line mark a slab
/// edge the line detector missed. On 30 unseen 1080p scenes the floor lines
/// missed such edges often enough that, without this rule, the filter
/// dropped more true posts than false ones.
///
/// With no floor lines at all nothing can be judged, so everything is kept.
pub fn floor_filter(
    dets: Vec<Detection>,
    floors: &[FloorLine],
    tol: &FloorTolerance,
) -> (Vec<Detection>, Vec<Detection>) {
    let keep: Vec<bool> = if floors.is_empty() {
        vec![true; dets.len()]
    } else {
        let boxes: Vec<BBox> = dets.iter().map(|d| d.bbox).collect();
        (0..boxes.len())
            .map(|i| tol.stands_on(&boxes[i], floors) || in_row(i, &boxes))
            .collect()
    };
    let (mut kept, mut removed) = (Vec::new(), Vec::new());
    for (mut d, k) in dets.into_iter().zip(keep) {
        if k {
            d.stage = Stage::Floors;
            kept.push(d);
        } else {
            removed.push(d);
        }
    }
    (kept, removed)
}

/// Largest vertical distance of a foot from a row's line, as a share of the
/// taller box's height (plus one pixel).
pub const ROW_TOLERANCE: f32 = 0.15;
/// Smallest height ratio of two boxes in one row.
pub const ROW_HEIGHT_RATIO: f32 = 0.7;
/// Farthest reach of a row, in box heights either side of a box.
pub const ROW_REACH: f32 = 10.0;
/// Steepest row (|dy/dx|): a slab edge seen in perspective; steeper lines of
/// boxes are columns (stacked mullions, a post's pieces), not rows.
pub const ROW_MAX_SLOPE: f32 = 1.0;

/// Whether `boxes[i]` stands in a row: two other boxes of similar height
/// ([`ROW_HEIGHT_RATIO`]), within [`ROW_REACH`] box heights along x and at
/// least a box width away, whose bottom centres lie with `boxes[i]`'s on one
/// straight line at most [`ROW_MAX_SLOPE`] steep (within [`ROW_TOLERANCE`]).
/// The line is not tied to a vanishing point: where the floors of a facade
/// were missed, its vanishing point often was too.
///
/// ```
/// use railwatch_core::BBox;
/// use railwatch_floors::filter::in_row;
///
/// // Three posts on a slanted slab edge.
/// let row: Vec<BBox> = [(100.0, 200.0), (160.0, 212.0), (220.0, 224.0)]
///     .iter()
///     .map(|&(x, y)| BBox::new(x, y, 6.0, 40.0))
///     .collect();
/// assert!(in_row(0, &row));
/// // The same boxes stacked one above the other.
/// let column: Vec<BBox> = [100.0, 160.0, 220.0]
///     .iter()
///     .map(|&y| BBox::new(100.0, y, 6.0, 40.0))
///     .collect();
/// assert!(!in_row(0, &column));
/// ```
pub fn in_row(i: usize, boxes: &[BBox]) -> bool {
    let b = &boxes[i];
    if b.h.is_nan() || b.h <= 0.0 {
        return false;
    }
    let f = b.bottom_center();
    // Feet of the boxes that may share a row with `b`, relative to its foot.
    let near: Vec<(f32, f32, f32)> = boxes
        .iter()
        .enumerate()
        .filter(|&(j, e)| {
            j != i
                && e.h > 0.0
                && (ROW_HEIGHT_RATIO..=1.0 / ROW_HEIGHT_RATIO).contains(&(e.h / b.h))
        })
        .filter_map(|(_, e)| {
            let g = e.bottom_center();
            let (dx, dy) = (g.x - f.x, g.y - f.y);
            let reach = dx.abs() >= b.w.max(e.w) && dx.abs() <= ROW_REACH * b.h;
            (reach && dy.abs() <= ROW_MAX_SLOPE * dx.abs() + ROW_TOLERANCE * b.h)
                .then_some((dx, dy, e.h))
        })
        .collect();
    near.iter().enumerate().any(|(a, &(xa, ya, ha))| {
        let slope = ya / xa;
        slope.abs() <= ROW_MAX_SLOPE
            && near[a + 1..].iter().any(|&(xb, yb, hb)| {
                let off = yb - slope * xb;
                off.abs() <= ROW_TOLERANCE * b.h.max(ha).max(hb) + 1.0
            })
    })
}

/// Added to the fitted `k` so rounding does not drop the post at the quantile.
const TIE_MARGIN: f32 = 1e-5;

/// Target share of true posts kept by [`fit_tolerance`].
pub const FIT_KEEP_QUANTILE: f32 = 0.98;
/// The constant part [`fit_tolerance`] fixes before fitting `k`, pixels.
pub const FIT_CONSTANT_PX: f32 = 2.0;

/// Fits the tolerance on labelled posts and the floors detected in their images.
///
/// `c` is fixed at [`FIT_CONSTANT_PX`]; `k` is the [`FIT_KEEP_QUANTILE`] quantile of
/// `(d - c) / h` over all posts (distance `d` to the nearest detected floor, box
/// height `h`), so that about 2 % of the training posts fall outside. Images
/// without floors are skipped. With no usable post the default is returned.
pub fn fit_tolerance(samples: &[(Vec<FloorLine>, Vec<BBox>)]) -> FloorTolerance {
    fit_tolerance_with(samples, FIT_KEEP_QUANTILE, FIT_CONSTANT_PX)
}

/// [`fit_tolerance`] with an explicit keep quantile (in `(0, 1]`) and constant `c`.
pub fn fit_tolerance_with(
    samples: &[(Vec<FloorLine>, Vec<BBox>)],
    keep: f32,
    c: f32,
) -> FloorTolerance {
    let mut ratios: Vec<f32> = samples
        .iter()
        .flat_map(|(floors, posts)| {
            posts.iter().filter_map(move |b| {
                let (_, d) = nearest_floor(b, floors)?;
                (b.h > 0.0).then(|| ((d - c) / b.h).max(0.0))
            })
        })
        .collect();
    if ratios.is_empty() {
        return FloorTolerance::default();
    }
    ratios.sort_by(f32::total_cmp);
    let q = keep.clamp(0.0, 1.0);
    let idx = ((q * ratios.len() as f32).ceil() as usize).clamp(1, ratios.len()) - 1;
    // A hair above the quantile so that the quantile post itself is kept despite rounding.
    FloorTolerance::symmetric(ratios[idx] + TIE_MARGIN, c)
}

/// Candidate values of the upper share tried by [`fit_tolerance_asymmetric`].
const ASYM_CANDIDATES: usize = 256;

/// An asymmetric tolerance fitted on labelled posts: the pair (`k_above`, `k`)
/// with the smallest sum `k_above + k` (the narrowest window around each floor,
/// so the fewest stray boxes fall in it) that keeps at least `keep` of the posts,
/// a post being kept when some floor below its bottom is within `k_above h + c`
/// or some floor above it within `k h + c`. Images without floors are skipped;
/// with no usable post the default is returned.
///
/// Posts stand on the slab, often a little behind its front edge, so their box
/// bottoms tend to lie on or above the floor line; boxes on rails and windows
/// lie well above or below it.
pub fn fit_tolerance_asymmetric(
    samples: &[(Vec<FloorLine>, Vec<BBox>)],
    keep: f32,
    c: f32,
) -> FloorTolerance {
    // Per post: the (distance - c) / h to the nearest floor below its bottom and
    // to the nearest floor above it (infinite when there is none).
    let mut ra_rb: Vec<(f32, f32)> = Vec::new();
    for (floors, posts) in samples {
        for b in posts.iter().filter(|b| b.h > 0.0) {
            let bc = b.bottom_center();
            let (mut below, mut above) = (f32::INFINITY, f32::INFINITY);
            for f in floors {
                if let Some(y) = f.y_at(bc.x).filter(|y| y.is_finite()) {
                    let s = bc.y - y;
                    let r = ((s.abs() - c) / b.h).max(0.0);
                    if s < 0.0 {
                        below = below.min(r);
                    } else {
                        above = above.min(r);
                    }
                }
            }
            if below.is_finite() || above.is_finite() {
                ra_rb.push((below, above));
            }
        }
    }
    if ra_rb.is_empty() {
        return FloorTolerance::default();
    }
    let n = ra_rb.len();
    let q = keep.clamp(0.0, 1.0);
    // Posts that may be lost.
    let allowed = n - ((q * n as f32).ceil() as usize).clamp(1, n);
    let mut cands: Vec<f32> = ra_rb
        .iter()
        .map(|p| p.0)
        .filter(|v| v.is_finite())
        .collect();
    cands.sort_by(f32::total_cmp);
    let mut tried: Vec<f32> = vec![0.0];
    if !cands.is_empty() {
        let m = ASYM_CANDIDATES.min(cands.len());
        tried.extend((0..m).map(|i| cands[(i * (cands.len() - 1)) / (m - 1).max(1)]));
    }
    let mut best: Option<(f32, f32)> = None;
    let mut rest: Vec<f32> = Vec::with_capacity(n);
    for &ka in &tried {
        rest.clear();
        rest.extend(
            ra_rb
                .iter()
                .filter(|p| p.0 > ka || p.0.is_nan())
                .map(|p| p.1),
        );
        let kb = if rest.len() <= allowed {
            0.0
        } else {
            rest.sort_by(f32::total_cmp);
            rest[rest.len() - allowed - 1]
        };
        if !kb.is_finite() {
            continue;
        }
        if best.is_none_or(|(a, b)| ka + kb < a + b) {
            best = Some((ka, kb));
        }
    }
    let Some((ka, kb)) = best else {
        return FloorTolerance::default();
    };
    FloorTolerance {
        k: kb + TIE_MARGIN,
        c,
        k_above: ka + TIE_MARGIN,
        asymmetric: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::{DetectorKind, Point};

    fn floors() -> Vec<FloorLine> {
        vec![
            FloorLine::new(Point::new(0.0, 100.0), Point::new(640.0, 110.0), 1.0),
            FloorLine::new(Point::new(0.0, 300.0), Point::new(640.0, 300.0), 1.0),
        ]
    }

    #[test]
    fn nearest_floor_uses_the_vertical_distance_at_the_bottom_centre() {
        // Bottom centre (320, 290): floor 1 is at y = 300 there, floor 0 at 105.
        let b = BBox::new(310.0, 250.0, 20.0, 40.0);
        let (i, d) = nearest_floor(&b, &floors()).unwrap();
        assert_eq!(i, 1);
        assert!((d - 10.0).abs() < 1e-4);
        let b = BBox::new(310.0, 60.0, 20.0, 40.0);
        let (i, d) = nearest_floor(&b, &floors()).unwrap();
        assert_eq!(i, 0);
        assert!((d - 5.0).abs() < 1e-4);
        assert!(nearest_floor(&b, &[]).is_none());
    }

    /// A post of height `h` whose bottom centre is at `(x, y2)`.
    fn foot(x: f32, y2: f32, h: f32) -> Detection {
        Detection::new(
            BBox::new(x - 3.0, y2 - h, 6.0, h),
            1.0,
            DetectorKind::Cascade,
        )
    }

    #[test]
    fn a_row_of_posts_off_every_floor_line_is_kept() {
        let tol = FloorTolerance::symmetric(0.1, 2.0);
        // Three posts on a slab edge at y = 200 + 0.2 x that no floor line
        // follows (the floors are at y = 100-110 and 300), and a lone box.
        let row = |x: f32| foot(x, 200.0 + 0.2 * x, 40.0);
        let dets = vec![row(100.0), row(180.0), row(260.0), foot(500.0, 220.0, 40.0)];
        let (kept, removed) = floor_filter(dets, &floors(), &tol);
        assert_eq!(kept.len(), 3);
        assert_eq!(removed.len(), 1);
        assert_eq!(removed[0].bbox.bottom_center().x, 500.0);
    }

    #[test]
    fn rows_need_three_boxes_of_similar_height_on_one_line() {
        let boxes = |v: &[Detection]| v.iter().map(|d| d.bbox).collect::<Vec<_>>();
        // Two posts are not a row.
        assert!(!in_row(
            0,
            &boxes(&[foot(100.0, 200.0, 40.0), foot(160.0, 200.0, 40.0)])
        ));
        // The third foot 15 px off the line through the other two (tolerance 7 px).
        let off = [
            foot(100.0, 200.0, 40.0),
            foot(160.0, 200.0, 40.0),
            foot(220.0, 215.0, 40.0),
        ];
        assert!(!in_row(0, &boxes(&off)));
        // A box twice as tall does not belong to a row of posts.
        let tall = [
            foot(100.0, 200.0, 40.0),
            foot(160.0, 200.0, 40.0),
            foot(220.0, 200.0, 80.0),
        ];
        assert!(!in_row(0, &boxes(&tall)));
        // Too far apart: 10 box heights is the reach.
        let far = [
            foot(100.0, 200.0, 40.0),
            foot(600.0, 200.0, 40.0),
            foot(1100.0, 200.0, 40.0),
        ];
        assert!(!in_row(0, &boxes(&far)));
        // A row steeper than 45 degrees is a column.
        let steep = [
            foot(100.0, 200.0, 40.0),
            foot(140.0, 260.0, 40.0),
            foot(180.0, 320.0, 40.0),
        ];
        assert!(!in_row(0, &boxes(&steep)));
        // The middle box of a row is in it too.
        let row = [
            foot(100.0, 200.0, 40.0),
            foot(160.0, 203.0, 38.0),
            foot(220.0, 206.0, 42.0),
        ];
        assert!((0..3).all(|i| in_row(i, &boxes(&row))));
    }

    #[test]
    fn filter_keeps_posts_within_tolerance_and_drops_the_rest() {
        let tol = FloorTolerance::symmetric(0.1, 2.0); // 6 px for a 40 px box
        let det = |y2: f32| {
            Detection::new(
                BBox::new(310.0, y2 - 40.0, 20.0, 40.0),
                1.0,
                DetectorKind::Svm,
            )
        };
        let (kept, removed) =
            floor_filter(vec![det(297.0), det(290.0), det(105.0)], &floors(), &tol);
        assert_eq!(kept.len(), 2);
        assert!(kept.iter().all(|d| d.stage == Stage::Floors));
        assert_eq!(removed.len(), 1);
        assert_eq!(removed[0].bbox.y2(), 290.0);
        let (kept, removed) = floor_filter(vec![det(10.0)], &[], &tol);
        assert_eq!(
            (kept.len(), removed.len()),
            (1, 0),
            "no floors: nothing judged"
        );
    }

    #[test]
    fn fitted_tolerance_keeps_98_percent_of_training_posts() {
        // 100 posts of height 50, bottoms 0..24.75 px off floor 1 in steps of 0.25.
        let posts: Vec<BBox> = (0..100)
            .map(|i| BBox::new(300.0, 250.0 - i as f32 * 0.25, 20.0, 50.0))
            .collect();
        let samples = vec![(floors(), posts)];
        let tol = fit_tolerance(&samples);
        assert_eq!(tol.c, FIT_CONSTANT_PX);
        // 98th of 100 distances (24.25 px) minus c over h.
        assert!((tol.k - (24.25 - 2.0) / 50.0).abs() < 1e-3, "{tol:?}");
        let loss = tol.loss(&samples);
        assert!(loss <= 0.02 + 1e-6, "loss {loss}");
        assert!(loss > 0.0, "the quantile is tight, not padded");
        assert_eq!(fit_tolerance(&[]), FloorTolerance::default());
    }

    #[test]
    fn asymmetric_fit_opens_only_the_side_the_posts_use() {
        // 100 posts of height 50 whose bottoms are 0..9.9 px above floor 1 (y = 300).
        let posts: Vec<BBox> = (0..100)
            .map(|i| BBox::new(300.0, 250.0 - i as f32 * 0.1, 20.0, 50.0))
            .collect();
        let samples = vec![(floors(), posts)];
        let tol = fit_tolerance_asymmetric(&samples, 0.98, 2.0);
        assert!(tol.asymmetric);
        assert!(tol.k < 1e-3, "{tol:?}");
        assert!((tol.k_above - (9.7 - 2.0) / 50.0).abs() < 2e-3, "{tol:?}");
        assert!(tol.loss(&samples) <= 0.02 + 1e-6);
        // A box 9 px below the floor is refused, 9 px above it is kept.
        assert!(!tol.stands_on(&BBox::new(300.0, 259.0, 20.0, 50.0), &floors()));
        assert!(tol.stands_on(&BBox::new(300.0, 241.0, 20.0, 50.0), &floors()));
    }
}
