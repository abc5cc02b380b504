//! railwatch: guardrail inspection of high-rise construction sites from drone footage.
//!
//! This facade crate re-exports the pipeline's crates as modules, the way
//! ripgrep's `grep` crate fronts its parts:
//!
//! | module | what it does |
//! | --- | --- |
//! | [`core`] | shared types: `BBox`, `Detection`, `FloorLine`, `Dataset`, image loading, atomic files |
//! | [`data`] | COCO, VOC, YOLO and CVAT labels with validation; strict and loose evaluation |
//! | [`synth`] | synthetic labelled drone views of buildings under construction |
//! | [`detect`] | dense HOG, linear SVM and boosted cascade sliding-window detectors |
//! | [`floors`] | line segments, vanishing points, floor lines, the floor filter |
//! | [`spacing`] | the post-spacing mixture, DP selection, missing posts, open edges |
//! | [`video`] | keyframes from flight videos |
//! | [`report`] | annotated images, plots, the HTML report |
//!
//! and adds what ties them together: the versioned [`model`] file.

pub use railwatch_core as core;
pub use railwatch_data as data;
pub use railwatch_detect as detect;
pub use railwatch_floors as floors;
pub use railwatch_report as report;
pub use railwatch_spacing as spacing;
pub use railwatch_synth as synth;
pub use railwatch_video as video;

pub use railwatch_core::{
    BBox, Dataset, Detection, DetectorKind, FloorLine, ImageRecord, Point, Stage,
};

/// The version of this crate, recorded in every model file.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
