//! The result of inspecting one image: what `inspection.json` holds per image.
//!
//! Filled in by the pipeline (in the `railwatch` crate), read by the report
//! crate. Only data lives here, no logic.

use serde::{Deserialize, Serialize};

use crate::geometry::{BBox, Detection, FloorLine, Point, Stage, VanishingPoint};

/// A detection that a later stage dropped, and which stage dropped it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Removed {
    pub detection: Detection,
    pub removed_by: Stage,
}

/// Everything railwatch found in one image.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Inspection {
    /// The image's id in the input COCO file, when it came from one.
    #[serde(default)]
    pub image_id: Option<u64>,
    /// The image's path (or `video.mp4#frame=N` for a video keyframe).
    pub file: String,
    pub width: u32,
    pub height: u32,
    /// Video frame number and time in seconds, for keyframes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// Vanishing points, strongest first.
    #[serde(default)]
    pub vanishing_points: Vec<VanishingPoint>,
    /// Detected floor lines (slab edges), strongest first.
    pub floors: Vec<FloorLine>,
    /// Posts kept by the last stage that ran.
    pub detections: Vec<Detection>,
    /// Posts dropped by the floor or spacing stage.
    #[serde(default)]
    pub removed: Vec<Removed>,
    /// Posts of `detections` that the spacing stage recovered: candidates below
    /// the detector's threshold standing where the post sequence has a gap.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recovered: Vec<BBox>,
    /// Boxes where a post of the regular sequence should stand but none was found.
    pub missing_posts: Vec<BBox>,
    /// Spans of slab edge with open floor behind them and no guardrail.
    pub unprotected_edges: Vec<[Point; 2]>,
}
