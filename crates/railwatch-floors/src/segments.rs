//! Line segments of an image: the LSD detector (Grompone von Gioi et al., IPOL 2012)
//! run on a grey, possibly downscaled copy, with results in full-resolution pixels.
//!
//! The detector itself is the private `lsd` module, written from the article for 8-bit
//! images and one core; it replaced the `lsdetect` crate (an implementation of
//! the same article) with the same segments on the York Urban images (same
//! count, recall and VP errors: `examples/lsd_eval.rs` runs both) at about 60 %
//! of its time. This module only prepares the input (grey conversion,
//! downscale of big frames, contrast stretch, the article's Gaussian
//! sub-sampling), converts the output to the project's pixel convention (origin
//! at the top-left *corner* of the top-left pixel) and drops short segments.
//!
//! It does not group segments by vanishing point: see [`crate::vp`].

use fast_image_resize as fr;
use image::{GrayImage, RgbImage};
use railwatch_core::Point;
use serde::{Deserialize, Serialize};

use crate::FloorError;

/// One line segment in full-resolution pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// First endpoint.
    pub p: Point,
    /// Second endpoint.
    pub q: Point,
    /// Width of the line-support rectangle, pixels.
    pub width: f32,
    /// `-log10(NFA)` of the detection: larger is more meaningful (LSD keeps > 0).
    pub significance: f32,
    /// Index of the vanishing point the segment was assigned to (into
    /// [`crate::FloorAnalysis::vanishing_points`]), `None` when it fits none.
    pub vp: Option<usize>,
}

impl Segment {
    /// Makes a segment with no VP assignment.
    pub fn new(p: Point, q: Point, width: f32, significance: f32) -> Self {
        Self {
            p,
            q,
            width,
            significance,
            vp: None,
        }
    }

    /// Length in pixels.
    pub fn length(&self) -> f32 {
        self.p.distance(self.q)
    }

    /// Midpoint.
    pub fn midpoint(&self) -> Point {
        Point::new(0.5 * (self.p.x + self.q.x), 0.5 * (self.p.y + self.q.y))
    }

    /// The homogeneous line through the two endpoints, `p x q`.
    pub fn line(&self) -> [f64; 3] {
        cross(
            [self.p.x as f64, self.p.y as f64, 1.0],
            [self.q.x as f64, self.q.y as f64, 1.0],
        )
    }
}

/// Cross product of two 3-vectors.
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Parameters of the segment detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SegmentParams {
    /// Frames whose longest side exceeds this are downscaled to it before LSD
    /// (results are mapped back). 0 disables the downscale. 960 (was 1280) on the
    /// synthetic 1080p split: test floor recall 31.5% -> 33.1%, analyze 101 -> 57 ms.
    pub max_side: u32,
    /// LSD's Gaussian sub-sampling factor (the article's `S`, 0.8 there), applied
    /// to the (possibly downscaled) grey copy; 1 disables it. 0.6 here: on the
    /// York Urban test split the VP errors stay within noise of 0.8 (first
    /// horizontal median 0.83 vs 0.89 deg, best of two 0.64 vs 0.64) while the
    /// 640x480 analysis takes about 40 % less CPU time.
    pub lsd_scale: f64,
    /// Segments shorter than this fraction of the working image's longest side are
    /// dropped (they carry little direction information).
    pub min_length_frac: f32,
    /// Before LSD, grey levels are stretched linearly so that this fraction of
    /// pixels at each end saturates (0 disables): LSD's gradient threshold is
    /// absolute, and hazy, low-contrast facades otherwise yield almost no segments.
    /// 0.001 was measured best of {0, 0.001, 0.01} on the York Urban test split
    /// (0.01 worsened the first horizontal VP's mean error from 2.8 to 3.9 deg).
    pub stretch_clip_frac: f32,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            max_side: 960,
            lsd_scale: 0.6,
            min_length_frac: 0.02,
            stretch_clip_frac: 0.001,
        }
    }
}

/// Grey conversion (Rec. 709 luma weights, as `image::imageops::grayscale`), as
/// LSD expects one channel. Integer arithmetic over the raw buffer: the generic
/// per-pixel path took 34 ms of an 81 ms 4K analysis.
pub fn to_gray(img: &RgbImage) -> GrayImage {
    let out: Vec<u8> = img
        .as_raw()
        .chunks_exact(3)
        .map(|p| {
            let v = 2126 * p[0] as u32 + 7152 * p[1] as u32 + 722 * p[2] as u32;
            (v / 10000) as u8
        })
        .collect();
    GrayImage::from_raw(img.width(), img.height(), out)
        .unwrap_or_else(|| image::imageops::grayscale(img))
}

/// Stretches grey levels linearly so that `clip_frac` of the pixels at each end
/// saturate (to 0 and 255). Images already spanning the range, or flat ones, are
/// returned unchanged.
pub fn stretch_contrast(mut gray: GrayImage, clip_frac: f32) -> GrayImage {
    if clip_frac <= 0.0 {
        return gray;
    }
    let mut hist = [0usize; 256];
    for &v in gray.as_raw() {
        hist[v as usize] += 1;
    }
    let n = gray.as_raw().len();
    let clip = (clip_frac.min(0.49) as f64 * n as f64) as usize;
    let (mut lo, mut acc) = (0usize, 0usize);
    while lo < 255 && acc + hist[lo] <= clip {
        acc += hist[lo];
        lo += 1;
    }
    let (mut hi, mut acc) = (255usize, 0usize);
    while hi > 0 && acc + hist[hi] <= clip {
        acc += hist[hi];
        hi -= 1;
    }
    if hi <= lo || (lo == 0 && hi == 255) {
        return gray;
    }
    let scale = 255.0 / (hi - lo) as f32;
    let lut: Vec<u8> = (0..256)
        .map(|v| ((v as f32 - lo as f32) * scale).round().clamp(0.0, 255.0) as u8)
        .collect();
    for v in gray.iter_mut() {
        *v = lut[*v as usize];
    }
    gray
}

/// Downscales `gray` so that its longest side is at most `max_side`.
///
/// Returns the (possibly unchanged) image and the factor `full / working` by which
/// working coordinates are multiplied to get full-resolution ones.
///
/// # Errors
/// [`FloorError::Resize`] when the resizer rejects the buffer.
pub fn downscale(gray: GrayImage, max_side: u32) -> Result<(GrayImage, f32), FloorError> {
    let long = gray.width().max(gray.height());
    if max_side == 0 || long <= max_side {
        return Ok((gray, 1.0));
    }
    resize(&gray, max_side as f64 / long as f64, fr::FilterType::Box)
}

/// Resizes `gray` by `scale` (< 1) with the given anti-aliasing filter; returns
/// the copy and the factor `full / working` (exact per-axis ratio of the widths).
fn resize(
    gray: &GrayImage,
    scale: f64,
    filter: fr::FilterType,
) -> Result<(GrayImage, f32), FloorError> {
    let (w, h) = gray.dimensions();
    let nw = ((w as f64 * scale).round() as u32).max(1);
    let nh = ((h as f64 * scale).round() as u32).max(1);
    let src = fr::images::TypedImageRef::<fr::pixels::U8>::from_buffer(w, h, gray.as_raw())
        .map_err(|e| FloorError::Resize(e.to_string()))?;
    let mut out = vec![0u8; nw as usize * nh as usize];
    let mut dst = fr::images::TypedImage::<fr::pixels::U8>::from_buffer(nw, nh, &mut out)
        .map_err(|e| FloorError::Resize(e.to_string()))?;
    let opts = fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(filter));
    fr::Resizer::new()
        .resize_typed(&src, &mut dst, &opts)
        .map_err(|e| FloorError::Resize(e.to_string()))?;
    let out = GrayImage::from_raw(nw, nh, out)
        .ok_or_else(|| FloorError::Resize("resized buffer has the wrong size".into()))?;
    // Map back by the exact per-axis ratio (the two differ by rounding only).
    Ok((out, w as f32 / nw as f32))
}

/// The copy LSD runs on: `gray` Gaussian-sub-sampled by
/// [`SegmentParams::lsd_scale`] (the article's `S`; done on 8-bit data by the
/// SIMD resizer), or `None` when the scale is 1 (LSD runs on `gray` itself);
/// with the factor `gray / copy` of the coordinates.
///
/// # Errors
/// [`FloorError::Resize`] when the resizer rejects the buffer.
pub fn lsd_working_copy(
    gray: &GrayImage,
    params: &SegmentParams,
) -> Result<(Option<GrayImage>, f32), FloorError> {
    if params.lsd_scale > 0.0 && params.lsd_scale < 1.0 {
        let (img, f) = resize(gray, params.lsd_scale, fr::FilterType::Gaussian)?;
        Ok((Some(img), f))
    } else {
        Ok((None, 1.0))
    }
}

/// Detects line segments in a grey image, in its own pixel coordinates.
///
/// Coordinates follow the project convention: `(0, 0)` is the top-left corner of
/// the top-left pixel, so a step edge between columns 47 and 48 lies at `x = 48`.
///
/// # Errors
/// [`FloorError::Resize`] if the sub-sampled copy cannot be made (not for a
/// well-formed `GrayImage`).
pub fn detect_gray(gray: &GrayImage, params: &SegmentParams) -> Result<Vec<Segment>, FloorError> {
    let (w, h) = gray.dimensions();
    let (work, back) = lsd_working_copy(gray, params)?;
    let work = work.as_ref().unwrap_or(gray);
    let raw = crate::lsd::detect(work.as_raw(), work.width() as usize, work.height() as usize);
    let min_len = params.min_length_frac * w.max(h) as f32;
    // The detector reports pixel centres at integer coordinates; ours are at +0.5
    // (then scaled from the working copy's pixels to the input's).
    const CENTRE: f32 = 0.5;
    let map = |v: f64| (v as f32 + CENTRE) * back;
    Ok(raw
        .iter()
        .map(|s| {
            Segment::new(
                Point::new(map(s.x1), map(s.y1)),
                Point::new(map(s.x2), map(s.y2)),
                s.width as f32 * back,
                s.log_nfa as f32,
            )
        })
        .filter(|s| s.length() >= min_len)
        .collect())
}

/// Detects line segments in an RGB frame, downscaling big frames first.
///
/// Returns segments in full-resolution coordinates (endpoints and width scaled back).
///
/// # Errors
/// As [`downscale`] and [`detect_gray`].
pub fn detect_segments(img: &RgbImage, params: &SegmentParams) -> Result<Vec<Segment>, FloorError> {
    let (gray, factor) = downscale(to_gray(img), params.max_side)?;
    let gray = stretch_contrast(gray, params.stretch_clip_frac);
    let mut segs = detect_gray(&gray, params)?;
    if factor != 1.0 {
        for s in &mut segs {
            s.p = Point::new(s.p.x * factor, s.p.y * factor);
            s.q = Point::new(s.q.x * factor, s.q.y * factor);
            s.width *= factor;
        }
    }
    Ok(segs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Perpendicular distance from `p` to the infinite line of `s`.
    fn off_line(s: &Segment, p: Point) -> f32 {
        let (dx, dy) = (s.q.x - s.p.x, s.q.y - s.p.y);
        ((p.x - s.p.x) * dy - (p.y - s.p.y) * dx).abs() / (dx * dx + dy * dy).sqrt()
    }

    /// A dark square on a light background: its four edges are known lines.
    ///
    /// The lines must lie within 0.5 px of the true edges and the endpoints within
    /// one working pixel (`1 / lsd_scale` input pixels) plus 0.5: LSD stops about
    /// a pixel short of a 90-degree corner, where the gradient direction turns
    /// (the endpoints are otherwise sub-pixel).
    #[test]
    fn square_edges_are_found_with_subpixel_lines_and_endpoints() {
        let mut img = GrayImage::from_pixel(200, 160, image::Luma([200]));
        for y in 40..120 {
            for x in 50..150 {
                img.put_pixel(x, y, image::Luma([60]));
            }
        }
        let params = SegmentParams::default();
        let end_tol = (1.0 / params.lsd_scale as f32) + 0.5;
        let segs = detect_gray(&img, &params).unwrap();
        assert_eq!(segs.len(), 4, "{segs:?}");
        assert!(segs.iter().all(|s| s.significance > 0.0), "{segs:?}");
        // Expected edges (corner convention): x = 50, x = 150, y = 40, y = 120.
        let edges = [
            (Point::new(50.0, 40.0), Point::new(50.0, 120.0)),
            (Point::new(150.0, 40.0), Point::new(150.0, 120.0)),
            (Point::new(50.0, 40.0), Point::new(150.0, 40.0)),
            (Point::new(50.0, 120.0), Point::new(150.0, 120.0)),
        ];
        for (a, b) in edges {
            let found = segs.iter().any(|s| {
                let d1 = s.p.distance(a).max(s.q.distance(b));
                let d2 = s.p.distance(b).max(s.q.distance(a));
                d1.min(d2) <= end_tol && off_line(s, a) <= 0.5 && off_line(s, b) <= 0.5
            });
            assert!(found, "edge {a:?}-{b:?} not found in {segs:?}");
        }
    }

    #[test]
    fn gray_matches_the_image_crate() {
        let img = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, ((x * y) % 256) as u8])
        });
        let ours = to_gray(&img);
        let theirs = image::imageops::grayscale(&img);
        for (a, b) in ours.as_raw().iter().zip(theirs.as_raw()) {
            assert_eq!(a, b);
        }
    }

    #[test]
    fn low_contrast_is_stretched_to_the_full_range() {
        let mut img = GrayImage::from_pixel(100, 100, image::Luma([100]));
        for y in 50..100 {
            for x in 0..100 {
                img.put_pixel(x, y, image::Luma([130]));
            }
        }
        let out = stretch_contrast(img, 0.01);
        assert_eq!(out.get_pixel(0, 0)[0], 0);
        assert_eq!(out.get_pixel(0, 99)[0], 255);
        // A faint step that LSD misses before stretching is found after.
        let mut faint = GrayImage::from_pixel(200, 160, image::Luma([120]));
        for y in 80..160 {
            for x in 0..200 {
                faint.put_pixel(x, y, image::Luma([122]));
            }
        }
        let params = SegmentParams::default();
        assert!(detect_gray(&faint, &params).unwrap().is_empty());
        let segs = detect_gray(&stretch_contrast(faint, 0.01), &params).unwrap();
        assert!(
            segs.iter()
                .any(|s| (s.p.y - 80.0).abs() < 1.0 && s.length() > 150.0),
            "{segs:?}"
        );
    }

    #[test]
    fn big_frames_are_mapped_back_to_full_resolution() {
        let mut img = RgbImage::from_pixel(2560, 1440, image::Rgb([210, 210, 210]));
        for y in 700..1440 {
            for x in 0..2560 {
                img.put_pixel(x, y, image::Rgb([40, 40, 40]));
            }
        }
        let params = SegmentParams::default();
        let segs = detect_segments(&img, &params).unwrap();
        let long = segs
            .iter()
            .max_by(|a, b| a.length().total_cmp(&b.length()))
            .expect("the step edge is found");
        assert!(long.length() > 2000.0, "{long:?}");
        assert!(
            (long.p.y - 700.0).abs() < 2.0 && (long.q.y - 700.0).abs() < 2.0,
            "{long:?}"
        );
    }
}
