//! The error type of this crate: every variant names the file concerned.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// An output file could not be written.
    #[error(transparent)]
    Write(#[from] railwatch_core::fsutil::WriteError),
    /// An image could not be encoded.
    #[error("{path}: cannot encode image: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// A chart could not be drawn.
    #[error("{path}: cannot draw chart: {message}")]
    Plot { path: PathBuf, message: String },
    /// The report data refers to something impossible (e.g. a path outside the report folder).
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}
