//! A feature pyramid: HOG grids of one image at a geometric series of scales.
//!
//! Level `k` holds the image resized by `scale_k = max_scale * 2^(-k / scales_per_octave)`
//! (down to `min_scale`), resized with `fast_image_resize` (bilinear
//! convolution, which low-passes when shrinking) and its [`HogGrid`]. Scales
//! above 1 upsample, so that posts smaller than the detection window can be
//! found. Levels too small to hold one HOG block are left out.
//!
//! This module knows nothing of windows or classifiers; it only says where
//! each level is in image coordinates.

use fast_image_resize::images::{TypedImage, TypedImageRef};
use fast_image_resize::pixels::U8x3;
use fast_image_resize::{FilterType, ResizeAlg, ResizeOptions, Resizer};
use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::hog::{HogGrid, HogParams};

/// Which scales a pyramid holds. Stored in model files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PyramidConfig {
    /// Smallest level scale (level size / image size).
    pub min_scale: f32,
    /// Largest level scale; above 1 upsamples.
    pub max_scale: f32,
    /// Levels per factor of two in scale.
    pub scales_per_octave: usize,
}

impl Default for PyramidConfig {
    fn default() -> Self {
        Self {
            min_scale: 0.25,
            max_scale: 1.0,
            scales_per_octave: 4,
        }
    }
}

impl PyramidConfig {
    /// Relative slack added on both ends by [`PyramidConfig::for_object_heights`].
    pub const HEIGHT_SLACK: f32 = 0.1;

    /// The scales of the levels, largest first. Empty for an invalid config.
    ///
    /// ```
    /// use railwatch_detect::PyramidConfig;
    /// let c = PyramidConfig { min_scale: 0.25, max_scale: 1.0, scales_per_octave: 2 };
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

    /// True when `0 < min_scale <= max_scale` and `scales_per_octave >= 1`.
    pub fn is_valid(&self) -> bool {
        self.min_scale.is_finite()
            && self.max_scale.is_finite()
            && self.min_scale > 0.0
            && self.min_scale <= self.max_scale
            && self.scales_per_octave >= 1
    }

    /// Scales that map objects of image height `min_h..=max_h` to `target_h`
    /// level pixels, widened by [`Self::HEIGHT_SLACK`] on both ends.
    pub fn for_object_heights(
        target_h: f32,
        min_h: f32,
        max_h: f32,
        scales_per_octave: usize,
    ) -> Self {
        let lo = target_h / (max_h.max(1.0) * (1.0 + Self::HEIGHT_SLACK));
        let hi = target_h / (min_h.max(1.0) * (1.0 - Self::HEIGHT_SLACK));
        Self {
            min_scale: lo.min(hi),
            max_scale: hi.max(lo),
            scales_per_octave: scales_per_octave.max(1),
        }
    }

    /// The smallest config covering both `self` and `other` at the finer scale step.
    pub fn union(&self, other: &PyramidConfig) -> PyramidConfig {
        PyramidConfig {
            min_scale: self.min_scale.min(other.min_scale),
            max_scale: self.max_scale.max(other.max_scale),
            scales_per_octave: self.scales_per_octave.max(other.scales_per_octave),
        }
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
    /// HOG grid of the resized image.
    pub grid: HogGrid,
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
        let levels: Vec<PyramidLevel> = Self::scales_for(w, h, hog, cfg)
            .par_iter()
            .filter_map(|&s| Self::level(img, hog, s))
            .collect();
        FeaturePyramid {
            image_width: w,
            image_height: h,
            hog: *hog,
            levels,
        }
    }

    /// The scales of `cfg` whose level of a `w x h` image holds at least one
    /// HOG block, largest first: the levels [`Self::build`] makes.
    pub fn scales_for(w: u32, h: u32, hog: &HogParams, cfg: &PyramidConfig) -> Vec<f32> {
        let min_side = (hog.cell * hog.block.max(1)) as f32;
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
        let (w, h) = img.dimensions();
        let lw = ((w as f32 * scale).round() as u32).max(1);
        let lh = ((h as f32 * scale).round() as u32).max(1);
        let grid = if (lw, lh) == (w, h) {
            HogGrid::compute(img, hog)
        } else {
            match resize_rgb(img, lw, lh) {
                Ok(r) => HogGrid::compute(&r, hog),
                Err(e) => {
                    tracing::warn!("pyramid level {scale} skipped: {e}");
                    return None;
                }
            }
        };
        Some(PyramidLevel {
            scale,
            scale_x: lw as f32 / w as f32,
            scale_y: lh as f32 / h as f32,
            width: lw,
            height: lh,
            grid,
        })
    }
}

/// The resampling filter of pyramid levels and training crops (they must match).
pub(crate) const RESIZE_FILTER: FilterType = FilterType::Bilinear;

/// Resizes `img` to `w x h` with [`RESIZE_FILTER`].
pub fn resize_rgb(img: &RgbImage, w: u32, h: u32) -> Result<RgbImage, String> {
    resize_crop_rgb(img, None, w, h)
}

/// Resizes the sub-pixel region `crop = (left, top, width, height)` of `img`
/// (the whole image for `None`) to `w x h` with [`RESIZE_FILTER`].
pub fn resize_crop_rgb(
    img: &RgbImage,
    crop: Option<(f64, f64, f64, f64)>,
    w: u32,
    h: u32,
) -> Result<RgbImage, String> {
    let src = TypedImageRef::<U8x3>::from_buffer(img.width(), img.height(), img.as_raw())
        .map_err(|e| e.to_string())?;
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    {
        let mut dst = TypedImage::<U8x3>::from_buffer(w, h, &mut buf).map_err(|e| e.to_string())?;
        let mut opts = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(RESIZE_FILTER));
        if let Some((l, t, cw, ch)) = crop {
            opts = opts.crop(l, t, cw, ch);
        }
        Resizer::new()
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
        };
        assert!(bad.scales().is_empty());
    }

    #[test]
    fn object_height_config_maps_heights_to_target() {
        let c = PyramidConfig::for_object_heights(16.0, 15.0, 80.0, 4);
        assert!(c.max_scale > 16.0 / 15.0 && c.min_scale < 16.0 / 80.0);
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
