//! Correlating a linear template with a HOG block grid, vectorised across
//! window positions.
//!
//! The score of the window whose top-left block is `(cx, cy)` is
//! `bias + sum_{r, j, k} w[r][j][k] * block(cx + j, cy + r)[k]` over the
//! template's block rows `r`, block columns `j` and block values `k`. Dot
//! products per window (the obvious way) spend much of their time in
//! horizontal sums and in the tail of a 36-value block. Here the grid is
//! first transposed, block row by block row, into *planes*: for each value
//! `k`, the `k`-th value of every block of the row, contiguous in `bx`
//! ([`PlanarGrid`]). A run of [`CHUNK`] neighbouring windows then gains
//! `w[r][j][k] * plane_k[cx + j ..]` as one broadcast multiply-add over
//! [`CHUNK`] lanes, with the partial sums held in registers for the whole
//! template.
//!
//! With early rejection ([`correlate`] given thresholds) the template's rows
//! are added in the given order; after each row but the last a window whose
//! partial sum is below that step's threshold is rejected, and a run stops
//! as soon as all its windows are. Rejected windows score `-inf`, the others
//! their full score (up to the order of float additions).
//!
//! This module knows nothing of training, pyramids or detections.

use rayon::prelude::*;

use crate::hog::HogGrid;

/// Window positions scored together (four AVX registers of `f32`).
pub const CHUNK: usize = 32;

/// A [`HogGrid`]'s blocks rearranged for [`correlate`]: block row `by`
/// holds `block_len` planes of `stride` values, plane `k` holding value `k`
/// of blocks `0..blocks_x` followed by zero padding.
#[derive(Debug, Clone)]
pub struct PlanarGrid {
    blocks_x: usize,
    blocks_y: usize,
    block_len: usize,
    stride: usize,
    data: Vec<f32>,
}

impl PlanarGrid {
    /// Transposes `grid` (in parallel over block rows).
    pub fn new(grid: &HogGrid) -> Self {
        let (bx, by, l) = (grid.blocks_x(), grid.blocks_y(), grid.block_len());
        let stride = bx + CHUNK;
        let mut data = vec![0f32; by * l * stride];
        if bx > 0 && l > 0 {
            data.par_chunks_mut(l * stride)
                .enumerate()
                .for_each(|(row, out)| {
                    let src = grid.block_row(row);
                    for (b, block) in src.chunks_exact(l).enumerate() {
                        for (k, &v) in block.iter().enumerate() {
                            out[k * stride + b] = v;
                        }
                    }
                });
        }
        Self {
            blocks_x: bx,
            blocks_y: by,
            block_len: l,
            stride,
            data,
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

    /// The planes of block row `by`.
    fn row(&self, by: usize) -> &[f32] {
        let n = self.block_len * self.stride;
        &self.data[by * n..(by + 1) * n]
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
    grid: &PlanarGrid,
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
    scores.par_chunks_mut(nx).enumerate().for_each(|(cy, row)| {
        for cx0 in (0..nx).step_by(CHUNK) {
            let out = run_chunk(grid, t, order, thresholds, cx0, cy);
            let n = CHUNK.min(nx - cx0);
            row[cx0..cx0 + n].copy_from_slice(&out[..n]);
        }
    });
    (nx, ny, scores)
}

/// Scores of windows `cx0 .. cx0 + CHUNK` of window row `cy` (lanes past the
/// row's end hold garbage the caller drops).
#[inline]
fn run_chunk(
    grid: &PlanarGrid,
    t: &Template<'_>,
    order: &[usize],
    thresholds: &[f32],
    cx0: usize,
    cy: usize,
) -> [f32; CHUNK] {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            return unsafe { run_chunk_avx2(grid, t, order, thresholds, cx0, cy) };
        }
    }
    run_chunk_impl::<false>(grid, t, order, thresholds, cx0, cy)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_chunk_avx2(
    grid: &PlanarGrid,
    t: &Template<'_>,
    order: &[usize],
    thresholds: &[f32],
    cx0: usize,
    cy: usize,
) -> [f32; CHUNK] {
    run_chunk_impl::<true>(grid, t, order, thresholds, cx0, cy)
}

/// `FMA`: fused multiply-adds (only where the CPU has them: elsewhere
/// `mul_add` is a slow library call).
#[inline(always)]
fn run_chunk_impl<const FMA: bool>(
    grid: &PlanarGrid,
    t: &Template<'_>,
    order: &[usize],
    thresholds: &[f32],
    cx0: usize,
    cy: usize,
) -> [f32; CHUNK] {
    let l = t.block_len;
    let run = t.blocks_w * l;
    let stride = grid.stride;
    let mut acc = [t.bias; CHUNK];
    let mut alive = [true; CHUNK];
    for (step, &r) in order.iter().enumerate() {
        let planes = grid.row(cy + r);
        let wr = &t.weights[r * run..(r + 1) * run];
        for j in 0..t.blocks_w {
            let wj = &wr[j * l..(j + 1) * l];
            for (k, &w) in wj.iter().enumerate() {
                let start = k * stride + cx0 + j;
                let p: &[f32; CHUNK] = planes[start..start + CHUNK]
                    .try_into()
                    .expect("planes are padded by CHUNK");
                for v in 0..CHUNK {
                    acc[v] = if FMA {
                        w.mul_add(p[v], acc[v])
                    } else {
                        acc[v] + w * p[v]
                    };
                }
            }
        }
        if let Some(&th) = thresholds.get(step) {
            let mut any = false;
            for v in 0..CHUNK {
                alive[v] &= acc[v] >= th;
                any |= alive[v];
            }
            if !any {
                return [f32::NEG_INFINITY; CHUNK];
            }
        }
    }
    for v in 0..CHUNK {
        if !alive[v] {
            acc[v] = f32::NEG_INFINITY;
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hog::HogParams;
    use image::{Rgb, RgbImage};

    fn grid() -> HogGrid {
        let img = RgbImage::from_fn(173, 61, |x, y| {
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
        let t = Template {
            weights: &w,
            bias: -0.25,
            blocks_w: bw,
            blocks_h: bh,
            block_len: l,
        };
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
        let t = Template {
            weights: &w,
            bias: 0.1,
            blocks_w: bw,
            blocks_h: bh,
            block_len: l,
        };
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
    fn a_template_that_does_not_fit_gives_no_scores() {
        let g = grid();
        let pg = PlanarGrid::new(&g);
        let w = vec![0.0; 3];
        let t = Template {
            weights: &w,
            bias: 0.0,
            blocks_w: 1,
            blocks_h: 1,
            block_len: g.block_len(),
        };
        assert_eq!(correlate(&pg, &t, None), (0, 0, Vec::new()));
    }
}
