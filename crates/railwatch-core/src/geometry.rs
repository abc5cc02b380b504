//! Image-plane geometry: points, boxes, floor lines, vanishing points and detections.
//!
//! All coordinates are pixels of the displayed image, `x` to the right and `y`
//! down, origin at the top-left corner of the top-left pixel. Boxes are
//! `x, y, w, h` in `f32`, as COCO stores them.
//!
//! This module knows nothing of how detections or floors are found; it only
//! gives them names and the arithmetic every stage shares (IoU, distances,
//! positions along a line).

use serde::{Deserialize, Serialize};

/// A point in pixel coordinates. Serialised as `[x, y]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point {
    pub x: f32,
    pub y: f32,
}

impl Point {
    /// Makes a point.
    pub const fn new(x: f32, y: f32) -> Self {
        Self { x, y }
    }

    /// Euclidean distance to `other`.
    pub fn distance(self, other: Point) -> f32 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt()
    }
}

impl Serialize for Point {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        [self.x, self.y].serialize(s)
    }
}

impl<'de> Deserialize<'de> for Point {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let [x, y] = <[f32; 2]>::deserialize(d)?;
        Ok(Point::new(x, y))
    }
}

/// An axis-aligned box: top-left corner `(x, y)`, width `w`, height `h`, in pixels.
///
/// Serialised as the COCO array `[x, y, w, h]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BBox {
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
}

impl BBox {
    /// Makes a box from its top-left corner and size.
    pub const fn new(x: f32, y: f32, w: f32, h: f32) -> Self {
        Self { x, y, w, h }
    }

    /// Makes a box from two opposite corners (in any order).
    pub fn from_corners(a: Point, b: Point) -> Self {
        let (x0, x1) = if a.x <= b.x { (a.x, b.x) } else { (b.x, a.x) };
        let (y0, y1) = if a.y <= b.y { (a.y, b.y) } else { (b.y, a.y) };
        Self::new(x0, y0, x1 - x0, y1 - y0)
    }

    /// Right edge, `x + w`.
    pub fn x2(&self) -> f32 {
        self.x + self.w
    }

    /// Bottom edge, `y + h`.
    pub fn y2(&self) -> f32 {
        self.y + self.h
    }

    /// Area, zero for degenerate boxes.
    pub fn area(&self) -> f32 {
        self.w.max(0.0) * self.h.max(0.0)
    }

    /// Centre of the box.
    pub fn center(&self) -> Point {
        Point::new(self.x + 0.5 * self.w, self.y + 0.5 * self.h)
    }

    /// Middle of the bottom edge: where a post stands on its slab.
    pub fn bottom_center(&self) -> Point {
        Point::new(self.x + 0.5 * self.w, self.y2())
    }

    /// True when every field is finite and the size is positive.
    pub fn is_valid(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.w.is_finite()
            && self.h.is_finite()
            && self.w > 0.0
            && self.h > 0.0
    }

    /// The overlap of two boxes, or `None` when they do not overlap with positive area.
    pub fn intersection(&self, other: &BBox) -> Option<BBox> {
        let x0 = self.x.max(other.x);
        let y0 = self.y.max(other.y);
        let x1 = self.x2().min(other.x2());
        let y1 = self.y2().min(other.y2());
        (x1 > x0 && y1 > y0).then(|| BBox::new(x0, y0, x1 - x0, y1 - y0))
    }

    /// True when the boxes share a region of positive area (the paper's loose match).
    pub fn intersects(&self, other: &BBox) -> bool {
        self.intersection(other).is_some()
    }

    /// Intersection over union, in `[0, 1]`; 0 when either box is empty, 1 for identical boxes.
    ///
    /// Computed in `f64` so that boxes far from the origin keep their precision.
    pub fn iou(&self, other: &BBox) -> f32 {
        if self.area() <= 0.0 || other.area() <= 0.0 {
            return 0.0;
        }
        if self == other {
            return 1.0;
        }
        let (ax0, ay0, aw, ah) = (self.x as f64, self.y as f64, self.w as f64, self.h as f64);
        let (bx0, by0, bw, bh) = (
            other.x as f64,
            other.y as f64,
            other.w as f64,
            other.h as f64,
        );
        let iw = (ax0 + aw).min(bx0 + bw) - ax0.max(bx0);
        let ih = (ay0 + ah).min(by0 + bh) - ay0.max(by0);
        if iw <= 0.0 || ih <= 0.0 {
            return 0.0;
        }
        let inter = iw * ih;
        let union = aw * ah + bw * bh - inter;
        if union <= 0.0 {
            0.0
        } else {
            (inter / union).clamp(0.0, 1.0) as f32
        }
    }

    /// Overlap of the two boxes' x-ranges divided by the narrower width, in `[0, 1]`.
    ///
    /// Thin vertical posts on one floor are duplicates when their columns overlap,
    /// even if their IoU is small because one box is much taller.
    pub fn x_overlap_ratio(&self, other: &BBox) -> f32 {
        let ov = (self.x2().min(other.x2()) - self.x.max(other.x)).max(0.0);
        let narrow = self.w.min(other.w);
        if narrow <= 0.0 {
            0.0
        } else {
            (ov / narrow).min(1.0)
        }
    }

    /// The part of the box inside a `width` x `height` image, or `None` when nothing is inside.
    pub fn clip(&self, width: u32, height: u32) -> Option<BBox> {
        self.intersection(&BBox::new(0.0, 0.0, width as f32, height as f32))
    }

    /// True when the box lies entirely inside a `width` x `height` image.
    pub fn is_inside(&self, width: u32, height: u32) -> bool {
        self.x >= 0.0 && self.y >= 0.0 && self.x2() <= width as f32 && self.y2() <= height as f32
    }

    /// The box scaled about the origin by `s` (for moving between pyramid levels).
    pub fn scaled(&self, s: f32) -> BBox {
        BBox::new(self.x * s, self.y * s, self.w * s, self.h * s)
    }

    /// The COCO array `[x, y, w, h]`.
    pub fn to_array(&self) -> [f32; 4] {
        [self.x, self.y, self.w, self.h]
    }
}

impl From<[f32; 4]> for BBox {
    fn from(a: [f32; 4]) -> Self {
        BBox::new(a[0], a[1], a[2], a[3])
    }
}

impl Serialize for BBox {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_array().serialize(s)
    }
}

impl<'de> Deserialize<'de> for BBox {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let a = <[f32; 4]>::deserialize(d)?;
        Ok(BBox::from(a))
    }
}

/// Which sliding-window classifier produced a detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectorKind {
    /// The boosted attentional cascade (the paper's best detector).
    Cascade,
    /// The linear SVM on HOG windows.
    Svm,
}

impl std::fmt::Display for DetectorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DetectorKind::Cascade => "cascade",
            DetectorKind::Svm => "svm",
        })
    }
}

/// A stage of the pipeline, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Sliding-window detector and non-maximum suppression.
    Detector,
    /// Floor filter: box bottom near a detected slab edge.
    Floors,
    /// Spacing selection by dynamic programming.
    Spacing,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Stage::Detector => "detector",
            Stage::Floors => "floors",
            Stage::Spacing => "spacing",
        })
    }
}

/// A candidate guardrail post.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Where the post is.
    pub bbox: BBox,
    /// The detector's confidence; larger is more confident, the scale is the detector's own.
    pub score: f32,
    /// Which detector proposed it.
    pub detector: DetectorKind,
    /// The last stage that kept it.
    pub stage: Stage,
}

impl Detection {
    /// A fresh detection straight out of a detector.
    pub fn new(bbox: BBox, score: f32, detector: DetectorKind) -> Self {
        Self {
            bbox,
            score,
            detector,
            stage: Stage::Detector,
        }
    }
}

/// A detected (or labelled) slab edge: the image of a horizontal building line.
///
/// `p1` is the left end and `p2` the right end of the visible part of the edge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FloorLine {
    pub p1: Point,
    pub p2: Point,
    /// How much evidence stands behind the line (pixels of supporting segments
    /// for detected lines; 1 for labelled ones).
    #[serde(default)]
    pub support: f32,
}

impl FloorLine {
    /// Makes a line through two points, ordered so that `p1` is the left one.
    pub fn new(a: Point, b: Point, support: f32) -> Self {
        let (p1, p2) = if a.x <= b.x { (a, b) } else { (b, a) };
        Self { p1, p2, support }
    }

    /// Length of the visible part.
    pub fn length(&self) -> f32 {
        self.p1.distance(self.p2)
    }

    /// The line's `y` at column `x` (extrapolated beyond the ends); `None` for a vertical line.
    pub fn y_at(&self, x: f32) -> Option<f32> {
        let dx = self.p2.x - self.p1.x;
        if dx.abs() < 1e-6 {
            return None;
        }
        let t = (x - self.p1.x) / dx;
        Some(self.p1.y + t * (self.p2.y - self.p1.y))
    }

    /// Perpendicular distance from `p` to the infinite line through `p1`, `p2`.
    pub fn distance_to(&self, p: Point) -> f32 {
        let dx = self.p2.x - self.p1.x;
        let dy = self.p2.y - self.p1.y;
        let len = (dx * dx + dy * dy).sqrt();
        if len < 1e-6 {
            return p.distance(self.p1);
        }
        ((p.x - self.p1.x) * dy - (p.y - self.p1.y) * dx).abs() / len
    }

    /// Position of the foot of `p` along the line: 0 at `p1`, 1 at `p2`.
    pub fn param_of(&self, p: Point) -> f32 {
        let dx = self.p2.x - self.p1.x;
        let dy = self.p2.y - self.p1.y;
        let l2 = dx * dx + dy * dy;
        if l2 < 1e-12 {
            return 0.0;
        }
        ((p.x - self.p1.x) * dx + (p.y - self.p1.y) * dy) / l2
    }

    /// The point at parameter `t` (see [`FloorLine::param_of`]).
    pub fn point_at(&self, t: f32) -> Point {
        Point::new(
            self.p1.x + t * (self.p2.x - self.p1.x),
            self.p1.y + t * (self.p2.y - self.p1.y),
        )
    }
}

/// A vanishing point in homogeneous pixel coordinates `[x, y, w]` (`w = 0` at infinity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VanishingPoint {
    pub h: [f64; 3],
    /// Evidence behind it (summed length of consistent segments, pixels).
    pub support: f32,
}

impl VanishingPoint {
    /// The finite pixel position, or `None` when the point is (numerically) at infinity.
    pub fn finite(&self) -> Option<Point> {
        let w = self.h[2];
        if w.abs() < 1e-9 {
            None
        } else {
            Some(Point::new((self.h[0] / w) as f32, (self.h[1] / w) as f32))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn iou_of_hand_worked_boxes() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        let b = BBox::new(5.0, 0.0, 10.0, 10.0);
        // intersection 50, union 150
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(
            a.iou(&BBox::new(10.0, 0.0, 5.0, 5.0)),
            0.0,
            "touching is not overlapping"
        );
        assert!(!a.intersects(&BBox::new(10.0, 0.0, 5.0, 5.0)));
    }

    #[test]
    fn clip_keeps_the_inside_part() {
        let b = BBox::new(-5.0, 10.0, 10.0, 10.0).clip(100, 100).unwrap();
        assert_eq!(b, BBox::new(0.0, 10.0, 5.0, 10.0));
        assert!(BBox::new(200.0, 0.0, 5.0, 5.0).clip(100, 100).is_none());
    }

    #[test]
    fn bbox_serialises_as_coco_array() {
        let s = serde_json::to_string(&BBox::new(1.0, 2.5, 3.0, 4.0)).unwrap();
        assert_eq!(s, "[1.0,2.5,3.0,4.0]");
        let b: BBox = serde_json::from_str("[1, 2, 3, 4]").unwrap();
        assert_eq!(b, BBox::new(1.0, 2.0, 3.0, 4.0));
    }

    #[test]
    fn floor_line_distances() {
        let l = FloorLine::new(Point::new(100.0, 10.0), Point::new(0.0, 10.0), 1.0);
        assert_eq!(l.p1.x, 0.0, "p1 is the left end");
        assert!((l.distance_to(Point::new(50.0, 13.0)) - 3.0).abs() < 1e-5);
        assert_eq!(l.y_at(30.0), Some(10.0));
        assert!((l.param_of(Point::new(25.0, 0.0)) - 0.25).abs() < 1e-6);
    }

    fn arb_box() -> impl Strategy<Value = BBox> {
        (-100f32..100.0, -100f32..100.0, 0.1f32..80.0, 0.1f32..80.0)
            .prop_map(|(x, y, w, h)| BBox::new(x, y, w, h))
    }

    proptest! {
        #[test]
        fn iou_is_symmetric_and_bounded(a in arb_box(), b in arb_box()) {
            let ab = a.iou(&b);
            let ba = b.iou(&a);
            prop_assert!((ab - ba).abs() < 1e-6);
            prop_assert!((0.0..=1.0).contains(&ab));
        }

        #[test]
        fn iou_of_identical_boxes_is_one(a in arb_box()) {
            prop_assert!((a.iou(&a) - 1.0).abs() < 1e-5);
        }
    }
}
