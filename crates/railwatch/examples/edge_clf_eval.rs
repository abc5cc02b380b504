//! Which classifier best tells open from enclosed candidate spans.
//!
//! `cargo run --release -p railwatch --example edge_clf_eval -- MODEL TRAIN.json TEST.json [cascade|svm]`
//!
//! Collects the spacing stage's candidate spans (`SpacingOutput::edge_candidates`)
//! on the labelled images of TRAIN and TEST as `detect` finds them, labels each
//! by the labelled open spans (as `railwatch train` does when it refits the
//! classifier), fits classifiers on TRAIN with the threshold of best length F1
//! there, and prints each one's unprotected-edge precision and recall on TEST
//! (`railwatch eval`'s length matching): the model's own classifier, the
//! linear model refitted on these spans, and boosted trees on the band
//! features alone and with three features of the span's context (kept posts
//! on its line, the line's support as a share of the image's strongest, the
//! span's length in post heights). Unreliable spans (too little band in the
//! image) are always reported, as the pipeline does. TRAIN's candidates come
//! from the final detectors, which score their own training images better
//! than `railwatch train`'s out-of-fold candidates.

use std::path::{Path, PathBuf};

use railwatch::model::Model;
use railwatch::spacing_stage::{run_on_detections, split_reserve};
use railwatch::training::load_labelled;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::{BBox, DetectorKind, FloorLine, NoProgress, Point};
use railwatch_data::eval::{match_segments_with, SegmentMatch};
use railwatch_data::LoadOptions;
use railwatch_detect::gbt::{Gbt, GbtConfig};
use railwatch_spacing::{fit_openness_weighted, EdgeFeatures, UnprotectedEdge};

/// One image's candidates (with their context features) and labelled spans.
struct ImageCands {
    cands: Vec<(UnprotectedEdge, Vec<f32>)>,
    truth: Vec<[Point; 2]>,
    dont_care: Vec<[Point; 2]>,
    tol: f32,
}

fn collect(
    model: &Model,
    kind: DetectorKind,
    path: &Path,
    data: &str,
) -> Result<Vec<ImageCands>, Box<dyn std::error::Error>> {
    let spacing = model.spacing.as_ref().ok_or("no spacing model")?;
    let det = model.detector(kind, path)?;
    let all = model.candidate_detector(kind);
    let ds = railwatch_data::format::load_any(data.as_ref(), None, &LoadOptions::default())?;
    let (images, _) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    let mut out = Vec::new();
    for li in &images {
        let Some(rec) = ds.dataset.images.iter().find(|r| r.id == li.image_id) else {
            continue;
        };
        let Some(lines) = rec.floor_lines() else {
            continue;
        };
        let (truth, dont_care) = railwatch::evaluation::open_spans_of(&lines);
        let posts: Vec<BBox> = li.posts.iter().chain(&li.ignored).copied().collect();
        let tol = railwatch::evaluation::edge_tolerance_px(&posts, li.image.height());
        let (dets, reserve) = match &all {
            Some(a) => split_reserve(a.detect(&li.image), det.threshold()),
            None => (det.detect(&li.image), Vec::new()),
        };
        let a = railwatch_floors::analyze(&li.image, &model.floors, None)?;
        let (kept_dets, o) = run_on_detections(
            spacing,
            &li.image,
            &a,
            &dets,
            &reserve,
            &model.floors.tolerance,
        );
        let kept: Vec<BBox> = o
            .kept
            .iter()
            .map(|&i| kept_dets[i].bbox)
            .chain(o.recovered.iter().map(|d| d.bbox))
            .collect();
        let mut hs: Vec<f32> = kept.iter().map(|b| b.h).collect();
        hs.sort_by(f32::total_cmp);
        let post_h = hs
            .get(hs.len() / 2)
            .copied()
            .unwrap_or(0.03 * li.image.height() as f32);
        let max_support = a.floors.iter().map(|f| f.support).fold(0.0f32, f32::max);
        let cands = o
            .edge_candidates
            .iter()
            .map(|e| {
                let seg = e.span.segment;
                let f = FloorLine::new(seg[0], seg[1], 1.0);
                let on = kept
                    .iter()
                    .filter(|b| {
                        let c = b.bottom_center();
                        f.y_at(c.x)
                            .is_some_and(|y| (c.y - y).abs() < 0.75 * b.h.max(post_h))
                    })
                    .count();
                // The detected line the span lies on: its support share.
                let support = a
                    .floors
                    .iter()
                    .filter(|l| {
                        l.distance_to(Point::new(
                            0.5 * (seg[0].x + seg[1].x),
                            0.5 * (seg[0].y + seg[1].y),
                        )) < 0.1 * post_h + 2.0
                    })
                    .map(|l| l.support / max_support.max(1e-6))
                    .fold(0.0f32, f32::max);
                let len_ph = seg[0].distance(seg[1]) / post_h.max(1.0);
                let ctx = vec![(1.0 + on as f32).ln(), support, (1.0 + len_ph).ln()];
                (*e, ctx)
            })
            .collect();
        out.push(ImageCands {
            cands,
            truth,
            dont_care,
            tol,
        });
    }
    Ok(out)
}

/// Training samples: (features, label, weight) of the reliable candidates.
fn samples(set: &[ImageCands]) -> Vec<(EdgeFeatures, Vec<f32>, bool, f32)> {
    let mut s = Vec::new();
    for im in set {
        for (c, ctx) in &im.cands {
            if !c.openness.reliable {
                continue;
            }
            let m = match_segments_with(&[c.span.segment], &im.truth, &im.dont_care, im.tol);
            let len = f64::from(c.span.segment[0].distance(c.span.segment[1]));
            if m.predicted_px < 0.5 * len {
                continue;
            }
            s.push((
                c.openness.features,
                ctx.clone(),
                m.precision() > 0.5,
                m.predicted_px as f32,
            ));
        }
    }
    s
}

/// Edge P/R/F1 on `set` when a reliable candidate is reported at `score >= t`.
fn evaluate(
    set: &[ImageCands],
    score: &dyn Fn(&UnprotectedEdge, &[f32]) -> f32,
    t: f32,
) -> (f64, f64, f64) {
    let mut total = SegmentMatch::default();
    for im in set {
        let rep: Vec<[Point; 2]> = im
            .cands
            .iter()
            .filter(|(c, ctx)| !c.openness.reliable || score(c, ctx) >= t)
            .map(|(c, _)| c.span.segment)
            .collect();
        total += match_segments_with(&rep, &im.truth, &im.dont_care, im.tol);
    }
    let (p, r) = (total.precision(), total.recall());
    let f = if p + r > 0.0 {
        2.0 * p * r / (p + r)
    } else {
        0.0
    };
    (p, r, f)
}

/// The threshold of best F1 on `set` among the scores' quantiles.
fn best_threshold(set: &[ImageCands], score: &dyn Fn(&UnprotectedEdge, &[f32]) -> f32) -> f32 {
    let mut s: Vec<f32> = set
        .iter()
        .flat_map(|im| im.cands.iter().map(|(c, ctx)| score(c, ctx)))
        .collect();
    s.sort_by(f32::total_cmp);
    let mut best = (f64::MIN, 0.5f32);
    for q in 0..=40 {
        let t = s
            .get(q * s.len().saturating_sub(1) / 40)
            .copied()
            .unwrap_or(0.5);
        let f = evaluate(set, score, t).2;
        if f > best.0 {
            best = (f, t);
        }
    }
    best.1
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: edge_clf_eval MODEL TRAIN.json TEST.json [cascade|svm]".into());
    }
    let path = PathBuf::from(&args[0]);
    let model = Model::load(&path)?;
    let kind = match args.get(3).map(String::as_str) {
        Some("svm") => DetectorKind::Svm,
        _ => DetectorKind::Cascade,
    };
    let train = collect(&model, kind, &path, &args[1])?;
    let test = collect(&model, kind, &path, &args[2])?;
    let sm = samples(&train);
    let n_open = sm.iter().filter(|s| s.2).count();
    println!(
        "{} training samples ({n_open} open), {} test images",
        sm.len(),
        test.len()
    );
    let report = |name: &str, score: &dyn Fn(&UnprotectedEdge, &[f32]) -> f32, t: f32| {
        let (p, r, f) = evaluate(&test, score, t);
        let (tp, tr, tf) = evaluate(&train, score, t);
        println!("{name:40} test P {p:.3} R {r:.3} F1 {f:.3} | train P {tp:.3} R {tr:.3} F1 {tf:.3} (t {t:.3})");
    };
    // The model's own classifier at its threshold.
    let own = model.spacing.as_ref().ok_or("no spacing")?.openness.clone();
    report(
        "the model's classifier",
        &|c, _| own.p_open(&c.openness.features),
        own.threshold,
    );
    // Logistic refitted here, threshold of best training F1.
    let weighted: Vec<(EdgeFeatures, bool, f32)> = sm.iter().map(|s| (s.0, s.2, s.3)).collect();
    // Without the model's trees, which would otherwise decide (a copy of `own`).
    let linear_only = railwatch_spacing::OpennessModel {
        trees: None,
        ..own.clone()
    };
    let lr = fit_openness_weighted(&linear_only, &weighted, 1.0);
    let lr_score = |c: &UnprotectedEdge, _: &[f32]| lr.p_open(&c.openness.features);
    report(
        "logistic refitted",
        &lr_score,
        best_threshold(&train, &lr_score),
    );
    // Gradient-boosted trees, on the band features and with the context.
    let rows_ctx: Vec<Vec<f32>> = sm
        .iter()
        .map(|s| {
            s.0.to_array()
                .iter()
                .copied()
                .chain(s.1.iter().copied())
                .collect()
        })
        .collect();
    let labels: Vec<bool> = sm.iter().map(|s| s.2).collect();
    for (trees, depth) in [(50, 2), (100, 3)] {
        let cfg = GbtConfig {
            trees,
            depth,
            ..GbtConfig::default()
        };
        // The band trees as `railwatch train` fits them.
        let band: Vec<(EdgeFeatures, bool)> = sm.iter().map(|s| (s.0, s.2)).collect();
        let g = railwatch_spacing::fit_openness_trees(&linear_only, &band, &cfg);
        let gs = |c: &UnprotectedEdge, _: &[f32]| g.p_open(&c.openness.features);
        report(
            &format!("trees {trees}x{depth}, band"),
            &gs,
            best_threshold(&train, &gs),
        );
        let g2 = Gbt::fit(&rows_ctx, &labels, &cfg);
        let gs2 = |c: &UnprotectedEdge, ctx: &[f32]| {
            let x: Vec<f32> = c
                .openness
                .features
                .to_array()
                .iter()
                .copied()
                .chain(ctx.iter().copied())
                .collect();
            g2.predict(&x)
        };
        report(
            &format!("trees {trees}x{depth}, band + context"),
            &gs2,
            best_threshold(&train, &gs2),
        );
    }
    Ok(())
}
