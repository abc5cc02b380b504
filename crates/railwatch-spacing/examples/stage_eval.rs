//! Measures the spacing stage of a trained model on a labelled data set without
//! re-running the detectors each time: table 7's rows, missing-post precision and
//! recall, what the stage removes, and how long it takes.
//!
//! ```text
//! # once per model and data set: detections and floors of every image, cached
//! stage_eval cache MODEL.json DATA.json CACHE.json
//! # the stage rows with the model's spacing model, or with one refitted from the
//! # training set's cache by this build's `fit_spacing_with`
//! stage_eval eval MODEL.json TEST.json TEST_CACHE.json [TRAIN.json TRAIN_CACHE.json]
//! ```
//!
//! The rows are computed by `railwatch::evaluation::score_stages`, the code behind
//! `railwatch eval`, from inspections assembled exactly as the pipeline does
//! (detector, floor filter, `spacing_stage::run`), so they equal `railwatch eval`
//! when the cache was made with the same model and floors code.
//!
//! The cache holds every candidate a detector's second stage scored; they are
//! split at the detector's threshold into detections and the reserve the
//! spacing stage recovers missed posts from. `STAGE_EVAL_RECOVER=none,0.5,1`
//! adds rows with the recover score that far below the threshold,
//! `STAGE_EVAL_DELTA=D` moves the split D below the threshold (training and test).

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use railwatch::core::image_io::{self, DecodeLimits};
use railwatch::core::{
    BBox, Dataset, Detection, DetectorKind, Inspection, NoProgress, Removed, Stage,
};
use railwatch::data::coco;
use railwatch::floors::FloorAnalysis;
use railwatch::model::Model;
use railwatch::spacing_stage;

/// Detections and floors of one image.
#[derive(Serialize, Deserialize)]
struct Cached {
    image_id: u64,
    analysis: FloorAnalysis,
    /// Raw detections per detector: every candidate its second stage scored,
    /// when it has one (split at its threshold on reading).
    dets: Vec<(DetectorKind, Vec<Detection>)>,
}

fn load_data(path: &Path) -> Result<Dataset, Box<dyn std::error::Error>> {
    let opts = coco::LoadOptions {
        images_dir: None,
        check_files: true,
    };
    Ok(coco::load(path, &opts)?.dataset)
}

fn kinds(model: &Model) -> Vec<DetectorKind> {
    let mut k = Vec::new();
    if model.cascade.is_some() {
        k.push(DetectorKind::Cascade);
    }
    if model.svm.is_some() {
        k.push(DetectorKind::Svm);
    }
    k
}

fn cache(model_path: &Path, data: &Path, out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let model = Model::load(model_path)?;
    let ds = load_data(data)?;
    let limits = DecodeLimits::default();
    let ks = kinds(&model);
    let cached: Vec<Cached> = ds
        .images
        .par_iter()
        .map(|rec| {
            let img = image_io::load_rgb(&ds.image_path(rec), &limits)
                .map_err(|e| format!("{}: {e}", rec.id))?;
            let mut analysis = railwatch::floors::analyze(&img, &model.floors, None)
                .map_err(|e| format!("{}: {e}", rec.id))?;
            analysis.segments.clear();
            let dets = ks
                .iter()
                .map(|&k| {
                    let d = match model.candidate_detector(k) {
                        Some(all) => all.detect(&img),
                        None => model
                            .detector(k, model_path)
                            .map(|d| d.detect(&img))
                            .unwrap_or_default(),
                    };
                    (k, d)
                })
                .collect();
            Ok(Cached {
                image_id: rec.id,
                analysis,
                dets,
            })
        })
        .collect::<Result<_, String>>()?;
    std::fs::write(out, serde_json::to_string(&cached)?)?;
    eprintln!("{} images cached to {}", cached.len(), out.display());
    Ok(())
}

/// The detections at `k`'s threshold and the reserve below it.
fn split(model: &Model, k: DetectorKind, all: Vec<Detection>) -> (Vec<Detection>, Vec<Detection>) {
    // STAGE_EVAL_DELTA=D: detections from D below the threshold (an experiment).
    let delta: f32 = std::env::var("STAGE_EVAL_DELTA")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let t = model
        .detector(k, Path::new("model"))
        .map_or(f32::MIN, |d| d.threshold());
    spacing_stage::split_reserve(all, t - delta)
}

fn read_cache(path: &Path) -> Result<Vec<Cached>, Box<dyn std::error::Error>> {
    Ok(serde_json::from_str(&std::fs::read_to_string(path)?)?)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn eval(args: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    let model_path = Path::new(&args[0]);
    let mut model = Model::load(model_path)?;
    let ds = load_data(Path::new(&args[1]))?;
    let test = read_cache(Path::new(&args[2]))?;
    let mut train_cases = None;
    if args.len() >= 5 {
        let train_ds = load_data(Path::new(&args[3]))?;
        let train = read_cache(Path::new(&args[4]))?;
        let limits = DecodeLimits::default();
        let (images, fails) = railwatch::training::load_labelled(&train_ds, &limits, &NoProgress);
        if !fails.is_empty() {
            return Err(format!("{} training images failed to load", fails.len()).into());
        }
        let by_id = |id: u64| train.iter().find(|c| c.image_id == id);
        let analyses: Vec<FloorAnalysis> = images
            .iter()
            .map(|li| by_id(li.image_id).map(|c| c.analysis.clone()))
            .collect::<Option<_>>()
            .ok_or("training cache does not cover the training set")?;
        let mut runs: Vec<spacing_stage::DetectorRun> = Vec::new();
        for k in kinds(&model) {
            let (dets, reserve): (Vec<_>, Vec<_>) = images
                .iter()
                .map(|li| {
                    let all = by_id(li.image_id)
                        .and_then(|c| c.dets.iter().find(|(kk, _)| *kk == k))
                        .map(|(_, d)| d.clone())
                        .unwrap_or_default();
                    split(&model, k, all)
                })
                .unzip();
            let threshold = model
                .detector(k, model_path)
                .map_or(f32::MIN, |d| d.threshold());
            runs.push(spacing_stage::DetectorRun {
                kind: k,
                threshold,
                dets,
                reserve,
            });
        }
        struct Print;
        impl railwatch::core::Progress for Print {
            fn message(&self, m: &str) {
                eprintln!("  {m}");
            }
        }
        model.spacing = Some(spacing_stage::fit_spacing_with(
            &train_ds, &images, &analyses, &model, &runs, None, &Print,
        )?);
        let tol = model.floors.tolerance;
        train_cases = Some(
            runs.iter()
                .map(|r| {
                    (
                        r.kind,
                        spacing_stage::tune_cases(&images, &analyses, &r.dets, &tol),
                    )
                })
                .collect::<Vec<_>>(),
        );
        eprintln!("spacing model refitted");
    }
    let base = model.spacing.clone().ok_or("model has no spacing model")?;
    let mut variants: Vec<(String, railwatch::spacing::SpacingModel)> =
        vec![("as fitted".to_string(), base.clone())];
    // STAGE_EVAL_TOLS=0,0.002: re-tune with these F1 tolerances (needs the training cache).
    if let (Ok(tols), Some(tc)) = (std::env::var("STAGE_EVAL_TOLS"), &train_cases) {
        for tol in tols.split(',').filter_map(|t| t.parse::<f64>().ok()) {
            let mut m = base.clone();
            let grid = railwatch::spacing::DetectorGrid {
                f1_tolerance: tol,
                ..Default::default()
            };
            for (k, (cases, outside)) in tc {
                let (t, sc) = railwatch::spacing::tune_detector(&m, *k, cases, outside, &grid);
                eprintln!("  tol {tol}: {k} {t:?} training F1 {:.3}", sc.f1);
                m.set_tuning(t);
            }
            variants.push((format!("tolerance {tol}"), m));
        }
    }
    // STAGE_EVAL_RECOVER=0,0.5,1: recover scores this far below each detector's
    // threshold instead of the tuned one ("none": no recovery).
    if let Ok(offs) = std::env::var("STAGE_EVAL_RECOVER") {
        for o in offs.split(',') {
            let mut m = base.clone();
            for k in kinds(&model) {
                let thr = model.detector(k, model_path)?.threshold();
                let t = railwatch::spacing::DetectorTuning {
                    recover_score: o.parse::<f32>().ok().map(|o| thr - o),
                    ..m.tuning_for(k)
                };
                m.set_tuning(t);
            }
            variants.push((format!("recover {o} below the threshold"), m));
        }
    }
    for (name, spacing) in &variants {
        println!("-- {name}");
        eval_with(&model, spacing, &ds, &test)?;
    }
    Ok(())
}

fn eval_with(
    model: &Model,
    spacing: &railwatch::spacing::SpacingModel,
    ds: &Dataset,
    test: &[Cached],
) -> Result<(), Box<dyn std::error::Error>> {
    let limits = DecodeLimits::default();
    let tol = model.floors.tolerance;
    let gt_evals = railwatch::data::eval::images_for_eval(ds, &[])?;
    for k in kinds(model) {
        let mut inspected: Vec<(usize, Inspection)> = Vec::new();
        let mut times = Vec::new();
        let (mut rm_tp, mut rm_fp) = (0usize, 0usize);
        for (i, rec) in ds.images.iter().enumerate() {
            let Some(c) = test.iter().find(|c| c.image_id == rec.id) else {
                return Err(format!("image {} not in the cache", rec.id).into());
            };
            let img = image_io::load_rgb(&ds.image_path(rec), &limits)?;
            let (raw, reserve) = split(
                model,
                k,
                c.dets
                    .iter()
                    .find(|(kk, _)| *kk == k)
                    .map(|(_, d)| d.clone())
                    .unwrap_or_default(),
            );
            let floors = &c.analysis.floors;
            let vp = spacing_stage::horizontal_vp(&c.analysis);
            let (kept, removed) = railwatch::floors::floor_filter(raw, floors, &tol);
            let mut insp = Inspection {
                floors: floors.clone(),
                ..Default::default()
            };
            insp.removed.extend(removed.into_iter().map(|d| Removed {
                detection: d,
                removed_by: Stage::Floors,
            }));
            let t = Instant::now();
            let out = spacing_stage::run(spacing, &img, floors, vp.as_ref(), &kept, &reserve, &tol);
            times.push(t.elapsed().as_secs_f64() * 1000.0);
            let gt: &[BBox] = gt_evals.get(i).map(|e| e.gt.as_slice()).unwrap_or(&[]);
            for (j, d) in kept.into_iter().enumerate() {
                if out.kept.binary_search(&j).is_ok() {
                    insp.detections.push(d);
                } else {
                    if gt.iter().any(|g| g.iou(&d.bbox) >= 0.5) {
                        rm_tp += 1;
                    } else {
                        rm_fp += 1;
                    }
                    insp.removed.push(Removed {
                        detection: d,
                        removed_by: Stage::Spacing,
                    });
                }
            }
            insp.recovered = out.recovered.iter().map(|d| d.bbox).collect();
            insp.detections.extend(out.recovered.iter().copied());
            insp.missing_posts = out.missing_posts;
            inspected.push((i, insp));
        }
        let refs: Vec<(usize, &Inspection)> = inspected.iter().map(|(i, x)| (*i, x)).collect();
        let rows = railwatch::evaluation::score_stages(ds, &gt_evals, &refs, k, 0.5);
        let f1: Vec<String> = rows.iter().map(|r| format!("{:.3}", r.f1)).collect();
        let last = rows.last().ok_or("no rows")?;
        println!(
            "{k:8} F1 {}  (P {:.3} R {:.3})  spacing removed {} true / {} false  missing P {:.2} R {:.2}  spacing {:.2} ms median",
            f1.join(" -> "),
            last.precision,
            last.recall,
            rm_tp,
            rm_fp,
            last.missing_precision.unwrap_or(f64::NAN),
            last.missing_recall.unwrap_or(f64::NAN),
            median(times)
        );
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("cache") if args.len() == 4 => cache(
            Path::new(&args[1]),
            Path::new(&args[2]),
            Path::new(&args[3]),
        ),
        Some("eval") if args.len() == 4 || args.len() == 6 => eval(&args[1..]),
        _ => Err("usage: stage_eval cache MODEL DATA CACHE | stage_eval eval MODEL TEST TEST_CACHE [TRAIN TRAIN_CACHE]".into()),
    }
}
