//! Saving keyframes as JPEG files plus a `keyframes.json` index (`railwatch keyframes`).
//!
//! File names carry the frame number and time (`frame_000100_t004.17s.jpg`) so a
//! frame can be found in the video by eye. Every file is written atomically.

use std::path::{Path, PathBuf};

use image::codecs::jpeg::JpegEncoder;
use railwatch_core::fsutil::{write_atomic, write_json_atomic};
use railwatch_core::Progress;
use serde::{Deserialize, Serialize};

use crate::{for_each_keyframe_with_progress, KeyframeConfig, KeyframeSummary, VideoError};

/// JPEG quality of saved keyframes (high: they are detector input).
pub const KEYFRAME_JPEG_QUALITY: u8 = 92;
/// Name of the index file written next to the frames.
pub const KEYFRAME_INDEX_FILE: &str = "keyframes.json";

/// One saved keyframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyframeEntry {
    /// Frame number from 0, in presentation order.
    pub frame: u64,
    pub time_s: f64,
    /// File name relative to the index's folder.
    pub file: String,
}

/// Contents of `keyframes.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyframeIndex {
    /// The video as given.
    pub video: String,
    pub fps: f64,
    pub width: u32,
    pub height: u32,
    pub config: KeyframeConfig,
    pub frames: Vec<KeyframeEntry>,
    /// Frames decoded, stop reason and warnings of the run.
    pub summary: KeyframeSummary,
}

/// `frame_000100_t004.17s.jpg`.
pub fn keyframe_file_name(frame: u64, time_s: f64) -> String {
    format!("frame_{frame:06}_t{time_s:06.2}s.jpg")
}

/// Decodes `video`, saves the frames `cfg` keeps as JPEG files in `out_dir` and writes
/// `out_dir/keyframes.json`. Returns the index that was written.
///
/// # Errors
/// As [`crate::for_each_keyframe`], plus [`VideoError::Write`] / [`VideoError::Image`] when a
/// file cannot be written. A truncated video is not an error; see `summary.stopped_early`.
pub fn write_keyframes(
    video: &Path,
    out_dir: &Path,
    cfg: &KeyframeConfig,
    progress: &dyn Progress,
) -> Result<KeyframeIndex, VideoError> {
    let mut frames = Vec::new();
    let summary = for_each_keyframe_with_progress(video, cfg, progress, |kf| {
        let name = keyframe_file_name(kf.index, kf.time_s);
        let path = out_dir.join(&name);
        save_jpeg(&path, &kf.image)?;
        frames.push(KeyframeEntry {
            frame: kf.index,
            time_s: kf.time_s,
            file: name,
        });
        Ok::<(), VideoError>(())
    })?;
    let index = KeyframeIndex {
        video: video.display().to_string(),
        fps: summary.video.fps,
        width: summary.video.width,
        height: summary.video.height,
        config: cfg.clone(),
        frames,
        summary,
    };
    write_json_atomic(&out_dir.join(KEYFRAME_INDEX_FILE), &index)?;
    Ok(index)
}

fn save_jpeg(path: &Path, img: &image::RgbImage) -> Result<(), VideoError> {
    let mut bytes = Vec::new();
    JpegEncoder::new_with_quality(&mut bytes, KEYFRAME_JPEG_QUALITY)
        .encode_image(img)
        .map_err(|source| VideoError::Image {
            path: PathBuf::from(path),
            source,
        })?;
    write_atomic(path, &bytes)?;
    Ok(())
}
