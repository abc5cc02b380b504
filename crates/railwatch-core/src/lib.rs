//! Shared vocabulary of railwatch.
//!
//! This crate holds the types every stage of the pipeline speaks in — [`BBox`],
//! [`Point`], [`FloorLine`], [`Detection`], the labelled [`Dataset`] — plus the
//! two pieces of plumbing every stage needs: image decoding with safety limits
//! ([`image_io`]) and atomic output files ([`fsutil`]).
//!
//! It contains no algorithm of the method itself: features, detectors, floors,
//! spacing and evaluation live in their own crates and are re-exported by the
//! `railwatch` facade crate.

pub mod dataset;
pub mod fsutil;
pub mod geometry;
pub mod image_io;
pub mod inspection;
pub mod progress;
pub mod rng;

pub use dataset::{Annotation, Category, Dataset, ImageRecord, LabelledImage};
pub use geometry::{BBox, Detection, DetectorKind, FloorLine, Point, Stage, VanishingPoint};
pub use inspection::{Inspection, Removed};
pub use progress::{NoProgress, Progress};
