//! Glue of the spacing stage: posts to floors, selection per floor, hazards;
//! and fitting the spacing model from training labels.
//!
//! [`run`] assigns the detections that passed the floor filter to their floor
//! lines, lets the dynamic programme of `railwatch_spacing::select` keep the
//! most plausible posts on each floor, and then asks `railwatch_spacing` where
//! posts are missing and which open spans have an open floor behind them.
//! Detections on no floor line are kept (the floor stage judged them).
//!
//! [`fit_spacing`] builds the training floors (labelled `floor_lines` when the
//! data set has them, detected floors otherwise), fits the mixture, fits the
//! open/enclosed classifier on labelled edge states, and tunes, per detector
//! (scores are on each detector's own scale), the threshold, score weight, keep
//! score and smallest floor on what that detector finds on the training images,
//! scored by image-level F1 and preferring, within 0.001 F1 of the best, the
//! setting that keeps the most detections (so a stage that cannot help on the
//! training images does nothing). It then tunes the post-evidence rule for
//! missing posts (a slot as post-like as its neighbours is more likely a missed
//! detection) on the training images' labelled missing posts.

use image::RgbImage;
use rayon::prelude::*;

use railwatch_core::dataset::EdgeState;
use railwatch_core::{
    BBox, Dataset, Detection, DetectorKind, FloorLine, LabelledImage, Point, Progress,
    VanishingPoint,
};
use railwatch_floors::{FloorAnalysis, FloorTolerance, VpKind};
use railwatch_spacing::{
    DetectorGrid, FloorPosts, SpacingConfig, SpacingModel, TuneCase, TuneScore,
};

use crate::model::Model;

/// Probability of "open floor behind the edge" above which an open span is reported.
/// Below the classifier's balanced 0.5: on synthetic test floors 0.4 flags 71 % of
/// open floors and 24 % of enclosed ones (0.5: 57 % and 5 %).
const OPEN_EDGE_THRESHOLD: f32 = 0.4;
/// A floor line is searched for open edges when its support is at least this share of
/// the image's strongest line (or when posts stand on it).
const HAZARD_MIN_SUPPORT_SHARE: f32 = 0.3;
/// Lines closer than this many post heights to an already searched line are the same slab.
const TWIN_LINE_POST_HEIGHTS: f32 = 0.75;
/// Module as a multiple of the post height (2.0-2.4 m modules, 1.07 m posts).
const MODULE_PER_POST_HEIGHT: f32 = 2.1;

/// What the spacing stage decided for one image.
#[derive(Debug, Clone, Default)]
pub struct SpacingOutput {
    /// Indices (into the detections given) of the posts kept.
    pub kept: Vec<usize>,
    pub missing_posts: Vec<BBox>,
    /// Every missing post the spacing found, with its slot's post evidence as a
    /// share of its neighbours' (before the detector's evidence rule dropped any).
    pub missing_candidates: Vec<(BBox, Option<f32>)>,
    pub unprotected_edges: Vec<[Point; 2]>,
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
pub fn run(
    model: &SpacingModel,
    img: &RgbImage,
    floors: &[FloorLine],
    vp: Option<&VanishingPoint>,
    dets: &[Detection],
    tol: &FloorTolerance,
) -> SpacingOutput {
    let groups = railwatch_spacing::group_by_floor(dets, floors, |d| tol.tol_px(d.bbox.h));
    let mut on_floor = vec![false; dets.len()];
    let mut out = SpacingOutput::default();
    let image_post_h = median(dets.iter().map(|d| d.bbox.h).collect());
    let max_support = floors.iter().map(|f| f.support).fold(0.0f32, f32::max);
    let tuning = dets.first().map(|d| model.tuning_for(d.detector));
    // Floor lines already searched for open edges, to skip the other edge of the same slab.
    let mut edge_lines: Vec<(FloorLine, f32)> = Vec::new();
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
        if kept_boxes.len() >= 2 {
            for m in railwatch_spacing::missing_posts(model, line, vp, &kept_boxes, module_px) {
                let ratio = evidence_ratio(img, &m, &kept_boxes);
                let report = match (ratio, tuning.and_then(|t| t.missing_evidence_ratio)) {
                    (Some(r), Some(max)) => r <= max,
                    _ => true,
                };
                out.missing_candidates.push((m.bbox, ratio));
                if report {
                    out.missing_posts.push(m.bbox);
                }
            }
        }
        // Open edges only on lines that look like slab edges: well supported (rails and
        // sills make weak lines) and not a twin of a stronger line a few pixels away.
        let strong =
            line.support >= HAZARD_MIN_SUPPORT_SHARE * max_support || kept_boxes.len() >= 2;
        let mid = line.point_at(0.5);
        let twin = edge_lines.iter().any(|(l, h)| {
            l.y_at(mid.x)
                .is_some_and(|y| (y - mid.y).abs() < TWIN_LINE_POST_HEIGHTS * h.max(post_h))
        });
        if strong && !twin {
            edge_lines.push((*line, post_h));
            out.unprotected_edges.extend(
                railwatch_spacing::unprotected_edges(
                    model,
                    img,
                    line,
                    vp,
                    &kept_boxes,
                    module_px,
                    post_h,
                )
                .into_iter()
                .map(|e| e.span.segment),
            );
        }
    }
    // Posts on no floor line: the floor stage kept them, spacing has no say.
    out.kept.extend((0..dets.len()).filter(|i| !on_floor[*i]));
    out.kept.sort_unstable();
    out
}

/// The training floors of one image: labelled slab edges when the record has them,
/// else the detected floors; each with the posts standing on it.
fn training_floors(
    rec: Option<&railwatch_core::ImageRecord>,
    li: &LabelledImage,
    analysis: &FloorAnalysis,
    tol: &FloorTolerance,
) -> Vec<FloorPosts> {
    let labelled: Option<(Vec<FloorLine>, Option<VanishingPoint>)> = rec.and_then(|r| {
        let lines = r.floor_lines()?;
        let vp = r
            .vanishing_point()
            .map(|h| VanishingPoint { h, support: 1.0 });
        Some((
            lines
                .iter()
                .filter(|l| l.state != EdgeState::Enclosed)
                .map(|l| FloorLine::new(l.p1, l.p2, 1.0))
                .collect(),
            vp,
        ))
    });
    let (lines, vp) =
        labelled.unwrap_or_else(|| (analysis.floors.clone(), horizontal_vp(analysis)));
    // Don't-care posts (half hidden, cut by the border) still stand in the sequence.
    let all: Vec<BBox> = li.posts.iter().chain(&li.ignored).copied().collect();
    let dets: Vec<Detection> = all
        .iter()
        .map(|b| Detection::new(*b, 1.0, railwatch_core::DetectorKind::Svm))
        .collect();
    let groups = railwatch_spacing::group_by_floor(&dets, &lines, |d| tol.tol_px(d.bbox.h));
    groups
        .into_iter()
        .enumerate()
        .filter(|(_, g)| g.len() >= 2)
        .map(|(fi, g)| FloorPosts {
            line: lines[fi],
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

/// The evidence ratio (see [`railwatch_spacing::DetectorTuning::missing_evidence_ratio`])
/// with the best missing-post F1 on the training images that label missing posts;
/// `None` (no rule) when none does or no ratio beats it.
fn tune_missing_evidence(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    dets: &[Vec<Detection>],
    spacing: &SpacingModel,
    tol: &FloorTolerance,
) -> Option<f32> {
    // Per image: the candidates with their evidence ratios, and the labelled missing posts.
    type Candidates = (Vec<(BBox, Option<f32>)>, Vec<BBox>);
    let per_image: Vec<Candidates> = images
        .par_iter()
        .zip(analyses)
        .zip(dets)
        .filter_map(|((li, a), d)| {
            let truth = ds
                .images
                .iter()
                .find(|r| r.id == li.image_id)?
                .missing_posts()?;
            let (kept, _) = railwatch_floors::floor_filter(d.clone(), &a.floors, tol);
            let vp = horizontal_vp(a);
            let out = run(spacing, &li.image, &a.floors, vp.as_ref(), &kept, tol);
            Some((out.missing_candidates, truth))
        })
        .collect();
    if per_image.is_empty() {
        return None;
    }
    let f1_of = |max: Option<f32>| {
        let (mut tp, mut fp, mut fn_) = (0usize, 0usize, 0usize);
        for (cands, truth) in &per_image {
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
    best.0
}

/// [`fit_spacing`] with the detections of the training images already made:
/// `dets` holds, per detector, the raw detections of every image of `images`.
///
/// # Errors
/// A message when the training labels have too few neighbouring posts for a mixture.
pub fn fit_spacing_with(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    model: &Model,
    dets: &[(DetectorKind, Vec<Vec<Detection>>)],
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
        for l in lines {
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
    for (kind, d) in dets {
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
        let ratio = tune_missing_evidence(ds, images, analyses, d, &spacing, &tol);
        let t = railwatch_spacing::DetectorTuning {
            missing_evidence_ratio: ratio,
            ..t
        };
        spacing.set_tuning(t);
        progress.message(&format!(
            "spacing tuned for the {kind} on {} floors: threshold {:.3}, score weight {:.3}, keep score {}, floors of {}+ detections; training F1 {:.3}; missing posts need a slot evidence ratio of at most {}",
            cases.len(),
            t.threshold,
            t.score_weight,
            t.keep_score.map_or("none".to_string(), |s| format!("{s:.3}")),
            t.min_dets,
            score.f1,
            t.missing_evidence_ratio.map_or("any".to_string(), |r| format!("{r:.2}")),
        ));
    }
    Ok(spacing)
}

/// Fits the spacing model of `model`'s training run; see the module documentation.
///
/// # Errors
/// A message when the training labels have too few neighbouring posts for a mixture.
pub fn fit_spacing(
    ds: &Dataset,
    images: &[LabelledImage],
    analyses: &[FloorAnalysis],
    model: &Model,
    progress: &dyn Progress,
) -> Result<SpacingModel, String> {
    let mut dets = Vec::new();
    for kind in [DetectorKind::Cascade, DetectorKind::Svm] {
        let det: &dyn railwatch_detect::Detector = match kind {
            DetectorKind::Cascade => match &model.cascade {
                Some(d) => d,
                None => continue,
            },
            DetectorKind::Svm => match &model.svm {
                Some(d) => d,
                None => continue,
            },
        };
        progress.start(
            &format!("{kind} on the training images"),
            images.len() as u64,
        );
        let d: Vec<Vec<Detection>> = images
            .par_iter()
            .map(|li| {
                let d = det.detect(&li.image);
                progress.inc(1);
                d
            })
            .collect();
        progress.finish();
        dets.push((kind, d));
    }
    fit_spacing_with(ds, images, analyses, model, &dets, progress)
}
