//! Floor lines and the floor filter on the lead's synthetic scenes (railwatch-synth).
//!
//! `cargo run --release -p railwatch-floors --example synth_eval -- [N_TRAIN] [N_TEST]`
//!
//! Renders 1920x1080 views (train and test splits), runs [`analyze`] (focal unknown:
//! the typical drone camera is assumed) and reports
//! - the share of labelled floor lines found: a GT line counts as found when some
//!   detected floor lies within 3 px on average along the GT line's visible part
//!   (vertical distance, sampled every 8 px in x); next to it a variant with the
//!   perpendicular distance (sampled every 8 px along the line), which does not
//!   count a steep line's vertical offset `1 / cos(angle)` times;
//! - the same share over the lines the labels do not mark don't-care
//!   (`"ignore": true`: a facade seen at a grazing angle, see
//!   `railwatch_synth::labels`), and by grazing-angle bins (`grazing_deg`);
//! - the floor filter's tolerance fitted on the training posts and the share of
//!   test posts it drops.

use railwatch_core::{BBox, FloorLine};
use railwatch_floors::filter::FIT_CONSTANT_PX;
use railwatch_floors::{
    analyze, find_floors_in_image, fit_tolerance, fit_tolerance_asymmetric, fit_tolerance_with,
    nearest_floor, FloorAnalysis, FloorLineParams, FloorParams, FloorTolerance, VpKind,
};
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

/// Upper ends of the grazing-angle bins (degrees) of the recall table.
const GRAZING_BINS: [f32; 6] = [5.0, 10.0, 15.0, 30.0, 60.0, 90.01];

/// Found / all labelled floor lines, over all lines, the non-ignored ones and
/// per grazing-angle bin (the last bin: lines without a `grazing_deg`).
#[derive(Debug, Default, Clone)]
struct Tally {
    found: usize,
    total: usize,
    found_perp: usize,
    found_kept: usize,
    total_kept: usize,
    bins: [(usize, usize); GRAZING_BINS.len() + 1],
}

impl Tally {
    fn add(&mut self, ok: bool, ok_perp: bool, ignored: bool, grazing: Option<f32>) {
        self.total += 1;
        self.found += usize::from(ok);
        self.found_perp += usize::from(ok_perp);
        if !ignored {
            self.total_kept += 1;
            self.found_kept += usize::from(ok);
        }
        let b = grazing.map_or(GRAZING_BINS.len(), |g| {
            GRAZING_BINS
                .iter()
                .position(|&hi| g < hi)
                .unwrap_or(GRAZING_BINS.len() - 1)
        });
        self.bins[b].1 += 1;
        self.bins[b].0 += usize::from(ok);
    }
}

fn pct(a: usize, b: usize) -> f64 {
    100.0 * a as f64 / b.max(1) as f64
}

/// Why a labelled floor line was missed (`BREAKDOWN=1`), first cause that applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Miss {
    /// No segment lies within 10 px of the line (any VP or none).
    NotSegmented,
    /// No segment lies on the line (both ends within 3 px), but some within 10 px:
    /// another edge of the slab band, or a line misplaced at the working scale.
    SegmentOff,
    /// Segments lie on it, but none is assigned to a horizontal VP that floors use.
    WrongVp,
    /// Segments of a used VP lie on it, but no merged candidate is within 3 px
    /// (merged with a neighbour, or the refit is off).
    Merged,
    /// A candidate is within 3 px but narrower than the coverage threshold.
    Coverage,
    /// A candidate passes the coverage threshold but was dropped as a
    /// near-duplicate or by the count limit.
    Selection,
}

/// Vertical distance from `p` to the infinite GT line.
fn off_gt(gt: (railwatch_core::Point, railwatch_core::Point), p: railwatch_core::Point) -> f32 {
    let l = FloorLine::new(gt.0, gt.1, 0.0);
    l.y_at(p.x).map_or(f32::INFINITY, |y| (p.y - y).abs())
}

/// The first cause of a miss of `gt` (which `a.floors` does not find).
fn miss_cause(
    gt: (railwatch_core::Point, railwatch_core::Point),
    a: &FloorAnalysis,
    img: &image::RgbImage,
    params: &FloorParams,
) -> Miss {
    let (x0, x1) = (gt.0.x.min(gt.1.x), gt.0.x.max(gt.1.x));
    let within = |tol: f32| -> Vec<_> {
        a.segments
            .iter()
            .filter(|s| {
                off_gt(gt, s.p) <= tol
                    && off_gt(gt, s.q) <= tol
                    && s.p.x.max(s.q.x) >= x0
                    && s.p.x.min(s.q.x) <= x1
            })
            .collect()
    };
    let on = within(FOUND_MEAN_PX);
    if on.is_empty() {
        return if within(10.0).is_empty() {
            Miss::NotSegmented
        } else {
            Miss::SegmentOff
        };
    }
    let pts: Vec<_> = a
        .vanishing_points
        .iter()
        .map(|v| (v.vp, v.kind == VpKind::Horizontal))
        .collect();
    let horiz: Vec<usize> = (0..pts.len()).filter(|&k| pts[k].1).collect();
    let mut used = horiz.first().copied().into_iter().collect::<Vec<_>>();
    if let (Some(&f), Some(&s)) = (horiz.first(), horiz.get(1)) {
        if pts[s].0.support >= params.floors.second_vp_support_ratio * pts[f].0.support {
            used.push(s);
        }
    }
    if horiz.is_empty() {
        // Fallback pencil: every near-horizontal segment is used.
    } else if !on.iter().any(|s| s.vp.is_some_and(|k| used.contains(&k))) {
        if std::env::var_os("BREAKDOWN").is_some_and(|v| v == "3") {
            let vps: Vec<_> = on.iter().map(|s| (s.vp, s.length().round())).collect();
            println!("    wrong-vp segments (vp, length): {vps:?}; used {used:?}");
        }
        return Miss::WrongVp;
    }
    let all = |min_cov: f32| FloorLineParams {
        max_floors: usize::MAX,
        min_coverage_frac: min_cov,
        min_separation_frac: 0.0,
        ..params.floors.clone()
    };
    let near = |fl: &[FloorLine]| {
        fl.iter()
            .filter_map(|d| mean_distance(gt, d))
            .any(|m| m <= FOUND_MEAN_PX)
    };
    if !near(&find_floors_in_image(&a.segments, &pts, img, &all(0.0))) {
        return Miss::Merged;
    }
    if !near(&find_floors_in_image(
        &a.segments,
        &pts,
        img,
        &all(params.floors.min_coverage_frac),
    )) {
        return Miss::Coverage;
    }
    Miss::Selection
}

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

/// Mean perpendicular distance from points every [`SAMPLE_STEP_PX`] along the GT
/// line (by arc length) to the detected line (extended): the variant of
/// [`mean_distance`] that does not inflate the distance of steep lines (a
/// side facade seen nearly edge-on) by `1 / cos(angle)`.
fn mean_perp_distance(
    gt: (railwatch_core::Point, railwatch_core::Point),
    det: &FloorLine,
) -> Option<f32> {
    let (a, b) = gt;
    let (dx, dy) = (det.p2.x - det.p1.x, det.p2.y - det.p1.y);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 1e-6 {
        return None;
    }
    let n = (a.distance(b) / SAMPLE_STEP_PX).ceil().max(1.0) as usize;
    let mut sum = 0.0;
    for i in 0..=n {
        let t = i as f32 / n as f32;
        let (x, y) = (a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
        sum += ((x - det.p1.x) * dy - (y - det.p1.y) * dx).abs() / len;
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
) -> (Tally, Vec<FitSample>, Vec<FitSample>, f64) {
    let mut decoy_samples = Vec::new();
    let mut tally = Tally::default();
    let mut samples = Vec::new();
    let mut ms = 0.0;
    // Misses of non-ignored lines by cause (ignored lines' misses apart).
    let mut causes: std::collections::BTreeMap<Miss, usize> = Default::default();
    let mut causes_ignored: std::collections::BTreeMap<Miss, usize> = Default::default();
    // Misses by (main facade = facade 0 or side facade, short = visible x-extent
    // under 5 % of the width or steeper than 45 degrees).
    let mut kinds: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
    let mut kind_totals: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
    // Posts whose labelled floor line is found / all posts.
    let mut post_floor = (0usize, 0usize);
    for i in 0..n {
        let s = render_sample(cfg, split, i);
        let t0 = std::time::Instant::now();
        let Ok(a) = analyze(&s.image, params, None) else {
            continue;
        };
        ms += t0.elapsed().as_secs_f64() * 1e3;
        let gts = s.record.floor_lines().unwrap_or_default();
        let mut f_here = 0;
        let mut found_flags = Vec::with_capacity(gts.len());
        for g in &gts {
            let ignored = g.extra.get("ignore").and_then(|v| v.as_bool()) == Some(true);
            let grazing = g
                .extra
                .get("grazing_deg")
                .and_then(|v| v.as_f64())
                .map(|v| v as f32);
            let ok = a
                .floors
                .iter()
                .filter_map(|d| mean_distance((g.p1, g.p2), d))
                .any(|m| m <= FOUND_MEAN_PX);
            found_flags.push(ok);
            let ok_perp = a
                .floors
                .iter()
                .filter_map(|d| mean_perp_distance((g.p1, g.p2), d))
                .any(|m| m <= FOUND_MEAN_PX);
            tally.add(ok, ok_perp, ignored, grazing);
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
                    "    GT ({:.0},{:.0})-({:.0},{:.0}) best mean dist {dist:.1} (offset at middle {off:+.1}) grazing {:.1}{}",
                    g.p1.x, g.p1.y, g.p2.x, g.p2.y,
                    grazing.unwrap_or(f32::NAN),
                    if ignored { " ignored" } else { "" }
                );
            }
            let side = g.extra.get("facade").and_then(|v| v.as_u64()).unwrap_or(0) > 0;
            let (dx, dy) = ((g.p2.x - g.p1.x).abs(), (g.p2.y - g.p1.y).abs());
            let short = dx < 0.05 * cfg.width as f32 || dy > dx;
            let kind = (
                if side { "side facade" } else { "main facade" },
                if short { "short or steep" } else { "long" },
            );
            if !ignored {
                *kind_totals.entry(kind).or_default() += 1;
            }
            if ok {
                f_here += 1;
            } else if std::env::var_os("BREAKDOWN").is_some() {
                let cause = miss_cause((g.p1, g.p2), &a, &s.image, params);
                if ignored {
                    *causes_ignored.entry(cause).or_default() += 1;
                } else {
                    *causes.entry(cause).or_default() += 1;
                    *kinds.entry(kind).or_default() += 1;
                }
                if std::env::var_os("BREAKDOWN").is_some_and(|v| v == "2") {
                    println!(
                        "  miss {split} {i} {cause:?} ({:.0},{:.0})-({:.0},{:.0}) len {:.0} facade {} floor {} grazing {:.1}{}",
                        g.p1.x,
                        g.p1.y,
                        g.p2.x,
                        g.p2.y,
                        g.p1.distance(g.p2),
                        g.extra.get("facade").map_or("?".into(), |v| v.to_string()),
                        g.extra.get("floor").map_or("?".into(), |v| v.to_string()),
                        grazing.unwrap_or(f32::NAN),
                        if ignored { " ignored" } else { "" },
                    );
                }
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
        for an in s.annotations.iter().filter(|a| !a.ignore) {
            let f = an.extra.get("floor").and_then(|v| v.as_u64());
            post_floor.1 += 1;
            if f.is_some_and(|f| found_flags.get(f as usize).copied().unwrap_or(false)) {
                post_floor.0 += 1;
            }
        }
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
            let _ = img.save(std::path::Path::new(&dir).join(format!("{split}_{i}.png")));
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
    println!(
        "{split}: posts whose labelled floor line is found: {}/{} = {:.1}%",
        post_floor.0,
        post_floor.1,
        100.0 * post_floor.0 as f64 / post_floor.1.max(1) as f64
    );
    if !causes.is_empty() || !causes_ignored.is_empty() {
        println!("{split}: missed non-ignored GT floor lines by first cause: {causes:?}");
        println!(
            "{split}: missed / all non-ignored GT floor lines by kind: {kinds:?} / {kind_totals:?}"
        );
        println!("{split}: missed ignored GT floor lines by first cause: {causes_ignored:?}");
    }
    let bins: Vec<String> = tally
        .bins
        .iter()
        .enumerate()
        .filter(|(_, b)| b.1 > 0)
        .map(|(k, &(f, t))| {
            let name = match GRAZING_BINS.get(k) {
                Some(&hi) => {
                    let lo_k = if k == 0 { 0.0 } else { GRAZING_BINS[k - 1] };
                    format!("{lo_k:.0}-{:.0}", hi.floor())
                }
                None => "unknown".into(),
            };
            format!("{name} deg {f}/{t} = {:.0}%", pct(f, t))
        })
        .collect();
    println!("{split}: found by grazing angle: {}", bins.join(", "));
    (tally, samples, decoy_samples, ms / n.max(1) as f64)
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
    let (a, train, _, ms1) = run(Split::Train, n_train, &cfg, &params);
    let (b, test, test_decoys, ms2) = run(Split::Test, n_test, &cfg, &params);
    println!(
        "synthetic {}x{}: GT floor lines found (mean dist <= {FOUND_MEAN_PX} px), all lines: train {}/{} = {:.1}%, test {}/{} = {:.1}%; analyze {ms1:.0} / {ms2:.0} ms per image",
        cfg.width, cfg.height,
        a.found, a.total, pct(a.found, a.total),
        b.found, b.total, pct(b.found, b.total),
    );
    println!(
        "  non-ignored lines (grazing angle >= {} deg): train {}/{} = {:.1}%, test {}/{} = {:.1}%",
        cfg.labels.min_grazing_deg,
        a.found_kept,
        a.total_kept,
        pct(a.found_kept, a.total_kept),
        b.found_kept,
        b.total_kept,
        pct(b.found_kept, b.total_kept),
    );
    println!(
        "  variant, all lines, mean perpendicular distance <= {FOUND_MEAN_PX} px (sampled along the GT line): train {}/{} = {:.1}%, test {}/{} = {:.1}%",
        a.found_perp, a.total, pct(a.found_perp, a.total),
        b.found_perp, b.total, pct(b.found_perp, b.total),
    );
    let posts = |s: &[FitSample]| s.iter().map(|x| x.1.len()).sum::<usize>();
    println!(
        "{} train posts, {} test posts; the default tolerance drops {:.1}% of test posts",
        posts(&train),
        posts(&test),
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
    report(
        "fit_tolerance",
        &fit_tolerance(&train),
        &train,
        &test,
        &test_decoys,
    );
    if std::env::var_os("COMPARE").is_some() {
        for keep in [0.98, 0.99] {
            let sym = fit_tolerance_with(&train, keep, FIT_CONSTANT_PX);
            report(
                &format!("symmetric {keep}"),
                &sym,
                &train,
                &test,
                &test_decoys,
            );
            let asym = fit_tolerance_asymmetric(&train, keep, FIT_CONSTANT_PX);
            report(
                &format!("asymmetric {keep}"),
                &asym,
                &train,
                &test,
                &test_decoys,
            );
        }
    }
}

/// Prints the tolerance and what it does on the test posts and decoys.
fn report(
    name: &str,
    tol: &FloorTolerance,
    train: &[FitSample],
    test: &[FitSample],
    test_decoys: &[FitSample],
) {
    let posts = |s: &[FitSample]| s.iter().map(|x| x.1.len()).sum::<usize>();
    // Decoys in images without floors are kept by the filter: count them as kept.
    let (mut removed, mut n_decoys) = (0usize, 0usize);
    for (floors, boxes) in test_decoys {
        n_decoys += boxes.len();
        removed += boxes.iter().filter(|b| !tol.stands_on(b, floors)).count();
    }
    let kept_posts: usize = test
        .iter()
        .map(|(floors, boxes)| boxes.iter().filter(|b| tol.stands_on(b, floors)).count())
        .sum();
    println!(
        "{name}: k = {:.4}, k_above = {:.4}{}, c = {:.1} px (train posts dropped {:.1}%); on test: labelled posts kept {kept_posts}/{} = {:.1}% (TP proxy), decoy boxes removed {removed}/{n_decoys} = {:.1}% (FP proxy)",
        tol.k,
        tol.k_above,
        if tol.asymmetric { "" } else { " (symmetric)" },
        tol.c,
        100.0 * tol.loss(train),
        posts(test),
        100.0 * kept_posts as f64 / posts(test).max(1) as f64,
        100.0 * removed as f64 / n_decoys.max(1) as f64
    );
}
