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

use railwatch_core::{FloorLine, Point, VanishingPoint};
use serde::{Deserialize, Serialize};

use crate::segments::Segment;

/// Parameters of floor-line merging and selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FloorLineParams {
    /// Segments whose lines through the VP are closer than this (pixels at the
    /// segment, as a fraction of the image's longest side) belong to one floor line.
    pub merge_tol_frac: f32,
    /// At most this many floor lines are kept (the paper kept ten; slabs have two
    /// edges and scaffold rails compete, so more are kept here).
    pub max_floors: usize,
    /// A floor line must cover at least this fraction of the image width.
    pub min_coverage_frac: f32,
    /// Two kept lines closer than this (fraction of the longest side, measured at
    /// the middle of the weaker) are one: the weaker is dropped.
    pub min_separation_frac: f32,
    /// Floors are also taken from the second horizontal VP when its support is at
    /// least this fraction of the first's (a second facade at a corner).
    pub second_vp_support_ratio: f32,
    /// Without any horizontal VP, segments within this angle of the image
    /// horizontal are merged as a fronto-parallel pencil, degrees.
    pub fallback_horizontal_deg: f32,
    /// A VP farther than this many image diagonals from the image centre is
    /// treated as a direction (fronto-parallel pencil).
    pub infinity_diagonals: f64,
}

impl Default for FloorLineParams {
    fn default() -> Self {
        Self {
            merge_tol_frac: 0.0015,
            max_floors: 16,
            min_coverage_frac: 0.08,
            min_separation_frac: 0.006,
            second_vp_support_ratio: 0.5,
            fallback_horizontal_deg: 10.0,
            infinity_diagonals: 200.0,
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
            let (d, o) = pencil.line(c.u_sum / c.w_sum);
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
                let (x1, x2) = (o[0] + t1 * d[0], o[0] + t2 * d[0]);
                iv.push((x1.min(x2) as f32, x1.max(x2) as f32));
            }
            if !tmin.is_finite() || tmax <= tmin {
                return None;
            }
            let a = Point::new((o[0] + tmin * d[0]) as f32, (o[1] + tmin * d[1]) as f32);
            let b = Point::new((o[0] + tmax * d[0]) as f32, (o[1] + tmax * d[1]) as f32);
            Some(Candidate {
                line: FloorLine::new(a, b, c.w_sum as f32),
                coverage: union_length(iv),
            })
        })
        .collect()
}

/// Finds floor lines from segments already assigned to vanishing points.
///
/// `vps` are the points of [`crate::vp::estimate_vps`] in its order, each with a
/// flag telling whether it is horizontal; segments carry their `vp` index.
/// Returns at most `params.max_floors` lines, best (widest coverage) first.
pub fn find_floors(
    segments: &[Segment],
    vps: &[(VanishingPoint, bool)],
    width: u32,
    height: u32,
    params: &FloorLineParams,
) -> Vec<FloorLine> {
    let long = width.max(height) as f64;
    let tol = params.merge_tol_frac as f64 * long;
    let horizontals: Vec<usize> = (0..vps.len()).filter(|&k| vps[k].1).collect();
    let mut cands = Vec::new();
    if let Some(&first) = horizontals.first() {
        let mut use_vps = vec![first];
        if let Some(&second) = horizontals.get(1) {
            if vps[second].0.support >= params.second_vp_support_ratio * vps[first].0.support {
                use_vps.push(second);
            }
        }
        for k in use_vps {
            let Some(pencil) = Pencil::new(&vps[k].0, width, height, params.infinity_diagonals)
            else {
                continue;
            };
            let idx: Vec<usize> = (0..segments.len())
                .filter(|&i| segments[i].vp == Some(k))
                .collect();
            cands.extend(merge_pencil(segments, &idx, pencil, tol));
        }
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
    select(cands, width, params)
}

/// Ranks candidates by x-coverage, drops narrow ones and near-duplicates.
fn select(mut cands: Vec<Candidate>, width: u32, params: &FloorLineParams) -> Vec<FloorLine> {
    let min_cov = params.min_coverage_frac * width as f32;
    cands.retain(|c| c.coverage >= min_cov);
    cands.sort_by(|a, b| b.coverage.total_cmp(&a.coverage));
    let sep = params.min_separation_frac * width as f32;
    let mut kept: Vec<FloorLine> = Vec::new();
    for c in cands {
        if kept.len() >= params.max_floors {
            break;
        }
        let mid = c.line.point_at(0.5);
        let dup = kept.iter().any(|k| {
            k.y_at(mid.x).is_some_and(|y| (y - mid.y).abs() < sep)
                && mid.x >= k.p1.x.min(c.line.p1.x)
                && mid.x <= k.p2.x.max(c.line.p2.x)
        });
        if !dup {
            kept.push(c.line);
        }
    }
    kept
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
    fn union_of_overlapping_intervals() {
        assert_eq!(
            union_length(vec![(0.0, 10.0), (5.0, 20.0), (30.0, 31.0)]),
            21.0
        );
    }
}
