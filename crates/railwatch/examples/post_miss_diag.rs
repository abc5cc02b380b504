//! Where the cascade loses labelled posts, by post height.
//!
//! `cargo run --release -p railwatch --example post_miss_diag -- MODEL DATA.json [BINS]`
//!
//! For every labelled post of DATA (not ignored) it looks at the windows the
//! cascade scores on the image's pyramid and sorts the post into one of:
//!
//! - `found`: a reported detection has IoU >= 0.5 with it;
//! - `later`: a window with IoU >= 0.5 passed enough stages to be a candidate
//!   and a candidate of the non-maximum suppression still covers the post
//!   (IoU >= 0.5), but the second stage or the threshold dropped it;
//! - `moved`: such a window exists but suppression kept a box elsewhere;
//! - `rejected`: no window with IoU >= 0.5 gets far enough through the stages.
//!
//! Run it on the training images and on test images: a `rejected` share much
//! larger on test than on training is the cascade not generalising, not the
//! window grid missing the post. BINS are height edges in pixels (default
//! `0,30,40,60,1e9`). A second table counts the rejected posts of each bin
//! by the most stages any window covering them passed: rejections spread
//! over every stage, or piling up at a few, say different things. With
//! `MOVED=1` it also prints, for each `moved` post, how the reported box
//! nearest it is off (IoU, centre offset in post widths, height ratio,
//! foot offset in post heights): `moved` is judged by NMS on the cascade's
//! own scores, while the pipeline's NMS ranks the second stage's scores, so
//! a post may be `moved` here and simply scored below the threshold there.

use std::path::PathBuf;

use railwatch::model::Model;
use railwatch::training::load_labelled;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::NoProgress;
use railwatch_data::LoadOptions;
use railwatch_detect::nms::nms;
use railwatch_detect::pyramid::FeaturePyramid;
use railwatch_detect::Detector;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: post_miss_diag MODEL DATA.json [BINS]".into());
    }
    let model = Model::load(&PathBuf::from(&args[0]))?;
    let casc = model.cascade.as_ref().ok_or("the model has no cascade")?;
    let edges: Vec<f32> = args
        .get(2)
        .map(String::as_str)
        .unwrap_or("0,30,40,60,1e9")
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let ds = railwatch_data::format::load_any(args[1].as_ref(), None, &LoadOptions::default())?;
    let (images, failed) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    for f in &failed {
        eprintln!("skipped {}: {}", f.input, f.error);
    }
    let candidate = casc.candidate_threshold();
    // found, later, moved, rejected per bin
    let mut counts = vec![[0usize; 4]; edges.len().saturating_sub(1)];
    // Rejected posts by the most stages a covering window passed, per bin.
    let n_st = casc.cascade.stages.len();
    let mut reached = vec![vec![0usize; n_st + 1]; edges.len().saturating_sub(1)];
    for li in &images {
        let pyr = FeaturePyramid::build(&li.image, casc.hog(), casc.pyramid_config());
        let raw = casc.raw_windows(&pyr, 0.0);
        let reported = casc.detect_pyramid(&li.image, &pyr);
        let candidates = nms(
            raw.iter()
                .filter(|d| d.score >= candidate)
                .copied()
                .collect(),
            &casc.nms,
        );
        for p in &li.posts {
            let Some(bin) = edges.windows(2).position(|e| p.h >= e[0] && p.h < e[1]) else {
                continue;
            };
            let covers = |d: &railwatch_core::Detection| d.bbox.iou(p) >= 0.5;
            let kind = if reported.iter().any(covers) {
                0
            } else if raw.iter().any(|d| covers(d) && d.score >= candidate) {
                if candidates.iter().any(covers) {
                    1
                } else {
                    if std::env::var_os("MOVED").is_some() {
                        // The reported box nearest the post: how it is off.
                        if let Some(r) = reported
                            .iter()
                            .max_by(|a, b| a.bbox.iou(p).total_cmp(&b.bbox.iou(p)))
                        {
                            let dx = (r.bbox.center().x - p.center().x) / p.w.max(1.0);
                            println!(
                                "MOVED h {:.0} iou {:.2} dx/w {:+.2} h ratio {:.2} dbottom/h {:+.2}",
                                p.h,
                                r.bbox.iou(p),
                                dx,
                                r.bbox.h / p.h,
                                (r.bbox.y2() - p.y2()) / p.h
                            );
                        }
                    }
                    2
                }
            } else {
                let best = raw
                    .iter()
                    .filter(|d| covers(d))
                    .map(|d| d.score)
                    .fold(f32::NEG_INFINITY, f32::max);
                // A score's whole part is the stages passed (see `Cascade::score_of`).
                let k = if best.is_finite() {
                    (best.floor().max(0.0) as usize).min(n_st)
                } else {
                    0
                };
                reached[bin][k] += 1;
                3
            };
            counts[bin][kind] += 1;
        }
    }
    println!("| post height px | posts | found | later | moved | rejected |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: |");
    for (e, c) in edges.windows(2).zip(&counts) {
        let n: usize = c.iter().sum();
        let share = |k: usize| format!("{} ({:.0} %)", c[k], 100.0 * c[k] as f64 / n.max(1) as f64);
        let bin = if e[1] >= 1e6 {
            format!("{}+", e[0])
        } else {
            format!("{}-{}", e[0], e[1])
        };
        println!(
            "| {bin} | {n} | {} | {} | {} | {} |",
            share(0),
            share(1),
            share(2),
            share(3)
        );
    }
    println!();
    println!("rejected posts by the most stages a window covering them passed (0, 1, ...):");
    for (e, r) in edges.windows(2).zip(&reached) {
        let cells: Vec<String> = r.iter().map(|c| c.to_string()).collect();
        println!("{}-{}: {}", e[0], e[1], cells.join(" "));
    }
    Ok(())
}
