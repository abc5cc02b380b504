//! Procedural surface textures: value noise, concrete grain and stains,
//! formwork panels, timber grain, glass reflections, walls with windows,
//! ground, foliage.
//!
//! Textures are evaluated in world metres on each surface's own `(u, v)`
//! coordinates; `px` is the size of one pixel on the surface (metres), used to
//! fade out detail finer than a pixel so hard-edged patterns do not alias.
//! Lighting is not done here (see `shading`).

/// Integer-lattice hash to `[0, 1)`.
#[inline]
pub fn hash2(ix: i32, iy: i32, seed: u32) -> f32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Floor without a libm call (the baseline x86-64 target has no SSE4.1 round).
#[inline]
pub fn ffloor(x: f32) -> i32 {
    let i = x as i32;
    if x < i as f32 {
        i - 1
    } else {
        i
    }
}

/// Smooth value noise in `[0, 1)`.
#[inline]
pub fn vnoise(x: f32, y: f32, seed: u32) -> f32 {
    let (ix, iy) = (ffloor(x), ffloor(y));
    let (xf, yf) = (ix as f32, iy as f32);
    let (fx, fy) = (x - xf, y - yf);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = hash2(ix, iy, seed);
    let b = hash2(ix + 1, iy, seed);
    let c = hash2(ix, iy + 1, seed);
    let d = hash2(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Fractal noise: `octaves` of value noise, each twice the frequency and half the
/// weight; octaves finer than `px` (cells per metre > 1/px) are dropped. Mean ~0.5.
#[inline]
pub fn fbm(x: f32, y: f32, seed: u32, octaves: u32, px: f32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let (mut fx, mut fy) = (x, y);
    let mut freq = 1.0;
    for o in 0..octaves {
        // `freq` is relative: caller scaled x, y already; px in the same units.
        if o > 0 && freq * px > 0.7 {
            break;
        }
        sum += amp * vnoise(fx, fy, seed.wrapping_add(o * 101));
        norm += amp;
        amp *= 0.5;
        fx *= 2.03;
        fy *= 2.03;
        freq *= 2.03;
    }
    if norm > 0.0 {
        sum / norm
    } else {
        0.5
    }
}

/// Anti-aliased step: 0 well below `edge`, 1 well above, over a pixel-wide ramp.
#[inline]
pub fn aastep(edge: f32, x: f32, px: f32) -> f32 {
    let w = px.max(1e-4);
    ((x - edge) / w + 0.5).clamp(0.0, 1.0)
}

/// Anti-aliased periodic line mask: 1 on lines of width `lw` every `period`.
#[inline]
pub fn grid_line(x: f32, period: f32, lw: f32, px: f32) -> f32 {
    if px > period * 0.5 {
        return lw / period; // average
    }
    let f = x.rem_euclid(period);
    let d = f.min(period - f);
    1.0 - aastep(lw * 0.5, d, px)
}

/// Which procedural pattern a surface uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tex {
    /// Cast concrete: grain, blotches, vertical rain streaks, darker edges.
    Concrete,
    /// Film-faced plywood formwork in panels.
    Plywood,
    /// Painted or galvanised metal: little variation, some specular.
    Metal,
    /// Sawn timber: grain along `u`.
    Timber,
    /// Glazing: reflections of a hazy sky over a dark interior.
    Glass,
    /// Rendered or masonry wall with a grid of windows: `p = [pitch_u, pitch_v, win_w, win_h]`.
    Windows,
    /// Site ground: dirt, gravel, puddles.
    Ground,
    /// A tree crown billboard: alpha-tested blob. `p[0], p[1]` = half sizes.
    Foliage,
    /// Uniform colour with faint noise (clothes, plastic, sheeting).
    Plain,
    /// Alpha-tested wire mesh: `p[0]` mesh pitch, `p[1]` wire width (metres).
    Mesh,
}

/// A surface material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub tex: Tex,
    /// Base colour, linear RGB.
    pub albedo: [f32; 3],
    /// Relative noise amplitude.
    pub var: f32,
    /// Noise cells per metre.
    pub scale: f32,
    /// Specular strength.
    pub spec: f32,
    pub seed: u32,
    /// Pattern parameters (meaning depends on `tex`).
    pub p: [f32; 4],
    /// Second colour (window glass, stains, foliage shadow).
    pub alt: [f32; 3],
}

impl Material {
    /// A material with neutral defaults.
    pub fn new(tex: Tex, albedo: [f32; 3], seed: u32) -> Self {
        Material {
            tex,
            albedo,
            var: 0.15,
            scale: 2.0,
            spec: 0.0,
            seed,
            p: [0.0; 4],
            alt: [0.05, 0.06, 0.07],
        }
    }
    pub fn var(mut self, v: f32) -> Self {
        self.var = v;
        self
    }
    pub fn scale(mut self, s: f32) -> Self {
        self.scale = s;
        self
    }
    pub fn spec(mut self, s: f32) -> Self {
        self.spec = s;
        self
    }
    pub fn params(mut self, p: [f32; 4]) -> Self {
        self.p = p;
        self
    }
    pub fn alt(mut self, a: [f32; 3]) -> Self {
        self.alt = a;
        self
    }
}

fn mul(c: [f32; 3], s: f32) -> [f32; 3] {
    [c[0] * s, c[1] * s, c[2] * s]
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Surface colour at `(u, v)` (metres) of a face of size `(ul, vl)`;
/// `None` where an alpha-tested surface is transparent.
pub fn albedo(m: &Material, u: f32, v: f32, ul: f32, vl: f32, px: f32) -> Option<[f32; 3]> {
    let s = m.scale;
    let sd = m.seed;
    let spx = px * s;
    // Darkening within a few cm of a face's border (chipped, dirty arrises).
    let edge = {
        let d = u.min(ul - u).min(v).min(vl - v).max(0.0);
        let w = 0.04f32.max(px);
        1.0 - 0.18 * (1.0 - (d / w).min(1.0))
    };
    let c = match m.tex {
        Tex::Concrete => {
            let g = fbm(u * s, v * s, sd, 3, spx);
            let blot = vnoise(u * 0.35, v * 0.35, sd ^ 7);
            let streak = vnoise(u * 2.5, v * 0.12, sd ^ 13);
            let k = 1.0 + m.var * (2.0 * g - 1.0) + 0.25 * m.var * (2.0 * blot - 1.0)
                - 0.35 * m.var * (streak - 0.35).max(0.0);
            mul(m.albedo, k * edge)
        }
        Tex::Plywood => {
            let (pu, pv) = (1.22, 2.44);
            let seam = grid_line(u, pu, 0.012, px).max(grid_line(v, pv, 0.012, px));
            let panel = hash2(ffloor(u / pu), ffloor(v / pv), sd);
            let g = fbm(u * s, v * s, sd, 3, spx);
            let k = (1.0 + m.var * (2.0 * g - 1.0) + 0.2 * (panel - 0.5)) * (1.0 - 0.5 * seam);
            mul(m.albedo, k * edge)
        }
        Tex::Metal => {
            let g = fbm(u * s, v * s, sd, 2, spx);
            mul(m.albedo, (1.0 + m.var * (2.0 * g - 1.0)) * edge)
        }
        Tex::Timber => {
            let g = fbm(u * 0.8, v * 25.0, sd, 3, px * 25.0);
            let k = 1.0 + m.var * (2.0 * g - 1.0);
            mul(m.albedo, k * edge)
        }
        Tex::Glass => {
            // Reflection varies slowly across the pane; panes differ slightly.
            let r = fbm(u * 0.15, v * 0.3, sd, 2, px * 0.3);
            lerp3(m.alt, m.albedo, (0.25 + 0.9 * r).min(1.0))
        }
        Tex::Windows => {
            let [pu, pv, ww, wh] = m.p;
            let fu = u.rem_euclid(pu) - 0.5 * (pu - ww);
            let fv = v.rem_euclid(pv) - 0.5 * (pv - wh) + 0.15 * pv;
            let inside = aastep(0.0, fu, px)
                * (1.0 - aastep(ww, fu, px))
                * aastep(0.0, fv, px)
                * (1.0 - aastep(wh, fv, px));
            let g = fbm(u * s, v * s, sd, 3, spx);
            let wall = mul(m.albedo, 1.0 + m.var * (2.0 * g - 1.0));
            let cell = hash2(ffloor(u / pu), ffloor(v / pv), sd ^ 3);
            let frame = grid_line(fu - 0.5 * ww, ww, 0.05, px).max(grid_line(fv, wh, 0.06, px));
            let glass = mul(m.alt, 0.6 + 0.9 * cell);
            let win = lerp3(glass, mul(m.albedo, 0.8), frame * 0.8);
            lerp3(wall, win, inside)
        }
        Tex::Ground => {
            let g = fbm(u * s, v * s, sd, 3, spx);
            let big = vnoise(u * 0.08, v * 0.08, sd ^ 5);
            let wet = aastep(0.72, vnoise(u * 0.2, v * 0.2, sd ^ 9), 0.05);
            let k = (1.0 + m.var * (2.0 * g - 1.0)) * (0.8 + 0.4 * big) * (1.0 - 0.45 * wet);
            lerp3(mul(m.albedo, k), mul(m.alt, k), big * 0.6)
        }
        Tex::Foliage => {
            let (hu, hv) = (m.p[0].max(0.1), m.p[1].max(0.1));
            let x = (u - hu) / hu;
            let y = (v - hv) / hv;
            let rr = (x * x + y * y).sqrt();
            let edge_n = fbm(u * 1.5, v * 1.5, sd, 3, px * 1.5);
            let holes = fbm(u * 4.0, v * 4.0, sd ^ 17, 3, px * 4.0);
            if rr > 0.75 + 0.45 * edge_n || holes < 0.26 {
                return None;
            }
            let shade =
                0.55 + 0.6 * fbm(u * 3.0, v * 3.0, sd ^ 23, 3, px * 3.0) + 0.25 * y.min(0.0);
            lerp3(
                mul(m.alt, shade),
                mul(m.albedo, shade),
                (-y * 0.5 + 0.5).clamp(0.0, 1.0),
            )
        }
        Tex::Mesh => {
            let (pitch, wire) = (m.p[0].max(0.01), m.p[1].max(0.001));
            if px * 1.5 < pitch {
                let on = grid_line(u, pitch, wire, px).max(grid_line(v, pitch, wire, px));
                if on < 0.5 {
                    return None;
                }
            } else {
                // Wires finer than a pixel: keep the covered fraction, dithered.
                let open = 1.0 - wire / pitch;
                let cover = 1.0 - open * open;
                if hash2(ffloor(u / px), ffloor(v / px), sd) >= cover.min(1.0) {
                    return None;
                }
            }
            m.albedo
        }
        Tex::Plain => {
            let g = fbm(u * s, v * s, sd, 2, spx);
            mul(m.albedo, (1.0 + m.var * (2.0 * g - 1.0)) * edge)
        }
    };
    Some(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_deterministic() {
        for i in 0..500 {
            let x = i as f32 * 0.37 - 50.0;
            let y = i as f32 * 0.11 + 3.0;
            let a = vnoise(x, y, 9);
            assert!((0.0..1.0).contains(&a));
            assert_eq!(a, vnoise(x, y, 9));
            let f = fbm(x, y, 3, 4, 0.01);
            assert!((0.0..=1.0).contains(&f));
        }
    }

    #[test]
    fn foliage_has_holes_and_solid_parts() {
        let m = Material::new(Tex::Foliage, [0.1, 0.3, 0.1], 5).params([2.0, 2.0, 0.0, 0.0]);
        let mut solid = 0;
        let mut empty = 0;
        for i in 0..40 {
            for j in 0..40 {
                match albedo(&m, i as f32 * 0.1, j as f32 * 0.1, 4.0, 4.0, 0.01) {
                    Some(_) => solid += 1,
                    None => empty += 1,
                }
            }
        }
        assert!(solid > 200 && empty > 200, "solid {solid} empty {empty}");
    }
}
