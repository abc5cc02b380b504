//! The building under construction: slabs with edge bands, columns and core,
//! enclosed lower storeys (curtain wall or masonry with windows), open storeys
//! with dark cluttered interiors, a top deck with rebar and column forms, and
//! the guardrails on the slab edges with their ground truth.
//!
//! Exterior distractors (scaffold, cranes, neighbours, trees) are in
//! `distractors`; camera and light are chosen in `world`.

use railwatch_core::dataset::EdgeState;

use crate::math::{v3, V3};
use crate::palette;
use crate::rng::Rng;
use crate::scene::{Edge, Footprint, MatId, Missing, Post, Scene};
use crate::style::Knobs;
use crate::texture::{Material, Tex};

/// Standard guardrail post height, metres.
pub const POST_HEIGHT: f32 = 1.07;

/// How enclosed storeys are closed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Enclosure {
    CurtainWall,
    Masonry,
}

/// The sampled shape of the building.
#[derive(Debug, Clone)]
pub struct BuildingSpec {
    /// Front facade width (x), depth (z), floor-to-floor height.
    pub w: f32,
    pub d: f32,
    pub fh: f32,
    /// Number of storeys (slabs 1..=nf; slab nf is the top deck).
    pub nf: u32,
    pub slab_t: f32,
    /// Downstand edge band depth below the slab, if any.
    pub band: Option<f32>,
    /// Storeys 0..n_enclosed are closed by the enclosure.
    pub n_enclosed: u32,
    pub enclosure: Enclosure,
    /// Column spacing.
    pub col_sp: f32,
}

impl BuildingSpec {
    /// Samples a building.
    pub fn sample(rng: &mut Rng) -> Self {
        let nf = rng.int(5, 16) as u32;
        let n_enclosed = if rng.chance(0.25) {
            0
        } else {
            rng.int(1, (nf as i64 * 45 / 100).max(1)) as u32
        };
        BuildingSpec {
            w: rng.range(18.0, 60.0),
            d: rng.range(12.0, 30.0),
            fh: rng.range(3.6, 4.3),
            nf,
            slab_t: rng.range(0.2, 0.35),
            band: rng.chance(0.45).then(|| rng.range(0.25, 0.6)),
            n_enclosed,
            enclosure: if rng.chance(0.5) {
                Enclosure::CurtainWall
            } else {
                Enclosure::Masonry
            },
            col_sp: rng.range(5.0, 8.5),
        }
    }

    /// Height of slab `k`'s top.
    pub fn slab_y(&self, k: u32) -> f32 {
        k as f32 * self.fh
    }

    /// Height of the top deck.
    pub fn top(&self) -> f32 {
        self.slab_y(self.nf)
    }
}

/// One facade side: where its slab edges run.
#[derive(Debug, Clone, Copy)]
struct Side {
    start: V3,
    dir: V3,
    out: V3,
    len: f32,
    facade: u8,
}

fn sides(b: &BuildingSpec) -> [Side; 3] {
    [
        Side {
            start: v3(0.0, 0.0, 0.0),
            dir: v3(1.0, 0.0, 0.0),
            out: v3(0.0, 0.0, 1.0),
            len: b.w,
            facade: 0,
        },
        Side {
            start: v3(b.w, 0.0, 0.0),
            dir: v3(0.0, 0.0, -1.0),
            out: v3(1.0, 0.0, 0.0),
            len: b.d,
            facade: 1,
        },
        Side {
            start: v3(0.0, 0.0, -b.d),
            dir: v3(0.0, 0.0, 1.0),
            out: v3(-1.0, 0.0, 0.0),
            len: b.d,
            facade: 2,
        },
    ]
}

/// True when the eye sees the outside of this side.
fn side_visible(s: &Side, eye: V3) -> bool {
    (eye - s.start).dot(s.out) > 0.5
}

/// Adds the whole building to `scene`, seen from around `eye` (every side
/// except the back when `eye` is `None`, as for a flight around it).
pub fn build(scene: &mut Scene, rng: &mut Rng, k: &Knobs, b: &BuildingSpec, eye: Option<V3>) {
    let sds = sides(b);
    let vis: Vec<bool> = sds
        .iter()
        .map(|s| eye.is_none_or(|e| side_visible(s, e)))
        .collect();
    scene.footprint = Footprint {
        x0: 0.0,
        x1: b.w,
        z0: -b.d,
        z1: 0.0,
        top: b.top(),
        open_front: true,
        open_right: vis[1],
        open_left: vis[2],
    };
    let conc_col = palette::concrete(rng);
    let slab_mat = scene.mat(
        Material::new(Tex::Concrete, conc_col, rng.next_u64() as u32)
            .var(0.32)
            .scale(1.5),
    );
    // Far walls of open storeys: blockwork, shade cloth or nothing (see-through).
    let back_mat = match rng.weighted(&[0.45, 0.25, 0.3]) {
        0 => Some(
            scene.mat(
                Material::new(
                    Tex::Concrete,
                    rng.jitter_rgb([0.3, 0.28, 0.26], 0.2),
                    rng.next_u64() as u32,
                )
                .var(0.3),
            ),
        ),
        1 => Some(
            scene.mat(
                Material::new(Tex::Plain, rng.jitter_rgb([0.06, 0.12, 0.08], 0.4), 5)
                    .var(0.2)
                    .scale(0.5),
            ),
        ),
        _ => None,
    };
    let col_mat = scene.mat(
        Material::new(
            Tex::Concrete,
            rng.jitter_rgb(conc_col, 0.1),
            rng.next_u64() as u32,
        )
        .var(0.2)
        .scale(2.0),
    );
    let core_mat =
        scene.mat(Material::new(Tex::Concrete, [0.2, 0.2, 0.2], rng.next_u64() as u32).var(0.3));

    // Ground-floor slab and every suspended slab with its edge band.
    scene.abox(
        v3(-0.3, 0.0, -b.d - 0.3),
        v3(b.w + 0.3, 0.12, 0.3),
        slab_mat,
        0,
    );
    for s in 1..=b.nf {
        let y = b.slab_y(s);
        scene.abox(v3(0.0, y - b.slab_t, -b.d), v3(b.w, y, 0.0), slab_mat, 0);
        if let Some(band) = b.band {
            let yb = y - b.slab_t;
            scene.abox(v3(0.0, yb - band, -0.3), v3(b.w, yb, 0.0), slab_mat, 0);
            if vis[1] {
                scene.abox(
                    v3(b.w - 0.3, yb - band, -b.d),
                    v3(b.w, yb, -0.3),
                    slab_mat,
                    0,
                );
            }
            if vis[2] {
                scene.abox(v3(0.0, yb - band, -b.d), v3(0.3, yb, -0.3), slab_mat, 0);
            }
        }
    }
    // A dark lift/stair core through all storeys.
    let cw = rng.range(4.0, 8.0).min(b.w * 0.4);
    let cd = rng.range(4.0, 8.0).min(b.d * 0.5);
    let cx = rng.range(b.w * 0.2, b.w * 0.8 - cw);
    let cz = -b.d * rng.range(0.45, 0.75);
    scene.abox(
        v3(cx, 0.0, cz - cd),
        v3(cx + cw, b.top() - b.slab_t, cz),
        core_mat,
        0,
    );

    let enc_wall = Material::new(
        Tex::Windows,
        palette::pick(rng, &palette::WALL, 0.1),
        rng.next_u64() as u32,
    )
    .params([
        rng.range(2.4, 4.5),
        b.fh,
        rng.range(1.0, 2.0),
        rng.range(1.2, 1.9),
    ])
    .alt(rng.jitter_rgb([0.05, 0.06, 0.07], 0.5))
    .var(0.1)
    .scale(3.0);
    let enc_wall = scene.mat(enc_wall);
    let glass = scene.mat(
        Material::new(
            Tex::Glass,
            rng.jitter_rgb([0.45, 0.55, 0.62], 0.25),
            rng.next_u64() as u32,
        )
        .alt(rng.jitter_rgb([0.05, 0.07, 0.08], 0.4))
        .spec(1.5),
    );
    let mullion = scene.mat(
        Material::new(
            Tex::Metal,
            palette::pick(
                rng,
                &[[0.5, 0.5, 0.5], [0.1, 0.1, 0.1], [0.35, 0.36, 0.38]],
                0.1,
            ),
            7,
        )
        .var(0.05)
        .spec(0.4),
    );
    let mull_sp = rng.range(1.2, 1.8);
    let mull_w = rng.range(0.05, 0.09);

    for st in 0..b.nf {
        let y0 = b.slab_y(st) + if st == 0 { 0.12 } else { 0.0 };
        let y1 = b.slab_y(st + 1) - b.slab_t - b.band.unwrap_or(0.0);
        if st < b.n_enclosed {
            for (si, s) in sds.iter().enumerate() {
                if !vis[si] {
                    continue;
                }
                enclose(
                    scene, rng, b, s, y0, y1, enc_wall, glass, mullion, mull_sp, mull_w,
                );
            }
        } else {
            interior(scene, rng, k, b, &vis, st, col_mat);
            if let Some(m) = back_mat {
                let (ya, yb) = (y0, b.slab_y(st + 1) - b.slab_t);
                scene.face(
                    v3(0.0, ya, -b.d + 0.05),
                    v3(b.w, 0.0, 0.0),
                    v3(0.0, yb - ya, 0.0),
                    m,
                    0,
                    true,
                );
                if !vis[1] {
                    scene.face(
                        v3(b.w - 0.05, ya, 0.0),
                        v3(0.0, 0.0, -b.d),
                        v3(0.0, yb - ya, 0.0),
                        m,
                        0,
                        true,
                    );
                }
                if !vis[2] {
                    scene.face(
                        v3(0.05, ya, 0.0),
                        v3(0.0, 0.0, -b.d),
                        v3(0.0, yb - ya, 0.0),
                        m,
                        0,
                        true,
                    );
                }
            }
        }
    }
    top_deck(scene, rng, k, b, col_mat);

    // Guardrails on every visible slab edge.
    for s in 1..=b.nf {
        let open_storey = s >= b.n_enclosed;
        for (si, side) in sds.iter().enumerate() {
            if !vis[si] {
                continue;
            }
            let y = b.slab_y(s);
            let start = side.start + v3(0.0, y, 0.0);
            let state = if !open_storey {
                EdgeState::Enclosed
            } else {
                match rng.weighted(&[0.55, 0.3, 0.15]) {
                    0 => EdgeState::Guarded,
                    1 => EdgeState::Partial,
                    _ => EdgeState::Unprotected,
                }
            };
            let guarded = match state {
                EdgeState::Guarded => vec![(0.0, side.len)],
                EdgeState::Partial => partial_intervals(rng, side.len),
                _ => Vec::new(),
            };
            let edge = scene.edges.len();
            scene.edges.push(Edge {
                start,
                dir: side.dir,
                out: side.out,
                len: side.len,
                state,
                guarded: guarded.clone(),
                facade: side.facade,
                floor: s,
            });
            for &(a, bb) in &guarded {
                guardrail(scene, rng, k, edge, a, bb);
            }
        }
    }
}

/// One or two guarded intervals covering part of an edge.
fn partial_intervals(rng: &mut Rng, len: f32) -> Vec<(f32, f32)> {
    if rng.chance(0.5) || len < 12.0 {
        let frac = rng.range(0.3, 0.75);
        let l = len * frac;
        if rng.chance(0.5) {
            vec![(0.0, l)]
        } else {
            vec![(len - l, len)]
        }
    } else {
        let a = rng.range(0.2, 0.4) * len;
        let b = rng.range(0.55, 0.8) * len;
        vec![(0.0, a), (b, len)]
    }
}

/// Curtain wall or masonry closing storey `y0..y1` on one side.
#[allow(clippy::too_many_arguments)]
fn enclose(
    scene: &mut Scene,
    rng: &mut Rng,
    b: &BuildingSpec,
    s: &Side,
    y0: f32,
    y1: f32,
    wall: MatId,
    glass: MatId,
    mullion: MatId,
    mull_sp: f32,
    mull_w: f32,
) {
    let inset = 0.05;
    let o = s.start + v3(0.0, y0, 0.0) - s.out * inset;
    let along = s.dir * s.len;
    let up = v3(0.0, y1 - y0, 0.0);
    match b.enclosure {
        Enclosure::Masonry => scene.face(o, along, up, wall, 0, false),
        Enclosure::CurtainWall => {
            scene.face(o, along, up, glass, 0, false);
            let n = (s.len / mull_sp) as i32;
            let depth = 0.12;
            for i in 0..=n {
                let p = o + s.dir * (i as f32 * mull_sp - mull_w * 0.5);
                scene.obox(p, s.dir * mull_w, up, s.out * depth, mullion, 0);
            }
            for &hy in &[0.0, rng.range(0.9, 1.2), y1 - y0 - 0.08] {
                let p = o + v3(0.0, hy, 0.0);
                scene.obox(p, along, v3(0.0, 0.08, 0.0), s.out * depth, mullion, 0);
            }
        }
    }
}

/// Columns, shoring, material, workers and ladders in open storey `st`.
fn interior(
    scene: &mut Scene,
    rng: &mut Rng,
    k: &Knobs,
    b: &BuildingSpec,
    vis: &[bool],
    st: u32,
    col_mat: MatId,
) {
    let y0 = b.slab_y(st) + if st == 0 { 0.12 } else { 0.0 };
    let y1 = b.slab_y(st + 1) - b.slab_t;
    let cs = 0.3 + 0.25 * rng.f32();
    // Column grid.
    let inset = rng.range(0.4, 1.5);
    let mut x = inset;
    while x < b.w - 0.2 {
        let mut z = -inset;
        while z > -b.d + 0.2 {
            scene.abox(v3(x, y0, z - cs), v3(x + cs, y1, z), col_mat, 0);
            z -= b.col_sp;
        }
        x += b.col_sp;
    }
    let clutter = k.clutter;
    // Shoring props: a forest of thin verticals, sometimes right behind the edge.
    if rng.chance(0.55 * clutter.min(1.5)) {
        let col = palette::pick(
            rng,
            &[
                palette::GALVANISED,
                [0.55, 0.12, 0.08],
                [0.1, 0.2, 0.5],
                palette::SAFETY_YELLOW,
            ],
            0.1,
        );
        let m = scene.mat(Material::new(Tex::Metal, col, 3).var(0.08).spec(0.3));
        let timber = scene.mat(Material::new(Tex::Timber, palette::TIMBER, 5).var(0.2));
        let sp = rng.range(1.0, 1.8);
        let x0 = rng.range(0.0, b.w * 0.7);
        let x1 = (x0 + rng.range(4.0, 20.0)).min(b.w - 0.2);
        let z_front = -rng.range(0.25, 2.5);
        let z_back = z_front - rng.range(3.0, 10.0);
        let w = rng.range(0.04, 0.07);
        let mut z = z_front;
        while z > z_back.max(-b.d + 0.3) {
            let mut x = x0;
            while x < x1 {
                let jx = 0.08 * rng.normal();
                scene.beam(v3(x + jx, y0, z), v3(x + jx, y1 - 0.15, z), w, m);
                x += sp;
            }
            scene.abox(v3(x0, y1 - 0.15, z - 0.05), v3(x1, y1, z + 0.05), timber, 0);
            z -= sp;
        }
    }
    // Stacked material and pallets.
    let nst = (rng.range(0.0, 4.0) * clutter) as i32;
    for _ in 0..nst {
        let col = palette::pick(
            rng,
            &[
                [0.4, 0.28, 0.15],
                [0.5, 0.5, 0.5],
                [0.2, 0.3, 0.45],
                [0.6, 0.58, 0.5],
                palette::PLYWOOD[0],
            ],
            0.2,
        );
        let m = scene.mat(
            Material::new(Tex::Plain, col, rng.next_u64() as u32)
                .var(0.15)
                .scale(4.0),
        );
        let (x, z) = (rng.range(0.5, b.w - 3.0), -rng.range(0.8, 5.0));
        let (lw, ld, lh) = (
            rng.range(0.8, 2.8),
            rng.range(0.6, 1.5),
            rng.range(0.2, 1.3),
        );
        scene.abox(v3(x, y0, z - ld), v3(x + lw, y0 + lh, z), m, 0);
    }
    // Workers.
    let nw = (rng.range(0.0, 2.2) * clutter) as i32;
    for _ in 0..nw {
        let p = v3(rng.range(0.5, b.w - 0.5), y0, -rng.range(0.5, 6.0));
        worker(scene, rng, p);
    }
    // A ladder leaning on the soffit.
    if rng.chance(0.15 * clutter) {
        let x = rng.range(1.0, b.w - 1.0);
        let z = -rng.range(0.5, 3.0);
        ladder(scene, rng, v3(x, y0, z), v3(x, y1, z - 0.9));
    }
    // Wall formwork panels standing in the storey.
    if rng.chance(0.3 * clutter) {
        let m = scene.mat(Material::new(
            Tex::Plywood,
            palette::pick(rng, &palette::PLYWOOD, 0.1),
            rng.next_u64() as u32,
        ));
        let x = rng.range(0.5, b.w - 3.0);
        let z = -rng.range(1.5, 6.0);
        scene.abox(
            v3(x, y0, z - 0.1),
            v3(x + rng.range(1.2, 3.6), y0 + rng.range(1.5, 3.0), z),
            m,
            0,
        );
    }
    // Storeys seen through the sides get a few more columns' worth of clutter via the grid above.
    let _ = vis;
}

/// Rebar starter bars, column forms, props and workers on the top deck.
fn top_deck(scene: &mut Scene, rng: &mut Rng, k: &Knobs, b: &BuildingSpec, col_mat: MatId) {
    let y = b.top();
    let rebar =
        scene.mat(Material::new(Tex::Metal, rng.jitter_rgb([0.28, 0.17, 0.11], 0.2), 11).var(0.2));
    let ply = scene.mat(Material::new(
        Tex::Plywood,
        palette::pick(rng, &palette::PLYWOOD, 0.1),
        rng.next_u64() as u32,
    ));
    let inset = rng.range(0.4, 1.5);
    let bar_h = rng.range(0.8, 1.6);
    let mut x = inset;
    while x < b.w - 0.2 {
        let mut z = -inset;
        while z > -b.d + 0.2 {
            match rng.weighted(&[0.5, 0.3, 0.2]) {
                0 => {
                    let nb = rng.int(2, 4);
                    for i in 0..nb {
                        for j in 0..nb {
                            let px = x + 0.05 + 0.3 * i as f32 / nb as f32;
                            let pz = z - 0.05 - 0.3 * j as f32 / nb as f32;
                            if i == 0 || j == 0 || i == nb - 1 || j == nb - 1 {
                                let lean = v3(0.03 * rng.normal(), 0.0, 0.03 * rng.normal());
                                scene.beam(
                                    v3(px, y, pz),
                                    v3(px, y + bar_h, pz) + lean,
                                    0.025,
                                    rebar,
                                );
                            }
                        }
                    }
                }
                1 => {
                    let h = rng.range(1.0, b.fh - 0.3);
                    scene.abox(
                        v3(x - 0.05, y, z - 0.45),
                        v3(x + 0.45, y + h, z + 0.05),
                        ply,
                        0,
                    );
                }
                _ => {
                    scene.abox(
                        v3(x, y, z - 0.35),
                        v3(x + 0.35, y + rng.range(0.3, 2.5), z),
                        col_mat,
                        0,
                    );
                }
            }
            z -= b.col_sp;
        }
        x += b.col_sp;
    }
    let nw = (rng.range(0.0, 3.0) * k.clutter) as i32;
    for _ in 0..nw {
        let p = v3(rng.range(0.5, b.w - 0.5), y, -rng.range(0.5, 8.0));
        worker(scene, rng, p);
    }
    let nst = (rng.range(0.0, 4.0) * k.clutter) as i32;
    for _ in 0..nst {
        let m = scene.mat(Material::new(
            Tex::Timber,
            palette::TIMBER,
            rng.next_u64() as u32,
        ));
        let (x, z) = (rng.range(0.5, b.w - 3.0), -rng.range(1.0, 8.0));
        scene.abox(
            v3(x, y, z - 1.0),
            v3(x + rng.range(1.0, 3.0), y + rng.range(0.2, 0.8), z),
            m,
            0,
        );
    }
}

/// A worker standing at `p` (feet).
pub fn worker(scene: &mut Scene, rng: &mut Rng, p: V3) {
    let vest = palette::pick(rng, &palette::HIVIS, 0.1);
    let vm = scene.mat(Material::new(Tex::Plain, vest, 1).var(0.1));
    let dark =
        scene.mat(Material::new(Tex::Plain, rng.jitter_rgb([0.08, 0.08, 0.1], 0.3), 2).var(0.1));
    let skin =
        scene.mat(Material::new(Tex::Plain, rng.jitter_rgb([0.45, 0.3, 0.2], 0.3), 3).var(0.05));
    let hat = scene.mat(
        Material::new(
            Tex::Plain,
            palette::pick(
                rng,
                &[[0.8, 0.8, 0.8], [0.8, 0.6, 0.05], [0.8, 0.3, 0.05]],
                0.05,
            ),
            4,
        )
        .var(0.05)
        .spec(0.5),
    );
    let s = rng.range(0.9, 1.05);
    scene.abox(
        p + v3(-0.2, 0.0, -0.1) * s,
        p + v3(-0.02, 0.85, 0.1) * s,
        dark,
        0,
    );
    scene.abox(
        p + v3(0.02, 0.0, -0.1) * s,
        p + v3(0.2, 0.85, 0.1) * s,
        dark,
        0,
    );
    scene.abox(
        p + v3(-0.24, 0.85, -0.13) * s,
        p + v3(0.24, 1.5, 0.13) * s,
        vm,
        0,
    );
    scene.abox(
        p + v3(-0.1, 1.5, -0.1) * s,
        p + v3(0.1, 1.7, 0.1) * s,
        skin,
        0,
    );
    scene.abox(
        p + v3(-0.13, 1.68, -0.13) * s,
        p + v3(0.13, 1.8, 0.13) * s,
        hat,
        0,
    );
}

/// A ladder from foot `a` to top `b`.
pub fn ladder(scene: &mut Scene, rng: &mut Rng, a: V3, b: V3) {
    let col = palette::pick(
        rng,
        &[[0.6, 0.6, 0.6], palette::TIMBER, palette::SAFETY_YELLOW],
        0.1,
    );
    let m = scene.mat(Material::new(Tex::Metal, col, 9).var(0.1));
    let side = v3(0.22, 0.0, 0.0);
    scene.beam(a - side, b - side, 0.06, m);
    scene.beam(a + side, b + side, 0.06, m);
    let n = ((b - a).len() / 0.3) as i32;
    for i in 1..n {
        let p = a + (b - a) * (i as f32 / n as f32);
        scene.beam(p - side, p + side, 0.035, m);
    }
}

/// Posts and rails along edge `edge` between `a` and `b` metres from its start.
fn guardrail(scene: &mut Scene, rng: &mut Rng, k: &Knobs, edge: usize, a: f32, b: f32) {
    let e = scene.edges[edge].clone();
    let kind = rng.weighted(&[0.5, 0.25, 0.25]);
    let (post_col, tex) = match kind {
        0 => (rng.jitter_rgb(palette::GALVANISED, 0.15), Tex::Metal),
        1 => (rng.jitter_rgb(palette::SAFETY_YELLOW, 0.12), Tex::Metal),
        _ => (rng.jitter_rgb(palette::TIMBER, 0.2), Tex::Timber),
    };
    let pm = scene.mat(
        Material::new(tex, post_col, rng.next_u64() as u32)
            .var(0.12)
            .scale(6.0)
            .spec(if tex == Tex::Metal { 0.5 } else { 0.0 }),
    );
    let pw = if kind == 2 {
        rng.range(0.07, 0.1).max(k.post_w.0)
    } else {
        rng.range(k.post_w.0, k.post_w.1)
    };
    let pd = if kind == 2 {
        pw * rng.range(0.7, 1.3)
    } else {
        pw
    };
    let setback = rng.range(0.03, 0.15);
    let module = rng.range(2.0, 2.4);
    let jitter = rng.range(0.02, 0.12);
    let p_half = rng.range(0.0, 0.15);
    let p_miss = rng.range(0.0, 0.15);
    let lean = rng.range(0.0, 0.025);
    let up = v3(0.0, 1.0, 0.0);
    let post_at = |s: f32| {
        let foot = e.start + e.dir * s - e.out * (setback + pd * 0.5);
        let o = foot - e.dir * (pw * 0.5) - e.out * (pd * 0.5);
        (foot, o)
    };
    // Positions of the regular sequence.
    let mut pos = vec![a + rng.range(0.05, 0.3)];
    loop {
        let last = *pos.last().unwrap_or(&a);
        let step = module * if rng.chance(p_half) { 0.5 } else { 1.0 } + jitter * rng.normal();
        let next = last + step.max(0.6);
        if next > b - 0.1 {
            if b - last > 0.35 * module {
                pos.push(b - rng.range(0.05, 0.25));
            }
            break;
        }
        pos.push(next);
    }
    let mut present = Vec::new();
    for (i, &s) in pos.iter().enumerate() {
        let interior = i > 0 && i + 1 < pos.len();
        let (foot, o) = post_at(s);
        // Real posts are rarely plumb: a small random lean.
        let eb = (up + e.dir * (lean * rng.normal()) + e.out * (lean * rng.normal())) * POST_HEIGHT;
        let (ea, ec) = (e.dir * pw, e.out * pd);
        if interior && rng.chance(p_miss) && present.last().is_some_and(|&j: &usize| j + 1 == i) {
            let corners = [
                o,
                o + ea,
                o + eb,
                o + ec,
                o + ea + eb,
                o + ea + ec,
                o + eb + ec,
                o + ea + eb + ec,
            ];
            scene.missing.push(Missing { corners });
            continue;
        }
        let id = scene.posts.len() as u32 + 1;
        let corners = scene.obox(o, ea, eb, ec, pm, id);
        scene.posts.push(Post {
            corners,
            foot,
            edge,
        });
        present.push(i);
    }
    // Rails between consecutive present posts, on the posts' outer faces.
    let rkind = rng.weighted(&[0.55, 0.25, 0.2]);
    let (rw, rm) = match rkind {
        0 => {
            let c = if rng.chance(0.6) {
                post_col
            } else {
                rng.jitter_rgb(palette::GALVANISED, 0.1)
            };
            (
                rng.range(0.035, 0.05),
                scene.mat(Material::new(Tex::Metal, c, 21).var(0.08).spec(0.6)),
            )
        }
        1 => (
            rng.range(0.01, 0.018),
            scene.mat(Material::new(Tex::Metal, [0.25, 0.25, 0.26], 22).var(0.1)),
        ),
        _ => (
            0.0,
            scene
                .mat(Material::new(Tex::Timber, rng.jitter_rgb(palette::TIMBER, 0.2), 23).var(0.2)),
        ),
    };
    let toe = rng.chance(0.3);
    let mesh = rng.chance(0.15).then(|| {
        let col = palette::pick(
            rng,
            &[[0.35, 0.36, 0.37], [0.1, 0.3, 0.12], [0.7, 0.5, 0.05]],
            0.1,
        );
        let pitch = rng.range(0.05, 0.2);
        scene.mat(
            Material::new(Tex::Mesh, col, rng.next_u64() as u32).params([
                pitch,
                rng.range(0.004, 0.008),
                0.0,
                0.0,
            ]),
        )
    });
    let heights = [rng.range(0.98, 1.05), rng.range(0.45, 0.55)];
    let p_gap = rng.range(0.0, 0.12);
    let outer = setback - 0.0; // rails sit against the posts' outer faces
    for w in present.windows(2) {
        let (sa, sb) = (pos[w[0]] - pw * 0.5, pos[w[1]] + pw * 0.5);
        let base = |s: f32, h: f32, off: f32| e.start + e.dir * s + up * h - e.out * (outer - off);
        for &h in &heights {
            if rng.chance(p_gap) {
                continue;
            }
            if rkind == 2 {
                let bh = rng.range(0.12, 0.2);
                let o = base(sa, h - bh * 0.5, 0.0);
                scene.obox(o, e.dir * (sb - sa), up * bh, e.out * 0.025, rm, 0);
            } else {
                let sag = if rkind == 1 { 0.03 } else { 0.0 };
                let p0 = base(sa, h, rw * 0.5);
                let p1 = base(sb, h, rw * 0.5);
                let mid = (p0 + p1) * 0.5 - up * sag;
                scene.beam(p0, mid, rw, rm);
                scene.beam(mid, p1, rw, rm);
            }
        }
        if let Some(mm) = mesh {
            let o = base(sa, 0.05, 0.005);
            scene.face(o, e.dir * (sb - sa), up * 0.95, mm, 0, true);
        }
        if toe {
            let tm = scene.mat(
                Material::new(Tex::Timber, rng.jitter_rgb(palette::TIMBER, 0.25), 24).var(0.25),
            );
            let o = base(sa, 0.0, 0.0);
            scene.obox(o, e.dir * (sb - sa), up * 0.15, e.out * 0.025, tm, 0);
        }
    }
}
