//! Floor lines: segments consistent with a horizontal vanishing point merged into
//! long lines by their position in the pencil of lines through that point (the
//! paper's "similar intercepts"), ranked by how much of the facade width they cover.
//!
//! Position in the pencil: for a finite VP `v`, the angle of the line through `v`
//! and the segment's midpoint (converted to pixels at the segment by its distance
//! to `v`); for a VP at (or numerically near) infinity — a fronto-parallel view —
//! the perpendicular offset of the midpoint across the common direction.
//!
//! It does not find the vanishing points ([`crate::vp`]) or judge detections
//! ([`crate::filter`]).

use image::RgbImage;
use railwatch_core::{FloorLine, Point, VanishingPoint};
use serde::{Deserialize, Serialize};

use crate::refine::{refine_line, RefineParams};
use crate::segments::{cross, Segment};
use crate::sweep::{sweep, Samples, SweepPencil};

/// Parameters of floor-line merging and selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FloorLineParams {
    /// Segments whose lines through the VP are closer than this (pixels at the
    /// segment, as a fraction of the image's longest side) belong to one floor line.
    pub merge_tol_frac: f32,
    /// At most this many floor lines of the first horizontal VP are kept, and of
    /// a second facade this times its support over the first's (so that its
    /// lines do not crowd out the main facade's). The paper kept ten; slabs have two
    /// or three edges, and guardrail and scaffold rails compete, so more are kept
    /// here). 48 (was 16) on the synthetic train split with the two settings
    /// below: floors found 40.0% -> 60.0% (test 33.1% -> 48.0%); with more posts
    /// near a found floor the fitted filter tolerance fell from 3.7 to 0.52 box
    /// heights. (32: 49.5% / 47.2%, tolerance 2.6; 64: 61.9% / 48.0%, but the
    /// test split's posts kept fell below 96%.) 64 (was 48) with the closer
    /// `min_separation_frac` below, whose edge pairs share the limit: see there.
    /// 80 (was 64) for the lower edges of thin bands the refinement adds
    /// (`RefineParams::lower_px`, see there). Use 120 with the pencil sweep
    /// (`sweep_min_step`, see there), whose lines compete for the limit.
    pub max_floors: usize,
    /// A floor line must cover at least this fraction of the image width,
    /// measured along the line (steep, converging floors count fully).
    pub min_coverage_frac: f32,
    /// Two kept lines closer than this (fraction of the image width, measured at
    /// the middle of the weaker) are one: the weaker is dropped. 0.003 (about
    /// 6 px at 1080p; was 0.006): a slab's face is often only ~10 px tall, and
    /// the wider gap dropped the top edge whenever the bottom edge ranked first.
    /// 0.0015 (about 3 px, the merge tolerance; was 0.003) with `max_floors`
    /// 64 (was 48): a toe board (0.15 m) or the strip of a slab's top surface
    /// seen from above puts a stronger edge 3-6 px above the slab's front top
    /// edge, and the 6 px gap dropped the front edge whenever that edge ranked
    /// first. Synthetic floors found (12 + 12 scenes, non-ignored lines): train
    /// 75 -> 82 of 100, test 76 -> 78 of 110; every line gained had been a
    /// `Selection` miss and none was lost; the fitted filter tolerance 0.26 ->
    /// 0.23 box heights, test posts kept 93.1 -> 93.2 %, decoys removed 43.0 ->
    /// 44.8 %. At 0.0015 the limit must grow with it: with 48 the pairs crowd
    /// out other floors (train 80, test 76, tolerance 0.48, decoys removed 29 %;
    /// 56: train 82, test 76, tolerance 0.48); 80 gave train 83, test 78.
    pub min_separation_frac: f32,
    /// Floors are also taken from the second horizontal VP when its support is at
    /// least this fraction of the first's (a second facade at a corner; 0.2, was
    /// 0.5: a corner's side facade is often much narrower in view).
    pub second_vp_support_ratio: f32,
    /// Without any horizontal VP, segments within this angle of the image
    /// horizontal are merged as a fronto-parallel pencil, degrees.
    pub fallback_horizontal_deg: f32,
    /// A VP farther than this many image diagonals from the image centre is
    /// treated as a direction (fronto-parallel pencil).
    pub infinity_diagonals: f64,
    /// A kept line that is the lower edge of a bright slab face (brighter above
    /// than below) is moved up to the strongest dark-to-bright step at most this
    /// far above it (fraction of the longest side): the floor is the slab's
    /// front top edge, where the posts stand. 0 disables (the default): with
    /// 0.012 and `top_edge_min_ratio` 0.2 the synthetic train split gained 3 of
    /// 105 labelled floors but the test split lost 7 of 127.
    pub pair_max_frac: f32,
    /// The top edge must step up by at least this fraction of the lower edge's
    /// contrast to be taken.
    pub top_edge_min_ratio: f32,
    /// Distance of the luma samples either side of a line, pixels at 1080p
    /// (scaled with the longest side); from `contrast_offset_px` to twice that.
    pub contrast_offset_px: f32,
    /// Step test against thin bars (rails, scaffold tubes): the luma contrast
    /// across the line is measured again at this offset (pixels at 1080p, 0
    /// disables) and a line whose far contrast is weaker than its near one
    /// (a bar, not the edge of a wide face) is ranked lower.
    pub step_offset_px: f32,
    /// A candidate's rank score is its coverage times the ratio far / near
    /// contrast, clamped to `[step_weight_min, 1]`.
    pub step_weight_min: f32,
    /// Full-resolution refinement of each kept line (see [`crate::refine`]).
    pub refine: RefineParams,
    /// A second facade's vanishing point is also fitted in the image plane from
    /// the segments that neither the vertical nor the first horizontal VP claims
    /// (see `second_facade`) and its lines are merged as floors when its
    /// support is at least this fraction of the first horizontal VP's; 0
    /// disables. The Manhattan search's third direction depends on the assumed
    /// focal length, and when that is off the side facade's segments fall
    /// outside its 2-degree inlier band or are merged along a wrong pencil.
    /// 0.2 (as `second_vp_support_ratio`): at 0.1 the synthetic test split found
    /// 62.2 % of floors instead of 59.8 %, but on the real drone frames it added a
    /// ground crack and a drain grate as "floors" (7 and 5 lines in two frames).
    pub free_second_vp_ratio: f32,
    /// With the image, lines of each floor pencil are also found without
    /// segments, by sweeping the pencil over the full-resolution image (see
    /// `crate::sweep`): an edge stepping by at least this many grey levels on
    /// average over a strip of columns, followed across strips; 0 disables.
    /// 0 by default. With 8 and `max_floors` 120: synthetic non-ignored floors
    /// found, 36 training-split scenes 246 -> 289 of 334 (73.7 -> 86.5 %; a
    /// step of 6: 284, 10: 289, 12: 284; with `max_floors` 80 or 100 the swept
    /// lines crowded others out: 264 and 276 in an earlier version of the
    /// sweep), 12 + 12 scenes train 83 -> 96 of 100 (see the crate's
    /// `synth_eval` for the test split). Refining the labelled lines
    /// themselves had shown an edge within 1-2 px at full resolution for most
    /// misses, among them long main-facade slab edges in dark or hazy scenes
    /// that LSD on the downscaled copy does not segment at all. It is off by
    /// default because end to end it did not help: retrained on 50 mixed-style
    /// scenes (d50m) with it, the cascade pipeline's strict F1 on 30 + 30
    /// unseen scenes went 0.693 -> 0.691 / 0.538 -> 0.533, its missing posts
    /// P/R 0.569/0.250 -> 0.512/0.297 and 0.432/0.167 -> 0.333/0.132 (default /
    /// hard style), and on the 75 real frames of finished facades the floor
    /// lines went 3271 -> 7578 and the false unprotected edges 728 -> 811.
    /// Model files written before the field existed read as 0.
    #[serde(default)]
    pub sweep_min_step: f32,
}

impl Default for FloorLineParams {
    fn default() -> Self {
        Self {
            merge_tol_frac: 0.0015,
            max_floors: 80,
            min_coverage_frac: 0.03,
            min_separation_frac: 0.0015,
            second_vp_support_ratio: 0.2,
            fallback_horizontal_deg: 10.0,
            infinity_diagonals: 200.0,
            pair_max_frac: 0.0,
            top_edge_min_ratio: 0.2,
            contrast_offset_px: 2.0,
            step_offset_px: 0.0,
            step_weight_min: 0.2,
            refine: RefineParams::default(),
            free_second_vp_ratio: 0.2,
            sweep_min_step: 0.0,
        }
    }
}

/// The pencil of lines through one vanishing point (or one direction).
#[derive(Debug, Clone, Copy)]
enum Pencil {
    /// Lines through a finite point; angles measured from the ray towards `centre`.
    Point { v: [f64; 2], centre: [f64; 2] },
    /// Parallel lines with unit direction `d`.
    Direction { d: [f64; 2] },
}

impl Pencil {
    fn new(vp: &VanishingPoint, width: u32, height: u32, far_diagonals: f64) -> Option<Self> {
        let centre = [0.5 * width as f64, 0.5 * height as f64];
        let diag = (width as f64).hypot(height as f64);
        let [x, y, w] = vp.h;
        if w.abs() > 1e-12 {
            let v = [x / w, y / w];
            if (v[0] - centre[0]).hypot(v[1] - centre[1]) < far_diagonals * diag {
                return Some(Pencil::Point { v, centre });
            }
        }
        let n = x.hypot(y);
        (n > 1e-12).then(|| {
            let d = [x / n, y / n];
            // Point the direction to the right so that offsets grow downwards.
            let d = if d[0] < 0.0 { [-d[0], -d[1]] } else { d };
            Pencil::Direction { d }
        })
    }

    /// Pencil coordinate of a point and the pixels-per-unit scale there.
    fn coord(&self, p: Point) -> (f64, f64) {
        let (px, py) = (p.x as f64, p.y as f64);
        match *self {
            Pencil::Point { v, centre } => {
                let (ax, ay) = (centre[0] - v[0], centre[1] - v[1]);
                let (bx, by) = (px - v[0], py - v[1]);
                let ang = (ax * by - ay * bx).atan2(ax * bx + ay * by);
                (ang, bx.hypot(by))
            }
            Pencil::Direction { d } => (d[0] * py - d[1] * px, 1.0),
        }
    }

    /// Unit direction of the pencil line with coordinate `u`, and a point on it.
    fn line(&self, u: f64) -> ([f64; 2], [f64; 2]) {
        match *self {
            Pencil::Point { v, centre } => {
                let base = (centre[1] - v[1]).atan2(centre[0] - v[0]) + u;
                let d = [base.cos(), base.sin()];
                (if d[0] < 0.0 { [-d[0], -d[1]] } else { d }, v)
            }
            Pencil::Direction { d } => ([d[0], d[1]], [-d[1] * u, d[0] * u]),
        }
    }
}

/// A cluster of segments on one pencil line.
struct Cluster {
    u_sum: f64,
    w_sum: f64,
    members: Vec<usize>,
}

/// Union length of x-intervals.
fn union_length(mut iv: Vec<(f32, f32)>) -> f32 {
    iv.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut total = 0.0;
    let mut cur: Option<(f32, f32)> = None;
    for (a, b) in iv {
        match cur {
            Some((ca, cb)) if a <= cb => cur = Some((ca, cb.max(b))),
            Some((ca, cb)) => {
                total += cb - ca;
                cur = Some((a, b));
            }
            None => cur = Some((a, b)),
        }
    }
    if let Some((ca, cb)) = cur {
        total += cb - ca;
    }
    total
}

/// Candidate floor line with its x-coverage.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    line: FloorLine,
    coverage: f32,
    /// Mean luma just below the line minus just above (positive: a top edge of a
    /// bright face); 0 when no image is given.
    contrast: f32,
    /// Rank score (coverage, weighted by the step test when an image is given).
    score: f32,
    /// 0: the first horizontal VP (or the fallback pencil); 1: a second facade.
    group: usize,
}

/// Total-least-squares line through the members' endpoints, each segment
/// weighted by its length: the line itself is not forced through the VP, whose
/// small angular error grows to several pixels across a wide facade.
///
/// Returns the unit direction (pointing right) and a point on the line, `None`
/// for a degenerate cluster.
fn refit(segments: &[Segment], members: &[usize]) -> Option<([f64; 2], [f64; 2])> {
    let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
    for &m in members {
        let s = &segments[m];
        let w = s.length() as f64;
        sw += 2.0 * w;
        sx += w * (s.p.x as f64 + s.q.x as f64);
        sy += w * (s.p.y as f64 + s.q.y as f64);
    }
    if sw <= 0.0 {
        return None;
    }
    let (cx, cy) = (sx / sw, sy / sw);
    let (mut sxx, mut sxy, mut syy) = (0.0f64, 0.0f64, 0.0f64);
    for &m in members {
        let s = &segments[m];
        let w = s.length() as f64;
        for p in [s.p, s.q] {
            let (dx, dy) = (p.x as f64 - cx, p.y as f64 - cy);
            sxx += w * dx * dx;
            sxy += w * dx * dy;
            syy += w * dy * dy;
        }
    }
    let ang = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let d = [ang.cos(), ang.sin()];
    let d = if d[0] < 0.0 { [-d[0], -d[1]] } else { d };
    d[0].is_finite().then_some((d, [cx, cy]))
}

/// Merges the given segments (indices into `segments`) into lines of `pencil`.
fn merge_pencil(
    segments: &[Segment],
    idx: &[usize],
    pencil: Pencil,
    tol_px: f64,
) -> Vec<Candidate> {
    let mut items: Vec<(f64, f64, usize)> = idx
        .iter()
        .map(|&i| {
            let (u, s) = pencil.coord(segments[i].midpoint());
            (u, s.max(1e-6), i)
        })
        .collect();
    items.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut clusters: Vec<Cluster> = Vec::new();
    for (u, s, i) in items {
        let w = segments[i].length() as f64;
        if let Some(c) = clusters.last_mut() {
            let mean = c.u_sum / c.w_sum;
            if (u - mean).abs() * s <= tol_px {
                c.u_sum += u * w;
                c.w_sum += w;
                c.members.push(i);
                continue;
            }
        }
        clusters.push(Cluster {
            u_sum: u * w,
            w_sum: w,
            members: vec![i],
        });
    }
    clusters
        .into_iter()
        .filter_map(|c| {
            let (d, o) =
                refit(segments, &c.members).unwrap_or_else(|| pencil.line(c.u_sum / c.w_sum));
            // Extent: the feet of the member endpoints on the line.
            let mut tmin = f64::INFINITY;
            let mut tmax = f64::NEG_INFINITY;
            let mut iv = Vec::with_capacity(c.members.len());
            for &m in &c.members {
                let s = &segments[m];
                let t1 = (s.p.x as f64 - o[0]) * d[0] + (s.p.y as f64 - o[1]) * d[1];
                let t2 = (s.q.x as f64 - o[0]) * d[0] + (s.q.y as f64 - o[1]) * d[1];
                tmin = tmin.min(t1.min(t2));
                tmax = tmax.max(t1.max(t2));
                iv.push((t1.min(t2) as f32, t1.max(t2) as f32));
            }
            if !tmin.is_finite() || tmax <= tmin {
                return None;
            }
            let a = Point::new((o[0] + tmin * d[0]) as f32, (o[1] + tmin * d[1]) as f32);
            let b = Point::new((o[0] + tmax * d[0]) as f32, (o[1] + tmax * d[1]) as f32);
            let coverage = union_length(iv);
            Some(Candidate {
                line: FloorLine::new(a, b, c.w_sum as f32),
                coverage,
                contrast: 0.0,
                score: coverage,
                group: 0,
            })
        })
        .collect()
}

/// Finds floor lines from segments already assigned to vanishing points.
///
/// `vps` are the points of [`crate::vp::estimate_vps`] in its order, each with a
/// flag telling whether it is horizontal; segments carry their `vp` index.
/// Returns at most `params.max_floors` lines of the first horizontal VP and
/// `max_floors` times the second facade's relative support of that facade,
/// roughly best (widest coverage) first.
pub fn find_floors(
    segments: &[Segment],
    vps: &[(VanishingPoint, bool)],
    width: u32,
    height: u32,
    params: &FloorLineParams,
) -> Vec<FloorLine> {
    find_floors_impl(segments, vps, width, height, None, params)
}

/// [`find_floors`] using the image to tell a slab face's top edge from its lower
/// edge (see [`FloorLineParams::pair_max_frac`]): a lower edge is moved up to
/// the top edge above it when that edge is found in the image.
pub fn find_floors_in_image(
    segments: &[Segment],
    vps: &[(VanishingPoint, bool)],
    img: &RgbImage,
    params: &FloorLineParams,
) -> Vec<FloorLine> {
    find_floors_impl(segments, vps, img.width(), img.height(), Some(img), params)
}

fn find_floors_impl(
    segments: &[Segment],
    vps: &[(VanishingPoint, bool)],
    width: u32,
    height: u32,
    img: Option<&RgbImage>,
    params: &FloorLineParams,
) -> Vec<FloorLine> {
    let long = width.max(height) as f64;
    let tol = params.merge_tol_frac as f64 * long;
    // Narrowest line kept (see `select`), pixels along the line.
    let min_cov = params.min_coverage_frac * width as f32;
    let horizontals: Vec<usize> = (0..vps.len()).filter(|&k| vps[k].1).collect();
    let mut cands = Vec::new();
    let mut caps = [params.max_floors, 0];
    if let Some(&first) = horizontals.first() {
        let mut use_vps = vec![first];
        if let Some(&second) = horizontals.get(1) {
            if vps[second].0.support >= params.second_vp_support_ratio * vps[first].0.support {
                use_vps.push(second);
            }
        }
        let free = (params.free_second_vp_ratio > 0.0)
            .then(|| second_facade(segments, vps, first, width, height))
            .flatten()
            .filter(|f| {
                f.support >= params.free_second_vp_ratio as f64 * vps[first].0.support as f64
            });
        let mut second_support = 0.0f32;
        // Pencils of the floors' VPs and their group, for the sweep.
        let mut swept: Vec<(Pencil, usize)> = Vec::new();
        for (g, k) in use_vps.into_iter().enumerate() {
            if g > 0 {
                second_support += vps[k].0.support;
            }
            let Some(pencil) = Pencil::new(&vps[k].0, width, height, params.infinity_diagonals)
            else {
                continue;
            };
            let idx: Vec<usize> = (0..segments.len())
                .filter(|&i| segments[i].vp == Some(k))
                .collect();
            cands.extend(
                merge_pencil(segments, &idx, pencil, tol)
                    .into_iter()
                    .map(|mut c| {
                        c.group = g.min(1);
                        c
                    }),
            );
            swept.push((pencil, g.min(1)));
        }
        if let Some(f) = free {
            second_support += f.support as f32;
            let vp = VanishingPoint {
                h: f.h,
                support: f.support as f32,
            };
            if let Some(pencil) = Pencil::new(&vp, width, height, params.infinity_diagonals) {
                cands.extend(
                    merge_pencil(segments, &f.members, pencil, tol)
                        .into_iter()
                        .map(|mut c| {
                            c.group = 1;
                            c
                        }),
                );
                swept.push((pencil, 1));
            }
        }
        if let Some(img) = img.filter(|_| params.sweep_min_step > 0.0 && !swept.is_empty()) {
            let samples = Samples::new(img);
            for (pencil, group) in swept {
                let sp = match pencil {
                    Pencil::Point { v, .. } => SweepPencil::Point(v),
                    Pencil::Direction { d } => SweepPencil::Direction(d),
                };
                cands.extend(
                    sweep(&samples, sp, params.sweep_min_step, min_cov)
                        .into_iter()
                        .map(|l| Candidate {
                            line: l.line,
                            coverage: l.coverage,
                            contrast: 0.0,
                            score: l.coverage,
                            group,
                        }),
                );
            }
        }
        // Each facade keeps floors in proportion to its evidence: the second
        // may not crowd the first's out of the limit.
        let ratio = (second_support / vps[first].0.support.max(1e-6)).clamp(0.0, 1.0);
        caps[1] = (params.max_floors as f32 * ratio).ceil() as usize;
    } else {
        // No horizontal VP: a fronto-parallel pencil of near-horizontal segments.
        let lim = params.fallback_horizontal_deg.to_radians().tan();
        let idx: Vec<usize> = (0..segments.len())
            .filter(|&i| {
                let s = &segments[i];
                let (dx, dy) = ((s.q.x - s.p.x).abs(), (s.q.y - s.p.y).abs());
                dx > 0.0 && dy <= lim * dx
            })
            .collect();
        let pencil = Pencil::Direction { d: [1.0, 0.0] };
        cands.extend(merge_pencil(segments, &idx, pencil, tol));
    }
    // The contrast serves only the top-edge move and the step test: without
    // them it is not measured (0, as without an image); lines too narrow to
    // be kept are not measured either.
    cands.retain(|c| c.coverage >= min_cov);
    let needs_contrast = params.pair_max_frac > 0.0 || params.step_offset_px > 0.0;
    if let Some(img) = img.filter(|_| needs_contrast) {
        let off = params.contrast_offset_px * long as f32 / 1920.0;
        for c in &mut cands {
            c.contrast = contrast(img, &c.line, off.max(1.0));
            if params.step_offset_px > 0.0 {
                let far = contrast(img, &c.line, params.step_offset_px * long as f32 / 1920.0);
                let ratio = if c.contrast.abs() > 1e-3 {
                    far / c.contrast
                } else {
                    0.0
                };
                c.score = c.coverage * ratio.clamp(params.step_weight_min, 1.0);
            }
        }
    }
    select(cands, width, height, img, params, caps)
}

/// A second facade's vanishing point fitted in the image plane.
#[derive(Debug, Clone)]
struct FreeVp {
    /// Homogeneous pixel coordinates.
    h: [f64; 3],
    /// Summed length of the member segments, pixels.
    support: f64,
    /// Indices of the member segments.
    members: Vec<usize>,
}

/// Hypotheses of [`second_facade`] come from all pairs of this many of the
/// longest residual segments.
const FREE_VP_PAIR_POOL: usize = 32;
/// Segments steeper than this (degrees from the image horizontal) are not
/// floor candidates of a second facade.
const FREE_VP_MAX_STEEP_DEG: f64 = 75.0;

/// Tolerance on the sine of the angle between a segment of length `len` and a
/// ray through its midpoint: its endpoints within `px` of the ray, between 0.5
/// and 3 degrees.
fn ray_tolerance(len: f64, px: f64) -> f64 {
    (px / (0.5 * len)).clamp(0.5f64.to_radians().sin(), 3f64.to_radians().sin())
}

/// Sine of the angle between a segment and the ray from its midpoint to `h`,
/// and that angle's tolerance for this segment ([`ray_tolerance`], with `px`
/// about 1.5 px at 1080p).
fn ray_residual(s: &Segment, h: [f64; 3], px: f64) -> (f64, f64) {
    let (dx, dy) = ((s.q.x - s.p.x) as f64, (s.q.y - s.p.y) as f64);
    let len = dx.hypot(dy).max(1e-9);
    let m = s.midpoint();
    let (ex, ey) = if h[2].abs() > 1e-12 {
        (h[0] / h[2] - m.x as f64, h[1] / h[2] - m.y as f64)
    } else {
        (h[0], h[1])
    };
    let el = ex.hypot(ey).max(1e-9);
    let r = (dx * ey - dy * ex).abs() / (len * el);
    (r, ray_tolerance(len, px))
}

/// The vanishing point of a second facade, from the segments that the vertical
/// VP(s) and the first horizontal VP (`first`) do not claim: every pair of the
/// longest ones proposes the meeting point of their lines, the one whose rays
/// agree with the most segment length wins, and it is re-fitted by weighted
/// least squares (smallest eigenvector of `sum w l l^T` over the members' lines,
/// in coordinates centred on the image and scaled by its longest side). A
/// point that most of the first VP's segments also agree with is the same
/// facade and is skipped. Deterministic; `None` without enough segments.
fn second_facade(
    segments: &[Segment],
    vps: &[(VanishingPoint, bool)],
    first: usize,
    width: u32,
    height: u32,
) -> Option<FreeVp> {
    let long = width.max(height) as f64;
    let px = 1.5 * long / 1920.0;
    let min_len = 0.01 * long;
    let steep = FREE_VP_MAX_STEEP_DEG.to_radians().tan();
    let pool: Vec<usize> = (0..segments.len())
        .filter(|&i| {
            let s = &segments[i];
            let claimed =
                s.vp.is_some_and(|k| k == first || vps.get(k).is_some_and(|v| !v.1));
            let (dx, dy) = ((s.q.x - s.p.x).abs() as f64, (s.q.y - s.p.y).abs() as f64);
            !claimed && s.length() as f64 >= min_len && dy <= steep * dx
        })
        .collect();
    if pool.len() < 4 {
        return None;
    }
    let mut longest = pool.clone();
    longest.sort_by(|&a, &b| segments[b].length().total_cmp(&segments[a].length()));
    longest.truncate(FREE_VP_PAIR_POOL);
    // Per pool segment: midpoint, unit direction, length, squared tolerance.
    let pre: Vec<([f64; 2], [f64; 2], f64, f64)> = pool
        .iter()
        .map(|&i| {
            let s = &segments[i];
            let (dx, dy) = ((s.q.x - s.p.x) as f64, (s.q.y - s.p.y) as f64);
            let len = dx.hypot(dy).max(1e-9);
            let m = s.midpoint();
            let tol = ray_tolerance(len, px);
            (
                [m.x as f64, m.y as f64],
                [dx / len, dy / len],
                len,
                tol * tol,
            )
        })
        .collect();
    let agrees = |h: [f64; 3], (m, d, _, tol2): &([f64; 2], [f64; 2], f64, f64)| -> bool {
        let (ex, ey) = (h[0] - m[0] * h[2], h[1] - m[1] * h[2]);
        let c = d[0] * ey - d[1] * ex;
        c * c <= tol2 * (ex * ex + ey * ey)
    };
    let score = |h: [f64; 3]| -> f64 { pre.iter().filter(|x| agrees(h, x)).map(|x| x.2).sum() };
    // Segments of the first VP, to recognise the same facade again.
    let mut first_segs: Vec<usize> = (0..segments.len())
        .filter(|&i| segments[i].vp == Some(first))
        .collect();
    first_segs.sort_by(|&a, &b| segments[b].length().total_cmp(&segments[a].length()));
    first_segs.truncate(64);
    let same_as_first = |h: [f64; 3]| -> bool {
        let (mut agree, mut total) = (0.0f64, 0.0f64);
        for &i in &first_segs {
            let w = segments[i].length() as f64;
            total += w;
            let (r, tol) = ray_residual(&segments[i], h, px);
            if r <= tol {
                agree += w;
            }
        }
        total > 0.0 && agree >= 0.3 * total
    };
    let mut hyps: Vec<(f64, [f64; 3])> = Vec::new();
    for (a, &i) in longest.iter().enumerate() {
        for &j in &longest[a + 1..] {
            let h = cross(segments[i].line(), segments[j].line());
            let n = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
            if n < 1e-12 || !n.is_finite() {
                continue;
            }
            let h = [h[0] / n, h[1] / n, h[2] / n];
            hyps.push((score(h), h));
        }
    }
    hyps.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (_, mut h) = *hyps.iter().take(16).find(|(_, h)| !same_as_first(*h))?;
    // Re-fit: lines in centred, scaled coordinates so the 3x3 system is balanced.
    let (cx, cy) = (0.5 * width as f64, 0.5 * height as f64);
    let mut members = Vec::new();
    for _ in 0..3 {
        members = pool
            .iter()
            .zip(&pre)
            .filter(|(_, x)| agrees(h, x))
            .map(|(&i, _)| i)
            .collect();
        if members.len() < 3 {
            return None;
        }
        let mut m = nalgebra::Matrix3::<f64>::zeros();
        for &i in &members {
            let s = &segments[i];
            let p = [(s.p.x as f64 - cx) / long, (s.p.y as f64 - cy) / long, 1.0];
            let q = [(s.q.x as f64 - cx) / long, (s.q.y as f64 - cy) / long, 1.0];
            let l = cross(p, q);
            let n = l[0].hypot(l[1]);
            if n < 1e-12 {
                continue;
            }
            let l = nalgebra::Vector3::new(l[0] / n, l[1] / n, l[2] / n);
            m += s.length() as f64 * l * l.transpose();
        }
        let eig = m.symmetric_eigen();
        let imin = (0..3)
            .min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]))
            .unwrap_or(0);
        let e = eig.eigenvectors.column(imin);
        // Back to pixels: x = long * x' + cx.
        let hn = [long * e[0] + cx * e[2], long * e[1] + cy * e[2], e[2]];
        let n = (hn[0] * hn[0] + hn[1] * hn[1] + hn[2] * hn[2]).sqrt();
        if !(n > 0.0 && n.is_finite()) {
            break;
        }
        h = [hn[0] / n, hn[1] / n, hn[2] / n];
    }
    if same_as_first(h) {
        return None;
    }
    let support = members.iter().map(|&i| segments[i].length() as f64).sum();
    Some(FreeVp {
        h,
        support,
        members,
    })
}

/// How far above `line` (pixels, at most `range`) the strongest dark-to-bright
/// step (brighter below) lies, if it steps by at least `min_step` grey levels:
/// the top edge of the bright slab face whose lower edge `line` is.
fn top_edge_above(img: &RgbImage, line: &FloorLine, range: f32, min_step: f32) -> Option<f32> {
    let n_off = range.ceil() as usize;
    if n_off < 3 {
        return None;
    }
    let (a, b) = (line.p1, line.p2);
    let n = ((b.x - a.x).abs().max((b.y - a.y).abs()) / CONTRAST_STEP_PX)
        .ceil()
        .max(1.0) as usize;
    // Mean step L(y - d + 1) - L(y - d - 1) for d = 0..=n_off.
    let mut step = vec![0.0f32; n_off + 1];
    let mut cnt = vec![0usize; n_off + 1];
    for i in 0..=n {
        let p = line.point_at(i as f32 / n as f32);
        for d in 0..=n_off {
            let y = p.y - d as f32;
            if let (Some(lo), Some(hi)) = (luma_at(img, p.x, y + 1.0), luma_at(img, p.x, y - 1.0)) {
                step[d] += lo - hi;
                cnt[d] += 1;
            }
        }
    }
    for d in 0..=n_off {
        step[d] = if cnt[d] > 0 {
            step[d] / cnt[d] as f32
        } else {
            f32::NEG_INFINITY
        };
    }
    // Skip the lower edge's own (negative) step.
    let (best, &val) = step
        .iter()
        .enumerate()
        .skip(2)
        .max_by(|x, y| x.1.total_cmp(y.1))?;
    if !(val >= min_step && val > 0.0) {
        return None;
    }
    // Parabolic refinement of the peak.
    let mut d = best as f32;
    if best < n_off {
        let (l, r) = (step[best - 1], step[best + 1]);
        let den = l - 2.0 * val + r;
        if l.is_finite() && r.is_finite() && den < 0.0 {
            d += (0.5 * (l - r) / den).clamp(-0.5, 0.5);
        }
    }
    Some(d)
}

/// Rec. 601 luma of the pixel containing `(x, y)`, `None` outside the image.
fn luma_at(img: &RgbImage, x: f32, y: f32) -> Option<f32> {
    if x < 0.0 || y < 0.0 {
        return None;
    }
    let p = img.get_pixel_checked(x as u32, y as u32)?;
    Some(0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
}

/// Samples between lines along a line, every few pixels.
const CONTRAST_STEP_PX: f32 = 4.0;

/// Mean luma in a thin strip below the line minus in one above it (vertical
/// offsets `off..2 off`).
fn contrast(img: &RgbImage, line: &FloorLine, off: f32) -> f32 {
    let (a, b) = (line.p1, line.p2);
    let n = ((b.x - a.x).abs().max((b.y - a.y).abs()) / CONTRAST_STEP_PX).ceil() as usize;
    let (mut sum, mut cnt) = (0.0f32, 0usize);
    for i in 0..=n.max(1) {
        let t = i as f32 / n.max(1) as f32;
        let p = line.point_at(t);
        for k in [1.0, 1.5, 2.0] {
            if let (Some(lo), Some(hi)) = (
                luma_at(img, p.x, p.y + k * off),
                luma_at(img, p.x, p.y - k * off),
            ) {
                sum += lo - hi;
                cnt += 1;
            }
        }
    }
    if cnt == 0 {
        0.0
    } else {
        sum / cnt as f32
    }
}

/// Ranks candidates by x-coverage, drops narrow ones and near-duplicates.
fn select(
    mut cands: Vec<Candidate>,
    width: u32,
    height: u32,
    img: Option<&RgbImage>,
    params: &FloorLineParams,
    caps: [usize; 2],
) -> Vec<FloorLine> {
    let min_cov = params.min_coverage_frac * width as f32;
    cands.retain(|c| c.coverage >= min_cov);
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    let sep = params.min_separation_frac * width as f32;
    let pair_max = params.pair_max_frac * width.max(height) as f32;
    let mut kept: Vec<(FloorLine, usize)> = Vec::new();
    let mut counts = [0usize; 2];
    for mut c in cands {
        if counts[c.group] >= caps[c.group] {
            continue;
        }
        // The lower edge of a bright face: move it to the face's top edge.
        if let Some(img) = img.filter(|_| c.contrast < 0.0) {
            let min_step = -c.contrast * params.top_edge_min_ratio;
            if let Some(d) = top_edge_above(img, &c.line, pair_max, min_step) {
                c.line.p1.y -= d;
                c.line.p2.y -= d;
            }
        }
        // Near-duplicates: within one facade, close at the weaker's middle (on
        // the kept line's extension: two pieces of one floor are one); across
        // facades, close at the middle of their common x-range only (a side
        // facade's line is not a duplicate of the main facade's extension).
        let group = c.group;
        let is_dup = |kept: &[(FloorLine, usize)], line: &FloorLine| {
            let mid = line.point_at(0.5);
            kept.iter().any(|(k, g)| {
                if *g == group {
                    return k.y_at(mid.x).is_some_and(|y| (y - mid.y).abs() < sep)
                        && mid.x >= k.p1.x.min(line.p1.x)
                        && mid.x <= k.p2.x.max(line.p2.x);
                }
                let lo = k.p1.x.min(k.p2.x).max(line.p1.x.min(line.p2.x));
                let hi = k.p1.x.max(k.p2.x).min(line.p1.x.max(line.p2.x));
                let x = 0.5 * (lo + hi);
                lo <= hi
                    && matches!((k.y_at(x), line.y_at(x)), (Some(a), Some(b)) if (a - b).abs() < sep)
            })
        };
        // A near-duplicate of a kept line is dropped before the (costlier) refinement.
        if is_dup(&kept, &c.line) {
            continue;
        }
        let (mut upper, mut lower) = (None, None);
        if let Some(img) = img {
            if let Some(r) = refine_line(img, &c.line, &params.refine) {
                c.line = r.line;
                upper = r.upper;
                lower = r.lower;
            }
        }
        for line in std::iter::once(c.line).chain(upper).chain(lower) {
            if !is_dup(&kept, &line) && counts[c.group] < caps[c.group] {
                kept.push((line, c.group));
                counts[c.group] += 1;
            }
        }
    }
    kept.into_iter().map(|(l, _)| l).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(a: (f32, f32), b: (f32, f32), vp: usize) -> Segment {
        let mut s = Segment::new(Point::new(a.0, a.1), Point::new(b.0, b.1), 1.0, 5.0);
        s.vp = Some(vp);
        s
    }

    #[test]
    fn broken_pieces_of_one_edge_merge_and_rank_by_coverage() {
        // VP far to the right at (3000, 100): floors converge slightly.
        let vp = VanishingPoint {
            h: [3000.0, 100.0, 1.0],
            support: 1.0,
        };
        let on = |y0: f32, x: f32| {
            // The line through (0, y0) and the VP, at column x.
            y0 + (100.0 - y0) * x / 3000.0
        };
        let mut segs = Vec::new();
        // Floor A at y0 = 300: three pieces, 500 px of coverage.
        for (a, b) in [(50.0, 200.0), (260.0, 400.0), (420.0, 630.0)] {
            segs.push(seg((a, on(300.0, a) + 0.4), (b, on(300.0, b) - 0.3), 0));
        }
        // Floor B at y0 = 420: one short piece.
        segs.push(seg((100.0, on(420.0, 100.0)), (200.0, on(420.0, 200.0)), 0));
        // A vertical segment of another VP is ignored.
        segs.push(seg((320.0, 10.0), (320.0, 300.0), 1));
        let params = FloorLineParams {
            min_coverage_frac: 0.05,
            ..FloorLineParams::default()
        };
        let floors = find_floors(&segs, &[(vp, true)], 640, 480, &params);
        assert_eq!(floors.len(), 2, "{floors:?}");
        let a = floors[0];
        assert!(
            (a.p1.x - 50.0).abs() < 1.0 && (a.p2.x - 630.0).abs() < 1.0,
            "{a:?}"
        );
        assert!(
            (a.y_at(300.0).unwrap() - on(300.0, 300.0)).abs() < 0.5,
            "{a:?}"
        );
        assert!((a.support - (150.0 + 140.0 + 210.0)).abs() < 2.0);
        assert!((floors[1].y_at(150.0).unwrap() - on(420.0, 150.0)).abs() < 0.5);
    }

    #[test]
    fn fronto_parallel_view_with_vp_at_infinity() {
        let vp = VanishingPoint {
            h: [1.0, 0.0, 0.0],
            support: 1.0,
        };
        let segs = vec![
            seg((10.0, 100.2), (300.0, 99.8), 0),
            seg((320.0, 100.1), (600.0, 100.0), 0),
            seg((10.0, 200.0), (400.0, 200.0), 0),
        ];
        let floors = find_floors(&segs, &[(vp, true)], 640, 480, &FloorLineParams::default());
        assert_eq!(floors.len(), 2);
        assert!((floors[0].y_at(300.0).unwrap() - 100.0).abs() < 0.3);
        assert!((floors[0].p2.x - 600.0).abs() < 0.5);
        assert!((floors[1].y_at(0.0).unwrap() - 200.0).abs() < 1e-3);
    }

    #[test]
    fn lower_edge_of_a_bright_slab_face_moves_to_its_top_edge() {
        // Dark interior with a bright slab face from y = 200 (top) to 206.
        let mut img = RgbImage::from_pixel(640, 480, image::Rgb([40, 40, 40]));
        for y in 200..206 {
            for x in 0..640 {
                img.put_pixel(x, y, image::Rgb([200, 200, 200]));
            }
        }
        let vp = VanishingPoint {
            h: [1.0, 0.0, 0.0],
            support: 1.0,
        };
        // Only the lower edge was detected as a segment.
        let segs = vec![seg((10.0, 206.0), (600.0, 206.0), 0)];
        let params = FloorLineParams {
            pair_max_frac: 0.012,
            ..FloorLineParams::default()
        };
        let plain = find_floors(&segs, &[(vp, true)], 640, 480, &params);
        assert!((plain[0].y_at(300.0).unwrap() - 206.0).abs() < 0.1);
        let floors = find_floors_in_image(&segs, &[(vp, true)], &img, &params);
        assert_eq!(floors.len(), 1);
        let y = floors[0].y_at(300.0).unwrap();
        assert!((y - 200.0).abs() < 0.6, "{floors:?}");
        // A top edge stays where it is.
        let segs = vec![seg((10.0, 200.0), (600.0, 200.0), 0)];
        let floors = find_floors_in_image(&segs, &[(vp, true)], &img, &params);
        assert!((floors[0].y_at(300.0).unwrap() - 200.0).abs() < 0.1);
    }

    #[test]
    fn second_facade_found_without_its_vp() {
        // Main facade: lines through (3000, 300); side facade: lines through
        // (-800, 250), whose segments no VP claims.
        let main = VanishingPoint {
            h: [3000.0, 300.0, 1.0],
            support: 0.0,
        };
        let mut segs = Vec::new();
        let mut main_len = 0.0;
        for k in 0..6 {
            let y0 = 100.0 + 70.0 * k as f32;
            let (a, b) = (700.0, 1200.0);
            let f = |x: f32| y0 + (300.0 - y0) * x / 3000.0;
            segs.push(seg((a, f(a)), (b, f(b)), 0));
            main_len += 500.0;
        }
        // Side facade at x 100..600, lines through (-800, 250).
        let side_y = |y0: f32, x: f32| y0 + (250.0 - y0) * (x - 100.0) / (-900.0);
        for k in 0..5 {
            let y0 = 120.0 + 80.0 * k as f32;
            for (a, b) in [(110.0, 300.0), (330.0, 590.0)] {
                let mut s = seg((a, side_y(y0, a)), (b, side_y(y0, b)), 0);
                s.vp = None;
                segs.push(s);
            }
        }
        let vps = [(
            VanishingPoint {
                support: main_len,
                ..main
            },
            true,
        )];
        let free = second_facade(&segs, &vps, 0, 1280, 720).expect("second facade");
        let (x, y) = (free.h[0] / free.h[2], free.h[1] / free.h[2]);
        assert!(
            (x + 800.0).abs() < 5.0 && (y - 250.0).abs() < 5.0,
            "{x} {y}"
        );
        assert_eq!(free.members.len(), 10);
        let floors = find_floors(&segs, &vps, 1280, 720, &FloorLineParams::default());
        // Six main lines and five side lines (the two pieces of each merged).
        assert_eq!(floors.len(), 11, "{floors:?}");
        let off = FloorLineParams {
            free_second_vp_ratio: 0.0,
            ..FloorLineParams::default()
        };
        assert_eq!(find_floors(&segs, &vps, 1280, 720, &off).len(), 6);
    }

    #[test]
    fn a_faint_slab_edge_without_segments_is_found_by_the_sweep() {
        // A dark facade with a faint step (12 grey levels) along a line of the
        // VP's pencil; one strong segment of another floor is all LSD gave.
        let vp = VanishingPoint {
            h: [3000.0, 300.0, 1.0],
            support: 1.0,
        };
        let on = |y0: f32, x: f32| y0 + (300.0 - y0) * x / 3000.0;
        let img = RgbImage::from_fn(1280, 720, |x, y| {
            let xc = x as f32 + 0.5;
            let g = if (y as f32 + 0.5) > on(500.0, xc) && (100..1100).contains(&x) {
                42
            } else {
                30
            };
            image::Rgb([g, g, g])
        });
        let segs = vec![seg(
            (100.0, on(200.0, 100.0)),
            (1100.0, on(200.0, 1100.0)),
            0,
        )];
        let found = |params: &FloorLineParams| {
            find_floors_in_image(&segs, &[(vp, true)], &img, params)
                .iter()
                .any(|f| (f.y_at(600.0).unwrap() - on(500.0, 600.0)).abs() < 1.0)
        };
        let with_sweep = FloorLineParams {
            sweep_min_step: 8.0,
            max_floors: 120,
            ..FloorLineParams::default()
        };
        assert!(found(&with_sweep));
        assert!(
            !found(&FloorLineParams::default()),
            "the sweep is off by default"
        );
    }

    #[test]
    fn model_files_from_before_the_sweep_keep_it_off() {
        let old: FloorLineParams = serde_json::from_str(r#"{"max_floors": 80}"#).unwrap();
        assert_eq!(old.sweep_min_step, 0.0);
    }

    #[test]
    fn union_of_overlapping_intervals() {
        assert_eq!(
            union_length(vec![(0.0, 10.0), (5.0, 20.0), (30.0, 31.0)]),
            21.0
        );
    }
}
