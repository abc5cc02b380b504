//! Drone flight video in and out, through FFmpeg (libavformat/libavcodec via `ffmpeg-next`).
//!
//! - [`VideoWriter`]: RGB frames to an H.264 MP4 (used to render synthetic flights).
//! - [`probe`]: size, rate, length and codec of a video.
//! - [`for_each_keyframe`]: decode a flight and hand every kept frame to a callback
//!   (the paper keeps every 100th frame and skips take-off and landing).
//! - [`write_keyframes`]: the same, saving JPEG frames and a `keyframes.json` index.
//!
//! Nothing here detects anything; it only moves pixels between video files and images.
//! FFmpeg's own log output is silenced; problems come back as [`VideoError`] or in
//! [`KeyframeSummary`].

mod error;
mod export;
mod ffmpeg_init;
mod keyframes;
mod select;
mod source;
mod writer;

pub use error::VideoError;
pub use export::{
    keyframe_file_name, write_keyframes, KeyframeEntry, KeyframeIndex, KEYFRAME_INDEX_FILE,
    KEYFRAME_JPEG_QUALITY,
};
pub use keyframes::{
    for_each_keyframe, for_each_keyframe_with_progress, Keyframe, KeyframeSummary,
};
pub use select::KeyframeConfig;
pub use source::{probe, VideoInfo};
pub use writer::{EncoderConfig, VideoWriter};
