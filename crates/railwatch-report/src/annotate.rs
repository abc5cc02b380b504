//! Drawing an inspection onto its image: posts, dropped candidates, floor edges,
//! missing posts, unprotected edges, optional ground truth and a legend.
//!
//! Line widths and text sizes follow the image size so that a 4K frame and a
//! small crop both read well. Colours and legend words come from [`crate::style`]
//! so the HTML legend matches. This module draws; it does not decide anything.

use ab_glyph::PxScale;
use image::{Rgb, RgbImage};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_filled_rect_mut, draw_hollow_rect_mut, draw_line_segment_mut,
    draw_polygon_mut, draw_text_mut, text_size,
};
use imageproc::rect::Rect;
use railwatch_core::{BBox, FloorLine, Inspection, Point};

use crate::font::font;
use crate::style::Mark;

/// Image side (the shorter one) per pixel of base line width.
const PIXELS_PER_LINE_WIDTH: f32 = 300.0;
/// Thinnest base line width in pixels.
const MIN_LINE_WIDTH: i32 = 2;
/// Image side (the shorter one) per pixel of text height.
const PIXELS_PER_TEXT_PX: f32 = 36.0;
/// Smallest legible text height in pixels.
const MIN_TEXT_PX: f32 = 11.0;
/// Unprotected edges are drawn this many times thicker than boxes.
const EDGE_WIDTH_FACTOR: i32 = 3;
/// Missing-post boxes are drawn this many times thicker than found posts.
const MISSING_WIDTH_FACTOR: i32 = 2;
/// Hazard close-ups are never more elongated than this (width:height or height:width).
const CROP_MAX_ASPECT: f32 = 2.0;
/// Legend background: how much of the picture shows through (0 opaque .. 1 clear).
const LEGEND_SHOW_THROUGH: f32 = 0.25;
const LEGEND_BG: Rgb<u8> = Rgb([20, 20, 20]);
const TEXT_COLOR: Rgb<u8> = Rgb([255, 255, 255]);

/// Sizes derived from the image size.
#[derive(Debug, Clone, Copy)]
pub struct Sizes {
    /// Base line width in pixels.
    pub line: i32,
    /// Text height in pixels.
    pub text: f32,
}

impl Sizes {
    pub fn for_image(width: u32, height: u32) -> Self {
        let side = width.min(height) as f32;
        Self {
            line: ((side / PIXELS_PER_LINE_WIDTH).round() as i32).max(MIN_LINE_WIDTH),
            text: (side / PIXELS_PER_TEXT_PX).max(MIN_TEXT_PX),
        }
    }
}

/// The kind of a hazard, for labels shared by the pictures and the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HazardKind {
    MissingPost,
    UnprotectedEdge,
}

/// Label of the `i`-th (from 0) hazard of a kind in one image: `M1`, `M2`, ... for
/// missing posts, `E1`, ... for unprotected edges. The HTML report uses the same labels.
pub fn hazard_label(kind: HazardKind, i: usize) -> String {
    match kind {
        HazardKind::MissingPost => format!("M{}", i + 1),
        HazardKind::UnprotectedEdge => format!("E{}", i + 1),
    }
}

/// Draws `insp` onto a copy of `img`.
///
/// Kept posts are thin green boxes (cyan for those the spacing stage recovered); candidates a later stage dropped get their stage's
/// colour ([`Mark::dropped_by`]); floor edges are yellow lines; missing posts dashed red
/// boxes labelled `M1`, `M2`, ...; unprotected edges thick orange lines labelled `E1`, ...;
/// `gt` (ground-truth post boxes), when given, white boxes. A legend with counts goes in the
/// corner that covers the fewest marks.
pub fn annotate(img: &RgbImage, insp: &Inspection, gt: Option<&[BBox]>) -> RgbImage {
    let mut out = img.clone();
    let s = Sizes::for_image(img.width(), img.height());
    let mut legend: Vec<(Mark, String)> = Vec::new();
    let mut occupied: Vec<BBox> = Vec::new();

    for f in &insp.floors {
        thick_segment(&mut out, f.p1, f.p2, s.line, Mark::FloorLine.color());
    }
    legend.push((
        Mark::FloorLine,
        format!("{} ({})", Mark::FloorLine.short(), insp.floors.len()),
    ));

    for stage_mark in [
        Mark::DroppedByDetector,
        Mark::DroppedByFloors,
        Mark::DroppedBySpacing,
    ] {
        let boxes: Vec<BBox> = insp
            .removed
            .iter()
            .filter(|r| Mark::dropped_by(r.removed_by) == stage_mark)
            .map(|r| r.detection.bbox)
            .collect();
        for b in &boxes {
            hollow_box(&mut out, b, s.line.max(1), stage_mark.color());
        }
        if !boxes.is_empty() {
            legend.push((
                stage_mark,
                format!("{} ({})", stage_mark.short(), boxes.len()),
            ));
        }
    }

    if let Some(gt) = gt {
        for b in gt {
            hollow_box(&mut out, &b.scaled(1.0), s.line, Mark::GroundTruth.color());
        }
        legend.push((
            Mark::GroundTruth,
            format!("{} ({})", Mark::GroundTruth.short(), gt.len()),
        ));
    }

    let mut n_recovered = 0;
    for d in &insp.detections {
        let mark = if insp.recovered.contains(&d.bbox) {
            n_recovered += 1;
            Mark::RecoveredPost
        } else {
            Mark::Post
        };
        hollow_box(&mut out, &d.bbox, s.line + 1, mark.color());
        occupied.push(d.bbox);
    }
    if n_recovered > 0 {
        legend.insert(
            0,
            (
                Mark::RecoveredPost,
                format!("{} ({n_recovered})", Mark::RecoveredPost.short()),
            ),
        );
    }
    legend.insert(
        0,
        (
            Mark::Post,
            format!(
                "{} ({})",
                Mark::Post.short(),
                insp.detections.len() - n_recovered
            ),
        ),
    );

    let edge_w = s.line * EDGE_WIDTH_FACTOR;
    for (i, [a, b]) in insp.unprotected_edges.iter().enumerate() {
        thick_segment(&mut out, *a, *b, edge_w, Mark::UnprotectedEdge.color());
        let mid = Point::new((a.x + b.x) / 2.0, (a.y + b.y) / 2.0);
        let tag = hazard_label(HazardKind::UnprotectedEdge, i);
        let r = tag_box(
            &mut out,
            mid.x,
            mid.y - s.text * 1.6,
            &tag,
            Mark::UnprotectedEdge,
            s,
        );
        occupied.push(BBox::from_corners(*a, *b));
        occupied.push(r);
    }
    if !insp.unprotected_edges.is_empty() {
        legend.insert(
            0,
            (
                Mark::UnprotectedEdge,
                format!(
                    "{} ({})",
                    Mark::UnprotectedEdge.short(),
                    insp.unprotected_edges.len()
                ),
            ),
        );
    }

    for (i, b) in insp.missing_posts.iter().enumerate() {
        dashed_box(
            &mut out,
            b,
            s.line * MISSING_WIDTH_FACTOR,
            Mark::MissingPost.color(),
        );
        let tag = hazard_label(HazardKind::MissingPost, i);
        let r = tag_box(
            &mut out,
            b.x + b.w / 2.0,
            b.y - s.text * 1.5,
            &tag,
            Mark::MissingPost,
            s,
        );
        occupied.push(*b);
        occupied.push(r);
    }
    if !insp.missing_posts.is_empty() {
        legend.insert(
            0,
            (
                Mark::MissingPost,
                format!(
                    "{} ({})",
                    Mark::MissingPost.short(),
                    insp.missing_posts.len()
                ),
            ),
        );
    }

    draw_legend(&mut out, &legend, &occupied, s);
    out
}

/// Draws line segments coloured by their vanishing-point group (`None`: no group, grey)
/// and the floor lines on top, with a legend: the picture behind `railwatch floors --out`.
pub fn draw_floor_analysis(
    img: &RgbImage,
    segments: &[(Point, Point, Option<usize>)],
    floors: &[FloorLine],
) -> RgbImage {
    let mut out = img.clone();
    let s = Sizes::for_image(img.width(), img.height());
    let mut groups: Vec<usize> = Vec::new();
    for (a, b, g) in segments {
        thick_segment(&mut out, *a, *b, s.line, group_color(*g));
        if let Some(g) = g {
            if !groups.contains(g) {
                groups.push(*g);
            }
        }
    }
    groups.sort_unstable();
    for f in floors {
        thick_segment(&mut out, f.p1, f.p2, s.line * 2, Mark::FloorLine.color());
    }
    let mut legend: Vec<(Rgb<u8>, String)> = groups
        .iter()
        .map(|g| {
            let n = segments.iter().filter(|x| x.2 == Some(*g)).count();
            (
                group_color(Some(*g)),
                format!("Direction {} ({n} segments)", g + 1),
            )
        })
        .collect();
    let ungrouped = segments.iter().filter(|x| x.2.is_none()).count();
    if ungrouped > 0 {
        legend.push((group_color(None), format!("No direction ({ungrouped})")));
    }
    legend.push((
        Mark::FloorLine.color(),
        format!("Floor edge ({})", floors.len()),
    ));
    let occupied: Vec<BBox> = floors
        .iter()
        .map(|f| BBox::from_corners(f.p1, f.p2))
        .collect();
    draw_legend_colored(&mut out, &legend, &occupied, s);
    out
}

/// Colour of vanishing-point group `g` (cycling through distinct hues), grey for none.
pub fn group_color(g: Option<usize>) -> Rgb<u8> {
    const GROUPS: [[u8; 3]; 6] = [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
    ];
    match g {
        Some(g) => Rgb(GROUPS[g % GROUPS.len()]),
        None => Rgb([128, 128, 128]),
    }
}

/// A copy of `img` scaled down so that its longer side is at most `max_side`
/// (images already small enough are returned unchanged).
pub fn thumbnail(img: &RgbImage, max_side: u32) -> RgbImage {
    let (w, h) = img.dimensions();
    let max_side = max_side.max(1);
    if w.max(h) <= max_side {
        return img.clone();
    }
    let k = max_side as f32 / w.max(h) as f32;
    let tw = ((w as f32 * k).round() as u32).max(1);
    let th = ((h as f32 * k).round() as u32).max(1);
    image::imageops::thumbnail(img, tw, th)
}

/// The part of `img` around `b` (grown by `context` times its size on each side, at
/// least `min_side` pixels wide and high), scaled to at most `max_side`: a hazard close-up.
pub fn crop_around(
    img: &RgbImage,
    b: &BBox,
    context: f32,
    min_side: u32,
    max_side: u32,
) -> RgbImage {
    let (w, h) = img.dimensions();
    let cw = (b.w * (1.0 + 2.0 * context))
        .max(min_side as f32)
        .min(w as f32);
    let ch = (b.h * (1.0 + 2.0 * context))
        .max(min_side as f32)
        .min(h as f32);
    let cw = cw.max(ch / CROP_MAX_ASPECT).min(w as f32);
    let ch = ch.max(cw / CROP_MAX_ASPECT).min(h as f32);
    let cx = b.x + b.w / 2.0;
    let cy = b.y + b.h / 2.0;
    let x0 = (cx - cw / 2.0).clamp(0.0, (w as f32 - cw).max(0.0)) as u32;
    let y0 = (cy - ch / 2.0).clamp(0.0, (h as f32 - ch).max(0.0)) as u32;
    let cw = (cw as u32).clamp(1, w.saturating_sub(x0).max(1));
    let ch = (ch as u32).clamp(1, h.saturating_sub(y0).max(1));
    if w == 0 || h == 0 {
        return img.clone();
    }
    let crop = image::imageops::crop_imm(img, x0, y0, cw, ch).to_image();
    thumbnail(&crop, max_side)
}

/// A filled segment `width` pixels wide with round ends.
fn thick_segment(img: &mut RgbImage, a: Point, b: Point, width: i32, color: Rgb<u8>) {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len = (dx * dx + dy * dy).sqrt();
    if !len.is_finite() || !a.x.is_finite() || !a.y.is_finite() {
        return;
    }
    if width <= 1 {
        draw_line_segment_mut(img, (a.x, a.y), (b.x, b.y), color);
        return;
    }
    let r = width as f32 / 2.0;
    if len >= 1.0 {
        let (nx, ny) = (-dy / len * r, dx / len * r);
        let corners = [
            (a.x + nx, a.y + ny),
            (b.x + nx, b.y + ny),
            (b.x - nx, b.y - ny),
            (a.x - nx, a.y - ny),
        ];
        let poly: Vec<imageproc::point::Point<i32>> = corners
            .iter()
            .map(|&(x, y)| imageproc::point::Point::new(x.round() as i32, y.round() as i32))
            .collect();
        let distinct = poly[0] != poly[3] && poly[0] != poly[1] && poly[1] != poly[2];
        if distinct {
            draw_polygon_mut(img, &poly, color);
        } else {
            draw_line_segment_mut(img, (a.x, a.y), (b.x, b.y), color);
        }
    }
    let ri = (r.round() as i32 - 1).max(0);
    if ri > 0 {
        for p in [a, b] {
            draw_filled_circle_mut(img, (p.x.round() as i32, p.y.round() as i32), ri, color);
        }
    }
}

/// The integer rectangle of a box, or `None` when it is empty or not finite.
fn rect_of(b: &BBox, grow: i32) -> Option<Rect> {
    if !(b.x.is_finite() && b.y.is_finite() && b.w.is_finite() && b.h.is_finite()) {
        return None;
    }
    let x = b.x.round() as i32 - grow;
    let y = b.y.round() as i32 - grow;
    let w = b.w.round() as i32 + 2 * grow;
    let h = b.h.round() as i32 + 2 * grow;
    (w >= 1 && h >= 1).then(|| Rect::at(x, y).of_size(w as u32, h as u32))
}

/// A box outline `width` pixels thick, growing outwards.
fn hollow_box(img: &mut RgbImage, b: &BBox, width: i32, color: Rgb<u8>) {
    for k in 0..width.max(1) {
        if let Some(r) = rect_of(b, k) {
            draw_hollow_rect_mut(img, r, color);
        }
    }
}

/// A dashed box outline (dash length a few line widths).
fn dashed_box(img: &mut RgbImage, b: &BBox, width: i32, color: Rgb<u8>) {
    if rect_of(b, 0).is_none() {
        return;
    }
    let dash = (width * 3).max(4) as f32;
    let (x0, y0, x1, y1) = (b.x, b.y, b.x + b.w, b.y + b.h);
    let sides = [
        (Point::new(x0, y0), Point::new(x1, y0)),
        (Point::new(x1, y0), Point::new(x1, y1)),
        (Point::new(x1, y1), Point::new(x0, y1)),
        (Point::new(x0, y1), Point::new(x0, y0)),
    ];
    for (a, e) in sides {
        let len = a.distance(e);
        let n = (len / dash).ceil().max(1.0) as usize;
        for i in (0..n).step_by(2) {
            let t0 = i as f32 / n as f32;
            let t1 = ((i + 1) as f32 / n as f32).min(1.0);
            let p = Point::new(a.x + (e.x - a.x) * t0, a.y + (e.y - a.y) * t0);
            let q = Point::new(a.x + (e.x - a.x) * t1, a.y + (e.y - a.y) * t1);
            thick_segment(img, p, q, width, color);
        }
    }
}

/// A hazard tag (`M1`) in white on the hazard's colour, centred at `cx`, top at `y`.
/// Returns the rectangle it covers.
fn tag_box(img: &mut RgbImage, cx: f32, y: f32, text: &str, mark: Mark, s: Sizes) -> BBox {
    let scale = PxScale::from(s.text);
    let (tw, th) = text_size(scale, font(), text);
    let pad = (s.text * 0.2).round() as i32;
    let w = tw as i32 + 2 * pad;
    let h = th as i32 + 2 * pad;
    let x = ((cx as i32) - w / 2).clamp(0, (img.width() as i32 - w).max(0));
    let y = (y as i32).clamp(0, (img.height() as i32 - h).max(0));
    draw_filled_rect_mut(
        img,
        Rect::at(x, y).of_size(w as u32, h as u32),
        mark.color(),
    );
    draw_text_mut(img, TEXT_COLOR, x + pad, y + pad, scale, font(), text);
    BBox::new(x as f32, y as f32, w as f32, h as f32)
}

fn draw_legend(img: &mut RgbImage, entries: &[(Mark, String)], occupied: &[BBox], s: Sizes) {
    let colored: Vec<(Rgb<u8>, String)> = entries
        .iter()
        .map(|(m, t)| (m.color(), t.clone()))
        .collect();
    draw_legend_colored(img, &colored, occupied, s);
}

/// A legend box (colour swatch + text per line) in the image corner that overlaps the
/// `occupied` boxes least.
fn draw_legend_colored(
    img: &mut RgbImage,
    entries: &[(Rgb<u8>, String)],
    occupied: &[BBox],
    s: Sizes,
) {
    if entries.is_empty() || img.width() < 8 || img.height() < 8 {
        return;
    }
    let scale = PxScale::from(s.text);
    let line_h = (s.text * 1.3).ceil() as i32;
    let pad = (s.text * 0.5).ceil() as i32;
    let swatch = (s.text * 0.9).round() as i32;
    let text_w = entries
        .iter()
        .map(|(_, t)| text_size(scale, font(), t).0 as i32)
        .max()
        .unwrap_or(0);
    let w = (pad * 3 + swatch + text_w).min(img.width() as i32);
    let h = (pad * 2 + line_h * entries.len() as i32).min(img.height() as i32);
    let margin = pad;
    let (iw, ih) = (img.width() as i32, img.height() as i32);
    let corners = [
        (margin, margin),
        (iw - w - margin, margin),
        (margin, ih - h - margin),
        (iw - w - margin, ih - h - margin),
    ];
    let (x, y) = corners
        .iter()
        .map(|&(x, y)| (x.max(0), y.max(0)))
        .min_by(|a, b| {
            let cover = |&(x, y): &(i32, i32)| -> f32 {
                let r = BBox::new(x as f32, y as f32, w as f32, h as f32);
                occupied
                    .iter()
                    .filter_map(|o| r.intersection(o))
                    .map(|i| i.area())
                    .sum()
            };
            cover(a).total_cmp(&cover(b))
        })
        .unwrap_or((0, 0));

    darken(img, x, y, w, h);
    for (i, (color, text)) in entries.iter().enumerate() {
        let ly = y + pad + i as i32 * line_h;
        let sy = ly + (line_h - swatch) / 2;
        draw_filled_rect_mut(
            img,
            Rect::at(x + pad, sy).of_size(swatch.max(1) as u32, swatch.max(1) as u32),
            *color,
        );
        draw_text_mut(
            img,
            TEXT_COLOR,
            x + pad * 2 + swatch,
            ly,
            scale,
            font(),
            text,
        );
    }
}

/// Blends the rectangle towards the legend background colour.
fn darken(img: &mut RgbImage, x: i32, y: i32, w: i32, h: i32) {
    let (iw, ih) = (img.width() as i32, img.height() as i32);
    for yy in y.max(0)..(y + h).min(ih) {
        for xx in x.max(0)..(x + w).min(iw) {
            let p = img.get_pixel_mut(xx as u32, yy as u32);
            for c in 0..3 {
                p[c] = (p[c] as f32 * LEGEND_SHOW_THROUGH
                    + LEGEND_BG[c] as f32 * (1.0 - LEGEND_SHOW_THROUGH))
                    .round() as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::{Detection, DetectorKind, Removed, Stage};

    fn scene() -> (RgbImage, Inspection) {
        let img = RgbImage::from_pixel(640, 480, Rgb([90, 90, 90]));
        let mut insp = Inspection {
            file: "a.jpg".into(),
            width: 640,
            height: 480,
            ..Default::default()
        };
        insp.floors.push(FloorLine::new(
            Point::new(20.0, 300.0),
            Point::new(620.0, 310.0),
            1.0,
        ));
        insp.detections.push(Detection::new(
            BBox::new(100.0, 240.0, 12.0, 60.0),
            1.0,
            DetectorKind::Cascade,
        ));
        insp.removed.push(Removed {
            detection: Detection::new(
                BBox::new(200.0, 100.0, 12.0, 60.0),
                0.2,
                DetectorKind::Cascade,
            ),
            removed_by: Stage::Floors,
        });
        insp.missing_posts.push(BBox::new(400.0, 242.0, 12.0, 60.0));
        insp.unprotected_edges
            .push([Point::new(450.0, 305.0), Point::new(600.0, 309.0)]);
        (img, insp)
    }

    fn count(img: &RgbImage, c: Rgb<u8>) -> usize {
        img.pixels().filter(|p| **p == c).count()
    }

    #[test]
    fn every_kind_of_mark_appears_in_its_colour() {
        let (img, insp) = scene();
        let out = annotate(&img, &insp, Some(&[BBox::new(300.0, 240.0, 12.0, 60.0)]));
        for m in [
            Mark::Post,
            Mark::DroppedByFloors,
            Mark::FloorLine,
            Mark::MissingPost,
            Mark::UnprotectedEdge,
            Mark::GroundTruth,
        ] {
            assert!(count(&out, m.color()) > 20, "{m:?} not drawn");
        }
        // The spacing colour is not used: nothing was dropped by spacing.
        assert_eq!(count(&out, Mark::DroppedBySpacing.color()), 0);
        // The post box outline is where the detection is.
        assert_eq!(*out.get_pixel(100, 270), Mark::Post.color());
    }

    #[test]
    fn sizes_grow_with_the_image() {
        let small = Sizes::for_image(320, 240);
        let big = Sizes::for_image(3840, 2160);
        assert!(big.line > small.line && big.text > small.text);
        assert!(small.text >= MIN_TEXT_PX);
    }

    #[test]
    fn garbage_geometry_does_not_panic() {
        let (img, mut insp) = scene();
        insp.detections.push(Detection::new(
            BBox::new(f32::NAN, 0.0, 5.0, 5.0),
            1.0,
            DetectorKind::Svm,
        ));
        insp.missing_posts.push(BBox::new(-1e9, 1e9, 0.0, -3.0));
        insp.unprotected_edges
            .push([Point::new(5.0, 5.0), Point::new(5.0, 5.0)]);
        insp.floors.push(FloorLine::new(
            Point::new(-1e6, 7.0),
            Point::new(1e6, 9.0),
            1.0,
        ));
        let out = annotate(&img, &insp, None);
        assert_eq!(out.dimensions(), img.dimensions());
        let tiny = annotate(&RgbImage::new(3, 3), &insp, None);
        assert_eq!(tiny.dimensions(), (3, 3));
    }

    #[test]
    fn thumbnail_and_crop_keep_aspect_and_bounds() {
        let img = RgbImage::new(4000, 2000);
        let t = thumbnail(&img, 400);
        assert_eq!(t.dimensions(), (400, 200));
        let c = crop_around(&img, &BBox::new(3990.0, 1990.0, 20.0, 20.0), 1.0, 100, 300);
        assert!(c.width() <= 300 && c.height() <= 300 && c.width() >= 1);
    }

    #[test]
    fn floor_analysis_colours_segments_by_group() {
        let img = RgbImage::from_pixel(400, 300, Rgb([0, 0, 0]));
        let segs = vec![
            (Point::new(10.0, 200.0), Point::new(200.0, 200.0), Some(0)),
            (Point::new(50.0, 20.0), Point::new(50.0, 180.0), Some(1)),
            (Point::new(300.0, 20.0), Point::new(380.0, 100.0), None),
        ];
        let out = draw_floor_analysis(&img, &segs, &[]);
        for g in [Some(0), Some(1), None] {
            assert!(count(&out, group_color(g)) > 30, "group {g:?}");
        }
    }
}
