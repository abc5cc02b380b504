//! Correlating a linear template with a HOG block grid, vectorised across
//! window positions.
//!
//! The score of the window whose top-left block is `(cx, cy)` is
//! `bias + sum_{r, j, k} w[r][j][k] * block(cx + j, cy + r)[k]` over the
//! template's block rows `r`, block columns `j` and block values `k`. Dot
//! products per window (the obvious way) spend much of their time in
//! horizontal sums and in the tail of a 36-value block. Here the grid is
//! transposed, block row by block row, into *planes*: for each value `k`,
//! the `k`-th value of every block of the row, contiguous in `bx`
//! ([`PlanarGrid`]). The transposition is done as the window rows need the
//! block rows, into a ring holding only the template's `blocks_h` block
//! rows (one ring per band of window rows run in parallel), so the planes
//! are hot in cache when scored and no grid-sized copy is allocated (a
//! whole-grid transposition was about a third of the scoring time at 1080p).
//! The ring covers one vertical strip of `STRIP` (256) window positions at a
//! time, so that it fits the L2 cache (see `score_band_impl`), and the
//! transposition is done by 8 x 8 register transposes with AVX2.
//! A run of [`CHUNK`] neighbouring windows then gains
//! `w[r][j][k] * plane_k[cx + j ..]` as one broadcast multiply-add over
//! [`CHUNK`] lanes, with the partial sums held in registers for one template
//! row.
//!
//! With early rejection ([`correlate`] given thresholds) the template's rows
//! are added in the given order; after each row but the last a window whose
//! partial sum is below that step's threshold is rejected, and half a run stops
//! as soon as all its windows are. Rejected windows score `-inf`, the others
//! their full score (up to the order of float additions).
//!
//! This module knows nothing of training, pyramids or detections.

use rayon::prelude::*;

use crate::hog::HogGrid;

/// Window positions scored together (eight AVX registers of `f32`).
pub const CHUNK: usize = 64;

/// A [`HogGrid`] prepared for [`correlate`]: it borrows the grid, and
/// [`correlate`] transposes the block rows it needs into planes as it goes:
/// block row `by` becomes `block_len` planes of `stride` values, plane `k`
/// holding value `k` of blocks `0..blocks_x` followed by zero padding. Only
/// the template's `blocks_h` block rows are held at a time (a ring per band
/// of window rows), so the planes stay in cache and no grid-sized copy is
/// made.
#[derive(Debug, Clone, Copy)]
pub struct PlanarGrid<'a> {
    grid: &'a HogGrid,
    blocks_x: usize,
    blocks_y: usize,
    block_len: usize,
}

impl<'a> PlanarGrid<'a> {
    /// Prepares `grid` (cheap: nothing is copied here).
    pub fn new(grid: &'a HogGrid) -> Self {
        let (bx, by, l) = (grid.blocks_x(), grid.blocks_y(), grid.block_len());
        Self {
            grid,
            blocks_x: bx,
            blocks_y: by,
            block_len: l,
        }
    }

    /// Blocks per row.
    pub fn blocks_x(&self) -> usize {
        self.blocks_x
    }

    /// Block rows.
    pub fn blocks_y(&self) -> usize {
        self.blocks_y
    }
}

/// A template laid out as a window descriptor: `blocks_h` rows of
/// `blocks_w` blocks of `block_len` values.
#[derive(Debug, Clone, Copy)]
pub struct Template<'a> {
    pub weights: &'a [f32],
    pub bias: f32,
    pub blocks_w: usize,
    pub blocks_h: usize,
    pub block_len: usize,
}

/// Early rejection for [`correlate`]: rows in `order`, and after step `k`
/// (all but the last) windows below `thresholds[k]` are rejected.
#[derive(Debug, Clone, Copy)]
pub struct Rejection<'a> {
    pub order: &'a [usize],
    pub thresholds: &'a [f32],
}

/// Scores of every window position of `grid` (row-major `ny x nx`, with
/// `nx = blocks_x - blocks_w + 1`, `ny = blocks_y - blocks_h + 1`), in
/// parallel over rows of windows. With `reject`, rejected windows score
/// `-inf`. Returns `(nx, ny, scores)`; `(0, 0, [])` when the template does
/// not fit the grid or its length is wrong.
pub fn correlate(
    grid: &PlanarGrid<'_>,
    t: &Template<'_>,
    reject: Option<&Rejection<'_>>,
) -> (usize, usize, Vec<f32>) {
    let run = t.blocks_w * t.block_len;
    if t.blocks_w == 0
        || t.blocks_h == 0
        || t.block_len != grid.block_len
        || t.weights.len() != run * t.blocks_h
        || grid.blocks_x < t.blocks_w
        || grid.blocks_y < t.blocks_h
    {
        return (0, 0, Vec::new());
    }
    if let Some(r) = reject {
        if r.order.len() != t.blocks_h || r.order.iter().any(|&o| o >= t.blocks_h) {
            return (0, 0, Vec::new());
        }
    }
    let nx = grid.blocks_x - t.blocks_w + 1;
    let ny = grid.blocks_y - t.blocks_h + 1;
    let natural: Vec<usize> = (0..t.blocks_h).collect();
    let (order, thresholds): (&[usize], &[f32]) = match reject {
        Some(r) => (r.order, r.thresholds),
        None => (&natural, &[]),
    };
    let mut scores = vec![f32::NEG_INFINITY; nx * ny];
    let bh = t.blocks_h;
    // Bands of window rows, each with its own ring of block rows: more bands
    // than threads for balance, few enough that the `bh - 1` block rows each
    // band transposes in addition stay a small overhead.
    let band = ny
        .div_ceil(2 * rayon::current_num_threads().max(1))
        .max(4 * bh);
    scores
        .par_chunks_mut(band * nx)
        .enumerate()
        .for_each(|(bi, out)| score_band(grid, t, order, thresholds, bi * band, nx, out));
    (nx, ny, scores)
}

/// Scores window rows `cy0..` of one band into `out` (`nx` per row).
fn score_band(
    grid: &PlanarGrid<'_>,
    t: &Template<'_>,
    order: &[usize],
    thresholds: &[f32],
    cy0: usize,
    nx: usize,
    out: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { score_band_avx2(grid, t, order, thresholds, cy0, nx, out) };
            return;
        }
    }
    score_band_impl::<false>(grid, t, order, thresholds, cy0, nx, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn score_band_avx2(
    grid: &PlanarGrid<'_>,
    t: &Template<'_>,
    order: &[usize],
    thresholds: &[f32],
    cy0: usize,
    nx: usize,
    out: &mut [f32],
) {
    score_band_impl::<true>(grid, t, order, thresholds, cy0, nx, out);
}

/// Window positions per strip (see [`score_band_impl`]).
const STRIP: usize = 256;

/// Writes the planes of blocks `x0 .. x0 + stride` of block row `by` into
/// `out` (`block_len` planes of `stride` values); blocks past the grid's
/// right edge are zero. A pure transposition (with AVX2, eight blocks by
/// eight values at a time).
fn fill_planes(grid: &PlanarGrid<'_>, by: usize, x0: usize, stride: usize, out: &mut [f32]) {
    let l = grid.block_len;
    let n = stride.min(grid.blocks_x.saturating_sub(x0));
    let src = &grid.grid.block_row(by)[x0 * l..(x0 + n) * l];
    let out = &mut out[..l * stride];
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::has_avx2() {
            // SAFETY: AVX2 is present (checked above); `src` holds `n`
            // blocks of `l` values and `out` `l` planes of `stride >= n`.
            done = unsafe { transpose_avx2(src, l, n, stride, out) };
        }
    }
    // Values `k < done` of blocks before `tail` are written already.
    let tail = if done > 0 { n / 8 * 8 } else { 0 };
    for (k, plane) in out.chunks_exact_mut(stride).enumerate() {
        let from = if k < done { tail } else { 0 };
        for (d, block) in plane[from..n]
            .iter_mut()
            .zip(src[from * l..].chunks_exact(l))
        {
            *d = block[k];
        }
        plane[n..].fill(0.0);
    }
}

/// Transposes values `0..8 * (l / 8)` of blocks `0..n / 8 * 8` of `src`
/// (blocks of `l` values) into planes of `out` (`stride` values each) with
/// 8 x 8 register transposes; returns how many values per block it wrote.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn transpose_avx2(src: &[f32], l: usize, n: usize, stride: usize, out: &mut [f32]) -> usize {
    use std::arch::x86_64::*;
    let groups = l / 8;
    assert!(src.len() >= n * l && out.len() >= l * stride && stride >= n);
    let sp = src.as_ptr();
    let op = out.as_mut_ptr();
    for i in (0..n / 8 * 8).step_by(8) {
        for g in 0..groups {
            // Row b: values 8g..8g+8 of block i + b.
            let r: [__m256; 8] =
                std::array::from_fn(|b| _mm256_loadu_ps(sp.add((i + b) * l + 8 * g)));
            let t0 = _mm256_unpacklo_ps(r[0], r[1]);
            let t1 = _mm256_unpackhi_ps(r[0], r[1]);
            let t2 = _mm256_unpacklo_ps(r[2], r[3]);
            let t3 = _mm256_unpackhi_ps(r[2], r[3]);
            let t4 = _mm256_unpacklo_ps(r[4], r[5]);
            let t5 = _mm256_unpackhi_ps(r[4], r[5]);
            let t6 = _mm256_unpacklo_ps(r[6], r[7]);
            let t7 = _mm256_unpackhi_ps(r[6], r[7]);
            let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            let c = [
                _mm256_permute2f128_ps::<0x20>(u0, u4),
                _mm256_permute2f128_ps::<0x20>(u1, u5),
                _mm256_permute2f128_ps::<0x20>(u2, u6),
                _mm256_permute2f128_ps::<0x20>(u3, u7),
                _mm256_permute2f128_ps::<0x31>(u0, u4),
                _mm256_permute2f128_ps::<0x31>(u1, u5),
                _mm256_permute2f128_ps::<0x31>(u2, u6),
                _mm256_permute2f128_ps::<0x31>(u3, u7),
            ];
            for (q, v) in c.into_iter().enumerate() {
                _mm256_storeu_ps(op.add((8 * g + q) * stride + i), v);
            }
        }
    }
    8 * groups
}

/// Adds template row `wr` (`bw` blocks of `l` weights) times the planes
/// at lanes `cx0 .. cx0 + N` to `a`, block after block, value after value.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn add_row<const N: usize, const FMA: bool>(
    a: &mut [f32; N],
    planes: &[f32],
    wr: &[f32],
    bw: usize,
    l: usize,
    stride: usize,
    cx0: usize,
) {
    let mut acc = *a;
    for j in 0..bw {
        let wj = &wr[j * l..(j + 1) * l];
        for (k, &w) in wj.iter().enumerate() {
            let start = k * stride + cx0 + j;
            let p: &[f32; N] = planes[start..start + N]
                .try_into()
                .expect("a strip's planes cover its runs");
            for v in 0..N {
                acc[v] = if FMA {
                    w.mul_add(p[v], acc[v])
                } else {
                    acc[v] + w * p[v]
                };
            }
        }
    }
    *a = acc;
}

/// Lanes of one half of a run: the unit of early rejection.
const HALF: usize = CHUNK / 2;

/// One band, in vertical strips of [`STRIP`] window positions, row by row
/// within a strip. A strip's ring holds the planes of the template's
/// `blocks_h` block rows over the strip's blocks only (about 0.5 MB for
/// the 3 x 11 block template of 36-value blocks), so it stays in the L2
/// cache from one window row to the next, which reuses all but one of its
/// block rows; a ring as wide as the grid (1.2 MB at the top level of a
/// 1080p frame at scale 1.5) was streamed from L3 once per window row.
/// Within a window row the template's rows are the outer loop (in `order`)
/// and runs of [`CHUNK`] windows the inner one; each run's partial sums
/// wait in `acc` between rows. Rejection goes by half runs: a half is
/// skipped from the step after all its windows were rejected, and a run
/// with one half alive is scored [`HALF`] lanes wide (so rejection saves
/// as much as with runs of [`HALF`], while whole runs keep twice the
/// independent sums in flight). Per window the additions are in the same
/// order as a run scored row after row, whatever the run and strip widths
/// (so the scores are bit-identical to the former whole-row order, tested).
#[inline(always)]
fn score_band_impl<const FMA: bool>(
    grid: &PlanarGrid<'_>,
    t: &Template<'_>,
    order: &[usize],
    thresholds: &[f32],
    cy0: usize,
    nx: usize,
    out: &mut [f32],
) {
    let bh = t.blocks_h;
    let bw = t.blocks_w;
    let l = t.block_len;
    let run = bw * l;
    let rows = out.len() / nx.max(1);
    let strip = STRIP.div_ceil(CHUNK) * CHUNK;
    // Blocks x0 .. x0 + strip + bw - 1 cover every lane of the strip's runs.
    let stride = strip + bw - 1;
    let row_len = l * stride;
    let mut ring = vec![0f32; bh * row_len];
    let n_halves = strip / HALF;
    let mut acc = vec![[0f32; HALF]; n_halves];
    let mut alive = vec![[true; HALF]; n_halves];
    let mut half_alive = vec![true; n_halves];
    for x0 in (0..nx).step_by(strip) {
        // Halves holding a window of the strip; a run's second half may not.
        let halves = (nx - x0).div_ceil(HALF).min(n_halves);
        let fill = |ring: &mut [f32], by: usize| {
            let slot = (by % bh) * row_len;
            fill_planes(grid, by, x0, stride, &mut ring[slot..slot + row_len]);
        };
        for by in cy0..cy0 + bh - 1 {
            fill(&mut ring, by);
        }
        for i in 0..rows {
            let cy = cy0 + i;
            fill(&mut ring, cy + bh - 1);
            acc[..halves].fill([t.bias; HALF]);
            alive[..halves].fill([true; HALF]);
            half_alive[..halves].fill(true);
            for (step, &r) in order.iter().enumerate() {
                let slot = ((cy + r) % bh) * row_len;
                let planes = &ring[slot..slot + row_len];
                let wr = &t.weights[r * run..(r + 1) * run];
                for h in (0..halves).step_by(2) {
                    let both = h + 1 < halves && half_alive[h] && half_alive[h + 1];
                    if both {
                        let mut a = [0f32; CHUNK];
                        a[..HALF].copy_from_slice(&acc[h]);
                        a[HALF..].copy_from_slice(&acc[h + 1]);
                        add_row::<CHUNK, FMA>(&mut a, planes, wr, bw, l, stride, h * HALF);
                        acc[h].copy_from_slice(&a[..HALF]);
                        acc[h + 1].copy_from_slice(&a[HALF..]);
                    } else {
                        for g in h..(h + 2).min(halves) {
                            if half_alive[g] {
                                add_row::<HALF, FMA>(
                                    &mut acc[g],
                                    planes,
                                    wr,
                                    bw,
                                    l,
                                    stride,
                                    g * HALF,
                                );
                            }
                        }
                    }
                }
                if let Some(&th) = thresholds.get(step) {
                    for g in 0..halves {
                        if !half_alive[g] {
                            continue;
                        }
                        let (al, a) = (&mut alive[g], &acc[g]);
                        let mut any = false;
                        for v in 0..HALF {
                            al[v] &= a[v] >= th;
                            any |= al[v];
                        }
                        half_alive[g] = any;
                    }
                }
            }
            let end = (x0 + strip).min(nx);
            let row = &mut out[i * nx + x0..i * nx + end];
            for (g, dst) in row.chunks_mut(HALF).enumerate() {
                for (v, d) in dst.iter_mut().enumerate() {
                    *d = if half_alive[g] && alive[g][v] {
                        acc[g][v]
                    } else {
                        f32::NEG_INFINITY
                    };
                }
            }
        }
    }
}

/// The scoring loop before strips (whole-row ring, 32 windows per run),
/// kept to test that the strips give bit-identical scores.
#[cfg(test)]
mod reference {
    use super::{PlanarGrid, Rejection, Template};

    const CHUNK: usize = 32;

    struct Ring {
        data: Vec<f32>,
        row_len: usize,
        bh: usize,
    }

    impl Ring {
        fn row(&self, by: usize) -> &[f32] {
            let k = by % self.bh;
            &self.data[k * self.row_len..(k + 1) * self.row_len]
        }

        fn fill(&mut self, grid: &PlanarGrid<'_>, by: usize) {
            let k = by % self.bh;
            let n = self.row_len;
            let l = grid.block_len;
            let stride = n / l;
            let src = grid.grid.block_row(by);
            let out = &mut self.data[k * n..(k + 1) * n];
            for (k, plane) in out.chunks_exact_mut(stride).enumerate() {
                for (d, block) in plane.iter_mut().zip(src.chunks_exact(l)) {
                    *d = block[k];
                }
            }
        }
    }

    /// The former [`super::correlate`], one band, FMA on or off.
    pub(super) fn correlate_old<const FMA: bool>(
        grid: &PlanarGrid<'_>,
        t: &Template<'_>,
        reject: Option<&Rejection<'_>>,
    ) -> Vec<f32> {
        let nx = grid.blocks_x - t.blocks_w + 1;
        let ny = grid.blocks_y - t.blocks_h + 1;
        let natural: Vec<usize> = (0..t.blocks_h).collect();
        let (order, thresholds): (&[usize], &[f32]) = match reject {
            Some(r) => (r.order, r.thresholds),
            None => (&natural, &[]),
        };
        let mut out = vec![f32::NEG_INFINITY; nx * ny];
        score_band_old::<FMA>(grid, t, order, thresholds, 0, nx, &mut out);
        out
    }

    /// One band, row by row. Within a window row the template's rows are the
    /// outer loop (in `order`) and runs of [`CHUNK`] windows the inner one, so
    /// that one block row's planes stream through the cache at a time; each
    /// run's partial sums wait in `acc` between rows. A run is skipped from the
    /// step after all its windows were rejected. Per window the additions are
    /// in the same order as a run scored row after row.
    pub(super) fn score_band_old<const FMA: bool>(
        grid: &PlanarGrid<'_>,
        t: &Template<'_>,
        order: &[usize],
        thresholds: &[f32],
        cy0: usize,
        nx: usize,
        out: &mut [f32],
    ) {
        let bh = t.blocks_h;
        let l = t.block_len;
        let run = t.blocks_w * l;
        let stride = grid.blocks_x + CHUNK;
        let mut ring = Ring {
            data: vec![0f32; bh * grid.block_len * stride],
            row_len: grid.block_len * stride,
            bh,
        };
        for by in cy0..cy0 + bh - 1 {
            ring.fill(grid, by);
        }
        let n_runs = nx.div_ceil(CHUNK);
        let mut acc = vec![[0f32; CHUNK]; n_runs];
        let mut alive = vec![[true; CHUNK]; n_runs];
        let mut run_alive = vec![true; n_runs];
        for (i, row) in out.chunks_exact_mut(nx).enumerate() {
            let cy = cy0 + i;
            ring.fill(grid, cy + bh - 1);
            acc.fill([t.bias; CHUNK]);
            alive.fill([true; CHUNK]);
            run_alive.fill(true);
            for (step, &r) in order.iter().enumerate() {
                let planes = ring.row(cy + r);
                let wr = &t.weights[r * run..(r + 1) * run];
                let th = thresholds.get(step).copied();
                for c in 0..n_runs {
                    if !run_alive[c] {
                        continue;
                    }
                    let mut a = acc[c];
                    let cx0 = c * CHUNK;
                    for j in 0..t.blocks_w {
                        let wj = &wr[j * l..(j + 1) * l];
                        for (k, &w) in wj.iter().enumerate() {
                            let start = k * stride + cx0 + j;
                            let p: &[f32; CHUNK] = planes[start..start + CHUNK]
                                .try_into()
                                .expect("planes are padded by CHUNK");
                            for v in 0..CHUNK {
                                a[v] = if FMA {
                                    w.mul_add(p[v], a[v])
                                } else {
                                    a[v] + w * p[v]
                                };
                            }
                        }
                    }
                    acc[c] = a;
                    if let Some(th) = th {
                        let al = &mut alive[c];
                        let mut any = false;
                        for v in 0..CHUNK {
                            al[v] &= a[v] >= th;
                            any |= al[v];
                        }
                        run_alive[c] = any;
                    }
                }
            }
            for (c, dst) in row.chunks_mut(CHUNK).enumerate() {
                for (v, d) in dst.iter_mut().enumerate() {
                    *d = if run_alive[c] && alive[c][v] {
                        acc[c][v]
                    } else {
                        f32::NEG_INFINITY
                    };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hog::HogParams;
    use image::{Rgb, RgbImage};

    fn grid() -> HogGrid {
        let img = RgbImage::from_fn(300, 61, |x, y| {
            Rgb([
                ((x * 7) ^ (y * 13)) as u8,
                ((x * y) % 253) as u8,
                (x + 3 * y) as u8,
            ])
        });
        HogGrid::compute(
            &img,
            &HogParams {
                cell: 4,
                ..HogParams::default()
            },
        )
    }

    fn naive(g: &HogGrid, t: &Template<'_>, cx: usize, cy: usize) -> f32 {
        let run = t.blocks_w * t.block_len;
        let mut s = t.bias;
        for r in 0..t.blocks_h {
            let d = g.block_run(cx, cy + r, t.blocks_w);
            for (a, b) in d.iter().zip(&t.weights[r * run..(r + 1) * run]) {
                s += a * b;
            }
        }
        s
    }

    /// The template of `bw x bh` blocks of `l` values over `w`.
    fn template(w: &[f32], bias: f32, bw: usize, bh: usize, l: usize) -> Template<'_> {
        Template {
            weights: w,
            bias,
            blocks_w: bw,
            blocks_h: bh,
            block_len: l,
        }
    }

    /// `n` fixed pseudo-random weights of both signs: `((i * mul) % m - m / 2) * scale`.
    fn weights(n: usize, mul: usize, m: usize, scale: f32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i * mul % m) as f32 - (m / 2) as f32) * scale)
            .collect()
    }

    #[test]
    fn correlation_equals_per_window_dot_products() {
        let g = grid();
        let l = g.block_len();
        let (bw, bh) = (3, 5);
        let w = weights(bw * bh * l, 31, 19, 0.03);
        let t = template(&w, -0.25, bw, bh, l);
        let pg = PlanarGrid::new(&g);
        let (nx, ny, s) = correlate(&pg, &t, None);
        assert_eq!((nx, ny), (g.blocks_x() - bw + 1, g.blocks_y() - bh + 1));
        assert!(nx > CHUNK, "the test must cover more than one chunk");
        for cy in 0..ny {
            for cx in 0..nx {
                let want = naive(&g, &t, cx, cy);
                assert!((s[cy * nx + cx] - want).abs() < 1e-4, "({cx}, {cy})");
            }
        }
    }

    #[test]
    fn rejection_drops_exactly_the_windows_whose_partial_sums_fall_short() {
        let g = grid();
        let l = g.block_len();
        let (bw, bh) = (2, 4);
        let w = weights(bw * bh * l, 17, 23, 0.02);
        let t = template(&w, 0.1, bw, bh, l);
        let order = [2usize, 0, 3, 1];
        let thresholds = [0.05f32, 0.0, 0.1];
        let pg = PlanarGrid::new(&g);
        let (nx, ny, s) = correlate(
            &pg,
            &t,
            Some(&Rejection {
                order: &order,
                thresholds: &thresholds,
            }),
        );
        let run = bw * l;
        let (mut kept, mut dropped) = (0, 0);
        for cy in 0..ny {
            for cx in 0..nx {
                let mut partial = t.bias;
                let (mut ok, mut tie) = (true, false);
                for (k, &r) in order.iter().enumerate() {
                    let d = g.block_run(cx, cy + r, bw);
                    partial += d
                        .iter()
                        .zip(&w[r * run..(r + 1) * run])
                        .map(|(a, b)| a * b)
                        .sum::<f32>();
                    if let Some(&th) = thresholds.get(k) {
                        // Near a tie the order of the additions decides: skip those.
                        tie |= (partial - th).abs() < 1e-4;
                        ok &= partial >= th;
                    }
                }
                if tie {
                    continue;
                }
                let got = s[cy * nx + cx];
                if ok {
                    kept += 1;
                    assert!((got - naive(&g, &t, cx, cy)).abs() < 1e-4);
                } else {
                    dropped += 1;
                    assert_eq!(got, f32::NEG_INFINITY, "({cx}, {cy}) should be rejected");
                }
            }
        }
        assert!(kept > 0 && dropped > 0, "kept {kept}, dropped {dropped}");
    }

    #[test]
    fn bands_and_ring_slots_on_a_tall_grid_give_the_dot_products() {
        // Tall enough for several bands of window rows (and ring wrap-arounds)
        // whatever the thread count; rows go in a shuffled order with
        // rejection so that both paths cross band seams.
        let img = RgbImage::from_fn(150, 420, |x, y| {
            Rgb([
                ((x * 5) ^ (y * 3)) as u8,
                ((x + y * y) % 251) as u8,
                (x * y) as u8,
            ])
        });
        let g = HogGrid::compute(
            &img,
            &HogParams {
                cell: 4,
                ..HogParams::default()
            },
        );
        let l = g.block_len();
        let (bw, bh) = (3, 3);
        let w = weights(bw * bh * l, 13, 29, 0.025);
        let t = template(&w, 0.05, bw, bh, l);
        let pg = PlanarGrid::new(&g);
        let (nx, ny, s) = correlate(&pg, &t, None);
        assert!(ny > 8 * bh * 2, "the test must span several bands");
        for cy in 0..ny {
            for cx in 0..nx {
                let want = naive(&g, &t, cx, cy);
                assert!((s[cy * nx + cx] - want).abs() < 1e-4, "({cx}, {cy})");
            }
        }
        let order = [1usize, 2, 0];
        let th = [-1e9f32, -1e9];
        let (_, _, e) = correlate(
            &pg,
            &t,
            Some(&Rejection {
                order: &order,
                thresholds: &th,
            }),
        );
        // Nothing is rejected at such thresholds: the same scores up to rounding.
        for (a, b) in e.iter().zip(&s) {
            assert!((a - b).abs() < 1e-4);
        }
    }

    #[test]
    fn strips_give_bit_identical_scores_to_the_whole_row_loop() {
        // Wider than two strips, with a partial last strip and run, and a
        // template of the detectors' shape (3 x 11 blocks).
        let img = RgbImage::from_fn(2200, 90, |x, y| {
            Rgb([
                ((x * 3) ^ (y * 11)) as u8,
                ((x + 2 * y * y) % 241) as u8,
                (x * y / 7) as u8,
            ])
        });
        let g = HogGrid::compute(
            &img,
            &HogParams {
                cell: 4,
                ..HogParams::default()
            },
        );
        let l = g.block_len();
        let (bw, bh) = (3, 11);
        let w = weights(bw * bh * l, 37, 41, 0.01);
        let t = template(&w, -0.3, bw, bh, l);
        let pg = PlanarGrid::new(&g);
        let order: Vec<usize> = (0..bh).map(|r| (r * 7) % bh).collect();
        // Thresholds at the median partial sums, so that many windows are
        // rejected at each step and some runs die.
        let (_, _, full) = correlate(&pg, &t, None);
        let mut sorted = full.clone();
        sorted.sort_by(f32::total_cmp);
        let th: Vec<f32> = (1..bh)
            .map(|k| sorted[sorted.len() / 2] * k as f32 / bh as f32)
            .collect();
        let rej = Rejection {
            order: &order,
            thresholds: &th,
        };
        #[cfg(target_arch = "x86_64")]
        let fma = crate::simd::has_avx2();
        #[cfg(not(target_arch = "x86_64"))]
        let fma = false;
        for reject in [None, Some(&rej)] {
            let (nx, ny, new) = correlate(&pg, &t, reject);
            assert!(nx > 2 * STRIP && nx % STRIP != 0 && ny > 1);
            let old = if fma {
                reference::correlate_old::<true>(&pg, &t, reject)
            } else {
                reference::correlate_old::<false>(&pg, &t, reject)
            };
            assert_eq!(new.len(), old.len());
            let rejected = new.iter().filter(|v| **v == f32::NEG_INFINITY).count();
            if reject.is_some() {
                assert!(rejected > 0 && rejected < new.len(), "{rejected}");
            }
            for (i, (a, b)) in new.iter().zip(&old).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "window {i}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn a_template_that_does_not_fit_gives_no_scores() {
        let g = grid();
        let pg = PlanarGrid::new(&g);
        let w = vec![0.0; 3];
        let t = template(&w, 0.0, 1, 1, g.block_len());
        assert_eq!(correlate(&pg, &t, None), (0, 0, Vec::new()));
    }
}
