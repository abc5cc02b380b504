//! Glue of the spacing stage: posts to floors, selection per floor, hazards;
//! and fitting the spacing model from training labels.
//!
//! [`run`] assigns the detections that passed the floor filter to their floor
//! lines, lets the dynamic programme of `railwatch_spacing::select` keep the
//! most plausible posts on each floor, and then asks `railwatch_spacing` where
//! posts are missing (in each row of kept posts standing on one slab, which
//! may be split between the slab's two or three lines, and grown beyond a
//! line found only in pieces by the posts that continue it) and which open
//! spans have an open floor behind them.
//! Detections on no floor line are kept (the floor stage judged them). Where
//! the sequence has a gap, the slot is first searched among the detector's
//! candidates below its threshold (`reserve`, what its second stage scored):
//! one scoring at least the detector's tuned recover score is a post the
//! detector missed and is kept ([`SpacingOutput::recovered`]); only an empty
//! slot is reported as a missing post, and a slot where a kept post stands (on
//! the slab's other edge line, or on no line) is not empty. The same candidates
//! first grow a row beyond its ends and into its long gaps (one standing a
//! module or two from the growing end's post), so that a missing post just
//! past the detector's last found one is not hidden, nor undetected posts
//! taken for an open edge. Each pair of neighbouring posts is judged once, by
//! the line with the most posts of its own.
//!
//! [`fit_spacing`] builds the training floors (labelled `floor_lines` when the
//! data set has them, detected floors otherwise), fits the mixture, fits the
//! open/enclosed classifier on labelled edge states, and tunes, per detector
//! (scores are on each detector's own scale), the threshold, score weight, keep
//! score and smallest floor on what that detector finds on the training images
//! (with a second stage, as its cross-validation scored them when the caller
//! passes them: see [`fit_spacing`]), scored by image-level F1 and preferring,
//! within 0.01 F1 of the best, the setting that keeps the most detections (so a
//! stage that cannot help on the training images does nothing). It then tunes,
//! together, how much of a gap the mixture's multi-module components must hold
//! for it to be missing posts (gaps between detections spread wider than the
//! labelled gaps the mixture was fitted on) and the post-evidence rule for
//! missing posts (a slot as post-like as its neighbours is more likely a missed
//! detection) on the training images' labelled missing posts, then the
//! recover score, by the summed post F1 and missing-post F1 on the training
//! images. Last it refits the open/enclosed classifier on the spans the stage
//! really considers on the training images (labelled by the open spans they lie
//! on), with those of images known to hold no unprotected edge as negatives
//! ([`EnclosedImages`]): shallow boosted trees that decide and the linear model
//! for the record; it picks their threshold by length F1.
//!
//! Unprotected edges are searched with every kept post standing on the slab
//! (a line's own group may hold none of them), on the slab's top line (not on
//! the bottom of its front face, often the stronger line), and never on a line
//! that runs through kept posts above their feet: that is a rail of their
//! guardrail.

use image::RgbImage;
use rayon::prelude::*;

use railwatch_core::dataset::EdgeState;
use railwatch_core::{
    BBox, Dataset, Detection, DetectorKind, FloorLine, LabelledImage, Point, Progress,
    VanishingPoint,
};
use railwatch_data::eval::{ImageEval, PointMatch};
use railwatch_floors::{FloorAnalysis, FloorTolerance, VpKind};
use railwatch_spacing::{
    DetectorGrid, FloorPosts, SpacingConfig, SpacingModel, TuneCase, TuneScore,
};

use crate::model::Model;

/// Probability of "open floor behind the edge" above which an open span is reported,
/// for the classifier fitted on labelled edges (kept when too few candidate spans lie
/// on open spans to refit it; the refit picks its own threshold, see
/// [`fit_edge_classifier`]). Below the balanced 0.5: on synthetic test floors 0.4
/// flags 71 % of open floors and 24 % of enclosed ones (0.5: 57 % and 5 %).
const OPEN_EDGE_THRESHOLD: f32 = 0.4;
/// A floor line is searched for open edges when its support is at least this share of
/// the image's strongest line (or when posts stand on it).
const HAZARD_MIN_SUPPORT_SHARE: f32 = 0.3;
/// Lines closer than this many post heights to an already searched line are the same slab.
const TWIN_LINE_POST_HEIGHTS: f32 = 0.75;
/// A kept post beyond a floor line's ends continues its row when its foot lies
/// within this share of its height from the line's extension, and at most this
/// many modules from the row's last post (the gap of one missing post and some
/// slack; a longer one is an open span). Measured on the four synthetic test sets
/// of the README with the d50m model, both detectors: missing posts found 178 →
/// 196 of 398 → 440 reported; 3.5 modules found 205 of 468.
const ROW_EXTENSION_POST_HEIGHTS: f32 = 0.2;
const ROW_EXTENSION_MODULES: f32 = 2.5;
/// A floor line crossing at least this many kept posts between these shares of
/// their height below the top and above the foot is a guardrail's rail (top
/// and mid rails run through the posts at about 0 and 0.5 of their height),
/// never an unprotected edge.
const RAIL_MIN_POSTS: usize = 2;
const RAIL_CROSSING_TOP: f32 = -0.1;
const RAIL_CROSSING_FOOT: f32 = 0.25;
/// Module as a multiple of the post height (2.0-2.4 m modules, 1.07 m posts).
const MODULE_PER_POST_HEIGHT: f32 = 2.1;

/// What the spacing stage decided for one image.
#[derive(Debug, Clone, Default)]
pub struct SpacingOutput {
    /// Indices (into the detections given) of the posts kept.
    pub kept: Vec<usize>,
    pub missing_posts: Vec<BBox>,
    /// Candidates below the detector's threshold scoring at least the tuned
    /// recover score, found in a missing post's slot or continuing a row (see
    /// [`recover_candidate`]): posts the detector missed, kept as posts.
    pub recovered: Vec<Detection>,
    /// Every missing post the spacing found in a slot no kept post stands in, with
    /// its slot's post evidence as a share of its neighbours' (before the
    /// detector's evidence rule dropped any).
    pub missing_candidates: Vec<(BBox, Option<f32>)>,
    pub unprotected_edges: Vec<[Point; 2]>,
    /// Every open span searched for an open floor behind it, with the answer
    /// (the unprotected edges are those judged open).
    pub edge_candidates: Vec<railwatch_spacing::UnprotectedEdge>,
}

/// Whether box `b` stands in the slot `slot`: its bottom centre within half
/// the slot's height of the slot's across and a third of it up or down.
fn stands_in(slot: &BBox, b: &BBox) -> bool {
    let (s, p, sh) = (slot.bottom_center(), b.bottom_center(), slot.h.max(1.0));
    (p.x - s.x).abs() <= 0.5 * sh && (p.y - s.y).abs() <= 0.33 * sh
}

/// The best-scoring candidate of `reserve` standing in the slot `slot`: its
/// bottom centre within half the slot's height of the slot's across and a
/// third of it up or down, its height within a factor 1.45 of the slot's.
pub fn recover_candidate<'a>(slot: &BBox, reserve: &'a [Detection]) -> Option<&'a Detection> {
    let sh = slot.h.max(1.0);
    reserve
        .iter()
        .filter(|c| stands_in(slot, &c.bbox) && (1.0 / 1.45..=1.45).contains(&(c.bbox.h / sh)))
        .max_by(|a, b| a.score.total_cmp(&b.score))
}

/// Post evidence of a missing post's slot as a share of the mean of its two neighbours'.
fn evidence_ratio(
    img: &RgbImage,
    m: &railwatch_spacing::MissingPost,
    posts: &[BBox],
) -> Option<f32> {
    let slot = railwatch_spacing::post_evidence(img, &m.bbox)?;
    let a = railwatch_spacing::post_evidence(img, posts.get(m.between.0)?)?;
    let b = railwatch_spacing::post_evidence(img, posts.get(m.between.1)?)?;
    let n = 0.5 * (a + b);
    (n > 0.0).then(|| slot / n)
}

/// The dominant horizontal vanishing point of an analysis: the one its floors converge to.
pub fn horizontal_vp(a: &FloorAnalysis) -> Option<VanishingPoint> {
    a.vanishing_points
        .iter()
        .find(|v| v.kind == VpKind::Horizontal)
        .map(|v| v.vp)
}

fn median(mut v: Vec<f32>) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    Some(v[v.len() / 2])
}

/// Runs selection and hazard finding on one image; see the module documentation.
///
/// `reserve` holds the detector's candidates below its operating threshold
/// (empty when it has none to offer): a missing post's slot holding one that
/// scores at least the detector's tuned `recover_score` is a post the detector
/// missed, returned in [`SpacingOutput::recovered`] instead of a missing post.
pub fn run(
    model: &SpacingModel,
    img: &RgbImage,
    floors: &[FloorLine],
    vp: Option<&VanishingPoint>,
    dets: &[Detection],
    reserve: &[Detection],
    tol: &FloorTolerance,
) -> SpacingOutput {
    let groups = railwatch_spacing::group_by_floor(dets, floors, |d| tol.tol_px(d.bbox.h));
    let mut on_floor = vec![false; dets.len()];
    let mut out = SpacingOutput::default();
    let image_post_h = median(dets.iter().map(|d| d.bbox.h).collect());
    let tuning = dets.first().map(|d| model.tuning_for(d.detector));
    // Per floor line: its module and post height, for the open edges.
    let mut line_posts: Vec<LineScale> = Vec::with_capacity(floors.len());
    // Per floor line: how many posts its own selection kept.
    let mut own_kept: Vec<usize> = Vec::with_capacity(floors.len());
    for (fi, members) in groups.iter().enumerate() {
        let line = &floors[fi];
        for &i in members {
            on_floor[i] = true;
        }
        let floor_dets: Vec<Detection> = members.iter().map(|&i| dets[i]).collect();
        let (kept_local, module_px) = if floor_dets.len() >= 2 {
            let sel = railwatch_spacing::select(model, line, vp, &floor_dets);
            (sel.kept, Some(sel.module_px))
        } else {
            ((0..floor_dets.len()).collect(), None)
        };
        let kept_boxes: Vec<BBox> = kept_local.iter().map(|&k| floor_dets[k].bbox).collect();
        out.kept.extend(kept_local.iter().map(|&k| members[k]));
        let post_h = median(kept_boxes.iter().map(|b| b.h).collect())
            .or(image_post_h)
            .or_else(|| railwatch_spacing::openness::storey_post_height(floors, fi))
            .unwrap_or(img.height() as f32 * 0.03);
        let module_px = module_px
            .filter(|m| m.is_finite() && *m > 0.0)
            .unwrap_or(post_h * MODULE_PER_POST_HEIGHT);
        line_posts.push(LineScale { module_px, post_h });
        own_kept.push(kept_boxes.len());
    }
    // Posts on no floor line: the floor stage kept them, spacing has no say.
    out.kept.extend((0..dets.len()).filter(|i| !on_floor[*i]));
    out.kept.sort_unstable();
    let all_kept: Vec<BBox> = out.kept.iter().map(|&i| dets[i].bbox).collect();
    missing_in_rows(
        model,
        img,
        floors,
        vp,
        &all_kept,
        &line_posts,
        &own_kept,
        reserve,
        tuning,
        &mut out,
    );
    // Open edges, with every kept or recovered post standing on the slab.
    let with_recovered: Vec<BBox> = all_kept
        .iter()
        .copied()
        .chain(out.recovered.iter().map(|d| d.bbox))
        .collect();
    out.edge_candidates = edge_candidates(model, img, floors, vp, &with_recovered, &line_posts);
    out.unprotected_edges = out
        .edge_candidates
        .iter()
        .filter(|e| e.openness.open)
        .map(|e| e.span.segment)
        .collect();
    // A slot holding a kept post is not missing one: the post stands nearer the
    // slab's other edge (a slab shows two or three lines a few pixels apart, and
    // each post goes to the nearest), or on no line at all.
    let kept_dets: Vec<Detection> = out.kept.iter().map(|&i| dets[i]).collect();
    let occupied = |b: &BBox| {
        recover_candidate(b, &kept_dets).is_some() || recover_candidate(b, &out.recovered).is_some()
    };
    out.missing_posts.retain(|b| !occupied(b));
    out.missing_candidates.retain(|(b, _)| !occupied(b));
    out
}

/// Missing posts, searched per row of kept posts standing on one slab.
///
/// A slab shows two or three floor lines a few pixels apart and each post went
/// to the nearest, so one row of posts can be split between them and no line
/// alone sees the gap a missing post leaves. Each line whose own selection
/// kept at least two posts is searched, most posts first, with every kept post
/// standing on its slab ([`slab_posts`]) and its own module; a rail
/// ([`is_rail`]) is not searched, nor a twin of a line already searched (a
/// few pixels away, see [`TWIN_LINE_POST_HEIGHTS`]): its own posts are fewer,
/// so its module is the less reliable one; nor a pair of neighbouring posts
/// already judged on such a line. A slot is then first checked for a post
/// the detector missed (`reserve`, see [`recover_candidate`]) and for post
/// evidence (see [`evidence_ratio`]); before its gaps are judged, the row is
/// grown by the detector's candidates that continue it ([`grow_row`]).
#[allow(clippy::too_many_arguments)]
fn missing_in_rows(
    model: &SpacingModel,
    img: &RgbImage,
    floors: &[FloorLine],
    vp: Option<&VanishingPoint>,
    all_kept: &[BBox],
    scales: &[LineScale],
    own_kept: &[usize],
    reserve: &[Detection],
    tuning: Option<railwatch_spacing::DetectorTuning>,
    out: &mut SpacingOutput,
) {
    let mut order: Vec<usize> = (0..floors.len()).filter(|&f| own_kept[f] >= 2).collect();
    order.sort_by_key(|&f| std::cmp::Reverse(own_kept[f]));
    let min_responsibility = tuning
        .and_then(|t| t.min_responsibility)
        .unwrap_or(model.hazards.min_responsibility);
    let mut slots: Vec<BBox> = Vec::new();
    // Lines already searched, with their post heights.
    let mut searched: Vec<(FloorLine, f32)> = Vec::new();
    // Neighbouring posts of the rows already searched: their gap was judged
    // with the module of a line with more posts of its own.
    let mut judged: Vec<(BBox, BBox)> = Vec::new();
    for fi in order {
        let (line, scale) = (&floors[fi], scales[fi]);
        if is_twin(&searched, line, scale.post_h) || is_rail(line, all_kept) {
            continue;
        }
        searched.push((*line, scale.post_h));
        let row = extend_row(
            line,
            all_kept,
            slab_posts(line, all_kept, scale.post_h),
            scale.module_px * ROW_EXTENSION_MODULES,
        );
        let row = match tuning.and_then(|t| t.recover_score) {
            Some(min) => grow_row(
                model, img, line, vp, row, all_kept, scale, reserve, min, out,
            ),
            None => row,
        };
        for m in railwatch_spacing::missing_posts_with(
            model,
            line,
            vp,
            &row,
            scale.module_px,
            min_responsibility,
        ) {
            let pair = (row[m.between.0], row[m.between.1]);
            if judged.contains(&pair) || judged.contains(&(pair.1, pair.0)) {
                continue;
            }
            consider_slot(&m, &row, img, reserve, tuning, &mut slots, out);
        }
        let mut along: Vec<(f32, BBox)> = row
            .iter()
            .map(|b| (line.param_of(b.bottom_center()), *b))
            .collect();
        along.sort_by(|a, b| a.0.total_cmp(&b.0));
        judged.extend(along.windows(2).map(|w| (w[0].1, w[1].1)));
    }
}

/// Judges one missing post's slot: unless a slot near it was judged already,
/// a candidate of `reserve` standing in it at the tuned recover score is kept
/// as a post the detector missed; else it is a missing post, reported when
/// its post evidence passes the detector's rule (see [`evidence_ratio`]).
/// `row` holds the posts `m.between` indexes.
fn consider_slot(
    m: &railwatch_spacing::MissingPost,
    row: &[BBox],
    img: &RgbImage,
    reserve: &[Detection],
    tuning: Option<railwatch_spacing::DetectorTuning>,
    slots: &mut Vec<BBox>,
    out: &mut SpacingOutput,
) {
    let half = 0.5 * m.bbox.h.max(1.0);
    if slots
        .iter()
        .any(|s| s.center().distance(m.bbox.center()) <= half)
    {
        return;
    }
    slots.push(m.bbox);
    let recover = tuning
        .and_then(|t| t.recover_score)
        .and_then(|min| recover_candidate(&m.bbox, reserve).filter(|c| c.score >= min));
    if let Some(c) = recover {
        if !out.recovered.iter().any(|r| r.bbox == c.bbox) {
            out.recovered.push(*c);
        }
        return;
    }
    let ratio = evidence_ratio(img, m, row);
    let report = match (ratio, tuning.and_then(|t| t.missing_evidence_ratio)) {
        (Some(r), Some(max)) => r <= max,
        _ => true,
    };
    out.missing_candidates.push((m.bbox, ratio));
    if report {
        out.missing_posts.push(m.bbox);
    }
}

/// At most this many posts are recovered from each end of a row or of a long gap.
const MAX_GROW_STEPS: usize = 8;

/// `row` grown by the detector's candidates below its threshold that continue
/// it, from both its ends outwards and from both sides into its gaps too long
/// to be missing posts: a candidate of `reserve` scoring at least `min`
/// standing one module or, beyond the row's ends and when none does, two
/// modules from the growing end's post is kept as a post the detector missed
/// ([`SpacingOutput::recovered`]) and becomes the new end (a two-module step
/// leaves a gap the caller judges as a missing post). A row that ends with the
/// detector's last found post would hide a missing post just beyond it, and a
/// long gap of undetected posts would be taken for an open edge. Growth stops at the image's edge, at
/// a slot a kept post already stands in (the row goes on on another line),
/// half a module before the other side of a gap, and when neither slot holds
/// a candidate.
#[allow(clippy::too_many_arguments)]
fn grow_row(
    model: &SpacingModel,
    img: &RgbImage,
    line: &FloorLine,
    vp: Option<&VanishingPoint>,
    mut row: Vec<BBox>,
    all_kept: &[BBox],
    scale: LineScale,
    reserve: &[Detection],
    min: f32,
    out: &mut SpacingOutput,
) -> Vec<BBox> {
    let len = line.length().max(1e-6);
    let along = |b: &BBox| line.param_of(b.bottom_center()) * len;
    let (w, h) = (img.width() as f32, img.height() as f32);
    let inside = |b: &BBox| b.x >= 0.0 && b.y >= 0.0 && b.x2() <= w && b.y2() <= h;
    let taken = |slot: &BBox| all_kept.iter().any(|k| stands_in(slot, k));
    let half_module = 0.5 * scale.module_px;
    // Grows from `front` in direction `after`, never within half a module of
    // `limit` (a position along the line); returns the recovered boxes.
    let grow_from = |front: BBox, after: bool, limit: Option<f32>, out: &mut SpacingOutput| {
        let mut front = front;
        let mut grown = Vec::new();
        for _ in 0..MAX_GROW_STEPS {
            let ends = railwatch_spacing::end_slots(model, line, vp, &[front], scale.module_px, 2);
            let usable = |s: &&railwatch_spacing::EndSlot| {
                let u = along(&s.bbox);
                s.after == after
                    && inside(&s.bbox)
                    && !taken(&s.bbox)
                    && limit.is_none_or(|l| {
                        if after {
                            u < l - half_module
                        } else {
                            u > l + half_module
                        }
                    })
            };
            let found = |k: usize| {
                ends.iter()
                    .filter(|s| s.modules == k)
                    .find(usable)
                    .and_then(|s| recover_candidate(&s.bbox, reserve))
                    .filter(|c| c.score >= min && !out.recovered.iter().any(|r| r.bbox == c.bbox))
                    .copied()
            };
            // No one-module slot, or a kept post stands in it (the row goes on
            // there, on another line): stop.
            if !ends
                .iter()
                .any(|s| s.modules == 1 && s.after == after && !taken(&s.bbox))
            {
                break;
            }
            // Into a gap only by single modules: a two-module step there
            // mostly made false missing posts.
            let Some(c) = found(1).or_else(|| limit.is_none().then(|| found(2)).flatten()) else {
                break;
            };
            out.recovered.push(c);
            grown.push(c.bbox);
            front = c.bbox;
        }
        grown
    };
    let mut order: Vec<BBox> = row.clone();
    order.sort_by(|a, b| along(a).total_cmp(&along(b)));
    let (Some(&first), Some(&last)) = (order.first(), order.last()) else {
        return row;
    };
    let mut added = grow_from(first, false, None, out);
    added.extend(grow_from(last, true, None, out));
    let long = (model.hazards.max_missing as f32 + 1.5) * scale.module_px;
    for pair in order.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if along(&b) - along(&a) <= long {
            continue;
        }
        let from_a = grow_from(a, true, Some(along(&b)), out);
        let reached = from_a.last().map_or(along(&a), along);
        added.extend(from_a);
        added.extend(grow_from(b, false, Some(reached), out));
    }
    row.extend(added);
    row
}

/// The module and post height in pixels along one floor line: its kept posts'
/// when it has them, else estimates (see [`run`]).
#[derive(Debug, Clone, Copy)]
struct LineScale {
    module_px: f32,
    post_h: f32,
}

/// The kept posts standing on the slab of `line`: their feet over the line
/// (half a post width of slack at its ends) and nearer it than
/// [`TWIN_LINE_POST_HEIGHTS`]. A slab shows two or three lines a few pixels
/// apart and each post went to the nearest, so a line's own posts may be none
/// of the row standing on it.
fn slab_posts(line: &FloorLine, kept: &[BBox], post_h: f32) -> Vec<BBox> {
    let len = line.length().max(1e-6);
    kept.iter()
        .filter(|b| {
            let p = b.bottom_center();
            let t = line.param_of(p);
            let margin = 0.5 * b.w / len;
            (-margin..=1.0 + margin).contains(&t)
                && line.distance_to(p) < TWIN_LINE_POST_HEIGHTS * b.h.max(post_h)
        })
        .copied()
        .collect()
}

/// `row` (posts standing on `line`'s visible part) grown beyond the line's
/// ends by the kept posts that continue it: each next post's foot within
/// [`ROW_EXTENSION_POST_HEIGHTS`] of its height from the line's extension and
/// at most `reach` pixels along it from the row's last (or first) post. A
/// floor line is often found only in pieces (a rail or a post hides the slab
/// edge), and a row that ends with its line's piece would hide the gap of a
/// missing post just beyond it.
fn extend_row(line: &FloorLine, kept: &[BBox], mut row: Vec<BBox>, reach: f32) -> Vec<BBox> {
    let len = line.length();
    if row.is_empty() || len < 1e-3 || !reach.is_finite() {
        return row;
    }
    // Each kept post's position along the line in pixels, when it lies on its extension.
    let mut rest: Vec<(f32, BBox)> = kept
        .iter()
        .filter(|b| !row.contains(b))
        .filter(|b| line.distance_to(b.bottom_center()) < ROW_EXTENSION_POST_HEIGHTS * b.h)
        .map(|b| (line.param_of(b.bottom_center()) * len, *b))
        .collect();
    rest.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut lo, mut hi) = row
        .iter()
        .map(|b| line.param_of(b.bottom_center()) * len)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), u| {
            (l.min(u), h.max(u))
        });
    for &(u, b) in &rest {
        if u > hi && u - hi <= reach {
            row.push(b);
            hi = u;
        }
    }
    for &(u, b) in rest.iter().rev() {
        if u < lo && lo - u <= reach {
            row.push(b);
            lo = u;
        }
    }
    row
}

/// Whether `line` lies within [`TWIN_LINE_POST_HEIGHTS`] post heights (the
/// larger of `post_h` and the searched line's) of a line of `searched` at its
/// midpoint: the other edge of the same slab.
fn is_twin(searched: &[(FloorLine, f32)], line: &FloorLine, post_h: f32) -> bool {
    let mid = line.point_at(0.5);
    searched.iter().any(|(l, h)| {
        l.y_at(mid.x)
            .is_some_and(|y| (y - mid.y).abs() < TWIN_LINE_POST_HEIGHTS * h.max(post_h))
    })
}

/// Whether `line` runs through [`RAIL_MIN_POSTS`] or more kept posts above
/// their feet: a rail of their guardrail, not a slab edge.
fn is_rail(line: &FloorLine, kept: &[BBox]) -> bool {
    let crossing = kept
        .iter()
        .filter(|b| {
            let c = b.center();
            (0.0..=1.0).contains(&line.param_of(c))
                && line.y_at(c.x).is_some_and(|y| {
                    y > b.y + RAIL_CROSSING_TOP * b.h && y < b.y2() - RAIL_CROSSING_FOOT * b.h
                })
        })
        .count();
    crossing >= RAIL_MIN_POSTS
}

/// Every open span of the floor lines that may hold an unprotected edge, with
/// the openness of the floor behind it ([`SpacingOutput::edge_candidates`]).
/// A line is searched when it is no rail ([`is_rail`]), looks like a slab edge
/// (well supported, as rails and sills make weak lines, or with posts on its
/// slab) and is not the twin of a line already searched a few pixels away;
/// with the kept posts of its slab ([`slab_posts`]). Of a slab's lines the
/// top one is searched ([`slab_top`]): the edge of the floor people stand on,
/// where the posts' feet are. `scales[i]` belongs to `floors[i]`.
fn edge_candidates(
    model: &SpacingModel,
    img: &RgbImage,
    floors: &[FloorLine],
    vp: Option<&VanishingPoint>,
    kept: &[BBox],
    scales: &[LineScale],
) -> Vec<railwatch_spacing::UnprotectedEdge> {
    let max_support = floors.iter().map(|f| f.support).fold(0.0f32, f32::max);
    // Floor lines already searched, to skip the other edge of the same slab.
    let mut searched: Vec<(FloorLine, f32)> = Vec::new();
    let mut out = Vec::new();
    for (i, (line, scale)) in floors.iter().zip(scales).enumerate() {
        if is_rail(line, kept) {
            continue;
        }
        let post_h = scale.post_h;
        let mut on_slab = slab_posts(line, kept, post_h);
        let strong = line.support >= HAZARD_MIN_SUPPORT_SHARE * max_support || on_slab.len() >= 2;
        if !strong || is_twin(&searched, line, post_h) {
            continue;
        }
        let top = slab_top(floors, i, post_h, kept, &searched);
        let (line, scale) = (&floors[top], scales[top]);
        searched.push((*line, post_h));
        if top != i {
            on_slab = slab_posts(line, kept, post_h);
        }
        out.extend(railwatch_spacing::edge_candidates(
            model,
            img,
            line,
            vp,
            &on_slab,
            scale.module_px,
            post_h,
        ));
    }
    out
}

/// The top edge of the slab `floors[i]` belongs to: the highest line in the
/// image within [`TWIN_LINE_POST_HEIGHTS`] post heights above it (at its
/// midpoint), running along most of it, that is no rail and not yet
/// `searched`; `i` itself when there is none.
///
/// A slab shows its top edge, the bottom of its front face and often an edge
/// beam a fraction of a post height apart, and the lower ones are often the
/// stronger lines (a lit face over a shadow). Searched on the lower line, an
/// open span was reported half a post height or more below the labelled edge:
/// on the d1080t scenes with the d50m model, 8.7 k of the 29.1 k pixels of
/// falsely reported length lay 0.4-1.3 post heights below a labelled open edge
/// whose own line the floor stage had found.
fn slab_top(
    floors: &[FloorLine],
    i: usize,
    post_h: f32,
    kept: &[BBox],
    searched: &[(FloorLine, f32)],
) -> usize {
    let line = &floors[i];
    let mid = line.point_at(0.5);
    let mut best = (i, mid.y);
    for (j, other) in floors.iter().enumerate() {
        let Some(y) = other.y_at(mid.x) else {
            continue;
        };
        let above = mid.y - y;
        if j == i || above <= 0.0 || above >= TWIN_LINE_POST_HEIGHTS * post_h || y >= best.1 {
            continue;
        }
        // Along most of the line: the other's ends projected on it.
        let (t1, t2) = (line.param_of(other.p1), line.param_of(other.p2));
        let overlap = (t1.max(t2).min(1.0) - t1.min(t2).max(0.0)).max(0.0);
        if overlap < 0.5 || is_rail(other, kept) || is_twin(searched, other, post_h) {
            continue;
        }
        best = (j, y);
    }
    best.0
}

/// The floor filter and then [`run`] on a detector's output for one image,
/// with the floors and horizontal vanishing point of its `analysis`; returns
/// the detections the filter kept (which [`SpacingOutput::kept`] indexes) and
/// the stage's output.
pub fn run_on_detections(
    model: &SpacingModel,
    img: &RgbImage,
    analysis: &FloorAnalysis,
    dets: &[Detection],
    reserve: &[Detection],
    tol: &FloorTolerance,
) -> (Vec<Detection>, SpacingOutput) {
    let (kept, _) = railwatch_floors::floor_filter(dets.to_vec(), &analysis.floors, tol);
    let vp = horizontal_vp(analysis);
    let out = run(
        model,
        img,
        &analysis.floors,
        vp.as_ref(),
        &kept,
        reserve,
        tol,
    );
    (kept, out)
}

/// The training floors of one image: labelled slab edges when the record has them,
/// else the detected floors; each with the posts standing on it.
fn training_floors(
    rec: Option<&railwatch_core::ImageRecord>,
    li: &LabelledImage,
    analysis: &FloorAnalysis,
    tol: &FloorTolerance,
) -> Vec<FloorPosts> {
    // Each line with whether its gaps may be learnt from: a line seen almost
    // edge-on (don't-care) still takes its posts, so that they do not join a
    // neighbour's row, but its foreshortened gaps are not learnt.
    type Lines = (Vec<(FloorLine, bool)>, Option<VanishingPoint>);
    let labelled: Option<Lines> = rec.and_then(|r| {
        let lines = r.floor_lines()?;
        let vp = r
            .vanishing_point()
            .map(|h| VanishingPoint { h, support: 1.0 });
        Some((
            lines
                .iter()
                .filter(|l| l.state != EdgeState::Enclosed)
                .map(|l| (FloorLine::new(l.p1, l.p2, 1.0), !l.is_ignored()))
                .collect(),
            vp,
        ))
    });
    let (lines, vp) = labelled.unwrap_or_else(|| {
        let lines = analysis.floors.iter().map(|l| (*l, true)).collect();
        (lines, horizontal_vp(analysis))
    });
    let geometry: Vec<FloorLine> = lines.iter().map(|l| l.0).collect();
    // Don't-care posts (half hidden, cut by the border) still stand in the sequence.
    let all: Vec<BBox> = li.posts.iter().chain(&li.ignored).copied().collect();
    let dets: Vec<Detection> = all
        .iter()
        .map(|b| Detection::new(*b, 1.0, railwatch_core::DetectorKind::Svm))
        .collect();
    let groups = railwatch_spacing::group_by_floor(&dets, &geometry, |d| tol.tol_px(d.bbox.h));
    groups
        .into_iter()
        .enumerate()
        .filter(|(fi, g)| g.len() >= 2 && lines[*fi].1)
        .map(|(fi, g)| FloorPosts {
            line: geometry[fi],
            vp,
            posts: g.iter().map(|&i| all[i]).collect(),
        })
        .collect()
}

/// Marks which detections match a labelled post (greedy by score, IoU >= 0.5).
fn match_flags(dets: &[Detection], posts: &[BBox]) -> Vec<bool> {
    let mut order: Vec<usize> = (0..dets.len()).collect();
    order.sort_by(|a, b| dets[*b].score.total_cmp(&dets[*a].score));
    let mut used = vec![false; posts.len()];
    let mut flags = vec![false; dets.len()];
    for i in order {
        let best = posts
            .iter()
            .enumerate()
            .filter(|(j, _)| !used[*j])
            .map(|(j, p)| (j, dets[i].bbox.iou(p)))
            .filter(|(_, iou)| *iou >= 0.5)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((j, _)) = best {
            used[j] = true;
            flags[i] = true;
        }
    }
    flags
}

/// Tuning cases of the training images: per floor with at least two detections, the
/// floor-filtered detections `dets[i]` of image `i` with their match flags; and the
/// counts the spacing stage cannot change (true and false detections on no such
/// floor, labelled posts no detection matches).
pub fn tune_cases(
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    dets: &[Vec<Detection>],
    tol: &FloorTolerance,
) -> (Vec<TuneCase>, TuneScore) {
    let mut outside = TuneScore::default();
    let mut cases = Vec::new();
    for ((li, a), d) in images.iter().zip(analyses).zip(dets) {
        let (kept, _) = railwatch_floors::floor_filter(d.clone(), &a.floors, tol);
        let flags = match_flags(&kept, &li.posts);
        let n_true = flags.iter().filter(|f| **f).count();
        outside.fn_ += li.posts.len().saturating_sub(n_true);
        let vp = horizontal_vp(a);
        let groups = railwatch_spacing::group_by_floor(&kept, &a.floors, |d| tol.tol_px(d.bbox.h));
        let mut in_case = vec![false; kept.len()];
        for (fi, g) in groups.into_iter().enumerate() {
            if g.len() < 2 {
                continue;
            }
            for &i in &g {
                in_case[i] = true;
            }
            cases.push(TuneCase {
                line: a.floors[fi],
                vp,
                dets: g.iter().map(|&i| kept[i]).collect(),
                is_post: g.iter().map(|&i| flags[i]).collect(),
            });
        }
        for (i, &f) in flags.iter().enumerate() {
            if !in_case[i] {
                if f {
                    outside.tp += 1;
                } else {
                    outside.fp += 1;
                }
            }
        }
    }
    (cases, outside)
}

/// Candidate evidence ratios, most permissive (no rule) first.
const EVIDENCE_RATIOS: [Option<f32>; 8] = [
    None,
    Some(1.0),
    Some(0.8),
    Some(0.65),
    Some(0.5),
    Some(0.4),
    Some(0.3),
    Some(0.2),
];

/// Responsibilities of the multi-module components a gap needs to be called
/// missing posts, tried by [`tune_missing`], the model's own (0.5) first. With
/// the mixture of the README's training scenes they call a gap missing posts
/// from about 1.85, 1.75, 1.65, 1.6, 1.5, 1.4 and 1.3 modules on.
const MIN_RESPONSIBILITIES: [f64; 7] = [0.5, 0.35, 0.2, 0.15, 0.1, 0.07, 0.045];

/// The responsibility a gap needs (see
/// [`railwatch_spacing::DetectorTuning::min_responsibility`]) and the evidence
/// ratio (see [`railwatch_spacing::DetectorTuning::missing_evidence_ratio`])
/// with the best missing-post F1 on the training images that label missing
/// posts, both from `spacing`'s tuning for the detector of `dets` when no
/// image labels them. A setting must beat the ones tried before it (the model's
/// own responsibility first, no evidence rule first) to be chosen.
fn tune_missing(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    dets: &[Vec<Detection>],
    spacing: &SpacingModel,
    tol: &FloorTolerance,
) -> (Option<f64>, Option<f32>) {
    let Some(kind) = dets.iter().flatten().next().map(|d| d.detector) else {
        return (None, None);
    };
    let base = spacing.tuning_for(kind);
    let truths: Vec<Option<Vec<BBox>>> = images
        .iter()
        .map(|li| {
            ds.images
                .iter()
                .find(|r| r.id == li.image_id)
                .and_then(|r| r.missing_posts())
        })
        .collect();
    if truths.iter().all(Option::is_none) {
        return (base.min_responsibility, base.missing_evidence_ratio);
    }
    let mut m = spacing.clone();
    let mut best: (Option<f64>, Option<f32>, f64) = (None, None, f64::NEG_INFINITY);
    for (k, &r) in MIN_RESPONSIBILITIES.iter().enumerate() {
        let min_responsibility = (k > 0).then_some(r);
        m.set_tuning(railwatch_spacing::DetectorTuning {
            min_responsibility,
            ..base
        });
        let per_image: Vec<ImageSlots> = images
            .par_iter()
            .zip(analyses)
            .zip(dets)
            .zip(&truths)
            .filter_map(|(((li, a), d), truth)| {
                let truth = truth.as_ref()?;
                let (_, out) = run_on_detections(&m, &li.image, a, d, &[], tol);
                Some((out.missing_candidates, truth))
            })
            .collect();
        let (ratio, f) = best_evidence_ratio(&per_image);
        if f > best.2 + 1e-9 {
            best = (min_responsibility, ratio, f);
        }
    }
    (best.0, best.1)
}

/// One training image's missing-post candidates with their evidence ratios, and
/// its labelled missing posts.
type ImageSlots<'a> = (Vec<(BBox, Option<f32>)>, &'a Vec<BBox>);

/// The evidence ratio of [`EVIDENCE_RATIOS`] with the best missing-post F1 over
/// `per_image` (candidates with their ratios, labelled missing posts), and that F1.
fn best_evidence_ratio(per_image: &[ImageSlots]) -> (Option<f32>, f64) {
    let f1_of = |max: Option<f32>| {
        let (mut tp, mut fp, mut fn_) = (0usize, 0usize, 0usize);
        for (cands, truth) in per_image {
            let pred: Vec<BBox> = cands
                .iter()
                .filter(|(_, r)| match (r, max) {
                    (Some(r), Some(m)) => *r <= m,
                    _ => true,
                })
                .map(|(b, _)| *b)
                .collect();
            let pm = railwatch_data::eval::match_points(&pred, truth);
            tp += pm.tp;
            fp += pm.fp;
            fn_ += pm.fn_;
        }
        if tp == 0 {
            0.0
        } else {
            2.0 * tp as f64 / (2 * tp + fp + fn_) as f64
        }
    };
    let mut best = (None, f1_of(None));
    for r in EVIDENCE_RATIOS.into_iter().skip(1) {
        let f = f1_of(r);
        if f > best.1 {
            best = (r, f);
        }
    }
    best
}

/// Recover scores tried by [`tune_recover`], as offsets below the detector's
/// operating threshold (on its second stage's log-odds).
const RECOVER_OFFSETS: [f32; 8] = [0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0];

/// Post F1 (strict, IoU 0.5) plus missing-post F1 of the spacing stage on the
/// training images, the detector's reserve checked at the recover score that
/// `spacing` holds for it.
fn recover_objective(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    run_: &DetectorRun,
    spacing: &SpacingModel,
    tol: &FloorTolerance,
) -> f64 {
    let per_image: Vec<(ImageEval, Option<PointMatch>)> = images
        .par_iter()
        .zip(analyses)
        .zip(run_.dets.par_iter().zip(&run_.reserve))
        .map(|((li, a), (d, r))| {
            let (kept, out) = run_on_detections(spacing, &li.image, a, d, r, tol);
            let mut final_: Vec<(BBox, f32)> = out
                .kept
                .iter()
                .map(|&i| (kept[i].bbox, kept[i].score))
                .collect();
            final_.extend(out.recovered.iter().map(|c| (c.bbox, c.score)));
            let truth = ds
                .images
                .iter()
                .find(|rec| rec.id == li.image_id)
                .and_then(|rec| rec.missing_posts());
            let pm = truth.map(|t| railwatch_data::eval::match_points(&out.missing_posts, &t));
            (
                ImageEval {
                    gt: li.posts.clone(),
                    ignored: li.ignored.clone(),
                    dets: final_,
                },
                pm,
            )
        })
        .collect();
    let evals: Vec<ImageEval> = per_image.iter().map(|(e, _)| e.clone()).collect();
    let posts = railwatch_data::eval::evaluate(&evals, 0.5).strict.f1;
    let (mut tp, mut fp, mut fn_) = (0, 0, 0);
    for pm in per_image.iter().filter_map(|(_, p)| p.as_ref()) {
        tp += pm.tp;
        fp += pm.fp;
        fn_ += pm.fn_;
    }
    let missing = if tp == 0 {
        0.0
    } else {
        2.0 * tp as f64 / (2 * tp + fp + fn_) as f64
    };
    posts + missing
}

/// The recover score (see [`railwatch_spacing::DetectorTuning::recover_score`])
/// with the best summed post and missing-post F1 on the training images, or
/// `None` (slots not checked) when no score beats not checking them.
fn tune_recover(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    run_: &DetectorRun,
    threshold: f32,
    spacing: &SpacingModel,
    tol: &FloorTolerance,
) -> Option<f32> {
    if run_.reserve.iter().all(Vec::is_empty) {
        return None;
    }
    let mut m = spacing.clone();
    let base = m.tuning_for(run_.kind);
    let mut best = (None, f64::NEG_INFINITY);
    for score in std::iter::once(None).chain(RECOVER_OFFSETS.iter().map(|o| Some(threshold - o))) {
        m.set_tuning(railwatch_spacing::DetectorTuning {
            recover_score: score,
            ..base
        });
        let f = recover_objective(ds, images, analyses, run_, &m, tol);
        if f > best.1 + 1e-9 {
            best = (score, f);
        }
    }
    best.0
}

/// What one detector proposed on the training images, for [`fit_spacing_with`].
#[derive(Debug, Clone)]
pub struct DetectorRun {
    pub kind: DetectorKind,
    /// The detector's operating threshold.
    pub threshold: f32,
    /// Per image: the detections at the operating threshold.
    pub dets: Vec<Vec<Detection>>,
    /// Per image: the candidates below it that the second stage scored
    /// (empty for a detector without one).
    pub reserve: Vec<Vec<Detection>>,
}

impl DetectorRun {
    /// Runs `kind`'s detector of `model` on `images`; `None` when the model lacks it.
    pub fn new(
        model: &Model,
        kind: DetectorKind,
        images: &[LabelledImage],
        progress: &dyn Progress,
    ) -> Option<Self> {
        let det = detector_of(model, kind)?;
        let threshold = det.threshold();
        let all = model.candidate_detector(kind);
        progress.start(
            &format!("{kind} on the training images"),
            images.len() as u64,
        );
        let (dets, reserve): (Vec<_>, Vec<_>) = images
            .par_iter()
            .map(|li| {
                let out = match &all {
                    Some(all) => split_reserve(all.detect(&li.image), threshold),
                    None => (det.detect(&li.image), Vec::new()),
                };
                progress.inc(1);
                out
            })
            .unzip();
        progress.finish();
        Some(Self {
            kind,
            threshold,
            dets,
            reserve,
        })
    }

    /// The run of `kind`'s detector of `model` whose scored candidates, per
    /// image, are `all` (as the detector with its second stage reports them
    /// below its threshold, for example the second stage's out-of-fold
    /// candidates of the training images); `None` when the model lacks the
    /// detector.
    pub fn from_candidates(
        model: &Model,
        kind: DetectorKind,
        all: Vec<Vec<Detection>>,
    ) -> Option<Self> {
        let threshold = detector_of(model, kind)?.threshold();
        let (dets, reserve) = all.into_iter().map(|a| split_reserve(a, threshold)).unzip();
        Some(Self {
            kind,
            threshold,
            dets,
            reserve,
        })
    }
}

/// `kind`'s detector of `model`, if it has one.
fn detector_of(model: &Model, kind: DetectorKind) -> Option<&dyn railwatch_detect::Detector> {
    match kind {
        DetectorKind::Cascade => Some(model.cascade.as_ref()?),
        DetectorKind::Svm => Some(model.svm.as_ref()?),
    }
}

/// Splits every scored candidate into the detections at `threshold` and the reserve below it.
pub fn split_reserve(all: Vec<Detection>, threshold: f32) -> (Vec<Detection>, Vec<Detection>) {
    all.into_iter().partition(|d| d.score >= threshold)
}

/// [`fit_spacing`] with the detections of the training images already made
/// (one [`DetectorRun`] per detector).
///
/// # Errors
/// A message when the training labels have too few neighbouring posts for a mixture.
pub fn fit_spacing_with(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    model: &Model,
    runs: &[DetectorRun],
    enclosed: Option<&EnclosedImages>,
    progress: &dyn Progress,
) -> Result<SpacingModel, String> {
    let tol = model.floors.tolerance;
    let rec_of = |id: u64| ds.images.iter().find(|r| r.id == id);
    let floors: Vec<FloorPosts> = images
        .iter()
        .zip(analyses)
        .flat_map(|(li, a)| training_floors(rec_of(li.image_id), li, a, &tol))
        .collect();
    let mut spacing =
        SpacingModel::fit(&floors, &SpacingConfig::default()).map_err(|e| e.to_string())?;
    progress.message(&format!(
        "spacing mixture: {} components (BIC over 1-6), module at {:.2} of the median gap, {} gaps from {} floors",
        spacing.gmm.components.len(),
        spacing.module,
        spacing.training_gaps.len(),
        floors.len()
    ));

    // Open or enclosed: labelled edge states, where the data set has them.
    let mut samples = Vec::new();
    for li in images {
        let Some(rec) = rec_of(li.image_id) else {
            continue;
        };
        let Some(lines) = rec.floor_lines() else {
            continue;
        };
        let post_h =
            median(li.posts.iter().map(|b| b.h).collect()).unwrap_or(rec.height as f32 * 0.03);
        for l in lines.iter().filter(|l| !l.is_ignored()) {
            let line = FloorLine::new(l.p1, l.p2, 1.0);
            let (features, inside) = spacing.openness.features(&li.image, &line, post_h);
            if inside >= spacing.openness.min_inside {
                samples.push((features, l.state != EdgeState::Enclosed));
            }
        }
    }
    if !samples.is_empty() {
        spacing.openness = railwatch_spacing::fit_openness(&spacing.openness, &samples, 1.0);
        // A missed open edge costs more than a second look at a facade: lean to "open".
        spacing.openness.threshold = OPEN_EDGE_THRESHOLD;
        progress.message(&format!(
            "open/enclosed edge classifier fitted on {} labelled edges",
            samples.len()
        ));
    }

    // Tune on what each detector really proposes on the training images: scores are
    // on each detector's own scale, so each gets its own parameters.
    for r in runs {
        let (kind, d) = (&r.kind, &r.dets);
        let (cases, outside) = tune_cases(images, analyses, d, &tol);
        if cases.is_empty() {
            continue;
        }
        let (t, score) = railwatch_spacing::tune_detector(
            &spacing,
            *kind,
            &cases,
            &outside,
            &DetectorGrid::default(),
        );
        spacing.set_tuning(t);
        let (min_responsibility, ratio) = tune_missing(ds, images, analyses, d, &spacing, &tol);
        let t = railwatch_spacing::DetectorTuning {
            missing_evidence_ratio: ratio,
            min_responsibility,
            ..t
        };
        spacing.set_tuning(t);
        let recover = tune_recover(ds, images, analyses, r, r.threshold, &spacing, &tol);
        let t = railwatch_spacing::DetectorTuning {
            recover_score: recover,
            ..t
        };
        spacing.set_tuning(t);
        progress.message(&format!(
            "spacing tuned for the {kind} on {} floors: threshold {:.3}, score weight {:.3}, keep score {}, floors of {}+ detections; training F1 {:.3}; missing posts need a gap the mixture's multi-module components hold {:.3} of and a slot evidence ratio of at most {}",
            cases.len(),
            t.threshold,
            t.score_weight,
            t.keep_score.map_or("none".to_string(), |s| format!("{s:.3}")),
            t.min_dets,
            score.f1,
            t.min_responsibility
                .unwrap_or(spacing.hazards.min_responsibility),
            t.missing_evidence_ratio.map_or("any".to_string(), |r| format!("{r:.2}")),
        ));
        progress.message(&format!(
            "{kind}: candidates in a missing post's slot are kept as posts {}",
            t.recover_score
                .map_or("never (no score helped)".to_string(), |s| format!(
                    "from a score of {s:.3} (operating threshold {:.3})",
                    r.threshold
                )),
        ));
    }
    // Last, the edge classifier on the spans the stage really considers (the
    // cascade's, the paper's detector, when there is one).
    if let Some(r) = runs.first() {
        let enclosed = enclosed.filter(|e| e.run.kind == r.kind);
        match fit_edge_classifier(ds, images, analyses, r, enclosed, &spacing, &tol) {
            Ok((m, what)) => {
                progress.message(&format!(
                    "unprotected-edge classifier refitted on the {}'s {what}, threshold {:.2}",
                    r.kind, m.threshold
                ));
                spacing.openness = m;
            }
            Err(why) => progress.message(&why),
        }
    }
    Ok(spacing)
}

/// Images that hold no unprotected edge (finished facades, fully guarded
/// floors), with their floor analyses and a detector's output on them: every
/// open span the spacing stage finds in them is a negative example for the
/// unprotected-edge classifier (see [`fit_spacing_with`]).
pub struct EnclosedImages {
    pub images: Vec<LabelledImage>,
    pub analyses: Vec<FloorAnalysis>,
    pub run: DetectorRun,
}

/// Weight of an enclosed image's span per pixel of length, against a training
/// span's 1. On the real drone frames of a finished building (two sweeps as
/// negatives, the third held out) 0.5 cut the held-out candidates flagged from
/// 71 % to 9 % of their length, while the training F1 of the edges fell from
/// 0.59 to 0.50 (1.0: 2 % flagged, F1 0.43).
const ENCLOSED_WEIGHT: f32 = 0.5;

/// Fewest candidate spans on labelled open spans to refit the edge classifier
/// on (nine weights): below, the fit on labelled edges is kept.
const MIN_OPEN_SPANS: usize = 20;

/// Thresholds of `P(open)` tried by [`fit_edge_classifier`].
const EDGE_THRESHOLDS: [f32; 11] = [0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9];

/// The open/enclosed classifier refitted on the edges the spacing stage really
/// considers: every open span of the detected floors of the training images
/// (with `run_`'s detections), labelled by whether it lies on a labelled open
/// span (more than half of its length within the evaluation's tolerance,
/// half a post height).
/// Fitted on labelled floor lines alone, the classifier never saw what most
/// candidate spans lie on: lines that are no slab edge at all (rails, sills,
/// the ground, other buildings; 91 % of the reported length on the d1080 test
/// scenes before). The linear model weighs samples by length; the trees that
/// decide (`OpennessModel::trees`) count each span once; the threshold is the
/// one with the best length F1 on the training images. Returns the model and
/// what it was fitted on, or why it was not refitted (too few spans on open
/// spans, or no labelled floors).
fn fit_edge_classifier(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    run_: &DetectorRun,
    enclosed: Option<&EnclosedImages>,
    spacing: &SpacingModel,
    tol: &FloorTolerance,
) -> Result<(railwatch_spacing::OpennessModel, String), String> {
    // Per image: the candidates and the labelled open spans.
    type Cands = (
        Vec<railwatch_spacing::UnprotectedEdge>,
        Vec<[Point; 2]>,
        Vec<[Point; 2]>,
        f32,
    );
    let per_image: Vec<Cands> = images
        .par_iter()
        .zip(analyses)
        .zip(run_.dets.par_iter().zip(&run_.reserve))
        .filter_map(|((li, a), (d, reserve))| {
            let rec = ds.images.iter().find(|r| r.id == li.image_id)?;
            let (truth, dont_care) = crate::evaluation::open_spans_of(&rec.floor_lines()?);
            let (_, out) = run_on_detections(spacing, &li.image, a, d, reserve, tol);
            let posts: Vec<BBox> = li.posts.iter().chain(&li.ignored).copied().collect();
            let tol_px = crate::evaluation::edge_tolerance_px(&posts, li.image.height());
            Some((out.edge_candidates, truth, dont_care, tol_px))
        })
        .collect();
    let mut samples = Vec::new();
    for (cands, truth, dont_care, tol_px) in &per_image {
        for c in cands {
            if !c.openness.reliable {
                continue;
            }
            let m = railwatch_data::eval::match_segments_with(
                &[c.span.segment],
                truth,
                dont_care,
                *tol_px,
            );
            // A span lying mostly on a don't-care line teaches nothing.
            let len = f64::from(c.span.segment[0].distance(c.span.segment[1]));
            if m.predicted_px < 0.5 * len {
                continue;
            }
            samples.push((
                c.openness.features,
                m.precision() > 0.5,
                m.predicted_px as f32,
            ));
        }
    }
    let n_open = samples.iter().filter(|s| s.1).count();
    if n_open < MIN_OPEN_SPANS {
        return Err(format!(
            "unprotected-edge classifier kept as fitted on labelled edges: only {n_open} of the {} candidate spans of the training images lie on open spans (it needs {MIN_OPEN_SPANS})",
            samples.len()
        ));
    }
    // Images known to hold no unprotected edge: every span is a negative.
    let negatives: Vec<Vec<railwatch_spacing::UnprotectedEdge>> = enclosed
        .map(|e| {
            e.images
                .par_iter()
                .zip(&e.analyses)
                .zip(e.run.dets.par_iter().zip(&e.run.reserve))
                .map(|((li, a), (d, reserve))| {
                    run_on_detections(spacing, &li.image, a, d, reserve, tol)
                        .1
                        .edge_candidates
                })
                .collect()
        })
        .unwrap_or_default();
    for c in negatives.iter().flatten().filter(|c| c.openness.reliable) {
        let len = c.span.segment[0].distance(c.span.segment[1]);
        samples.push((c.openness.features, false, ENCLOSED_WEIGHT * len));
    }
    let linear =
        railwatch_spacing::openness::fit_openness_weighted(&spacing.openness, &samples, 1.0);
    // The trees decide (see `OpennessModel::trees`); the linear model stays
    // in the file for the record.
    let tree_samples: Vec<(railwatch_spacing::EdgeFeatures, bool)> =
        samples.iter().map(|s| (s.0, s.1)).collect();
    let mut fitted = railwatch_spacing::fit_openness_trees(
        &linear,
        &tree_samples,
        &railwatch_spacing::openness_trees_config(),
    );
    let f1_at = |t: f32| {
        let mut total = railwatch_data::eval::SegmentMatch::default();
        for (cands, truth, dont_care, tol_px) in &per_image {
            let pred: Vec<[Point; 2]> = cands
                .iter()
                .filter(|c| !c.openness.reliable || fitted.p_open(&c.openness.features) >= t)
                .map(|c| c.span.segment)
                .collect();
            total += railwatch_data::eval::match_segments_with(&pred, truth, dont_care, *tol_px);
        }
        // What is flagged on the enclosed images is wrong, at their weight.
        for c in negatives.iter().flatten() {
            if !c.openness.reliable || fitted.p_open(&c.openness.features) >= t {
                let len = f64::from(c.span.segment[0].distance(c.span.segment[1]));
                total.predicted_px += f64::from(ENCLOSED_WEIGHT) * len;
            }
        }
        total.f1()
    };
    let best = EDGE_THRESHOLDS.into_iter().map(|t| (t, f1_at(t))).fold(
        (OPEN_EDGE_THRESHOLD, f64::MIN),
        |b, x| if x.1 > b.1 { x } else { b },
    );
    fitted.threshold = best.0;
    let what = format!(
        "{} candidate spans of the training images ({n_open} on open spans){}; boosted trees decide",
        samples.len() - negatives.iter().map(Vec::len).sum::<usize>(),
        enclosed.map_or(String::new(), |e| format!(
            " and those of {} images without unprotected edges",
            e.images.len()
        ))
    );
    Ok((fitted, what))
}

/// Fits the spacing model of `model`'s training run; see the module documentation.
///
/// # Errors
/// A message when the training labels have too few neighbouring posts for a mixture.
///
/// `enclosed` are images known to hold no unprotected edge, with their floor
/// analyses (see [`EnclosedImages`]); they may be empty.
///
/// `known` are detector runs on `images` already at hand, used for a
/// detector with a second stage instead of running it again: training
/// passes the second stages' out-of-fold candidates
/// ([`railwatch_detect::rescore::RescoreReport::out_of_fold`]), so that the
/// spacing stage is tuned on detections as good as on new images, not on the
/// final trees' near-perfect scoring of their own training images.
pub fn fit_spacing(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    model: &Model,
    mut known: Vec<DetectorRun>,
    enclosed: (Vec<LabelledImage>, Vec<FloorAnalysis>),
    progress: &dyn Progress,
) -> Result<SpacingModel, String> {
    let runs: Vec<DetectorRun> = [DetectorKind::Cascade, DetectorKind::Svm]
        .into_iter()
        .filter_map(|kind| match known.iter().position(|r| r.kind == kind) {
            Some(i) if model.has_second_stage(kind) => Some(known.swap_remove(i)),
            _ => DetectorRun::new(model, kind, images, progress),
        })
        .collect();
    let (e_images, e_analyses) = enclosed;
    let enclosed = match runs.first() {
        Some(r) if !e_images.is_empty() => DetectorRun::new(model, r.kind, &e_images, progress)
            .map(|run| EnclosedImages {
                images: e_images,
                analyses: e_analyses,
                run,
            }),
        _ => None,
    };
    fit_spacing_with(
        ds,
        images,
        analyses,
        model,
        &runs,
        enclosed.as_ref(),
        progress,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_spacing::DetectorTuning;

    fn post(x: f32, y: f32, h: f32) -> BBox {
        BBox::new(x - 2.0, y - h, 4.0, h)
    }

    /// A mixture fitted on floors with posts every 40 px and a double gap on
    /// every other floor.
    fn model(recover_score: Option<f32>) -> SpacingModel {
        let floors: Vec<FloorPosts> = (0..20)
            .map(|k| {
                let y = 100.0 + 20.0 * k as f32;
                let mut xs: Vec<f32> = (0..12)
                    .map(|i| 50.0 + 40.0 * i as f32 + ((i * 7 + k) % 5) as f32 * 0.8)
                    .collect();
                if k % 2 == 0 {
                    xs.remove(5);
                }
                FloorPosts {
                    line: FloorLine::new(Point::new(0.0, y), Point::new(600.0, y), 1.0),
                    vp: None,
                    posts: xs.iter().map(|&x| post(x, y, 18.0)).collect(),
                }
            })
            .collect();
        let mut m = SpacingModel::fit(&floors, &SpacingConfig::default()).unwrap();
        m.set_tuning(DetectorTuning {
            detector: DetectorKind::Svm,
            threshold: m.threshold,
            score_weight: m.score_weight,
            keep_score: None,
            min_dets: 0,
            missing_evidence_ratio: None,
            recover_score,
            min_responsibility: None,
        });
        m
    }

    fn det(x: f32, score: f32) -> Detection {
        Detection::new(post(x, 300.0, 18.0), score, DetectorKind::Svm)
    }

    #[test]
    fn the_slot_candidate_is_the_best_one_standing_in_it() {
        let slot = post(220.0, 300.0, 18.0);
        let reserve = [
            det(221.0, -0.5),
            det(219.0, -0.2),
            // Too far across, too short, standing too high.
            det(240.0, 3.0),
            Detection::new(BBox::new(218.0, 290.0, 4.0, 10.0), 3.0, DetectorKind::Svm),
            Detection::new(BBox::new(218.0, 270.0, 4.0, 18.0), 3.0, DetectorKind::Svm),
        ];
        let c = recover_candidate(&slot, &reserve).unwrap();
        assert_eq!(c.score, -0.2);
        assert!(recover_candidate(&slot, &reserve[2..]).is_none());
    }

    #[test]
    fn a_row_grows_beyond_its_end_by_weak_candidates_and_finds_the_gap_there() {
        let img = RgbImage::new(1000, 400);
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let dets: Vec<Detection> = [100.0, 140.0, 180.0, 220.0, 260.0]
            .iter()
            .map(|&x| det(x, 1.0))
            .collect();
        // One module beyond the last post, then two more (a post missing at
        // 340), then a far one; before the first post one below the score.
        let reserve = [
            det(300.0, -0.5),
            det(381.0, -0.3),
            det(600.0, -0.1),
            det(60.0, -2.0),
        ];
        let tol = FloorTolerance::default();
        let near = |x: f32| move |b: &BBox| (b.bottom_center().x - x).abs() < 4.0;

        let grown = run(
            &model(Some(-1.0)),
            &img,
            &[line],
            None,
            &dets,
            &reserve,
            &tol,
        );
        assert_eq!(grown.recovered, vec![reserve[0], reserve[1]], "{grown:?}");
        assert!(grown.missing_posts.iter().any(near(340.0)), "{grown:?}");
        assert_eq!(grown.missing_posts.len(), 1, "{grown:?}");

        // Without a recover score the detector's candidates are not looked at.
        let plain = run(&model(None), &img, &[line], None, &dets, &reserve, &tol);
        assert!(
            plain.recovered.is_empty() && plain.missing_posts.is_empty(),
            "{plain:?}"
        );
    }

    #[test]
    fn a_long_gap_is_grown_into_from_both_sides_by_single_modules() {
        let img = RgbImage::new(1000, 400);
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let dets: Vec<Detection> = [100.0, 140.0, 180.0, 420.0, 460.0]
            .iter()
            .map(|&x| det(x, 1.0))
            .collect();
        // A module in from each side of the six-module gap, and one two modules
        // on from the first: inside a gap only single steps are taken.
        let reserve = [det(220.0, -0.5), det(300.0, -0.5), det(380.0, -0.5)];
        let tol = FloorTolerance::default();
        // Every detection protected, as the tuned models protect theirs: the
        // toy mixture's selection would drop one side of the gap.
        let mut m = model(Some(-1.0));
        let t = m.tuning_for(DetectorKind::Svm);
        m.set_tuning(DetectorTuning {
            keep_score: Some(0.5),
            ..t
        });
        let out = run(&m, &img, &[line], None, &dets, &reserve, &tol);
        assert_eq!(out.kept.len(), dets.len(), "{out:?}");
        assert_eq!(out.recovered, vec![reserve[0], reserve[2]], "{out:?}");
        assert!(out.missing_posts.is_empty(), "{out:?}");
    }

    #[test]
    fn a_weak_candidate_in_a_gap_is_a_recovered_post_not_a_missing_one() {
        let img = RgbImage::new(1000, 400);
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let dets: Vec<Detection> = [100.0, 140.0, 180.0, 260.0, 300.0, 340.0]
            .iter()
            .map(|&x| det(x, 1.0))
            .collect();
        let reserve = [det(221.0, -0.5), det(500.0, -0.1)];
        let tol = FloorTolerance::default();

        let run_with =
            |score: Option<f32>| run(&model(score), &img, &[line], None, &dets, &reserve, &tol);

        let without = run_with(None);
        assert!(without.recovered.is_empty());
        let near_220 = |b: &BBox| (b.bottom_center().x - 220.0).abs() < 4.0;
        assert!(without.missing_posts.iter().any(near_220), "{without:?}");

        let with = run_with(Some(-1.0));
        assert_eq!(with.recovered, vec![reserve[0]], "{with:?}");
        assert!(!with.missing_posts.iter().any(near_220), "{with:?}");

        // A recover score above the candidate's leaves the slot missing.
        let strict = run_with(Some(0.0));
        assert!(strict.recovered.is_empty());
        assert!(strict.missing_posts.iter().any(near_220));
    }

    /// Open spans of `out` overlapping `x0..x1` near height `y`.
    fn edges_over(out: &SpacingOutput, y: f32, x0: f32, x1: f32) -> usize {
        out.unprotected_edges
            .iter()
            .filter(|e| {
                let (a, b) = (e[0].x.min(e[1].x), e[0].x.max(e[1].x));
                (e[0].y - y).abs() < 3.0 && a < x1 && b > x0
            })
            .count()
    }

    #[test]
    fn edges_follow_the_posts_of_the_whole_slab_and_never_a_rail() {
        let img = RgbImage::new(1000, 400);
        // Every span counts as open behind: only the geometry decides here.
        let mut m = model(None);
        m.openness.threshold = 0.0;
        let slab = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        // The slab's other edge 6 px above, listed (searched) first.
        let upper = FloorLine::new(Point::new(0.0, 294.0), Point::new(1000.0, 294.0), 2.0);
        // The guardrail's top rail through the tops of the 40 px posts (farther
        // from the slab than its other edge is).
        let rail = FloorLine::new(Point::new(0.0, 262.0), Point::new(1000.0, 262.0), 1.5);
        let dets: Vec<Detection> = (0..8)
            .map(|i| {
                let b = post(100.0 + 40.0 * i as f32, 300.0, 40.0);
                Detection::new(b, 1.0, DetectorKind::Svm)
            })
            .collect();
        let tol = FloorTolerance::default();
        let out = run(&m, &img, &[upper, slab, rail], None, &dets, &[], &tol);
        // The posts stand nearer the lower line, yet the upper one is no open span over them.
        assert_eq!(edges_over(&out, 294.0, 110.0, 370.0), 0, "{out:?}");
        assert_eq!(edges_over(&out, 300.0, 110.0, 370.0), 0, "{out:?}");
        // Beyond the last post the slab is open.
        assert!(
            edges_over(&out, 294.0, 500.0, 1000.0) + edges_over(&out, 300.0, 500.0, 1000.0) > 0
        );
        // The rail's line runs through the posts: no edge on it at all.
        assert_eq!(edges_over(&out, 262.0, 0.0, 1000.0), 0, "{out:?}");
        // Without the posts, the rail's line is just another line.
        let bare = run(&m, &img, &[rail], None, &[], &[], &tol);
        assert!(edges_over(&bare, 262.0, 0.0, 1000.0) > 0);
    }

    #[test]
    fn an_open_edge_is_reported_on_the_slabs_top_line() {
        let img = RgbImage::new(1000, 400);
        let mut m = model(None);
        m.openness.threshold = 0.0;
        // A bare slab: the bottom of its front face 24 px below its top edge
        // (posts there would be 40 px tall), the stronger line, listed first.
        let face = FloorLine::new(Point::new(0.0, 324.0), Point::new(1000.0, 324.0), 2.0);
        let top = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let scales = [LineScale {
            module_px: 84.0,
            post_h: 40.0,
        }; 2];
        let edges = |floors: &[FloorLine]| {
            edge_candidates(&m, &img, floors, None, &[], &scales)
                .into_iter()
                .map(|e| e.span.segment)
                .collect::<Vec<_>>()
        };
        let on =
            |segs: &[[Point; 2]], y: f32| segs.iter().filter(|e| (e[0].y - y).abs() < 1.0).count();
        let both = edges(&[face, top]);
        assert_eq!((on(&both, 300.0), on(&both, 324.0)), (1, 0), "{both:?}");
        // A line a post height above is the next thing up (a rail, a sill), not
        // the same slab; nor is a short piece above.
        let far = FloorLine::new(Point::new(0.0, 284.0), Point::new(1000.0, 284.0), 1.0);
        let piece = FloorLine::new(Point::new(0.0, 305.0), Point::new(300.0, 305.0), 1.0);
        let apart = edges(&[face, far]);
        assert_eq!(on(&apart, 324.0), 1, "{apart:?}");
        let short = edges(&[face, piece]);
        assert_eq!(on(&short, 324.0), 1, "{short:?}");
        // A rail through kept posts above the line is never the slab's top.
        let kept: Vec<BBox> = (0..4)
            .map(|i| post(100.0 + 60.0 * i as f32, 324.0, 40.0))
            .collect();
        let rail = FloorLine::new(Point::new(0.0, 304.0), Point::new(1000.0, 304.0), 1.0);
        assert_eq!(slab_top(&[face, rail], 0, 40.0, &kept, &[]), 0);
        assert_eq!(slab_top(&[face, top], 0, 40.0, &[], &[]), 1);
    }

    #[test]
    fn a_post_on_the_slabs_other_edge_fills_the_gap() {
        let img = RgbImage::new(1000, 400);
        // The slab's top and bottom edges, 6 px apart; the post at 220 stands
        // nearer the top one, its neighbours nearer the bottom one.
        let bottom = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 2.0);
        let top = FloorLine::new(Point::new(0.0, 294.0), Point::new(1000.0, 294.0), 1.0);
        let mut dets: Vec<Detection> = [100.0, 140.0, 180.0, 260.0, 300.0, 340.0]
            .iter()
            .map(|&x| det(x, 1.0))
            .collect();
        let tol = FloorTolerance::default();
        let near_220 = |b: &BBox| (b.bottom_center().x - 220.0).abs() < 4.0;
        let alone = run(&model(None), &img, &[bottom, top], None, &dets, &[], &tol);
        assert!(alone.missing_posts.iter().any(near_220), "{alone:?}");

        dets.push(Detection::new(
            post(220.0, 295.0, 18.0),
            1.0,
            DetectorKind::Svm,
        ));
        let groups =
            railwatch_spacing::group_by_floor(&dets, &[bottom, top], |d| tol.tol_px(d.bbox.h));
        assert_eq!(
            groups[1],
            vec![6],
            "the test needs the post on the other line"
        );
        let out = run(&model(None), &img, &[bottom, top], None, &dets, &[], &tol);
        assert!(out.kept.contains(&6), "{out:?}");
        assert!(!out.missing_posts.iter().any(near_220), "{out:?}");
        assert!(!out.missing_candidates.iter().any(|(b, _)| near_220(b)));
    }

    #[test]
    fn a_row_split_between_a_slabs_two_lines_still_shows_its_missing_post() {
        let img = RgbImage::new(1000, 400);
        let bottom = FloorLine::new(Point::new(0.0, 300.0), Point::new(1000.0, 300.0), 2.0);
        let top = FloorLine::new(Point::new(0.0, 294.0), Point::new(1000.0, 294.0), 1.0);
        // A row at a 40 px module with the post at 220 missing: the posts left
        // of the gap stand nearer the bottom line, those right of it nearer the
        // top one, so neither line alone has posts on both sides of the gap.
        let mut dets: Vec<Detection> = [100.0, 140.0, 180.0].iter().map(|&x| det(x, 1.0)).collect();
        dets.extend(
            [260.0, 300.0, 340.0]
                .iter()
                .map(|&x| Detection::new(post(x, 295.0, 18.0), 1.0, DetectorKind::Svm)),
        );
        let tol = FloorTolerance::default();
        let groups =
            railwatch_spacing::group_by_floor(&dets, &[bottom, top], |d| tol.tol_px(d.bbox.h));
        assert_eq!(
            groups,
            vec![vec![0, 1, 2], vec![3, 4, 5]],
            "the test needs a split row"
        );
        let out = run(&model(None), &img, &[bottom, top], None, &dets, &[], &tol);
        let near_220 = |b: &BBox| (b.bottom_center().x - 220.0).abs() < 4.0;
        assert_eq!(
            out.missing_posts.iter().filter(|b| near_220(b)).count(),
            1,
            "{out:?}"
        );
        assert_eq!(out.missing_posts.len(), 1, "{out:?}");
    }

    #[test]
    fn a_row_beyond_its_line_piece_still_shows_its_missing_post() {
        let img = RgbImage::new(1000, 400);
        // One slab edge found in two pieces, the gap of the missing post at 220
        // between them: the right piece is the left one's twin and not searched
        // itself, and the left piece covers only the posts left of the gap.
        let left = FloorLine::new(Point::new(0.0, 300.0), Point::new(200.0, 300.0), 2.0);
        let right = FloorLine::new(Point::new(250.0, 300.0), Point::new(1000.0, 300.0), 1.0);
        let xs = [100.0, 140.0, 180.0, 260.0, 300.0, 340.0];
        let dets: Vec<Detection> = xs.iter().map(|&x| det(x, 1.0)).collect();
        let tol = FloorTolerance::default();
        let out = run(&model(None), &img, &[left, right], None, &dets, &[], &tol);
        assert_eq!(out.missing_posts.len(), 1, "{out:?}");
        assert!(
            (out.missing_posts[0].bottom_center().x - 220.0).abs() < 4.0,
            "{out:?}"
        );
    }

    #[test]
    fn a_row_grows_only_over_posts_on_the_lines_extension_and_within_reach() {
        let line = FloorLine::new(Point::new(0.0, 300.0), Point::new(200.0, 300.0), 1.0);
        let on = |x: f32| post(x, 300.0, 20.0);
        let row = vec![on(100.0), on(180.0)];
        // 260 continues the row; 330 is too far below the extension; 500 is
        // beyond reach of 260; 20 continues it on the left.
        let kept = [
            on(20.0),
            on(100.0),
            on(180.0),
            on(260.0),
            post(330.0, 310.0, 20.0),
            on(500.0),
        ];
        let grown = extend_row(&line, &kept, row, 100.0);
        let mut xs: Vec<i32> = grown.iter().map(|b| b.center().x as i32).collect();
        xs.sort_unstable();
        assert_eq!(xs, vec![20, 100, 180, 260]);
    }
}
