//! Full-resolution refinement of a floor line: segments come from a downscaled
//! copy (up to ~3 full-resolution pixels per working pixel at 1080p), so a merged
//! line can sit a few pixels off the edge it stands for, or on the wrong edge of a
//! slab face (a band a few pixels tall bounded by two parallel edges).
//!
//! [`refine_line`] reads a thin strip of the full-resolution image around the
//! line, builds the vertical luma-gradient profile across it (per chunk of
//! columns and summed over the line), snaps to the strongest edge within the
//! search half-height, re-fits offset and slope to the per-chunk edge
//! positions, and reports the parallel edges that may be the slab's front top
//! edge (where posts stand; the caller keeps them as lines of their own): the
//! upper edge of the face band when the
//! found edge is its lower one, and the lower edge of a thin band (a toe board,
//! the strip of slab top seen from above) when the found edge is its top.
//!
//! Steep lines (more than 45 degrees from the image horizontal) are refined
//! on the horizontal profile instead (the same steps in the transposed image),
//! without band edges. It does not find lines (see [`crate::floors`]).

use image::RgbImage;
use railwatch_core::{FloorLine, Point};
use serde::{Deserialize, Serialize};

/// Parameters of [`refine_line`]; pixel sizes are at 1080p (scaled with the
/// image's longest side over 1920).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineParams {
    /// The edge is searched within this vertical distance of the merged line,
    /// pixels at 1080p; 0 disables the refinement.
    pub search_px: f32,
    /// A parallel edge at most this far above the found edge is taken as the
    /// upper boundary of the same slab face (pixels at 1080p; 0 disables).
    pub band_px: f32,
    /// ... when its gradient is at least this fraction of the found edge's.
    pub band_min_ratio: f32,
    /// When the found edge is brighter below (the top of a band), the nearest
    /// parallel edge at most this far below it (pixels at 1080p; 0 disables)
    /// is added as a line of its own: the lower edge of a thin band on the
    /// slab (a toe board, 0.15 m, or the strip of the slab's top surface seen
    /// from above), which is the slab's front top edge. 8 (was 0; 6 gives
    /// the same), with `FloorLineParams::max_floors` 80 for the added lines:
    /// synthetic non-ignored floors found (12 + 12 scenes) train 82 -> 82 of
    /// 100 (one gained, one corner fragment lost to a neighbour's added line),
    /// test 78 -> 80 of 110 (two lines on a toe board's top, 3-5 px above
    /// the label, now within 1 px); the fitted filter tolerance stays 0.23 box
    /// heights, test posts kept 93.2 -> 93.8 %, decoys removed 44.8 -> 44.6 %.
    /// Real drone frames: 7 % more lines, the same ledges; the SVM's real
    /// detections on d1080 lose 0 of 393 true and 3 of 119 false positives,
    /// as before. With `max_floors` 64 the added lines crowd others out
    /// (tolerance 0.35, decoys removed 36 %). Model files written before the
    /// field existed read as 0, so that they find the floors they found.
    #[serde(default)]
    pub lower_px: f32,
    /// ... when its gradient is at least this fraction of the found edge's
    /// (0.25, as `band_min_ratio`; 0.15: train 83, test 80; 0.4: train 82,
    /// test 79).
    pub lower_min_ratio: f32,
    /// Columns sampled every this many pixels at 1080p (at least 2 px, and at
    /// most 256 columns per line).
    pub column_step_px: f32,
    /// Columns per chunk for the slope re-fit.
    pub chunk_columns: usize,
    /// Lines steeper than 45 degrees are refined too, on the horizontal
    /// profile (in the transposed image), snap and re-fit only: no band edges.
    /// On (was off: steep lines were left as merged at the working scale):
    /// synthetic non-ignored floors found, 36 training-split scenes 240 -> 246
    /// of 334 (all six gained are steep side-facade lines, now 0.6-3.0 px off
    /// instead of 3.9-15.9; none lost), the 12 test scenes 80 -> 80 of 110
    /// (their steep lines have no candidate to refine); filter tolerance fitted
    /// on 12 training scenes 0.23 -> 0.25 box heights, test posts kept 93.8 ->
    /// 94.4 %, decoys removed 44.6 -> 42.8 % (fitted on 36: 0.52 -> 0.52,
    /// 97.6 % and 24.9 -> 25.1 %). Real drone frames: the same lines but one.
    /// One core, divan medians at load 4: 640x480 10.2 -> 10.6 ms, 3840x2160
    /// 35.4 -> 37.6 ms. Model files written before the field existed read
    /// as off.
    #[serde(default)]
    pub steep: bool,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            search_px: 6.0,
            band_px: 20.0,
            band_min_ratio: 0.25,
            lower_px: 8.0,
            lower_min_ratio: 0.25,
            column_step_px: 2.0,
            chunk_columns: 24,
            steep: true,
        }
    }
}

/// At most this many columns are read per line (the profile is an average:
/// more add time, not precision).
const MAX_COLUMNS: usize = 256;

/// Profile bins per pixel.
const BINS_PER_PX: f32 = 2.0;

/// Rec. 601 luma of pixel `(x, y)` (in the image), times 1000.
#[inline]
fn luma(raw: &[u8], w: u32, x: u32, y: u32) -> f32 {
    let i = 3 * (y as usize * w as usize + x as usize);
    match raw.get(i..i + 3) {
        Some(p) => (299 * p[0] as u32 + 587 * p[1] as u32 + 114 * p[2] as u32) as f32,
        None => 0.0,
    }
}

/// Local maxima of `|g|` (strict on the right) as `(bin, signed value)`.
fn peaks(g: &[f32]) -> Vec<(usize, f32)> {
    (1..g.len().saturating_sub(1))
        .filter(|&i| {
            let a = g[i].abs();
            a > 0.0 && a >= g[i - 1].abs() && a > g[i + 1].abs()
        })
        .map(|i| (i, g[i]))
        .collect()
}

/// Sub-bin position of the extremum at `i` (parabola through its neighbours).
fn subbin(g: &[f32], i: usize) -> f32 {
    if i == 0 || i + 1 >= g.len() {
        return i as f32;
    }
    let (l, c, r) = (g[i - 1].abs(), g[i].abs(), g[i + 1].abs());
    let den = l - 2.0 * c + r;
    if den < 0.0 {
        i as f32 + (0.5 * (l - r) / den).clamp(-0.5, 0.5)
    } else {
        i as f32
    }
}

/// What [`refine_line`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// The line on the strongest edge near the input line.
    pub line: FloorLine,
    /// The upper edge of the face band whose edge `line` is, when found.
    pub upper: Option<FloorLine>,
    /// The lower edge of a thin band whose top edge `line` is, when found
    /// ([`RefineParams::lower_px`]).
    pub lower: Option<FloorLine>,
}

/// Refines `line` on the full-resolution image (see the module docs); `None`
/// when it cannot be refined (steep, outside the image, no edge in reach), in
/// which case the caller keeps the line as it is.
pub fn refine_line(img: &RgbImage, line: &FloorLine, p: &RefineParams) -> Option<Refined> {
    let (dx, dy) = (line.p2.x - line.p1.x, line.p2.y - line.p1.y);
    if dy.abs() <= dx.abs() || !p.steep {
        return refine_oriented(img, line, p, false);
    }
    // A steep line: the same in the transposed image (x and y swapped), where
    // it is flat; only the snap and re-fit, no band edges (their side of the
    // line is not "above" there).
    let swap = |q: Point| Point::new(q.y, q.x);
    let t = FloorLine::new(swap(line.p1), swap(line.p2), line.support);
    let pt = RefineParams {
        band_px: 0.0,
        lower_px: 0.0,
        ..p.clone()
    };
    let r = refine_oriented(img, &t, &pt, true)?;
    Some(Refined {
        line: FloorLine::new(swap(r.line.p1), swap(r.line.p2), line.support),
        upper: None,
        lower: None,
    })
}

/// [`refine_line`] on the image or, `transposed`, on its transpose (`line`
/// then in swapped coordinates).
fn refine_oriented(
    img: &RgbImage,
    line: &FloorLine,
    p: &RefineParams,
    transposed: bool,
) -> Option<Refined> {
    let (iw, ih) = img.dimensions();
    let (w, h) = if transposed { (ih, iw) } else { (iw, ih) };
    let scale = w.max(h) as f32 / 1920.0;
    let search = p.search_px * scale;
    if search.is_nan() || search < 1.0 || w < 2 || h < 3 {
        return None;
    }
    let band = (p.band_px * scale).max(0.0);
    let (a, b) = (line.p1, line.p2);
    let dx = b.x - a.x;
    let dy = b.y - a.y;
    if !(dx > 1.0 && dy.abs() <= dx) {
        return None;
    }
    let slope = dy / dx;
    let y_of = |x: f32| a.y + slope * (x - a.x);
    let reach = (search + band).ceil() + 1.0;
    let nbins = (2.0 * reach * BINS_PER_PX) as usize + 1;
    let x0 = a.x.max(0.0);
    let x1 = b.x.min(w as f32 - 1.0);
    if x1 <= x0 {
        return None;
    }
    let step = (p.column_step_px * scale)
        .max(2.0)
        .max((x1 - x0) / MAX_COLUMNS as f32);
    let ncols = ((x1 - x0) / step).floor() as usize + 1;
    let chunk = p.chunk_columns.max(1);
    let nchunks = ncols.div_ceil(chunk);
    // Per-chunk gradient profiles (positive: brighter below) and their centres.
    let mut prof = vec![0.0f32; nchunks * nbins];
    let mut centres = vec![0.0f64; nchunks];
    let mut counts = vec![0usize; nchunks];
    let r = reach as i32;
    let raw = img.as_raw();
    let mut col = Vec::with_capacity(2 * r as usize + 2);
    for j in 0..ncols {
        let x = x0 + j as f32 * step;
        let xi = x as u32;
        let yl = y_of(x + 0.5);
        let r0 = yl.floor() as i32;
        let (lo, hi) = (r0 - r - 1, r0 + r);
        if lo < 0 || hi >= h as i32 {
            continue;
        }
        col.clear();
        if transposed {
            col.extend((lo..=hi).map(|y| luma(raw, iw, y as u32, xi)));
        } else {
            col.extend((lo..=hi).map(|y| luma(raw, iw, xi, y as u32)));
        }
        let c = j / chunk;
        let pc = &mut prof[c * nbins..(c + 1) * nbins];
        for (k, pair) in col.windows(2).enumerate() {
            // The edge between rows lo + k and lo + k + 1 lies at y = lo + k + 1.
            let e = (lo + k as i32 + 1) as f32 - yl;
            let pos = (e + reach) * BINS_PER_PX;
            if pos < 0.0 {
                continue;
            }
            let i = pos.floor() as usize;
            if i + 1 >= nbins {
                continue;
            }
            let f = pos - i as f32;
            let g = pair[1] - pair[0];
            pc[i] += g * (1.0 - f);
            pc[i + 1] += g * f;
        }
        centres[c] += (x + 0.5) as f64;
        counts[c] += 1;
    }
    let mut total = vec![0.0f32; nbins];
    for c in 0..nchunks {
        for (t, v) in total.iter_mut().zip(&prof[c * nbins..(c + 1) * nbins]) {
            *t += v;
        }
    }
    let off_of = |bin: f32| bin / BINS_PER_PX - reach;
    let pk = peaks(&total);
    // The strongest edge within the search half-height.
    let &(main_bin, main_val) = pk
        .iter()
        .filter(|(i, _)| off_of(*i as f32).abs() <= search)
        .max_by(|x, y| x.1.abs().total_cmp(&y.1.abs()))?;
    let main = fit_edge(
        &prof,
        &centres,
        &counts,
        nbins,
        reach,
        subbin(&total, main_bin),
        main_val.signum(),
        x0,
        x1,
    )?;
    let mut upper = None;
    if band > 0.0 {
        // The nearest strong edge above within the band: the face's upper edge.
        let main_off = off_of(main_bin as f32);
        let min_gap = 1.5;
        if let Some(&(ub, uv)) = pk
            .iter()
            .filter(|(i, v)| {
                let d = main_off - off_of(*i as f32);
                d >= min_gap && d <= band && v.abs() >= p.band_min_ratio * main_val.abs()
            })
            .max_by(|x, y| x.0.cmp(&y.0))
        {
            upper = fit_edge(
                &prof,
                &centres,
                &counts,
                nbins,
                reach,
                subbin(&total, ub),
                uv.signum(),
                x0,
                x1,
            );
        }
    }
    let mut lower = None;
    let lower_px = (p.lower_px * scale).min(reach - 1.0);
    if lower_px > 0.0 && main_val > 0.0 {
        let main_off = off_of(main_bin as f32);
        if let Some(&(lb, lv)) = pk
            .iter()
            .filter(|(i, v)| {
                let d = off_of(*i as f32) - main_off;
                d >= 1.5 && d <= lower_px && v.abs() >= p.lower_min_ratio * main_val.abs()
            })
            .min_by(|x, y| x.0.cmp(&y.0))
        {
            lower = fit_edge(
                &prof,
                &centres,
                &counts,
                nbins,
                reach,
                subbin(&total, lb),
                lv.signum(),
                x0,
                x1,
            );
        }
    }
    let make = |(c0, c1, xm): (f64, f64, f64)| {
        let off_at = |x: f32| (c0 + c1 * (x as f64 - xm)) as f32;
        let p1 = Point::new(a.x, y_of(a.x) + off_at(a.x));
        let p2 = Point::new(b.x, y_of(b.x) + off_at(b.x));
        FloorLine::new(p1, p2, line.support)
    };
    Some(Refined {
        line: make(main),
        upper: upper.map(make),
        lower: lower.map(make),
    })
}

/// Fits the offset (and its slope along x) of the edge of polarity `sign` near
/// profile bin `target_bin`, from the per-chunk profiles: `(c0, c1, xm)` with
/// offset(x) = `c0 + c1 (x - xm)`.
#[allow(clippy::too_many_arguments)]
fn fit_edge(
    prof: &[f32],
    centres: &[f64],
    counts: &[usize],
    nbins: usize,
    reach: f32,
    target_bin: f32,
    sign: f32,
    x0: f32,
    x1: f32,
) -> Option<(f64, f64, f64)> {
    let off_of = |bin: f32| bin / BINS_PER_PX - reach;
    let nchunks = counts.len();
    let target_off = off_of(target_bin);
    // Per-chunk edge positions near the target (same polarity).
    let win = (1.5 * BINS_PER_PX) as isize;
    let mut obs: Vec<(f64, f64, f64)> = Vec::new(); // (x, offset, weight)
    for c in 0..nchunks {
        if counts[c] == 0 {
            continue;
        }
        let pc = &prof[c * nbins..(c + 1) * nbins];
        let tb = target_bin.round() as isize;
        let best = (tb - win..=tb + win)
            .filter(|&i| i >= 1 && (i as usize) + 1 < nbins)
            .map(|i| i as usize)
            .max_by(|&x, &y| (sign * pc[x]).total_cmp(&(sign * pc[y])));
        let Some(bi) = best else { continue };
        let v = sign * pc[bi];
        if v <= 0.0 {
            continue;
        }
        let cx = centres[c] / counts[c] as f64;
        obs.push((cx, off_of(subbin(pc, bi)) as f64, v as f64));
    }
    let (mut c0, mut c1, xm) = (target_off as f64, 0.0f64, 0.5 * (x0 + x1 + 1.0) as f64);
    if obs.len() >= 3 {
        for round in 0..2 {
            let use_: Vec<&(f64, f64, f64)> = obs
                .iter()
                .filter(|o| round == 0 || (o.1 - (c0 + c1 * (o.0 - xm))).abs() <= 1.0)
                .collect();
            let sw: f64 = use_.iter().map(|o| o.2).sum();
            if sw <= 0.0 || use_.len() < 3 {
                break;
            }
            let mx = use_.iter().map(|o| o.2 * (o.0 - xm)).sum::<f64>() / sw;
            let my = use_.iter().map(|o| o.2 * o.1).sum::<f64>() / sw;
            let sxx: f64 = use_.iter().map(|o| o.2 * (o.0 - xm - mx).powi(2)).sum();
            let sxy: f64 = use_
                .iter()
                .map(|o| o.2 * (o.0 - xm - mx) * (o.1 - my))
                .sum();
            c1 = if sxx > 1e-9 { sxy / sxx } else { 0.0 };
            c0 = my - c1 * mx;
        }
    }
    (c0.is_finite() && c1.is_finite()).then_some((c0, c1, xm))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_files_from_before_the_lower_edge_and_steep_lines_keep_them_off() {
        let old: RefineParams = serde_json::from_str(r#"{"search_px": 6.0}"#).unwrap();
        assert_eq!((old.lower_px, old.steep), (0.0, false));
        assert_eq!(old.band_px, RefineParams::default().band_px);
        let new = RefineParams::default();
        assert!(new.lower_px > 0.0 && new.steep);
        let back: RefineParams =
            serde_json::from_str(&serde_json::to_string(&new).unwrap()).unwrap();
        assert_eq!(back, new);
    }

    /// A bright face `h` pixels tall from `y = top + tilt x` on a dark facade.
    fn face(top: f32, h: f32, tilt: f32) -> RgbImage {
        RgbImage::from_fn(640, 480, |x, y| {
            let t = top + tilt * x as f32;
            let yc = y as f32 + 0.5;
            if yc >= t && yc < t + h {
                image::Rgb([200, 200, 200])
            } else {
                image::Rgb([60, 60, 60])
            }
        })
    }

    #[test]
    fn a_line_a_few_pixels_off_snaps_to_the_edge() {
        let img = face(200.0, 30.0, 0.01);
        // The top edge lies at y = 200 + 0.01 x; the merged line is 2 px low.
        let l = FloorLine::new(Point::new(20.0, 202.2), Point::new(620.0, 208.2), 1.0);
        let p = RefineParams {
            search_px: 12.0,
            ..RefineParams::default()
        };
        let r = refine_line(&img, &l, &p).unwrap().line;
        for x in [20.0, 320.0, 620.0] {
            let y = r.y_at(x).unwrap();
            assert!((y - (200.0 + 0.01 * x)).abs() < 0.6, "{x} {y} {r:?}");
        }
    }

    #[test]
    fn the_upper_edge_of_a_thin_face_is_found_from_its_lower_edge() {
        let img = face(200.0, 6.0, 0.0);
        let l = FloorLine::new(Point::new(20.0, 206.5), Point::new(620.0, 206.5), 1.0);
        let plain = RefineParams {
            search_px: 12.0,
            band_px: 0.0,
            ..RefineParams::default()
        };
        let r = refine_line(&img, &l, &plain).unwrap();
        assert!((r.line.y_at(300.0).unwrap() - 206.0).abs() < 0.6, "{r:?}");
        assert!(r.upper.is_none());
        let band = RefineParams {
            band_px: 30.0,
            ..plain
        };
        let r = refine_line(&img, &l, &band).unwrap();
        assert!((r.line.y_at(300.0).unwrap() - 206.0).abs() < 0.6, "{r:?}");
        let up = r.upper.expect("the face's upper edge");
        assert!((up.y_at(300.0).unwrap() - 200.0).abs() < 0.6, "{r:?}");
    }

    #[test]
    fn the_lower_edge_of_a_thin_band_is_found_from_its_top_edge() {
        // Dark interior, a bright toe board 5 px tall from y = 200, a grey slab
        // face 10 px tall below it, dark below (1920 px wide: sizes are at 1080p).
        let img = RgbImage::from_fn(1920, 400, |_, y| match y {
            200..=204 => image::Rgb([200, 200, 200]),
            205..=214 => image::Rgb([140, 140, 140]),
            _ => image::Rgb([40, 40, 40]),
        });
        let l = FloorLine::new(Point::new(20.0, 200.5), Point::new(1900.0, 200.5), 1.0);
        let p = RefineParams {
            lower_px: 8.0,
            ..RefineParams::default()
        };
        let r = refine_line(&img, &l, &p).unwrap();
        assert!((r.line.y_at(300.0).unwrap() - 200.0).abs() < 0.6, "{r:?}");
        let low = r.lower.expect("the board's lower edge");
        assert!((low.y_at(300.0).unwrap() - 205.0).abs() < 0.6, "{r:?}");
        // Disabled, or from the face's lower edge (brighter above): none.
        let off = RefineParams {
            lower_px: 0.0,
            ..p.clone()
        };
        assert!(refine_line(&img, &l, &off).unwrap().lower.is_none());
        let l = FloorLine::new(Point::new(20.0, 214.5), Point::new(1900.0, 214.5), 1.0);
        let r = refine_line(&img, &l, &p).unwrap();
        assert!((r.line.y_at(300.0).unwrap() - 215.0).abs() < 0.6, "{r:?}");
        assert!(r.lower.is_none(), "{r:?}");
    }

    #[test]
    fn a_steep_line_snaps_on_the_horizontal_profile() {
        // A bright face right of x = 300 + 0.5 (y - 100): a line at 63 degrees.
        let img = RgbImage::from_fn(640, 480, |x, y| {
            if x as f32 + 0.5 >= 300.0 + 0.5 * (y as f32 + 0.5 - 100.0) {
                image::Rgb([200, 200, 200])
            } else {
                image::Rgb([60, 60, 60])
            }
        });
        let edge_x = |y: f32| 300.0 + 0.5 * (y - 100.0);
        // The merged line is 1.5 px right of the edge (3 px vertically).
        let l = FloorLine::new(
            Point::new(edge_x(100.0) + 1.5, 100.0),
            Point::new(edge_x(400.0) + 1.5, 400.0),
            1.0,
        );
        let r = refine_line(&img, &l, &RefineParams::default()).unwrap();
        assert!(r.upper.is_none() && r.lower.is_none());
        for y in [120.0, 250.0, 380.0] {
            let x = r.line.p1.x
                + (y - r.line.p1.y) * (r.line.p2.x - r.line.p1.x) / (r.line.p2.y - r.line.p1.y);
            assert!((x - edge_x(y)).abs() < 0.4, "{y} {x} {r:?}");
        }
        let off = RefineParams {
            steep: false,
            ..RefineParams::default()
        };
        assert!(refine_line(&img, &l, &off).is_none());
    }

    #[test]
    fn featureless_input_is_left_alone() {
        let img = RgbImage::from_pixel(640, 480, image::Rgb([90, 90, 90]));
        let l = FloorLine::new(Point::new(10.0, 200.0), Point::new(500.0, 220.0), 1.0);
        assert!(refine_line(&img, &l, &RefineParams::default()).is_none());
        let steep = FloorLine::new(Point::new(10.0, 0.0), Point::new(12.0, 40.0), 1.0);
        assert!(refine_line(&img, &steep, &RefineParams::default()).is_none());
    }
}
