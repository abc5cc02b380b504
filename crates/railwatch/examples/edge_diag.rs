//! Where unprotected edges are missed or falsely reported: a length breakdown.
//!
//! `cargo run --release -p railwatch --example edge_diag -- MODEL TEST.json [cascade|svm]`
//!
//! Runs the pipeline's stages on each labelled image of TEST as `detect` does
//! (keeping the spacing stage's candidate spans) and samples every
//! labelled open span (of lines not marked don't-care) and every reported
//! unprotected edge each pixel along its length, with `railwatch eval`'s
//! tolerance (half the median labelled post height). A labelled open point
//! no reported edge covers is *missed*, sorted by what the pipeline had
//! there: no detected floor line within the tolerance; a line, and a kept
//! post standing within half a module along it (a false post, or a post of
//! the slab's other edge, that breaks the open span); a line and a candidate
//! span the openness classifier judged enclosed; or a line and no candidate
//! span (the line was not searched, or its span was too short). A reported point no labelled open span covers is *false*, sorted
//! by what is labelled there: a slab edge guarded by posts, an enclosed slab
//! edge, a labelled line's part off its open spans, or nothing (a rail, a
//! crane, the ground). Lengths are in pixels, summed over the images.
//! `SHOW=1` also prints the totals per image; `OFFSETS=1` prints, for each
//! falsely reported pixel on no labelled line, its vertical offset from the
//! nearest labelled line in post heights (positive: below it) and, for those
//! 0.4-1.3 post heights below one, whether the floor stage found that line and
//! whether an edge was reported on it there. `RAILS=1` prints, for each
//! reported edge, whether it lies mostly on a labelled open span, on a
//! guarded line or elsewhere, and its rail response: the mean luma step
//! across a line 0.9-1.1 post heights above it (the strongest of the three),
//! and the same 1.4-1.6 post heights up for comparison.

use std::path::PathBuf;

use railwatch::model::Model;
use railwatch::spacing_stage::{run_on_detections, split_reserve};
use railwatch::training::load_labelled;
use railwatch_core::dataset::EdgeState;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::{BBox, DetectorKind, FloorLine, NoProgress, Point};
use railwatch_data::LoadOptions;

/// Distance from `p` to the segment `a`-`b`.
fn seg_dist(p: Point, a: Point, b: Point) -> f32 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p.x - a.x) * dx + (p.y - a.y) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a.x + t * dx, a.y + t * dy);
    ((p.x - qx).powi(2) + (p.y - qy).powi(2)).sqrt()
}

/// Points every pixel along `a`-`b`.
fn samples(a: Point, b: Point) -> Vec<Point> {
    let n = a.distance(b).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| {
            let t = i as f32 / n as f32;
            Point::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y))
        })
        .collect()
}

/// Whether a kept post's foot stands within `reach` pixels along the floor
/// line near `p` (within `tol` of it across).
fn post_near(p: Point, posts: &[BBox], reach: f32, tol: f32) -> bool {
    posts.iter().any(|b| {
        let f = b.bottom_center();
        (f.x - p.x).abs() <= reach && (f.y - p.y).abs() <= tol.max(0.3 * b.h)
    })
}

fn line_near(p: Point, floors: &[FloorLine], tol: f32) -> bool {
    floors.iter().any(|f| {
        seg_dist(p, f.p1, f.p2) <= tol
            || f.y_at(p.x).is_some_and(|y| {
                (y - p.y).abs() <= tol && p.x >= f.p1.x - tol && p.x <= f.p2.x + tol
            })
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: edge_diag MODEL TEST.json [cascade|svm]".into());
    }
    let path = PathBuf::from(&args[0]);
    let model = Model::load(&path)?;
    let detector = match args.get(2).map(String::as_str) {
        Some("svm") => DetectorKind::Svm,
        _ => DetectorKind::Cascade,
    };
    let spacing = model
        .spacing
        .as_ref()
        .ok_or("the model has no spacing model")?;
    let det = model.detector(detector, &path)?;
    let all = model.candidate_detector(detector);
    let tol_floor = model.floors.tolerance;
    let ds = railwatch_data::format::load_any(args[1].as_ref(), None, &LoadOptions::default())?;
    let (images, failed) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    for f in &failed {
        eprintln!("skipped {}: {}", f.input, f.error);
    }
    let show = std::env::var_os("SHOW").is_some();
    // Of the missed length judged enclosed, the false and the right reported
    // length: how much lies on a line with two or more kept posts.
    let (mut enclosed_with_posts, mut false_with_posts, mut right_with_posts) = (0f32, 0f32, 0f32);
    let (mut closed_posts_open, mut closed_posts_not) = (0f32, 0f32);
    // Missed: [no line, line + post, judged enclosed, no candidate span]; hit.
    let (mut missed, mut hit) = ([0f32; 4], 0f32);
    // False: [guarded line, enclosed line, labelled line off its spans, nothing]; right.
    let (mut false_len, mut right) = ([0f32; 4], 0f32);
    for li in &images {
        let Some(rec) = ds.dataset.images.iter().find(|r| r.id == li.image_id) else {
            continue;
        };
        let Some(lines) = rec.floor_lines() else {
            continue;
        };
        // The pipeline's stages, keeping the spacing stage's edge candidates.
        let (dets, reserve) = match &all {
            Some(a) => split_reserve(a.detect(&li.image), det.threshold()),
            None => (det.detect(&li.image), Vec::new()),
        };
        let a = railwatch_floors::analyze(&li.image, &model.floors, None)?;
        let (kept_dets, out) =
            run_on_detections(spacing, &li.image, &a, &dets, &reserve, &tol_floor);
        let mut hs: Vec<f32> = li.posts.iter().chain(&li.ignored).map(|b| b.h).collect();
        hs.sort_by(f32::total_cmp);
        let post_h = hs
            .get(hs.len() / 2)
            .copied()
            .unwrap_or(0.02 * li.image.height() as f32);
        let tol = 0.5 * post_h;
        let module = 2.1 * post_h;
        let kept: Vec<BBox> = out
            .kept
            .iter()
            .map(|&i| kept_dets[i].bbox)
            .chain(out.recovered.iter().map(|d| d.bbox))
            .collect();
        let floors = &a.floors;
        // Kept posts standing on the extended line of segment `e`.
        let posts_on = |e: &[Point; 2]| {
            let f = FloorLine::new(e[0], e[1], 1.0);
            kept.iter()
                .filter(|b| {
                    let c = b.bottom_center();
                    f.y_at(c.x)
                        .is_some_and(|y| (c.y - y).abs() < 0.75 * b.h.max(post_h))
                })
                .count()
        };
        let with_posts = |p: Point, segs: &[[Point; 2]]| {
            segs.iter()
                .any(|s| seg_dist(p, s[0], s[1]) <= tol && posts_on(s) >= 2)
        };
        // Candidate spans judged enclosed.
        let closed: Vec<[Point; 2]> = out
            .edge_candidates
            .iter()
            .filter(|e| !e.openness.open)
            .map(|e| e.span.segment)
            .collect();
        let counted: Vec<_> = lines.iter().filter(|l| !l.is_ignored()).collect();
        let ignored_spans: Vec<[Point; 2]> = lines
            .iter()
            .filter(|l| l.is_ignored())
            .flat_map(|l| l.open_spans.clone())
            .collect();
        let truth: Vec<[Point; 2]> = counted.iter().flat_map(|l| l.open_spans.clone()).collect();
        let covered =
            |p: Point, segs: &[[Point; 2]]| segs.iter().any(|s| seg_dist(p, s[0], s[1]) <= tol);
        let reported: Vec<[Point; 2]> = out.unprotected_edges.clone();
        let (mut im_missed, mut im_hit, mut im_false, mut im_right) = (0f32, 0f32, 0f32, 0f32);
        // Spans judged enclosed on lines with posts: length on open spans and off them.
        for e in closed.iter().filter(|e| posts_on(e) >= 2) {
            let pts = samples(e[0], e[1]);
            let step = e[0].distance(e[1]) / pts.len().max(1) as f32;
            for p in pts {
                if covered(p, &truth) {
                    closed_posts_open += step;
                } else if !covered(p, &ignored_spans) {
                    closed_posts_not += step;
                }
            }
        }
        for s in &truth {
            let pts = samples(s[0], s[1]);
            let step = s[0].distance(s[1]) / pts.len().max(1) as f32;
            for p in pts {
                if covered(p, &reported) {
                    hit += step;
                    im_hit += step;
                } else {
                    im_missed += step;
                    let k = if !line_near(p, floors, tol) {
                        0
                    } else if post_near(p, &kept, 0.5 * module, tol) {
                        1
                    } else if covered(p, &closed) {
                        if with_posts(p, &closed) {
                            enclosed_with_posts += step;
                        }
                        2
                    } else {
                        3
                    };
                    missed[k] += step;
                }
            }
        }
        if std::env::var_os("RAILS").is_some() {
            let img = &li.image;
            let lum = |x: f32, y: f32| {
                let (xi, yi) = (x.round() as i64, y.round() as i64);
                if xi < 0 || yi < 0 || xi >= img.width() as i64 || yi >= img.height() as i64 {
                    return None;
                }
                let q = img.get_pixel(xi as u32, yi as u32);
                Some((f32::from(q[0]) + f32::from(q[1]) + f32::from(q[2])) / 3.0)
            };
            // Mean horizontal-edge response along `e` at `d` post heights above it.
            let edge_at = |e: &[Point; 2], d: f32| {
                let (mut s, mut n) = (0f32, 0usize);
                for p in samples(e[0], e[1]).iter().step_by(2) {
                    let y = p.y - d * post_h;
                    if let (Some(a), Some(b)) = (lum(p.x, y - 2.0), lum(p.x, y + 2.0)) {
                        s += (a - b).abs();
                        n += 1;
                    }
                }
                (n > 0).then(|| s / n as f32)
            };
            for e in &reported {
                let pts = samples(e[0], e[1]);
                let n = pts.len() as f32;
                let on_truth = pts.iter().filter(|p| covered(**p, &truth)).count() as f32;
                let guarded = pts
                    .iter()
                    .filter(|p| {
                        counted.iter().any(|l| {
                            l.state == EdgeState::Guarded && seg_dist(**p, l.p1, l.p2) <= tol
                        })
                    })
                    .count() as f32;
                let cat = if on_truth > 0.5 * n {
                    "open"
                } else if guarded > 0.5 * n {
                    "guarded"
                } else {
                    "other"
                };
                let rail = [0.9f32, 1.0, 1.1]
                    .iter()
                    .filter_map(|&d| edge_at(e, d))
                    .fold(0.0f32, f32::max);
                let bg = [1.4f32, 1.6]
                    .iter()
                    .filter_map(|&d| edge_at(e, d))
                    .sum::<f32>()
                    / 2.0;
                println!(
                    "RAIL {cat} len {:.0} rail {rail:.1} above {bg:.1}",
                    e[0].distance(e[1])
                );
            }
        }
        for e in &reported {
            let pts = samples(e[0], e[1]);
            let step = e[0].distance(e[1]) / pts.len().max(1) as f32;
            for p in pts {
                if covered(p, &truth) {
                    right += step;
                    im_right += step;
                    if with_posts(p, &reported) {
                        right_with_posts += step;
                    }
                } else if covered(p, &ignored_spans) {
                    // Don't-care: neither right nor wrong.
                } else {
                    im_false += step;
                    let on = counted.iter().find(|l| seg_dist(p, l.p1, l.p2) <= tol);
                    if on.is_none() && std::env::var_os("OFFSETS").is_some() {
                        // Signed vertical offset to the nearest labelled line, post heights (+: below it).
                        let d = lines
                            .iter()
                            .filter_map(|l| {
                                let f = FloorLine::new(l.p1, l.p2, 1.0);
                                let y = f.y_at(p.x)?;
                                (p.x >= l.p1.x.min(l.p2.x) - tol && p.x <= l.p1.x.max(l.p2.x) + tol)
                                    .then_some((p.y - y) / post_h)
                            })
                            .min_by(|a, b| a.abs().total_cmp(&b.abs()));
                        let d = d.unwrap_or(99.0);
                        let upper = Point::new(p.x, p.y - d * post_h);
                        let upper_found = (0.4..1.3).contains(&d)
                            && line_near(upper, floors, tol.min(0.25 * post_h));
                        let upper_reported = covered(upper, &reported);
                        println!("OFF {d:.2} upper_line_detected {upper_found} upper_reported {upper_reported}");
                    }
                    let k = match on.map(|l| l.state) {
                        Some(EdgeState::Guarded) => 0,
                        Some(EdgeState::Enclosed) => 1,
                        Some(_) => 2,
                        None => 3,
                    };
                    false_len[k] += step;
                    if with_posts(p, &reported) {
                        false_with_posts += step;
                    }
                }
            }
        }
        if show {
            println!(
                "image {}: open {:.0} px, hit {im_hit:.0}, missed {im_missed:.0}; reported {:.0}, right {im_right:.0}, false {im_false:.0}",
                li.image_id,
                im_hit + im_missed,
                im_right + im_false
            );
        }
    }
    let tm: f32 = missed.iter().sum();
    let tf: f32 = false_len.iter().sum();
    println!(
        "labelled open length {:.0} px: found {hit:.0} (R {:.3}), missed {tm:.0}:",
        hit + tm,
        hit / (hit + tm).max(1.0)
    );
    for (name, v) in [
        "no floor line there",
        "a line, a kept post within half a module",
        "a line and a candidate span judged enclosed",
        "a line, no post, no candidate span (line not searched, span too short)",
    ]
    .iter()
    .zip(missed)
    {
        println!("    {name}: {v:.0} ({:.0} %)", 100.0 * v / tm.max(1.0));
    }
    println!(
        "reported length {:.0} px: right {right:.0} (P {:.3}), false {tf:.0}:",
        right + tf,
        right / (right + tf).max(1.0)
    );
    for (name, v) in [
        "on a guarded slab edge",
        "on an enclosed slab edge",
        "on a labelled line off its open spans",
        "on no labelled line",
    ]
    .iter()
    .zip(false_len)
    {
        println!("    {name}: {v:.0} ({:.0} %)", 100.0 * v / tf.max(1.0));
    }
    println!(
        "on lines with two or more kept posts: {enclosed_with_posts:.0} px of the missed length judged enclosed, {right_with_posts:.0} of the right and {false_with_posts:.0} of the false reported length"
    );
    println!(
        "candidate spans judged enclosed on lines with two or more kept posts: {closed_posts_open:.0} px on labelled open spans, {closed_posts_not:.0} off them"
    );
    Ok(())
}
