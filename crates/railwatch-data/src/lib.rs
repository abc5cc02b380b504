//! Label formats, validation and detection evaluation for railwatch.
//!
//! * [`coco`]: COCO detection JSON, railwatch's reference format.
//! * [`voc`], [`yolo`], [`cvat`]: the other label formats, each with `load` and `save`.
//! * [`format`](mod@format): telling formats apart, [`load_any`] and [`save_as`].
//! * [`validate`]: the checks every reader runs (ids, sizes, boxes, files).
//! * [`results`]: the COCO detection results list (`detections.json`).
//! * [`eval`]: strict (PASCAL VOC) and loose (the paper's) matching,
//!   precision/recall/F1/AP, the best operating threshold, missing-post matching.
//!
//! Every error is a [`DataError`] naming the file, the record and the problem.

pub mod coco;
mod common;
pub mod cvat;
pub mod error;
pub mod eval;
pub mod format;
mod json;
pub mod results;
pub mod validate;
pub mod voc;
mod xml;
pub mod yolo;

pub use error::{DataError, Problem};
pub use eval::{best_threshold, evaluate, evaluate_dataset, EvalMetrics, ImageEval};
pub use format::{
    convert, detect_format, load_any, rebase_file_names, save_as, Format, LoadOptions, Loaded,
};
pub use results::{load_results, save_results, CocoResult};
pub use validate::Warning;
