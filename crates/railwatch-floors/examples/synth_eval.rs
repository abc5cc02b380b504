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
use railwatch_floors::{analyze, fit_tolerance, nearest_floor, FloorParams};
use railwatch_synth::{render_sample, Split, SynthConfig};

const FOUND_MEAN_PX: f32 = 3.0;

/// Detected floors and labelled post boxes of one image.
type FitSample = (Vec<FloorLine>, Vec<BBox>);

/// Decoy boxes per image (stand-ins for detector false positives).
const DECOYS_PER_IMAGE: usize = 200;
/// A decoy overlapping a labelled post more than this (IoU) is not a decoy.
const DECOY_MAX_IOU: f32 = 0.1;

/// A small deterministic generator (xorshift64*) for the decoys.
struct Lcg(u64);
impl Lcg {
    fn next_f32(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Post-shaped boxes that are not posts, as the detector's false positives on a
/// facade would be: (a) boxes the size of a random labelled post with the bottom
/// centre uniform over the region spanned by the labelled floors and posts;
/// (b) every labelled post shifted up or down by 0.5..1.5 of its height (a
/// detection on a rail, a window or a scaffold tube). Decoys overlapping any
/// labelled post (IoU > 0.1) are skipped.
fn decoys(
    posts: &[BBox],
    all_posts: &[BBox],
    gts: &[(railwatch_core::Point, railwatch_core::Point)],
    seed: u64,
) -> Vec<BBox> {
    let mut out = Vec::new();
    if posts.is_empty() {
        return out;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    let pts = gts
        .iter()
        .flat_map(|g| [g.0, g.1])
        .chain(posts.iter().map(|b| b.bottom_center()));
    for p in pts {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    let mut rng = Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let clear = |b: &BBox| all_posts.iter().all(|p| p.iou(b) <= DECOY_MAX_IOU);
    for _ in 0..DECOYS_PER_IMAGE {
        let k = ((rng.next_f32() * posts.len() as f32) as usize).min(posts.len() - 1);
        let (w, h) = (posts[k].w, posts[k].h);
        let bx = x0 + rng.next_f32() * (x1 - x0);
        let by = y0 + rng.next_f32() * (y1 - y0);
        let b = BBox::new(bx - 0.5 * w, by - h, w, h);
        if clear(&b) {
            out.push(b);
        }
    }
    for p in posts {
        let sign = if rng.next_f32() < 0.5 { -1.0 } else { 1.0 };
        let dy = sign * p.h * (0.5 + rng.next_f32());
        let b = BBox::new(p.x, p.y + dy, p.w, p.h);
        if clear(&b) {
            out.push(b);
        }
    }
    out
}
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
) -> (usize, usize, Vec<FitSample>, Vec<FitSample>, f64) {
    let mut decoy_samples = Vec::new();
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
        if std::env::var_os("RANKS").is_some() {
            for (r, d) in a.floors.iter().enumerate() {
                let best = gts
                    .iter()
                    .filter_map(|g| mean_distance((g.p1, g.p2), d))
                    .fold(f32::INFINITY, f32::min);
                let cls = if best <= FOUND_MEAN_PX {
                    "HIT"
                } else if best <= 25.0 {
                    "near"
                } else {
                    "far"
                };
                println!(
                    "  cand {r} {cls} dist {best:.1} x {:.0}..{:.0} y {:.0} support {:.0}",
                    d.p1.x,
                    d.p2.x,
                    d.point_at(0.5).y,
                    d.support
                );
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
        if let Some(dir) = std::env::var_os("RAW") {
            let _ = s
                .image
                .save(std::path::Path::new(&dir).join(format!("{split}_{i}.png")));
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
        let all_posts: Vec<BBox> = s.annotations.iter().map(|a| a.bbox).collect();
        let gt_pairs: Vec<_> = gts.iter().map(|g| (g.p1, g.p2)).collect();
        let seed = i * 2 + u64::from(split == Split::Test);
        decoy_samples.push((
            a.floors.clone(),
            decoys(&posts, &all_posts, &gt_pairs, seed),
        ));
        samples.push((a.floors, posts));
    }
    (found, total, samples, decoy_samples, ms / n.max(1) as f64)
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
    let (f1, t1, train, _, ms1) = run(Split::Train, n_train, &cfg, &params);
    let (f2, t2, test, test_decoys, ms2) = run(Split::Test, n_test, &cfg, &params);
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
    if std::env::var_os("VERBOSE").is_some() {
        let mut r: Vec<f32> = test
            .iter()
            .flat_map(|(f, p)| p.iter().filter_map(|b| Some(nearest_floor(b, f)?.1 / b.h)))
            .collect();
        r.sort_by(f32::total_cmp);
        let q = |x: f32| {
            r.get(((x * r.len() as f32) as usize).min(r.len().saturating_sub(1)))
                .copied()
        };
        println!(
            "test post distance / height quantiles 50/80/90/95/98%: {:?} {:?} {:?} {:?} {:?}",
            q(0.5),
            q(0.8),
            q(0.9),
            q(0.95),
            q(0.98)
        );
    }
    // Decoys in images without floors are kept by the filter: count them as kept.
    let (mut removed, mut n_decoys) = (0usize, 0usize);
    for (floors, boxes) in &test_decoys {
        n_decoys += boxes.len();
        if !floors.is_empty() {
            removed += boxes
                .iter()
                .filter(|b| nearest_floor(b, floors).is_none_or(|(_, d)| d > tol.tol_px(b.h)))
                .count();
        }
    }
    let kept_posts: usize = test
        .iter()
        .map(|(floors, boxes)| {
            if floors.is_empty() {
                boxes.len()
            } else {
                boxes
                    .iter()
                    .filter(|b| nearest_floor(b, floors).is_some_and(|(_, d)| d <= tol.tol_px(b.h)))
                    .count()
            }
        })
        .sum();
    println!(
        "floor filter on test (fitted tolerance): labelled posts kept {kept_posts}/{} = {:.1}% (TP proxy); decoy boxes removed {removed}/{n_decoys} = {:.1}% (FP proxy)",
        posts(&test),
        100.0 * kept_posts as f64 / posts(&test).max(1) as f64,
        100.0 * removed as f64 / n_decoys.max(1) as f64
    );
}
