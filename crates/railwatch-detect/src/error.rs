//! Errors of detector training and model handling.

use thiserror::Error;

/// What can go wrong when training or using a detector.
#[derive(Debug, Error)]
pub enum DetectError {
    /// The training set cannot train anything (no images, no posts, ...).
    #[error("training data unusable: {0}")]
    NoTrainingData(String),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A stored model does not fit together (weight length vs. window, ...).
    #[error("invalid model: {0}")]
    InvalidModel(String),
    /// Resizing an image for the pyramid or a sample failed.
    #[error("resizing image {image_id} failed: {reason}")]
    Resize { image_id: u64, reason: String },
}
