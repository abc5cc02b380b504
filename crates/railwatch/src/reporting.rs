//! What goes into `report.html` besides the images: the model, the spacing
//! histogram, the evaluation table and the notes.
//!
//! [`crate::batch::run`] adds every inspected image to a
//! [`ReportBuilder`]; [`finish`] adds the rest and writes the page. The page
//! itself (layout, wording, the headline) is `railwatch_report`'s.

use std::path::{Path, PathBuf};

use railwatch_core::{Dataset, DetectorKind, Inspection};
use railwatch_report::{EvalRow, ReportBuilder};

pub use railwatch_report::ReportError;

use crate::batch::BatchResult;
use crate::evaluation::{self, Table, TableRow};
use crate::model::Model;
use crate::pipeline::PipelineOptions;

/// The current time as `YYYY-MM-DD HH:MM UTC`.
pub fn now_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02} UTC",
        rem / 3600,
        (rem % 3600) / 60
    )
}

fn eval_row(r: &TableRow) -> EvalRow {
    EvalRow {
        name: r.name.clone(),
        strict_precision: r.precision as f32,
        strict_recall: r.recall as f32,
        strict_f1: r.f1 as f32,
        strict_ap: r.ap as f32,
        loose_precision: r.loose_precision as f32,
        loose_recall: r.loose_recall as f32,
        missing_precision: r.missing_precision.map(|v| v as f32),
        missing_recall: r.missing_recall.map(|v| v as f32),
        edge_precision: r.edge_precision.map(|v| v as f32),
        edge_recall: r.edge_recall.map(|v| v as f32),
    }
}

/// The evaluation rows of a batch whose inputs came with ground truth (a COCO file).
///
/// Only images of `gt` count; the rows are the three stages of the detector that ran.
pub fn rows_for_batch(gt: &Dataset, result: &BatchResult, kind: DetectorKind) -> Vec<TableRow> {
    let gt_evals = railwatch_data::eval::images_for_eval(gt, &[]).unwrap_or_default();
    let inspected: Vec<(usize, &Inspection)> = result
        .images
        .iter()
        .filter_map(|x| {
            let id = x.inspection.image_id?;
            let i = gt.images.iter().position(|r| r.id == id)?;
            Some((i, &x.inspection))
        })
        .collect();
    evaluation::score_stages(gt, &gt_evals, &inspected, kind, 0.5)
}

/// What the report says about how the batch was run, besides the batch itself.
pub struct ReportContext<'a> {
    pub model: &'a Model,
    pub model_path: &'a Path,
    pub opts: &'a PipelineOptions,
    /// Shown as the evaluation when given.
    pub table: Option<&'a Table>,
    /// Ground truth of the inputs, scored stage by stage when there is no `table`.
    pub gt: Option<&'a Dataset>,
    /// What was inspected, as the user named it.
    pub inputs: &'a [String],
}

/// Completes and writes `report.html`; returns its path.
pub fn finish(
    mut builder: ReportBuilder,
    result: &BatchResult,
    ctx: &ReportContext<'_>,
) -> Result<PathBuf, ReportError> {
    let ReportContext {
        model,
        model_path,
        opts,
        table,
        gt,
        inputs,
    } = *ctx;
    let rows: Vec<TableRow> = match (table, gt) {
        (Some(t), _) => t.rows.clone(),
        (None, Some(gt)) => rows_for_batch(gt, result, opts.detector),
        (None, None) => Vec::new(),
    };
    if let Some(sp) = &model.spacing {
        let pd = sp.plot_data();
        let comps: Vec<(f32, f32, f32)> = pd
            .components
            .iter()
            .map(|c| (c.weight as f32, c.mean as f32, c.sd as f32))
            .collect();
        builder.spacing_plot(&pd.gaps, &comps)?;
    }
    if !rows.is_empty() {
        let curves: Vec<(String, Vec<(f32, f32)>)> = rows
            .iter()
            .map(|r| (r.name.clone(), r.curve.clone()))
            .collect();
        builder.pr_plot(&curves)?;
    }
    let d = builder.data_mut();
    d.inputs = inputs.to_vec();
    d.evaluation = rows.iter().map(eval_row).collect();
    let t = &model.training;
    d.model = vec![
        ("model file".into(), model_path.display().to_string()),
        ("detector".into(), opts.detector.to_string()),
        (
            "stages run".into(),
            match opts.last_stage {
                railwatch_core::Stage::Detector => "detector".into(),
                railwatch_core::Stage::Floors => "detector, floor filter".into(),
                railwatch_core::Stage::Spacing => "detector, floor filter, spacing".into(),
            },
        ),
        (
            "trained on".into(),
            format!(
                "{} images, {} labelled posts ({})",
                t.images, t.posts, t.data
            ),
        ),
        (
            "railwatch".into(),
            format!(
                "{} (model written by {})",
                crate::VERSION,
                model.railwatch_version
            ),
        ),
        (
            "floor filter".into(),
            format!(
                "a post's foot within {:.2} x its height + {:.1} px of a floor line",
                model.floors.tolerance.k, model.floors.tolerance.c
            ),
        ),
    ];
    if let Some(sp) = &model.spacing {
        d.model.push((
            "spacing model".into(),
            format!(
                "{} Gaussian components; one module = {:.2} x the median gap",
                sp.gmm.components.len(),
                sp.module
            ),
        ));
    }
    if result.cancelled {
        d.notes.push(format!(
            "The run was interrupted: only the {} images listed were inspected.",
            result.images.len()
        ));
    }
    d.notes.extend(result.notes.iter().cloned());
    for f in &result.failures {
        d.notes
            .push(format!("Not inspected: {}: {}", f.input, f.error));
    }
    builder.finish()
}
