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
//! | [`detect`] | dense HOG, pyramids, NMS, sample mining, the linear SVM |
//! | [`cascade`] | the boosted attentional cascade |
//! | [`floors`] | line segments, vanishing points, floor lines, the floor filter |
//! | [`spacing`] | the post-spacing mixture, DP selection, missing posts, open edges |
//! | [`video`] | keyframes from flight videos |
//! | [`report`] | annotated images, plots, the HTML report |
//!
//! and adds what ties them together:
//!
//! | module | what it does |
//! | --- | --- |
//! | [`model`] | the versioned model file |
//! | [`pipeline`] | detector, floor filter, spacing on one image |
//! | [`spacing_stage`] | the spacing stage's glue: posts to floors, selection, hazards |
//! | [`inputs`] | images, folders, COCO files, videos from the command line |
//! | [`batch`] | a batch of inputs, written atomically, failures collected |
//! | [`training`] | everything a model holds, trained from one data set |
//! | [`evaluation`] | the paper's table 7, strict and loose |
//! | [`reporting`] | what goes into the HTML report |
//! | [`demo`] | the built-in end-to-end job |
//! | [`benchmark`] | per-stage timings and peak memory of the real pipeline |

pub mod batch;
pub mod benchmark;
pub mod demo;
pub mod evaluation;
pub mod inputs;
pub mod model;
pub mod pipeline;
pub mod reporting;
pub mod spacing_stage;
pub mod training;

pub use railwatch_cascade as cascade;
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
