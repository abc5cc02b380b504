//! The 3-D scene as flat lists: planar convex quads with materials, plus the
//! ground-truth objects (posts, slab edges, missing posts) the labels come from.
//!
//! Boxes, beams and billboards are all turned into quads here. The scene knows
//! nothing about cameras or pixels.

use crate::math::{v3, V3};
use crate::texture::Material;

/// Index into [`Scene::materials`].
pub type MatId = u16;

/// A planar convex quad `pts[0..4]` with a texture frame.
#[derive(Debug, Clone, Copy)]
pub struct Quad {
    pub pts: [V3; 4],
    /// Outward unit normal.
    pub n: V3,
    /// Texture origin and unit axes; `ul`, `vl` the side lengths.
    pub ua: V3,
    pub va: V3,
    pub ul: f32,
    pub vl: f32,
    pub mat: MatId,
    /// Object id written to the id buffer (post index + 1, 0 for everything else).
    pub id: u32,
    /// Drawn from both sides (billboards, sheets); box faces are culled from behind.
    pub two_sided: bool,
}

/// A guardrail post in the scene.
#[derive(Debug, Clone)]
pub struct Post {
    /// The 8 corners of its box.
    pub corners: [V3; 8],
    /// Centre of the post's base on the slab.
    pub foot: V3,
    /// Which slab edge it stands on.
    pub edge: usize,
}

/// A slab edge: the line at the front top of a slab.
#[derive(Debug, Clone)]
pub struct Edge {
    pub start: V3,
    /// Unit direction along the edge.
    pub dir: V3,
    /// Outward unit normal (horizontal).
    pub out: V3,
    pub len: f32,
    pub state: railwatch_core::dataset::EdgeState,
    /// Guarded intervals along the edge, metres from `start`.
    pub guarded: Vec<(f32, f32)>,
    /// 0 for the main facade, 1 for the side facade of a corner.
    pub facade: u8,
    pub floor: u32,
}

/// Where a post of the regular sequence is absent.
#[derive(Debug, Clone)]
pub struct Missing {
    pub corners: [V3; 8],
}

/// The world footprint of the building (for the darkening of deep interiors).
#[derive(Debug, Clone, Copy, Default)]
pub struct Footprint {
    pub x0: f32,
    pub x1: f32,
    pub z0: f32,
    pub z1: f32,
    pub top: f32,
    /// Which sides are open to light: front (z1), right (x1), left (x0).
    pub open_front: bool,
    pub open_right: bool,
    pub open_left: bool,
}

/// Everything drawn plus the labels' ground truth.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    pub quads: Vec<Quad>,
    pub materials: Vec<Material>,
    pub posts: Vec<Post>,
    pub edges: Vec<Edge>,
    pub missing: Vec<Missing>,
    pub footprint: Footprint,
}

impl Scene {
    /// Registers a material.
    pub fn mat(&mut self, m: Material) -> MatId {
        self.materials.push(m);
        (self.materials.len() - 1) as MatId
    }

    /// A single face `o, o+a, o+a+b, o+b`; normal `a x b` (flipped toward `toward` if given).
    pub fn face(&mut self, o: V3, a: V3, b: V3, mat: MatId, id: u32, two_sided: bool) {
        let n = a.cross(b).norm();
        self.quads.push(Quad {
            pts: [o, o + a, o + a + b, o + b],
            n,
            ua: a.norm(),
            va: b.norm(),
            ul: a.len(),
            vl: b.len(),
            mat,
            id,
            two_sided,
        });
    }

    /// A box with corner `o` and orthogonal edge vectors `ea, eb, ec`; returns its 8 corners.
    pub fn obox(&mut self, o: V3, ea: V3, eb: V3, ec: V3, mat: MatId, id: u32) -> [V3; 8] {
        let centre = o + (ea + eb + ec) * 0.5;
        let faces = [
            (o, ea, eb),
            (o + ec, ea, eb),
            (o, ea, ec),
            (o + eb, ea, ec),
            (o, eb, ec),
            (o + ea, eb, ec),
        ];
        for (fo, a, b) in faces {
            // Keep `b` the more vertical edge so streaks and grain run sensibly.
            let (a, b) = if a.y.abs() > b.y.abs() {
                (b, a)
            } else {
                (a, b)
            };
            let (fo, a, b) = if b.y < 0.0 {
                (fo + b, a, -b)
            } else {
                (fo, a, b)
            };
            let mut n = a.cross(b).norm();
            let fc = fo + (a + b) * 0.5;
            let (fo, a) = if n.dot(fc - centre) < 0.0 {
                n = -n;
                (fo + a, -a)
            } else {
                (fo, a)
            };
            self.quads.push(Quad {
                pts: [fo, fo + a, fo + a + b, fo + b],
                n,
                ua: a.norm(),
                va: b.norm(),
                ul: a.len(),
                vl: b.len(),
                mat,
                id,
                two_sided: false,
            });
        }
        [
            o,
            o + ea,
            o + eb,
            o + ec,
            o + ea + eb,
            o + ea + ec,
            o + eb + ec,
            o + ea + eb + ec,
        ]
    }

    /// An axis-aligned box from its min and max corners.
    pub fn abox(&mut self, lo: V3, hi: V3, mat: MatId, id: u32) -> [V3; 8] {
        self.obox(
            lo,
            v3(hi.x - lo.x, 0.0, 0.0),
            v3(0.0, hi.y - lo.y, 0.0),
            v3(0.0, 0.0, hi.z - lo.z),
            mat,
            id,
        )
    }

    /// A square-section beam of width `w` from `p0` to `p1` (tubes, braces, rebar, cables).
    pub fn beam(&mut self, p0: V3, p1: V3, w: f32, mat: MatId) {
        let axis = p1 - p0;
        let len = axis.len();
        if len < 1e-4 {
            return;
        }
        let e = axis * (1.0 / len);
        let helper = if e.y.abs() > 0.9 {
            v3(1.0, 0.0, 0.0)
        } else {
            v3(0.0, 1.0, 0.0)
        };
        let s1 = e.cross(helper).norm() * w;
        let s2 = e.cross(s1).norm() * w;
        let o = p0 - (s1 + s2) * 0.5;
        self.obox(o, axis, s1, s2, mat, 0);
    }

    /// A vertical billboard of size `w x h` with bottom centre `base`, facing `toward` (horizontal).
    pub fn billboard(&mut self, base: V3, w: f32, h: f32, toward: V3, mat: MatId) {
        let t = v3(toward.x, 0.0, toward.z).norm();
        let side = v3(-t.z, 0.0, t.x) * w;
        let o = base - side * 0.5;
        self.face(o, side, v3(0.0, h, 0.0), mat, 0, true);
    }
}
