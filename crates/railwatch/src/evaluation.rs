//! The paper's table 7 for railwatch: every detector, stage by stage, strict and loose.
//!
//! [`table7`] runs the full pipeline once per image and detector and reads the
//! three stages' outputs off the one [`Inspection`]: the detector stage's
//! posts are the kept ones plus everything a later stage removed, the floor
//! stage's are the kept ones plus what spacing removed. Missing posts are
//! scored against the ground truth's `missing_posts` (a hit is a centre within
//! one post height), unprotected edges by length against the open spans of its
//! labelled `floor_lines` ([`edge_match`]).
//!
//! The matching itself is `railwatch_data::eval`; this module only feeds it.

use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use railwatch_core::dataset::LabelledFloor;
use railwatch_core::image_io::{self, DecodeLimits};
use railwatch_core::{BBox, Dataset, DetectorKind, Inspection, Point, Progress, Stage};
use railwatch_data::eval::{self, EvalMetrics, HeightBin, ImageEval, PointMatch, SegmentMatch};

use crate::inputs::Failure;
use crate::model::{Model, ModelError};
use crate::pipeline::{Pipeline, PipelineOptions};

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct TableRow {
    /// For example "cascade + floors + spacing".
    pub name: String,
    pub detector: Option<DetectorKind>,
    pub stage: Option<Stage>,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    pub ap: f64,
    pub loose_precision: f64,
    pub loose_recall: f64,
    pub loose_f1: f64,
    pub tp: usize,
    pub fp: usize,
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// Missing-post precision and recall (rows of the spacing stage only).
    pub missing_precision: Option<f64>,
    pub missing_recall: Option<f64>,
    /// Unprotected-edge precision and recall by length against the labelled
    /// open spans (rows of the spacing stage of data sets that label floors).
    pub edge_precision: Option<f64>,
    pub edge_recall: Option<f64>,
    /// Strict recall by ground-truth box height, when asked for (see [`table7`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recall_by_height: Vec<HeightBin>,
    /// Strict precision-recall curve as (recall, precision) points, for plotting.
    #[serde(skip)]
    pub curve: Vec<(f32, f32)>,
}

impl TableRow {
    /// A row from one evaluation.
    pub fn from_metrics(name: &str, m: &EvalMetrics, missing: Option<PointMatch>) -> Self {
        Self {
            name: name.to_string(),
            detector: None,
            stage: None,
            precision: m.strict.precision,
            recall: m.strict.recall,
            f1: m.strict.f1,
            ap: m.strict.ap,
            loose_precision: m.loose.precision,
            loose_recall: m.loose.recall,
            loose_f1: m.loose.f1,
            tp: m.strict.tp,
            fp: m.strict.fp,
            fn_: m.strict.fn_,
            missing_precision: missing.map(|p| p.precision),
            missing_recall: missing.map(|p| p.recall),
            edge_precision: None,
            edge_recall: None,
            recall_by_height: Vec::new(),
            curve: m
                .strict
                .curve
                .iter()
                .map(|p| (p.recall as f32, p.precision as f32))
                .collect(),
        }
    }
}

/// The table and the images that could not be read.
#[derive(Debug, Clone, Serialize)]
pub struct Table {
    pub rows: Vec<TableRow>,
    pub failures: Vec<Failure>,
}

/// The name of a stage row, as the paper words it.
pub fn row_name(kind: DetectorKind, stage: Stage) -> String {
    let d = match kind {
        DetectorKind::Cascade => "cascade",
        DetectorKind::Svm => "linear SVM",
    };
    match stage {
        Stage::Detector => d.to_string(),
        Stage::Floors => format!("{d} + floors"),
        Stage::Spacing => format!("{d} + floors + spacing"),
    }
}

/// The detections each stage had kept, read off a full inspection.
pub fn stage_outputs(insp: &Inspection) -> [Vec<(BBox, f32)>; 3] {
    let kept: Vec<(BBox, f32)> = insp.detections.iter().map(|d| (d.bbox, d.score)).collect();
    // Posts the spacing stage recovered were no earlier stage's output.
    let mut floors: Vec<(BBox, f32)> = kept
        .iter()
        .filter(|(b, _)| !insp.recovered.contains(b))
        .copied()
        .collect();
    let by = |s: Stage| {
        insp.removed
            .iter()
            .filter(move |r| r.removed_by == s)
            .map(|r| (r.detection.bbox, r.detection.score))
    };
    floors.extend(by(Stage::Spacing));
    let mut detector = floors.clone();
    detector.extend(by(Stage::Floors));
    [detector, floors, kept]
}

/// Runs every detector of `model` over the images of `gt` and scores each stage.
/// With two or more increasing `height_edges` (pixels), each row also holds its
/// strict recall by ground-truth box height between them
/// ([`TableRow::recall_by_height`]); with fewer, none.
///
/// # Errors
/// [`ModelError`] only for a model that cannot run; unreadable images are
/// listed in [`Table::failures`] and left out of every row.
pub fn table7(
    model: &Model,
    model_path: &Path,
    gt: &Dataset,
    iou: f32,
    height_edges: &[f32],
    progress: &dyn Progress,
) -> Result<Table, ModelError> {
    let kinds: Vec<DetectorKind> = [DetectorKind::Cascade, DetectorKind::Svm]
        .into_iter()
        .filter(|k| model.detector(*k, model_path).is_ok())
        .collect();
    let gt_evals = eval::images_for_eval(gt, &[]).unwrap_or_default();
    let limits = DecodeLimits::default();
    progress.start("evaluating", (gt.images.len() * kinds.len()) as u64);
    // Per image: Some((per-kind inspections)) or a failure.
    let per_image: Vec<Result<Vec<Inspection>, Failure>> = gt
        .images
        .par_iter()
        .map(|rec| {
            let path = gt.image_path(rec);
            let img = image_io::load_rgb(&path, &limits).map_err(|e| Failure::new(&path, e))?;
            let mut out = Vec::new();
            // The floor analysis does not depend on the detector: compute it once per image.
            let mut floors = None;
            for k in &kinds {
                let opts = PipelineOptions {
                    detector: *k,
                    last_stage: Stage::Spacing,
                    ..Default::default()
                };
                let p =
                    Pipeline::new(model, opts, model_path).map_err(|e| Failure::new(&path, e))?;
                let analysis = floors.get_or_insert_with(|| p.analyze_floors(&img));
                out.push(p.inspect_with_floors(&img, analysis.as_ref()).0);
                progress.inc(1);
            }
            Ok(out)
        })
        .collect();
    progress.finish();

    let mut failures = Vec::new();
    let mut ok: Vec<(usize, Vec<Inspection>)> = Vec::new();
    for (i, r) in per_image.into_iter().enumerate() {
        match r {
            Ok(v) => ok.push((i, v)),
            Err(f) => failures.push(f),
        }
    }
    let mut rows = Vec::new();
    for (ki, kind) in kinds.iter().enumerate() {
        let per_kind: Vec<(usize, &Inspection)> = ok.iter().map(|(i, v)| (*i, &v[ki])).collect();
        rows.extend(score_stages_by_height(
            gt,
            &gt_evals,
            &per_kind,
            *kind,
            iou,
            height_edges,
        ));
    }
    Ok(Table { rows, failures })
}

/// The ground truth and stage `si`'s output (0 detector, 1 floors, 2 spacing;
/// see [`stage_outputs`]) of each inspected image, for scoring.
fn stage_images(
    gt_evals: &[ImageEval],
    inspected: &[(usize, &Inspection)],
    si: usize,
) -> Vec<ImageEval> {
    inspected
        .iter()
        .map(|(i, insp)| ImageEval {
            gt: gt_evals.get(*i).map(|e| e.gt.clone()).unwrap_or_default(),
            ignored: gt_evals
                .get(*i)
                .map(|e| e.ignored.clone())
                .unwrap_or_default(),
            dets: stage_outputs(insp)[si].clone(),
        })
        .collect()
}

/// The three stage rows of one detector, from full inspections of ground-truth images.
///
/// `inspected` pairs each inspection with the index of its image in `gt.images`;
/// `gt_evals` is `images_for_eval(gt, &[])` (the ground truth per image).
pub fn score_stages(
    gt: &Dataset,
    gt_evals: &[ImageEval],
    inspected: &[(usize, &Inspection)],
    kind: DetectorKind,
    iou: f32,
) -> Vec<TableRow> {
    score_stages_by_height(gt, gt_evals, inspected, kind, iou, &[])
}

/// [`score_stages`] with each row's strict recall by ground-truth box height
/// between `height_edges` (none with fewer than two edges; see [`table7`]).
pub fn score_stages_by_height(
    gt: &Dataset,
    gt_evals: &[ImageEval],
    inspected: &[(usize, &Inspection)],
    kind: DetectorKind,
    iou: f32,
    height_edges: &[f32],
) -> Vec<TableRow> {
    let mut rows = Vec::new();
    for (si, stage) in [Stage::Detector, Stage::Floors, Stage::Spacing]
        .into_iter()
        .enumerate()
    {
        let images = stage_images(gt_evals, inspected, si);
        let m = eval::evaluate(&images, iou);
        let missing = (stage == Stage::Spacing).then(|| {
            inspected
                .iter()
                .map(|(i, insp)| {
                    let truth: Vec<BBox> = gt
                        .images
                        .get(*i)
                        .and_then(|r| r.missing_posts())
                        .unwrap_or_default();
                    eval::match_points(&insp.missing_posts, &truth)
                })
                .sum::<PointMatch>()
        });
        let mut row = TableRow::from_metrics(&row_name(kind, stage), &m, missing);
        row.detector = Some(kind);
        row.stage = Some(stage);
        if height_edges.len() >= 2 {
            row.recall_by_height = eval::recall_by_height(&images, iou, height_edges);
        }
        if stage == Stage::Spacing {
            if let Some(e) = edge_match(gt, gt_evals, inspected) {
                row.edge_precision = Some(e.precision());
                row.edge_recall = Some(e.recall());
            }
        }
        rows.push(row);
    }
    rows
}

/// Unprotected edges are matched to labelled open spans within this many post
/// heights: a slab shows its top and bottom edges (and an edge beam) up to
/// about 0.75 post heights apart, and the edge found on any of them marks the
/// same hazard.
pub const EDGE_TOLERANCE_POST_HEIGHTS: f32 = 0.5;

/// The matching tolerance of [`edge_match`] in pixels for an image with these
/// labelled posts: [`EDGE_TOLERANCE_POST_HEIGHTS`] of their median height, or
/// 1 % of the image height without posts.
pub fn edge_tolerance_px(posts: &[BBox], image_height: u32) -> f32 {
    let mut h: Vec<f32> = posts
        .iter()
        .map(|b| b.h)
        .filter(|h| h.is_finite())
        .collect();
    h.sort_by(f32::total_cmp);
    match h.get(h.len() / 2) {
        Some(m) => EDGE_TOLERANCE_POST_HEIGHTS * m,
        None => 0.01 * image_height.max(1) as f32,
    }
}

/// The labelled open spans of `lines`: those of counted lines, and those of
/// don't-care lines (seen almost edge-on), which are neither to be found nor
/// wrong to report.
pub fn open_spans_of(lines: &[LabelledFloor]) -> (Vec<[Point; 2]>, Vec<[Point; 2]>) {
    let (ignored, counted): (Vec<&LabelledFloor>, Vec<&LabelledFloor>) =
        lines.iter().partition(|l| l.is_ignored());
    let spans = |v: Vec<&LabelledFloor>| v.iter().flat_map(|l| l.open_spans.clone()).collect();
    (spans(counted), spans(ignored))
}

/// The inspections' unprotected edges against the labelled open spans, pooled
/// over the images whose records label floor lines; `None` when none does.
/// `gt_evals` holds each image's labelled posts (for the tolerance).
pub fn edge_match(
    gt: &Dataset,
    gt_evals: &[ImageEval],
    inspected: &[(usize, &Inspection)],
) -> Option<SegmentMatch> {
    let mut total = SegmentMatch::default();
    let mut any = false;
    for (i, insp) in inspected {
        let Some(lines) = gt.images.get(*i).and_then(|r| r.floor_lines()) else {
            continue;
        };
        any = true;
        let (truth, dont_care) = open_spans_of(&lines);
        let posts: Vec<BBox> = gt_evals
            .get(*i)
            .map(|e| e.gt.iter().chain(&e.ignored).copied().collect())
            .unwrap_or_default();
        let tol = edge_tolerance_px(&posts, insp.height);
        total += eval::match_segments_with(&insp.unprotected_edges, &truth, &dont_care, tol);
    }
    any.then_some(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::{Detection, Removed};

    fn det(x: f32, score: f32) -> Detection {
        Detection::new(BBox::new(x, 0.0, 4.0, 20.0), score, DetectorKind::Cascade)
    }

    #[test]
    fn each_stage_sees_what_it_kept() {
        let insp = Inspection {
            detections: vec![det(0.0, 0.9)],
            removed: vec![
                Removed {
                    detection: det(10.0, 0.8),
                    removed_by: Stage::Floors,
                },
                Removed {
                    detection: det(20.0, 0.7),
                    removed_by: Stage::Spacing,
                },
            ],
            ..Default::default()
        };
        let [d, f, s] = stage_outputs(&insp);
        assert_eq!((d.len(), f.len(), s.len()), (3, 2, 1));
        assert!(
            f.iter().all(|(b, _)| b.x != 10.0),
            "the floor stage dropped x=10"
        );
        assert_eq!(
            row_name(DetectorKind::Svm, Stage::Spacing),
            "linear SVM + floors + spacing"
        );
    }
}
