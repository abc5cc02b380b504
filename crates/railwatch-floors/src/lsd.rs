//! The LSD line segment detector (R. Grompone von Gioi, J. Jakubowicz, J.-M. Morel,
//! G. Randall, "LSD: a Line Segment Detector", IPOL 2012), written from the
//! article for 8-bit grey images and one core.
//!
//! Steps, as in the article: 2x2 gradient and level-line field; pixels whose
//! gradient norm is below `rho = q / sin(tau)` (q = 2, tau = 22.5 deg) carry no
//! direction; seeds in pseudo-order of decreasing norm (1024 bins); region growing
//! with a running mean direction; the region's rectangle (norm-weighted centre and
//! principal axis); refinement of sparse regions (aligned-point density below
//! 0.7: a tighter angle tolerance from the seed's neighbourhood, then a shrinking
//! radius); a-contrario validation by the number of false alarms of the rectangle
//! with the article's five improvement trials; segments with `-log10(NFA) > 0`
//! are kept.
//!
//! What differs from a literal reading, for speed, none of it changing the model:
//! single-precision direction vectors (no angles: alignment is a dot product with
//! the region's direction), a 1-pixel border of "used" pixels instead of bounds
//! checks, rectangle pixels enumerated row by row from the rectangle's edges
//! instead of over its bounding box, and `ln n!` from a table. The region's axis is
//! oriented like its mean level-line direction (the sign of their dot product).
//!
//! It does not blur or sub-sample the image (the article's `S` and `sigma`): the
//! caller passes the working copy (see [`crate::segments`]). Coordinates: integer
//! values are pixel centres (the 2x2 gradient of pixel `(x, y)` is placed at
//! `(x + 0.5, y + 0.5)`).

use std::cell::Cell;
use std::f64::consts::PI;
use std::sync::OnceLock;

/// The article's angle tolerance `tau`, degrees.
const ANGLE_TOLERANCE_DEG: f64 = 22.5;
/// Grey-level quantisation error bound `q`.
const QUANTIZATION: f64 = 2.0;
/// Minimum share of aligned region pixels in the region's rectangle.
const DENSITY_THRESHOLD: f64 = 0.7;
/// Bins of the pseudo-ordering of seeds by gradient norm.
const NORM_BINS: usize = 1024;
/// Segments with `-log10(NFA)` above this are kept (epsilon = 1).
const LOG_EPSILON: f64 = 0.0;

/// Per-thread scratch memory of [`detect`].
#[derive(Default)]
struct Buffers {
    dir: Vec<[f32; 2]>,
    norm: Vec<f32>,
    slots: Vec<u16>,
    used: Vec<u8>,
    seeds: Vec<u32>,
    region: Vec<RegionPx>,
}

thread_local! {
    static BUFFERS: Cell<Buffers> = Cell::new(Buffers::default());
}

/// One detected segment in the working image's pixels (integer = pixel centre).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RawSegment {
    pub x1: f64,
    pub y1: f64,
    pub x2: f64,
    pub y2: f64,
    /// Width of the line-support rectangle, pixels.
    pub width: f64,
    /// `-log10(NFA)`.
    pub log_nfa: f64,
}

impl RawSegment {
    fn length(&self) -> f64 {
        (self.x2 - self.x1).hypot(self.y2 - self.y1)
    }
}

/// A region pixel: padded index and its coordinates.
#[derive(Clone, Copy)]
struct RegionPx {
    p: u32,
    x: u32,
    y: u32,
}

/// The rectangle of a line-support region.
#[derive(Clone, Copy, Debug)]
struct Rect {
    x1: f64,
    y1: f64,
    x2: f64,
    y2: f64,
    width: f64,
    /// Unit direction from `(x1, y1)` to `(x2, y2)`, along the level lines.
    dx: f64,
    dy: f64,
    /// Angle tolerance, radians, and the matching probability `p = prec / pi`.
    prec: f64,
    p: f64,
}

impl Rect {
    fn length(&self) -> f64 {
        let (dx, dy) = (self.x2 - self.x1, self.y2 - self.y1);
        (dx * dx + dy * dy).sqrt()
    }
}

/// The level-line field with a 1-pixel border, and the working state.
struct Field {
    w: usize,
    h: usize,
    /// Padded row length (`w + 2`).
    pw: usize,
    /// Unit level-line direction per padded pixel, `(0, 0)` where undefined.
    dir: Vec<[f32; 2]>,
    /// Gradient norm per padded pixel.
    norm: Vec<f32>,
}

impl Field {
    fn new(img: &[u8], w: usize, h: usize, rho: f32, bufs: &mut Buffers) -> Self {
        let pw = w + 2;
        let size = pw * (h + 2);
        let mut dir = std::mem::take(&mut bufs.dir);
        let mut norm = std::mem::take(&mut bufs.norm);
        if dir.len() == size && norm.len() == size {
            // A buffer of the same size: the loop below rewrites every pixel
            // with a gradient; zero the rest (the border, the last row and
            // column, which have none).
            for y in [0, h, h + 1] {
                dir[y * pw..(y + 1) * pw].fill([0.0; 2]);
                norm[y * pw..(y + 1) * pw].fill(0.0);
            }
            for y in 1..h {
                for x in [0, w, w + 1] {
                    dir[y * pw + x] = [0.0; 2];
                    norm[y * pw + x] = 0.0;
                }
            }
        } else {
            dir.clear();
            dir.resize(size, [0.0f32; 2]);
            norm.clear();
            norm.resize(size, 0.0f32);
        }
        for y in 0..h - 1 {
            let row = &img[y * w..(y + 1) * w];
            let below = &img[(y + 1) * w..(y + 2) * w];
            let base = (y + 1) * pw + 1;
            let drow = &mut dir[base..base + w - 1];
            let nrow = &mut norm[base..base + w - 1];
            // Branch-free over zipped rows, so that the loop vectorises.
            let quads = row.iter().zip(&row[1..]).zip(below.iter().zip(&below[1..]));
            for ((dv, nv), ((&a, &b), (&c, &d))) in drow.iter_mut().zip(nrow.iter_mut()).zip(quads)
            {
                let (a, b, c, d) = (a as i32, b as i32, c as i32, d as i32);
                // Twice the article's gx and gy.
                let gx2 = (b + d - a - c) as f32;
                let gy2 = (c + d - a - b) as f32;
                let n2 = (gx2 * gx2 + gy2 * gy2).sqrt();
                let n = 0.5 * n2;
                *nv = n;
                // Level-line direction: the gradient turned by +90 degrees.
                let (ux, uy) = (-gy2 / n2, gx2 / n2);
                *dv = if n > rho { [ux, uy] } else { [0.0, 0.0] };
            }
        }
        Self {
            w,
            h,
            pw,
            dir,
            norm,
        }
    }

    /// Padded indices of the pixels with a direction, strongest first (bins of
    /// equal norm in raster order).
    fn seeds(&self, rho: f32, slots: &mut Vec<u16>, out: &mut Vec<u32>) {
        out.clear();
        let max = self.norm.iter().copied().fold(0.0f32, f32::max);
        if max <= rho {
            return;
        }
        let k = (NORM_BINS as f32 - 1.0) / max;
        // Counting sort by bin, strongest bin first (bin b goes to slot
        // NORM_BINS - 1 - b), raster order within a bin; NORM_BINS marks
        // pixels without a direction.
        slots.clear();
        slots.extend(self.norm.iter().map(|&n| {
            let b = ((n * k) as usize).min(NORM_BINS - 1);
            if n > rho {
                (NORM_BINS - 1 - b) as u16
            } else {
                NORM_BINS as u16
            }
        }));
        let mut counts = vec![0u32; NORM_BINS + 2];
        for &b in slots.iter() {
            counts[b as usize + 1] += 1;
        }
        for b in 1..=NORM_BINS {
            counts[b] += counts[b - 1];
        }
        out.resize(counts[NORM_BINS] as usize, 0);
        for (i, &b) in slots.iter().enumerate() {
            if (b as usize) < NORM_BINS {
                let c = &mut counts[b as usize];
                out[*c as usize] = i as u32;
                *c += 1;
            }
        }
    }

    fn pixel(&self, p: u32) -> RegionPx {
        let p_us = p as usize;
        RegionPx {
            p,
            x: (p_us % self.pw - 1) as u32,
            y: (p_us / self.pw - 1) as u32,
        }
    }

    /// Grows a region from `seed` over unused 8-neighbours whose direction is
    /// within `cos_tau` of the region's running mean; returns the (unnormalised)
    /// sum of the members' directions.
    fn grow(
        &self,
        seed: RegionPx,
        cos_tau: f32,
        used: &mut [u8],
        region: &mut Vec<RegionPx>,
    ) -> [f32; 2] {
        region.clear();
        region.push(seed);
        used[seed.p as usize] = 1;
        let d0 = self.dir[seed.p as usize];
        let (mut sx, mut sy) = (d0[0], d0[1]);
        let mut bar = cos_tau * (sx * sx + sy * sy).sqrt();
        let pw = self.pw as i64;
        let offs: [(i64, i32, i32); 8] = [
            (-pw - 1, -1, -1),
            (-pw, 0, -1),
            (-pw + 1, 1, -1),
            (-1, -1, 0),
            (1, 1, 0),
            (pw - 1, -1, 1),
            (pw, 0, 1),
            (pw + 1, 1, 1),
        ];
        let mut i = 0;
        while i < region.len() {
            let r = region[i];
            for &(o, ox, oy) in &offs {
                let n = (r.p as i64 + o) as usize;
                if used[n] != 0 {
                    continue;
                }
                let v = self.dir[n];
                if v[0] * sx + v[1] * sy < bar {
                    continue;
                }
                used[n] = 1;
                region.push(RegionPx {
                    p: n as u32,
                    x: (r.x as i32 + ox) as u32,
                    y: (r.y as i32 + oy) as u32,
                });
                sx += v[0];
                sy += v[1];
                bar = cos_tau * (sx * sx + sy * sy).sqrt();
            }
            i += 1;
        }
        [sx, sy]
    }

    /// The rectangle of a region (norm-weighted centre, principal axis oriented
    /// like `mean_dir`, extents of the members).
    fn rect(&self, region: &[RegionPx], mean_dir: [f32; 2], prec: f64, p: f64) -> Rect {
        let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
        for r in region {
            let w = self.norm[r.p as usize] as f64;
            sw += w;
            sx += w * r.x as f64;
            sy += w * r.y as f64;
        }
        let (cx, cy) = if sw > 0.0 {
            (sx / sw, sy / sw)
        } else {
            (region[0].x as f64, region[0].y as f64)
        };
        let (mut mxx, mut myy, mut mxy) = (0.0f64, 0.0f64, 0.0f64);
        for r in region {
            let w = self.norm[r.p as usize] as f64;
            let (rx, ry) = (r.x as f64 - cx, r.y as f64 - cy);
            mxx += w * rx * rx;
            myy += w * ry * ry;
            mxy += w * rx * ry;
        }
        let theta = 0.5 * (2.0 * mxy).atan2(mxx - myy);
        let (mut dy, mut dx) = theta.sin_cos();
        if dx * f64::from(mean_dir[0]) + dy * f64::from(mean_dir[1]) < 0.0 {
            dx = -dx;
            dy = -dy;
        }
        let (mut l_min, mut l_max, mut w_min, mut w_max) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for r in region {
            let (rx, ry) = (r.x as f64 - cx, r.y as f64 - cy);
            let l = rx * dx + ry * dy;
            let w = -rx * dy + ry * dx;
            l_min = l_min.min(l);
            l_max = l_max.max(l);
            w_min = w_min.min(w);
            w_max = w_max.max(w);
        }
        Rect {
            x1: cx + l_min * dx,
            y1: cy + l_min * dy,
            x2: cx + l_max * dx,
            y2: cy + l_max * dy,
            width: (w_max - w_min).max(1.0),
            dx,
            dy,
            prec,
            p,
        }
    }

    /// Number of pixels in the rectangle and how many of them are aligned with it.
    fn counts(&self, r: &Rect) -> (usize, usize) {
        let cx = 0.5 * (r.x1 + r.x2);
        let cy = 0.5 * (r.y1 + r.y2);
        let hl = 0.5 * r.length();
        let hw = 0.5 * r.width;
        let cos_prec = r.prec.cos() as f32;
        let (dxf, dyf) = (r.dx as f32, r.dy as f32);
        let aligned = |v: &[f32; 2]| v[0] * dxf + v[1] * dyf >= cos_prec;
        let (w, h, pw) = (self.w, self.h, self.pw);
        // Thin rectangles are scanned along their length: rows for the
        // horizontal-ish, columns for the vertical-ish (the membership test is
        // symmetric in the two axes, so one scan serves both).
        if r.dy.abs() <= r.dx.abs() {
            scan_spans([cx, cy], [r.dx, r.dy], hl, hw, [w, h], |y, xa, xb| {
                let base = (y + 1) * pw + 1;
                self.dir[base + xa..=base + xb]
                    .iter()
                    .filter(|v| aligned(v))
                    .count()
            })
        } else {
            scan_spans([cy, cx], [r.dy, r.dx], hl, hw, [h, w], |x, ya, yb| {
                (ya..=yb)
                    .filter(|&y| aligned(&self.dir[(y + 1) * pw + x + 1]))
                    .count()
            })
        }
    }

    fn log_nfa(&self, r: &Rect, log_nt: f64) -> f64 {
        let (n, k) = self.counts(r);
        log_nfa(n, k, r.p, log_nt)
    }

    /// The article's rectangle improvement: finer precisions, thinner widths,
    /// each side trimmed, finer precisions again; returns the best `-log10(NFA)`
    /// and leaves `rect` at the best variant.
    fn improve(&self, rect: &mut Rect, log_nt: f64) -> f64 {
        let mut best = self.log_nfa(rect, log_nt);
        if best > LOG_EPSILON {
            return best;
        }
        let delta = 0.5;
        let try_variant = |cand: Rect, best: &mut f64, rect: &mut Rect| {
            let v = self.log_nfa(&cand, log_nt);
            if v > *best {
                *best = v;
                *rect = cand;
            }
        };
        let mut c = *rect;
        for _ in 0..5 {
            c.p /= 2.0;
            c.prec = c.p * PI;
            try_variant(c, &mut best, rect);
        }
        if best > LOG_EPSILON {
            return best;
        }
        let mut c = *rect;
        for _ in 0..5 {
            if c.width - delta < 0.5 {
                break;
            }
            c.width -= delta;
            try_variant(c, &mut best, rect);
        }
        if best > LOG_EPSILON {
            return best;
        }
        for side in [1.0, -1.0] {
            let mut c = *rect;
            for _ in 0..5 {
                if c.width - delta < 0.5 {
                    break;
                }
                let (ox, oy) = (-c.dy * side * 0.5 * delta, c.dx * side * 0.5 * delta);
                c.x1 += ox;
                c.y1 += oy;
                c.x2 += ox;
                c.y2 += oy;
                c.width -= delta;
                try_variant(c, &mut best, rect);
            }
            if best > LOG_EPSILON {
                return best;
            }
        }
        let mut c = *rect;
        for _ in 0..5 {
            c.p /= 2.0;
            c.prec = c.p * PI;
            try_variant(c, &mut best, rect);
        }
        best
    }

    /// The article's refinement of a region whose rectangle is too sparse;
    /// `false` when the region is lost.
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        region: &mut Vec<RegionPx>,
        mean_dir: &mut [f32; 2],
        rect: &mut Rect,
        used: &mut [u8],
        min_size: usize,
    ) -> bool {
        if density(region.len(), rect) >= DENSITY_THRESHOLD {
            return true;
        }
        // A tighter tolerance: twice the spread of the directions near the seed.
        let seed = region[0];
        let sd = self.dir[seed.p as usize];
        let (sx, sy) = (seed.x as f64, seed.y as f64);
        let (mut sum, mut sq, mut n) = (0.0f64, 0.0f64, 0.0f64);
        let width2 = rect.width * rect.width;
        for r in region.iter() {
            let (ex, ey) = (r.x as f64 - sx, r.y as f64 - sy);
            if ex * ex + ey * ey < width2 {
                let v = self.dir[r.p as usize];
                let cross = (sd[0] * v[1] - sd[1] * v[0]) as f64;
                let dot = (sd[0] * v[0] + sd[1] * v[1]) as f64;
                let d = cross.atan2(dot);
                sum += d;
                sq += d * d;
                n += 1.0;
            }
        }
        let mean = sum / n.max(1.0);
        let tau = 2.0 * (sq / n.max(1.0) - mean * mean).max(0.0).sqrt();
        for r in region.iter() {
            used[r.p as usize] = 0;
        }
        *mean_dir = self.grow(seed, tau.cos() as f32, used, region);
        if region.len() < min_size {
            return false;
        }
        *rect = self.rect(region, *mean_dir, rect.prec, rect.p);
        if density(region.len(), rect) >= DENSITY_THRESHOLD {
            return true;
        }
        // Then a shrinking radius around the seed.
        let mut radius = (sx - rect.x1)
            .hypot(sy - rect.y1)
            .max((sx - rect.x2).hypot(sy - rect.y2));
        loop {
            if density(region.len(), rect) >= DENSITY_THRESHOLD {
                return true;
            }
            radius *= 0.75;
            let r2 = radius * radius;
            let mut i = 0;
            while i < region.len() {
                let r = region[i];
                let (ex, ey) = (r.x as f64 - sx, r.y as f64 - sy);
                if ex * ex + ey * ey > r2 {
                    used[r.p as usize] = 0;
                    region.swap_remove(i);
                } else {
                    i += 1;
                }
            }
            if region.len() < min_size {
                return false;
            }
            *rect = self.rect(region, *mean_dir, rect.prec, rect.p);
        }
    }
}

/// Visits the pixels `(x, y)` of `[0, size[0]) x [0, size[1])` whose offset
/// `(rx, ry)` from `c` has `|rx d0 + ry d1| <= hl` and `|-rx d1 + ry d0| <= hw`,
/// row by row as spans `count(y, x_first, x_last)`; returns the number of
/// pixels visited and the sum of `count`.
fn scan_spans(
    c: [f64; 2],
    d: [f64; 2],
    hl: f64,
    hw: f64,
    size: [usize; 2],
    mut count: impl FnMut(usize, usize, usize) -> usize,
) -> (usize, usize) {
    let ([cx, cy], [dx, dy]) = (c, d);
    let inside = |x: f64, y: f64| {
        let (rx, ry) = (x - cx, y - cy);
        (rx * dx + ry * dy).abs() <= hl && (-rx * dy + ry * dx).abs() <= hw
    };
    let reach_y = hl * dy.abs() + hw * dx.abs();
    let y_lo = floor_fast(cy - reach_y).max(0.0) as usize;
    let y_hi = (ceil_fast(cy + reach_y).max(0.0) as usize).min(size[1] - 1);
    let x_max = (size[0] - 1) as f64;
    let (mut total, mut hits) = (0usize, 0usize);
    const EPS: f64 = 1e-9;
    // The interval ends are settled exactly below: reciprocals suffice.
    let (inv_dx, inv_dy) = (1.0 / dx, 1.0 / dy);
    for y in y_lo..=y_hi {
        let ry = y as f64 - cy;
        // Both conditions as an rx interval.
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        if dx.abs() > EPS {
            let (a, b) = ((-hl - ry * dy) * inv_dx, (hl - ry * dy) * inv_dx);
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        } else if (ry * dy).abs() > hl {
            continue;
        }
        if dy.abs() > EPS {
            let (a, b) = ((ry * dx - hw) * inv_dy, (ry * dx + hw) * inv_dy);
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        } else if (ry * dx).abs() > hw {
            continue;
        }
        let mut xa = ceil_fast((cx + lo - 1e-7).max(-1.0)).max(0.0);
        let mut xb = floor_fast((cx + hi + 1e-7).min(x_max + 1.0)).min(x_max);
        // The interval ends are rounded generously: settle them exactly.
        while xa <= xb && !inside(xa, y as f64) {
            xa += 1.0;
        }
        while xb >= xa && !inside(xb, y as f64) {
            xb -= 1.0;
        }
        if xb < xa {
            continue;
        }
        let (xa, xb) = (xa as usize, xb as usize);
        total += xb - xa + 1;
        hits += count(y, xa, xb);
    }
    (total, hits)
}

/// `x.floor()` for `|x| < 2^52` without a libm call (the baseline x86-64
/// target has no rounding instruction).
#[inline]
fn floor_fast(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()` for `|x| < 2^52` (see [`floor_fast`]).
#[inline]
fn ceil_fast(x: f64) -> f64 {
    -floor_fast(-x)
}

/// Region pixels per unit of rectangle area.
fn density(n: usize, r: &Rect) -> f64 {
    n as f64 / (r.length() * r.width).max(1.0)
}

/// `ln(n!)`: a table below 1024, Stirling's series above.
fn ln_factorial(n: usize) -> f64 {
    const TABLE: usize = 1024;
    static LN_FACT: OnceLock<Vec<f64>> = OnceLock::new();
    if n < TABLE {
        let t = LN_FACT.get_or_init(|| {
            let mut t = vec![0.0f64; TABLE];
            for i in 1..TABLE {
                t[i] = t[i - 1] + (i as f64).ln();
            }
            t
        });
        return t[n];
    }
    let x = n as f64;
    x * x.ln() - x + 0.5 * (2.0 * PI * x).ln() + 1.0 / (12.0 * x) - 1.0 / (360.0 * x * x * x)
}

/// `-log10(NFA)` of `k` aligned points among `n`, each aligned with probability
/// `p`, among `10^log_nt` tests: `-log10(10^log_nt * P[Binomial(n, p) >= k])`.
fn log_nfa(n: usize, k: usize, p: f64, log_nt: f64) -> f64 {
    if n == 0 || k == 0 {
        return -log_nt;
    }
    if k >= n {
        return -log_nt - n as f64 * p.log10();
    }
    let (nf, kf) = (n as f64, k as f64);
    let log_first = ln_factorial(n) - ln_factorial(k) - ln_factorial(n - k)
        + kf * p.ln()
        + (nf - kf) * (1.0 - p).ln();
    let first = log_first.exp();
    if first == 0.0 {
        // Underflow: the tail is dominated by its first term when k is above the mean.
        return if kf > nf * p {
            -log_first / std::f64::consts::LN_10 - log_nt
        } else {
            -log_nt
        };
    }
    let odds = p / (1.0 - p);
    let (mut term, mut tail) = (first, first);
    for i in k + 1..=n {
        let ratio = (nf - i as f64 + 1.0) / i as f64 * odds;
        term *= ratio;
        tail += term;
        // Ratios only decrease: the rest is below a geometric series.
        if ratio < 1.0 && term * ratio / (1.0 - ratio) < 1e-6 * tail {
            break;
        }
    }
    -tail.log10() - log_nt
}

/// Detects line segments in an 8-bit grey image (`width x height`, row-major).
///
/// Returns them longest first; an image smaller than 3x3, or a buffer of the
/// wrong length, gives none.
pub(crate) fn detect(img: &[u8], width: usize, height: usize) -> Vec<RawSegment> {
    if width < 3 || height < 3 || img.len() != width * height {
        return Vec::new();
    }
    let prec = ANGLE_TOLERANCE_DEG.to_radians();
    let p = ANGLE_TOLERANCE_DEG / 180.0;
    let rho = (QUANTIZATION / prec.sin()) as f32;
    // Scratch buffers are reused across calls on one thread: fresh ones cost
    // page faults of the same order as the gradient itself.
    let mut bufs = BUFFERS.with(Cell::take);
    let field = Field::new(img, width, height, rho, &mut bufs);
    let log_nt = 2.5 * ((width as f64).log10() + (height as f64).log10()) + 11f64.log10();
    let min_size = (-log_nt / p.log10()).ceil() as usize;
    let mut used = std::mem::take(&mut bufs.used);
    used.clear();
    used.extend(field.dir.iter().map(|d| u8::from(*d == [0.0, 0.0])));
    let mut seeds = std::mem::take(&mut bufs.seeds);
    field.seeds(rho, &mut bufs.slots, &mut seeds);
    let cos_prec = prec.cos() as f32;
    let mut region = std::mem::take(&mut bufs.region);
    let mut out = Vec::new();
    for &seed in &seeds {
        if used[seed as usize] != 0 {
            continue;
        }
        let px = field.pixel(seed);
        let mut mean_dir = field.grow(px, cos_prec, &mut used, &mut region);
        if region.len() < min_size {
            continue;
        }
        let mut rect = field.rect(&region, mean_dir, prec, p);
        if !field.refine(&mut region, &mut mean_dir, &mut rect, &mut used, min_size) {
            continue;
        }
        let v = field.improve(&mut rect, log_nt);
        if v <= LOG_EPSILON {
            continue;
        }
        out.push(RawSegment {
            x1: rect.x1 + 0.5,
            y1: rect.y1 + 0.5,
            x2: rect.x2 + 0.5,
            y2: rect.y2 + 0.5,
            width: rect.width,
            log_nfa: v,
        });
    }
    bufs.dir = field.dir;
    bufs.norm = field.norm;
    bufs.used = used;
    bufs.seeds = seeds;
    bufs.region = region;
    BUFFERS.with(|b| b.set(bufs));
    out.sort_by(|a, b| b.length().total_cmp(&a.length()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `-log10` of the binomial tail by direct summation (small `n`).
    fn tail_direct(n: usize, k: usize, p: f64) -> f64 {
        let mut s = 0.0;
        for i in k..=n {
            let c = (ln_factorial(n) - ln_factorial(i) - ln_factorial(n - i)).exp();
            s += c * p.powi(i as i32) * (1.0 - p).powi((n - i) as i32);
        }
        -s.log10()
    }

    #[test]
    fn nfa_matches_the_direct_binomial_tail() {
        for (n, k) in [(10, 3), (40, 20), (100, 90), (300, 60), (50, 1)] {
            let got = log_nfa(n, k, 0.125, 0.0);
            let want = tail_direct(n, k, 0.125);
            assert!(
                (got - want).abs() < 1e-4 * want.abs().max(1.0),
                "{n} {k}: {got} vs {want}"
            );
        }
        // Stirling's series continues the table smoothly.
        let a = ln_factorial(1023) + 1024f64.ln();
        assert!((a - ln_factorial(1024)).abs() < 1e-9);
    }

    #[test]
    fn a_diagonal_rectangle_counts_its_pixels_only() {
        // A uniform field: every pixel aligned with the 45-degree direction.
        let (w, h) = (200usize, 200usize);
        let img: Vec<u8> = (0..w * h)
            .map(|i| (((i % w) + (i / w)) * 255 / (w + h)) as u8)
            .collect();
        let f = Field::new(&img, w, h, 0.1, &mut Buffers::default());
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let r = Rect {
            x1: 50.0,
            y1: 150.0,
            x2: 150.0,
            y2: 50.0,
            width: 4.0,
            dx: s,
            dy: -s,
            prec: 0.39,
            p: 0.125,
        };
        let (n, _) = f.counts(&r);
        // Area 141.4 x 4 = 566; at 45 degrees the lattice gives 5 diagonals of
        // about 101 points (the band holds |rx + ry| <= 2.83).
        assert!((495..=510).contains(&n), "{n}");
        // The same count by brute force over the bounding box.
        let (cx, cy, hl, hw) = (100.0, 100.0, 0.5 * r.length(), 2.0);
        let brute = (0..h - 1)
            .flat_map(|y| (0..w).map(move |x| (x as f64, y as f64)))
            .filter(|&(x, y)| {
                let (rx, ry) = (x - cx, y - cy);
                (rx * r.dx + ry * r.dy).abs() <= hl && (-rx * r.dy + ry * r.dx).abs() <= hw
            })
            .count();
        assert_eq!(n, brute);
    }

    /// A deterministic test picture: tilted bright bars and boxes on a noisy
    /// background.
    fn picture(w: usize, h: usize, seed: u64) -> Vec<u8> {
        let mut state = seed | 1;
        let mut noise = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % 9) as i32 - 4
        };
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let mut v = 90;
                if ((y - 0.3 * x) / 23.0).rem_euclid(1.0) < 0.3 {
                    v = 170;
                }
                if (40.0..120.0).contains(&x) && (30.0..90.0).contains(&y) {
                    v = 30;
                }
                if ((x + 0.8 * y) / 41.0).rem_euclid(1.0) < 0.15 {
                    v += 40;
                }
                (v + noise()).clamp(0, 255) as u8
            })
            .collect()
    }

    /// The detector finds what the `lsdetect` crate (another implementation of
    /// the article) finds: every segment of either longer than 10 px has one in
    /// the other with both endpoints within 1 px, and the counts agree closely.
    #[test]
    fn agrees_with_an_independent_implementation() {
        for seed in [3u64, 11] {
            let (w, h) = (240usize, 180usize);
            let img = picture(w, h, seed);
            let ours = detect(&img, w, h);
            let theirs = lsdetect::detect(&img, w, h, 1.0).unwrap();
            assert!(ours.len() > 10, "{}", ours.len());
            let diff = (ours.len() as i64 - theirs.len() as i64).abs();
            assert!(
                diff * 20 <= ours.len() as i64,
                "{} vs {}",
                ours.len(),
                theirs.len()
            );
            let close = |a: (f64, f64, f64, f64), b: (f64, f64, f64, f64)| {
                let d = |p: (f64, f64), q: (f64, f64)| (p.0 - q.0).hypot(p.1 - q.1);
                let same = d((a.0, a.1), (b.0, b.1)).max(d((a.2, a.3), (b.2, b.3)));
                let flip = d((a.0, a.1), (b.2, b.3)).max(d((a.2, a.3), (b.0, b.1)));
                same.min(flip) <= 1.0
            };
            let o: Vec<_> = ours.iter().map(|s| (s.x1, s.y1, s.x2, s.y2)).collect();
            let t: Vec<_> = theirs.iter().map(|s| (s.x1, s.y1, s.x2, s.y2)).collect();
            let len = |a: &(f64, f64, f64, f64)| (a.2 - a.0).hypot(a.3 - a.1);
            for a in o.iter().filter(|a| len(a) > 10.0) {
                assert!(
                    t.iter().any(|b| close(*a, *b)),
                    "ours {a:?} not in lsdetect's"
                );
            }
            for b in t.iter().filter(|b| len(b) > 10.0) {
                assert!(
                    o.iter().any(|a| close(*a, *b)),
                    "lsdetect's {b:?} not in ours"
                );
            }
            for s in &ours {
                for (x, y) in [(s.x1, s.y1), (s.x2, s.y2)] {
                    assert!((-1.0..=w as f64 + 1.0).contains(&x), "{s:?}");
                    assert!((-1.0..=h as f64 + 1.0).contains(&y), "{s:?}");
                }
                assert!(s.log_nfa > 0.0 && s.width >= 0.5, "{s:?}");
            }
        }
    }

    #[test]
    fn a_step_edge_is_one_segment_on_the_edge() {
        let (w, h) = (120usize, 90usize);
        let img: Vec<u8> = (0..w * h)
            .map(|i| if i % w >= 60 { 200 } else { 50 })
            .collect();
        let segs = detect(&img, w, h);
        assert_eq!(segs.len(), 1, "{segs:?}");
        let s = segs[0];
        // The step between columns 59 and 60 lies at x = 59.5 in centre coordinates.
        assert!(
            (s.x1 - 59.5).abs() < 0.3 && (s.x2 - 59.5).abs() < 0.3,
            "{s:?}"
        );
        assert!(s.length() > 80.0, "{s:?}");
        assert!(s.log_nfa > 10.0);
        assert!(detect(&vec![128u8; w * h], w, h).is_empty());
        assert!(detect(&img, w, h - 1).is_empty(), "wrong buffer length");
    }
}
