//! railwatch-cascade: a boosted attentional cascade (Viola-Jones) of Gentle
//! AdaBoost stages over single HOG values, the paper's best post detector.
//!
//! | module | what it does |
//! | --- | --- |
//! | [`features`] | column-major sample matrices, quantile binning, [`features::FeatureSource`] |
//! | [`boost`] | Gentle AdaBoost of stumps / depth-2 trees with weight trimming |
//! | [`stage`] | one stage trained to a hit rate and a false-alarm rate |
//! | [`projection`] | block projections (Fisher directions of whole blocks) as extra features |
//! | [`cascade`] | the stage sequence with early rejection and its detection score |
//! | [`train`] | the stage loop with negatives mined afresh per stage |

pub mod boost;
pub mod cascade;
pub mod detector;
pub mod error;
pub mod features;
pub mod grid;
pub mod mining;
pub mod projection;
pub mod stage;
pub mod train;
pub mod training;

pub use cascade::{Cascade, Evaluation};
pub use detector::CascadeDetector;
pub use error::CascadeError;
pub use mining::NegativeRule;
pub use stage::{CascadeStage, StageConfig};
pub use train::{StageLoopConfig, StopReason};
pub use training::{train_cascade, CascadeReport, CascadeTrainConfig};
