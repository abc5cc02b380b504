//! Dense histogram-of-oriented-gradients grid (Dalal & Triggs 2005).
//!
//! [`HogGrid::compute`] turns an RGB image into a grid of cells, each a
//! histogram of gradient orientations, and then into a grid of overlapping
//! blocks of `block x block` cells, each L2-Hys normalised. Every block
//! vector is stored once, block-major and contiguous, so the descriptor of a
//! sliding window is a handful of contiguous slices of the grid (one per
//! block row, see [`HogGrid::block_run`]) and is never recomputed per window.
//!
//! The method, step by step:
//! - gradients with the centred `[-1, 0, 1]` mask in x and y on each colour
//!   channel; the channel with the largest magnitude wins (image borders are
//!   replicated);
//! - the gradient angle (unsigned `[0, pi)` or signed `[0, 2 pi)`) votes with
//!   its magnitude into the two nearest orientation bins (linear in angle)
//!   and the four nearest cell centres (bilinear in space): trilinear voting;
//! - each block vector `v` becomes `v / sqrt(|v|^2 + eps^2)`, is clipped at
//!   [`HogParams::clip`] and renormalised (L2-Hys).
//!
//! Pixels right of / below the last whole cell are ignored. The work is split
//! into horizontal bands of cell rows run in parallel with rayon; one band is
//! a handful of cache-friendly row passes (deinterleave, gradient, angle,
//! vote), written so that the compiler vectorises the first three.
//!
//! This module knows nothing of windows, pyramids or classifiers.

use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of the HOG grid. Stored in model files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HogParams {
    /// Cell side in pixels.
    pub cell: usize,
    /// Orientation bins over `[0, pi)` (unsigned) or `[0, 2 pi)` (signed).
    pub bins: usize,
    /// Signed gradients (direction matters) instead of unsigned ones.
    pub signed: bool,
    /// Block side in cells (blocks step by one cell).
    pub block: usize,
    /// L2-Hys clipping value applied to the normalised block vector.
    pub clip: f32,
}

impl Default for HogParams {
    fn default() -> Self {
        Self {
            cell: 8,
            bins: 9,
            signed: false,
            block: 2,
            clip: 0.2,
        }
    }
}

impl HogParams {
    /// Length of one block vector: `block * block * bins`.
    pub fn block_len(&self) -> usize {
        self.block * self.block * self.bins
    }

    /// True when the parameters can make a grid (positive cell, bins and block).
    pub fn is_valid(&self) -> bool {
        self.cell >= 1
            && self.bins >= 2
            && self.block >= 1
            && self.clip.is_finite()
            && self.clip > 0.0
    }
}

/// Regulariser of the block normalisation per pixel of the block: a block of
/// `n` pixels uses `eps = EPS_PER_PIXEL * n`, so that flat, noisy regions get
/// small vectors instead of amplified noise.
const EPS_PER_PIXEL: f32 = 0.25;

/// Cell rows per parallel band (more rows, less overlap between bands).
const BAND_CELL_ROWS: usize = 16;

/// 2^23: adding it to a small non-negative float rounds it to an integer
/// held in the low mantissa bits.
const ROUND_MAGIC: f32 = 8_388_608.0;

/// Lower bound on a denominator that may be zero (zero gradients, empty blocks).
const TINY: f32 = 1e-12;

/// A dense grid of HOG cells and L2-Hys normalised blocks of one image.
///
/// Layout: block `(bx, by)` occupies `block_len` consecutive `f32` starting
/// at `(by * blocks_x + bx) * block_len`; inside a block, cells are
/// row-major (`cy` outer, `cx` inner) and each cell holds `bins` values.
#[derive(Debug, Clone, PartialEq)]
pub struct HogGrid {
    params: HogParams,
    cells_x: usize,
    cells_y: usize,
    blocks_x: usize,
    blocks_y: usize,
    /// Unnormalised cell histograms, `(cy * cells_x + cx) * bins + bin`.
    cells: Vec<f32>,
    /// Normalised blocks, see the type's documentation.
    blocks: Vec<f32>,
}

impl HogGrid {
    /// Computes the dense HOG grid of `img` with parameters `p`.
    ///
    /// The grid has `width / cell` by `height / cell` cells and
    /// `cells - block + 1` blocks in each direction (zero when the image is
    /// smaller than one block). Invalid parameters (see
    /// [`HogParams::is_valid`]) give an empty grid. Runs in parallel on the
    /// current rayon pool.
    ///
    /// ```
    /// use railwatch_detect::hog::{HogGrid, HogParams};
    /// let img = image::RgbImage::from_fn(64, 32, |x, _| image::Rgb([(x * 4) as u8; 3]));
    /// let g = HogGrid::compute(&img, &HogParams::default());
    /// assert_eq!((g.cells_x(), g.cells_y()), (8, 4));
    /// assert_eq!((g.blocks_x(), g.blocks_y()), (7, 3));
    /// assert_eq!(g.block(0, 0).len(), 36);
    /// ```
    pub fn compute(img: &RgbImage, p: &HogParams) -> HogGrid {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let valid = p.is_valid();
        let cells_x = if valid { w / p.cell } else { 0 };
        let cells_y = if valid { h / p.cell } else { 0 };
        let cells = compute_cells(img, p, cells_x, cells_y);
        Self::from_cells(p, cells_x, cells_y, cells)
    }

    /// A copy of the grid's cell histograms only (no blocks).
    pub(crate) fn cells_only_copy(&self) -> HogGrid {
        HogGrid {
            params: self.params,
            cells_x: self.cells_x,
            cells_y: self.cells_y,
            blocks_x: 0,
            blocks_y: 0,
            cells: self.cells.clone(),
            blocks: Vec::new(),
        }
    }

    /// A grid made from given cell histograms (`(cy * cells_x + cx) * bins + bin`,
    /// `cells.len() == cells_x * cells_y * bins`), block-normalised as in
    /// [`Self::compute`]. An inconsistent length or invalid parameters give
    /// an empty grid.
    pub(crate) fn from_cells(
        p: &HogParams,
        cells_x: usize,
        cells_y: usize,
        cells: Vec<f32>,
    ) -> HogGrid {
        let (cells_x, cells_y, cells) = if p.is_valid() && cells.len() == cells_x * cells_y * p.bins
        {
            (cells_x, cells_y, cells)
        } else {
            (0, 0, Vec::new())
        };
        let blocks_x = (cells_x + 1).saturating_sub(p.block.max(1));
        let blocks_y = (cells_y + 1).saturating_sub(p.block.max(1));
        let (blocks_x, blocks_y) = if blocks_x == 0 || blocks_y == 0 {
            (0, 0)
        } else {
            (blocks_x, blocks_y)
        };
        let mut grid = HogGrid {
            params: *p,
            cells_x,
            cells_y,
            blocks_x,
            blocks_y,
            cells,
            blocks: Vec::new(),
        };
        grid.normalise_blocks();
        grid
    }

    /// The parameters the grid was made with.
    pub fn params(&self) -> &HogParams {
        &self.params
    }

    /// Cells per row.
    pub fn cells_x(&self) -> usize {
        self.cells_x
    }

    /// Cell rows.
    pub fn cells_y(&self) -> usize {
        self.cells_y
    }

    /// Blocks per row.
    pub fn blocks_x(&self) -> usize {
        self.blocks_x
    }

    /// Block rows.
    pub fn blocks_y(&self) -> usize {
        self.blocks_y
    }

    /// Length of one block vector.
    pub fn block_len(&self) -> usize {
        self.params.block_len()
    }

    /// All block vectors, block-major (see the type's documentation).
    pub fn blocks(&self) -> &[f32] {
        &self.blocks
    }

    /// All unnormalised cell histograms, `(cy * cells_x + cx) * bins + bin`.
    pub fn cell_histograms(&self) -> &[f32] {
        &self.cells
    }

    /// The histogram of cell `(cx, cy)`. Panics when out of range.
    pub fn cell(&self, cx: usize, cy: usize) -> &[f32] {
        let b = self.params.bins;
        let i = (cy * self.cells_x + cx) * b;
        &self.cells[i..i + b]
    }

    /// The normalised vector of block `(bx, by)`. Panics when out of range.
    pub fn block(&self, bx: usize, by: usize) -> &[f32] {
        self.block_run(bx, by, 1)
    }

    /// The `n` blocks `(bx..bx+n, by)` as one contiguous slice of
    /// `n * block_len` values. Panics when out of range.
    pub fn block_run(&self, bx: usize, by: usize, n: usize) -> &[f32] {
        assert!(
            bx + n <= self.blocks_x && by < self.blocks_y,
            "block run out of grid"
        );
        let l = self.block_len();
        let i = (by * self.blocks_x + bx) * l;
        &self.blocks[i..i + n * l]
    }

    /// Block row `by` (all `blocks_x` blocks) as one slice.
    pub fn block_row(&self, by: usize) -> &[f32] {
        self.block_run(0, by, self.blocks_x)
    }

    fn normalise_blocks(&mut self) {
        let p = self.params;
        let (bx_n, by_n) = (self.blocks_x, self.blocks_y);
        if bx_n == 0 || by_n == 0 {
            return;
        }
        let l = p.block_len();
        let eps = EPS_PER_PIXEL * (p.block * p.block * p.cell * p.cell) as f32;
        let eps2 = eps * eps;
        let cells = &self.cells;
        let cells_x = self.cells_x;
        let mut blocks = vec![0f32; bx_n * by_n * l];
        blocks
            .par_chunks_mut(bx_n * l)
            .enumerate()
            .for_each(|(by, row)| block_row(cells, cells_x, &p, by, eps2, row));
        self.blocks = blocks;
    }
}

/// L2-Hys normalisation of one block vector in place.
#[inline(always)]
fn l2_hys(v: &mut [f32], eps2: f32, clip: f32) {
    let n2 = sum_sq(v);
    let s = 1.0 / (n2 + eps2).sqrt();
    for a in v.iter_mut() {
        *a = (*a * s).min(clip);
    }
    let m2 = sum_sq(v);
    // Renormalise only if something is left; a zero block stays zero.
    if m2 > TINY {
        let s2 = 1.0 / m2.sqrt();
        for a in v.iter_mut() {
            *a *= s2;
        }
    }
}

/// Sum of squares with four independent lanes (so it vectorises).
#[inline(always)]
fn sum_sq(v: &[f32]) -> f32 {
    let mut acc = [0f32; 4];
    let c = v.chunks_exact(4);
    let rest: f32 = c.remainder().iter().map(|a| a * a).sum();
    for q in c {
        for k in 0..4 {
            acc[k] += q[k] * q[k];
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + rest
}

/// Fills one row of blocks (block row `by`) from the cell histograms.
#[inline(always)]
fn block_row_impl(
    cells: &[f32],
    cells_x: usize,
    p: &HogParams,
    by: usize,
    eps2: f32,
    row: &mut [f32],
) {
    let l = p.block_len();
    let run = p.block * p.bins;
    for (bx, v) in row.chunks_exact_mut(l).enumerate() {
        for cy in 0..p.block {
            let src = ((by + cy) * cells_x + bx) * p.bins;
            v[cy * run..(cy + 1) * run].copy_from_slice(&cells[src..src + run]);
        }
        l2_hys(v, eps2, p.clip);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn block_row_avx2(
    cells: &[f32],
    cells_x: usize,
    p: &HogParams,
    by: usize,
    eps2: f32,
    row: &mut [f32],
) {
    block_row_impl(cells, cells_x, p, by, eps2, row);
}

/// [`block_row_impl`] compiled for AVX2+FMA when the CPU has them.
fn block_row(cells: &[f32], cells_x: usize, p: &HogParams, by: usize, eps2: f32, row: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { block_row_avx2(cells, cells_x, p, by, eps2, row) };
            return;
        }
    }
    block_row_impl(cells, cells_x, p, by, eps2, row);
}

/// Per-column spatial interpolation: padded left cell index and right weight.
struct ColumnTable {
    /// `floor(u) + 1` with `u = (x + 0.5) / cell - 0.5`: index into a row of
    /// `cells_x + 2` padded cells.
    cell: Vec<u32>,
    /// Weight of the right cell (`1 - w` goes to the left one).
    w_right: Vec<f32>,
}

impl ColumnTable {
    fn new(width: usize, cell: usize) -> Self {
        let mut c = Vec::with_capacity(width);
        let mut wr = Vec::with_capacity(width);
        for x in 0..width {
            let u = (x as f32 + 0.5) / cell as f32 - 0.5;
            let f = u.floor();
            c.push((f as i64 + 1) as u32);
            wr.push(u - f);
        }
        Self {
            cell: c,
            w_right: wr,
        }
    }
}

/// Orientation constants shared by the row passes.
#[derive(Clone, Copy)]
struct Orient {
    bins: usize,
    signed: bool,
    /// Bins per radian.
    per_rad: f32,
}

/// Computes all cell histograms (`cells_y * cells_x * bins`).
fn compute_cells(img: &RgbImage, p: &HogParams, cells_x: usize, cells_y: usize) -> Vec<f32> {
    let bins = p.bins;
    let mut out = vec![0f32; cells_x * cells_y * bins];
    if cells_x == 0 || cells_y == 0 {
        return out;
    }
    let cols = ColumnTable::new(cells_x * p.cell, p.cell);
    let range = if p.signed {
        std::f32::consts::TAU
    } else {
        std::f32::consts::PI
    };
    let o = Orient {
        bins,
        signed: p.signed,
        per_rad: bins as f32 / range,
    };
    let band_len = BAND_CELL_ROWS * cells_x * bins;
    out.par_chunks_mut(band_len)
        .enumerate()
        .for_each(|(band, chunk)| {
            let r0 = band * BAND_CELL_ROWS;
            let rows = chunk.len() / (cells_x * bins);
            compute_band(img, p, &cols, o, cells_x, cells_y, r0, rows, chunk);
        });
    out
}

/// Scratch rows of one band.
struct Scratch {
    /// Three deinterleaved, x-padded rows (y-1, y, y+1) per channel: index
    /// `(slot * 3 + ch) * (w + 2) + x + 1`.
    planes: Vec<f32>,
    /// Which image row each of the three slots holds.
    slot_row: [usize; 3],
    bin0: Vec<u32>,
    bin1: Vec<u32>,
    w0: Vec<f32>,
    w1: Vec<f32>,
    /// Votes of one pixel row into padded cells, `(cells_x + 2) * bins`.
    acc: Vec<f32>,
}

/// Runs [`band_impl`] compiled for AVX2+FMA when the CPU has them.
#[allow(clippy::too_many_arguments)]
fn compute_band(
    img: &RgbImage,
    p: &HogParams,
    cols: &ColumnTable,
    o: Orient,
    cells_x: usize,
    cells_y: usize,
    r0: usize,
    rows: usize,
    out: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { band_avx2(img, p, cols, o, cells_x, cells_y, r0, rows, out) };
            return;
        }
    }
    band_impl(img, p, cols, o, cells_x, cells_y, r0, rows, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn band_avx2(
    img: &RgbImage,
    p: &HogParams,
    cols: &ColumnTable,
    o: Orient,
    cells_x: usize,
    cells_y: usize,
    r0: usize,
    rows: usize,
    out: &mut [f32],
) {
    band_impl(img, p, cols, o, cells_x, cells_y, r0, rows, out);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn band_impl(
    img: &RgbImage,
    p: &HogParams,
    cols: &ColumnTable,
    o: Orient,
    cells_x: usize,
    cells_y: usize,
    r0: usize,
    rows: usize,
    out: &mut [f32],
) {
    let cell = p.cell;
    let bins = p.bins;
    let width = cells_x * cell;
    let img_h = img.height() as usize;
    let padded_row = (cells_x + 2) * bins;
    // Local histogram rows r0-1 ..= r0+rows (padded by one cell row and column).
    let mut hist = vec![0f32; (rows + 2) * padded_row];
    let mut s = Scratch {
        planes: vec![0f32; 9 * (width + 2)],
        slot_row: [usize::MAX; 3],
        bin0: vec![0u32; width],
        bin1: vec![0u32; width],
        w0: vec![0f32; width],
        w1: vec![0f32; width],
        acc: vec![0f32; padded_row],
    };
    let half = cell / 2;
    let y_begin = (r0 * cell).saturating_sub(half);
    let y_end = ((r0 + rows) * cell + half).min(cells_y * cell);
    for y in y_begin..y_end {
        let v = (y as f32 + 0.5) / cell as f32 - 0.5;
        let vf = v.floor();
        let w_down = v - vf;
        // Local row of the upper target cell: global (vf) - (r0 - 1).
        let local = (vf as i64 - r0 as i64 + 1) as usize;
        gradient_orient_row(img, y, img_h, width, o, &mut s);
        s.acc.fill(0.0);
        vote_row(cols, bins, &mut s);
        let up = &mut hist[local * padded_row..(local + 1) * padded_row];
        axpy(up, &s.acc, 1.0 - w_down);
        let down = &mut hist[(local + 1) * padded_row..(local + 2) * padded_row];
        axpy(down, &s.acc, w_down);
    }
    for r in 0..rows {
        let src = &hist[(r + 1) * padded_row + bins..(r + 1) * padded_row + bins + cells_x * bins];
        out[r * cells_x * bins..(r + 1) * cells_x * bins].copy_from_slice(src);
    }
}

#[inline(always)]
fn axpy(dst: &mut [f32], src: &[f32], a: f32) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += a * s;
    }
}

/// Loads image row `y` into its plane slot (`y % 3`) unless already there; returns the slot.
#[inline(always)]
fn load_row(img: &RgbImage, y: usize, width: usize, s: &mut Scratch) -> usize {
    let k = y % 3;
    if s.slot_row[k] == y {
        return k;
    }
    let img_w = img.width() as usize;
    let raw = img.as_raw();
    let row = &raw[y * img_w * 3..(y + 1) * img_w * 3];
    let stride = width + 2;
    let (r_pl, rest) = s.planes[k * 3 * stride..(k * 3 + 3) * stride].split_at_mut(stride);
    let (g_pl, b_pl) = rest.split_at_mut(stride);
    // The image may be wider than the cell region: pixel `width` is then the
    // real right neighbour; otherwise replicate the border.
    let n = (width + 1).min(img_w);
    for (x, px) in row[..n * 3].chunks_exact(3).enumerate() {
        r_pl[x + 1] = px[0] as f32;
        g_pl[x + 1] = px[1] as f32;
        b_pl[x + 1] = px[2] as f32;
    }
    for pl in [&mut *r_pl, &mut *g_pl, &mut *b_pl] {
        pl[0] = pl[1];
        if n < width + 1 {
            pl[width + 1] = pl[width];
        }
    }
    s.slot_row[k] = y;
    k
}

/// Centred gradients of row `y` on the channel of largest magnitude, their
/// magnitudes and angles, turned into two bins and two weights per pixel
/// (`s.bin0/bin1`, `s.w0/w1`). One branch-free pass so it vectorises.
#[inline(always)]
fn gradient_orient_row(
    img: &RgbImage,
    y: usize,
    img_h: usize,
    width: usize,
    o: Orient,
    s: &mut Scratch,
) {
    use std::f32::consts::{FRAC_PI_2, PI, TAU};
    let ym = y.saturating_sub(1);
    let yp = (y + 1).min(img_h - 1);
    let kc = load_row(img, y, width, s);
    let km = load_row(img, ym, width, s);
    let kp = load_row(img, yp, width, s);
    let stride = width + 2;
    let planes = &s.planes;
    let row = |k: usize, ch: usize, off: usize| {
        let b = (k * 3 + ch) * stride + off;
        &planes[b..b + width]
    };
    let (l0, l1, l2) = (row(kc, 0, 0), row(kc, 1, 0), row(kc, 2, 0));
    let (r0, r1, r2) = (row(kc, 0, 2), row(kc, 1, 2), row(kc, 2, 2));
    let (u0, u1, u2) = (row(km, 0, 1), row(km, 1, 1), row(km, 2, 1));
    let (d0, d1, d2) = (row(kp, 0, 1), row(kp, 1, 1), row(kp, 2, 1));
    let b0 = &mut s.bin0[..width];
    let b1 = &mut s.bin1[..width];
    let w0 = &mut s.w0[..width];
    let w1 = &mut s.w1[..width];
    let nb = o.bins as f32;
    let nbi = o.bins as i32;
    for x in 0..width {
        let (mut dx, mut dy) = (r0[x] - l0[x], d0[x] - u0[x]);
        let mut m2 = dx * dx + dy * dy;
        let (ex, ey) = (r1[x] - l1[x], d1[x] - u1[x]);
        let e2 = ex * ex + ey * ey;
        let better = e2 > m2;
        dx = if better { ex } else { dx };
        dy = if better { ey } else { dy };
        m2 = if better { e2 } else { m2 };
        let (ex, ey) = (r2[x] - l2[x], d2[x] - u2[x]);
        let e2 = ex * ex + ey * ey;
        let better = e2 > m2;
        dx = if better { ex } else { dx };
        dy = if better { ey } else { dy };
        m2 = if better { e2 } else { m2 };
        let mag = m2.sqrt();
        let ax = dx.abs();
        let ay = dy.abs();
        let mn = ax.min(ay);
        let mx = ax.max(ay).max(TINY);
        let mut a = atan01(mn / mx);
        a = if ay > ax { FRAC_PI_2 - a } else { a };
        a = if dx < 0.0 { PI - a } else { a }; // [0, pi] on the half plane dy >= 0
                                               // Signed: reflect to (pi, 2 pi) below the x axis. Unsigned: (dx, dy)
                                               // and (-dx, -dy) are one orientation, fold to [0, pi].
        let below = if o.signed { TAU - a } else { PI - a };
        let theta = if dy < 0.0 { below } else { a };
        // pos lies in [nb - 0.5, 2 nb - 0.5]. Rounding pos - 0.5 to an
        // integer by the 2^23 trick (a plain bit cast, unlike a saturating
        // `as i32`) gives floor(pos), or at exact integers pos - 1 with f = 1,
        // which votes the same.
        let pos = theta * o.per_rad - 0.5 + nb;
        let fi = ((pos - 0.5 + ROUND_MAGIC).to_bits() as i32) - ROUND_MAGIC.to_bits() as i32;
        let f = pos - fi as f32;
        let i0 = if fi >= nbi { fi - nbi } else { fi };
        let i1 = if i0 + 1 >= nbi { i0 + 1 - nbi } else { i0 + 1 };
        b0[x] = i0 as u32;
        b1[x] = i1 as u32;
        w0[x] = mag * (1.0 - f);
        w1[x] = mag * f;
    }
}

/// `atan` on `[0, 1]`, max error about 1e-5 rad (odd minimax polynomial).
#[inline(always)]
fn atan01(t: f32) -> f32 {
    let t2 = t * t;
    t * (0.999_866 + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))))
}

/// Scatters the row's votes into `s.acc` with linear interpolation in x.
#[inline(always)]
fn vote_row(cols: &ColumnTable, bins: usize, s: &mut Scratch) {
    let acc = &mut s.acc;
    let n = s.w0.len();
    for x in 0..n {
        let base = cols.cell[x] as usize * bins;
        let wr = cols.w_right[x];
        let wl = 1.0 - wr;
        let (i0, i1) = (s.bin0[x] as usize, s.bin1[x] as usize);
        let (v0, v1) = (s.w0[x], s.w1[x]);
        acc[base + i0] += v0 * wl;
        acc[base + i1] += v1 * wl;
        acc[base + bins + i0] += v0 * wr;
        acc[base + bins + i1] += v1 * wr;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn params(cell: usize) -> HogParams {
        HogParams {
            cell,
            ..HogParams::default()
        }
    }

    /// Reference: straightforward per-pixel implementation with exact atan2.
    fn reference_cells(img: &RgbImage, p: &HogParams) -> Vec<f32> {
        let (w, h) = (img.width() as i64, img.height() as i64);
        let cx_n = (w as usize) / p.cell;
        let cy_n = (h as usize) / p.cell;
        let mut out = vec![0f32; cx_n * cy_n * p.bins];
        let px = |x: i64, y: i64, c: usize| {
            img.get_pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32)[c] as f32
        };
        let range = if p.signed {
            std::f32::consts::TAU
        } else {
            std::f32::consts::PI
        };
        for y in 0..(cy_n * p.cell) as i64 {
            for x in 0..(cx_n * p.cell) as i64 {
                let mut best = (0f32, 0f32, -1f32);
                for c in 0..3 {
                    let dx = px(x + 1, y, c) - px(x - 1, y, c);
                    let dy = px(x, y + 1, c) - px(x, y - 1, c);
                    let m = dx * dx + dy * dy;
                    if m > best.2 {
                        best = (dx, dy, m);
                    }
                }
                let mag = best.2.sqrt();
                let mut th = best.1.atan2(best.0);
                if th < 0.0 {
                    th += std::f32::consts::TAU;
                }
                th %= range;
                let pos = th / range * p.bins as f32 - 0.5;
                let b0 = pos.floor();
                let fb = pos - b0;
                let u = (x as f32 + 0.5) / p.cell as f32 - 0.5;
                let v = (y as f32 + 0.5) / p.cell as f32 - 0.5;
                let (ux, vy) = (u.floor(), v.floor());
                for (dbin, wb) in [(0i64, 1.0 - fb), (1, fb)] {
                    let bin = (b0 as i64 + dbin).rem_euclid(p.bins as i64) as usize;
                    for (dcx, wx) in [(0i64, 1.0 - (u - ux)), (1, u - ux)] {
                        for (dcy, wy) in [(0i64, 1.0 - (v - vy)), (1, v - vy)] {
                            let cx = ux as i64 + dcx;
                            let cy = vy as i64 + dcy;
                            if cx < 0 || cy < 0 || cx >= cx_n as i64 || cy >= cy_n as i64 {
                                continue;
                            }
                            out[(cy as usize * cx_n + cx as usize) * p.bins + bin] +=
                                mag * wb * wx * wy;
                        }
                    }
                }
            }
        }
        out
    }

    fn textured(w: u32, h: u32, seed: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let v = x
                .wrapping_mul(2_654_435_761)
                .wrapping_add(y.wrapping_mul(40_503))
                .wrapping_add(seed)
                .rotate_left(13)
                .wrapping_mul(2_246_822_519);
            Rgb([
                (v >> 24) as u8,
                (v >> 16) as u8,
                ((x * 7 + y * 3) % 256) as u8,
            ])
        })
    }

    #[test]
    fn cells_match_the_per_pixel_reference() {
        for (cell, signed, bins) in [(8, false, 9), (4, false, 9), (6, true, 18), (5, false, 7)] {
            let p = HogParams {
                cell,
                signed,
                bins,
                ..HogParams::default()
            };
            // Height spans several bands so band seams are tested.
            let img = textured(61, 8 * cell as u32 * 2 + 3, cell as u32);
            let g = HogGrid::compute(&img, &p);
            let r = reference_cells(&img, &p);
            assert_eq!(g.cell_histograms().len(), r.len());
            for (i, (a, b)) in g.cell_histograms().iter().zip(&r).enumerate() {
                let tol = 2e-3 * b.abs().max(50.0);
                assert!(
                    (a - b).abs() <= tol,
                    "cell value {i}: {a} vs {b} (cell {cell})"
                );
            }
        }
    }

    #[test]
    fn vertical_edge_votes_into_the_horizontal_gradient_bin() {
        // A vertical bar: gradients point along x, i.e. angle 0 (= pi, unsigned).
        let img = RgbImage::from_fn(32, 32, |x, _| {
            if (14..18).contains(&x) {
                Rgb([255, 255, 255])
            } else {
                Rgb([0, 0, 0])
            }
        });
        let g = HogGrid::compute(&img, &params(8));
        let c = g.cell(1, 1);
        // Angle 0 lies between bin 8 (170 deg centre) and bin 0 (10 deg centre), half each.
        let total: f32 = c.iter().sum();
        assert!(total > 0.0);
        assert!((c[0] + c[8]) / total > 0.99, "{c:?}");
        assert!((c[0] - c[8]).abs() / total < 0.01, "{c:?}");
    }

    #[test]
    fn blocks_are_l2_hys_normalised() {
        let img = textured(80, 48, 7);
        let p = params(8);
        let g = HogGrid::compute(&img, &p);
        assert_eq!(g.blocks().len(), 9 * 5 * 36);
        for by in 0..g.blocks_y() {
            for bx in 0..g.blocks_x() {
                let b = g.block(bx, by);
                let n: f32 = b.iter().map(|a| a * a).sum::<f32>().sqrt();
                assert!((n - 1.0).abs() < 1e-3, "norm {n}");
                // After renormalisation values may exceed clip a little, never by much.
                assert!(b.iter().all(|&a| (0.0..=0.5).contains(&a)));
            }
        }
        // Block (1,2) starts with cell (1,2) and then cell (2,2), cells (1,3), (2,3).
        let b = g.block(1, 2);
        let raw: Vec<f32> = [g.cell(1, 2), g.cell(2, 2), g.cell(1, 3), g.cell(2, 3)].concat();
        let s = b[0] / raw[0];
        for (x, r) in b.iter().zip(&raw) {
            if *x < p.clip * 0.99 {
                assert!((x - r * s).abs() < 1e-4 * s.max(1e-3) * r.max(1.0));
            }
        }
    }

    #[test]
    fn flat_image_gives_zero_blocks_and_small_images_empty_grids() {
        let img = RgbImage::from_pixel(40, 40, Rgb([90, 90, 90]));
        let g = HogGrid::compute(&img, &params(8));
        assert!(g.blocks().iter().all(|&a| a == 0.0));
        let tiny = RgbImage::from_pixel(7, 30, Rgb([1, 2, 3]));
        let g = HogGrid::compute(&tiny, &params(8));
        assert_eq!((g.cells_x(), g.blocks_x(), g.blocks_y()), (0, 0, 0));
        assert!(g.blocks().is_empty());
        let bad = HogParams {
            cell: 0,
            ..HogParams::default()
        };
        assert!(HogGrid::compute(&img, &bad).blocks().is_empty());
    }

    #[test]
    fn block_runs_are_contiguous_block_vectors() {
        let img = textured(96, 40, 3);
        let g = HogGrid::compute(&img, &params(8));
        let run = g.block_run(2, 1, 3);
        assert_eq!(run.len(), 3 * 36);
        assert_eq!(&run[36..72], g.block(3, 1));
        assert_eq!(g.block_row(1).len(), g.blocks_x() * 36);
    }
}
