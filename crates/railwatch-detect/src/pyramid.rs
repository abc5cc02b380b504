//! A feature pyramid: HOG grids of one image at a geometric series of scales.
//!
//! Level `k` holds the image resized by `scale_k = max_scale * 2^(-k / scales_per_octave)`
//! (down to `min_scale`), resized with `fast_image_resize` (bilinear
//! convolution, which low-passes when shrinking) and its [`HogGrid`]. Scales
//! above 1 let posts smaller than the detection window be found: the image
//! is upsampled, or, with [`HogParams::half_cells_from`] (what training
//! sets), resized to half the scale and given cells of half the side,
//! which makes a grid of the same cells from a quarter of the pixels.
//! Levels too small to hold one HOG block are left out.
//!
//! **Approximated levels** ([`PyramidConfig::approx_levels`] `= n > 0`, after
//! Dollár et al., "Fast Feature Pyramids"): only every `(n + 1)`-th level,
//! starting with the largest, is computed as above; each of the `n` levels
//! after it gets its unnormalised cell histograms by resampling those of
//! that exact level to its own cell grid (bilinear interpolation at the
//! level's cell centres, see [`approximate_level`]), scaled by the power law
//! `q^LAMBDA` of gradient energy per pixel ([`LAMBDA`], fitted on real
//! frames), and is then block-normalised as usual. Levels keep the sizes,
//! scales and grid shapes of the exact pyramid, so detectors need not know.
//! What it does not do: it does not reproduce exact features (on the 1080p
//! test frames the blocks of an approximated level differ from the exact
//! ones by about 25 % in relative L1, and the SVM trained on exact features
//! loses strict F1 on them: 0.506 -> 0.476 with `n = 3` on the 1080p test
//! set, measured by `examples/pyramid_speed.rs eval`: approximated levels
//! score lower and give fewer windows above the threshold);
//! it does not approximate upwards (no level is made from a coarser one);
//! and it does not touch [`FeaturePyramid::level`], which is always exact.
//! `0`, the default and what model files without the field load as, builds
//! every level exactly, bit-identical to before the option existed.
//!
//! [`FeaturePyramid::build`] builds all levels (in parallel over exact
//! levels); [`FeaturePyramid::for_each_level`] streams the same levels one
//! at a time; [`FeaturePyramid::for_each_band_reusing`] streams them too,
//! but lends a level too large for memory as bands of its rows that give
//! the same windows ([`Banding`], [`LevelBand`]).
//!
//! This module knows nothing of windows or classifiers; it only says where
//! each level is in image coordinates.

use fast_image_resize::images::{TypedImage, TypedImageRef};
use fast_image_resize::pixels::U8x3;
use fast_image_resize::{FilterType, ResizeAlg, ResizeOptions, Resizer};
use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::hog::{resize_without_clearing, HogBuffers, HogGrid, HogParams};

/// Which scales a pyramid holds. Stored in model files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PyramidConfig {
    /// Smallest level scale (level size / image size).
    pub min_scale: f32,
    /// Largest level scale; above 1 finds posts smaller than the window.
    pub max_scale: f32,
    /// Levels per factor of two in scale.
    pub scales_per_octave: usize,
    /// Approximated levels between two computed ones (see the module
    /// documentation). `0`, the default (and what older model files load
    /// as), computes every level exactly.
    pub approx_levels: usize,
    /// At detection, a frame `h` pixels tall is also searched at the smaller
    /// scales of the same series, down to `frame_min_scale_px / h`: levels for objects up
    /// to a fixed share of the frame's height, whatever the training objects'
    /// heights (see [`PyramidConfig::TALLEST_POST_FRAME_SHARE`]). `None`, the
    /// default (and what older model files load as): down to `min_scale` only.
    pub frame_min_scale_px: Option<f32>,
}

impl Default for PyramidConfig {
    fn default() -> Self {
        Self {
            min_scale: 0.25,
            max_scale: 1.0,
            scales_per_octave: 4,
            approx_levels: 0,
            frame_min_scale_px: None,
        }
    }
}

impl PyramidConfig {
    /// Relative slack added above the tallest height by
    /// [`PyramidConfig::for_object_heights`].
    pub const HEIGHT_SLACK: f32 = 0.1;

    /// The quantile of the training posts' heights that training maps to the
    /// largest level (the cascade's and the SVM's `min_height_quantile`):
    /// the 3 % shortest posts get no level of their own. Before, the 1 %
    /// quantile less 10 % had one: on 50 mixed-style 1080p training scenes
    /// (posts from 21 px; 1 % quantile 23.8 px, 3 % 25.5 px) that level was
    /// 21.4 px. Leaving it out at detection (`--min-post-px 24`, 30 + 30
    /// unseen scenes) kept strict F1 (cascade 0.683 / 0.535 -> 0.682 /
    /// 0.537, SVM 0.670 / 0.518 -> 0.671 / 0.526) and made the detector
    /// stages 1.4x faster on one thread.
    pub const MIN_HEIGHT_QUANTILE: f32 = 0.03;

    /// The share of a frame's height up to which `railwatch train` makes its
    /// detectors search posts, beyond the training posts' heights (through
    /// [`PyramidConfig::frame_min_scale_px`]): 0.22 is about a 1.07 m post 5 m from
    /// a camera with an 80° horizontal field of view (1080p: 238 px). The
    /// training scenes rarely show posts taller than a tenth of the frame, and
    /// a closer flight or a narrower lens showed none of its taller posts
    /// found. On 30 close-up scenes (`railwatch synth --out d1080c --train 0
    /// --test 30 --seed 25 --floors-in-view 1.5,3`, posts of median 90 px, up
    /// to 265 px), the three d50m-recipe models went from cascade strict F1
    /// 0.365, 0.260, 0.352 to 0.549, 0.509, 0.540 (SVM 0.382, 0.243, 0.343 to
    /// 0.538, 0.463, 0.504); on ordinary unseen scenes they moved by -0.002 to
    /// +0.011. The levels added are the smallest and cheapest.
    pub const TALLEST_POST_FRAME_SHARE: f32 = 0.22;

    /// The smallest level scale for a frame `height` pixels tall: `min_scale`,
    /// or [`Self::frame_min_scale_px`]` / height` when that is set and smaller.
    ///
    /// ```
    /// use railwatch_detect::PyramidConfig;
    /// let mut c = PyramidConfig { min_scale: 0.4, ..PyramidConfig::default() };
    /// assert_eq!(c.min_scale_for(1080), 0.4);
    /// c.frame_min_scale_px = Some(216.0);
    /// assert_eq!(c.min_scale_for(1080), 0.2);
    /// assert_eq!(c.min_scale_for(360), 0.4);
    /// ```
    pub fn min_scale_for(&self, height: u32) -> f32 {
        match self
            .frame_min_scale_px
            .filter(|p| p.is_finite() && *p > 0.0)
        {
            Some(px) => self.min_scale.min(px / height.max(1) as f32),
            None => self.min_scale,
        }
    }

    /// The scales of the levels, largest first. Empty for an invalid config.
    ///
    /// ```
    /// use railwatch_detect::PyramidConfig;
    /// let c = PyramidConfig { min_scale: 0.25, max_scale: 1.0, scales_per_octave: 2, approx_levels: 0, frame_min_scale_px: None };
    /// let s = c.scales();
    /// assert_eq!(s.len(), 5);
    /// assert!((s[1] - 0.7071).abs() < 1e-3 && (s[4] - 0.25).abs() < 1e-5);
    /// ```
    pub fn scales(&self) -> Vec<f32> {
        if !self.is_valid() {
            return Vec::new();
        }
        let step = 2f64.powf(-1.0 / self.scales_per_octave as f64);
        let mut out = Vec::new();
        let mut s = self.max_scale as f64;
        // A small tolerance keeps `min_scale` itself when it is on the series.
        while s >= self.min_scale as f64 * (1.0 - 1e-6) {
            out.push(s as f32);
            s *= step;
        }
        out
    }

    /// True when `0 < min_scale <= max_scale`, `scales_per_octave >= 1` and
    /// `frame_min_scale_px`, when set, is positive.
    pub fn is_valid(&self) -> bool {
        self.min_scale.is_finite()
            && self.max_scale.is_finite()
            && self.min_scale > 0.0
            && self.min_scale <= self.max_scale
            && self.scales_per_octave >= 1
            && self
                .frame_min_scale_px
                .is_none_or(|p| p.is_finite() && p > 0.0)
    }

    /// The heights a derived pyramid covers: the `q_min` quantile of
    /// `heights` and the complement of the `q` quantile (both clamped to
    /// `0..=0.5`; 0 gives the shortest and the tallest). `(f32::MAX, 0.0)`
    /// for no heights.
    ///
    /// ```
    /// use railwatch_detect::PyramidConfig;
    /// let hs = (1..=101).map(|h| h as f32);
    /// assert_eq!(PyramidConfig::height_range(hs, 0.03, 0.01), (4.0, 100.0));
    /// ```
    pub fn height_range(heights: impl IntoIterator<Item = f32>, q_min: f32, q: f32) -> (f32, f32) {
        let mut hs: Vec<f32> = heights.into_iter().collect();
        if hs.is_empty() {
            return (f32::MAX, 0.0);
        }
        hs.sort_by(f32::total_cmp);
        let at = |f: f32| hs[((hs.len() - 1) as f32 * f).round() as usize];
        (at(q_min.clamp(0.0, 0.5)), at(1.0 - q.clamp(0.0, 0.5)))
    }

    /// Scales that map objects of image height `min_h..=max_h` to `target_h`
    /// level pixels, widened by [`Self::HEIGHT_SLACK`] above `max_h`.
    ///
    /// The largest level maps `min_h` itself: no slack below it, because the
    /// levels for the shortest objects are the largest and slowest (a level's
    /// windows grow with the square of its scale). With 4 levels per octave
    /// and a 10 % slack there, a level for posts 10 % shorter than `min_h`
    /// took 29 % of the detector's windows.
    ///
    /// ```
    /// use railwatch_detect::PyramidConfig;
    /// let c = PyramidConfig::for_object_heights(40.0, 20.0, 80.0, 4);
    /// assert_eq!(c.max_scale, 2.0);
    /// assert!((c.min_scale - 40.0 / 88.0).abs() < 1e-6);
    /// ```
    pub fn for_object_heights(
        target_h: f32,
        min_h: f32,
        max_h: f32,
        scales_per_octave: usize,
    ) -> Self {
        let lo = target_h / (max_h.max(1.0) * (1.0 + Self::HEIGHT_SLACK));
        let hi = target_h / min_h.max(1.0);
        Self {
            min_scale: lo.min(hi),
            max_scale: hi.max(lo),
            scales_per_octave: scales_per_octave.max(1),
            approx_levels: 0,
            frame_min_scale_px: None,
        }
    }

    /// The smallest config covering both `self` and `other` at the finer scale step.
    pub fn union(&self, other: &PyramidConfig) -> PyramidConfig {
        PyramidConfig {
            min_scale: self.min_scale.min(other.min_scale),
            max_scale: self.max_scale.max(other.max_scale),
            scales_per_octave: self.scales_per_octave.max(other.scales_per_octave),
            // The more exact of the two.
            approx_levels: self.approx_levels.min(other.approx_levels),
            // The larger reach to tall objects (the smaller scales).
            frame_min_scale_px: match (self.frame_min_scale_px, other.frame_min_scale_px) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            },
        }
    }
}

/// The cell histograms of every level of a [`FeaturePyramid`], without the
/// normalised blocks: a fifth of the pyramid's memory (9 values per
/// cell instead of 9 + 36), from which [`CellPyramid::to_pyramid`] gives back
/// the very same pyramid by normalising the blocks again, which costs a
/// fraction of resizing the image and computing the histograms. Training
/// keeps these between its passes over the same images.
#[derive(Debug, Clone)]
pub struct CellPyramid {
    image_width: u32,
    image_height: u32,
    hog: HogParams,
    /// The levels, each with a cells-only grid.
    levels: Vec<PyramidLevel>,
}

impl CellPyramid {
    /// The cell histograms of `pyramid`.
    pub fn of(pyramid: &FeaturePyramid) -> CellPyramid {
        let levels = pyramid
            .levels
            .iter()
            .map(|l| PyramidLevel {
                grid: l.grid.cells_only_copy(),
                ..*l
            })
            .collect();
        Self::with_levels(pyramid, levels)
    }

    /// The histograms `levels` of the image `pyramid` was built from.
    fn with_levels(pyramid: &FeaturePyramid, levels: Vec<PyramidLevel>) -> CellPyramid {
        CellPyramid {
            image_width: pyramid.image_width,
            image_height: pyramid.image_height,
            hog: pyramid.hog,
            levels,
        }
    }

    /// The cell histograms of `pyramid`, moved out of it (its blocks are dropped).
    pub fn from_pyramid(mut pyramid: FeaturePyramid) -> CellPyramid {
        let levels = std::mem::take(&mut pyramid.levels)
            .into_iter()
            .map(|l| PyramidLevel {
                grid: l.grid.into_cells_only(),
                ..l
            })
            .collect();
        Self::with_levels(&pyramid, levels)
    }

    /// As [`Self::to_pyramid`], but moving the histograms instead of copying
    /// them ([`Self::from_pyramid`] takes them back).
    pub fn into_pyramid(self) -> FeaturePyramid {
        let hog = self.hog;
        let levels = self
            .levels
            .into_par_iter()
            .map(|l| {
                let (cx, cy) = (l.grid.cells_x(), l.grid.cells_y());
                PyramidLevel {
                    scale: l.scale,
                    scale_x: l.scale_x,
                    scale_y: l.scale_y,
                    width: l.width,
                    height: l.height,
                    grid: HogGrid::from_cells(&hog, cx, cy, l.grid.into_cell_histograms()),
                    band: l.band,
                }
            })
            .collect();
        FeaturePyramid {
            image_width: self.image_width,
            image_height: self.image_height,
            hog,
            levels,
        }
    }

    /// The pyramid these histograms came from, block-normalised again: equal
    /// to it value for value. Levels are normalised in parallel.
    pub fn to_pyramid(&self) -> FeaturePyramid {
        let levels = self
            .levels
            .par_iter()
            .map(|l| PyramidLevel {
                grid: HogGrid::from_cells(
                    &self.hog,
                    l.grid.cells_x(),
                    l.grid.cells_y(),
                    l.grid.cell_histograms().to_vec(),
                ),
                ..*l
            })
            .collect();
        FeaturePyramid {
            image_width: self.image_width,
            image_height: self.image_height,
            hog: self.hog,
            levels,
        }
    }

    /// The number of levels.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// True when the pyramid has no level.
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// The normalised grid of the `cells_w x cells_h` cells of level `level`
    /// whose top-left cell is `(cx, cy)`: block normalisation reads only a
    /// block's own cells, so its blocks are those of the whole level's grid
    /// there, and the window of that size at `(0, 0)` of this grid reads what
    /// the window at `(cx, cy)` of the level reads. `None` when the
    /// rectangle is not inside the level.
    pub fn window_grid(
        &self,
        level: usize,
        cx: usize,
        cy: usize,
        cells_w: usize,
        cells_h: usize,
    ) -> Option<HogGrid> {
        let g = &self.levels.get(level)?.grid;
        if cx + cells_w > g.cells_x() || cy + cells_h > g.cells_y() {
            return None;
        }
        let bins = self.hog.bins;
        let all = g.cell_histograms();
        let mut cells = Vec::with_capacity(cells_w * cells_h * bins);
        for y in cy..cy + cells_h {
            let start = (y * g.cells_x() + cx) * bins;
            cells.extend_from_slice(&all[start..start + cells_w * bins]);
        }
        Some(HogGrid::from_cells(&self.hog, cells_w, cells_h, cells))
    }

    /// Bytes held by the histograms.
    pub fn bytes(&self) -> usize {
        self.levels
            .iter()
            .map(|l| std::mem::size_of_val(l.grid.cell_histograms()))
            .sum()
    }
}

/// One level of a [`FeaturePyramid`].
#[derive(Debug, Clone)]
pub struct PyramidLevel {
    /// Nominal scale (level size / image size).
    pub scale: f32,
    /// Exact horizontal scale: level width / image width.
    pub scale_x: f32,
    /// Exact vertical scale: level height / image height.
    pub scale_y: f32,
    /// Level width in pixels.
    pub width: u32,
    /// Level height in pixels.
    pub height: u32,
    /// HOG grid of the resized image (of a band of its rows when the level
    /// was built in bands, see [`Banding`]).
    pub grid: HogGrid,
    /// Which rows of the level's grid `grid` holds, and which of its
    /// windows this level reports: all of them ([`LevelBand::WHOLE`]) unless
    /// the level was built in bands.
    pub band: LevelBand,
}

/// Which rows of a level's whole grid a [`PyramidLevel`] holds, and which
/// window rows it reports. A level built in bands ([`Banding`]) comes as
/// several `PyramidLevel`s of the same scale whose grids overlap by about a
/// window's height; each window of the level is reported by exactly one
/// band, the one where its row and the rows next to it are all in the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LevelBand {
    /// Cell rows of the whole level's grid above this grid's first row.
    pub row_offset: usize,
    /// First window row (the window's top cell row, counted in this grid)
    /// that this band reports.
    pub first_window_row: usize,
    /// One past the last window row it reports.
    pub end_window_row: usize,
}

impl LevelBand {
    /// The whole level: no offset, every window row reported.
    pub const WHOLE: LevelBand = LevelBand {
        row_offset: 0,
        first_window_row: 0,
        end_window_row: usize::MAX,
    };

    /// True when the window whose top cell row is `cy` (in this band's
    /// grid) is this band's to report.
    #[inline]
    pub fn reports(&self, cy: usize) -> bool {
        (self.first_window_row..self.end_window_row).contains(&cy)
    }
}

/// When [`FeaturePyramid::for_each_band_reusing`] builds a level in bands
/// of cell rows instead of whole: a level whose blocks would take more than
/// `max_block_bytes` is split. The bands give the same windows, with the
/// same scores, as the whole level (each window and its neighbours above and
/// below in one band), for windows up to `window_cells_h` cells high; what
/// they save is memory: the largest level of a 3840x2160 frame on a pyramid
/// reaching 1.9x holds about 260 MB of blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Banding {
    /// Most bytes of block vectors in one band (a level within it is built whole).
    pub max_block_bytes: usize,
    /// Height in cells of the tallest window scored on the levels.
    pub window_cells_h: usize,
}

/// HOG grids of one image at several scales.
#[derive(Debug, Clone)]
pub struct FeaturePyramid {
    /// Width of the original image.
    pub image_width: u32,
    /// Height of the original image.
    pub image_height: u32,
    /// The parameters every level's grid was made with.
    pub hog: HogParams,
    /// Levels, largest scale first.
    pub levels: Vec<PyramidLevel>,
}

impl FeaturePyramid {
    /// Builds the pyramid of `img`: one [`HogGrid`] per scale of `cfg`.
    ///
    /// Levels whose resized image holds less than one HOG block are left
    /// out, so a tiny image or an invalid config gives an empty pyramid.
    /// Levels are built in parallel.
    pub fn build(img: &RgbImage, hog: &HogParams, cfg: &PyramidConfig) -> FeaturePyramid {
        let (w, h) = img.dimensions();
        let levels: Vec<PyramidLevel> = plan(w, h, hog, cfg)
            .par_iter()
            .map(|g| g.levels(img, hog))
            .collect::<Vec<_>>()
            .into_iter()
            .flatten()
            .collect();
        FeaturePyramid {
            image_width: w,
            image_height: h,
            hog: *hog,
            levels,
        }
    }

    /// Calls `f` on every level [`Self::build`] makes, largest scale first,
    /// building them one source at a time: peak memory is one level plus,
    /// with [`PyramidConfig::approx_levels`], the cell histograms it is
    /// approximated from. The levels are those of [`Self::build`].
    ///
    /// Each level is lent to `f` and its memory then reused for the next
    /// (smaller) one, so the whole pass allocates about one level's worth
    /// (see [`LevelBuffers`]).
    pub fn for_each_level(
        img: &RgbImage,
        hog: &HogParams,
        cfg: &PyramidConfig,
        mut f: impl FnMut(&PyramidLevel),
    ) {
        let mut buffers = LevelBuffers::default();
        Self::for_each_level_reusing(img, hog, cfg, &mut buffers, &mut f);
    }

    /// [`Self::for_each_level`] reusing `buffers` (left holding the memory
    /// of the largest level, for the next image).
    pub fn for_each_level_reusing(
        img: &RgbImage,
        hog: &HogParams,
        cfg: &PyramidConfig,
        buffers: &mut LevelBuffers,
        mut f: impl FnMut(&PyramidLevel),
    ) {
        let (w, h) = img.dimensions();
        let groups = plan(w, h, hog, cfg);
        buffers.share_sizes(w, h, hog, groups.iter().map(|g| g.exact));
        for g in groups {
            g.for_each(img, hog, buffers, &mut f);
        }
        buffers.end_frame();
    }

    /// [`Self::for_each_level_reusing`], but a level whose blocks would take
    /// more than `banding.max_block_bytes` is lent to `f` in bands of cell
    /// rows (see [`Banding`], [`LevelBand`]), each built from the level's
    /// resized image, so that peak memory is one band and not one level. The
    /// windows the bands report, and their scores, are those of the whole
    /// level. Levels approximated from others
    /// ([`PyramidConfig::approx_levels`]) are always built whole.
    pub fn for_each_band_reusing(
        img: &RgbImage,
        hog: &HogParams,
        cfg: &PyramidConfig,
        buffers: &mut LevelBuffers,
        banding: Banding,
        mut f: impl FnMut(&PyramidLevel),
    ) {
        let (w, h) = img.dimensions();
        let groups = plan(w, h, hog, cfg);
        buffers.share_sizes(w, h, hog, groups.iter().map(|g| g.exact));
        for g in groups {
            if !g.approx.is_empty() || !buffers.banded_level(img, hog, g.exact, banding, &mut f) {
                g.for_each(img, hog, buffers, &mut f);
            }
        }
        buffers.end_frame();
    }

    /// The scales of `cfg` whose level of a `w x h` image holds at least one
    /// HOG block, largest first: the levels [`Self::build`] makes (down to
    /// [`PyramidConfig::frame_min_scale_px`]` / h` when that is set and smaller
    /// than `min_scale`).
    pub fn scales_for(w: u32, h: u32, hog: &HogParams, cfg: &PyramidConfig) -> Vec<f32> {
        let min_side = (hog.cell * hog.block.max(1)) as f32;
        let cfg = PyramidConfig {
            min_scale: cfg.min_scale_for(h),
            ..*cfg
        };
        cfg.scales()
            .into_iter()
            .filter(|s| (w as f32 * s).round() >= min_side && (h as f32 * s).round() >= min_side)
            .collect()
    }

    /// One level of the pyramid of `img`: the image resized by `scale` and its
    /// [`HogGrid`]. `None` (with a warning) when the resize fails. Building
    /// levels one at a time, and dropping each when done, keeps only one
    /// level in memory (see [`crate::Detector::detect`]).
    pub fn level(img: &RgbImage, hog: &HogParams, scale: f32) -> Option<PyramidLevel> {
        Self::level_reusing(img, hog, scale, &mut LevelBuffers::default())
    }

    /// [`Self::level`] in the memory of `buffers` (give the level back with
    /// [`LevelBuffers::recycle`] when done): the same level, value for value.
    pub fn level_reusing(
        img: &RgbImage,
        hog: &HogParams,
        scale: f32,
        buffers: &mut LevelBuffers,
    ) -> Option<PyramidLevel> {
        let (w, h) = img.dimensions();
        let shape = LevelShape::of(w, h, hog, scale);
        let (rw, rh) = shape.source;
        let grid = if shape.half_cells {
            buffers.resized_grid(img, rw, rh, scale, |r, b| {
                HogGrid::compute_half_cells(r, hog, b)
            })?
        } else if shape.source == (w, h) {
            HogGrid::compute_reusing(img, hog, std::mem::take(&mut buffers.hog))
        } else {
            buffers.resized_grid(img, rw, rh, scale, |r, b| {
                HogGrid::compute_reusing(r, hog, b)
            })?
        };
        Some(PyramidLevel::of_image(scale, (w, h), shape.nominal, grid))
    }
}

/// How the level at `scale` of a `w x h` image is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LevelShape {
    /// Size of the image the grid is computed on: the image resized by
    /// `scale`, or with half-size cells by half of it.
    source: (u32, u32),
    /// The level's nominal size (twice `source` with half-size cells).
    nominal: (u32, u32),
    /// Half-size cells on the image at half the scale ([`HogParams::half_cells_at`]).
    half_cells: bool,
}

impl LevelShape {
    fn of(w: u32, h: u32, hog: &HogParams, scale: f32) -> Self {
        let half_cells = scale > 1.0 && hog.half_cells_at(f64::from(scale));
        let f = if half_cells { scale * 0.5 } else { scale };
        let side = |n: u32| ((n as f32 * f).round() as u32).max(1);
        let source = (side(w), side(h));
        let k = if half_cells { 2 } else { 1 };
        LevelShape {
            source,
            nominal: (k * source.0, k * source.1),
            half_cells,
        }
    }
}

impl PyramidLevel {
    /// The level at nominal `scale` of an `image` (width, height) whose
    /// grid covers `level` (width, height) pixels.
    fn of_image(scale: f32, image: (u32, u32), level: (u32, u32), grid: HogGrid) -> Self {
        PyramidLevel {
            scale,
            scale_x: level.0 as f32 / image.0 as f32,
            scale_y: level.1 as f32 / image.1 as f32,
            width: level.0,
            height: level.1,
            grid,
            band: LevelBand::WHOLE,
        }
    }
}

/// Memory kept from one pyramid level to the next: the resized image and
/// the HOG grid's arrays. Levels come largest first, so after the first
/// image nothing more is allocated (the images kept for a second level of
/// the same size, below, reuse their memory from frame to frame). A fresh allocation
/// of tens of megabytes costs a page fault and a cleared page per 4 KiB:
/// in perf samples of the cascade detecting the 10 1080p test frames of
/// d1080, the kernel's page clearing fell from 4.7 % to 2.0 % of the time
/// with these buffers (the frames' own decoding and the report are the rest).
/// Within one frame, an image resized for a level with half-size cells is
/// kept for the level one octave smaller, which resizes to the same size
/// (the same image, so the same grids): on a 1080p frame, three of the
/// cascade's thirteen resizes.
#[derive(Debug, Default)]
pub struct LevelBuffers {
    rgb: Vec<u8>,
    /// Resized images of the frame being built that a later level of it
    /// resizes to again (a level with half-size cells computes its grid on
    /// the image of the level one octave smaller), with their sizes; and
    /// the sizes wanted twice (see [`LevelBuffers::share_sizes`]).
    shared: Vec<((u32, u32), Vec<u8>)>,
    share: Vec<(u32, u32)>,
    /// Image memory of shared images once used, for the next frame's.
    spare: Vec<Vec<u8>>,
    hog: HogBuffers,
    /// The resizer and its intermediate image (the horizontal pass's
    /// output), made on first use.
    resizer: Option<Resizer>,
}

impl LevelBuffers {
    /// Takes back the grid memory of `level`, keeping it when it is larger
    /// than the grid memory held (the image memory comes back when the
    /// level is built).
    pub fn recycle(&mut self, level: PyramidLevel) {
        let b = level.grid.into_buffers();
        if b.bytes() > self.hog.bytes() {
            self.hog = b;
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.rgb.capacity()
            + self.shared.iter().map(|(_, v)| v.capacity()).sum::<usize>()
            + self.spare.iter().map(Vec::capacity).sum::<usize>()
            + self.hog.bytes()
            + self
                .resizer
                .as_ref()
                .map_or(0, Resizer::size_of_internal_buffers)
    }

    /// Lends the level of `img` at `scale` to `f` in bands (see
    /// [`FeaturePyramid::for_each_band_reusing`]) and returns true, or
    /// returns false without building anything when its blocks fit in
    /// `banding.max_block_bytes` (or the HOG parameters are invalid).
    fn banded_level(
        &mut self,
        img: &RgbImage,
        hog: &HogParams,
        scale: f32,
        banding: Banding,
        f: &mut impl FnMut(&PyramidLevel),
    ) -> bool {
        if !hog.is_valid() {
            return false;
        }
        let (w, h) = img.dimensions();
        // The same sizes and images as `FeaturePyramid::level_reusing`.
        let shape = LevelShape::of(w, h, hog, scale);
        let ((rw, rh), half) = (shape.source, shape.half_cells);
        let cell = hog.computed_cell(half);
        let (cells_x, cells_y) = (rw as usize / cell, rh as usize / cell);
        let block = hog.block.max(1);
        let row_bytes = (cells_x + 1).saturating_sub(block) * hog.block_len() * 4;
        let win_h = banding.window_cells_h.max(block);
        if row_bytes * (cells_y + 1).saturating_sub(block) <= banding.max_block_bytes
            || cells_y < win_h
        {
            return false;
        }
        // Window rows of the whole level, and how many one band owns: its
        // grid holds one cell row above them and a window's height below.
        let window_rows = cells_y + 1 - win_h;
        let grid_rows = banding.max_block_bytes / row_bytes.max(1) + 1;
        let own = grid_rows.saturating_sub(1 + win_h).max(win_h);
        let mut lend = |r: &RgbImage, this: &mut Self| {
            let mut first = 0;
            while first < window_rows {
                let end = (first + own).min(window_rows);
                let start = first.saturating_sub(1);
                let stop = (end + win_h).min(cells_y);
                let grid = HogGrid::compute_rows_reusing(
                    r,
                    hog,
                    half,
                    start..stop,
                    std::mem::take(&mut this.hog),
                );
                let mut level = PyramidLevel::of_image(scale, (w, h), shape.nominal, grid);
                level.band = LevelBand {
                    row_offset: start,
                    first_window_row: first - start,
                    end_window_row: end - start,
                };
                f(&level);
                this.recycle(level);
                first = end;
            }
        };
        if !half && (rw, rh) == (w, h) {
            lend(img, self);
            return true;
        }
        match self.resized(img, rw, rh) {
            Ok((r, reused)) => {
                lend(&r, self);
                self.release(r, reused);
            }
            Err(e) => tracing::warn!("pyramid level {scale} skipped: {e}"),
        }
        true
    }

    /// Notes which resized sizes more than one of the levels of a `w x h`
    /// frame at `scales` (exact levels) uses, so that the image resized for
    /// the first is kept for the second instead of resized again: with
    /// half-size cells above 1x, the levels at `s > 1` and `s / 2` compute
    /// their grids on the same image. Forgets what the previous frame kept.
    fn share_sizes(&mut self, w: u32, h: u32, hog: &HogParams, scales: impl Iterator<Item = f32>) {
        self.end_frame();
        let sizes: Vec<(u32, u32)> = scales
            .map(|s| LevelShape::of(w, h, hog, s).source)
            .filter(|&d| d != (w, h))
            .collect();
        for (i, d) in sizes.iter().enumerate() {
            if sizes[..i].contains(d) && !self.share.contains(d) {
                self.share.push(*d);
            }
        }
    }

    /// Drops the frame's shared images (their memory goes to `spare`).
    fn end_frame(&mut self) {
        self.share.clear();
        let kept = std::mem::take(&mut self.shared);
        for (_, v) in kept {
            self.keep_spare(v);
        }
    }

    /// Holds `v` for a later frame's shared image, up to a few of them.
    fn keep_spare(&mut self, v: Vec<u8>) {
        const MAX_SPARE: usize = 4;
        if self.spare.len() < MAX_SPARE {
            self.spare.push(v);
        }
    }

    /// `img` resized to `w x h`: the frame's shared image of that size when
    /// one is kept (`true`), else resized now into held memory (`false`).
    fn resized(&mut self, img: &RgbImage, w: u32, h: u32) -> Result<(RgbImage, bool), String> {
        if let Some(i) = self.shared.iter().position(|(d, _)| *d == (w, h)) {
            let (_, v) = self.shared.swap_remove(i);
            return RgbImage::from_raw(w, h, v)
                .map(|r| (r, true))
                .ok_or_else(|| "shared resized image has the wrong size".to_string());
        }
        let buf = if self.share.contains(&(w, h)) {
            self.spare.pop().unwrap_or_default()
        } else {
            std::mem::take(&mut self.rgb)
        };
        let resizer = self.resizer.get_or_insert_with(Resizer::new);
        resize_crop_rgb_into(img, None, w, h, buf, resizer).map(|r| (r, false))
    }

    /// Gives back an image from [`Self::resized`] once its grid is built:
    /// kept for the frame's later level of the same size, or its memory held.
    fn release(&mut self, r: RgbImage, reused: bool) {
        let d = r.dimensions();
        if reused {
            self.keep_spare(r.into_raw());
        } else if self.share.contains(&d) {
            self.shared.push((d, r.into_raw()));
        } else {
            self.rgb = r.into_raw();
        }
    }

    /// `compute` on `img` resized to `w x h` in the held image memory,
    /// given the held grid memory; `None` (with a warning naming the
    /// level's `scale`) when the resize fails.
    fn resized_grid(
        &mut self,
        img: &RgbImage,
        w: u32,
        h: u32,
        scale: f32,
        compute: impl FnOnce(&RgbImage, HogBuffers) -> HogGrid,
    ) -> Option<HogGrid> {
        let hog = std::mem::take(&mut self.hog);
        match self.resized(img, w, h) {
            Ok((r, reused)) => {
                let grid = compute(&r, hog);
                self.release(r, reused);
                Some(grid)
            }
            Err(e) => {
                self.hog = hog;
                tracing::warn!("pyramid level {scale} skipped: {e}");
                None
            }
        }
    }
}

/// One exactly computed level and the levels approximated from it.
#[derive(Debug, Clone, PartialEq)]
struct Group {
    /// Scale of the exact level, the group's first.
    exact: f32,
    /// Scales of the approximated levels, largest first.
    approx: Vec<f32>,
}

/// Exponent of the power law `q^lambda` relating the gradient energy per
/// pixel of an approximated level to that of the exact level it comes from,
/// `q` being the ratio of their pixel sizes in image pixels (`> 1`).
/// Fitted by least squares on `log(exact energy / resampled energy) =
/// lambda log q` over the first 12 frames (84 level pairs) of the images
/// of `railwatch synth --out d1080 --train 30 --test 10 --seed 11`, by
/// `examples/pyramid_speed.rs fit`. Since blocks are L2-Hys
/// normalised, it only matters where a block's energy is comparable to the
/// normalisation's regulariser.
pub const LAMBDA: f32 = 0.57;

/// The groups of levels [`FeaturePyramid::build`] makes, largest scale first:
/// every level its own group when exact, else every `approx_levels + 1`-th
/// level exact and the ones after it approximated from it.
fn plan(w: u32, h: u32, hog: &HogParams, cfg: &PyramidConfig) -> Vec<Group> {
    let step = cfg.approx_levels + 1;
    let mut out: Vec<Group> = Vec::new();
    for (i, s) in FeaturePyramid::scales_for(w, h, hog, cfg)
        .into_iter()
        .enumerate()
    {
        match out.last_mut() {
            Some(g) if i % step != 0 => g.approx.push(s),
            _ => out.push(Group {
                exact: s,
                approx: Vec::new(),
            }),
        }
    }
    out
}

impl Group {
    /// Lends the group's levels to `f`, exact level first, each one's memory
    /// going back to `buffers` once `f` is done with it.
    fn for_each(
        &self,
        img: &RgbImage,
        hog: &HogParams,
        buffers: &mut LevelBuffers,
        f: &mut impl FnMut(&PyramidLevel),
    ) {
        if let Some(first) = FeaturePyramid::level_reusing(img, hog, self.exact, buffers) {
            self.each_from(img, hog, first, &mut |l| {
                f(&l);
                buffers.recycle(l);
            });
        }
    }

    fn levels(&self, img: &RgbImage, hog: &HogParams) -> Vec<PyramidLevel> {
        let mut out = Vec::with_capacity(1 + self.approx.len());
        if let Some(first) = FeaturePyramid::level(img, hog, self.exact) {
            self.each_from(img, hog, first, &mut |l| out.push(l));
        }
        out
    }

    /// Gives `f` the exact level `first`, then the levels approximated from it.
    fn each_from(
        &self,
        img: &RgbImage,
        hog: &HogParams,
        first: PyramidLevel,
        f: &mut impl FnMut(PyramidLevel),
    ) {
        let (w, h) = img.dimensions();
        if self.approx.is_empty() {
            f(first);
            return;
        }
        let src = (first.grid.cells_only_copy(), first.scale_x, first.scale_y);
        f(first);
        for &t in &self.approx {
            f(approximate_level(&src.0, src.1, src.2, w, h, hog, t));
        }
    }
}

/// The level of a `w x h` image at `scale`, its cell histograms resampled
/// from those of `src` (a grid of the image resized by `src_scale_x,
/// src_scale_y`, with cells no larger than the level's in image pixels)
/// instead of computed, then block-normalised as usual.
///
/// Each level cell gets the source cell histograms bilinearly interpolated
/// at its centre (separable, see `interp_weights`), times the cell-area ratio
/// and the gradient-energy correction `q^lambda` ([`LAMBDA`]; `q` = level
/// pixel / source pixel).
/// Level cells past the source grid use the source cells that exist. The
/// level has the size and `scale_x, scale_y` of [`FeaturePyramid::level`].
pub fn approximate_level(
    src: &HogGrid,
    src_scale_x: f32,
    src_scale_y: f32,
    w: u32,
    h: u32,
    hog: &HogParams,
    scale: f32,
) -> PyramidLevel {
    approximate_level_with(src, src_scale_x, src_scale_y, w, h, hog, scale, LAMBDA)
}

/// [`approximate_level`] with the energy exponent `lambda` given (for fitting it).
#[allow(clippy::too_many_arguments)]
pub fn approximate_level_with(
    src: &HogGrid,
    src_scale_x: f32,
    src_scale_y: f32,
    w: u32,
    h: u32,
    hog: &HogParams,
    scale: f32,
    lambda: f32,
) -> PyramidLevel {
    let lw = ((w as f32 * scale).round() as u32).max(1);
    let lh = ((h as f32 * scale).round() as u32).max(1);
    let (scale_x, scale_y) = (lw as f32 / w as f32, lh as f32 / h as f32);
    let valid =
        hog.is_valid() && src.params().bins == hog.bins && src.params().signed == hog.signed;
    let (cx_n, cy_n) = if valid {
        (lw as usize / hog.cell, lh as usize / hog.cell)
    } else {
        (0, 0)
    };
    let bins = hog.bins;
    let sc = src.params().cell as f32;
    // Level cell edges in source cell units: level px -> image px -> source px -> cells.
    let rx = hog.cell as f32 * src_scale_x / (scale_x * sc);
    let ry = hog.cell as f32 * src_scale_y / (scale_y * sc);
    let wx = interp_weights(cx_n, rx, src.cells_x());
    let wy = interp_weights(cy_n, ry, src.cells_y());
    let q = (src_scale_x * src_scale_y).sqrt() / scale;
    let area = (hog.cell as f32 / sc).powi(2);
    let gain = area * q.powf(lambda);
    let (sx_n, s_cells) = (src.cells_x(), src.cell_histograms());
    // Every source row resampled in x once, then rows combined in y.
    let sy_used = wy
        .iter()
        .flatten()
        .map(|&(sy, _)| sy + 1)
        .max()
        .unwrap_or(0);
    let row_len = cx_n * bins;
    let mut tmp = vec![0f32; sy_used * row_len];
    if bins == 9 {
        resample_rows::<9>(s_cells, sx_n, &wx, &mut tmp);
    } else {
        resample_rows_dyn(s_cells, sx_n, bins, &wx, &mut tmp);
    }
    let mut cells = vec![0f32; cy_n * row_len];
    for (out, wys) in cells.chunks_exact_mut(row_len.max(1)).zip(&wy) {
        for &(sy, a) in wys {
            let a = a * gain;
            for (d, v) in out.iter_mut().zip(&tmp[sy * row_len..(sy + 1) * row_len]) {
                *d += a * v;
            }
        }
    }
    PyramidLevel {
        scale,
        scale_x,
        scale_y,
        width: lw,
        height: lh,
        grid: HogGrid::from_cells(hog, cx_n, cy_n, cells),
        band: LevelBand::WHOLE,
    }
}

/// Resamples each row of `tmp.len() / (wx.len() * B)` source cell rows in x.
fn resample_rows<const B: usize>(
    src: &[f32],
    sx_n: usize,
    wx: &[Vec<(usize, f32)>],
    tmp: &mut [f32],
) {
    let row_len = wx.len() * B;
    if row_len == 0 {
        return;
    }
    for (sy, out) in tmp.chunks_exact_mut(row_len).enumerate() {
        let srow = &src[sy * sx_n * B..(sy + 1) * sx_n * B];
        for (dst, wxs) in out.chunks_exact_mut(B).zip(wx) {
            let mut acc = [0f32; B];
            for &(sx, b) in wxs {
                let v: &[f32; B] = srow[sx * B..(sx + 1) * B].try_into().expect("B values");
                for k in 0..B {
                    acc[k] += b * v[k];
                }
            }
            dst.copy_from_slice(&acc);
        }
    }
}

/// [`resample_rows`] for any number of bins.
fn resample_rows_dyn(
    src: &[f32],
    sx_n: usize,
    bins: usize,
    wx: &[Vec<(usize, f32)>],
    tmp: &mut [f32],
) {
    let row_len = wx.len() * bins;
    if row_len == 0 {
        return;
    }
    for (sy, out) in tmp.chunks_exact_mut(row_len).enumerate() {
        let srow = &src[sy * sx_n * bins..(sy + 1) * sx_n * bins];
        for (dst, wxs) in out.chunks_exact_mut(bins).zip(wx) {
            for &(sx, b) in wxs {
                for (d, v) in dst.iter_mut().zip(&srow[sx * bins..(sx + 1) * bins]) {
                    *d += b * v;
                }
            }
        }
    }
}

/// Per level cell `t in 0..n`, the source cells it is interpolated from and
/// their weights: bilinear interpolation of the source cells (centre of
/// cell `j` at `j`) at the level cell's centre, `(t + 1/2) r - 1/2`, `r`
/// being the level cell side in source cells. Clamped to the `src_n` source
/// cells. Area-weighted means (a box of width `r`) and tents as wide as the
/// level cell measured worse: smoother histograms, fewer windows above the
/// operating threshold and a lower F1 on the 1080p test frames.
fn interp_weights(n: usize, r: f32, src_n: usize) -> Vec<Vec<(usize, f32)>> {
    (0..n)
        .map(|t| {
            if src_n == 0 {
                return Vec::new();
            }
            let c = ((t as f32 + 0.5) * r - 0.5).max(0.0);
            let j0 = (c.floor() as usize).min(src_n - 1);
            let f = c - j0 as f32;
            if j0 + 1 < src_n && f > 0.0 {
                vec![(j0, 1.0 - f), (j0 + 1, f)]
            } else {
                vec![(j0, 1.0)]
            }
        })
        .collect()
}

/// The resampling filter of pyramid levels and training crops (they must match).
pub(crate) const RESIZE_FILTER: FilterType = FilterType::Bilinear;

/// Resizes `img` to `w x h` with a bilinear filter (`RESIZE_FILTER`).
pub fn resize_rgb(img: &RgbImage, w: u32, h: u32) -> Result<RgbImage, String> {
    resize_crop_rgb(img, None, w, h)
}

/// Resizes the sub-pixel region `crop = (left, top, width, height)` of `img`
/// (the whole image for `None`) to `w x h` with a bilinear filter (`RESIZE_FILTER`).
pub fn resize_crop_rgb(
    img: &RgbImage,
    crop: Option<(f64, f64, f64, f64)>,
    w: u32,
    h: u32,
) -> Result<RgbImage, String> {
    resize_crop_rgb_into(img, crop, w, h, Vec::new(), &mut Resizer::new())
}

/// [`resize_crop_rgb`] into the memory of `buf` (whose contents do not
/// matter: every pixel is written), with `resizer` (which keeps its
/// intermediate image from call to call).
fn resize_crop_rgb_into(
    img: &RgbImage,
    crop: Option<(f64, f64, f64, f64)>,
    w: u32,
    h: u32,
    mut buf: Vec<u8>,
    resizer: &mut Resizer,
) -> Result<RgbImage, String> {
    let src = TypedImageRef::<U8x3>::from_buffer(img.width(), img.height(), img.as_raw())
        .map_err(|e| e.to_string())?;
    resize_without_clearing(&mut buf, w as usize * h as usize * 3);
    {
        let mut dst = TypedImage::<U8x3>::from_buffer(w, h, &mut buf).map_err(|e| e.to_string())?;
        let mut opts = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(RESIZE_FILTER));
        if let Some((l, t, cw, ch)) = crop {
            opts = opts.crop(l, t, cw, ch);
        }
        resizer
            .resize_typed(&src, &mut dst, &opts)
            .map_err(|e| e.to_string())?;
    }
    RgbImage::from_raw(w, h, buf).ok_or_else(|| "resized buffer has the wrong size".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_are_geometric_and_bounded() {
        let c = PyramidConfig {
            min_scale: 0.3,
            max_scale: 1.6,
            scales_per_octave: 3,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        let s = c.scales();
        assert!((s[0] - 1.6).abs() < 1e-6);
        assert!(s.iter().all(|&x| (0.3..=1.6).contains(&x)));
        for p in s.windows(2) {
            assert!((p[1] / p[0] - 2f32.powf(-1.0 / 3.0)).abs() < 1e-5);
        }
        assert!(*s.last().unwrap() * 2f32.powf(-1.0 / 3.0) < 0.3);
        let bad = PyramidConfig {
            min_scale: 2.0,
            max_scale: 1.0,
            scales_per_octave: 3,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        assert!(bad.scales().is_empty());
    }

    #[test]
    fn object_height_config_maps_heights_to_target() {
        let c = PyramidConfig::for_object_heights(16.0, 15.0, 80.0, 4);
        assert_eq!(c.max_scale, 16.0 / 15.0);
        assert!(c.min_scale < 16.0 / 80.0);
        assert!((c.min_scale - 16.0 / (80.0 * (1.0 + PyramidConfig::HEIGHT_SLACK))).abs() < 1e-6);
        // The largest level's objects are min_h tall.
        let top = c.scales()[0];
        assert!((16.0 / top - 15.0).abs() < 1e-4);
    }

    /// Smooth structure at several scales (so that levels agree with each
    /// other), plus a few thin bars.
    fn multiscale(w: u32, h: u32, shift: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let (x, y) = (x + shift, y + shift / 2);
            let (fx, fy) = (x as f32, y as f32);
            let v = 128.0
                + 50.0 * (fx / 9.0 + fy / 23.0).sin()
                + 40.0 * (fx * fy / 2000.0).sin()
                + 30.0 * ((fx - 2.0 * fy) / 31.0).cos();
            let bar = (x % 53) < 5 && (y % 90) < 60;
            let v = if bar { 20.0 } else { v };
            image::Rgb([v as u8, (v * 0.8) as u8, (255.0 - v) as u8])
        })
    }

    fn cfg(approx_levels: usize) -> PyramidConfig {
        PyramidConfig {
            min_scale: 0.3,
            max_scale: 1.5,
            scales_per_octave: 4,
            approx_levels,
            frame_min_scale_px: None,
        }
    }

    #[test]
    fn tall_frames_get_the_smaller_scales_of_the_same_series() {
        let plain = cfg(0);
        let tall = PyramidConfig {
            frame_min_scale_px: Some(120.0),
            ..plain
        };
        let hog = HogParams::default();
        let base = FeaturePyramid::scales_for(1920, 1080, &hog, &plain);
        // 120 / 1080: levels down to 0.111 for a 1080 px frame; a 300 px
        // frame gets none beyond the trained 0.3 (120 / 300 = 0.4).
        let more = FeaturePyramid::scales_for(1920, 1080, &hog, &tall);
        assert_eq!(&more[..base.len()], &base[..]);
        assert!(more.len() > base.len());
        assert!(*more.last().unwrap() >= 120.0 / 1080.0 * (1.0 - 1e-6));
        assert!(*more.last().unwrap() < 0.15);
        assert_eq!(
            FeaturePyramid::scales_for(400, 300, &hog, &tall),
            FeaturePyramid::scales_for(400, 300, &hog, &plain)
        );
        assert!(tall.is_valid());
        assert!(!PyramidConfig {
            frame_min_scale_px: Some(0.0),
            ..plain
        }
        .is_valid());
    }

    /// Relative L1 difference of two grids' blocks.
    fn block_error(a: &HogGrid, b: &HogGrid) -> f32 {
        assert_eq!(a.blocks().len(), b.blocks().len());
        let num: f32 = a
            .blocks()
            .iter()
            .zip(b.blocks())
            .map(|(x, y)| (x - y).abs())
            .sum();
        num / a.blocks().iter().sum::<f32>()
    }

    #[test]
    fn the_exact_setting_builds_every_level_exactly_and_streams_the_same_levels() {
        let img = multiscale(160, 120, 0);
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let p = FeaturePyramid::build(&img, &hog, &cfg(0));
        let scales = FeaturePyramid::scales_for(160, 120, &hog, &cfg(0));
        assert_eq!(p.levels.len(), scales.len());
        for (l, &s) in p.levels.iter().zip(&scales) {
            let e = FeaturePyramid::level(&img, &hog, s).unwrap();
            assert_eq!(l.grid, e.grid, "level {s} must be bit-identical");
        }
        for a in [0, 3] {
            let built = FeaturePyramid::build(&img, &hog, &cfg(a));
            let mut streamed = Vec::new();
            FeaturePyramid::for_each_level(&img, &hog, &cfg(a), |l| streamed.push(l.clone()));
            assert_eq!(built.levels.len(), streamed.len());
            for (x, y) in built.levels.iter().zip(&streamed) {
                assert_eq!((x.scale, x.width, &x.grid), (y.scale, y.width, &y.grid));
            }
        }
    }

    /// Cosine similarity of two equally long vectors.
    fn cosine(a: &[f32], b: &[f32]) -> f32 {
        let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let na: f32 = a.iter().map(|x| x * x).sum::<f32>().sqrt();
        let nb: f32 = b.iter().map(|x| x * x).sum::<f32>().sqrt();
        dot / (na * nb).max(1e-12)
    }

    #[test]
    fn half_cells_replace_upsampled_levels_with_close_features() {
        let img = multiscale(200, 150, 3);
        let up = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let half = HogParams {
            half_cells_from: Some(1.0),
            ..up
        };
        // Levels at or below 1x do not change.
        for s in [1.0, 0.8] {
            let a = FeaturePyramid::level(&img, &up, s).unwrap();
            let b = FeaturePyramid::level(&img, &half, s).unwrap();
            assert_eq!(a.grid.blocks(), b.grid.blocks(), "scale {s}");
        }
        for s in [1.3, 1.8] {
            let a = FeaturePyramid::level(&img, &up, s).unwrap();
            let b = FeaturePyramid::level(&img, &half, s).unwrap();
            // The nominal level: the same parameters, cells and image mapping
            // (to a pixel), and every value is written.
            assert_eq!(b.grid.params(), &half);
            assert!(a.grid.cells_x().abs_diff(b.grid.cells_x()) <= 1);
            assert!(a.grid.cells_y().abs_diff(b.grid.cells_y()) <= 1);
            assert!((a.scale_x - b.scale_x).abs() * 200.0 <= 1.0);
            assert!(b.width % 2 == 0 && b.height % 2 == 0);
            assert_eq!(
                b.grid.blocks().len(),
                b.grid.blocks_x() * b.grid.blocks_y() * half.block_len()
            );
            // The same image structure block for block, computed from a
            // quarter of the pixels.
            let (bx, by) = (
                a.grid.blocks_x().min(b.grid.blocks_x()),
                a.grid.blocks_y().min(b.grid.blocks_y()),
            );
            let rows = |g: &HogGrid| -> Vec<f32> {
                (0..by)
                    .flat_map(|y| g.block_run(0, y, bx).to_vec())
                    .collect()
            };
            let c = cosine(&rows(&a.grid), &rows(&b.grid));
            assert!(c > 0.9, "scale {s}: cosine {c}");
        }
        // Only levels from the threshold on take half cells.
        let from = HogParams {
            half_cells_from: Some(1.5),
            ..up
        };
        let level = |p: &HogParams, s: f32| FeaturePyramid::level(&img, p, s).unwrap().grid;
        assert_eq!(level(&from, 1.3).blocks(), level(&up, 1.3).blocks());
        assert_eq!(level(&from, 1.8).blocks(), level(&half, 1.8).blocks());
        assert_ne!(level(&from, 1.8).blocks(), level(&up, 1.8).blocks());
        // An odd cell cannot be halved, and the threshold is at least 1.
        assert!(!HogParams { cell: 5, ..half }.is_valid());
        assert!(!HogParams {
            half_cells_from: Some(0.5),
            ..up
        }
        .is_valid());
    }

    #[test]
    fn levels_built_in_the_memory_of_a_larger_image_are_the_same() {
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let big = multiscale(240, 180, 5);
        let small = multiscale(160, 120, 0);
        let mut buffers = LevelBuffers::default();
        FeaturePyramid::for_each_level_reusing(&big, &hog, &cfg(0), &mut buffers, |_| {});
        let held = buffers.bytes();
        assert!(held > 0);
        let built = FeaturePyramid::build(&small, &hog, &cfg(0));
        let mut streamed = Vec::new();
        FeaturePyramid::for_each_level_reusing(&small, &hog, &cfg(0), &mut buffers, |l| {
            streamed.push(l.clone())
        });
        assert_eq!(built.levels.len(), streamed.len());
        for (x, y) in built.levels.iter().zip(&streamed) {
            assert_eq!((x.scale, x.width, &x.grid), (y.scale, y.width, &y.grid));
        }
        // Nothing larger was needed, so nothing more was allocated.
        assert_eq!(buffers.bytes(), held);
    }

    #[test]
    fn levels_sharing_a_resized_image_are_those_built_alone() {
        // Half-size cells above 1x: the level at 1.5 is computed on the image
        // at 0.75, the very image of the level at 0.75 (and 1.26 / 0.63, 1.06 / 0.53).
        let hog = HogParams {
            cell: 4,
            half_cells_from: Some(1.0),
            ..HogParams::default()
        };
        let scales = FeaturePyramid::scales_for(160, 120, &hog, &cfg(0));
        let mut buffers = LevelBuffers::default();
        buffers.share_sizes(160, 120, &hog, scales.iter().copied());
        assert_eq!(buffers.share.len(), 3, "{:?}", buffers.share);
        for (i, img) in [multiscale(160, 120, 0), multiscale(160, 120, 9)]
            .iter()
            .enumerate()
        {
            let mut streamed = Vec::new();
            FeaturePyramid::for_each_level_reusing(img, &hog, &cfg(0), &mut buffers, |l| {
                streamed.push(l.clone())
            });
            assert_eq!(streamed.len(), scales.len());
            for (l, &s) in streamed.iter().zip(&scales) {
                let alone = FeaturePyramid::level(img, &hog, s).unwrap();
                assert_eq!(l.grid, alone.grid, "frame {i}, level {s}");
            }
            // The frame's shared images are given back when it is done.
            assert!(buffers.shared.is_empty() && buffers.share.is_empty());
        }
    }

    #[test]
    fn bands_hold_the_rows_of_the_whole_level_and_report_each_window_row_once() {
        let img = multiscale(230, 170, 3);
        let hog = HogParams {
            cell: 4,
            half_cells_from: Some(1.0),
            ..HogParams::default()
        };
        let cfg = PyramidConfig {
            min_scale: 0.6,
            max_scale: 1.8,
            scales_per_octave: 2,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        let banding = Banding {
            max_block_bytes: 20 << 10,
            window_cells_h: 10,
        };
        let whole = FeaturePyramid::build(&img, &hog, &cfg);
        let mut bands: Vec<PyramidLevel> = Vec::new();
        let mut buffers = LevelBuffers::default();
        FeaturePyramid::for_each_band_reusing(&img, &hog, &cfg, &mut buffers, banding, |l| {
            bands.push(l.clone())
        });
        let mut banded_levels = 0;
        for level in &whole.levels {
            let g = &level.grid;
            let of: Vec<&PyramidLevel> = bands.iter().filter(|b| b.scale == level.scale).collect();
            assert!(!of.is_empty());
            if of.len() > 1 {
                banded_levels += 1;
            }
            let window_rows = g.cells_y() + 1 - banding.window_cells_h;
            let mut next = 0;
            for b in &of {
                assert_eq!((b.width, b.height), (level.width, level.height));
                assert!(g.blocks().len() * 4 > banding.max_block_bytes || of.len() == 1);
                let (off, bg) = (b.band.row_offset, &b.grid);
                // The band's cells and blocks are the whole level's, value for value.
                let cells = g.cells_x() * hog.bins;
                assert_eq!(
                    bg.cell_histograms(),
                    &g.cell_histograms()[off * cells..(off + bg.cells_y()) * cells]
                );
                for by in 0..bg.blocks_y() {
                    assert_eq!(
                        bg.block_run(0, by, bg.blocks_x()),
                        g.block_run(0, by + off, g.blocks_x())
                    );
                }
                // Window rows are reported in order, each by one band, with the
                // rows above and below it in the same band.
                let first = off + b.band.first_window_row;
                assert_eq!(first, next);
                let end = (off + b.band.end_window_row).min(window_rows);
                assert!(first == 0 || b.band.first_window_row >= 1);
                assert!(end == window_rows || end - off + banding.window_cells_h <= bg.cells_y());
                next = end;
            }
            assert_eq!(next, window_rows, "scale {}", level.scale);
        }
        assert!(banded_levels >= 2, "{banded_levels} levels banded");
    }

    #[test]
    fn every_fourth_level_is_exact_with_three_approximated_levels() {
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let g = plan(1920, 1080, &hog, &cfg(3));
        let exact: Vec<f32> = g.iter().map(|g| g.exact).collect();
        let all = cfg(3).scales();
        assert_eq!(exact, vec![all[0], all[4], all[8]]);
        assert_eq!(
            g.iter().map(|g| g.approx.len()).sum::<usize>(),
            all.len() - 3
        );
        assert!(plan(1920, 1080, &hog, &cfg(0))
            .iter()
            .all(|g| g.approx.is_empty()));
    }

    #[test]
    fn an_approximated_level_is_close_to_the_exact_one() {
        let img = multiscale(480, 320, 0);
        // The same pattern shifted by a few cells.
        let other = multiscale(480, 320, 13);
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let src = FeaturePyramid::level(&img, &hog, 1.0).unwrap();
        let other_src = FeaturePyramid::level(&other, &hog, 1.0).unwrap();
        for s in [0.84f32, 0.71, 0.59] {
            let exact = FeaturePyramid::level(&img, &hog, s).unwrap();
            let a = approximate_level(&src.grid, 1.0, 1.0, 480, 320, &hog, s);
            assert_eq!((a.width, a.height), (exact.width, exact.height));
            assert_eq!(a.grid.blocks_x(), exact.grid.blocks_x());
            let err = block_error(&exact.grid, &a.grid);
            // The same resampling of a shifted image's grid: what "not
            // close" looks like.
            let b = approximate_level(&other_src.grid, 1.0, 1.0, 480, 320, &hog, s);
            let base = block_error(&exact.grid, &b.grid);
            assert!(err < 0.3 && err < 0.5 * base, "scale {s}: {err} vs {base}");
        }
    }

    #[test]
    fn old_model_files_load_as_exact() {
        let c: PyramidConfig =
            serde_json::from_str(r#"{"min_scale":0.3,"max_scale":1.2,"scales_per_octave":4}"#)
                .unwrap();
        assert_eq!(c.approx_levels, 0);
        assert_eq!(c.union(&cfg(3)).approx_levels, 0);
    }

    #[test]
    fn pyramid_levels_have_matching_sizes() {
        let img = RgbImage::from_fn(200, 100, |x, y| image::Rgb([(x % 256) as u8, y as u8, 7]));
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let cfg = PyramidConfig {
            min_scale: 0.1,
            max_scale: 1.5,
            scales_per_octave: 2,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        let p = FeaturePyramid::build(&img, &hog, &cfg);
        assert_eq!(p.levels[0].width, 300);
        assert_eq!(p.levels[0].grid.cells_x(), 75);
        for l in &p.levels {
            assert_eq!(l.grid.cells_x(), l.width as usize / 4);
            assert!(l.grid.blocks_x() >= 1);
            assert!((l.scale_x - l.scale).abs() < 0.02);
        }
        // 0.1 * 100 = 10 px: still >= one block (8 px); 0.0884 would not be.
        assert!(p.levels.iter().all(|l| l.height >= 8));
    }
}
