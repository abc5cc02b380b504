//! The outputs a person looks at: annotated images, plots and the HTML inspection report.
//!
//! - [`annotate`]: draw an [`railwatch_core::Inspection`] onto its image.
//! - [`plots`]: the spacing histogram with its Gaussian mixture, precision-recall curves.
//! - [`html`]: one self-contained `report.html` a safety manager can read offline.
//!
//! Nothing here detects or decides anything; it presents what the pipeline found.

pub mod annotate;
pub mod font;
pub mod style;

pub use annotate::{
    annotate, crop_around, draw_floor_analysis, hazard_label, thumbnail, HazardKind,
};
pub use style::Mark;
pub mod error;
pub mod plots;

pub use error::ReportError;
pub use plots::{pr_curves, spacing_histogram};
