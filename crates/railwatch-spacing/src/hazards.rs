//! The point of the tool: where a post is missing and which edge is unprotected.
//!
//! * **Missing posts** ([`missing_posts`]): a gap between two kept neighbours that
//!   the mixture explains as two or more modules (the components with a mean of
//!   at least 1.5 modules hold at least `min_responsibility` of it, or it lies
//!   beyond the mixture but within `max_missing + 1` modules) means `n - 1` posts
//!   are missing, `n = round(gap / module)` and at least 2. Each is placed at
//!   the `j/n` point of the gap in the rectified coordinate (so the placement
//!   is perspective-correct), its size interpolated between the neighbours, its
//!   bottom centre on the floor line.
//! * **End slots** ([`end_slots`]): where a row's next posts would stand, one
//!   and more modules beyond its ends, for the caller to look for posts the
//!   detector missed.
//! * **Open spans** ([`open_spans`]): longer post-free gaps, and the stretches
//!   between the line's ends and the first/last post, of at least
//!   `end_min_modules`; a floor without posts is one span.
//! * **Unprotected edges** ([`unprotected_edges`]): the open spans behind which
//!   the floor is open according to [`crate::openness::edge_openness`], so that
//!   floors already closed by a facade are not flagged.

use image::RgbImage;
use railwatch_core::{BBox, FloorLine, Point, VanishingPoint};
use serde::{Deserialize, Serialize};

use crate::gaps::{ordered_positions, LineFrame};
use crate::model::SpacingModel;
use crate::openness::{edge_openness, Openness};

/// Parameters of hazard finding. Stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HazardConfig {
    /// At most this many posts missing in one gap; longer gaps are open spans.
    pub max_missing: usize,
    /// Responsibility of the multi-module components needed to call a gap missing
    /// posts, unless the detector's tuning has its own (see
    /// [`crate::model::DetectorTuning::min_responsibility`]). 0.5 calls a gap
    /// missing posts when the mixture gives it to them more than to one module:
    /// with the synthetic training labels' narrow modes, only from about 1.85
    /// modules on.
    pub min_responsibility: f64,
    /// Shortest open stretch (modules) reported at the ends of a line.
    pub end_min_modules: f64,
}

impl Default for HazardConfig {
    fn default() -> Self {
        Self {
            max_missing: 2,
            min_responsibility: 0.5,
            end_min_modules: 1.5,
        }
    }
}

/// A post that should stand between two neighbours but was not found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MissingPost {
    /// Where it should stand: bottom centre on the floor line.
    pub bbox: BBox,
    /// Indices (into the posts given) of the neighbours left and right of it.
    pub between: (usize, usize),
}

/// A stretch of slab edge with no post.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpenSpan {
    /// The stretch on the floor line, left end first.
    pub segment: [Point; 2],
    /// Its length in modules.
    pub modules: f32,
}

/// An open span behind which the floor is open: a fall hazard.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnprotectedEdge {
    pub span: OpenSpan,
    pub openness: Openness,
}

fn module_u(model: &SpacingModel, module_px: f32, frame: &LineFrame) -> f64 {
    // `module_px` is measured at the line's midpoint, where one unit of u is one pixel.
    let _ = model;
    f64::from(module_px) / frame.px_per_u(0.0)
}

/// Gaps of at most this many modules hold no missing post, whatever the mixture
/// says: a one-module gap measured a fifth too long is still one module.
pub const MIN_MISSING_GAP: f64 = 1.2;

/// Number of posts missing in normalised gap `g`, when the mixture explains it
/// as two or more modules; `None` when it is an ordinary gap or too long.
///
/// The gap holds `n = round(g / module)` modules, at least two when the
/// multi-module components (means of 1.5 modules or more) hold at least
/// `min_responsibility` of it; a gap of at most [`MIN_MISSING_GAP`] modules
/// never holds a missing post.
fn missing_count(model: &SpacingModel, g: f64, min_responsibility: f64) -> Option<usize> {
    let n = (g / model.module).round() as usize;
    if g <= MIN_MISSING_GAP * model.module || n > model.hazards.max_missing + 1 {
        return None;
    }
    let comps = &model.gmm.components;
    let top = comps
        .iter()
        .map(|c| c.mean + 2.0 * c.sd)
        .fold(0.0f64, f64::max);
    let multi = if g > top {
        1.0
    } else {
        model
            .gmm
            .responsibilities(g)
            .iter()
            .zip(comps)
            .filter(|(_, c)| c.mean >= 1.5 * model.module)
            .map(|(r, _)| r)
            .sum()
    };
    (multi >= min_responsibility).then_some(n.max(2) - 1)
}

/// Boxes where posts are missing between neighbouring `posts` of one floor.
///
/// `posts` are the kept posts of the floor (any order), `module_px` the floor's
/// module from [`crate::select::Selection::module_px`]. Each box has its bottom
/// centre on `line`, between its neighbours.
pub fn missing_posts(
    model: &SpacingModel,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    posts: &[BBox],
    module_px: f32,
) -> Vec<MissingPost> {
    let min = model.hazards.min_responsibility;
    missing_posts_with(model, line, vp, posts, module_px, min)
}

/// [`missing_posts`] with the responsibility a gap's multi-module components
/// need given (a detector's tuned one, see
/// [`crate::model::DetectorTuning::min_responsibility`]) instead of the model's
/// [`HazardConfig::min_responsibility`].
pub fn missing_posts_with(
    model: &SpacingModel,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    posts: &[BBox],
    module_px: f32,
    min_responsibility: f64,
) -> Vec<MissingPost> {
    let frame = LineFrame::new(line, vp, model.normalisation);
    let m = module_u(model, module_px, &frame);
    if m.is_nan() || m <= 0.0 {
        return Vec::new();
    }
    let ord = ordered_positions(&frame, posts);
    let mut out = Vec::new();
    for w in ord.windows(2) {
        let ((ia, ua), (ib, ub)) = (w[0], w[1]);
        let g = (ub - ua) / m * model.module;
        let Some(k) = missing_count(model, g, min_responsibility) else {
            continue;
        };
        let (a, b) = (posts[ia], posts[ib]);
        let n = (k + 1) as f64;
        for j in 1..=k {
            let t = j as f64 / n;
            let p = frame.point_of_u(ua + t * (ub - ua));
            let tf = t as f32;
            let bw = a.w + tf * (b.w - a.w);
            let bh = a.h + tf * (b.h - a.h);
            out.push(MissingPost {
                bbox: BBox::new(p.x - 0.5 * bw, p.y - bh, bw, bh),
                between: (ia, ib),
            });
        }
    }
    out
}

/// Where a row of posts would go on beyond one of its ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EndSlot {
    /// The slot: bottom centre on the floor line, sized like the end post
    /// (scaled by the perspective along the line).
    pub bbox: BBox,
    /// Modules from the end post.
    pub modules: usize,
    /// True beyond the row's last post along the line, false before its first.
    pub after: bool,
}

/// The slots 1 to `max_modules` modules beyond each end of a row of `posts`
/// standing on `line` (any order), in the rectified coordinate as
/// [`missing_posts`] places its boxes. Nothing for an empty row or an unusable
/// module; slots beyond the vanishing point are left out. The caller decides
/// what stands in them (the image, the detector's candidates below its
/// threshold).
pub fn end_slots(
    model: &SpacingModel,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    posts: &[BBox],
    module_px: f32,
    max_modules: usize,
) -> Vec<EndSlot> {
    let frame = LineFrame::new(line, vp, model.normalisation);
    let m = module_u(model, module_px, &frame);
    let ord = ordered_positions(&frame, posts);
    let (Some(&first), Some(&last)) = (ord.first(), ord.last()) else {
        return Vec::new();
    };
    if !m.is_finite() || m <= 0.0 {
        return Vec::new();
    }
    let mut out = Vec::new();
    for (after, (i, u_end)) in [(false, first), (true, last)] {
        let b = posts[i];
        let scale_end = frame.px_per_u(u_end);
        let sign = if after { 1.0 } else { -1.0 };
        for k in 1..=max_modules {
            let u = u_end + sign * k as f64 * m;
            // Past the vanishing point the coordinate turns back on itself.
            if frame.is_rectified() && frame.u_of_arc(frame.arc_of_u(u)).is_none() {
                break;
            }
            let p = frame.point_of_u(u);
            let r = (frame.px_per_u(u) / scale_end) as f32;
            if !r.is_finite() || r <= 0.0 {
                break;
            }
            let (w, h) = (b.w * r, b.h * r);
            out.push(EndSlot {
                bbox: BBox::new(p.x - 0.5 * w, p.y - h, w, h),
                modules: k,
                after,
            });
        }
    }
    out
}

/// Evidence of an upright post in box `b`: the strongest step of the box's
/// column profile (grey level averaged over the box's rows), in grey levels.
///
/// A post is an upright bar as tall as its box, so its sides survive the
/// averaging over rows, while texture, rails and short edges mostly do not. It
/// is meant to be compared between a candidate missing post and the posts next
/// to it: a slot that looks as post-like as its neighbours more likely holds a
/// post the detector missed than a missing one. `None` when the box is not
/// finite or too little of it lies in the image.
pub fn post_evidence(img: &RgbImage, b: &BBox) -> Option<f32> {
    if !b.is_valid() {
        return None;
    }
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let x0 = ((b.x - 0.25 * b.w).floor() as i64).max(0);
    let x1 = ((b.x + 1.25 * b.w).ceil() as i64).min(w - 1);
    let y0 = (b.y.floor() as i64).max(0);
    let y1 = (b.y2().ceil() as i64).min(h - 1);
    if x1 - x0 < 3 || y1 - y0 < 2 {
        return None;
    }
    let step = ((y1 - y0) / 48).max(1);
    let mut prof = vec![0f32; (x1 - x0 + 1) as usize];
    let mut rows = 0u32;
    let mut y = y0;
    while y <= y1 {
        for (i, x) in (x0..=x1).enumerate() {
            let p = img.get_pixel(x as u32, y as u32);
            prof[i] += (f32::from(p[0]) + f32::from(p[1]) + f32::from(p[2])) / 3.0;
        }
        rows += 1;
        y += step;
    }
    let top = prof
        .windows(3)
        .map(|v| (v[2] - v[0]).abs())
        .fold(0.0f32, f32::max);
    Some(top / rows as f32)
}

/// Stretches of `line` without posts: long interior gaps that are not missing
/// posts, and the ends beyond the first/last post.
pub fn open_spans(
    model: &SpacingModel,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    posts: &[BBox],
    module_px: f32,
) -> Vec<OpenSpan> {
    let frame = LineFrame::new(line, vp, model.normalisation);
    let len = f64::from(line.length());
    let (Some(u0), Some(u1)) = (frame.u_of_arc(0.0), frame.u_of_arc(len)) else {
        return Vec::new();
    };
    let m = module_u(model, module_px, &frame);
    let modules = |d: f64| {
        if m > 0.0 {
            (d / m) as f32
        } else {
            f32::INFINITY
        }
    };
    let seg = |a: f64, b: f64| [frame.point_of_u(a), frame.point_of_u(b)];
    let ord: Vec<f64> = ordered_positions(&frame, posts)
        .into_iter()
        .map(|(_, u)| u.clamp(u0, u1))
        .collect();
    let (Some(&first), Some(&last)) = (ord.first(), ord.last()) else {
        return vec![OpenSpan {
            segment: seg(u0, u1),
            modules: modules(u1 - u0),
        }];
    };
    let mut out = Vec::new();
    let end_min = model.hazards.end_min_modules;
    if f64::from(modules(first - u0)) >= end_min {
        out.push(OpenSpan {
            segment: seg(u0, first),
            modules: modules(first - u0),
        });
    }
    for w in ord.windows(2) {
        let g = (w[1] - w[0]) / m * model.module;
        let n = (g / model.module).round() as usize;
        if n > model.hazards.max_missing + 1 {
            out.push(OpenSpan {
                segment: seg(w[0], w[1]),
                modules: modules(w[1] - w[0]),
            });
        }
    }
    if f64::from(modules(u1 - last)) >= end_min {
        out.push(OpenSpan {
            segment: seg(last, u1),
            modules: modules(u1 - last),
        });
    }
    out
}

/// Every open span of a floor with the openness of the floor behind it,
/// whether or not it is judged open (what [`unprotected_edges`] chooses from,
/// and what the edge classifier is fitted on).
///
/// `post_h_px` is the post height near the line (e.g. the median height of the
/// floor's detections, or of the image's when the floor has none).
pub fn edge_candidates(
    model: &SpacingModel,
    img: &RgbImage,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    posts: &[BBox],
    module_px: f32,
    post_h_px: f32,
) -> Vec<UnprotectedEdge> {
    open_spans(model, line, vp, posts, module_px)
        .into_iter()
        .map(|span| {
            let sub = FloorLine::new(span.segment[0], span.segment[1], line.support);
            let openness = edge_openness(&model.openness, img, &sub, post_h_px);
            UnprotectedEdge { span, openness }
        })
        .collect()
}

/// The open spans of a floor behind which the floor is open (not enclosed by
/// a facade): the [`edge_candidates`] judged open.
pub fn unprotected_edges(
    model: &SpacingModel,
    img: &RgbImage,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    posts: &[BBox],
    module_px: f32,
    post_h_px: f32,
) -> Vec<UnprotectedEdge> {
    edge_candidates(model, img, line, vp, posts, module_px, post_h_px)
        .into_iter()
        .filter(|e| e.openness.open)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::fitted;
    use proptest::prelude::*;

    fn post(x: f32, y: f32, h: f32) -> BBox {
        BBox::new(x - 2.0, y - h, 4.0, h)
    }

    #[test]
    fn a_double_gap_gets_one_missing_post_in_the_middle() {
        let model = fitted();
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let xs = [100.0, 150.0, 200.0, 300.0, 350.0, 500.0, 550.0];
        let posts: Vec<BBox> = xs.iter().map(|&x| post(x, 300.0, 20.0)).collect();
        let mp = missing_posts(&model, &line, None, &posts, 50.0);
        let cx: Vec<f32> = mp.iter().map(|m| m.bbox.bottom_center().x).collect();
        assert_eq!(cx, vec![250.0, 400.0, 450.0], "{mp:?}");
        assert_eq!(mp[0].between, (2, 3));
        assert!((mp[0].bbox.y2() - 300.0).abs() < 1e-3);
        let spans = open_spans(&model, &line, None, &posts, 50.0);
        // Ends: 0..100 is 2 modules, 550..1000 is 9 modules.
        assert_eq!(spans.len(), 2, "{spans:?}");
        assert!((spans[1].modules - 9.0).abs() < 1e-3);
        let empty = open_spans(&model, &line, None, &[], 50.0);
        assert_eq!(empty.len(), 1);
    }

    #[test]
    fn a_lower_responsibility_calls_shorter_gaps_missing_posts() {
        let model = fitted();
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let multi_of = |g: f64| -> f64 {
            model
                .gmm
                .responsibilities(g)
                .iter()
                .zip(&model.gmm.components)
                .filter(|(_, c)| c.mean >= 1.5 * model.module)
                .map(|(r, _)| r)
                .sum()
        };
        // The shortest gap (module 50 px) the mixture does not give wholly to
        // either side: between one and two modules.
        let gap = (51..100)
            .map(|p| p as f32)
            .find(|&p| (0.02..0.98).contains(&multi_of(f64::from(p) / 50.0 * model.module)))
            .expect("a gap between the modes");
        assert!(gap > 55.0 && gap < 95.0, "{gap}");
        let multi = multi_of(f64::from(gap) / 50.0 * model.module);
        // Gaps of 1, 1, `gap` and exactly 1 module.
        let xs = [100.0, 150.0, 200.0, 200.0 + gap, 250.0 + gap];
        let posts: Vec<BBox> = xs.iter().map(|&x| post(x, 300.0, 20.0)).collect();
        let above = missing_posts_with(&model, &line, None, &posts, 50.0, multi * 1.01);
        assert!(above.is_empty(), "{above:?}");
        let below = missing_posts_with(&model, &line, None, &posts, 50.0, multi * 0.99);
        assert_eq!(below.len(), 1, "{below:?}");
        assert_eq!(below[0].between, (2, 3));
        assert!((below[0].bbox.bottom_center().x - (200.0 + 0.5 * gap)).abs() < 1e-3);
        // No responsibility makes a gap of one module hold a missing post.
        assert_eq!(
            missing_posts_with(&model, &line, None, &posts, 50.0, 0.0).len(),
            1
        );
    }

    #[test]
    fn a_very_long_gap_is_an_open_span_not_missing_posts() {
        let model = fitted();
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let posts = [
            post(20.0, 300.0, 20.0),
            post(70.0, 300.0, 20.0),
            post(570.0, 300.0, 20.0),
            post(620.0, 300.0, 20.0),
        ];
        assert!(missing_posts(&model, &line, None, &posts, 50.0).is_empty());
        let spans = open_spans(&model, &line, None, &posts, 50.0);
        assert!(
            spans
                .iter()
                .any(|s| (s.segment[0].x - 70.0).abs() < 1e-3
                    && (s.segment[1].x - 570.0).abs() < 1e-3)
        );
    }

    #[test]
    fn enclosed_spans_are_not_unprotected() {
        let mut model = fitted();
        model.openness = crate::openness::tests::toy_model();
        let line = FloorLine::new(Point::new(0.0, 190.0), Point::new(400.0, 190.0), 1.0);
        let facade = RgbImage::from_fn(400, 200, |x, y| {
            let v = if x % 24 < 3 || y % 60 < 4 { 70 } else { 190 };
            image::Rgb([v, v, v + 20])
        });
        let dark = RgbImage::from_fn(400, 200, |x, y| {
            let v = if (x / 7 + y / 5) % 9 == 0 { 140 } else { 30 };
            image::Rgb([v, v, v])
        });
        assert!(unprotected_edges(&model, &facade, &line, None, &[], 50.0, 40.0).is_empty());
        assert_eq!(
            unprotected_edges(&model, &dark, &line, None, &[], 50.0, 40.0).len(),
            1
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn missing_boxes_lie_on_the_line_between_their_neighbours(
            y0 in 100f32..400.0, slope in -0.3f32..0.3, module in 20f32..80.0,
            pattern in prop::collection::vec(1usize..=3, 2..12),
            ang in 0.0f64..0.8,
        ) {
            let model = fitted();
            let line = FloorLine::new(Point::new(0.0, y0), Point::new(2000.0, y0 + 2000.0 * slope), 1.0);
            // Posts at module multiples along the line (image-uniform), optionally a VP far right.
            let mut s = 10.0f32;
            let mut posts = Vec::new();
            for k in &pattern {
                let p = line.point_at(s / line.length());
                posts.push(post(p.x, p.y, 25.0));
                s += *k as f32 * module;
            }
            let vp = (ang > 0.1).then(|| {
                let p = line.point_at(1.0 + 1.0 / ang as f32);
                VanishingPoint { h: [f64::from(p.x), f64::from(p.y), 1.0], support: 1.0 }
            });
            let mp = missing_posts(&model, &line, vp.as_ref(), &posts, module);
            for m in &mp {
                let bc = m.bbox.bottom_center();
                prop_assert!(line.distance_to(bc) < 0.05, "foot off the line: {:?}", bc);
                let (a, b) = (posts[m.between.0].bottom_center(), posts[m.between.1].bottom_center());
                let (ta, tb, t) = (line.param_of(a), line.param_of(b), line.param_of(bc));
                prop_assert!(ta.min(tb) < t && t < ta.max(tb), "{} not between {} and {}", t, ta, tb);
            }
        }
    }

    #[test]
    fn a_post_shows_more_evidence_than_a_plain_slot() {
        let img = RgbImage::from_fn(200, 100, |x, y| {
            // A dark post at x 50..56, a rail along y 40..43, noise-like texture.
            let v = if (50..56).contains(&x) && y >= 30 {
                40
            } else if (40..43).contains(&y) {
                90
            } else {
                150 + ((x * 7 + y * 13) % 11) as u8
            };
            image::Rgb([v, v, v])
        });
        let post = post_evidence(&img, &BBox::new(49.0, 30.0, 8.0, 60.0)).unwrap();
        let slot = post_evidence(&img, &BBox::new(120.0, 30.0, 8.0, 60.0)).unwrap();
        assert!(post > 50.0 && slot < 0.2 * post, "post {post} slot {slot}");
        assert!(post_evidence(&img, &BBox::new(f32::NAN, 0.0, 8.0, 60.0)).is_none());
        assert!(post_evidence(&img, &BBox::new(500.0, 30.0, 8.0, 60.0)).is_none());
    }
}
