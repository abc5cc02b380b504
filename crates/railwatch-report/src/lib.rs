//! The outputs a person looks at: annotated images, plots and the HTML inspection report.
//!
//! - [`annotate`](mod@annotate): draw an [`railwatch_core::Inspection`] onto its image.
//! - [`plots`]: the spacing histogram with its Gaussian mixture, precision-recall curves.
//! - [`html`]: one self-contained `report.html` a safety manager can read offline.
//! - [`ReportBuilder`]: fills a report folder image by image and writes the page.
//!
//! Nothing here detects or decides anything; it presents what the pipeline found.

pub mod annotate;
pub mod builder;
pub mod data;
pub mod error;
pub mod font;
pub mod html;
pub mod plots;
pub mod style;

pub use annotate::{
    annotate, crop_around, draw_floor_analysis, hazard_label, thumbnail, HazardKind,
};
pub use builder::{ReportBuilder, ReportConfig};
pub use data::{Counts, EvalRow, FloorCounts, HazardEntry, ImageEntry, ReportData, Totals};
pub use error::ReportError;
pub use html::{write_report, REPORT_FILE};
pub use plots::{pr_curves, spacing_histogram};
pub use style::Mark;
