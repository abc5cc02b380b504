//! The floor filter against a real detector's output (not random decoys).
//!
//! `cargo run --release -p railwatch-floors --example det_filter_eval -- TRAIN.json TEST.json DETECTIONS.json [MIN_SCORE]`
//!
//! `TRAIN.json` / `TEST.json`: COCO files of labelled images (the images beside
//! them, `file_name` relative to the file's folder); `DETECTIONS.json`: a COCO
//! results list (`image_id`, `bbox`, `score`) of a detector on the test images.
//! Detections with a score below `MIN_SCORE` (default: none dropped) are ignored.
//!
//! 1. The tolerance is fitted ([`fit_tolerance`]) on the floors found in the
//!    train images and their labelled posts (no detector output needed there).
//! 2. Test detections are matched to labelled posts (greedy by score, IoU >= 0.5);
//!    a detection matching only a don't-care box is left out; the rest are false
//!    positives.
//! 3. Reported: the share of true and of false positives the filter drops, with the
//!    fitted tolerance and with the default one.
//!
//! It judges the tolerance alone: the filter's row rule ([`railwatch_floors::filter::in_row`],
//! which keeps detections in a row off every floor line) is not applied. It does
//! not run the detector.

use std::path::{Path, PathBuf};

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_core::{BBox, Dataset, FloorLine};
use railwatch_floors::{analyze, fit_tolerance, nearest_floor, FloorParams, FloorTolerance};

const MATCH_IOU: f32 = 0.5;

type Error = Box<dyn std::error::Error>;

/// A false positive overlapping a labelled post at least this much (IoU) is a
/// poorly placed box on that post: it stands on the post's floor, so no floor
/// filter can remove it; reported apart.
const OVERLAP_IOU: f32 = 0.2;

/// Floors, true-positive, false-positive boxes away from posts and false
/// positives overlapping a post of one test image.
type Judged = (Vec<FloorLine>, Vec<BBox>, Vec<BBox>, Vec<BBox>);

#[derive(serde::Deserialize)]
struct Det {
    image_id: u64,
    bbox: [f32; 4],
    score: f32,
}

fn load_dataset(path: &Path) -> Result<Dataset, Box<dyn std::error::Error>> {
    let mut ds: Dataset = serde_json::from_str(&std::fs::read_to_string(path)?)?;
    ds.root = path.parent().map_or_else(PathBuf::new, Path::to_path_buf);
    Ok(ds)
}

/// Floors of every image of `ds`, by image id.
fn floors_of(ds: &Dataset, params: &FloorParams) -> Result<Vec<(u64, Vec<FloorLine>)>, Error> {
    let mut out = Vec::new();
    for rec in &ds.images {
        let img = load_rgb(&ds.image_path(rec), &DecodeLimits::default())?;
        let a = analyze(&img, params, None)?;
        out.push((rec.id, a.floors));
    }
    Ok(out)
}

/// Splits the detections of one image into (true positives, false positives).
fn split_tp_fp(
    dets: &[&Det],
    posts: &[BBox],
    ignored: &[BBox],
) -> (Vec<BBox>, Vec<BBox>, Vec<BBox>) {
    let mut order: Vec<&&Det> = dets.iter().collect();
    order.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut used = vec![false; posts.len()];
    let (mut tp, mut fp, mut fp_on_post) = (Vec::new(), Vec::new(), Vec::new());
    for d in order {
        let b = BBox::new(d.bbox[0], d.bbox[1], d.bbox[2], d.bbox[3]);
        let best = (0..posts.len())
            .filter(|&j| !used[j])
            .map(|j| (j, posts[j].iou(&b)))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match best {
            Some((j, iou)) if iou >= MATCH_IOU => {
                used[j] = true;
                tp.push(b);
            }
            _ if ignored.iter().any(|g| g.iou(&b) >= MATCH_IOU) => {}
            _ if posts.iter().any(|g| g.iou(&b) >= OVERLAP_IOU) => fp_on_post.push(b),
            _ => fp.push(b),
        }
    }
    (tp, fp, fp_on_post)
}

fn report(name: &str, tol: &FloorTolerance, per_image: &[Judged]) {
    let dropped = |pick: &dyn Fn(&Judged) -> &Vec<BBox>| {
        let (mut d, mut n) = (0usize, 0usize);
        for s in per_image {
            for b in pick(s) {
                n += 1;
                d += usize::from(!tol.stands_on(b, &s.0));
            }
        }
        (d, n)
    };
    let (dt, nt) = dropped(&|s| &s.1);
    let (df, nf) = dropped(&|s| &s.2);
    let (dp, np) = dropped(&|s| &s.3);
    let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
    println!(
        "{name}: k = {:.3}, c = {:.1}: true positives dropped {dt}/{nt} = {:.1}%; false positives dropped {} / {} = {:.1}% (away from posts {df}/{nf} = {:.1}%, overlapping a post (IoU >= {OVERLAP_IOU}) {dp}/{np} = {:.1}%)",
        tol.k,
        tol.c,
        pct(dt, nt),
        df + dp,
        nf + np,
        pct(df + dp, nf + np),
        pct(df, nf),
        pct(dp, np),
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err(
            "usage: det_filter_eval TRAIN.json TEST.json DETECTIONS.json [MIN_SCORE]".into(),
        );
    }
    let min_score: f32 = args
        .get(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or(f32::NEG_INFINITY);
    let params: FloorParams = std::env::var("FLOOR_PARAMS")
        .ok()
        .and_then(|j| serde_json::from_str(&j).ok())
        .unwrap_or_default();
    let train = load_dataset(Path::new(&args[0]))?;
    let test = load_dataset(Path::new(&args[1]))?;
    let dets: Vec<Det> = serde_json::from_str(&std::fs::read_to_string(&args[2])?)?;

    let samples: Vec<(Vec<FloorLine>, Vec<BBox>)> = floors_of(&train, &params)?
        .into_iter()
        .map(|(id, f)| (f, train.boxes_of(id).0))
        .collect();
    let fitted = fit_tolerance(&samples);

    let mut per_image = Vec::new();
    for (id, floors) in floors_of(&test, &params)? {
        let (posts, ignored) = test.boxes_of(id);
        let mine: Vec<&Det> = dets
            .iter()
            .filter(|d| d.image_id == id && d.score >= min_score)
            .collect();
        let (tp, fp, fp_on_post) = split_tp_fp(&mine, &posts, &ignored);
        per_image.push((floors, tp, fp, fp_on_post));
    }
    let n_floors: usize = per_image.iter().map(|s| s.0.len()).sum();
    println!(
        "{} train images ({} posts), {} test images, {:.1} floors per test image, detections with score >= {min_score}",
        samples.len(),
        samples.iter().map(|s| s.1.len()).sum::<usize>(),
        per_image.len(),
        n_floors as f64 / per_image.len().max(1) as f64
    );
    let q = |v: &mut Vec<f32>| {
        v.sort_by(f32::total_cmp);
        let at = |x: f32| {
            v.get(((x * v.len() as f32) as usize).min(v.len().saturating_sub(1)))
                .copied()
                .unwrap_or(f32::NAN)
        };
        format!(
            "{:.2} / {:.2} / {:.2} / {:.2} / {:.2}",
            at(0.25),
            at(0.5),
            at(0.75),
            at(0.9),
            at(0.98)
        )
    };
    let ratio = |f: &[FloorLine], b: &BBox| nearest_floor(b, f).map(|(_, d)| d / b.h.max(1.0));
    let mut r_train: Vec<f32> = samples
        .iter()
        .flat_map(|(f, p)| p.iter().filter_map(|b| ratio(f, b)))
        .collect();
    let mut r_tp: Vec<f32> = per_image
        .iter()
        .flat_map(|(f, p, _, _)| p.iter().filter_map(|b| ratio(f, b)))
        .collect();
    let mut r_fp: Vec<f32> = per_image
        .iter()
        .flat_map(|(f, _, p, _)| p.iter().filter_map(|b| ratio(f, b)))
        .collect();
    println!("distance to the nearest floor / box height, quantiles 25/50/75/90/98 %: train posts {}; test TPs {}; test FPs away from posts {}", q(&mut r_train), q(&mut r_tp), q(&mut r_fp));
    report("fitted on train posts", &fitted, &per_image);
    report("default tolerance", &params.tolerance, &per_image);
    Ok(())
}
