//! Label formats, validation and detection evaluation for railwatch.
//!
//! * [`results`]: the COCO detection results list (`detections.json`).
//! * [`eval`]: strict (PASCAL VOC) and loose (the paper's) matching,
//!   precision/recall/F1/AP, the best operating threshold, missing-post matching.
//!
//! Every error is a [`DataError`] naming the file, the record and the problem.

pub mod error;
pub mod eval;
pub mod format;
mod json;
pub mod results;

pub use error::{DataError, Problem};
pub use eval::{best_threshold, evaluate, evaluate_dataset, EvalMetrics, ImageEval};
pub use format::Format;
pub use results::{load_results, save_results, CocoResult};
