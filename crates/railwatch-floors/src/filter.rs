//! The floor filter: a detection is kept only when the bottom of its box is near
//! a detected floor line, with a tolerance that grows with the box height
//! (`tol_px = k * box_h + c`), fitted on labelled posts so that few true posts
//! are lost.
//!
//! Distances are vertical (posts are vertical): `|bottom.y - floor.y_at(bottom.x)|`,
//! each floor taken as its infinite line. It does not find the floors.

use railwatch_core::{BBox, Detection, FloorLine, Stage};
use serde::{Deserialize, Serialize};

/// How far (pixels) a box bottom may be from the nearest floor: `k * box_h + c`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FloorTolerance {
    /// Share of the box height.
    pub k: f32,
    /// Constant part, pixels (floor-line localisation).
    pub c: f32,
}

impl Default for FloorTolerance {
    /// About the paper's 10 px for a 60 px post.
    fn default() -> Self {
        Self { k: 0.13, c: 2.0 }
    }
}

impl FloorTolerance {
    /// The tolerance for a box of height `box_h`, pixels.
    pub fn tol_px(&self, box_h: f32) -> f32 {
        self.k * box_h.max(0.0) + self.c
    }

    /// Share of labelled posts (in `[0, 1]`) this tolerance would drop; posts in
    /// images without floors are not counted (the filter keeps everything there).
    pub fn loss(&self, samples: &[(Vec<FloorLine>, Vec<BBox>)]) -> f32 {
        let (mut lost, mut n) = (0usize, 0usize);
        for (floors, posts) in samples {
            for b in posts {
                if let Some((_, d)) = nearest_floor(b, floors) {
                    n += 1;
                    if d > self.tol_px(b.h) {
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
/// With no floor lines at all nothing can be judged, so everything is kept.
pub fn floor_filter(
    dets: Vec<Detection>,
    floors: &[FloorLine],
    tol: &FloorTolerance,
) -> (Vec<Detection>, Vec<Detection>) {
    if floors.is_empty() {
        let kept = dets
            .into_iter()
            .map(|mut d| {
                d.stage = Stage::Floors;
                d
            })
            .collect();
        return (kept, Vec::new());
    }
    let (mut kept, mut removed) = (Vec::new(), Vec::new());
    for mut d in dets {
        match nearest_floor(&d.bbox, floors) {
            Some((_, dist)) if dist <= tol.tol_px(d.bbox.h) => {
                d.stage = Stage::Floors;
                kept.push(d);
            }
            _ => removed.push(d),
        }
    }
    (kept, removed)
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
    FloorTolerance {
        k: ratios[idx] + TIE_MARGIN,
        c,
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

    #[test]
    fn filter_keeps_posts_within_tolerance_and_drops_the_rest() {
        let tol = FloorTolerance { k: 0.1, c: 2.0 }; // 6 px for a 40 px box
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
}
