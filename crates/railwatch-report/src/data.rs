//! The plain data the HTML report is made from ([`ReportData`]): filled by
//! [`crate::ReportBuilder`] (or by hand), rendered by [`crate::html::write_report`].
//!
//! Paths in here are relative to the report folder, with `/` separators, because
//! they become links in `report.html`.

use railwatch_core::BBox;
use serde::{Deserialize, Serialize};

use crate::annotate::HazardKind;

/// Everything `report.html` shows.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReportData {
    pub title: String,
    /// When the inspection ran, as the user should read it (e.g. `2026-12-12 20:41 UTC`).
    pub created: String,
    /// What was inspected (video files, image folders, COCO files).
    pub inputs: Vec<String>,
    /// The model and settings, as (name, value) lines.
    pub model: Vec<(String, String)>,
    /// One entry per inspected image or video frame, in inspection order.
    pub images: Vec<ImageEntry>,
    /// Every hazard, in the order to show (unprotected edges first).
    pub hazards: Vec<HazardEntry>,
    /// Spacing histogram PNG (see [`crate::plots::spacing_histogram`]).
    pub spacing_plot: Option<String>,
    /// Accuracy against ground truth, when the input had labels.
    pub evaluation: Vec<EvalRow>,
    /// Precision-recall PNG (see [`crate::plots::pr_curves`]).
    pub pr_plot: Option<String>,
    /// Things the reader must know (video cut short, frames skipped, ...).
    pub notes: Vec<String>,
}

/// One inspected image or frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageEntry {
    /// The input image (or `video.mp4#frame=N`).
    pub file: String,
    pub frame: Option<u64>,
    pub time_s: Option<f64>,
    /// Full-size annotated picture.
    pub annotated: String,
    /// Small version of the annotated picture.
    pub thumbnail: String,
    pub counts: Counts,
    /// Counts per floor line, for floors with anything on them.
    pub floors: Vec<FloorCounts>,
}

/// Posts and hazards in one image (or one floor of it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub posts: usize,
    pub missing_posts: usize,
    pub unprotected_edges: usize,
}

impl Counts {
    pub fn hazards(&self) -> usize {
        self.missing_posts + self.unprotected_edges
    }
}

/// What stands on one floor line of an image. Floor lines are numbered 1, 2, ... from
/// the top of the picture.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FloorCounts {
    pub floor: usize,
    pub posts: usize,
    pub missing_posts: usize,
    pub open_spans: usize,
}

/// One hazard, with a close-up picture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HazardEntry {
    /// `M1`, `E2`, ...: the tag drawn on the annotated picture.
    pub label: String,
    pub kind: HazardKind,
    /// The image it was found in (as in [`ImageEntry::file`]).
    pub image: String,
    pub frame: Option<u64>,
    pub time_s: Option<f64>,
    /// Floor line number (from the top of the picture), when it can be told.
    pub floor: Option<usize>,
    /// Where it is in the image, in pixels.
    pub location: BBox,
    /// Close-up picture.
    pub crop: String,
    /// The full annotated picture the close-up links to.
    pub annotated: String,
}

/// One line of the accuracy table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// e.g. `cascade + floors + spacing`.
    pub name: String,
    pub strict_precision: f32,
    pub strict_recall: f32,
    pub strict_f1: f32,
    pub strict_ap: f32,
    pub loose_precision: f32,
    pub loose_recall: f32,
    /// Missing posts found: precision and recall (rows of the spacing stage).
    #[serde(default)]
    pub missing_precision: Option<f32>,
    #[serde(default)]
    pub missing_recall: Option<f32>,
    /// Unprotected edges by length: precision and recall (rows of the spacing stage).
    #[serde(default)]
    pub edge_precision: Option<f32>,
    #[serde(default)]
    pub edge_recall: Option<f32>,
}

/// Totals over the whole report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Totals {
    pub images: usize,
    pub posts: usize,
    pub missing_posts: usize,
    pub unprotected_edges: usize,
    /// Images with at least one hazard.
    pub images_with_hazards: usize,
}

impl ReportData {
    /// Totals computed from [`ReportData::images`] (the headline numbers).
    pub fn totals(&self) -> Totals {
        let mut t = Totals {
            images: self.images.len(),
            ..Default::default()
        };
        for im in &self.images {
            t.posts += im.counts.posts;
            t.missing_posts += im.counts.missing_posts;
            t.unprotected_edges += im.counts.unprotected_edges;
            t.images_with_hazards += usize::from(im.counts.hazards() > 0);
        }
        t
    }
}
