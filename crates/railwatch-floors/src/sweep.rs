//! Floor-line candidates from the image itself, along the pencil of lines
//! through a horizontal vanishing point: segments come from a downscaled,
//! single-pass LSD whose gradient threshold misses faint slab edges (a dark or
//! hazy facade, an edge a few grey levels deep), although summed along the
//! line at full resolution such an edge stands out clearly.
//!
//! [`sweep`] cuts the image into vertical strips a few columns wide, and in
//! each strip sums the vertical luma steps of every sampled column into one
//! profile, each step placed at the height where the pencil line through it
//! crosses the strip's centre column (a shear along the pencil). A local
//! maximum of the profile's magnitude, at least `min_step` grey levels deep on
//! average, is an edge of the strip; edges of neighbouring strips on the same
//! pencil line and of the same polarity are linked into tracks, and a track is
//! a line through its strips' edge points (least squares), its coverage the
//! strips' width.
//!
//! It handles lines within 45 degrees of the image horizontal; it does not
//! rank or refine the lines (see [`crate::floors`]).

use image::RgbImage;
use railwatch_core::{FloorLine, Point};

/// Strip width, pixels at 1080p (scaled with the longest side).
const STRIP_PX: f32 = 16.0;
/// Columns sampled every this many pixels at 1080p (at least 2; at most a
/// quarter of the strip).
const COLUMN_STEP_PX: f32 = 4.0;
/// Profile bins per pixel.
const BINS_PER_PX: f32 = 2.0;
/// An edge joins a track when it lies within this many pixels (at the
/// strip) of the track's pencil line.
const LINK_PX: f32 = 1.5;
/// A line spans at least this many strips with an edge (at small images,
/// where strips are narrow, this is more than the coverage threshold asks).
const MIN_STRIPS: usize = 4;
/// A track survives this many strips without an edge (an occluding post or
/// tube) before it is closed.
const MAX_GAP_STRIPS: usize = 2;

/// The pencil being swept: a finite point `v`, or parallel lines along `d`.
#[derive(Debug, Clone, Copy)]
pub(crate) enum SweepPencil {
    /// Lines through the point.
    Point([f64; 2]),
    /// Lines with this direction (pointing right).
    Direction([f64; 2]),
}

impl SweepPencil {
    /// Height at column `to` of the pencil line through `(x, y)`, `None` when
    /// the line does not reach it (the VP lies between the columns).
    fn carry(&self, x: f64, y: f64, to: f64) -> Option<f64> {
        match *self {
            SweepPencil::Point(v) => {
                let (a, b) = (x - v[0], to - v[0]);
                (a * b > 0.0).then(|| v[1] + (y - v[1]) * b / a)
            }
            SweepPencil::Direction(d) => (d[0].abs() > 1e-9).then(|| y + (to - x) * d[1] / d[0]),
        }
    }
}

/// A line found by [`sweep`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct SweptLine {
    pub line: FloorLine,
    /// Width of the strips in which the edge was found, pixels.
    pub coverage: f32,
}

/// An edge being followed across strips.
struct Track {
    /// Height at the reference column (constant along a pencil line).
    u: f64,
    sign: f32,
    last: usize,
    /// Strip-centre points (x, y) and their weights.
    pts: Vec<(f64, f64, f64)>,
}

/// The image as the sweep reads it: the vertical luma steps of every sampled
/// column, computed once for all pencils.
pub(crate) struct Samples {
    w: u32,
    h: u32,
    /// Strip width and column step, pixels.
    strip: u32,
    step: u32,
    /// Rows sampled every this many pixels (1 up to 1080p, 2 at 4K: the
    /// refinement localises the edge, the sweep only has to find it).
    rstep: u32,
    /// Sampled columns.
    xs: Vec<u32>,
    /// `L(x, k r) - L(x, (k - 1) r)` (`r` the row step) for `k` from 1,
    /// row-major over `xs`.
    diff: Vec<f32>,
}

impl Samples {
    /// Samples `img` (Rec. 601 luma).
    pub(crate) fn new(img: &RgbImage) -> Self {
        let (w, h) = img.dimensions();
        let scale = w.max(h) as f32 / 1920.0;
        let strip = (STRIP_PX * scale).round().max(4.0) as u32;
        let step = (COLUMN_STEP_PX * scale).round().max(2.0) as u32;
        let strip = strip.max(4 * step);
        let rstep = (scale.floor() as u32).max(1);
        let xs: Vec<u32> = (0..w / strip.max(1))
            .flat_map(|s| (s * strip + step / 2..(s + 1) * strip).step_by(step as usize))
            .collect();
        let raw = img.as_raw();
        let row = |y: u32| &raw[3 * (y as usize * w as usize)..3 * ((y as usize + 1) * w as usize)];
        let luma = |r: &[u8], x: u32| -> f32 {
            let p = &r[3 * x as usize..3 * x as usize + 3];
            0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32
        };
        let mut diff = Vec::with_capacity(xs.len() * (h / rstep) as usize);
        let r0 = row(0);
        let mut prev: Vec<f32> = xs.iter().map(|&x| luma(r0, x)).collect();
        for y in (rstep..h).step_by(rstep as usize) {
            let r = row(y);
            for (p, &x) in prev.iter_mut().zip(&xs) {
                let v = luma(r, x);
                diff.push(v - *p);
                *p = v;
            }
        }
        Self {
            w,
            h,
            strip,
            step,
            rstep,
            xs,
            diff,
        }
    }
}

/// Lines of `pencil` found in `img` (sampled) whose edges step by at least
/// `min_step` grey levels (mean over a strip) in strips covering at least
/// `min_cov` pixels of width; see the module docs.
pub(crate) fn sweep(
    img: &Samples,
    pencil: SweepPencil,
    min_step: f32,
    min_cov: f32,
) -> Vec<SweptLine> {
    let (w, h, strip, step) = (img.w, img.h, img.strip, img.step);
    if w < 8 || h < 8 || min_step <= 0.0 || img.xs.is_empty() {
        return Vec::new();
    }
    let x_ref = 0.5 * w as f64;
    // Bins per pixel of height: two per sampled row.
    let bpp = BINS_PER_PX / img.rstep as f32;
    let nbins = ((h as f32 + 2.0) * bpp) as usize + 2;
    let nstrips = (w / strip) as usize;
    // Per sampled column: its index, strip and the linear map y -> y0 + k y
    // of heights (in bins) to the strip's centre column; strips where the
    // shear is not a small correction (the VP next to them) are left out.
    let mut cols: Vec<(usize, usize, f32, f32)> = Vec::new();
    let mut strip_ok = vec![true; nstrips];
    let mut c = 0;
    while c < img.xs.len() {
        let s = (img.xs[c] / strip) as usize;
        let xm = (s as u32 * strip) as f64 + 0.5 * strip as f64;
        let first = cols.len();
        while c < img.xs.len() && (img.xs[c] / strip) as usize == s {
            let xc = img.xs[c] as f64 + 0.5;
            match (pencil.carry(xc, 0.0, xm), pencil.carry(xc, 1.0, xm)) {
                (Some(y0), Some(y1)) if (0.5..=2.0).contains(&(y1 - y0)) => {
                    let b = bpp as f64;
                    cols.push((c, s * nbins, (y0 * b) as f32, ((y1 - y0) * b) as f32));
                }
                _ => strip_ok[s] = false,
            }
            c += 1;
        }
        if !strip_ok[s] {
            cols.truncate(first);
        }
    }
    let ncols = ((strip - step / 2).div_ceil(step)) as f32;
    // Profiles of all strips, row by row.
    let nc = img.xs.len();
    let mut prof = vec![0.0f32; nstrips * nbins];
    let r = img.rstep as f32;
    for (k, row) in img.diff.chunks_exact(nc).enumerate() {
        // Rows (k r) and ((k + 1) r): their step lies at height (k + 0.5) r + 0.5
        // (at y for a step between rows y - 1 and y).
        let yf = (k as f32 + 0.5) * r + 0.5;
        for &(ci, base, y0, kb) in &cols {
            let g = row[ci];
            let pos = y0 + kb * yf;
            // Negative or NaN: above the image.
            if pos.is_nan() || pos < 0.0 {
                continue;
            }
            let i = pos as usize;
            if i + 1 >= nbins {
                continue;
            }
            let f = pos - i as f32;
            prof[base + i] += g * (1.0 - f);
            prof[base + i + 1] += g * f;
        }
    }
    let mut tracks: Vec<Track> = Vec::new();
    let mut done: Vec<Track> = Vec::new();
    let mut sm = vec![0.0f32; nbins];
    let mut edges: Vec<(f64, f32)> = Vec::new();
    // Thresholds on the profile sums (the mean step times the columns).
    let min_sum = min_step * ncols.max(1.0);
    for s in 0..nstrips {
        let xm = (s as u32 * strip) as f64 + 0.5 * strip as f64;
        let pc = &prof[s * nbins..(s + 1) * nbins];
        edges.clear();
        if strip_ok[s] {
            // Summed over five bins (within a pixel either side: the step of
            // one pixel spreads over the strip's columns by the row
            // quantisation and the residual slope).
            for i in 2..nbins - 2 {
                sm[i] = pc[i - 2..=i + 2].iter().sum();
            }
            for i in 3..nbins - 3 {
                let a = sm[i].abs();
                if a >= min_sum && a >= sm[i - 1].abs() && a > sm[i + 1].abs() {
                    // Position: the centroid of the window (a plateau of
                    // the box sum is reported at its right end).
                    let sign = sm[i].signum();
                    let (mut m0, mut m1) = (0.0f32, 0.0f32);
                    for (j, &v) in pc.iter().enumerate().take(i + 3).skip(i - 2) {
                        let v = (sign * v).max(0.0);
                        m0 += v;
                        m1 += v * j as f32;
                    }
                    let c = if m0 > 0.0 { m1 / m0 } else { i as f32 };
                    edges.push((c as f64 / bpp as f64, sign));
                }
            }
        }
        // Link the strip's edges to the open tracks (nearest of the same sign,
        // one edge per track and strip); the open tracks sorted by `u`.
        tracks.sort_by(|a, b| a.u.total_cmp(&b.u));
        let mut born: Vec<Track> = Vec::new();
        for &(ym, sign) in &edges {
            let Some(u) = pencil.carry(xm, ym, x_ref) else {
                continue;
            };
            let tol = pencil
                .carry(xm, ym + LINK_PX as f64, x_ref)
                .map_or(f64::INFINITY, |v| (v - u).abs());
            let lo = tracks.partition_point(|t| t.u < u - tol);
            let best = tracks[lo..]
                .iter()
                .take_while(|t| t.u <= u + tol)
                .enumerate()
                .filter(|(_, t)| t.last < s && t.sign == sign)
                .min_by(|a, b| (a.1.u - u).abs().total_cmp(&(b.1.u - u).abs()))
                .map(|(t, _)| lo + t);
            match best {
                // The track's `u` is not updated: the order stays sorted.
                Some(t) => {
                    let tr = &mut tracks[t];
                    tr.last = s;
                    tr.pts.push((xm, ym, 1.0));
                }
                None => born.push(Track {
                    u,
                    sign,
                    last: s,
                    pts: vec![(xm, ym, 1.0)],
                }),
            }
        }
        tracks.extend(born);
        let (open, closed): (Vec<Track>, Vec<Track>) = tracks
            .into_iter()
            .partition(|t| s - t.last <= MAX_GAP_STRIPS);
        tracks = open;
        done.extend(closed);
    }
    done.extend(tracks);
    done.into_iter()
        .filter_map(|t| {
            let coverage = t.pts.len() as f32 * strip as f32;
            if coverage < min_cov || t.pts.len() < MIN_STRIPS {
                return None;
            }
            let sw: f64 = t.pts.iter().map(|p| p.2).sum();
            let mx = t.pts.iter().map(|p| p.2 * p.0).sum::<f64>() / sw;
            let my = t.pts.iter().map(|p| p.2 * p.1).sum::<f64>() / sw;
            let sxx: f64 = t.pts.iter().map(|p| p.2 * (p.0 - mx).powi(2)).sum();
            let sxy: f64 = t.pts.iter().map(|p| p.2 * (p.0 - mx) * (p.1 - my)).sum();
            let b = if sxx > 1e-9 { sxy / sxx } else { 0.0 };
            let half = 0.5 * strip as f64;
            let (xa, xb) = (t.pts[0].0 - half, t.pts[t.pts.len() - 1].0 + half);
            let y = |x: f64| (my + b * (x - mx)) as f32;
            Some(SweptLine {
                line: FloorLine::new(
                    Point::new(xa as f32, y(xa)),
                    Point::new(xb as f32, y(xb)),
                    coverage,
                ),
                coverage,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dark image with a faint step (`step` grey levels, brighter below)
    /// along the line through `(0, y0)` and the VP `v`, for x in `x0..x1`.
    fn faint(v: [f32; 2], y0: f32, x0: u32, x1: u32, step: u8) -> RgbImage {
        RgbImage::from_fn(1280, 720, |x, y| {
            let yl = y0 + (v[1] - y0) * (x as f32 + 0.5) / v[0];
            let below = (y as f32 + 0.5) > yl;
            let g = if below && (x0..x1).contains(&x) {
                30 + step
            } else {
                30
            };
            image::Rgb([g, g, g])
        })
    }

    #[test]
    fn a_faint_converging_edge_is_found_along_its_pencil() {
        let v = [4000.0f32, 200.0];
        let img = faint(v, 500.0, 200, 1000, 8);
        let lines = sweep(
            &Samples::new(&img),
            SweepPencil::Point([v[0] as f64, v[1] as f64]),
            6.0,
            40.0,
        );
        assert_eq!(lines.len(), 1, "{lines:?}");
        let l = lines[0].line;
        for x in [250.0f32, 600.0, 950.0] {
            let want = 500.0 + (v[1] - 500.0) * x / v[0];
            assert!((l.y_at(x).unwrap() - want).abs() < 1.0, "{l:?} at {x}");
        }
        // The strips cover the edge's extent, to within a strip either side.
        let strip = STRIP_PX * 1280.0 / 1920.0;
        assert!(
            (lines[0].coverage - 800.0).abs() <= 2.0 * strip,
            "{lines:?}"
        );
        assert!(l.p1.x >= 200.0 - strip && l.p2.x <= 1000.0 + strip, "{l:?}");
    }

    #[test]
    fn an_edge_below_the_step_threshold_or_too_short_is_not_a_line() {
        let v = [4000.0f32, 200.0];
        let p = SweepPencil::Point([v[0] as f64, v[1] as f64]);
        let weak = faint(v, 500.0, 200, 1000, 4);
        assert!(sweep(&Samples::new(&weak), p, 6.0, 40.0).is_empty());
        let short = faint(v, 500.0, 200, 230, 8);
        assert!(sweep(&Samples::new(&short), p, 6.0, 40.0).is_empty());
    }
}
