//! Errors of cascade training and loading.

use crate::stage::StageError;

/// What can go wrong when training or loading a cascade.
#[derive(Debug, thiserror::Error)]
pub enum CascadeError {
    #[error("no positive windows: the training images have no usable post boxes")]
    NoPositives,
    #[error("descriptor of {got} values where the window gives {expected}")]
    DescriptorLength { expected: usize, got: usize },
    #[error("no negative windows could be drawn from the training images for stage 1")]
    NoNegatives,
    #[error("stage {stage}: {source}")]
    Stage {
        stage: usize,
        #[source]
        source: StageError,
    },
    #[error("cascade reads feature {feature} but windows have only {n_features} values")]
    FeatureOutOfRange { feature: u32, n_features: u32 },
    #[error("invalid training configuration: {0}")]
    Config(String),
    #[error("image {image_id}: {message}")]
    Image { image_id: u64, message: String },
}
