//! Exact vs approximated feature pyramids on real frames: the energy law's
//! exponent, the approximation error, and the SVM detector stage's time and
//! strict F1.
//!
//! ```sh
//! # fit LAMBDA_DOWN / LAMBDA_UP and print per-level errors (first N frames of a folder)
//! cargo run --release -p railwatch-detect --example pyramid_speed -- fit m.json d1080/images 40
//! # detector stage (streamed levels, one thread) and strict F1 at IoU 0.5, for approx_levels 0 and 3
//! RAYON_NUM_THREADS=1 cargo run --release -p railwatch-detect --example pyramid_speed -- \
//!     eval m.json d1080/test.json 0,3
//! # single-thread times of the pyramid's parts / of the scoring, on one frame
//! cargo run --release -p railwatch-detect --example pyramid_speed -- parts m.json d1080/images/test_000000.jpg
//! ```
//!
//! `eval` runs the model's SVM detector the way `Detector::detect` does
//! (levels built one at a time, NMS at the end) but through
//! [`FeaturePyramid::for_each_level`], so that `approx_levels` applies; the
//! exact setting gives the same detections as `Detector::detect`.
//! It measures nothing else of the pipeline (no floors or spacing stage).

use std::path::Path;
use std::time::Instant;

use railwatch_core::Detection;
use railwatch_data::eval::{evaluate, ImageEval};
use railwatch_data::{coco, LoadOptions};
use railwatch_detect::pyramid::{approximate_level_with, FeaturePyramid};
use railwatch_detect::{nms, Detector, HogParams, SvmDetector};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| -> std::path::PathBuf {
        Path::new(args.get(i).map_or(default, String::as_str)).to_path_buf()
    };
    let frame = "d1080/images/test_000000.jpg";
    match args.first().map(String::as_str) {
        Some("fit") => fit(
            &arg(1, "m.json"),
            &arg(2, "d1080/images"),
            args.get(3).and_then(|a| a.parse().ok()).unwrap_or(40),
        ),
        Some("parts") => parts(&arg(1, "m.json"), &arg(2, frame)),
        Some("corr") => corr(&arg(1, "m.json"), &arg(2, frame)),
        Some("ablate") => ablate(&arg(1, "m.json"), &arg(2, "d1080/test.json")),
        Some("eval") => eval(
            &arg(1, "m.json"),
            &arg(2, "d1080/test.json"),
            args.get(3).map_or("0,3", String::as_str),
            args.get(4).and_then(|a| a.parse().ok()).unwrap_or(2),
        ),
        _ => eprintln!(
            "usage: pyramid_speed fit MODEL DIR [N] | eval MODEL TEST.json [A,B,..] [REPS] \
             | ablate MODEL TEST.json | parts MODEL IMAGE | corr MODEL IMAGE"
        ),
    }
}

fn load_svm(path: &Path) -> SvmDetector {
    let text = std::fs::read_to_string(path).expect("model file");
    let v: serde_json::Value = serde_json::from_str(&text).expect("model JSON");
    serde_json::from_value(v["svm"].clone()).expect("svm field")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

fn fit(model: &Path, dir: &Path, n: usize) {
    let hog = HogParams {
        cell: 4,
        ..HogParams::default()
    };
    let cfg = load_svm(model).pyramid;
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .expect("image folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg" || x == "png"))
        .collect();
    files.sort();
    files.truncate(n);
    // (log q, log(exact energy / approximated energy)) per level pair.
    let mut pairs = Vec::new();
    // Relative L1 error of the normalised blocks per level index.
    let mut errs: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
    for f in &files {
        let img = image::open(f).expect("image").to_rgb8();
        let (w, h) = img.dimensions();
        let scales = FeaturePyramid::scales_for(w, h, &hog, &cfg);
        let exact: Vec<_> = scales
            .iter()
            .map(|&s| FeaturePyramid::level(&img, &hog, s).expect("level"))
            .collect();
        for i in 0..scales.len() {
            // Source: the nearest exact level of `approx_levels = 3` (every 4th).
            let j = i / 4 * 4;
            if j == i {
                continue;
            }
            let (src, sx, sy, s) = (
                &exact[j].grid,
                exact[j].scale_x,
                exact[j].scale_y,
                scales[i],
            );
            let a = approximate_level_with(src, sx, sy, w, h, &hog, s, 0.0);
            let e = &exact[i];
            let ea: f64 = e.grid.cell_histograms().iter().map(|&v| v as f64).sum();
            let aa: f64 = a.grid.cell_histograms().iter().map(|&v| v as f64).sum();
            let q = ((sx * sy) as f64).sqrt() / s as f64;
            pairs.push((q.ln(), (ea / aa).ln()));
            let num: f64 = e
                .grid
                .blocks()
                .iter()
                .zip(a.grid.blocks())
                .map(|(x, y)| (x - y).abs() as f64)
                .sum();
            let den: f64 = e.grid.blocks().iter().map(|&x| x as f64).sum();
            errs.entry(i).or_default().push(num / den);
        }
    }
    // Least squares through the origin: log ratio = lambda * log q.
    let lam = |v: &[(f64, f64)]| {
        let sxy: f64 = v.iter().map(|p| p.0 * p.1).sum();
        let sxx: f64 = v.iter().map(|p| p.0 * p.0).sum();
        sxy / sxx
    };
    println!("{} frames", files.len());
    println!("LAMBDA = {:.4} ({} level pairs)", lam(&pairs), pairs.len());
    for (i, v) in errs {
        println!(
            "level {i} (scale {:.3}) from level {}: median relative L1 block error {:.3}",
            cfg.scales()[i],
            i / 4 * 4,
            median(v)
        );
    }
}

fn eval(model: &Path, test: &Path, approx: &str, reps: usize) {
    let svm = load_svm(model);
    let loaded = coco::load(test, &LoadOptions::default()).expect("test set");
    let ds = loaded.dataset;
    let imgs: Vec<_> = ds
        .images
        .iter()
        .map(|r| image::open(ds.image_path(r)).expect("image").to_rgb8())
        .collect();
    let settings: Vec<usize> = approx.split(',').filter_map(|a| a.parse().ok()).collect();
    // Interleave settings per rep so that load changes hit them alike.
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); settings.len()];
    let mut pyr_times: Vec<Vec<f64>> = vec![Vec::new(); settings.len()];
    let mut dets: Vec<Vec<Vec<Detection>>> = vec![Vec::new(); settings.len()];
    for rep in 0..reps {
        for (k, &a) in settings.iter().enumerate() {
            let mut det = svm.clone();
            det.pyramid.approx_levels = a;
            for img in &imgs {
                let t = Instant::now();
                let mut cands = Vec::new();
                FeaturePyramid::for_each_level(img, det.hog(), det.pyramid_config(), |l| {
                    cands.extend(det.level_detections(l))
                });
                let d = nms(cands, det.nms_config());
                times[k].push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                FeaturePyramid::for_each_level(img, det.hog(), det.pyramid_config(), |l| {
                    std::hint::black_box(l);
                });
                pyr_times[k].push(t.elapsed().as_secs_f64() * 1e3);
                if rep == 0 {
                    dets[k].push(d);
                }
            }
        }
    }
    // The exact setting must reproduce Detector::detect.
    if let Some(k) = settings.iter().position(|&a| a == 0) {
        let same = imgs
            .iter()
            .zip(&dets[k])
            .all(|(img, d)| &svm.detect(img) == d);
        println!("approx_levels 0 equals Detector::detect: {same}");
    }
    println!(
        "{} frames x {reps} reps, threads {}",
        imgs.len(),
        rayon::current_num_threads()
    );
    println!("| approx_levels | stage median ms | pyramid only ms | P | R | strict F1 | dets |");
    println!("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for (k, &a) in settings.iter().enumerate() {
        let (p, r, f1) = strict_f1(&ds, &dets[k]);
        let n: usize = dets[k].iter().map(Vec::len).sum();
        println!(
            "| {a} | {:.1} | {:.1} | {:.3} | {:.3} | {:.3} | {n} |",
            median(times[k].clone()),
            median(pyr_times[k].clone()),
            p,
            r,
            f1
        );
    }
}

/// Fastest of three runs of `f`, in ms.
fn best_ms(f: &mut dyn FnMut()) -> f64 {
    (0..3)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::MAX, f64::min)
}

/// Single-thread times of the pieces of an approximated pyramid of one frame.
fn parts(model: &Path, frame: &Path) {
    let svm = load_svm(model);
    let img = image::open(frame).expect("image").to_rgb8();
    let (w, h) = img.dimensions();
    let hog = *svm.hog();
    for s in FeaturePyramid::scales_for(w, h, &hog, &svm.pyramid) {
        let ms = best_ms(&mut || {
            std::hint::black_box(FeaturePyramid::level(&img, &hog, s));
        });
        let (lw, lh) = ((w as f32 * s).round() as u32, (h as f32 * s).round() as u32);
        let rs = best_ms(&mut || {
            std::hint::black_box(railwatch_detect::pyramid::resize_rgb(&img, lw, lh).ok());
        });
        println!("exact level {s:.3}: {ms:.1} ms, of which the resize alone {rs:.1} ms");
    }
    let top = FeaturePyramid::level(&img, &hog, svm.pyramid.max_scale).expect("level");
    let next = svm.pyramid.scales()[1];
    let ms = best_ms(&mut || {
        std::hint::black_box(approximate_level_with(
            &top.grid,
            top.scale_x,
            top.scale_y,
            w,
            h,
            &hog,
            next,
            0.57,
        ));
    });
    println!("approximate level {next:.3} from the top level: {ms:.1} ms");
}

/// Single-thread times of scoring the levels of one frame: the planar
/// transpose, the full score map, the score map with early rejection and
/// the level's candidates.
fn corr(model: &Path, frame: &Path) {
    use railwatch_detect::template::PlanarGrid;
    let svm = load_svm(model);
    let img = image::open(frame).expect("image").to_rgb8();
    let mut tot = [0f64; 4];
    FeaturePyramid::for_each_level(&img, svm.hog(), &svm.pyramid, |l| {
        let t = [
            best_ms(&mut || {
                std::hint::black_box(PlanarGrid::new(&l.grid));
            }),
            best_ms(&mut || {
                std::hint::black_box(svm.score_map(&l.grid));
            }),
            best_ms(&mut || {
                if let Some(e) = &svm.early {
                    std::hint::black_box(svm.score_map_early(&l.grid, e));
                }
            }),
            best_ms(&mut || {
                std::hint::black_box(svm.level_detections(l));
            }),
        ];
        println!(
            "level {:.3}: planar {:.1} ms, full map {:.1} ms, early map {:.1} ms, candidates {:.1} ms",
            l.scale, t[0], t[1], t[2], t[3]
        );
        for k in 0..4 {
            tot[k] += t[k];
        }
    });
    println!(
        "total: planar {:.1} ms, full map {:.1} ms, early map {:.1} ms, candidates {:.1} ms",
        tot[0], tot[1], tot[2], tot[3]
    );
}

/// Strict F1 at IoU 0.5 of per-image detections against the data set.
fn strict_f1(ds: &railwatch_core::Dataset, dets: &[Vec<Detection>]) -> (f64, f64, f64) {
    let cat = ds
        .categories
        .iter()
        .find(|c| c.name == "guardrail_post")
        .map(|c| c.id);
    let evals: Vec<ImageEval> = ds
        .images
        .iter()
        .zip(dets)
        .map(|(r, d)| {
            let mut e = ImageEval::default();
            for an in ds.annotations.iter().filter(|an| an.image_id == r.id) {
                if Some(an.category_id) != cat {
                    continue;
                }
                if an.is_ignored() {
                    e.ignored.push(an.bbox);
                } else {
                    e.gt.push(an.bbox);
                }
            }
            e.dets = d.iter().map(|x| (x.bbox, x.score)).collect();
            e
        })
        .collect();
    let m = evaluate(&evals, 0.5);
    (m.strict.precision, m.strict.recall, m.strict.f1)
}

/// Strict F1 when one level at a time is approximated from the exact level
/// above it (all others exact): which levels the approximation hurts.
fn ablate(model: &Path, test: &Path) {
    let svm = load_svm(model);
    let ds = coco::load(test, &LoadOptions::default())
        .expect("test set")
        .dataset;
    let imgs: Vec<_> = ds
        .images
        .iter()
        .map(|r| image::open(ds.image_path(r)).expect("image").to_rgb8())
        .collect();
    let hog = *svm.hog();
    // Per image, the exact levels' candidates and the levels themselves.
    let exact: Vec<Vec<_>> = imgs
        .iter()
        .map(|img| {
            let (w, h) = img.dimensions();
            FeaturePyramid::scales_for(w, h, &hog, &svm.pyramid)
                .iter()
                .map(|&s| FeaturePyramid::level(img, &hog, s).expect("level"))
                .collect()
        })
        .collect();
    let cands: Vec<Vec<Vec<Detection>>> = exact
        .iter()
        .map(|ls| ls.iter().map(|l| svm.level_detections(l)).collect())
        .collect();
    let all = |skip: Option<(usize, &[Vec<Detection>])>| -> Vec<Vec<Detection>> {
        cands
            .iter()
            .enumerate()
            .map(|(n, per)| {
                let mut c = Vec::new();
                for (i, d) in per.iter().enumerate() {
                    match skip {
                        Some((k, alt)) if k == i => c.extend(alt[n].iter().cloned()),
                        _ => c.extend(d.iter().cloned()),
                    }
                }
                nms(c, svm.nms_config())
            })
            .collect()
    };
    let (p, r, f) = strict_f1(&ds, &all(None));
    println!("all exact: P {p:.3} R {r:.3} F1 {f:.3}");
    for i in 1..exact[0].len() {
        let alt: Vec<Vec<Detection>> = imgs
            .iter()
            .zip(&exact)
            .map(|(img, ls)| {
                let (w, h) = img.dimensions();
                let src = &ls[i - 1];
                let a = railwatch_detect::pyramid::approximate_level(
                    &src.grid,
                    src.scale_x,
                    src.scale_y,
                    w,
                    h,
                    &hog,
                    ls[i].scale,
                );
                svm.level_detections(&a)
            })
            .collect();
        let n_exact: usize = cands.iter().map(|c| c[i].len()).sum();
        let n_alt: usize = alt.iter().map(Vec::len).sum();
        let (p, r, f) = strict_f1(&ds, &all(Some((i, &alt))));
        println!(
            "level {i} ({:.3}) approximated from level {}: P {p:.3} R {r:.3} F1 {f:.3}; level candidates {n_exact} exact, {n_alt} approximated",
            exact[0][i].scale,
            i - 1
        );
    }
}
