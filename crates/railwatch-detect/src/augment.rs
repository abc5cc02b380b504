//! Photometric augmentation of positive training crops: Gaussian (lens)
//! blur, haze and sensor noise.
//!
//! A detector trained on a few dozen scenes learns the sharpness and contrast
//! of those scenes' posts. Drone footage varies more: a post 25 px tall seen
//! through haze, a compressed video frame, a slightly defocused lens. HOG's
//! block normalisation undoes a global change of contrast but not these: blur
//! spreads a thin post's edges over more orientations and cells, haze lowers
//! the post's contrast against the sensor noise, noise adds gradients of its
//! own. [`Photometric::apply`] draws one random combination per copy and
//! applies it to the crop a positive's descriptor is computed from (after the
//! crop is resized to window resolution, so a blur's sigma is in window
//! pixels, the scale the features see).
//!
//! This module does not cut crops or compute features (see
//! [`crate::mining`]); negatives are never augmented.

use image::RgbImage;
use serde::{Deserialize, Serialize};

use crate::rng::SplitMix64;

/// How positives are degraded. Stored with trained models (inside
/// [`crate::mining::SampleConfig`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Photometric {
    /// Degraded copies per positive, each with its own random draw (0: none).
    pub copies: usize,
    /// Largest Gaussian blur sigma, in window pixels (drawn uniformly from 0).
    pub max_blur: f32,
    /// Largest haze: the crop is blended this far towards a light grey veil.
    pub max_haze: f32,
    /// Largest standard deviation of added Gaussian noise, in 8-bit levels.
    pub max_noise: f32,
}

impl Default for Photometric {
    fn default() -> Self {
        Self {
            copies: 0,
            max_blur: 1.0,
            max_haze: 0.5,
            max_noise: 6.0,
        }
    }
}

impl Photometric {
    /// Degrades `crop` in place with one random draw of blur, haze and noise.
    /// Deterministic for the state of `rng`.
    ///
    /// ```
    /// use image::{Rgb, RgbImage};
    /// use railwatch_detect::augment::Photometric;
    /// use railwatch_detect::rng::SplitMix64;
    ///
    /// let mut crop = RgbImage::from_fn(16, 16, |x, _| if x < 8 { Rgb([0; 3]) } else { Rgb([255; 3]) });
    /// let p = Photometric { copies: 1, max_blur: 1.0, max_haze: 0.5, max_noise: 0.0 };
    /// p.apply(&mut crop, &mut SplitMix64::new(3));
    /// // Haze and blur can only pull the edge's two sides towards each other.
    /// assert!(crop.get_pixel(0, 8)[0] <= crop.get_pixel(15, 8)[0]);
    /// ```
    pub fn apply(&self, crop: &mut RgbImage, rng: &mut SplitMix64) {
        let sigma = self.max_blur * rng.next_f32();
        let haze = self.max_haze * rng.next_f32();
        let veil = 170.0 + 60.0 * rng.next_f32();
        let noise = self.max_noise * rng.next_f32();
        if sigma > 0.2 {
            blur(crop, sigma);
        }
        if haze > 0.0 || noise > 0.0 {
            for p in crop.pixels_mut() {
                for c in p.0.iter_mut() {
                    let v = (1.0 - haze) * *c as f32 + haze * veil + noise * gaussian(rng);
                    *c = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

/// A standard normal draw (Box-Muller).
fn gaussian(rng: &mut SplitMix64) -> f32 {
    let u = rng.next_f32().max(1e-7);
    let v = rng.next_f32();
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

/// Separable Gaussian blur with clamped borders.
fn blur(img: &mut RgbImage, sigma: f32) {
    let r = (2.5 * sigma).ceil().max(1.0) as i64;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let (w, h) = (img.width() as i64, img.height() as i64);
    let src: Vec<f32> = img.as_raw().iter().map(|&v| v as f32).collect();
    let mut tmp = vec![0f32; src.len()];
    let at = |x: i64, y: i64| ((y * w + x) * 3) as usize;
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                tmp[at(x, y) + c] = (-r..=r)
                    .map(|i| k[(i + r) as usize] * src[at((x + i).clamp(0, w - 1), y) + c])
                    .sum();
            }
        }
    }
    let out = img.as_mut();
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let v: f32 = (-r..=r)
                    .map(|i| k[(i + r) as usize] * tmp[at(x, (y + i).clamp(0, h - 1)) + c])
                    .sum();
                out[at(x, y) + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn edge() -> RgbImage {
        RgbImage::from_fn(20, 10, |x, _| {
            if x < 10 {
                Rgb([20, 40, 60])
            } else {
                Rgb([220, 200, 180])
            }
        })
    }

    #[test]
    fn blur_keeps_flat_regions_and_softens_edges() {
        let mut img = edge();
        blur(&mut img, 1.0);
        assert_eq!(img.get_pixel(0, 5), &Rgb([20, 40, 60]));
        assert_eq!(img.get_pixel(19, 5), &Rgb([220, 200, 180]));
        let (a, b) = (img.get_pixel(9, 5)[0], img.get_pixel(10, 5)[0]);
        assert!(a > 20 && b < 220 && a < b, "{a} {b}");
    }

    #[test]
    fn haze_lowers_contrast_towards_a_grey_veil() {
        let mut img = edge();
        let p = Photometric {
            copies: 1,
            max_blur: 0.0,
            max_haze: 1.0,
            max_noise: 0.0,
        };
        p.apply(&mut img, &mut SplitMix64::new(1));
        let d0 = 220 - 20;
        let d = img.get_pixel(19, 5)[0] as i32 - img.get_pixel(0, 5)[0] as i32;
        assert!(d >= 0 && d < d0, "{d}");
    }

    #[test]
    fn zero_strengths_leave_the_crop_unchanged() {
        let mut img = edge();
        let p = Photometric {
            copies: 1,
            max_blur: 0.0,
            max_haze: 0.0,
            max_noise: 0.0,
        };
        p.apply(&mut img, &mut SplitMix64::new(9));
        assert_eq!(img, edge());
    }

    #[test]
    fn the_same_seed_gives_the_same_crop() {
        let p = Photometric {
            copies: 1,
            ..Photometric::default()
        };
        let (mut a, mut b) = (edge(), edge());
        p.apply(&mut a, &mut SplitMix64::new(5));
        p.apply(&mut b, &mut SplitMix64::new(5));
        assert_eq!(a, b);
    }
}
