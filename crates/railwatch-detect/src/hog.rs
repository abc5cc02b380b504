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
//! With [`HogFeatures::Felzenszwalb`] the cells are the same (signed bins)
//! but each "block" is Felzenszwalb, Girshick, McAllester and Ramanan's
//! 31-value cell feature (PAMI 2010, the "fhog" of dlib and of the DPM
//! code, written from the article): the `3 x 3`-cell block describes its
//! centre cell, whose histogram is normalised by each of the four `2 x 2`
//! cell groups around it (energies of the contrast-insensitive histogram),
//! clipped at [`HogParams::clip`], and summed over the four normalisations
//! into `bins` contrast-sensitive and `bins / 2` contrast-insensitive
//! values, plus four texture values (the clipped signed histogram summed per
//! normalisation). Blocks step by one cell as in Dalal and Triggs' layout,
//! so windows, offsets and classifiers need nothing else.
//!
//! Pixels right of / below the last whole cell are ignored. The work is split
//! into horizontal bands of cell rows run in parallel with rayon; one band is
//! a handful of cache-friendly row passes (deinterleave, gradient, angle,
//! vote). Two implementations give the same grid up to float rounding
//! (tested to 1e-5 of the largest value):
//! - on x86-64 with AVX2 and FMA (checked at run time), the `fast` module:
//!   16-bit integer gradients, the votes of every possible 8-bit gradient
//!   read from a table computed once per (bins, signed), one 8-float
//!   read-modify-write per pixel, and register-only block normalisation
//!   (for the default 9 bins and 2x2 blocks);
//! - elsewhere a portable path, written so that the compiler vectorises the
//!   deinterleave, gradient and angle passes.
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
    /// `Some(t)`: pyramid levels of scale `s >= t` (`t >= 1`; and training
    /// crops that would be upsampled by as much) are computed from the
    /// image at half that scale with cells of half the side (`cell` must be
    /// even), instead of from an upsampled image: the same cells over the
    /// same image area, for a quarter of the pixels, with gradients at the
    /// resolution of the image at `s / 2` (close to its own when `s` is
    /// near 2; coarser when `s` is near 1). Blocks are normalised as for
    /// `cell`. `None`, what model files without the field load as, upsamples.
    pub half_cells_from: Option<f32>,
    /// What a block vector holds (see [`HogFeatures`]); model files without
    /// the field hold Dalal and Triggs blocks.
    pub features: HogFeatures,
}

/// What each block vector of a [`HogGrid`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HogFeatures {
    /// Dalal and Triggs: the `block x block` cell histograms, L2-Hys
    /// normalised together (`block * block * bins` values).
    #[default]
    DalalTriggs,
    /// Felzenszwalb et al.'s cell feature (see the module documentation):
    /// needs signed gradients, an even `bins` (18 in the article) and
    /// `block` 3; `bins + bins / 2 + 4` values (31 for 18 bins).
    Felzenszwalb,
}

impl HogParams {
    /// Felzenszwalb et al.'s 31-value features on `cell`-pixel cells: 18
    /// signed bins, 3-cell blocks, clip 0.2.
    ///
    /// ```
    /// use railwatch_detect::hog::HogParams;
    /// let p = HogParams::felzenszwalb(4);
    /// assert_eq!(p.block_len(), 31);
    /// assert!(p.is_valid());
    /// ```
    pub fn felzenszwalb(cell: usize) -> Self {
        Self {
            cell,
            bins: 18,
            signed: true,
            block: 3,
            clip: 0.2,
            half_cells_from: None,
            features: HogFeatures::Felzenszwalb,
        }
    }
}

impl Default for HogParams {
    fn default() -> Self {
        Self {
            cell: 8,
            bins: 9,
            signed: false,
            block: 2,
            clip: 0.2,
            half_cells_from: None,
            features: HogFeatures::DalalTriggs,
        }
    }
}

impl HogParams {
    /// Length of one block vector: `block * block * bins`, or for
    /// [`HogFeatures::Felzenszwalb`] `bins + bins / 2 + 4`.
    pub fn block_len(&self) -> usize {
        match self.features {
            HogFeatures::DalalTriggs => self.block * self.block * self.bins,
            HogFeatures::Felzenszwalb => self.bins + self.bins / 2 + 4,
        }
    }

    /// Side in pixels of the cells a grid of these parameters is computed
    /// with: `cell`, or with `half_cells` (see [`HogGrid::compute_half_cells`])
    /// half of it, unless the parameters are invalid or the cell odd.
    pub fn computed_cell(&self, half_cells: bool) -> usize {
        if half_cells && self.is_valid() && self.cell % 2 == 0 {
            self.cell / 2
        } else {
            self.cell
        }
    }

    /// True when the level at `scale` is computed with half-size cells
    /// (see [`Self::half_cells_from`]; needs an even cell).
    pub fn half_cells_at(&self, scale: f64) -> bool {
        self.cell % 2 == 0 && self.half_cells_from.is_some_and(|t| scale >= f64::from(t))
    }

    /// True when the parameters can make a grid (positive cell, bins and
    /// block; an even cell and a finite threshold of at least 1 when
    /// [`Self::half_cells_from`] is set; for [`HogFeatures::Felzenszwalb`]
    /// signed gradients, even bins and 3-cell blocks).
    pub fn is_valid(&self) -> bool {
        self.problem().is_none()
    }

    /// What makes the parameters unable to make a grid, for error
    /// messages; `None` when they are valid.
    ///
    /// ```
    /// use railwatch_detect::hog::HogParams;
    /// let p = HogParams { cell: 5, half_cells_from: Some(1.0), ..HogParams::default() };
    /// assert!(p.problem().unwrap().contains("even cell"));
    /// assert_eq!(HogParams::default().problem(), None);
    /// ```
    pub fn problem(&self) -> Option<String> {
        if self.cell < 1 || self.bins < 2 || self.block < 1 {
            return Some(format!(
                "cell {}, bins {} and block {} must be at least 1, 2 and 1",
                self.cell, self.bins, self.block
            ));
        }
        if !(self.clip.is_finite() && self.clip > 0.0) {
            return Some(format!("clip {} must be a positive number", self.clip));
        }
        if self.features == HogFeatures::Felzenszwalb
            && !(self.signed && self.bins % 2 == 0 && self.block == 3)
        {
            return Some(format!(
                "Felzenszwalb features need signed gradients, an even number of bins and 3-cell blocks, not signed {}, bins {}, block {}",
                self.signed, self.bins, self.block
            ));
        }
        match self.half_cells_from {
            Some(t) if !(t.is_finite() && t >= 1.0) => {
                Some(format!("half_cells_from {t} must be a scale of at least 1"))
            }
            Some(_) if self.cell % 2 != 0 => Some(format!(
                "half_cells_from needs an even cell, not {}",
                self.cell
            )),
            _ => None,
        }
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

/// Asks Linux to back the 2 MiB-aligned part of `[ptr, ptr + len)` (memory
/// of one not yet touched allocation) with transparent huge pages, so that
/// filling tens of megabytes of grid does not take one page fault per
/// 4 KiB. Advisory only: failures are ignored; a no-op elsewhere.
#[allow(unused_variables)]
fn advise_huge_pages(ptr: *mut u8, len: usize) {
    #[cfg(target_os = "linux")]
    {
        extern "C" {
            fn madvise(addr: *mut std::ffi::c_void, len: usize, advice: i32) -> i32;
        }
        const MADV_HUGEPAGE: i32 = 14;
        const HUGE: usize = 2 << 20;
        let start = (ptr as usize).div_ceil(HUGE) * HUGE;
        let end = (ptr as usize + len) / HUGE * HUGE;
        if end > start {
            // SAFETY: the range lies inside one live allocation of ours;
            // MADV_HUGEPAGE changes neither its contents nor its validity.
            unsafe { madvise(start as *mut std::ffi::c_void, end - start, MADV_HUGEPAGE) };
        }
    }
}

/// The memory of a [`HogGrid`], kept to compute another grid into (see
/// [`HogGrid::compute_reusing`]). Its contents mean nothing.
#[derive(Debug, Default)]
pub struct HogBuffers {
    cells: Vec<f32>,
    blocks: Vec<f32>,
}

impl HogBuffers {
    /// Bytes held.
    pub fn bytes(&self) -> usize {
        (self.cells.capacity() + self.blocks.capacity()) * std::mem::size_of::<f32>()
    }
}

/// Sets `v`'s length to `n`, zero-filling only what it did not hold: the
/// caller overwrites every value.
pub(crate) fn resize_without_clearing<T: Copy + Default>(v: &mut Vec<T>, n: usize) {
    if v.len() >= n {
        v.truncate(n);
    } else {
        v.resize(n, T::default());
    }
}

/// A dense grid of HOG cells and L2-Hys normalised blocks of one image.
///
/// Layout: block `(bx, by)` occupies `block_len` consecutive `f32` starting
/// at `(by * blocks_x + bx) * block_len`; inside a Dalal-Triggs block, cells
/// are row-major (`cy` outer, `cx` inner) and each cell holds `bins` values;
/// a Felzenszwalb block holds the features of its centre cell (see the
/// module documentation).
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
        Self::compute_reusing(img, p, HogBuffers::default())
    }

    /// [`Self::compute`] writing into the memory of `buffers` (taken from an
    /// earlier grid with [`Self::into_buffers`]) instead of allocating: the
    /// same grid, value for value.
    ///
    /// The grid of a 1080p level at 1.9x with 4-px cells takes about 80 MB;
    /// allocating it afresh for every level costs a page fault per 4 KiB
    /// touched. Buffers that are large enough are reused without being
    /// cleared (every value is written).
    ///
    /// ```
    /// use railwatch_detect::hog::{HogBuffers, HogGrid, HogParams};
    /// let p = HogParams::default();
    /// let big = image::RgbImage::from_fn(96, 64, |x, y| image::Rgb([(x * y) as u8; 3]));
    /// let small = image::RgbImage::from_fn(64, 32, |x, _| image::Rgb([(x * 4) as u8; 3]));
    /// let buffers = HogGrid::compute(&big, &p).into_buffers();
    /// assert_eq!(HogGrid::compute_reusing(&small, &p, buffers), HogGrid::compute(&small, &p));
    /// ```
    pub fn compute_reusing(img: &RgbImage, p: &HogParams, buffers: HogBuffers) -> HogGrid {
        Self::compute_rows_reusing(img, p, false, 0..usize::MAX, buffers)
    }

    /// The grid of `p` over an image at twice the scale of `img`, computed
    /// from `img` with cells of `p.cell / 2` pixels (see
    /// [`HogParams::half_cells_from`]): `img.width() / (p.cell / 2)`
    /// cells per row, blocks normalised as for `p`, labelled with `p`.
    /// Falls back to [`Self::compute_reusing`] for an odd cell.
    pub fn compute_half_cells(img: &RgbImage, p: &HogParams, buffers: HogBuffers) -> HogGrid {
        Self::compute_rows_reusing(img, p, true, 0..usize::MAX, buffers)
    }

    /// Cell rows `rows` of the grid [`Self::compute_reusing`] makes of `img`
    /// (with `half_cells`, of the grid [`Self::compute_half_cells`] makes), as
    /// a grid of their own: the same cell histograms value for value (each
    /// cell still gets the votes of the pixels above and below `rows`), and
    /// the blocks of those rows. Rows past the image's last whole cell are
    /// left out. This is how a level too large for memory is built in bands
    /// (see [`crate::pyramid::Banding`]).
    ///
    /// ```
    /// use railwatch_detect::hog::{HogBuffers, HogGrid, HogParams};
    /// let p = HogParams::default();
    /// let img = image::RgbImage::from_fn(64, 96, |x, y| image::Rgb([(x * y) as u8; 3]));
    /// let whole = HogGrid::compute(&img, &p);
    /// let band = HogGrid::compute_rows_reusing(&img, &p, false, 3..9, HogBuffers::default());
    /// assert_eq!(band.cells_y(), 6);
    /// assert_eq!(band.block_run(0, 0, 2), whole.block_run(0, 3, 2));
    /// ```
    pub fn compute_rows_reusing(
        img: &RgbImage,
        p: &HogParams,
        half_cells: bool,
        rows: std::ops::Range<usize>,
        buffers: HogBuffers,
    ) -> HogGrid {
        let q = HogParams {
            cell: p.computed_cell(half_cells),
            ..*p
        };
        let valid = p.is_valid();
        let cells_x = if valid {
            img.width() as usize / q.cell
        } else {
            0
        };
        let cells_y = if valid {
            img.height() as usize / q.cell
        } else {
            0
        };
        let r0 = rows.start.min(cells_y);
        let n = rows.end.min(cells_y).saturating_sub(r0);
        let cells = compute_cells_rows_into(img, &q, cells_x, cells_y, r0, n, false, buffers.cells);
        Self::from_cells_reusing(p, cells_x, n, cells, buffers.blocks)
    }

    /// The grid's memory, for [`Self::compute_reusing`].
    pub fn into_buffers(self) -> HogBuffers {
        HogBuffers {
            cells: self.cells,
            blocks: self.blocks,
        }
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

    /// The grid's cell histograms only: its blocks are dropped, the cells moved.
    pub(crate) fn into_cells_only(self) -> HogGrid {
        HogGrid {
            blocks_x: 0,
            blocks_y: 0,
            blocks: Vec::new(),
            ..self
        }
    }

    /// The grid's cell histograms, moved out.
    pub(crate) fn into_cell_histograms(self) -> Vec<f32> {
        self.cells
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
        Self::from_cells_reusing(p, cells_x, cells_y, cells, Vec::new())
    }

    /// [`Self::from_cells`] writing the blocks into the memory of `blocks`.
    fn from_cells_reusing(
        p: &HogParams,
        cells_x: usize,
        cells_y: usize,
        cells: Vec<f32>,
        blocks: Vec<f32>,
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
            blocks,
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
            self.blocks.clear();
            return;
        }
        let l = p.block_len();
        let eps = EPS_PER_PIXEL * (p.block * p.block * p.cell * p.cell) as f32;
        let eps2 = eps * eps;
        let cells = &self.cells;
        let cells_x = self.cells_x;
        let n = bx_n * by_n * l;
        let mut blocks = std::mem::take(&mut self.blocks);
        blocks.clear();
        if blocks.capacity() < n {
            blocks = Vec::with_capacity(n);
            advise_huge_pages(blocks.as_mut_ptr() as *mut u8, n * 4);
        }
        if p.features == HogFeatures::Felzenszwalb {
            // The normaliser of a 2 x 2 cell group is the squared norm of
            // its contrast-insensitive histograms: a Dalal-Triggs block's.
            let eps = EPS_PER_PIXEL * (4 * p.cell * p.cell) as f32;
            let norms = felzenszwalb_group_norms(cells, cells_x, self.cells_y, p.bins, eps * eps);
            blocks.spare_capacity_mut()[..n]
                .par_chunks_mut(bx_n * l)
                .enumerate()
                .for_each(|(by, row)| felzenszwalb_row(cells, cells_x, &p, by, &norms, row));
            // SAFETY: every value of every row chunk was written above.
            unsafe { blocks.set_len(n) };
            self.blocks = blocks;
            return;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if p.bins == 9 && p.block == 2 && crate::simd::has_avx2() {
                blocks.spare_capacity_mut()[..n]
                    .par_chunks_mut(bx_n * l)
                    .enumerate()
                    .for_each(|(by, row)| {
                        // SAFETY: AVX2 and FMA are present (checked above); `row`
                        // holds the `bx_n * 36` floats of block row `by` < `by_n`,
                        // whose cells rows `by`, `by + 1` exist.
                        unsafe {
                            fast::block_row_9x2(
                                cells,
                                cells_x,
                                by,
                                eps2,
                                p.clip,
                                row.as_mut_ptr() as *mut f32,
                                bx_n,
                            )
                        }
                    });
                // SAFETY: every row chunk was written in full above.
                unsafe { blocks.set_len(n) };
                self.blocks = blocks;
                return;
            }
        }
        blocks.resize(n, 0.0);
        blocks
            .par_chunks_mut(bx_n * l)
            .enumerate()
            .for_each(|(by, row)| block_row(cells, cells_x, &p, by, eps2, row));
        self.blocks = blocks;
    }
}

/// Texture weight of Felzenszwalb et al.'s features: `1 / sqrt(18)`.
const FELZENSZWALB_TEXTURE: f32 = 0.2357;

/// The inverse norms `1 / sqrt(energy + eps2)` of every 2 x 2 group of
/// cells (`(cells_y - 1) * (cells_x - 1)`, row-major by the group's top-left
/// cell), the energy being the squared norm of the group's
/// contrast-insensitive histograms.
fn felzenszwalb_group_norms(
    cells: &[f32],
    cells_x: usize,
    cells_y: usize,
    bins: usize,
    eps2: f32,
) -> Vec<f32> {
    let half = bins / 2;
    let energy: Vec<f32> = cells
        .par_chunks(bins * cells_x)
        .flat_map_iter(|row| {
            row.chunks_exact(bins).map(move |h| {
                let (a, b) = h.split_at(half);
                a.iter().zip(b).map(|(x, y)| (x + y) * (x + y)).sum::<f32>()
            })
        })
        .collect();
    let gx_n = cells_x.saturating_sub(1);
    (0..cells_y.saturating_sub(1))
        .into_par_iter()
        .flat_map_iter(|gy| {
            let (up, down) = (&energy[gy * cells_x..], &energy[(gy + 1) * cells_x..]);
            (0..gx_n)
                .map(move |gx| 1.0 / (up[gx] + up[gx + 1] + down[gx] + down[gx + 1] + eps2).sqrt())
        })
        .collect()
}

/// Fills one row of Felzenszwalb blocks (block row `by`, centre cells in
/// cell row `by + 1`) from the signed cell histograms and the inverse group
/// norms of [`felzenszwalb_group_norms`]. `B` is the number of bins and `H`
/// half of it when known at compile time (0 for any: then `p.bins`).
#[inline(always)]
fn felzenszwalb_row_impl<const B: usize, const H: usize>(
    cells: &[f32],
    cells_x: usize,
    p: &HogParams,
    by: usize,
    norms: &[f32],
    row: &mut [std::mem::MaybeUninit<f32>],
) {
    let bins = if B > 0 { B } else { p.bins };
    let half = if H > 0 { H } else { bins / 2 };
    let l = bins + half + 4;
    let gx_n = cells_x - 1;
    let (up, down) = (&norms[by * gx_n..], &norms[(by + 1) * gx_n..]);
    let clip = p.clip;
    let mut v = vec![0f32; l];
    for (bx, out) in row.chunks_exact_mut(l).enumerate() {
        let c = bx + 1;
        let at = ((by + 1) * cells_x + c) * bins;
        let h = &cells[at..at + bins];
        let (lo, hi) = h.split_at(half);
        // The four groups holding the centre cell: up-left, up-right,
        // down-left, down-right.
        let inv = [up[c - 1], up[c], down[c - 1], down[c]];
        v.fill(0.0);
        let (signed, rest) = v.split_at_mut(bins);
        let (unsigned, texture) = rest.split_at_mut(half);
        for (t, &n) in texture.iter_mut().zip(&inv) {
            let mut sum = 0.0;
            for (o, &x) in signed.iter_mut().zip(h) {
                let a = (x * n).min(clip);
                *o += 0.5 * a;
                sum += a;
            }
            *t = FELZENSZWALB_TEXTURE * sum;
            for ((o, &x), &y) in unsigned.iter_mut().zip(lo).zip(hi) {
                *o += 0.5 * ((x + y) * n).min(clip);
            }
        }
        for (o, &x) in out.iter_mut().zip(&v) {
            o.write(x);
        }
    }
}

/// [`felzenszwalb_row_impl`] for 18 bins (the article's) or any: the
/// 18-bin loops known at compile time take the 1080p grid with 4-px cells
/// from 2.9x to 2.2-2.3x the Dalal-Triggs grid's time (`FHOG=1 hog_time`,
/// best of 7, one thread, both measured in the same run).
#[inline(always)]
fn felzenszwalb_row_any(
    cells: &[f32],
    cells_x: usize,
    p: &HogParams,
    by: usize,
    norms: &[f32],
    row: &mut [std::mem::MaybeUninit<f32>],
) {
    if p.bins == 18 {
        felzenszwalb_row_impl::<18, 9>(cells, cells_x, p, by, norms, row)
    } else {
        felzenszwalb_row_impl::<0, 0>(cells, cells_x, p, by, norms, row)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn felzenszwalb_row_avx2(
    cells: &[f32],
    cells_x: usize,
    p: &HogParams,
    by: usize,
    norms: &[f32],
    row: &mut [std::mem::MaybeUninit<f32>],
) {
    felzenszwalb_row_any(cells, cells_x, p, by, norms, row);
}

/// [`felzenszwalb_row_impl`] compiled for AVX2+FMA when the CPU has them.
fn felzenszwalb_row(
    cells: &[f32],
    cells_x: usize,
    p: &HogParams,
    by: usize,
    norms: &[f32],
    row: &mut [std::mem::MaybeUninit<f32>],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { felzenszwalb_row_avx2(cells, cells_x, p, by, norms, row) };
            return;
        }
    }
    felzenszwalb_row_any(cells, cells_x, p, by, norms, row);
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

/// Computes all cell histograms (`cells_y * cells_x * bins`); `portable`
/// forces the portable path (tests compare the two).
#[cfg(test)]
fn compute_cells(
    img: &RgbImage,
    p: &HogParams,
    cells_x: usize,
    cells_y: usize,
    portable: bool,
) -> Vec<f32> {
    compute_cells_rows_into(img, p, cells_x, cells_y, 0, cells_y, portable, Vec::new())
}

/// Cell rows `first .. first + n` of the `cells_x x cells_y` cell grid of
/// `img` into the memory of `out` (`n * cells_x * bins` floats; every value
/// is written, so it is not cleared first).
#[allow(clippy::too_many_arguments)]
fn compute_cells_rows_into(
    img: &RgbImage,
    p: &HogParams,
    cells_x: usize,
    cells_y: usize,
    first: usize,
    n: usize,
    portable: bool,
    mut out: Vec<f32>,
) -> Vec<f32> {
    let bins = p.bins;
    resize_without_clearing(&mut out, cells_x * n * bins);
    if cells_x == 0 || n == 0 {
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
            let r0 = first + band * BAND_CELL_ROWS;
            let rows = chunk.len() / (cells_x * bins);
            compute_band(
                portable, img, p, &cols, o, cells_x, cells_y, r0, rows, chunk,
            );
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

/// Runs [`fast::band`] when the CPU has AVX2 and FMA and `portable` is
/// false, else the portable [`band_impl`].
#[allow(clippy::too_many_arguments)]
fn compute_band(
    portable: bool,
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
        if crate::simd::has_avx2() && !portable && p.bins <= 255 {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            unsafe { fast::band(img, p, cols, o, cells_x, cells_y, r0, rows, out) };
            return;
        }
    }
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
        let (i0, i1, v0, v1) = orient_votes(dx, dy, m2, o);
        b0[x] = i0;
        b1[x] = i1;
        w0[x] = v0;
        w1[x] = v1;
    }
}

/// The votes of one gradient `(dx, dy)` with `m2 = dx^2 + dy^2`: the two
/// orientation bins and their weighted magnitudes. Branch-free so loops
/// over it vectorise; also fills the AVX2 path's table, so both paths vote
/// identically.
#[inline(always)]
fn orient_votes(dx: f32, dy: f32, m2: f32, o: Orient) -> (u32, u32, f32, f32) {
    use std::f32::consts::{FRAC_PI_2, PI, TAU};
    let nb = o.bins as f32;
    let nbi = o.bins as i32;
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
    (i0 as u32, i1 as u32, mag * (1.0 - f), mag * f)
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

/// The AVX2+FMA cell pass. Per image row: deinterleave the RGB bytes into
/// three `u8` planes (`pshufb`, once per row), take the centred differences
/// of 16 pixels at a time in 16-bit integers with `dx^2 + dy^2` by `pmaddwd`,
/// keep the channel of largest magnitude, and turn angle and magnitude into
/// one bin `i0` and two votes `(v0, v1)` per pixel in `f32` (the same
/// polynomial atan as the portable path). The votes are then scattered with
/// one 8-float read-modify-write per pixel into an accumulator `q` of the
/// current pair of cell rows: entry `c` (left cell, padded) has `bins + 1`
/// slots (slot `bins` aliases bin 0, so bins `i0` and `i0 + 1` are always
/// adjacent) of four weights (up-left, up-right, down-left, down-right).
/// Pixels are scattered in an order where consecutive ones fall in
/// different cells, so the read-modify-writes do not wait on each other.
/// When the pixel rows move to the next pair of cell rows, `q` is added
/// into the two histogram rows and cleared.
#[cfg(target_arch = "x86_64")]
mod fast {
    use super::{ColumnTable, HogParams, Orient, RgbImage};
    use std::arch::x86_64::*;
    use std::sync::{Arc, Mutex};

    /// Cell periods scattered in an interleaved order (see the module).
    const GROUPS: usize = 16;

    /// `pshufb` masks picking channel `ch` of 16 RGB pixels out of the
    /// 16-byte load `src` (0, 1, 2) of 48 bytes; `0x80` zeroes a byte.
    const fn deinterleave_masks() -> [[[u8; 16]; 3]; 3] {
        let mut m = [[[0x80u8; 16]; 3]; 3];
        let mut ch = 0;
        while ch < 3 {
            let mut j = 0;
            while j < 16 {
                let pos = 3 * j + ch;
                m[ch][pos / 16][j] = (pos % 16) as u8;
                j += 1;
            }
            ch += 1;
        }
        m
    }
    const MASKS: [[[u8; 16]; 3]; 3] = deinterleave_masks();

    /// Per-band scratch.
    struct Rows {
        /// Three rows (slots) of three `u8` planes, `(slot * 3 + ch) * stride + x + 1`.
        planes: Vec<u8>,
        stride: usize,
        slot_row: [usize; 3],
    }

    /// Deinterleaves image row `y` into its slot unless it is there already.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn load_row(img: &RgbImage, y: usize, width: usize, r: &mut Rows) -> usize {
        let k = y % 3;
        if r.slot_row[k] == y {
            return k;
        }
        let img_w = img.width() as usize;
        let raw = img.as_raw();
        let row = &raw[y * img_w * 3..(y + 1) * img_w * 3];
        let stride = r.stride;
        let base = k * 3 * stride;
        let n = (width + 1).min(img_w);
        let pl = &mut r.planes[base..base + 3 * stride];
        let masks: [[__m128i; 3]; 3] = [0, 1, 2]
            .map(|ch| [0, 1, 2].map(|s| _mm_loadu_si128(MASKS[ch][s].as_ptr() as *const __m128i)));
        let mut j = 0;
        // 16 pixels (48 bytes) per step; `j + 16 <= n` keeps the loads in the row.
        while j + 16 <= n {
            let src = row.as_ptr().add(3 * j);
            let a = _mm_loadu_si128(src as *const __m128i);
            let b = _mm_loadu_si128(src.add(16) as *const __m128i);
            let c = _mm_loadu_si128(src.add(32) as *const __m128i);
            for (ch, m) in masks.iter().enumerate() {
                let v = _mm_or_si128(
                    _mm_or_si128(_mm_shuffle_epi8(a, m[0]), _mm_shuffle_epi8(b, m[1])),
                    _mm_shuffle_epi8(c, m[2]),
                );
                // Plane `ch` index `j + 1 .. j + 17` lies inside `stride`.
                _mm_storeu_si128(pl.as_mut_ptr().add(ch * stride + j + 1) as *mut __m128i, v);
            }
            j += 16;
        }
        for x in j..n {
            for ch in 0..3 {
                pl[ch * stride + x + 1] = row[3 * x + ch];
            }
        }
        for ch in 0..3 {
            let p = &mut pl[ch * stride..(ch + 1) * stride];
            p[0] = p[1];
            if n < width + 1 {
                p[width + 1] = p[width];
            }
        }
        r.slot_row[k] = y;
        k
    }

    /// Offset of gradient `(dx, dy)` in a [`VoteTable`] row-major over
    /// `dx` in `-255..=255` and `dy` in `0..=255` (unsigned, `(dx, dy)`
    /// folded to `(-dx, -dy)` when `dy < 0`) or `-255..=255` (signed).
    const SPAN: usize = 511;

    /// The votes of every possible gradient of 8-bit images, computed once
    /// per (bins, signed) by the portable [`super::orient_votes`].
    pub(super) struct VoteTable {
        bins: usize,
        signed: bool,
        /// `(v0, v1)` per gradient.
        pairs: Vec<[f32; 2]>,
        /// Lower bin `i0` per gradient.
        bin: Vec<u8>,
    }

    impl VoteTable {
        fn build(o: Orient) -> Self {
            let dy_min: i32 = if o.signed { -255 } else { 0 };
            let n = SPAN * (256 - dy_min) as usize;
            let mut pairs = Vec::with_capacity(n);
            let mut bin = Vec::with_capacity(n);
            for dy in dy_min..=255 {
                for dx in -255i32..=255 {
                    let (fx, fy) = (dx as f32, dy as f32);
                    let (i0, _, v0, v1) = super::orient_votes(fx, fy, fx * fx + fy * fy, o);
                    pairs.push([v0, v1]);
                    bin.push(i0 as u8);
                }
            }
            Self {
                bins: o.bins,
                signed: o.signed,
                pairs,
                bin,
            }
        }

        /// The cached table of `o` (built on first use).
        pub(super) fn get(o: Orient) -> Arc<VoteTable> {
            static CACHE: Mutex<Vec<Arc<VoteTable>>> = Mutex::new(Vec::new());
            let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(t) = cache
                .iter()
                .find(|t| t.bins == o.bins && t.signed == o.signed)
            {
                return t.clone();
            }
            let t = Arc::new(Self::build(o));
            cache.push(t.clone());
            t
        }
    }

    /// Gradients of one row: `tix[x]` = the [`VoteTable`] offset of pixel
    /// `x`'s gradient on its channel of largest magnitude. Writes `wpad`
    /// (a multiple of 16) pixels; those at `x >= width` read padding and are
    /// not used.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn gradient_row(
        r: &Rows,
        (kc, km, kp): (usize, usize, usize),
        wpad: usize,
        signed: bool,
        tix: &mut [i32],
    ) {
        assert!(tix.len() >= wpad);
        assert!(r.stride >= wpad + 18 && r.planes.len() >= 9 * r.stride);
        let pl = |k: usize, ch: usize| r.planes.as_ptr().add((k * 3 + ch) * r.stride);
        let ld = |p: *const u8| _mm256_cvtepu8_epi16(_mm_loadu_si128(p as *const __m128i));
        let dy_off = _mm256_set1_epi32(if signed { 255 } else { 0 });
        let mut x = 0;
        while x < wpad {
            let mut best_m: [__m256i; 2] = [_mm256_setzero_si256(); 2];
            let mut best_p: [__m256i; 2] = [_mm256_setzero_si256(); 2];
            for ch in 0..3 {
                let (c, u, d) = (pl(kc, ch), pl(km, ch), pl(kp, ch));
                let dx = _mm256_sub_epi16(ld(c.add(x + 2)), ld(c.add(x)));
                let dy = _mm256_sub_epi16(ld(d.add(x + 1)), ld(u.add(x + 1)));
                // (dx, dy) as the low / high halves of 32-bit lanes.
                let pr = [_mm256_unpacklo_epi16(dx, dy), _mm256_unpackhi_epi16(dx, dy)];
                for h in 0..2 {
                    let m = _mm256_madd_epi16(pr[h], pr[h]);
                    if ch == 0 {
                        best_m[h] = m;
                        best_p[h] = pr[h];
                    } else {
                        // Strictly larger wins, as in the portable path.
                        let better = _mm256_cmpgt_epi32(m, best_m[h]);
                        best_m[h] = _mm256_max_epi32(m, best_m[h]);
                        best_p[h] = _mm256_blendv_epi8(best_p[h], pr[h], better);
                    }
                }
            }
            // unpacklo/hi hold pixels 0-3, 8-11 / 4-7, 12-15: restore the order.
            let ps = [
                _mm256_permute2x128_si256(best_p[0], best_p[1], 0x20),
                _mm256_permute2x128_si256(best_p[0], best_p[1], 0x31),
            ];
            for (h, pr) in ps.into_iter().enumerate() {
                let mut dx = _mm256_srai_epi32(_mm256_slli_epi32(pr, 16), 16);
                let mut dy = _mm256_srai_epi32(pr, 16);
                if !signed {
                    // All ones where dy < 0: negate both.
                    let neg = _mm256_srai_epi32(dy, 31);
                    dx = _mm256_sub_epi32(_mm256_xor_si256(dx, neg), neg);
                    dy = _mm256_sub_epi32(_mm256_xor_si256(dy, neg), neg);
                }
                let dy = _mm256_add_epi32(dy, dy_off);
                // dy * 511 + dx + 255
                let t = _mm256_add_epi32(
                    _mm256_sub_epi32(_mm256_slli_epi32(dy, 9), dy),
                    _mm256_add_epi32(dx, _mm256_set1_epi32(255)),
                );
                _mm256_storeu_si256(tix.as_mut_ptr().add(x + 8 * h) as *mut __m256i, t);
            }
            x += 16;
        }
    }

    /// One pixel's read-modify-write of its 8 floats.
    #[inline(always)]
    unsafe fn vote(dst: *mut f32, tab: &VoteTable, tix: &[i32], x: usize, w: __m256) {
        let spread = _mm256_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1);
        let t = *tix.get_unchecked(x) as usize;
        let pr = _mm256_castpd_ps(_mm256_broadcast_sd(
            &*(tab.pairs.as_ptr().add(t) as *const f64),
        ));
        let v = _mm256_permutevar8x32_ps(pr, spread);
        let dst = dst.add(4 * *tab.bin.get_unchecked(t) as usize);
        _mm256_storeu_ps(dst, _mm256_fmadd_ps(v, w, _mm256_loadu_ps(dst)));
    }

    /// Scatters the row's votes into `q`; `w8[k]` = the 8 weights of column phase `k`.
    ///
    /// Safety: AVX2 and FMA present; `colbase[x] + (bins + 1) * 4 <= q.len()`
    /// for `x < width` (checked once per band by the caller).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn scatter(
        q: &mut [f32],
        tab: &VoteTable,
        tix: &[i32],
        colbase: &[i32],
        w8: &[[f32; 8]],
        cell: usize,
        width: usize,
        bins: usize,
    ) {
        // Offsets: colbase[x] <= cells_x * entry, bins i0 < bins, 8 floats
        // written: all inside q of (cells_x + 1) entries of (bins + 1) * 4.
        let entry = (bins + 1) * 4;
        assert!(q.len() % entry == 0 && tab.bins == bins);
        assert!(tix.len() >= width && colbase.len() >= width);
        let qp = q.as_mut_ptr();
        let span = GROUPS * cell;
        let full = width / span;
        // colbase[x + cell] = colbase[x] + entry (see `band`): pixel
        // x0 + g * cell + k writes from colbase[x0 + k] + g * entry.
        for blk in 0..full {
            let x0 = blk * span;
            for (k, wk) in w8.iter().enumerate() {
                let w = _mm256_loadu_ps(wk.as_ptr());
                let mut dst = qp.add(*colbase.get_unchecked(x0 + k) as usize);
                for g in 0..GROUPS {
                    vote(dst, tab, tix, x0 + g * cell + k, w);
                    dst = dst.add(entry);
                }
            }
        }
        for x in full * span..width {
            let dst = qp.add(*colbase.get_unchecked(x) as usize);
            vote(dst, tab, tix, x, _mm256_loadu_ps(w8[x % cell].as_ptr()));
        }
    }

    /// L2-Hys blocks of 2x2 cells of 9 bins along block row `by`: writes
    /// `nbx * 36` floats at `dst`. The same steps as [`super::l2_hys`] on
    /// registers (the sums of squares are added in another order).
    ///
    /// Safety: AVX2 and FMA present; `dst` valid for `nbx * 36` writes;
    /// cell rows `by` and `by + 1` of `cells` (width `cells_x > nbx`) exist.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn block_row_9x2(
        cells: &[f32],
        cells_x: usize,
        by: usize,
        eps2: f32,
        clip: f32,
        dst: *mut f32,
        nbx: usize,
    ) {
        assert!(nbx < cells_x && (by + 2) * cells_x * 9 <= cells.len());
        let clipv = _mm256_set1_ps(clip);
        let clipx = _mm_set1_ps(clip);
        let hsum = |a: __m256, b: __m128| {
            let s = _mm_add_ps(
                _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1)),
                b,
            );
            let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
            _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps(s, s, 1)))
        };
        for bx in 0..nbx {
            let s0 = cells.as_ptr().add((by * cells_x + bx) * 9);
            let s1 = s0.add(cells_x * 9);
            let ld2 = |p: *const f32| _mm_castpd_ps(_mm_load_sd(p as *const f64));
            let mut v = [
                _mm256_loadu_ps(s0),
                _mm256_loadu_ps(s0.add(8)),
                _mm256_loadu_ps(s1),
                _mm256_loadu_ps(s1.add(8)),
            ];
            let mut t = [ld2(s0.add(16)), ld2(s1.add(16))];
            let sq = |v: &[__m256; 4], t: &[__m128; 2]| {
                let a = _mm256_fmadd_ps(
                    v[1],
                    v[1],
                    _mm256_fmadd_ps(v[2], v[2], _mm256_mul_ps(v[0], v[0])),
                );
                let a = _mm256_fmadd_ps(v[3], v[3], a);
                let b = _mm_fmadd_ps(t[1], t[1], _mm_mul_ps(t[0], t[0]));
                hsum(a, b)
            };
            let n2 = sq(&v, &t);
            let s = 1.0 / (n2 + eps2).sqrt();
            let sv = _mm256_set1_ps(s);
            for a in v.iter_mut() {
                *a = _mm256_min_ps(_mm256_mul_ps(*a, sv), clipv);
            }
            for a in t.iter_mut() {
                *a = _mm_min_ps(_mm_mul_ps(*a, _mm256_castps256_ps128(sv)), clipx);
            }
            let m2 = sq(&v, &t);
            if m2 > super::TINY {
                let s2 = _mm256_set1_ps(1.0 / m2.sqrt());
                for a in v.iter_mut() {
                    *a = _mm256_mul_ps(*a, s2);
                }
                for a in t.iter_mut() {
                    *a = _mm_mul_ps(*a, _mm256_castps256_ps128(s2));
                }
            }
            let d = dst.add(bx * 36);
            _mm256_storeu_ps(d, v[0]);
            _mm256_storeu_ps(d.add(8), v[1]);
            _mm_store_sd(d.add(16) as *mut f64, _mm_castps_pd(t[0]));
            _mm256_storeu_ps(d.add(18), v[2]);
            _mm256_storeu_ps(d.add(26), v[3]);
            _mm_store_sd(d.add(34) as *mut f64, _mm_castps_pd(t[1]));
        }
    }

    /// Adds `q` into histogram rows `up` and `down` (padded, `(cells_x + 2) * bins`)
    /// and clears it.
    fn fold(q: &mut [f32], up: &mut [f32], down: &mut [f32], cells_x: usize, bins: usize) {
        let entry = (bins + 1) * 4;
        for (c, e) in q.chunks_exact_mut(entry).take(cells_x + 1).enumerate() {
            let (main, wrap) = e.split_at_mut(bins * 4);
            for k in 0..4 {
                main[k] += wrap[k];
            }
            let u = &mut up[c * bins..(c + 2) * bins];
            let d = &mut down[c * bins..(c + 2) * bins];
            for (b, s) in main.chunks_exact(4).enumerate() {
                u[b] += s[0];
                u[bins + b] += s[1];
                d[b] += s[2];
                d[bins + b] += s[3];
            }
            for v in e.iter_mut() {
                *v = 0.0;
            }
        }
    }

    /// [`fold`] for 9 bins: each entry's 9 x 4 weights are transposed in
    /// registers into the four 9-bin rows they add to, and a cell's share
    /// from entries `c - 1` (right) and `c` (left) is added in one pass.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn fold9(q: &mut [f32], up: &mut [f32], down: &mut [f32], cells_x: usize) {
        assert!(q.len() >= (cells_x + 1) * 40);
        assert!(up.len() >= (cells_x + 2) * 9 && down.len() >= (cells_x + 2) * 9);
        let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
        let (mut carry_u, mut carry_d) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let (mut carry_u8, mut carry_d8) = (0f32, 0f32);
        let (qp, up_p, dn_p) = (q.as_mut_ptr(), up.as_mut_ptr(), down.as_mut_ptr());
        for c in 0..=cells_x {
            let e = qp.add(c * 40);
            let y = [0, 8, 16, 24, 32].map(|o| _mm256_loadu_ps(e.add(o)));
            // Slot 9 is bin 0 again.
            let y0 = _mm256_add_ps(y[0], _mm256_permute2f128_ps(y[4], y[4], 0x81));
            let t0 = _mm256_unpacklo_ps(y0, y[1]);
            let t1 = _mm256_unpackhi_ps(y0, y[1]);
            let t2 = _mm256_unpacklo_ps(y[2], y[3]);
            let t3 = _mm256_unpackhi_ps(y[2], y[3]);
            let pd = _mm256_castps_pd;
            let fix = |v: __m256d| _mm256_permutevar8x32_ps(_mm256_castpd_ps(v), order);
            // Bins 0..8 of the four weights: up-left, up-right, down-left, down-right.
            let ul = fix(_mm256_unpacklo_pd(pd(t0), pd(t2)));
            let ur = fix(_mm256_unpackhi_pd(pd(t0), pd(t2)));
            let dl = fix(_mm256_unpacklo_pd(pd(t1), pd(t3)));
            let dr = fix(_mm256_unpackhi_pd(pd(t1), pd(t3)));
            let mut b8 = [0f32; 4];
            _mm_storeu_ps(b8.as_mut_ptr(), _mm256_castps256_ps128(y[4]));
            let (u, d) = (up_p.add(c * 9), dn_p.add(c * 9));
            _mm256_storeu_ps(
                u,
                _mm256_add_ps(_mm256_loadu_ps(u), _mm256_add_ps(ul, carry_u)),
            );
            _mm256_storeu_ps(
                d,
                _mm256_add_ps(_mm256_loadu_ps(d), _mm256_add_ps(dl, carry_d)),
            );
            *u.add(8) += b8[0] + carry_u8;
            *d.add(8) += b8[2] + carry_d8;
            (carry_u, carry_d, carry_u8, carry_d8) = (ur, dr, b8[1], b8[3]);
            for o in [0, 8, 16, 24, 32] {
                _mm256_storeu_ps(e.add(o), _mm256_setzero_ps());
            }
        }
        let (u, d) = (up_p.add((cells_x + 1) * 9), dn_p.add((cells_x + 1) * 9));
        _mm256_storeu_ps(u, _mm256_add_ps(_mm256_loadu_ps(u), carry_u));
        _mm256_storeu_ps(d, _mm256_add_ps(_mm256_loadu_ps(d), carry_d));
        *u.add(8) += carry_u8;
        *d.add(8) += carry_d8;
    }

    /// The AVX2 counterpart of [`super::band_impl`] (same arguments and output).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn band(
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
        let wpad = width.div_ceil(16) * 16;
        let entry = (bins + 1) * 4;
        let mut q = vec![0f32; (cells_x + 1) * entry];
        // Offset in q of pixel x's entry from its column phase k = x % cell
        // (whose weights `w8[k]` it uses): exactly periodic in x, which
        // `scatter` relies on. Equal to `cols.cell[x]` up to float rounding,
        // which for odd cells may move a vote of weight 0 to the next entry.
        let colbase: Vec<i32> = (0..wpad)
            .map(|x| {
                let (k, n) = (x % cell, x / cell);
                if x < width {
                    ((cols.cell[k] as usize + n) * entry) as i32
                } else {
                    0
                }
            })
            .collect();
        let mut rows_buf = Rows {
            planes: vec![0u8; 9 * (wpad + 32)],
            stride: wpad + 32,
            slot_row: [usize::MAX; 3],
        };
        // What `scatter` relies on to stay inside `q`.
        assert!(colbase
            .iter()
            .all(|&c| c >= 0 && c as usize + entry <= q.len()));
        let mut tix = vec![0i32; wpad];
        let tab = VoteTable::get(o);
        let padded_row = (cells_x + 2) * bins;
        let mut hist = vec![0f32; (rows + 2) * padded_row];
        let mut w8 = vec![[0f32; 8]; cell];
        let half = cell / 2;
        let y_begin = (r0 * cell).saturating_sub(half);
        let y_end = ((r0 + rows) * cell + half).min(cells_y * cell);
        let mut pair: Option<usize> = None;
        let flush = |q: &mut [f32], hist: &mut [f32], local: usize| {
            let (up, down) =
                hist[local * padded_row..(local + 2) * padded_row].split_at_mut(padded_row);
            if bins == 9 {
                // SAFETY: AVX2 and FMA are present (this function requires them);
                // q has cells_x + 1 entries of 40 floats, up / down are padded rows.
                unsafe { fold9(q, up, down, cells_x) };
            } else {
                fold(q, up, down, cells_x, bins);
            }
        };
        for y in y_begin..y_end {
            let v = (y as f32 + 0.5) / cell as f32 - 0.5;
            let vf = v.floor();
            let w_down = v - vf;
            let local = (vf as i64 - r0 as i64 + 1) as usize;
            if pair != Some(local) {
                if let Some(l) = pair {
                    flush(&mut q, &mut hist, l);
                }
                pair = Some(local);
            }
            let ym = y.saturating_sub(1);
            let yp = (y + 1).min(img_h - 1);
            let kc = load_row(img, y, width, &mut rows_buf);
            let km = load_row(img, ym, width, &mut rows_buf);
            let kp = load_row(img, yp, width, &mut rows_buf);
            gradient_row(&rows_buf, (kc, km, kp), wpad, o.signed, &mut tix);
            let w_up = 1.0 - w_down;
            for (k, w) in w8.iter_mut().enumerate() {
                let wr = cols.w_right[k];
                let wl = 1.0 - wr;
                let four = [wl * w_up, wr * w_up, wl * w_down, wr * w_down];
                w[..4].copy_from_slice(&four);
                w[4..].copy_from_slice(&four);
            }
            scatter(&mut q, &tab, &tix, &colbase, &w8, cell, width, bins);
        }
        if let Some(l) = pair {
            flush(&mut q, &mut hist, l);
        }
        for r in 0..rows {
            let src =
                &hist[(r + 1) * padded_row + bins..(r + 1) * padded_row + bins + cells_x * bins];
            out[r * cells_x * bins..(r + 1) * cells_x * bins].copy_from_slice(src);
        }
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
    fn row_bands_equal_the_rows_of_the_whole_grid() {
        let img = RgbImage::from_fn(90, 75, |x, y| {
            Rgb([
                ((x * 13) ^ (y * 7)) as u8,
                (x * y % 253) as u8,
                (y * 3 + x) as u8,
            ])
        });
        for (p, half) in [
            (HogParams::default(), false),
            (
                HogParams {
                    cell: 4,
                    ..HogParams::default()
                },
                false,
            ),
            (
                HogParams {
                    cell: 4,
                    ..HogParams::default()
                },
                true,
            ),
        ] {
            let whole = if half {
                HogGrid::compute_half_cells(&img, &p, HogBuffers::default())
            } else {
                HogGrid::compute(&img, &p)
            };
            let cells = whole.cells_x() * p.bins;
            for rows in [0..4, 3..9, 5..whole.cells_y(), 0..whole.cells_y(), 7..500] {
                let band = HogGrid::compute_rows_reusing(
                    &img,
                    &p,
                    half,
                    rows.clone(),
                    HogBuffers::default(),
                );
                let end = rows.end.min(whole.cells_y());
                assert_eq!(band.cells_y(), end - rows.start);
                assert_eq!(
                    band.cell_histograms(),
                    &whole.cell_histograms()[rows.start * cells..end * cells],
                    "{p:?} half {half} rows {rows:?}"
                );
                for by in 0..band.blocks_y() {
                    assert_eq!(
                        band.block_run(0, by, band.blocks_x()),
                        whole.block_run(0, by + rows.start, whole.blocks_x())
                    );
                }
            }
        }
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

    /// Largest difference between two histogram sets relative to the
    /// largest value of `b` (at least 1).
    fn max_rel_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(1f32, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max)
            / scale
    }

    #[test]
    fn simd_cells_and_blocks_match_the_portable_path() {
        // The AVX2 path adds the same votes in another order: equal up to
        // float rounding. On CPUs without AVX2 both runs take the portable path.
        for (cell, signed, bins, w, h) in [
            (8, false, 9, 203, 131),
            (4, false, 9, 160, 90),
            (4, false, 9, 17, 9),
            (6, true, 18, 97, 61),
            (5, false, 7, 61, 40),
            (3, false, 9, 50, 29),
        ] {
            let p = HogParams {
                cell,
                signed,
                bins,
                ..HogParams::default()
            };
            for seed in [1u32, 9] {
                let img = textured(w, h, seed);
                let (cx, cy) = (w as usize / cell, h as usize / cell);
                let fast = compute_cells(&img, &p, cx, cy, false);
                let portable = compute_cells(&img, &p, cx, cy, true);
                let d = max_rel_diff(&fast, &portable);
                assert!(d < 1e-5, "cells differ by {d} (cell {cell}, bins {bins})");
                // Blocks: the fast block pass against the portable L2-Hys.
                let g = HogGrid::from_cells(&p, cx, cy, fast.clone());
                let eps = EPS_PER_PIXEL * (p.block * p.block * p.cell * p.cell) as f32;
                let mut want = Vec::new();
                for by in 0..g.blocks_y() {
                    let mut row = vec![0f32; g.blocks_x() * p.block_len()];
                    block_row_impl(&fast, cx, &p, by, eps * eps, &mut row);
                    want.extend(row);
                }
                let d = max_rel_diff(g.blocks(), &want);
                assert!(d < 1e-5, "blocks differ by {d} (cell {cell}, bins {bins})");
            }
        }
    }

    #[test]
    fn smooth_and_flat_regions_match_the_portable_path() {
        // Large areas of equal gradients: the case where consecutive votes
        // hit the same accumulator entry.
        let img = RgbImage::from_fn(300, 70, |x, y| {
            let v = if x < 150 { (x + 2 * y) / 3 } else { 77 };
            Rgb([v as u8, (v / 2) as u8, 200 - v.min(200) as u8])
        });
        for cell in [4, 8] {
            let p = params(cell);
            let (cx, cy) = (300 / cell, 70 / cell);
            let fast = compute_cells(&img, &p, cx, cy, false);
            let portable = compute_cells(&img, &p, cx, cy, true);
            let d = max_rel_diff(&fast, &portable);
            assert!(d < 1e-5, "cells differ by {d} (cell {cell})");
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

    /// Felzenszwalb et al.'s feature of the block at `(bx, by)`, straight
    /// from the article's formulas on the grid's cell histograms.
    fn felzenszwalb_reference(g: &HogGrid, bx: usize, by: usize, eps2: f32) -> Vec<f32> {
        let p = g.params();
        let half = p.bins / 2;
        let energy = |cx: usize, cy: usize| -> f32 {
            let h = g.cell(cx, cy);
            (0..half).map(|b| (h[b] + h[b + half]).powi(2)).sum()
        };
        let (cx, cy) = (bx + 1, by + 1);
        let mut norms = Vec::new();
        for (dx, dy) in [(-1i64, -1i64), (0, -1), (-1, 0), (0, 0)] {
            let (x0, y0) = ((cx as i64 + dx) as usize, (cy as i64 + dy) as usize);
            let e =
                energy(x0, y0) + energy(x0 + 1, y0) + energy(x0, y0 + 1) + energy(x0 + 1, y0 + 1);
            norms.push(1.0 / (e + eps2).sqrt());
        }
        let h = g.cell(cx, cy);
        let t = |v: f32| v.min(p.clip);
        let mut out = Vec::new();
        for &x in &h[..p.bins] {
            out.push(norms.iter().map(|n| 0.5 * t(x * n)).sum());
        }
        for b in 0..half {
            out.push(
                norms
                    .iter()
                    .map(|n| 0.5 * t((h[b] + h[b + half]) * n))
                    .sum(),
            );
        }
        for n in &norms {
            out.push(0.2357 * (0..p.bins).map(|b| t(h[b] * n)).sum::<f32>());
        }
        out
    }

    #[test]
    fn felzenszwalb_blocks_follow_the_article() {
        let p = HogParams::felzenszwalb(8);
        let img = textured(80, 56, 3);
        let g = HogGrid::compute(&img, &p);
        // 10 x 7 cells: one feature per cell with a whole 3 x 3 neighbourhood.
        assert_eq!((g.blocks_x(), g.blocks_y()), (8, 5));
        assert_eq!(g.block_len(), 31);
        assert_eq!(g.blocks().len(), 8 * 5 * 31);
        let eps = EPS_PER_PIXEL * (4 * p.cell * p.cell) as f32;
        for by in 0..g.blocks_y() {
            for bx in 0..g.blocks_x() {
                let want = felzenszwalb_reference(&g, bx, by, eps * eps);
                let got = g.block(bx, by);
                assert!(max_rel_diff(got, &want) < 1e-5, "block ({bx}, {by})");
            }
        }
    }

    #[test]
    fn felzenszwalb_features_ignore_contrast_and_polarity_where_they_should() {
        // A bright bar on dark and its negative: the contrast-insensitive
        // values and the texture are the same, the signed values swap
        // halves; halving the contrast changes little (far above eps).
        let bar = |fg: u8, bg: u8| {
            RgbImage::from_fn(48, 48, |x, y| {
                if (20..26).contains(&x) && y > 4 {
                    Rgb([fg; 3])
                } else {
                    Rgb([bg; 3])
                }
            })
        };
        let p = HogParams::felzenszwalb(8);
        let a = HogGrid::compute(&bar(220, 20), &p);
        let b = HogGrid::compute(&bar(20, 220), &p);
        let c = HogGrid::compute(&bar(120, 20), &p);
        let half = p.bins / 2;
        for by in 0..a.blocks_y() {
            for bx in 0..a.blocks_x() {
                let (u, v, w) = (a.block(bx, by), b.block(bx, by), c.block(bx, by));
                assert!(max_rel_diff(&u[p.bins..], &v[p.bins..]) < 1e-4);
                for k in 0..p.bins {
                    assert!((u[k] - v[(k + half) % p.bins]).abs() < 1e-4);
                }
                assert!(max_rel_diff(u, w) < 0.02, "{u:?} {w:?}");
            }
        }
        // The bar's cells hold something.
        assert!(a.block(1, 2).iter().sum::<f32>() > 0.1);
    }

    #[test]
    fn felzenszwalb_needs_signed_even_bins_and_three_cell_blocks() {
        let p = HogParams::felzenszwalb(4);
        assert_eq!(p.problem(), None);
        for bad in [
            HogParams { signed: false, ..p },
            HogParams { bins: 9, ..p },
            HogParams { block: 2, ..p },
        ] {
            assert!(bad.problem().unwrap().contains("Felzenszwalb"), "{bad:?}");
            assert!(HogGrid::compute(&textured(32, 32, 1), &bad)
                .blocks()
                .is_empty());
        }
    }
}
