//! Drone flight video in and out, through FFmpeg (libavformat/libavcodec via `ffmpeg-next`).
//!
//! - [`VideoWriter`]: RGB frames to an H.264 MP4 (used to render synthetic flights).
//! - [`probe`]: size, rate, length and codec of a video.
//! - [`for_each_keyframe`]: decode a flight and hand every kept frame to a callback
//!   (the paper keeps every 100th frame and skips take-off and landing).
//! - [`write_keyframes`]: the same, saving JPEG frames and a `keyframes.json` index.
//!
//! Nothing here detects anything; it only moves pixels between video files and images.

mod error;
mod ffmpeg_init;
mod writer;

pub use error::VideoError;
pub use writer::{EncoderConfig, VideoWriter};
