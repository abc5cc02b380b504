//! Why missing posts are missed or falsely reported: a per-slot breakdown.
//!
//! `cargo run --release -p railwatch --example missing_diag -- MODEL TEST.json [cascade|svm]`
//!
//! Runs the detector (with every candidate its second stage scored), the floors
//! and the spacing stage on each image of TEST, as the pipeline does, and sorts
//! every slot the spacing stage proposed as a missing post (before the evidence
//! rule) by what is really there: a labelled missing post, a labelled post the
//! detector did not report, or neither. For each it prints the slot's evidence
//! ratio and the best candidate score in the slot (relative to the detector's
//! threshold) and its slot score (the cascade's best window score, stages
//! passed plus margin, over small shifts and scalings of the slot), so that
//! rules separating the three can be judged. It then counts
//! the labelled missing posts no slot found, by whether their floor line was
//! detected and how many of their labelled neighbours the detector reported.
//! `SHOW=1` also lists where each found missing post is, and each unfound one
//! whose floor and both neighbours were detected (`SHOW=2` with the posts of
//! their lines); `SHOW=gaps` gives, for each unfound one on a detected floor,
//! the distance to the nearest kept post on each side in labelled modules. It
//! also counts the posts the stage recovered (in slots and growing rows) by
//! what their place holds.
//! `SHOW=nothing` lists the slots that hold neither a post nor a missing one.

use std::path::PathBuf;

use railwatch::model::Model;
use railwatch::spacing_stage::{recover_candidate, run_on_detections, split_reserve};
use railwatch::training::load_labelled;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::{BBox, DetectorKind, NoProgress};
use railwatch_data::LoadOptions;

/// A centre within one post height of the labelled one (the evaluation's hit).
fn near(a: &BBox, b: &BBox) -> bool {
    let (ca, cb) = (a.center(), b.center());
    ca.distance(cb) <= b.h.max(1.0)
}

/// A proposed slot: what is there, whether it was reported, its evidence
/// ratio, its best candidate's score less the threshold, its slot score.
type Slot<'a> = (&'a str, bool, Option<f32>, Option<f32>, Option<f32>);

/// The cascade's best window score (stages passed plus margin) over small
/// shifts and scalings of slot `b`; `None` when no shifted window fits.
fn slot_score(
    img: &image::RgbImage,
    c: &railwatch_cascade::CascadeDetector,
    b: &BBox,
) -> Option<f32> {
    let mut best: Option<f32> = None;
    let u = b.h / 40.0;
    for s in [0.9f32, 1.0, 1.1] {
        for dx in [-4.0f32, -2.0, 0.0, 2.0, 4.0] {
            for dy in [-2.0f32, 0.0, 2.0] {
                let h = b.h * s;
                let w = b.w * s;
                let cx = b.x + 0.5 * b.w + dx * u;
                let bottom = b.y2() + dy * u;
                let bb = BBox::new(cx - 0.5 * w, bottom - h, w, h);
                let Some(d) = railwatch_detect::mining::descriptor_for_box(
                    img, &bb, &c.hog, &c.window, false,
                ) else {
                    continue;
                };
                let v = c.cascade.score(&d[..]);
                best = Some(best.map_or(v, |m: f32| m.max(v)));
            }
        }
    }
    best
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: missing_diag MODEL TEST.json [cascade|svm]".into());
    }
    let model = Model::load(&PathBuf::from(&args[0]))?;
    let kind = match args.get(2).map(String::as_str) {
        Some("svm") => DetectorKind::Svm,
        _ => DetectorKind::Cascade,
    };
    let spacing = model
        .spacing
        .as_ref()
        .ok_or("the model has no spacing model")?;
    let det = model.detector(kind, &PathBuf::from(&args[0]))?;
    let all = model
        .candidate_detector(kind)
        .ok_or("the detector has no second stage")?;
    let ds = railwatch_data::format::load_any(args[1].as_ref(), None, &LoadOptions::default())?;
    let (images, _) = load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress);
    let tol = model.floors.tolerance;
    let thr = det.threshold();
    let mut slots: Vec<Slot> = Vec::new();
    let mut unfound: std::collections::BTreeMap<(bool, usize), usize> = Default::default();
    let mut recovered: std::collections::BTreeMap<&str, usize> = Default::default();
    let mut n_truth = 0;
    for li in &images {
        let Some(rec) = ds.dataset.images.iter().find(|r| r.id == li.image_id) else {
            continue;
        };
        let truth = rec.missing_posts().unwrap_or_default();
        n_truth += truth.len();
        let (dets, reserve) = split_reserve(all.detect(&li.image), thr);
        let a = railwatch_floors::analyze(&li.image, &model.floors, None)?;
        let (kept, out) = run_on_detections(spacing, &li.image, &a, &dets, &reserve, &tol);
        let posts: Vec<BBox> = li.posts.iter().chain(&li.ignored).copied().collect();
        let mut found = vec![false; truth.len()];
        // Posts the spacing stage recovered from the detector's reserve in a slot.
        for r in &out.recovered {
            let what = if truth.iter().any(|t| near(&r.bbox, t)) {
                "a labelled missing post"
            } else if posts.iter().any(|p| p.iou(&r.bbox) >= 0.5) {
                "a labelled post"
            } else {
                "nothing"
            };
            *recovered.entry(what).or_default() += 1;
        }
        for (b, ratio) in &out.missing_candidates {
            let what = if let Some(k) = truth.iter().position(|t| near(b, t)) {
                found[k] = true;
                if std::env::var_os("SHOW").is_some() {
                    println!(
                        "  found missing post in image {} at ({:.0}, {:.0})",
                        li.image_id,
                        b.x,
                        b.y2()
                    );
                }
                "missing"
            } else if posts.iter().any(|p| near(b, p)) {
                "post"
            } else {
                "nothing"
            };
            let best = recover_candidate(b, &reserve)
                .map(|c| c.score)
                .into_iter()
                .chain(kept.iter().filter(|d| near(&d.bbox, b)).map(|d| d.score))
                .fold(None, |m: Option<f32>, s| Some(m.map_or(s, |m| m.max(s))));
            let reported = out.missing_posts.contains(b);
            if what == "nothing" && std::env::var_os("SHOW").is_some_and(|v| v == "nothing") {
                println!(
                    "  empty slot in image {} at ({:.0}, {:.0}), h {:.0}, reported {reported}",
                    li.image_id,
                    b.bottom_center().x,
                    b.y2(),
                    b.h
                );
            }
            let in_slot: Vec<usize> = (0..kept.len())
                .filter(|&i| recover_candidate(b, &kept[i..=i]).is_some())
                .collect();
            let dropped = in_slot.iter().filter(|i| !out.kept.contains(i)).count();
            if !in_slot.is_empty() {
                println!(
                    "  {what}: {} detections in the slot, {dropped} dropped by spacing",
                    in_slot.len()
                );
            }
            let ss = model
                .cascade
                .as_ref()
                .and_then(|c| slot_score(&li.image, c, b));
            slots.push((what, reported, *ratio, best.map(|s| s - thr), ss));
        }
        for (t, f) in truth.iter().zip(&found) {
            if *f {
                continue;
            }
            let foot = t.bottom_center();
            let on_floor = a.floors.iter().any(|l| {
                l.y_at(foot.x)
                    .is_some_and(|y| (y - foot.y).abs() <= 0.3 * t.h)
            });
            // Labelled neighbours: the nearest post left and right standing at the same height.
            let row: Vec<&BBox> = posts
                .iter()
                .filter(|p| (p.y2() - t.y2()).abs() < 0.4 * t.h && (p.h - t.h).abs() < 0.5 * t.h)
                .collect();
            let cx = t.center().x;
            let left = row
                .iter()
                .filter(|p| p.center().x < cx)
                .max_by(|a, b| a.x.total_cmp(&b.x));
            let right = row
                .iter()
                .filter(|p| p.center().x > cx)
                .min_by(|a, b| a.x.total_cmp(&b.x));
            let detected =
                |p: Option<&&BBox>| p.is_some_and(|p| kept.iter().any(|d| d.bbox.iou(p) >= 0.3));
            let n = usize::from(detected(left)) + usize::from(detected(right));
            *unfound.entry((on_floor, n)).or_default() += 1;
            if std::env::var_os("SHOW").is_some_and(|v| v == "gaps") && on_floor {
                // The gap the kept posts of the row leave around the slot, in
                // labelled modules (the slot's distance to its labelled neighbours).
                let gt_module = match (left, right) {
                    (Some(l), Some(r)) => 0.5 * (r.center().x - l.center().x),
                    (Some(l), None) => cx - l.center().x,
                    (None, Some(r)) => r.center().x - cx,
                    (None, None) => f32::NAN,
                };
                let final_kept: Vec<BBox> = out.kept.iter().map(|&i| kept[i].bbox).collect();
                let kl = final_kept
                    .iter()
                    .filter(|b| b.center().x < cx && (b.y2() - t.y2()).abs() < 0.4 * t.h)
                    .map(|b| cx - b.center().x)
                    .fold(f32::INFINITY, f32::min);
                let kr = final_kept
                    .iter()
                    .filter(|b| b.center().x > cx && (b.y2() - t.y2()).abs() < 0.4 * t.h)
                    .map(|b| b.center().x - cx)
                    .fold(f32::INFINITY, f32::min);
                println!(
                    "  GAP n={n} image {} left {:.2} right {:.2} modules (module {gt_module:.0} px)",
                    li.image_id,
                    kl / gt_module,
                    kr / gt_module
                );
            }
            if std::env::var_os("SHOW").is_some() && on_floor && n == 2 {
                println!(
                    "  unfound with both neighbours detected: image {} at ({:.0}, {:.0}), neighbours at {:?} {:?}",
                    li.image_id,
                    t.center().x,
                    t.y2(),
                    left.map(|b| (b.center().x as i32, b.y2() as i32)),
                    right.map(|b| (b.center().x as i32, b.y2() as i32)),
                );
                // Where the spacing stage put the two neighbours' detections.
                let groups =
                    railwatch_spacing::group_by_floor(&kept, &a.floors, |d| tol.tol_px(d.bbox.h));
                for nb in [left, right].into_iter().flatten() {
                    let Some(di) = (0..kept.len()).find(|&i| kept[i].bbox.iou(nb) >= 0.3) else {
                        continue;
                    };
                    let g = groups.iter().position(|g| g.contains(&di));
                    let members = g.map_or(0, |g| groups[g].len());
                    let between = g.map_or(0, |g| {
                        groups[g]
                            .iter()
                            .filter(|&&j| {
                                let x = kept[j].bbox.center().x;
                                (x - cx).abs() < (nb.center().x - cx).abs()
                                    && (x - cx).signum() == (nb.center().x - cx).signum()
                            })
                            .count()
                    });
                    println!(
                        "      neighbour detection {di} on line {g:?} ({members} there, {between} nearer the slot), kept by spacing {}",
                        out.kept.contains(&di)
                    );
                    if std::env::var_os("SHOW").is_some_and(|v| v == "2") {
                        if let Some(g) = g {
                            let mut xs: Vec<(f32, f32, f32, bool)> = groups[g]
                                .iter()
                                .map(|&j| {
                                    let b = kept[j].bbox;
                                    (b.center().x, b.y2(), kept[j].score, out.kept.contains(&j))
                                })
                                .collect();
                            xs.sort_by(|a, b| a.0.total_cmp(&b.0));
                            let fd: Vec<_> = groups[g].iter().map(|&j| kept[j]).collect();
                            let vp = railwatch::spacing_stage::horizontal_vp(&a);
                            let sel =
                                railwatch_spacing::select(spacing, &a.floors[g], vp.as_ref(), &fd);
                            println!("        module_px {:.1} gaps {:?}", sel.module_px, sel.gaps);
                            for (x, y, s, k) in xs {
                                println!("        x {x:.0} y {y:.0} score {s:.2} kept {k}");
                            }
                        }
                    }
                }
            }
        }
    }
    println!("slots recovered as posts, by what they hold: {recovered:?}");
    println!(
        "{n_truth} labelled missing posts; {} slots proposed",
        slots.len()
    );
    for what in ["missing", "post", "nothing"] {
        let s: Vec<_> = slots.iter().filter(|x| x.0 == what).collect();
        let rep = s.iter().filter(|x| x.1).count();
        println!("slot holds {what}: {} ({rep} reported)", s.len());
        for x in &s {
            println!(
                "    reported {} ratio {} best candidate {} slot score {}",
                x.1,
                x.2.map_or("-".into(), |r| format!("{r:.2}")),
                x.3.map_or("-".into(), |r| format!("{r:+.2}")),
                x.4.map_or("-".into(), |r| format!("{r:.2}"))
            );
        }
    }
    let tp = slots.iter().filter(|x| x.0 == "missing" && x.1).count();
    let rep = slots.iter().filter(|x| x.1).count();
    println!(
        "SUMMARY reported {rep}, hits {tp}: P {:.3} R {:.3}",
        tp as f64 / rep.max(1) as f64,
        tp as f64 / n_truth.max(1) as f64
    );
    println!("labelled missing posts no slot found, by (floor detected, neighbours detected):");
    for (k, v) in &unfound {
        println!("    {k:?}: {v}");
    }
    Ok(())
}
