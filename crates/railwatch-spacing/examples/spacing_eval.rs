//! Compares the two gap normalisations (the paper's per-floor median vs the
//! vanishing-point rectification) and evaluates the enclosed/open classifier,
//! on synthetic labelled views from `railwatch-synth`.
//!
//! ```text
//! CARGO_TARGET_DIR=... cargo run --release -p railwatch-spacing --example spacing_eval -- [n_train] [n_test]
//! ```
//!
//! Per normalisation it prints the BIC-chosen mixture, the spread of the
//! one-module mode, and on test floors (ground-truth posts plus random false
//! positives along the line) the F1 of the DP selection after tuning on a
//! validation part of the training views, and the precision/recall of the
//! missing-post boxes against the labelled ones. Then it fits the openness
//! classifier on training floors and prints its accuracy on test floors.

use railwatch_core::dataset::{EdgeState, LabelledFloor};
use railwatch_core::rng::SplitMix64;
use railwatch_core::{BBox, Detection, DetectorKind, FloorLine, VanishingPoint};
use railwatch_spacing::gaps::median;
use railwatch_spacing::openness::{storey_post_height, OpennessModel};
use railwatch_spacing::tune::tune_with;
use railwatch_spacing::{
    evaluate, fit_openness, missing_posts, normalised_gaps, open_spans, select, EdgeFeatures,
    FloorPosts, Normalisation, SpacingConfig, SpacingModel, TuneCase,
};
use railwatch_synth::{render_sample, Sample, Split, SynthConfig};
use rayon::prelude::*;

/// One labelled floor of a view, with what the evaluation needs.
struct Floor {
    posts: FloorPosts,
    state: EdgeState,
    missing: Vec<BBox>,
    /// Openness features of the band above the whole line.
    features: EdgeFeatures,
}

/// The horizontal vanishing point of direction `d` from the record's camera (K, R).
fn vp_of(sample: &Sample, d: [f64; 3]) -> Option<VanishingPoint> {
    let cam = sample.record.extra.get("camera")?;
    let k: [[f64; 3]; 3] = serde_json::from_value(cam.get("K")?.clone()).ok()?;
    let r: [[f64; 3]; 3] = serde_json::from_value(cam.get("R")?.clone()).ok()?;
    let q: Vec<f64> = (0..3)
        .map(|i| (0..3).map(|j| r[i][j] * d[j]).sum())
        .collect();
    let h = [
        k[0][0] * q[0] + k[0][2] * q[2],
        k[1][1] * q[1] + k[1][2] * q[2],
        q[2],
    ];
    Some(VanishingPoint { h, support: 1.0 })
}

fn floors_of(sample: &Sample, om: &OpennessModel) -> Vec<Floor> {
    let Some(lf): Option<Vec<LabelledFloor>> = sample.record.floor_lines() else {
        return Vec::new();
    };
    let missing = sample.record.missing_posts().unwrap_or_default();
    let all_h: Vec<f64> = sample
        .annotations
        .iter()
        .map(|a| f64::from(a.bbox.h))
        .collect();
    let image_h = median(&all_h).unwrap_or(20.0) as f32;
    let lines: Vec<(FloorLine, u64)> = lf
        .iter()
        .map(|f| {
            (
                FloorLine::new(f.p1, f.p2, 1.0),
                f.extra.get("facade").and_then(|v| v.as_u64()).unwrap_or(0),
            )
        })
        .collect();
    lf.iter()
        .enumerate()
        .map(|(fi, f)| {
            let line = FloorLine::new(f.p1, f.p2, 1.0);
            let facade = f.extra.get("facade").and_then(|v| v.as_u64()).unwrap_or(0);
            let vp = if facade == 0 {
                vp_of(sample, [1.0, 0.0, 0.0])
            } else {
                vp_of(sample, [0.0, 0.0, 1.0])
            };
            // Every labelled post of the floor, ignored ones too: they are real posts.
            let posts: Vec<BBox> = sample
                .annotations
                .iter()
                .filter(|a| a.extra.get("floor").and_then(|v| v.as_u64()) == Some(fi as u64))
                .map(|a| a.bbox)
                .collect();
            let hs: Vec<f64> = posts.iter().map(|b| f64::from(b.h)).collect();
            // The same scale cue for every floor (enclosed floors have no posts):
            // the storey height in the image, else the floor's posts.
            let post_h = storey_post_h(&lines, fi)
                .or(median(&hs).map(|h| h as f32))
                .unwrap_or(image_h);
            let features = om.features(&sample.image, &line, post_h).0;
            let missing = missing
                .iter()
                .filter(|m| {
                    line.distance_to(m.bottom_center()) < 0.5 * m.h
                        && (0.0..=1.0).contains(&line.param_of(m.bottom_center()))
                })
                .copied()
                .collect();
            Floor {
                posts: FloorPosts { line, vp, posts },
                state: f.state,
                missing,
                features,
            }
        })
        .collect()
}

/// Post height from the image storey height, among the lines of the same facade.
fn storey_post_h(lines: &[(FloorLine, u64)], fi: usize) -> Option<f32> {
    let fac = lines[fi].1;
    let same: Vec<FloorLine> = lines
        .iter()
        .filter(|(_, f)| *f == fac)
        .map(|(l, _)| *l)
        .collect();
    let idx = lines[..fi].iter().filter(|(_, f)| *f == fac).count();
    storey_post_height(&same, idx)
}

/// GT posts (scores around 1) plus false positives along the line (scores around 0.6).
fn tune_case(f: &Floor, rng: &mut SplitMix64) -> Option<TuneCase> {
    if f.posts.posts.len() < 3 {
        return None;
    }
    let mut dets = Vec::new();
    let mut is_post = Vec::new();
    let hs: Vec<f64> = f.posts.posts.iter().map(|b| f64::from(b.h)).collect();
    let ws: Vec<f64> = f.posts.posts.iter().map(|b| f64::from(b.w)).collect();
    let (h, w) = (median(&hs)? as f32, median(&ws)? as f32);
    for b in &f.posts.posts {
        dets.push(Detection::new(
            *b,
            1.0 + 0.3 * rng.normal() as f32,
            DetectorKind::Cascade,
        ));
        is_post.push(true);
    }
    let n_fp = (f.posts.posts.len() as f64 * 0.6).round() as usize;
    for _ in 0..n_fp {
        let p = f.posts.line.point_at(rng.next_f32());
        let dy = 0.1 * h * rng.symmetric();
        dets.push(Detection::new(
            BBox::new(p.x - 0.5 * w, p.y - h + dy, w, h),
            0.6 + 0.3 * rng.normal() as f32,
            DetectorKind::Cascade,
        ));
        is_post.push(false);
    }
    Some(TuneCase {
        line: f.posts.line,
        vp: f.posts.vp,
        dets,
        is_post,
    })
}

/// The spacing selection over a floor's labelled posts (all scored alike):
/// the module it found in pixels and the posts it kept.
fn select_labelled(model: &SpacingModel, f: &Floor) -> (f32, Vec<BBox>) {
    let dets: Vec<Detection> = f
        .posts
        .posts
        .iter()
        .map(|b| Detection::new(*b, 1.0, DetectorKind::Cascade))
        .collect();
    let sel = select(model, &f.posts.line, f.posts.vp.as_ref(), &dets);
    let kept = sel.kept.iter().map(|&k| f.posts.posts[k]).collect();
    (sel.module_px, kept)
}

fn missing_pr(model: &SpacingModel, floors: &[Floor]) -> (usize, usize, usize) {
    let (mut tp, mut n_pred, mut n_gt) = (0, 0, 0);
    for f in floors.iter().filter(|f| f.posts.posts.len() >= 3) {
        let (module_px, kept) = select_labelled(model, f);
        let pred = missing_posts(model, &f.posts.line, f.posts.vp.as_ref(), &kept, module_px);
        n_pred += pred.len();
        n_gt += f.missing.len();
        let mut used = vec![false; f.missing.len()];
        for p in &pred {
            let c = p.bbox.bottom_center();
            let hit = f.missing.iter().enumerate().position(|(i, m)| {
                !used[i] && (m.bottom_center().x - c.x).abs() < 0.35 * module_px
            });
            if let Some(i) = hit {
                used[i] = true;
                tp += 1;
            }
        }
    }
    (tp, n_pred, n_gt)
}

/// Floor-level hazard check: a floor is flagged when it has an open span (from
/// its ground-truth posts) and the classifier calls the band above the line
/// open; truth: partial or unprotected.
fn floor_hazards(model: &SpacingModel, floors: &[Floor]) {
    let mut conf = [[0usize; 2]; 2]; // [truth hazard][flagged]
    let mut enclosed_flagged = (0, 0);
    for f in floors {
        let (module_px, kept) = select_labelled(model, f);
        let spans = open_spans(model, &f.posts.line, f.posts.vp.as_ref(), &kept, module_px);
        let flagged =
            !spans.is_empty() && model.openness.p_open(&f.features) >= model.openness.threshold;
        let truth = matches!(f.state, EdgeState::Partial | EdgeState::Unprotected);
        conf[usize::from(truth)][usize::from(flagged)] += 1;
        if f.state == EdgeState::Enclosed {
            enclosed_flagged.1 += 1;
            enclosed_flagged.0 += usize::from(flagged);
        }
    }
    println!(
        "unprotected floors (test, GT posts): hazard floors flagged {}/{}, safe floors flagged {}/{} (of which enclosed {}/{})",
        conf[1][1],
        conf[1][0] + conf[1][1],
        conf[0][1],
        conf[0][0] + conf[0][1],
        enclosed_flagged.0,
        enclosed_flagged.1
    );
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n_train = args.first().copied().unwrap_or(60) as u64;
    let n_test = args.get(1).copied().unwrap_or(30) as u64;
    let cfg = SynthConfig {
        width: 960,
        height: 540,
        spp: 1,
        shadow_res: 512,
        ..Default::default()
    };
    let om = OpennessModel::default();
    let t0 = std::time::Instant::now();
    let render = |split: Split, n: u64| -> Vec<Floor> {
        (0..n)
            .into_par_iter()
            .flat_map_iter(|i| floors_of(&render_sample(&cfg, split, i), &om))
            .collect()
    };
    if let Ok(dir) = std::env::var("SPACING_DUMP") {
        dump(&cfg, &dir, &om);
    }
    let train = render(Split::Train, n_train);
    let test = render(Split::Test, n_test);
    println!(
        "synthetic views: {n_train} train, {n_test} test (960x540, seed {}); {} / {} labelled floors; rendered in {:.1} s",
        cfg.seed,
        train.len(),
        test.len(),
        t0.elapsed().as_secs_f64()
    );
    // Validation = every 4th training floor.
    let fit_floors: Vec<&Floor> = train
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 4 != 0)
        .map(|(_, f)| f)
        .collect();
    let val_floors: Vec<&Floor> = train
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 4 == 0)
        .map(|(_, f)| f)
        .collect();
    let mut rng = SplitMix64::new(77);
    let val_cases: Vec<TuneCase> = val_floors
        .iter()
        .filter_map(|f| tune_case(f, &mut rng))
        .collect();
    let test_cases: Vec<TuneCase> = test.iter().filter_map(|f| tune_case(f, &mut rng)).collect();
    let training: Vec<FloorPosts> = fit_floors.iter().map(|f| f.posts.clone()).collect();

    for norm in [Normalisation::Median, Normalisation::Rectified] {
        let scfg = SpacingConfig {
            normalisation: norm,
            ..Default::default()
        };
        let model = match SpacingModel::fit(&training, &scfg) {
            Ok(m) => m,
            Err(e) => {
                println!("{norm:?}: fit failed: {e}");
                continue;
            }
        };
        let gaps: Vec<f64> = training
            .iter()
            .flat_map(|f| normalised_gaps(f, norm))
            .collect();
        let one: Vec<f64> = gaps
            .iter()
            .copied()
            .filter(|g| (0.75..1.25).contains(g))
            .collect();
        let mean1 = one.iter().sum::<f64>() / one.len().max(1) as f64;
        let sd1 =
            (one.iter().map(|g| (g - mean1).powi(2)).sum::<f64>() / one.len().max(1) as f64).sqrt();
        let exact1 = gaps.iter().filter(|g| (**g - 1.0).abs() < 1e-9).count();
        println!("\n== normalisation {norm:?} ==");
        println!(
            "training gaps: {} (model keeps {} after dropping each odd floor's median gap, {exact1} exactly 1.0, and gaps > 4)",
            gaps.len(),
            model.training_gaps.len()
        );
        println!(
            "BIC: {}",
            model
                .bic
                .iter()
                .map(|(k, b)| format!("k={k}: {b:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!("chosen k = {}", model.gmm.components.len());
        for c in &model.gmm.components {
            println!(
                "  weight {:.3}  mean {:.3}  sd {:.3}",
                c.weight, c.mean, c.sd
            );
        }
        println!(
            "one-module component: mean {:.3} sd {:.3} (sd/mean {:.3}); gaps in 0.75..1.25: n {} sd {:.4}",
            model.module,
            model.spread,
            model.spread / model.module,
            one.len(),
            sd1
        );
        let before = evaluate(&model, &test_cases);
        let (tuned, val_score) = tune_with(&model, &val_cases, &Default::default());
        let after = evaluate(&tuned, &test_cases);
        let keep_all_p = test_cases
            .iter()
            .map(|c| c.is_post.iter().filter(|t| **t).count())
            .sum::<usize>() as f64
            / test_cases
                .iter()
                .map(|c| c.dets.len())
                .sum::<usize>()
                .max(1) as f64;
        println!(
            "selection on {} test floors (GT + 60% random FPs; keeping all: precision {:.3}): untuned F1 {:.3} (P {:.3} R {:.3}); tuned (thr {:.2}, w {}) val F1 {:.3}, test F1 {:.3} (P {:.3} R {:.3})",
            test_cases.len(), keep_all_p, before.f1, before.precision, before.recall, tuned.threshold, tuned.score_weight, val_score.f1, after.f1, after.precision, after.recall
        );
        floor_hazards(&tuned, &test);
        let (tp, np, ng) = missing_pr(&tuned, &test);
        println!(
            "missing posts on test floors (GT posts as input): {tp} hits / {np} predicted / {ng} labelled: P {:.3} R {:.3}",
            tp as f64 / np.max(1) as f64,
            tp as f64 / ng.max(1) as f64
        );
    }

    // Openness: open = any state but enclosed.
    let samples = |fl: &[Floor]| -> Vec<(EdgeFeatures, bool)> {
        fl.iter()
            .map(|f| (f.features, f.state != EdgeState::Enclosed))
            .collect()
    };
    let (tr, te) = (samples(&train), samples(&test));
    let fitted = fit_openness(&om, &tr, 1.0);
    println!("\n== enclosed/open classifier ==");
    for (name, m) in [("default (shipped)", &om), ("fitted on train", &fitted)] {
        let mut conf = [[0usize; 2]; 2]; // [truth open][pred open]
        for (f, y) in &te {
            conf[usize::from(*y)][usize::from(m.p_open(f) >= m.threshold)] += 1;
        }
        let acc = (conf[0][0] + conf[1][1]) as f64 / te.len().max(1) as f64;
        let bal = 0.5
            * (conf[0][0] as f64 / (conf[0][0] + conf[0][1]).max(1) as f64
                + conf[1][1] as f64 / (conf[1][0] + conf[1][1]).max(1) as f64);
        println!(
            "{name}: test accuracy {acc:.3}, balanced {bal:.3} on {} floors; enclosed called open {}/{}, open called enclosed {}/{}",
            te.len(),
            conf[0][1],
            conf[0][0] + conf[0][1],
            conf[1][0],
            conf[1][0] + conf[1][1]
        );
    }
    println!(
        "fitted openness model: {}",
        serde_json::to_string(&fitted).unwrap_or_default()
    );
    // Threshold sweep: a safety tool wants most open floors called open.
    for thr in [0.2f32, 0.3, 0.4, 0.5] {
        let rate = |fl: &[(EdgeFeatures, bool)], open: bool| {
            let v: Vec<bool> = fl
                .iter()
                .filter(|s| s.1 == open)
                .map(|s| om.p_open(&s.0) >= thr)
                .collect();
            v.iter().filter(|b| **b).count() as f64 / v.len().max(1) as f64
        };
        println!(
            "default model, threshold {thr}: open called open train {:.3} / test {:.3}; enclosed called open train {:.3} / test {:.3}",
            rate(&tr, true),
            rate(&te, true),
            rate(&tr, false),
            rate(&te, false)
        );
    }
    let mean_of = |fl: &[(EdgeFeatures, bool)], open: bool| {
        let v: Vec<[f32; 8]> = fl
            .iter()
            .filter(|s| s.1 == open)
            .map(|s| s.0.to_array())
            .collect();
        let n = v.len().max(1) as f32;
        (0..8)
            .map(|i| v.iter().map(|a| a[i]).sum::<f32>() / n)
            .collect::<Vec<_>>()
    };
    println!("train feature means [brightness, contrast, periodicity, grid, saturation, dark, vertical_edges, relative_brightness]: enclosed {:?}, open {:?}", mean_of(&tr, false), mean_of(&tr, true));
}

/// Saves a few training views with the labelled floor lines (green guarded,
/// yellow partial, red unprotected, blue enclosed) and the openness band (grey).
fn dump(cfg: &SynthConfig, dir: &str, om: &OpennessModel) {
    for i in 0..4 {
        let s = render_sample(cfg, Split::Train, i);
        let mut img = s.image.clone();
        let all_h: Vec<f64> = s.annotations.iter().map(|a| f64::from(a.bbox.h)).collect();
        let ph = median(&all_h).unwrap_or(20.0) as f32;
        for f in s.record.floor_lines().unwrap_or_default() {
            let col = match f.state {
                EdgeState::Guarded => [0, 255, 0],
                EdgeState::Partial => [255, 255, 0],
                EdgeState::Unprotected => [255, 0, 0],
                EdgeState::Enclosed => [0, 128, 255],
            };
            let line = FloorLine::new(f.p1, f.p2, 1.0);
            let n = line.length().ceil() as usize + 1;
            for k in 0..n {
                let p = line.point_at(k as f32 / n as f32);
                for (up, c) in [
                    (0.0, col),
                    (om.band_lo * ph, [128, 128, 128]),
                    (om.band_hi * ph, [128, 128, 128]),
                ] {
                    let (x, y) = (p.x.round() as i64, (p.y - up).round() as i64);
                    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
                        img.put_pixel(x as u32, y as u32, image::Rgb(c));
                    }
                }
            }
        }
        let path = format!("{dir}/view_{i}.png");
        if let Err(e) = img.save(&path) {
            eprintln!("{path}: {e}");
        }
    }
}
