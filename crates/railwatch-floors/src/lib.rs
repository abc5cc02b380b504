//! railwatch-floors: step 2 of the method (Li et al.) — find the floors (slab edges)
//! and drop detections that do not stand on one.
//!
//! Pipeline of [`analyze`]:
//! 1. [`segments`]: LSD line segments on a grey copy, downscaled to
//!    [`SegmentParams::max_side`] for big frames, mapped back to full resolution.
//! 2. [`vp`]: a Manhattan triplet of vanishing points (Lu et al.'s 2-line search on a
//!    polar grid, refined by re-weighted least squares on the Gaussian sphere),
//!    strongest first, each marked vertical or horizontal.
//! 3. [`floors`]: segments of the dominant horizontal VP merged by their line
//!    through the VP (optionally with lines of the same pencils found by
//!    sweeping them over the full-resolution image, `sweep`: faint edges LSD
//!    does not segment; off by default, see `FloorLineParams::sweep_min_step`),
//!    ranked by x-coverage; the top ones are the floors, each
//!    re-fitted on the full-resolution image by [`refine`] (and the upper edge of
//!    a slab-face band, or the lower edge of a thin band such as a toe board,
//!    added as a floor of its own).
//!
//! Then [`floor_filter`] drops detections whose box bottom is farther than
//! [`FloorTolerance`] from the nearest floor; [`fit_tolerance`] fits it on labelled
//! posts, and [`nearest_floor`] groups posts by floor for the spacing stage.
//!
//! ```
//! use railwatch_floors::{analyze, FloorParams};
//! let mut img = image::RgbImage::from_pixel(320, 240, image::Rgb([200, 200, 200]));
//! for y in 120..124 { for x in 20..300 { img.put_pixel(x, y, image::Rgb([30, 30, 30])); } }
//! let a = analyze(&img, &FloorParams::default(), None).unwrap();
//! assert!(!a.segments.is_empty());
//! ```

pub mod filter;
pub mod floors;
mod lsd;
pub mod refine;
pub mod segments;
mod sweep;
pub mod vp;
pub mod yud;

use image::RgbImage;
use serde::{Deserialize, Serialize};

pub use filter::{
    fit_tolerance, fit_tolerance_asymmetric, fit_tolerance_with, floor_filter, nearest_floor,
    FloorTolerance,
};
pub use floors::{find_floors, find_floors_in_image, FloorLineParams};
pub use railwatch_core::{FloorLine, VanishingPoint};
pub use refine::{refine_line, RefineParams, Refined};
pub use segments::{detect_segments, Segment, SegmentParams};
pub use vp::{estimate_vps, Camera, VpEstimate, VpKind, VpParams};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum FloorError {
    /// The image could not be resized to the working resolution.
    #[error("cannot downscale the image for line detection: {0}")]
    Resize(String),
    /// The line segment detector rejected its input (no longer produced: the
    /// crate's own detector takes any well-formed image; kept for the
    /// callers that match on it).
    #[error("line segment detector failed: {0}")]
    Lsd(String),
    /// A data file (e.g. the York Urban ground truth) could not be read.
    #[error("data: {0}")]
    Data(String),
}

/// All parameters of the floor stage (stored in the model file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct FloorParams {
    pub segments: SegmentParams,
    pub vp: VpParams,
    pub floors: FloorLineParams,
    /// The floor filter's tolerance (fit with [`fit_tolerance`]).
    pub tolerance: FloorTolerance,
}

/// What [`analyze`] found in one image (the default: nothing).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FloorAnalysis {
    /// All segments (full-resolution pixels), with their VP group.
    pub segments: Vec<Segment>,
    /// Vanishing points, strongest first.
    pub vanishing_points: Vec<VpEstimate>,
    /// Floor lines, widest coverage first.
    pub floors: Vec<FloorLine>,
}

/// Segments, vanishing points and floors of one image.
///
/// `focal_px`: the focal length in pixels of this image, if known; otherwise a
/// typical drone camera is assumed (see [`Camera::for_image`]). The principal point
/// is the image centre.
///
/// # Errors
/// [`FloorError`] if the working copy cannot be made (not for well-formed images).
pub fn analyze(
    img: &RgbImage,
    params: &FloorParams,
    focal_px: Option<f32>,
) -> Result<FloorAnalysis, FloorError> {
    let cam = Camera::for_image(img.width(), img.height(), focal_px);
    analyze_with_camera(img, params, &cam)
}

/// [`analyze`] with an explicit camera (focal length and principal point).
///
/// # Errors
/// As [`analyze`].
pub fn analyze_with_camera(
    img: &RgbImage,
    params: &FloorParams,
    cam: &Camera,
) -> Result<FloorAnalysis, FloorError> {
    let mut segments = detect_segments(img, &params.segments)?;
    let vanishing_points = estimate_vps(&mut segments, cam, &params.vp);
    let pts: Vec<(VanishingPoint, bool)> = vanishing_points
        .iter()
        .map(|v| (v.vp, v.kind == VpKind::Horizontal))
        .collect();
    let floors = find_floors_in_image(&segments, &pts, img, &params.floors);
    Ok(FloorAnalysis {
        segments,
        vanishing_points,
        floors,
    })
}
