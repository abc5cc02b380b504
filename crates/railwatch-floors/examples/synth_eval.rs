//! Floor lines and the floor filter on the lead's synthetic scenes (railwatch-synth).
//!
//! `cargo run --release -p railwatch-floors --example synth_eval -- [N_TRAIN] [N_TEST]`
//!
//! Renders 1920x1080 views (train and test splits), runs [`analyze`] (focal unknown:
//! the typical drone camera is assumed) and reports
//! - the share of labelled floor lines found: a GT line counts as found when some
//!   detected floor lies within 3 px on average along the GT line's visible part
//!   (vertical distance, sampled every 8 px);
//! - the floor filter's tolerance fitted on the training posts and the share of
//!   test posts it drops.

use railwatch_core::{BBox, FloorLine};
use railwatch_floors::{analyze, fit_tolerance, FloorParams};
use railwatch_synth::{render_sample, Split, SynthConfig};

const FOUND_MEAN_PX: f32 = 3.0;

/// Detected floors and labelled post boxes of one image.
type FitSample = (Vec<FloorLine>, Vec<BBox>);
const SAMPLE_STEP_PX: f32 = 8.0;

fn mean_distance(
    gt: (railwatch_core::Point, railwatch_core::Point),
    det: &FloorLine,
) -> Option<f32> {
    let (a, b) = gt;
    let n = ((b.x - a.x).abs() / SAMPLE_STEP_PX).ceil().max(1.0) as usize;
    let mut sum = 0.0;
    for i in 0..=n {
        let t = i as f32 / n as f32;
        let x = a.x + t * (b.x - a.x);
        let y = a.y + t * (b.y - a.y);
        sum += (det.y_at(x)? - y).abs();
    }
    Some(sum / (n + 1) as f32)
}

/// Signed vertical offset (detected minus labelled) at the middle of the GT line.
fn mid_offset(gt: (railwatch_core::Point, railwatch_core::Point), det: &FloorLine) -> Option<f32> {
    let x = 0.5 * (gt.0.x + gt.1.x);
    Some(det.y_at(x)? - 0.5 * (gt.0.y + gt.1.y))
}

fn run(
    split: Split,
    n: u64,
    cfg: &SynthConfig,
    params: &FloorParams,
) -> (usize, usize, Vec<FitSample>, f64) {
    let (mut found, mut total) = (0usize, 0usize);
    let mut samples = Vec::new();
    let mut ms = 0.0;
    for i in 0..n {
        let s = render_sample(cfg, split, i);
        let t0 = std::time::Instant::now();
        let Ok(a) = analyze(&s.image, params, None) else {
            continue;
        };
        ms += t0.elapsed().as_secs_f64() * 1e3;
        let gts = s.record.floor_lines().unwrap_or_default();
        let mut f_here = 0;
        for g in &gts {
            total += 1;
            let ok = a
                .floors
                .iter()
                .filter_map(|d| mean_distance((g.p1, g.p2), d))
                .any(|m| m <= FOUND_MEAN_PX);
            if std::env::var_os("VERBOSE").is_some() {
                let best = a
                    .floors
                    .iter()
                    .filter_map(|d| Some((mean_distance((g.p1, g.p2), d)?, d)))
                    .min_by(|x, y| x.0.total_cmp(&y.0));
                let (dist, off) = best.map_or((f32::INFINITY, f32::NAN), |(m, d)| {
                    (m, mid_offset((g.p1, g.p2), d).unwrap_or(f32::NAN))
                });
                println!(
                    "    GT ({:.0},{:.0})-({:.0},{:.0}) best mean dist {dist:.1} (offset at middle {off:+.1})",
                    g.p1.x, g.p1.y, g.p2.x, g.p2.y
                );
            }
            if ok {
                found += 1;
                f_here += 1;
            }
        }
        let posts: Vec<BBox> = s
            .annotations
            .iter()
            .filter(|a| !a.ignore)
            .map(|a| a.bbox)
            .collect();
        if std::env::var_os("VERBOSE").is_some() {
            println!(
                "{split} {i}: GT floors {} found {f_here}, detected {}, posts {}",
                gts.len(),
                a.floors.len(),
                posts.len()
            );
        }
        if let Some(dir) = std::env::var_os("DUMP") {
            let mut img = s.image.clone();
            for g in &gts {
                imageproc::drawing::draw_line_segment_mut(
                    &mut img,
                    (g.p1.x, g.p1.y),
                    (g.p2.x, g.p2.y),
                    image::Rgb([0, 255, 255]),
                );
            }
            for d in &a.floors {
                imageproc::drawing::draw_line_segment_mut(
                    &mut img,
                    (d.p1.x, d.p1.y + 1.0),
                    (d.p2.x, d.p2.y + 1.0),
                    image::Rgb([255, 230, 0]),
                );
            }
            for sg in &a.segments {
                let c = match sg.vp {
                    Some(0) => image::Rgb([255, 0, 0]),
                    Some(1) => image::Rgb([0, 255, 0]),
                    Some(_) => image::Rgb([0, 0, 255]),
                    None => image::Rgb([128, 128, 128]),
                };
                imageproc::drawing::draw_line_segment_mut(
                    &mut img,
                    (sg.p.x, sg.p.y),
                    (sg.q.x, sg.q.y),
                    c,
                );
            }
            let _ = img.save(std::path::Path::new(&dir).join(format!("{split}_{i}.jpg")));
            for v in &a.vanishing_points {
                println!("  {:?} {:?} support {:.0}", v.kind, v.vp.h, v.vp.support);
            }
            println!("  GT vp {:?}", s.record.vanishing_point());
        }
        samples.push((a.floors, posts));
    }
    (found, total, samples, ms / n.max(1) as f64)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n_train: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let n_test: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let cfg = SynthConfig::default();
    // Optional overrides for tuning on the train split, e.g.
    // FLOOR_PARAMS='{"floors": {"max_floors": 20}}'.
    let params: FloorParams = std::env::var("FLOOR_PARAMS")
        .ok()
        .and_then(|j| serde_json::from_str(&j).ok())
        .unwrap_or_default();
    let (f1, t1, train, ms1) = run(Split::Train, n_train, &cfg, &params);
    let (f2, t2, test, ms2) = run(Split::Test, n_test, &cfg, &params);
    println!(
        "synthetic {}x{}: GT floor lines found (mean dist <= {FOUND_MEAN_PX} px): train {f1}/{t1} = {:.1}%, test {f2}/{t2} = {:.1}%; analyze {:.0} / {:.0} ms per image",
        cfg.width, cfg.height,
        100.0 * f1 as f64 / t1.max(1) as f64,
        100.0 * f2 as f64 / t2.max(1) as f64,
        ms1, ms2
    );
    let tol = fit_tolerance(&train);
    let posts = |s: &[(Vec<FloorLine>, Vec<BBox>)]| s.iter().map(|x| x.1.len()).sum::<usize>();
    println!(
        "floor tolerance fitted on {} train posts: k = {:.4}, c = {:.1} px; posts dropped: train {:.1}%, test {:.1}% ({} posts); default tolerance drops {:.1}% of test posts",
        posts(&train), tol.k, tol.c,
        100.0 * tol.loss(&train), 100.0 * tol.loss(&test), posts(&test),
        100.0 * params.tolerance.loss(&test)
    );
}
