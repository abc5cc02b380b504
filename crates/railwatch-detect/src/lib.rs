//! railwatch-detect: dense HOG features and sliding-window post detectors.
//!
//! - [`hog`]: the dense HOG cell/block grid of one image;
//! - [`pyramid`]: HOG grids of an image at several scales;
//! - [`cache`]: the training images' pyramids kept between training passes;
//! - [`window`]: sliding-window geometry (window <-> image box at a level);
//! - [`mod@nms`]: non-maximum suppression suited to thin vertical posts, and box voting;
//! - [`regress`]: bounding-box regression from the window descriptor;
//! - [`template`]: a linear template correlated with a block grid, vectorised
//!   across windows (the SVM's score maps);
//! - [`detector`]: the [`Detector`] trait both detectors implement;
//! - [`mining`]: positive, random negative and hard negative training windows;
//! - [`mixture`]: which template of a mixture SVM learns which post (by view);
//! - [`rescore`]: the second stage both detectors share, rescoring their
//!   candidates with context a template cannot weigh, on [`gbt`], gradient-
//!   boosted trees.
//!
//! The boosted cascade lives in `railwatch-cascade` and builds on these.

pub mod augment;
pub mod cache;
pub mod detector;
pub mod error;
pub mod gbt;
pub mod hog;
pub mod mining;
pub mod mixture;
pub mod nms;
pub mod pyramid;
pub mod regress;
pub mod rescore;
pub mod rng;
pub mod simd;
pub mod svm;
pub mod svm_detector;
pub mod template;
pub mod train;
pub mod window;

pub use cache::PyramidCache;
pub use detector::Detector;
pub use error::DetectError;
pub use hog::{HogGrid, HogParams};
pub use mining::{SampleConfig, WindowSamples};
pub use nms::{nms, NmsConfig};
pub use pyramid::{
    Banding, CellPyramid, FeaturePyramid, LevelBand, LevelBuffers, PyramidConfig, PyramidLevel,
};
pub use regress::{fit_box_regressor, BoxRegressor, RegressConfig};
pub use svm_detector::{CvScore, SvmComponent, SvmDetector};
pub use train::{train_svm, SvmTrainConfig, TrainReport};
pub use window::{WindowPos, WindowShape};
