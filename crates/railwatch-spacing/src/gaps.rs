//! Positions of posts along a floor line and the normalised gaps between them.
//!
//! A post stands on its slab edge; its position is the foot of its box's bottom
//! centre on the [`FloorLine`]. Two coordinates are offered ([`Normalisation`]):
//!
//! * **Median** (the paper): image distance along the line, in pixels.
//! * **Rectified**: a 1-D projective rectification with the horizontal vanishing
//!   point, so that equal distances on the building are equal numbers.
//!
//! Either way the gaps between neighbours are divided by that floor's median gap.
//!
//! **Rectified is the default.** On 80 synthetic training / 40 test views
//! (`cargo run --release -p railwatch-spacing --example spacing_eval -- 80 40`)
//! the spread of normalised gaps in `0.75..1.25` (the one-module mode) is
//! 0.045 rectified vs 0.123 median; DP selection F1 on test floors with 60 %
//! random false positives is 0.93 vs 0.85 (tuned); missing-post boxes reach
//! precision/recall 0.94/0.69 vs 0.18/0.11.
//!
//! # The rectification
//! The building's edge is a line with metric coordinate `X`; its image is the
//! floor line with arc-length coordinate `s`. A central projection maps one
//! line to another by a 1-D homography, so `X = (a s + b) / (c s + d)`. The
//! point at infinity `X = ∞` images to the vanishing point `s_v`, so the
//! denominator vanishes there: `X = (a s + b) / (s_v - s)` up to a factor.
//! Writing `a s + b = -a (s_v - s) + (a s_v + b)` gives
//! `X = -a + (a s_v + b) / (s_v - s)`: up to an (unknown, irrelevant) offset and
//! scale, `X ≅ 1 / (s_v - s)`. We use the equivalent, well-conditioned form
//! `u = σ / (1 - σ / σ_v)` with `σ = s - s_0` measured from the line's midpoint
//! `s_0`, so that `u` is in pixels at the midpoint (`du/dσ = 1` there) and
//! `u = σ` exactly when the vanishing point is at infinity (an affine view).
//! Its inverse is `σ = u / (1 + u / σ_v)`.
//!
//! This module does not decide which posts are real; see [`crate::select`](mod@crate::select).

use railwatch_core::{BBox, FloorLine, Point, VanishingPoint};
use serde::{Deserialize, Serialize};

/// The labelled (or kept) posts of one floor: the input of the spacing model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FloorPosts {
    /// The slab edge the posts stand on.
    pub line: FloorLine,
    /// The horizontal vanishing point of the line's facade, when known.
    pub vp: Option<VanishingPoint>,
    /// The posts' boxes, in any order.
    pub posts: Vec<BBox>,
}

/// How positions along a floor are measured before dividing by the floor's median gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Normalisation {
    /// Image distance along the line (the paper).
    Median,
    /// Projectively rectified distance using the floor's vanishing point; falls
    /// back to image distance when the floor has no usable vanishing point.
    #[default]
    Rectified,
}

/// Smallest allowed `1 - σ/σ_v` for a point to be rectified; closer to the
/// vanishing point the mapping is too ill-conditioned and the frame falls back
/// to affine.
const MIN_DENOM: f64 = 0.05;

/// A 1-D coordinate frame on a floor line: image points to positions and back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFrame {
    line: FloorLine,
    len: f64,
    /// Arc length of the midpoint, `s_0`.
    s0: f64,
    /// `1 / σ_v`, zero for an affine (no vanishing point) frame.
    inv_sv: f64,
}

impl LineFrame {
    /// The frame of `line`, rectified with `vp` when `norm` is `Rectified` and the
    /// vanishing point is usable (finite or at infinity, not between the ends).
    pub fn new(line: &FloorLine, vp: Option<&VanishingPoint>, norm: Normalisation) -> Self {
        let len = f64::from(line.length()).max(1e-9);
        let s0 = 0.5 * len;
        let mut frame = Self {
            line: *line,
            len,
            s0,
            inv_sv: 0.0,
        };
        if norm == Normalisation::Rectified {
            if let Some(vp) = vp {
                frame.inv_sv = inv_sigma_v(line, vp, s0, len);
                // Reject a vanishing point on or between the line's ends (with margin).
                let ok = [0.0, len]
                    .iter()
                    .all(|&s| 1.0 - (s - s0) * frame.inv_sv > MIN_DENOM);
                if !ok || !frame.inv_sv.is_finite() {
                    frame.inv_sv = 0.0;
                }
            }
        }
        frame
    }

    /// True when the frame uses a vanishing point (is not affine).
    pub fn is_rectified(&self) -> bool {
        self.inv_sv != 0.0
    }

    /// The floor line of the frame.
    pub fn line(&self) -> &FloorLine {
        &self.line
    }

    /// Arc length of the foot of `p` on the line, pixels from `p1`.
    pub fn arc_of(&self, p: Point) -> f64 {
        f64::from(self.line.param_of(p)) * self.len
    }

    /// Position `u` of the foot of `p` (see the module docs). `None` when the
    /// point lies beyond the vanishing point, where the mapping is undefined.
    pub fn position(&self, p: Point) -> Option<f64> {
        self.u_of_arc(self.arc_of(p))
    }

    /// Position of the arc length `s`.
    pub fn u_of_arc(&self, s: f64) -> Option<f64> {
        let sigma = s - self.s0;
        let d = 1.0 - sigma * self.inv_sv;
        (d > 1e-6).then(|| sigma / d)
    }

    /// Arc length of the position `u` (inverse of [`LineFrame::u_of_arc`]).
    pub fn arc_of_u(&self, u: f64) -> f64 {
        self.s0 + u / (1.0 + u * self.inv_sv)
    }

    /// The image point of the position `u`, on the line.
    pub fn point_of_u(&self, u: f64) -> Point {
        self.line.point_at((self.arc_of_u(u) / self.len) as f32)
    }

    /// Image pixels per unit of `u` at position `u` (`ds/du`).
    pub fn px_per_u(&self, u: f64) -> f64 {
        let d = 1.0 + u * self.inv_sv;
        1.0 / (d * d)
    }
}

/// `1/σ_v` for the vanishing point projected on the line, from homogeneous
/// coordinates so that a point at infinity gives exactly 0.
fn inv_sigma_v(line: &FloorLine, vp: &VanishingPoint, s0: f64, len: f64) -> f64 {
    let [x, y, w] = vp.h;
    let dx = f64::from(line.p2.x - line.p1.x) / len;
    let dy = f64::from(line.p2.y - line.p1.y) / len;
    // s_v = ((x/w - p1x) dx + (y/w - p1y) dy); σ_v = s_v - s0. Multiply by w.
    let num = (x - w * f64::from(line.p1.x)) * dx + (y - w * f64::from(line.p1.y)) * dy - w * s0;
    if num.abs() < 1e-12 {
        return 0.0;
    }
    w / num
}

/// The positions of `boxes` along the frame, sorted, with the box index of each.
/// Boxes whose foot lies beyond the vanishing point are left out.
pub fn ordered_positions(frame: &LineFrame, boxes: &[BBox]) -> Vec<(usize, f64)> {
    let mut v: Vec<(usize, f64)> = boxes
        .iter()
        .enumerate()
        .filter_map(|(i, b)| frame.position(b.bottom_center()).map(|u| (i, u)))
        .filter(|(_, u)| u.is_finite())
        .collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    v
}

/// Median of a slice (mean of the two middle values for even lengths); `None` when empty.
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    })
}

/// The gaps between neighbouring posts of one floor divided by the floor's median gap.
///
/// Positions are measured as `norm` says. Coincident posts (zero gap) are kept
/// as zero gaps. Returns an empty vector for floors with fewer than two posts
/// or a zero median gap.
pub fn normalised_gaps(fp: &FloorPosts, norm: Normalisation) -> Vec<f64> {
    let frame = LineFrame::new(&fp.line, fp.vp.as_ref(), norm);
    let pos = ordered_positions(&frame, &fp.posts);
    let gaps: Vec<f64> = pos.windows(2).map(|w| w[1].1 - w[0].1).collect();
    match median(&gaps) {
        Some(m) if m > 1e-9 => gaps.iter().map(|g| g / m).collect(),
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pinhole view of a horizontal building line: X metres -> image x.
    /// The line is X along the world x axis at depth Z0 + X sin(a), seen by
    /// f/Z projection; returns the image x of X.
    fn project(x: f64, f: f64, z0: f64, ang: f64) -> f64 {
        let (s, c) = ang.sin_cos();
        f * (x * c) / (z0 + x * s) + 400.0
    }

    fn oblique_floor(n: usize, module: f64, ang: f64) -> (FloorPosts, f64) {
        let f = 800.0;
        let z0 = 30.0;
        let y = 300.0f32;
        let posts: Vec<BBox> = (0..n)
            .map(|i| {
                let x = project(i as f64 * module - 10.0, f, z0, ang) as f32;
                BBox::new(x - 2.0, y - 20.0, 4.0, 20.0)
            })
            .collect();
        // The vanishing point of the direction (cos a, sin a): x = f cot(a) + 400.
        let vx = f * ang.cos() / ang.sin() + 400.0;
        let line = FloorLine::new(
            Point::new(project(-12.0, f, z0, ang) as f32, y),
            Point::new(project(n as f64 * module - 8.0, f, z0, ang) as f32, y),
            1.0,
        );
        let fp = FloorPosts {
            line,
            vp: Some(VanishingPoint {
                h: [vx, f64::from(y), 1.0],
                support: 1.0,
            }),
            posts,
        };
        (fp, vx)
    }

    #[test]
    fn rectified_gaps_of_equal_spacing_are_equal() {
        let (fp, _) = oblique_floor(12, 2.2, 0.6);
        let med = normalised_gaps(&fp, Normalisation::Median);
        let rec = normalised_gaps(&fp, Normalisation::Rectified);
        assert_eq!(rec.len(), 11);
        for g in &rec {
            assert!((g - 1.0).abs() < 1e-3, "rectified gap {g}");
        }
        let spread = med.iter().fold(0.0f64, |a, g| a.max((g - 1.0).abs()));
        assert!(
            spread > 0.1,
            "the oblique view foreshortens image gaps: {med:?}"
        );
    }

    #[test]
    fn frame_round_trips_and_is_affine_without_vp() {
        let (fp, _) = oblique_floor(5, 2.0, 0.5);
        let fr = LineFrame::new(&fp.line, fp.vp.as_ref(), Normalisation::Rectified);
        assert!(fr.is_rectified());
        for s in [0.0, 10.0, 100.0, f64::from(fp.line.length())] {
            let u = fr.u_of_arc(s).unwrap();
            assert!((fr.arc_of_u(u) - s).abs() < 1e-6);
        }
        let aff = LineFrame::new(&fp.line, None, Normalisation::Rectified);
        assert!(!aff.is_rectified());
        assert!((aff.u_of_arc(30.0).unwrap() - (30.0 - aff.s0)).abs() < 1e-9);
        let inf = VanishingPoint {
            h: [1.0, 0.0, 0.0],
            support: 1.0,
        };
        assert!(!LineFrame::new(&fp.line, Some(&inf), Normalisation::Rectified).is_rectified());
    }

    #[test]
    fn vanishing_point_inside_the_line_falls_back_to_affine() {
        let line = FloorLine::new(Point::new(0.0, 0.0), Point::new(100.0, 0.0), 1.0);
        let vp = VanishingPoint {
            h: [50.0, 0.0, 1.0],
            support: 1.0,
        };
        assert!(!LineFrame::new(&line, Some(&vp), Normalisation::Rectified).is_rectified());
    }

    #[test]
    fn median_gap_normalisation_of_the_paper() {
        let line = FloorLine::new(Point::new(0.0, 100.0), Point::new(500.0, 100.0), 1.0);
        let xs = [10.0f32, 50.0, 90.0, 170.0, 210.0];
        let fp = FloorPosts {
            line,
            vp: None,
            posts: xs
                .iter()
                .rev()
                .map(|&x| BBox::new(x - 2.0, 80.0, 4.0, 20.0))
                .collect(),
        };
        let g = normalised_gaps(&fp, Normalisation::Median);
        let want = [1.0, 1.0, 2.0, 1.0];
        assert_eq!(g.len(), want.len());
        assert!(
            g.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-5),
            "{g:?}"
        );
        assert!(normalised_gaps(
            &FloorPosts {
                posts: vec![],
                ..fp
            },
            Normalisation::Median
        )
        .is_empty());
    }
}
