//! `railwatch eval`: score a detections file, or a model stage by stage (table 7).

use anyhow::Context;
use railwatch::data::eval::EvalMetrics;
use railwatch::evaluation::{self, TableRow};

use crate::args::EvalArgs;
use crate::progress::Bars;
use crate::{usage, Outcome};

pub fn run(a: EvalArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    if !(a.iou > 0.0 && a.iou <= 1.0) {
        usage!("--iou must be in (0, 1], got {}", a.iou);
    }
    if let Some(e) = &a.by_height {
        if e.len() < 2 || e.iter().any(|v| v.is_nan()) || e.windows(2).any(|w| w[0] >= w[1]) {
            usage!("--by-height needs at least two increasing edges, got {e:?}");
        }
    }
    let gt = railwatch::data::coco::load(
        &a.data,
        &railwatch::data::coco::LoadOptions {
            images_dir: a.images.clone(),
            check_files: a.model.is_some(),
        },
    )?;
    for w in &gt.warnings {
        tracing::warn!("{w}");
    }
    let gt = gt.dataset;
    if let Some(dets_path) = &a.detections {
        let dets = railwatch::data::results::load_results(dets_path)?;
        check_detections(&dets, dets_path)?;
        let m = railwatch::data::eval::evaluate_dataset(&gt, &dets, a.iou).with_context(|| {
            format!(
                "{}: cannot be scored against {}",
                dets_path.display(),
                a.data.display()
            )
        })?;
        let bins = match &a.by_height {
            Some(edges) => {
                let images = railwatch::data::eval::images_for_eval(&gt, &dets)?;
                railwatch::data::eval::recall_by_height(&images, a.iou, edges)
            }
            None => Vec::new(),
        };
        if a.json {
            let mut v = flat_json(&m);
            if a.by_height.is_some() {
                v["recall_by_height"] = serde_json::to_value(&bins)?;
            }
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            print_table(&[TableRow::from_metrics("detections", &m, None)]);
            if a.by_height.is_some() {
                println!();
                println!(
                    "{:>16} {:>7} {:>7} {:>7}",
                    "box height px", "posts", "found", "recall"
                );
                for b in &bins {
                    println!(
                        "{:>16} {:>7} {:>7} {:>7.3}",
                        format!("{}..{}", b.min_h, b.max_h),
                        b.n_gt,
                        b.tp,
                        b.recall
                    );
                }
            }
        }
        return Ok(Outcome::Ok);
    }
    let Some(model_path) = &a.model else {
        usage!("give --detections DETS.json or --model MODEL.json");
    };
    let model = super::load_model(model_path, a.min_post_px)?;
    let edges = a.by_height.clone().unwrap_or_default();
    let table = evaluation::table7(&model, model_path, &gt, a.iou, &edges, bars)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&table.rows)?);
    } else {
        print_table(&table.rows);
        if !edges.is_empty() {
            print_height_table(&table.rows);
        }
    }
    Ok(if table.failures.is_empty() {
        Outcome::Ok
    } else {
        for f in &table.failures {
            eprintln!("failed: {}: {}", f.input, f.error);
        }
        Outcome::PartialFailure
    })
}

/// Refuses detections that cannot be scored: a non-finite score (`1e39` reads as
/// infinity) or a box with a non-finite coordinate or a size that is not positive.
/// Names the file, the entry and the problem.
fn check_detections(
    dets: &[railwatch::data::results::CocoResult],
    path: &std::path::Path,
) -> anyhow::Result<()> {
    for (i, d) in dets.iter().enumerate() {
        let b = d.bbox;
        let problem = if !d.score.is_finite() {
            Some(format!("score {} is not finite", d.score))
        } else if ![b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite()) {
            Some(format!(
                "box {:?} has a non-finite coordinate",
                b.to_array()
            ))
        } else if !(b.w > 0.0 && b.h > 0.0) {
            Some(format!(
                "box {:?} has a size that is not positive",
                b.to_array()
            ))
        } else {
            None
        };
        if let Some(p) = problem {
            anyhow::bail!(
                "{}: detection {i} (image_id {}): {p}",
                path.display(),
                d.image_id
            );
        }
    }
    Ok(())
}

/// The flat JSON object of one evaluation: the headline keys first, then everything.
fn flat_json(m: &EvalMetrics) -> serde_json::Value {
    serde_json::json!({
        "precision": m.strict.precision,
        "recall": m.strict.recall,
        "f1": m.strict.f1,
        "ap": m.strict.ap,
        "loose_precision": m.loose.precision,
        "loose_recall": m.loose.recall,
        "loose_f1": m.loose.f1,
        "iou": m.iou,
        "images": m.n_images,
        "tp": m.strict.tp,
        "fp": m.strict.fp,
        "fn": m.strict.fn_,
        "n_gt": m.strict.n_gt,
        "n_det": m.strict.n_det,
        "strict": m.strict,
        "loose": m.loose,
    })
}

/// Prints each row's strict recall by box height: a column per height bin,
/// headed by the bin and its number of labelled posts.
fn print_height_table(rows: &[TableRow]) {
    let Some(first) = rows.first() else {
        return;
    };
    println!();
    print!("{:<34}", "recall by post height (posts)");
    for b in &first.recall_by_height {
        // A last edge far above any box (1e9) reads as open-ended.
        let range = if b.max_h >= 1e6 {
            format!("{}+", b.min_h)
        } else {
            format!("{}..{}", b.min_h, b.max_h)
        };
        print!(" {:>16}", format!("{range} ({})", b.n_gt));
    }
    println!();
    for r in rows {
        print!("{:<34}", r.name);
        for b in &r.recall_by_height {
            print!(" {:>16.3}", b.recall);
        }
        println!();
    }
}

/// Prints table 7 (also used by `demo`).
pub(crate) fn print_table(rows: &[TableRow]) {
    println!(
        "{:<34} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>9} {:>9} {:>6} {:>6}",
        "pipeline",
        "P",
        "R",
        "F1",
        "AP",
        "loose P",
        "loose R",
        "missing P",
        "missing R",
        "edge P",
        "edge R"
    );
    for r in rows {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        println!(
            "{:<34} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>8.3} {:>8.3} {:>9} {:>9} {:>6} {:>6}",
            r.name,
            r.precision,
            r.recall,
            r.f1,
            r.ap,
            r.loose_precision,
            r.loose_recall,
            opt(r.missing_precision),
            opt(r.missing_recall),
            opt(r.edge_precision),
            opt(r.edge_recall)
        );
    }
}
