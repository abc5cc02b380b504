//! Z-buffered rasterisation of planar convex polygons with multisampling.
//!
//! Each pixel holds `spp` samples (1 or 4, rotated grid) of depth, colour and
//! object id. A polygon is shaded once per pixel it touches (at the pixel
//! centre, on its plane) and the colour is written to the samples it covers
//! and wins the depth test, so thin posts a pixel or two wide get correct
//! partial coverage when the samples are averaged. Depth is exact per sample
//! (ray-plane intersection), so there is no perspective interpolation error.
//! Sky, haze and everything photometric happen elsewhere.

use crate::camera::{Camera, NEAR};
use crate::math::{v3, V3};

/// Sample offsets inside a pixel for 4x multisampling (rotated grid).
const OFFS4: [(f32, f32); 4] = [
    (0.375, 0.125),
    (0.875, 0.375),
    (0.125, 0.625),
    (0.625, 0.875),
];
const OFFS1: [(f32, f32); 1] = [(0.5, 0.5)];

/// What the shader gets for one pixel of one polygon.
#[derive(Debug, Clone, Copy)]
pub struct Fragment {
    /// World point on the polygon's plane under the pixel centre.
    pub p: V3,
    /// Camera depth of that point.
    pub depth: f32,
    /// Size of one pixel on the surface, metres (depth / focal).
    pub px: f32,
}

/// A multisampled frame buffer.
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub spp: usize,
    pub depth: Vec<f32>,
    pub color: Vec<[f32; 3]>,
    pub id: Vec<u32>,
}

impl Frame {
    /// An empty frame (infinite depth, black, id 0). `spp` is 1 or 4.
    pub fn new(width: u32, height: u32, spp: usize) -> Self {
        let spp = if spp >= 4 { 4 } else { 1 };
        let n = width as usize * height as usize * spp;
        Frame {
            width,
            height,
            spp,
            depth: vec![f32::INFINITY; n],
            color: vec![[0.0; 3]; n],
            id: vec![0; n],
        }
    }

    /// Sample offsets of this frame.
    pub fn offsets(&self) -> &'static [(f32, f32)] {
        if self.spp == 4 {
            &OFFS4
        } else {
            &OFFS1
        }
    }

    /// Draws the world polygon `pts` (planar, convex, normal `n`) seen by `cam`.
    ///
    /// `shade` returns the colour of a fragment or `None` to leave it empty
    /// (alpha-tested foliage). Returns nothing; samples it wins get `id`.
    pub fn draw<F>(&mut self, cam: &Camera, pts: &[V3; 4], n: V3, id: u32, mut shade: F)
    where
        F: FnMut(&Fragment) -> Option<[f32; 3]>,
    {
        // To camera coordinates and clip against the near plane.
        let mut poly: [V3; 8] = [V3::default(); 8];
        let mut np = 0;
        let cp: [V3; 4] = [
            cam.to_cam(pts[0]),
            cam.to_cam(pts[1]),
            cam.to_cam(pts[2]),
            cam.to_cam(pts[3]),
        ];
        for i in 0..4 {
            let a = cp[i];
            let b = cp[(i + 1) % 4];
            let ain = a.z > NEAR;
            let bin = b.z > NEAR;
            if ain {
                poly[np] = a;
                np += 1;
            }
            if ain != bin {
                let t = (NEAR - a.z) / (b.z - a.z);
                poly[np] = a + (b - a) * t;
                poly[np].z = NEAR + 1e-5;
                np += 1;
            }
        }
        if np < 3 {
            return;
        }
        let mut xs = [0.0f32; 8];
        let mut ys = [0.0f32; 8];
        let (mut ymin, mut ymax) = (f32::INFINITY, f32::NEG_INFINITY);
        let (mut xmin, mut xmax) = (f32::INFINITY, f32::NEG_INFINITY);
        for i in 0..np {
            let (x, y) = cam.cam_to_px(poly[i]);
            xs[i] = x;
            ys[i] = y;
            ymin = ymin.min(y);
            ymax = ymax.max(y);
            xmin = xmin.min(x);
            xmax = xmax.max(x);
        }
        let (w, h) = (self.width as f32, self.height as f32);
        if ymax < 0.0 || ymin >= h || xmax < 0.0 || xmin >= w {
            return;
        }
        // Plane in camera coordinates: depth(x, y) = dc / (A x + B y + C).
        let nc = cam.r.mul_v(n);
        let dc = nc.dot(poly[0]);
        let fa = nc.x / cam.f;
        let fb = nc.y / cam.f;
        let fc = nc.z - fa * cam.cx - fb * cam.cy;
        let avg_depth = poly[..np].iter().map(|q| q.z).sum::<f32>() / np as f32;
        let depth_at = |x: f32, y: f32| {
            let den = fa * x + fb * y + fc;
            let d = dc / den;
            if den.abs() < 1e-9 || d.is_nan() || d <= 0.0 {
                avg_depth
            } else {
                d
            }
        };
        let rinv = cam.r.transpose();
        let offs = self.offsets();
        let spp = self.spp;
        let y0 = ymin.floor().max(0.0) as i32;
        let y1 = (ymax.ceil() as i32).min(self.height as i32 - 1);
        let wi = self.width as i32;
        for py in y0..=y1 {
            // Span of the polygon on each sample row of this pixel row.
            let mut spans = [(f32::INFINITY, f32::NEG_INFINITY); 4];
            let mut lo = f32::INFINITY;
            let mut hi = f32::NEG_INFINITY;
            for (s, &(_, oy)) in offs.iter().enumerate() {
                let yy = py as f32 + oy;
                let (mut a, mut b) = (f32::INFINITY, f32::NEG_INFINITY);
                for i in 0..np {
                    let j = (i + 1) % np;
                    let (ya, yb) = (ys[i], ys[j]);
                    if (ya <= yy && yy < yb) || (yb <= yy && yy < ya) {
                        let t = (yy - ya) / (yb - ya);
                        let x = xs[i] + (xs[j] - xs[i]) * t;
                        a = a.min(x);
                        b = b.max(x);
                    }
                }
                spans[s] = (a, b);
                if a <= b {
                    lo = lo.min(a);
                    hi = hi.max(b);
                }
            }
            if lo > hi {
                continue;
            }
            let x0 = (lo - 1.0).floor().max(0.0) as i32;
            let x1 = (hi.ceil() as i32).min(wi - 1);
            for px in x0..=x1 {
                let base = (py as usize * self.width as usize + px as usize) * spp;
                let mut mask = 0u8;
                let mut dep = [0.0f32; 4];
                for (s, &(ox, oy)) in offs.iter().enumerate() {
                    let sx = px as f32 + ox;
                    let (a, b) = spans[s];
                    if sx >= a && sx < b {
                        let d = depth_at(sx, py as f32 + oy);
                        if d < self.depth[base + s] {
                            mask |= 1 << s;
                            dep[s] = d;
                        }
                    }
                }
                if mask == 0 {
                    continue;
                }
                let (cxp, cyp) = (px as f32 + 0.5, py as f32 + 0.5);
                let dcen = depth_at(cxp, cyp);
                let ray = v3((cxp - cam.cx) / cam.f, (cyp - cam.cy) / cam.f, 1.0);
                let p = cam.c + rinv.mul_v(ray * dcen);
                let frag = Fragment {
                    p,
                    depth: dcen,
                    px: dcen * ray.len() / cam.f,
                };
                if let Some(col) = shade(&frag) {
                    for s in 0..spp {
                        if mask & (1 << s) != 0 {
                            self.depth[base + s] = dep[s];
                            self.color[base + s] = col;
                            self.id[base + s] = id;
                        }
                    }
                }
            }
        }
    }

    /// Number of samples carrying `id`, per id, for ids `1..=n` (index 0 unused).
    pub fn id_counts(&self, n: usize) -> Vec<u32> {
        let mut c = vec![0u32; n + 1];
        for &i in &self.id {
            let i = i as usize;
            if i > 0 && i <= n {
                c[i] += 1;
            }
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_covers_its_projected_area_and_nearer_wins() {
        let cam = Camera::look(v3(0.0, 0.0, 10.0), 0.0, 0.0, 0.0, 1.2, 200, 100);
        let mut fr = Frame::new(200, 100, 4);
        let far = [
            v3(-1.0, -1.0, 0.0),
            v3(1.0, -1.0, 0.0),
            v3(1.0, 1.0, 0.0),
            v3(-1.0, 1.0, 0.0),
        ];
        fr.draw(&cam, &far, v3(0.0, 0.0, 1.0), 1, |_| Some([1.0, 0.0, 0.0]));
        let near = [
            v3(-0.2, -0.2, 2.0),
            v3(0.2, -0.2, 2.0),
            v3(0.2, 0.2, 2.0),
            v3(-0.2, 0.2, 2.0),
        ];
        fr.draw(&cam, &near, v3(0.0, 0.0, 1.0), 2, |_| Some([0.0, 1.0, 0.0]));
        let c = fr.id_counts(2);
        // Far square: side 2 m at 10 m: 2 f / 10 px.
        let side_far = 2.0 * cam.f / 10.0;
        let side_near = 0.4 * cam.f / 8.0;
        let expect_far = 4.0 * (side_far * side_far - side_near * side_near);
        let expect_near = 4.0 * side_near * side_near;
        assert!(
            (c[1] as f32 - expect_far).abs() < 0.05 * expect_far,
            "{} vs {expect_far}",
            c[1]
        );
        assert!(
            (c[2] as f32 - expect_near).abs() < 0.1 * expect_near,
            "{} vs {expect_near}",
            c[2]
        );
    }
}
