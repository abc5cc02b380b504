//! Lighting: a directional sun with a shadow map, sky ambient light, darkening
//! of deep building interiors, and specular glints on metal and glass.
//!
//! The shadow map is an orthographic depth map seen from the sun over the
//! building region, filled with the same convex-polygon scan conversion idea as
//! the camera rasteriser but without multisampling. This module does not do
//! haze, exposure or any other photometric step.

use crate::math::{v3, V3};
use crate::raster::Fragment;
use crate::scene::{Footprint, Quad, Scene};
use crate::texture::{albedo, Material, Tex};

/// Sun and sky light.
#[derive(Debug, Clone, Copy)]
pub struct Light {
    /// Unit vector toward the sun.
    pub sun_dir: V3,
    pub sun_rgb: [f32; 3],
    pub amb_rgb: [f32; 3],
    /// Ambient left in the deepest interior (fraction).
    pub ao_floor: f32,
    /// Interior darkening length scale, metres.
    pub falloff: f32,
}

/// Orthographic depth map from the sun.
pub struct ShadowMap {
    lu: V3,
    lv: V3,
    l: V3,
    u0: f32,
    v0: f32,
    texel: f32,
    nu: usize,
    nv: usize,
    depth: Vec<f32>,
}

impl ShadowMap {
    /// Builds the map over the box `lo..hi` from the quads lying inside it.
    pub fn build(scene: &Scene, light: &Light, lo: V3, hi: V3, res: usize) -> ShadowMap {
        let l = light.sun_dir.norm();
        let helper = if l.y.abs() > 0.95 {
            v3(1.0, 0.0, 0.0)
        } else {
            v3(0.0, 1.0, 0.0)
        };
        let lu = l.cross(helper).norm();
        let lv = l.cross(lu).norm();
        let (mut u0, mut u1, mut v0, mut v1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for i in 0..8 {
            let p = v3(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let (u, v) = (p.dot(lu), p.dot(lv));
            u0 = u0.min(u);
            u1 = u1.max(u);
            v0 = v0.min(v);
            v1 = v1.max(v);
        }
        let texel = ((u1 - u0).max(v1 - v0) / res as f32).max(1e-3);
        let nu = ((u1 - u0) / texel).ceil() as usize + 1;
        let nv = ((v1 - v0) / texel).ceil() as usize + 1;
        let mut sm = ShadowMap {
            lu,
            lv,
            l,
            u0,
            v0,
            texel,
            nu,
            nv,
            depth: vec![f32::NEG_INFINITY; nu * nv],
        };
        let inside = |p: &V3| {
            p.x >= lo.x - 0.01
                && p.x <= hi.x + 0.01
                && p.y >= lo.y - 0.01
                && p.y <= hi.y + 0.01
                && p.z >= lo.z - 0.01
                && p.z <= hi.z + 0.01
        };
        for q in &scene.quads {
            let m = &scene.materials[q.mat as usize];
            if matches!(m.tex, Tex::Foliage | Tex::Mesh) || !q.pts.iter().all(inside) {
                continue;
            }
            sm.fill(q);
        }
        sm
    }

    fn fill(&mut self, q: &Quad) {
        let mut us = [0.0f32; 4];
        let mut vs = [0.0f32; 4];
        let mut ds = [0.0f32; 4];
        for i in 0..4 {
            let p = q.pts[i];
            us[i] = (p.dot(self.lu) - self.u0) / self.texel;
            vs[i] = (p.dot(self.lv) - self.v0) / self.texel;
            ds[i] = p.dot(self.l);
        }
        // Plane d = a u + b v + c through corners 0, 1, 3.
        let (du1, dv1, dd1) = (us[1] - us[0], vs[1] - vs[0], ds[1] - ds[0]);
        let (du2, dv2, dd2) = (us[3] - us[0], vs[3] - vs[0], ds[3] - ds[0]);
        let det = du1 * dv2 - du2 * dv1;
        if det.abs() < 1e-6 {
            return; // edge-on to the sun
        }
        let a = (dd1 * dv2 - dd2 * dv1) / det;
        let b = (du1 * dd2 - du2 * dd1) / det;
        let c = ds[0] - a * us[0] - b * vs[0];
        let vmin = vs.iter().cloned().fold(f32::MAX, f32::min).max(0.0);
        let vmax = vs
            .iter()
            .cloned()
            .fold(f32::MIN, f32::max)
            .min(self.nv as f32 - 1.0);
        let mut row = vmin.floor() as i64;
        while (row as f32) <= vmax {
            let yy = row as f32 + 0.5;
            let (mut xa, mut xb) = (f32::INFINITY, f32::NEG_INFINITY);
            for i in 0..4 {
                let j = (i + 1) % 4;
                let (ya, yb) = (vs[i], vs[j]);
                if (ya <= yy && yy < yb) || (yb <= yy && yy < ya) {
                    let t = (yy - ya) / (yb - ya);
                    let x = us[i] + (us[j] - us[i]) * t;
                    xa = xa.min(x);
                    xb = xb.max(x);
                }
            }
            // Conservative by half a texel so thin posts and rails still cast.
            if xa <= xb && row >= 0 {
                let c0 = ((xa - 0.5).floor().max(0.0)) as usize;
                let c1 = ((xb + 0.5).ceil() as usize).min(self.nu - 1);
                let r = row as usize;
                for col in c0..=c1 {
                    let d = a * (col as f32 + 0.5) + b * yy + c;
                    let cell = &mut self.depth[r * self.nu + col];
                    if d > *cell {
                        *cell = d;
                    }
                }
            }
            row += 1;
        }
    }

    /// Fraction of sunlight reaching `p` (0 shadowed .. 1 lit), 2x2 filtered.
    pub fn light_at(&self, p: V3, bias: f32) -> f32 {
        let u = (p.dot(self.lu) - self.u0) / self.texel - 0.5;
        let v = (p.dot(self.lv) - self.v0) / self.texel - 0.5;
        let d = p.dot(self.l) + bias + 1.5 * self.texel;
        let (iu, iv) = (u.floor(), v.floor());
        let (fu, fv) = (u - iu, v - iv);
        let mut lit = 0.0;
        for (du, dv, w) in [
            (0, 0, (1.0 - fu) * (1.0 - fv)),
            (1, 0, fu * (1.0 - fv)),
            (0, 1, (1.0 - fu) * fv),
            (1, 1, fu * fv),
        ] {
            let cu = iu as i64 + du;
            let cv = iv as i64 + dv;
            let l = if cu < 0 || cv < 0 || cu >= self.nu as i64 || cv >= self.nv as i64 {
                1.0
            } else if self.depth[cv as usize * self.nu + cu as usize] > d {
                0.0
            } else {
                1.0
            };
            lit += w * l;
        }
        lit
    }
}

/// Everything the shader needs besides the fragment.
pub struct ShadeCtx<'a> {
    pub light: Light,
    pub shadow: Option<&'a ShadowMap>,
    pub footprint: Footprint,
    pub eye: V3,
    /// Multiplier on the pixel footprint given to textures (above 1: less detail, faster).
    pub px_scale: f32,
}

/// How deep inside the building (metres from the nearest open side) `p` is; 0 outside.
fn interior_depth(f: &Footprint, p: V3) -> f32 {
    if p.y > f.top || p.x < f.x0 || p.x > f.x1 || p.z < f.z0 || p.z > f.z1 - 0.02 {
        return 0.0;
    }
    let mut d = f32::MAX;
    if f.open_front {
        d = d.min(f.z1 - p.z);
    }
    if f.open_right {
        d = d.min(f.x1 - p.x);
    }
    if f.open_left {
        d = d.min(p.x - f.x0);
    }
    if d == f32::MAX {
        0.0
    } else {
        d
    }
}

/// The lit colour of one fragment of quad `q`, or `None` where it is transparent.
pub fn shade(frag: &Fragment, q: &Quad, m: &Material, ctx: &ShadeCtx) -> Option<[f32; 3]> {
    let rel = frag.p - q.pts[0];
    let u = rel.dot(q.ua);
    let v = rel.dot(q.va);
    let alb = albedo(m, u, v, q.ul, q.vl, frag.px * ctx.px_scale)?;
    let view = (ctx.eye - frag.p).norm();
    let mut n = q.n;
    if n.dot(view) < 0.0 {
        n = -n;
    }
    let l = &ctx.light;
    let din = interior_depth(&ctx.footprint, frag.p);
    let ao = if din > 0.0 {
        l.ao_floor + (1.0 - l.ao_floor) * (-din / l.falloff).exp()
    } else {
        1.0
    };
    let sky_vis = if n.y < -0.5 { 0.35 } else { 0.75 + 0.25 * n.y };
    let lam = n.dot(l.sun_dir).max(0.0);
    let lit = if lam > 0.0 {
        ctx.shadow
            .map_or(1.0, |s| s.light_at(frag.p, 0.03 + 0.5 * frag.px))
    } else {
        0.0
    };
    let mut out = [0.0f32; 3];
    if m.tex == Tex::Glass {
        let fres = 0.35 + 0.65 * (1.0 - n.dot(view).abs()).powi(3);
        for c in 0..3 {
            out[c] = alb[c]
                * (0.5 * l.amb_rgb[c] + 0.5 * l.sun_rgb[c] * 0.3)
                * (0.6 + 0.8 * fres)
                * ao.max(0.5);
        }
    } else {
        for c in 0..3 {
            out[c] = alb[c] * (l.amb_rgb[c] * ao * sky_vis + l.sun_rgb[c] * lam * lit);
        }
    }
    if m.spec > 0.0 && lit > 0.0 {
        let h = (l.sun_dir + view).norm();
        let s = m.spec * n.dot(h).max(0.0).powi(30) * lit;
        for c in 0..3 {
            out[c] += s * l.sun_rgb[c];
        }
    }
    Some(out)
}
