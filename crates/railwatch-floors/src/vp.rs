//! Vanishing points from line segments: a Manhattan triplet found by Lu et al.'s
//! 2-line exhaustive search (2017) scored on a polar grid of segment-pair
//! intersections, then refined per point by iteratively re-weighted least squares
//! on the Gaussian sphere (the M-step of Kosecka & Zhang's EM "video compass").
//!
//! Working space: each segment's interpretation-plane normal
//! `n = normalize(K^-1 p x K^-1 q)`; a direction `d` explains the segment when
//! `|n . d|` (the sine of the angle between `d` and that plane) is small.
//! Points at infinity need no special case there.
//!
//! The focal length is needed for the orthogonality constraint. Without it, a
//! typical drone camera is assumed: 84 degrees diagonal field of view (DJI
//! Phantom/Mavic class), i.e. `f = (diagonal / 2) / tan(42 deg)`.
//!
//! It does not merge segments into floor lines: see [`crate::floors`].

use railwatch_core::VanishingPoint;
use serde::{Deserialize, Serialize};

use crate::segments::{cross, Segment};

/// Pinhole camera used to lift pixels onto the Gaussian sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Principal point `(x, y)`, pixels.
    pub principal_point: [f64; 2],
}

impl Camera {
    /// Assumed diagonal field of view of a typical drone camera, degrees.
    pub const TYPICAL_DIAGONAL_FOV_DEG: f64 = 84.0;

    /// The camera of a `width x height` image: principal point at the centre, the
    /// given focal length or the typical drone one.
    pub fn for_image(width: u32, height: u32, focal_px: Option<f32>) -> Self {
        let (w, h) = (width as f64, height as f64);
        let f = match focal_px {
            Some(f) if f.is_finite() && f > 0.0 => f as f64,
            _ => 0.5 * w.hypot(h) / (0.5 * Self::TYPICAL_DIAGONAL_FOV_DEG).to_radians().tan(),
        };
        Self {
            focal_px: f,
            principal_point: [0.5 * w, 0.5 * h],
        }
    }

    /// Ray direction (unnormalised) of a pixel.
    fn ray(&self, x: f32, y: f32) -> [f64; 3] {
        [
            (x as f64 - self.principal_point[0]) / self.focal_px,
            (y as f64 - self.principal_point[1]) / self.focal_px,
            1.0,
        ]
    }

    /// Homogeneous pixel coordinates `K d` of a camera direction.
    pub fn to_pixels(&self, d: [f64; 3]) -> [f64; 3] {
        [
            self.focal_px * d[0] + self.principal_point[0] * d[2],
            self.focal_px * d[1] + self.principal_point[1] * d[2],
            d[2],
        ]
    }
}

/// Whether a vanishing point is the image of vertical or horizontal lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VpKind {
    /// Vertical building edges (the direction with the largest `|y|` in the camera frame).
    Vertical,
    /// A horizontal direction (a facade's floors, or a second facade's).
    Horizontal,
}

/// A vanishing point with its kind and its unit direction in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VpEstimate {
    /// Homogeneous pixel coordinates (`w = 0` at infinity) and support (pixels of
    /// consistent segments).
    pub vp: VanishingPoint,
    /// Vertical or horizontal.
    pub kind: VpKind,
    /// Unit direction in the camera frame (sign arbitrary).
    pub direction: [f64; 3],
    /// Number of segments assigned to it.
    pub segments: usize,
}

/// Parameters of the vanishing-point search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VpParams {
    /// Number of 2-line hypotheses for the first direction.
    pub hypotheses: usize,
    /// Step of the exhaustive search for the second direction, degrees.
    pub search_step_deg: f64,
    /// Polar grid cell, degrees.
    pub grid_cell_deg: f64,
    /// Only the longest this-many segments form the pairwise-intersection grid.
    pub max_grid_segments: usize,
    /// A segment is an inlier of a direction when the angle to its plane is below this, degrees.
    pub inlier_deg: f64,
    /// Re-weighting rounds of the refinement.
    pub refine_rounds: usize,
    /// Scale of the refinement's robust weight (Gaussian on the residual), degrees.
    pub refine_sigma_deg: f64,
    /// Snap the three refined directions to the nearest orthogonal triplet.
    pub orthogonalize: bool,
    /// A vanishing point is reported only with at least this support, as a fraction
    /// of the total segment length.
    pub min_support_frac: f32,
    /// ... and at least this many segments.
    pub min_segments: usize,
    /// Seed of the deterministic sampler.
    pub seed: u64,
}

impl Default for VpParams {
    fn default() -> Self {
        Self {
            hypotheses: 80,
            search_step_deg: 1.0,
            grid_cell_deg: 1.0,
            max_grid_segments: 250,
            inlier_deg: 2.0,
            refine_rounds: 4,
            refine_sigma_deg: 1.0,
            orthogonalize: false,
            min_support_frac: 0.03,
            min_segments: 3,
            seed: 0x5eed,
        }
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = dot(a, a).sqrt();
    (n > 1e-12 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

/// A small deterministic generator (SplitMix64), so results do not depend on a crate's RNG.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// `sqrt(a^2 + b^2)` without libm's overflow-safe (and slow) `hypot`; the
/// arguments here are components of unit vectors.
trait HypotFast {
    fn hypot_fast(self, other: f64) -> f64;
}

impl HypotFast for f64 {
    fn hypot_fast(self, other: f64) -> f64 {
        (self * self + other * other).sqrt()
    }
}

/// `atan2(y, x)` by a minimax polynomial on `[0, 1]` (max error 2e-4 rad, 0.011 deg),
/// in `(-pi, pi]`; `0` at the origin.
fn fast_atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    let mut r = ((-0.046_496_474_9 * s + 0.159_314_22) * s - 0.327_622_764) * s * a + a;
    if ay > ax {
        r = std::f64::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = std::f64::consts::PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// The polar grid over the hemisphere `z >= 0`: latitude from the optical axis
/// in `[0, 90]`, longitude in `[0, 360)`.
struct PolarGrid {
    cell: f64,
    n_lat: usize,
    n_lon: usize,
    acc: Vec<f64>,
}

impl PolarGrid {
    fn new(cell_deg: f64) -> Self {
        let cell = cell_deg.clamp(0.1, 10.0);
        let n_lat = (90.0 / cell).ceil() as usize + 1;
        let n_lon = (360.0 / cell).ceil() as usize;
        Self {
            cell,
            n_lat,
            n_lon,
            acc: vec![0.0; n_lat * n_lon],
        }
    }

    fn index(&self, d: [f64; 3]) -> usize {
        let d = if d[2] < 0.0 { [-d[0], -d[1], -d[2]] } else { d };
        // acos(z) of a unit vector, as atan2(|xy|, z): the polynomial atan2 is
        // far cheaper than libm's and within 0.011 deg (the cells are 1 degree).
        let lat = fast_atan2(d[0].hypot_fast(d[1]), d[2]).to_degrees();
        let mut lon = fast_atan2(d[1], d[0]).to_degrees();
        if lon < 0.0 {
            lon += 360.0;
        }
        let i = ((lat / self.cell) as usize).min(self.n_lat - 1);
        // `lon < 360`, so the cell is at most `n_lon` (a rounding at 360): wrap
        // it without an integer division.
        let mut j = (lon / self.cell) as usize;
        if j >= self.n_lon {
            j %= self.n_lon;
        }
        i * self.n_lon + j
    }

    fn add(&mut self, d: [f64; 3], w: f64) {
        let k = self.index(d);
        self.acc[k] += w;
    }

    /// Sums each cell with its 8 neighbours (longitude wraps), so that a
    /// direction near a cell border is not penalised.
    fn smooth(&mut self) {
        let n_lon = self.n_lon;
        let mut out = vec![0.0; self.acc.len()];
        for i in 0..self.n_lat {
            let rows = [
                i.checked_sub(1),
                Some(i),
                Some(i + 1).filter(|&r| r < self.n_lat),
            ];
            for j in 0..n_lon {
                let jm = if j == 0 { n_lon - 1 } else { j - 1 };
                let jp = if j + 1 == n_lon { 0 } else { j + 1 };
                // Same order of summation as cell by cell (previous row first,
                // then west, centre, east), without divisions.
                let mut s = 0.0;
                for ii in rows.into_iter().flatten() {
                    let row = &self.acc[ii * n_lon..(ii + 1) * n_lon];
                    s += row[jm];
                    s += row[j];
                    s += row[jp];
                }
                out[i * n_lon + j] = s;
            }
        }
        self.acc = out;
    }

    fn score(&self, d: [f64; 3]) -> f64 {
        self.acc[self.index(d)]
    }
}

/// A segment lifted onto the sphere.
struct Lifted {
    n: [f64; 3],
    len: f64,
}

/// Estimates up to three vanishing points (a Manhattan frame) from segments.
///
/// Returns them strongest first (by support), each with its kind, and sets
/// `segment.vp` to the index of the point each segment is assigned to (the
/// direction with the smallest residual below `params.inlier_deg`).
/// Fewer than three are returned when a direction has too little support (e.g. a
/// fronto-parallel facade without a second horizontal direction); none when there
/// are fewer than two usable segments.
pub fn estimate_vps(segments: &mut [Segment], cam: &Camera, params: &VpParams) -> Vec<VpEstimate> {
    for s in segments.iter_mut() {
        s.vp = None;
    }
    let lifted: Vec<(usize, Lifted)> = segments
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            let n = normalize(cross(cam.ray(s.p.x, s.p.y), cam.ray(s.q.x, s.q.y)))?;
            Some((
                i,
                Lifted {
                    n,
                    len: s.length() as f64,
                },
            ))
        })
        .collect();
    if lifted.len() < 2 {
        return Vec::new();
    }
    let total_len: f64 = lifted.iter().map(|(_, l)| l.len).sum();

    // Pairwise intersections of the longest segments, accumulated on the grid.
    let mut order: Vec<usize> = (0..lifted.len()).collect();
    order.sort_by(|&a, &b| lifted[b].1.len.total_cmp(&lifted[a].1.len));
    order.truncate(params.max_grid_segments.max(2));
    let mut grid = PolarGrid::new(params.grid_cell_deg);
    for (a, &i) in order.iter().enumerate() {
        for &j in &order[a + 1..] {
            let (li, lj) = (&lifted[i].1, &lifted[j].1);
            let c = cross(li.n, lj.n);
            let s = dot(c, c).sqrt();
            // Nearly parallel interpretation planes meet at an unstable point.
            if s < 0.02 {
                continue;
            }
            grid.add([c[0] / s, c[1] / s, c[2] / s], li.len * lj.len * s);
        }
    }
    grid.smooth();

    // Lu et al.: first direction from two random segments, the second by an
    // exhaustive sweep of the great circle orthogonal to it, the third their cross.
    let mut rng = SplitMix(params.seed);
    let pick_pool: Vec<usize> = order.clone();
    let mut best: Option<(f64, [[f64; 3]; 3])> = None;
    let steps = (180.0 / params.search_step_deg.clamp(0.05, 30.0)).ceil() as usize;
    let sweep: Vec<(f64, f64)> = (0..steps)
        .map(|k| (k as f64 * params.search_step_deg).to_radians().sin_cos())
        .collect();
    let quarter = ((steps as f64 * params.search_step_deg - 180.0).abs() < 1e-9 && steps % 2 == 0)
        .then_some(steps / 2);
    let mut s2 = vec![0.0f64; steps];
    for _ in 0..params.hypotheses.max(1) {
        let i = pick_pool[rng.below(pick_pool.len())];
        let j = pick_pool[rng.below(pick_pool.len())];
        if i == j {
            continue;
        }
        let Some(v1) = normalize(cross(lifted[i].1.n, lifted[j].1.n)) else {
            continue;
        };
        // Orthonormal basis (a, b) of the plane orthogonal to v1.
        let helper = if v1[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let Some(a) = normalize(cross(v1, helper)) else {
            continue;
        };
        let b = cross(v1, a);
        let s1 = grid.score(v1);
        let v2_at = |k: usize| {
            let (st, ct) = sweep[k];
            [
                ct * a[0] + st * b[0],
                ct * a[1] + st * b[1],
                ct * a[2] + st * b[2],
            ]
        };
        for (k, s) in s2.iter_mut().enumerate() {
            *s = grid.score(v2_at(k));
        }
        for k in 0..steps {
            // v1 x v2(t) = v2(t + 90 deg) (b = v1 x a, v1 x b = -a), and a
            // direction and its opposite share a cell: when the sweep holds
            // t + 90, its score is already known.
            let s3 = match quarter {
                Some(q) => s2[(k + q) % steps],
                None => grid.score(cross(v1, v2_at(k))),
            };
            let score = s1 + s2[k] + s3;
            if best.as_ref().is_none_or(|(bs, _)| score > *bs) {
                let v2 = v2_at(k);
                best = Some((score, [v1, v2, cross(v1, v2)]));
            }
        }
    }
    let Some((_, mut dirs)) = best else {
        return Vec::new();
    };

    // Refinement: robustly re-weighted smallest eigenvector of sum w n n^T.
    let inlier = params.inlier_deg.to_radians().sin();
    let sigma = params.refine_sigma_deg.to_radians().sin();
    for _ in 0..params.refine_rounds {
        for k in 0..3 {
            let d = dirs[k];
            let mut m = nalgebra::Matrix3::<f64>::zeros();
            let mut used = 0usize;
            for (_, l) in &lifted {
                let r = dot(l.n, d).abs();
                if r > 3.0 * inlier {
                    continue;
                }
                // Segments much closer to another direction are not this one's.
                let closest = (0..3).all(|o| o == k || dot(l.n, dirs[o]).abs() >= r);
                if !closest {
                    continue;
                }
                let w = l.len * (-0.5 * (r / sigma).powi(2)).exp();
                let nv = nalgebra::Vector3::new(l.n[0], l.n[1], l.n[2]);
                m += w * nv * nv.transpose();
                used += 1;
            }
            if used < 2 {
                continue;
            }
            let eig = m.symmetric_eigen();
            let (imin, _) =
                eig.eigenvalues
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::INFINITY),
                        |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc },
                    );
            let e = eig.eigenvectors.column(imin);
            if let Some(nd) = normalize([e[0], e[1], e[2]]) {
                dirs[k] = nd;
            }
        }
    }
    if params.orthogonalize {
        dirs = nearest_rotation(dirs);
    }

    // Assignment and support.
    let mut support = [0.0f64; 3];
    let mut count = [0usize; 3];
    let mut assign = vec![None; segments.len()];
    for (i, l) in &lifted {
        let (k, r) = (0..3)
            .map(|k| (k, dot(l.n, dirs[k]).abs()))
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        if r <= inlier {
            support[k] += l.len;
            count[k] += 1;
            assign[*i] = Some(k);
        }
    }
    let vertical = (0..3)
        .max_by(|&a, &b| dirs[a][1].abs().total_cmp(&dirs[b][1].abs()))
        .unwrap_or(0);
    let mut ks: Vec<usize> = (0..3)
        .filter(|&k| {
            count[k] >= params.min_segments
                && support[k] >= params.min_support_frac as f64 * total_len
        })
        .collect();
    ks.sort_by(|&a, &b| support[b].total_cmp(&support[a]));
    let mut out = Vec::with_capacity(ks.len());
    for (rank, &k) in ks.iter().enumerate() {
        for (s, a) in segments.iter_mut().zip(&assign) {
            if *a == Some(k) {
                s.vp = Some(rank);
            }
        }
        out.push(VpEstimate {
            vp: VanishingPoint {
                h: cam.to_pixels(dirs[k]),
                support: support[k] as f32,
            },
            kind: if k == vertical {
                VpKind::Vertical
            } else {
                VpKind::Horizontal
            },
            direction: dirs[k],
            segments: count[k],
        });
    }
    out
}

/// The orthonormal triplet nearest (Frobenius) to three unit directions, keeping
/// each direction's sign.
fn nearest_rotation(d: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let m = nalgebra::Matrix3::from_columns(&[
        nalgebra::Vector3::from(d[0]),
        nalgebra::Vector3::from(d[1]),
        nalgebra::Vector3::from(d[2]),
    ]);
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let r = u * vt;
            [0, 1, 2].map(|k| {
                let c = r.column(k);
                [c[0], c[1], c[2]]
            })
        }
        _ => d,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::Point;

    #[test]
    fn fast_atan2_matches_libm_in_every_quadrant() {
        let mut worst = 0.0f64;
        for i in 0..720 {
            let t = (i as f64 * 0.5 - 179.9).to_radians();
            for r in [1e-3, 1.0, 7.5] {
                let (y, x) = (r * t.sin(), r * t.cos());
                worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2.5e-4, "max error {worst} rad");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        assert!((fast_atan2(0.0, -1.0) - std::f64::consts::PI).abs() < 1e-12);
    }

    /// Segments pointing at three known orthogonal directions (with no noise) give
    /// back those directions.
    #[test]
    fn synthetic_segments_converge_to_known_points() {
        let cam = Camera {
            focal_px: 600.0,
            principal_point: [320.0, 240.0],
        };
        // A rotated Manhattan frame.
        let (a, b) = (0.5f64, 0.2f64);
        let dirs = [
            [a.cos(), 0.0, a.sin()],
            [-a.sin() * b.sin(), b.cos(), a.cos() * b.sin()],
            [-a.sin() * b.cos(), -b.sin(), a.cos() * b.cos()],
        ];
        let mut segs = Vec::new();
        let mut rng = SplitMix(7);
        for (k, d) in dirs.iter().enumerate() {
            let v = cam.to_pixels(*d);
            for _ in 0..(30 - 8 * k) {
                // A random image point, and a segment from it towards the VP.
                let px = 40.0 + (rng.below(560)) as f64;
                let py = 40.0 + (rng.below(400)) as f64;
                let (tx, ty) = (v[0] - px * v[2], v[1] - py * v[2]);
                let n = tx.hypot(ty);
                let len = 30.0 + rng.below(60) as f64;
                let q = (px + tx / n * len, py + ty / n * len);
                segs.push(Segment::new(
                    Point::new(px as f32, py as f32),
                    Point::new(q.0 as f32, q.1 as f32),
                    1.0,
                    5.0,
                ));
            }
        }
        let vps = estimate_vps(&mut segs, &cam, &VpParams::default());
        assert_eq!(vps.len(), 3);
        for d in dirs {
            let err = vps
                .iter()
                .map(|e| dot(e.direction, d).abs().min(1.0).acos().to_degrees())
                .fold(f64::INFINITY, f64::min);
            assert!(err < 0.2, "direction {d:?} off by {err} deg: {vps:?}");
        }
        assert_eq!(vps.iter().filter(|v| v.kind == VpKind::Vertical).count(), 1);
        let vert = vps.iter().find(|v| v.kind == VpKind::Vertical).unwrap();
        assert!(dot(vert.direction, dirs[1]).abs() > 0.999);
        assert!(segs.iter().all(|s| s.vp.is_some()));
    }

    #[test]
    fn typical_camera_when_focal_is_unknown() {
        let c = Camera::for_image(4000, 3000, None);
        let diag_half_fov = (2500.0 / c.focal_px).atan().to_degrees();
        assert!((diag_half_fov - 42.0).abs() < 1e-6);
        assert_eq!(Camera::for_image(640, 480, Some(500.0)).focal_px, 500.0);
    }
}
