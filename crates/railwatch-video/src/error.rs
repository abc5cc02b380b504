//! The one error type of this crate: every variant names the file it is about.

use std::path::PathBuf;

/// Why a video could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// FFmpeg could not open or recognise the file (missing, unreadable, not a media file,
    /// or a truncated MP4 whose index (`moov` box) was never written).
    #[error("{path}: cannot open as a video: {source}")]
    Open {
        path: PathBuf,
        #[source]
        source: ffmpeg_next::Error,
    },
    /// FFmpeg opens the file, but only as something that is not camera video
    /// (plain text read as ANSI art, a still image, ...).
    #[error("{path}: not a video file: {reason}")]
    NotAVideo { path: PathBuf, reason: String },
    /// The file is a media file but holds no video stream (e.g. audio only).
    #[error("{path}: no video stream (the file holds {streams})")]
    NoVideoStream { path: PathBuf, streams: String },
    /// The video stream's codec has no decoder (or encoder) in this FFmpeg build.
    #[error("{path}: video codec `{codec}` is not supported by this FFmpeg build: {reason}")]
    UnsupportedCodec {
        path: PathBuf,
        codec: String,
        reason: String,
    },
    /// Something failed inside FFmpeg while decoding or encoding.
    #[error("{path}: {what}: {source}")]
    Ffmpeg {
        path: PathBuf,
        what: String,
        #[source]
        source: ffmpeg_next::Error,
    },
    /// A parameter given by the caller cannot work (odd frame size, fps <= 0, ...).
    #[error("{path}: {message}")]
    InvalidInput { path: PathBuf, message: String },
    /// Reading, writing or renaming a file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Writing an output file atomically failed.
    #[error(transparent)]
    Write(#[from] railwatch_core::fsutil::WriteError),
    /// A keyframe could not be encoded as JPEG.
    #[error("{path}: cannot encode keyframe: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// The caller's keyframe callback returned an error; decoding stopped there.
    #[error("{path}: frame {frame}: {source}")]
    Callback {
        path: PathBuf,
        frame: u64,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}
