//! The York Urban DB ground truth (`ground_truth.json`, converted from the original
//! MATLAB files) and the vanishing-point scoring of `/work/shared/data/README.md`.
//!
//! Used by the `yud_eval` example, the YUD test and the LSD evaluation; it reads
//! the data, it does not ship any.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::FloorError;

/// Camera of the York Urban DB.
#[derive(Debug, Clone, Deserialize)]
pub struct YudCamera {
    /// Focal length in pixels.
    pub focal_px: f64,
    /// Principal point `[x, y]` in pixels.
    pub principal_point: [f64; 2],
}

/// One labelled segment.
#[derive(Debug, Clone, Deserialize)]
pub struct YudSegment {
    pub p: [f64; 2],
    pub q: [f64; 2],
    /// Index into the image's vanishing points.
    pub vp: usize,
}

/// One image and its ground truth.
#[derive(Debug, Clone, Deserialize)]
pub struct YudImage {
    pub file: String,
    /// `train` or `test`.
    pub split: String,
    pub width: u32,
    pub height: u32,
    /// The three orthogonal VP directions, unit vectors in the camera frame.
    /// (In a y-*up* camera frame: see [`YudImage::direction`].)
    pub vp_directions_camera: Vec<[f64; 3]>,
    /// The VPs in homogeneous pixels (y down), consistent with the image.
    pub vp_homogeneous_pixels: Vec<[f64; 3]>,
    pub segments: Vec<YudSegment>,
}

impl YudImage {
    /// Ground-truth direction `k` in the y-*down* camera frame of the pixels,
    /// `normalize(K^-1 h_k)` from `vp_homogeneous_pixels`.
    ///
    /// `vp_directions_camera` is expressed with y pointing up (its `y` has the
    /// opposite sign): scoring pixel VPs against it with the standard `K^-1`, as
    /// the data README writes the formula, mirrors every VP about the principal
    /// row. The GT segments agree with `vp_homogeneous_pixels` (median residual
    /// < 0.5 deg) and not with the unflipped directions (5 to 60 deg).
    pub fn direction(&self, k: usize, cam: &YudCamera) -> Option<[f64; 3]> {
        let h = self.vp_homogeneous_pixels.get(k)?;
        let f = cam.focal_px;
        let [cx, cy] = cam.principal_point;
        let r = [(h[0] - cx * h[2]) / f, (h[1] - cy * h[2]) / f, h[2]];
        let n = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        (n > 0.0).then(|| [r[0] / n, r[1] / n, r[2] / n])
    }
}

/// The whole ground-truth file.
#[derive(Debug, Clone, Deserialize)]
pub struct YudGroundTruth {
    pub camera: YudCamera,
    pub images: Vec<YudImage>,
}

impl YudGroundTruth {
    /// Reads `dir/ground_truth.json`.
    ///
    /// # Errors
    /// [`FloorError::Data`] naming the file when it cannot be read or parsed.
    pub fn load(dir: &Path) -> Result<Self, FloorError> {
        let path = dir.join("ground_truth.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| FloorError::Data(format!("{}: {e}", path.display())))?;
        serde_json::from_str(&text)
            .map_err(|e| FloorError::Data(format!("{}: {e}", path.display())))
    }

    /// Index of the ground-truth vertical direction of an image (largest `|y|`).
    pub fn vertical_index(img: &YudImage) -> Option<usize> {
        (0..img.vp_directions_camera.len()).max_by(|&a, &b| {
            img.vp_directions_camera[a][1]
                .abs()
                .total_cmp(&img.vp_directions_camera[b][1].abs())
        })
    }
}

/// Angular error (degrees) of a homogeneous pixel vanishing point `v` against the
/// unit camera-frame direction `d`: `acos(|normalize(K^-1 v) . d|)`.
///
/// Points at infinity (`v[2] = 0`) are handled: `K^-1 v` is then the direction
/// `((vx)/f, (vy)/f, 0)`.
pub fn angular_error_deg(v: [f64; 3], d: [f64; 3], cam: &YudCamera) -> f64 {
    let f = cam.focal_px;
    let [cx, cy] = cam.principal_point;
    let r = [(v[0] - cx * v[2]) / f, (v[1] - cy * v[2]) / f, v[2]];
    let n = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if n == 0.0 {
        return 90.0;
    }
    let c = ((r[0] * d[0] + r[1] * d[1] + r[2] * d[2]) / n)
        .abs()
        .min(1.0);
    c.acos().to_degrees()
}

/// Finds the shared data folder: `$RAILWATCH_DATA` if set, else the first
/// `shared/data` folder found walking up from `start`.
pub fn locate_shared_data(start: &Path) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("RAILWATCH_DATA") {
        let p = PathBuf::from(p);
        return p.is_dir().then_some(p);
    }
    start
        .ancestors()
        .map(|a| a.join("shared").join("data"))
        .find(|p| p.is_dir())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_of_the_exact_point_is_zero_and_of_a_rotated_one_is_its_angle() {
        let cam = YudCamera {
            focal_px: 500.0,
            principal_point: [320.0, 240.0],
        };
        let d = [0.6f64, 0.0, 0.8];
        let v = [320.0 + 500.0 * 0.6 / 0.8, 240.0, 1.0];
        assert!(angular_error_deg(v, d, &cam) < 1e-9);
        // At infinity along x: 90 deg from the optical axis, acos(0.6) from d.
        let e = angular_error_deg([1.0, 0.0, 0.0], d, &cam);
        assert!((e - 0.6f64.acos().to_degrees()).abs() < 1e-9);
    }
}
