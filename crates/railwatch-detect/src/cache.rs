//! The training images' pyramids, kept between the passes training makes
//! over the same images.
//!
//! Training the SVM looks at every training image several times with the
//! same pyramid: random negatives, each hard-negative mining round,
//! cross-validation and the second stage's candidates. Resizing the image
//! and computing its HOG histograms is most of each pass. A [`PyramidCache`]
//! keeps each image's [`CellPyramid`] (the unnormalised cell histograms,
//! a fifth of the pyramid's memory) up to a byte budget, and gives later
//! passes the pyramid normalised again from them. The pyramid it gives is
//! the one [`FeaturePyramid::build`] makes, value for value, cached or not:
//! the budget changes only the time training takes, never what it learns.
//!
//! This module does not decide what a pass does with the pyramid.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use image::RgbImage;

use crate::hog::HogParams;
use crate::pyramid::{CellPyramid, FeaturePyramid, PyramidConfig};

/// Cell pyramids of a set of images, indexed like the images, up to a budget.
#[derive(Debug)]
pub struct PyramidCache {
    hog: HogParams,
    config: PyramidConfig,
    budget: usize,
    used: AtomicUsize,
    slots: Vec<OnceLock<CellPyramid>>,
}

impl PyramidCache {
    /// An empty cache for `n_images` images whose pyramids are built with
    /// `hog` and `config`, holding at most `budget_bytes` of histograms.
    pub fn new(
        n_images: usize,
        hog: HogParams,
        config: PyramidConfig,
        budget_bytes: usize,
    ) -> Self {
        Self {
            hog,
            config,
            budget: budget_bytes,
            used: AtomicUsize::new(0),
            slots: (0..n_images).map(|_| OnceLock::new()).collect(),
        }
    }

    /// The HOG parameters of every pyramid.
    pub fn hog(&self) -> &HogParams {
        &self.hog
    }

    /// The scales of every pyramid.
    pub fn config(&self) -> &PyramidConfig {
        &self.config
    }

    /// The pyramid of image `index`, whose pixels are `img`: normalised from
    /// the cached histograms when they are there, built (and cached, if the
    /// budget allows) otherwise. An index outside the cache is built and not
    /// cached. Safe to call from several threads, also for the same image.
    pub fn pyramid(&self, index: usize, img: &RgbImage) -> FeaturePyramid {
        let Some(slot) = self.slots.get(index) else {
            return FeaturePyramid::build(img, &self.hog, &self.config);
        };
        if let Some(cells) = slot.get() {
            return cells.to_pyramid();
        }
        let pyr = FeaturePyramid::build(img, &self.hog, &self.config);
        let cells = CellPyramid::of(&pyr);
        let bytes = cells.bytes();
        let reserved = self.used.fetch_add(bytes, Ordering::Relaxed) + bytes;
        if reserved > self.budget || slot.set(cells).is_err() {
            // Over budget, or another thread cached the same image first.
            self.used.fetch_sub(bytes, Ordering::Relaxed);
        }
        pyr
    }

    /// Images whose histograms are cached.
    pub fn cached(&self) -> usize {
        self.slots.iter().filter(|s| s.get().is_some()).count()
    }

    /// Bytes of histograms held.
    pub fn bytes(&self) -> usize {
        self.used.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(w: u32, h: u32, seed: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let v = (x.wrapping_mul(2654435761) ^ y.wrapping_mul(40503) ^ seed) >> 7;
            let bar = if (x / 5) % 4 == 0 { 200 } else { 30 };
            image::Rgb([(v % 97) as u8 + bar / 2, bar, ((x + y) % 251) as u8])
        })
    }

    fn config() -> PyramidConfig {
        PyramidConfig {
            min_scale: 0.5,
            max_scale: 1.3,
            scales_per_octave: 3,
            approx_levels: 0,
            frame_min_scale_px: None,
        }
    }

    fn same(a: &FeaturePyramid, b: &FeaturePyramid) {
        assert_eq!(a.levels.len(), b.levels.len());
        for (x, y) in a.levels.iter().zip(&b.levels) {
            assert_eq!((x.width, x.height, x.scale), (y.width, y.height, y.scale));
            assert_eq!(x.grid, y.grid);
        }
    }

    #[test]
    fn a_cached_pyramid_is_the_built_one() {
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let imgs = [textured(160, 96, 1), textured(128, 128, 2)];
        let cache = PyramidCache::new(imgs.len(), hog, config(), usize::MAX);
        for (i, img) in imgs.iter().enumerate() {
            let built = FeaturePyramid::build(img, &hog, &config());
            same(&cache.pyramid(i, img), &built);
            assert_eq!(cache.cached(), i + 1);
            // The second time it comes from the histograms.
            same(&cache.pyramid(i, img), &built);
            // Moved instead of copied: the same again, and back.
            let moved = CellPyramid::of(&built).into_pyramid();
            same(&moved, &built);
            let back = CellPyramid::from_pyramid(moved);
            assert_eq!(back.bytes(), CellPyramid::of(&built).bytes());
            same(&back.to_pyramid(), &built);
        }
        assert!(cache.bytes() > 0);
    }

    #[test]
    fn over_budget_images_are_built_every_time() {
        let hog = HogParams::default();
        let img = textured(160, 96, 3);
        let one = CellPyramid::of(&FeaturePyramid::build(&img, &hog, &config())).bytes();
        let cache = PyramidCache::new(3, hog, config(), one + one / 2);
        for i in 0..3 {
            cache.pyramid(i, &img);
        }
        assert_eq!(cache.cached(), 1);
        assert_eq!(cache.bytes(), one);
        // Out of range: built, not cached.
        same(
            &cache.pyramid(7, &img),
            &FeaturePyramid::build(&img, &hog, &config()),
        );
        assert_eq!(cache.cached(), 1);
    }

    #[test]
    fn a_window_grid_reads_the_level_s_blocks() {
        use crate::window::WindowShape;
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let img = textured(160, 96, 4);
        let pyr = FeaturePyramid::build(&img, &hog, &config());
        let cells = CellPyramid::of(&pyr);
        let w = WindowShape {
            cells_w: 4,
            cells_h: 12,
            context: 1.0,
            aspect: 0.15,
        };
        for (lev, l) in pyr.levels.iter().enumerate() {
            let (nx, ny) = w.positions(&l.grid);
            for (cx, cy) in [(0, 0), (nx / 2, ny / 3), (nx.max(1) - 1, ny.max(1) - 1)] {
                if nx == 0 || ny == 0 {
                    continue;
                }
                let g = cells
                    .window_grid(lev, cx, cy, w.cells_w, w.cells_h)
                    .unwrap();
                assert_eq!(w.positions(&g), (1, 1));
                assert_eq!(w.descriptor(&g, 0, 0), w.descriptor(&l.grid, cx, cy));
            }
            let g = &l.grid;
            assert!(cells
                .window_grid(lev, g.cells_x() - 1, 0, w.cells_w, w.cells_h)
                .is_none());
        }
    }
}
