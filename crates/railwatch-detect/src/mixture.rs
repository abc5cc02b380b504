//! Mixture components by view: which template of a mixture SVM learns which
//! training post.
//!
//! A post on the facade facing the camera stands between level rails; on a
//! side facade seen at a grazing angle the same post stands between rails
//! that slant steeply towards the vanishing point, and its window looks
//! different (on synthetic 1080p scenes one template found 55 % of the posts
//! whose rails slant less than 10° and none of those above 40°). A mixture
//! gives each view its own template (Felzenszwalb, Girshick, McAllester and
//! Ramanan's root mixtures, 2010).
//!
//! The view is read off the window descriptor itself, so no label beyond the
//! box is needed: [`slant`] is the orientation energy of the window weighted
//! by `sin 2θ`, which is zero for vertical edges (the post) and for level
//! rails and has the sign of the rails' slant (a horizontal mirror flips
//! it). [`assign_by_slant`] splits the positives into `k` groups of equal
//! size by that value, the middle group (level rails) first.
//!
//! This module neither trains nor scores; see [`crate::train`] and
//! [`crate::svm_detector`].

use std::f32::consts::PI;

/// The slant of a window descriptor laid out as blocks of cells of `bins`
/// orientation bins (unsigned over `[0, π)`, signed over `[0, 2π)`): the sum
/// of every value times `sin 2θ` of its bin centre, over the sum of all
/// values. In `[-1, 1]`; 0 for an empty descriptor.
///
/// ```
/// use railwatch_detect::mixture::slant;
/// // Nine unsigned bins, all energy at 50° (bin 2) or at 130° (bin 6).
/// let mut a = vec![0.0; 9];
/// a[2] = 1.0;
/// let mut b = vec![0.0; 9];
/// b[6] = 1.0;
/// assert!(slant(&a, 9, false) > 0.9 && slant(&b, 9, false) < -0.9);
/// ```
pub fn slant(desc: &[f32], bins: usize, signed: bool) -> f32 {
    if bins == 0 {
        return 0.0;
    }
    let range = if signed { 2.0 * PI } else { PI };
    let weight: Vec<f32> = (0..bins)
        .map(|b| (2.0 * (b as f32 + 0.5) * range / bins as f32).sin())
        .collect();
    let (mut num, mut den) = (0f32, 0f32);
    for (i, &v) in desc.iter().enumerate() {
        num += v * weight[i % bins];
        den += v.abs();
    }
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// [`slant`] of a window descriptor of `hog`'s grid: for Felzenszwalb
/// features, of the contrast-sensitive histogram that opens each block (the
/// rest of a block is not laid out by orientation).
pub fn descriptor_slant(desc: &[f32], hog: &crate::hog::HogParams) -> f32 {
    match hog.features {
        crate::hog::HogFeatures::DalalTriggs => slant(desc, hog.bins, hog.signed),
        crate::hog::HogFeatures::Felzenszwalb => {
            let oriented: Vec<f32> = desc
                .chunks_exact(hog.block_len())
                .flat_map(|b| b[..hog.bins].iter().copied())
                .collect();
            slant(&oriented, hog.bins, true)
        }
    }
}

/// Component of every sample: the samples sorted by `slants` are cut into
/// `k` runs of equal length; the middle run (`k / 2`, the least slanted
/// when slants are symmetric) is component 0, the runs below it 1, 2, ...
/// and the runs above it keep their index. `k <= 1` puts everything in 0.
/// Ties keep the samples' order, so the result is deterministic.
///
/// ```
/// use railwatch_detect::mixture::assign_by_slant;
/// let c = assign_by_slant(&[-0.5, 0.0, 0.4, 0.01, -0.3, 0.6], 3);
/// assert_eq!(c, vec![1, 0, 2, 0, 1, 2]);
/// ```
pub fn assign_by_slant(slants: &[f32], k: usize) -> Vec<usize> {
    let n = slants.len();
    if k <= 1 || n == 0 {
        return vec![0; n];
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| slants[a].total_cmp(&slants[b]));
    let mid = k / 2;
    let mut out = vec![0; n];
    for (rank, &i) in order.iter().enumerate() {
        let run = (rank * k / n).min(k - 1);
        out[i] = match run.cmp(&mid) {
            std::cmp::Ordering::Equal => 0,
            std::cmp::Ordering::Less => run + 1,
            std::cmp::Ordering::Greater => run,
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hog::{HogGrid, HogParams};
    use crate::window::WindowShape;
    use image::{Rgb, RgbImage};

    /// A vertical bar between two rails of slope `dy_per_dx`.
    fn post_between_rails(dy_per_dx: f32, mirror: bool) -> RgbImage {
        let (w, h) = (32u32, 64u32);
        let mut img = RgbImage::from_pixel(w, h, Rgb([90, 90, 90]));
        for y in 0..h {
            for x in 0..w {
                let xm = if mirror { w - 1 - x } else { x } as f32;
                let on_post = (14..18).contains(&x) && (12..52).contains(&y);
                let rail = |y0: f32| ((y as f32) - (y0 + dy_per_dx * (xm - 16.0))).abs() < 1.5;
                if on_post || rail(14.0) || rail(30.0) {
                    img.put_pixel(x, y, Rgb([200, 200, 190]));
                }
            }
        }
        img
    }

    fn window_slant(img: &RgbImage) -> f32 {
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let g = HogGrid::compute(img, &hog);
        let w = WindowShape {
            cells_w: 6,
            cells_h: 14,
            ..WindowShape::default()
        };
        slant(&w.descriptor(&g, 1, 1), hog.bins, hog.signed)
    }

    #[test]
    fn level_rails_have_no_slant_and_slanted_ones_a_sign_that_mirrors_flip() {
        let flat = window_slant(&post_between_rails(0.0, false));
        let up = window_slant(&post_between_rails(0.8, false));
        let up_mirrored = window_slant(&post_between_rails(0.8, true));
        assert!(flat.abs() < 0.05, "flat {flat}");
        assert!(up.abs() > 0.15, "slanted {up}");
        assert!(
            (up + up_mirrored).abs() < 0.02,
            "{up} vs mirror {up_mirrored}"
        );
    }

    #[test]
    fn assignment_splits_into_equal_runs_with_the_middle_first() {
        let s: Vec<f32> = (0..90).map(|i| (i as f32 - 45.0) / 45.0).collect();
        let c = assign_by_slant(&s, 3);
        for k in 0..3 {
            assert_eq!(c.iter().filter(|&&x| x == k).count(), 30);
        }
        assert_eq!(c[45], 0);
        assert_eq!(c[0], 1);
        assert_eq!(c[89], 2);
        assert!(assign_by_slant(&s, 1).iter().all(|&x| x == 0));
        assert!(assign_by_slant(&[], 3).is_empty());
    }
}
