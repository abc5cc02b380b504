//! Things around the building that look like posts but are not on a slab edge:
//! scaffolding, tower cranes, neighbouring buildings with windows, trees,
//! hoardings, site cabins, lamp posts; plus the ground itself.

use crate::building::{worker, BuildingSpec};
use crate::math::{v3, V3};
use crate::palette;
use crate::rng::Rng;
use crate::scene::Scene;
use crate::style::Knobs;
use crate::texture::{Material, Tex};

/// Adds the ground and the exterior distractors.
pub fn add(scene: &mut Scene, rng: &mut Rng, k: &Knobs, b: &BuildingSpec, eye: V3) {
    ground(scene, rng, b);
    let p = k.distract;
    if rng.chance(0.35 * p) {
        scaffold(scene, rng, b);
    }
    if rng.chance(0.45 * p) {
        crane(scene, rng, b, eye);
    }
    let nn = (rng.range(0.0, 3.5) * p.min(1.2)) as i32;
    for _ in 0..nn {
        neighbour(scene, rng, b);
    }
    let nt = (rng.range(0.0, 6.0) * p) as i32;
    for _ in 0..nt {
        tree(scene, rng, b, eye);
    }
    if rng.chance(0.5 * p) {
        hoarding(scene, rng, b);
    }
    let nc = (rng.range(0.0, 3.0) * p) as i32;
    for _ in 0..nc {
        cabin(scene, rng, b);
    }
    let nl = (rng.range(0.0, 3.0) * p) as i32;
    for _ in 0..nl {
        let m =
            scene.mat(Material::new(Tex::Metal, rng.jitter_rgb([0.3, 0.3, 0.32], 0.2), 3).var(0.1));
        let x = rng.range(-15.0, b.w + 15.0);
        let z = rng.range(4.0, 25.0);
        let h = rng.range(5.0, 10.0);
        scene.beam(v3(x, 0.0, z), v3(x, h, z), rng.range(0.12, 0.2), m);
        scene.beam(v3(x, h, z), v3(x + 1.2, h, z), 0.1, m);
    }
    let nw = (rng.range(0.0, 3.0) * p) as i32;
    for _ in 0..nw {
        let pos = v3(rng.range(-5.0, b.w + 5.0), 0.0, rng.range(1.5, 12.0));
        worker(scene, rng, pos);
    }
}

fn ground(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec) {
    let base = palette::pick(
        rng,
        &[[0.30, 0.26, 0.21], [0.35, 0.34, 0.32], [0.25, 0.22, 0.17]],
        0.15,
    );
    let alt = palette::pick(
        rng,
        &[[0.22, 0.25, 0.15], [0.4, 0.38, 0.35], [0.28, 0.2, 0.14]],
        0.15,
    );
    let m = scene.mat(
        Material::new(Tex::Ground, base, rng.next_u64() as u32)
            .alt(alt)
            .var(0.3)
            .scale(1.3),
    );
    let (x0, x1, z0, z1) = (-250.0, b.w + 250.0, -b.d - 250.0, 250.0);
    scene.face(
        v3(x0, 0.0, z1),
        v3(x1 - x0, 0.0, 0.0),
        v3(0.0, 0.0, z0 - z1),
        m,
        0,
        true,
    );
}

fn scaffold(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec) {
    let m = scene.mat(
        Material::new(Tex::Metal, rng.jitter_rgb(palette::GALVANISED, 0.12), 31)
            .var(0.1)
            .spec(0.5),
    );
    let board =
        scene.mat(Material::new(Tex::Timber, rng.jitter_rgb(palette::TIMBER, 0.2), 32).var(0.25));
    let bay = rng.range(1.8, 2.5);
    let nb = rng.int(3, 8);
    let x0 = rng.range(-2.0, b.w - bay * nb as f32);
    let lifts = rng.int(2, (b.nf as i64 * 2).max(3));
    let lift = rng.range(1.8, 2.1);
    let zin = rng.range(0.3, 0.6);
    let zout = zin + rng.range(0.8, 1.3);
    let top = lifts as f32 * lift + 1.0;
    let w = 0.048;
    for i in 0..=nb {
        let x = x0 + i as f32 * bay;
        for &z in &[zin, zout] {
            scene.beam(v3(x, 0.0, z), v3(x, top, z), w, m);
        }
    }
    for l in 1..=lifts {
        let y = l as f32 * lift;
        let xa = x0;
        let xb = x0 + nb as f32 * bay;
        for &z in &[zin, zout] {
            scene.beam(v3(xa, y, z), v3(xb, y, z), w, m);
            scene.beam(v3(xa, y + 1.0, z), v3(xb, y + 1.0, z), w, m);
        }
        scene.abox(v3(xa, y, zin), v3(xb, y + 0.04, zout), board, 0);
        if l % 2 == 1 {
            for i in 0..nb {
                let x = x0 + i as f32 * bay;
                scene.beam(v3(x, y - lift, zout), v3(x + bay, y, zout), 0.045, m);
            }
        }
    }
}

fn crane(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec, eye: V3) {
    let col = palette::pick(
        rng,
        &[[0.75, 0.55, 0.03], [0.6, 0.1, 0.05], [0.7, 0.7, 0.7]],
        0.08,
    );
    let m = scene.mat(Material::new(Tex::Metal, col, 41).var(0.1).spec(0.3));
    let side = rng.range(1.5, 2.0);
    // Beside the building, behind it, or between it and the camera's side.
    let pos = match rng.int(0, 2) {
        0 => v3(-rng.range(4.0, 12.0), 0.0, -rng.range(0.0, b.d)),
        1 => v3(b.w + rng.range(4.0, 12.0), 0.0, -rng.range(0.0, b.d)),
        _ => v3(rng.range(0.0, b.w), 0.0, -b.d - rng.range(5.0, 15.0)),
    };
    let h = b.top() + rng.range(8.0, 20.0);
    let chord = 0.16;
    let corners = [
        v3(0.0, 0.0, 0.0),
        v3(side, 0.0, 0.0),
        v3(side, 0.0, -side),
        v3(0.0, 0.0, -side),
    ];
    for c in corners {
        scene.beam(pos + c, pos + c + v3(0.0, h, 0.0), chord, m);
    }
    let mut y = 0.0;
    while y < h - side {
        for i in 0..4 {
            let a = corners[i];
            let c = corners[(i + 1) % 4];
            scene.beam(
                pos + a + v3(0.0, y, 0.0),
                pos + c + v3(0.0, y + side, 0.0),
                0.07,
                m,
            );
            scene.beam(
                pos + a + v3(0.0, y, 0.0),
                pos + c + v3(0.0, y, 0.0),
                0.07,
                m,
            );
        }
        y += side;
    }
    // Jib, pointing roughly across the site.
    let dir = {
        let t = (v3(b.w * 0.5, 0.0, -b.d * 0.5) - pos).norm();
        let t2 = v3(t.x + 0.5 * rng.normal(), 0.0, t.z + 0.5 * rng.normal()).norm();
        if t2.len() > 0.1 {
            t2
        } else {
            v3(1.0, 0.0, 0.0)
        }
    };
    let jl = rng.range(25.0, 50.0);
    let top = pos + v3(side * 0.5, h, -side * 0.5);
    let perp = v3(-dir.z, 0.0, dir.x) * (side * 0.5);
    for s in [-1.0f32, 1.0] {
        scene.beam(top + perp * s, top + perp * s + dir * jl, chord, m);
    }
    scene.beam(
        top + v3(0.0, side, 0.0),
        top + v3(0.0, side, 0.0) + dir * jl,
        chord,
        m,
    );
    let mut t = 0.0;
    while t < jl - side {
        scene.beam(
            top + perp + dir * t,
            top + v3(0.0, side, 0.0) + dir * (t + side),
            0.06,
            m,
        );
        scene.beam(
            top - perp + dir * t,
            top + v3(0.0, side, 0.0) + dir * (t + side),
            0.06,
            m,
        );
        t += side;
    }
    let _ = eye;
}

fn neighbour(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec) {
    let w = rng.range(10.0, 35.0);
    let d = rng.range(10.0, 25.0);
    let h = rng.range(8.0, 70.0);
    let (x, z) = match rng.int(0, 2) {
        0 => (-w - rng.range(8.0, 30.0), -rng.range(-5.0, b.d)),
        1 => (b.w + rng.range(8.0, 30.0), -rng.range(-5.0, b.d)),
        _ => (rng.range(-30.0, b.w + 10.0), -b.d - rng.range(15.0, 60.0)),
    };
    let fh = rng.range(2.9, 3.6);
    let m = Material::new(
        Tex::Windows,
        palette::pick(rng, &palette::WALL, 0.15),
        rng.next_u64() as u32,
    )
    .params([
        rng.range(1.8, 4.0),
        fh,
        rng.range(0.8, 2.2),
        rng.range(1.0, 2.0),
    ])
    .alt(rng.jitter_rgb([0.06, 0.07, 0.09], 0.5))
    .var(0.1)
    .scale(2.0);
    let m = scene.mat(m);
    scene.abox(v3(x, 0.0, z - d), v3(x + w, h, z), m, 0);
}

fn tree(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec, eye: V3) {
    let x = rng.range(-20.0, b.w + 20.0);
    let z = rng.range(3.0, 30.0);
    let h = rng.range(4.0, 12.0);
    let crown = h * rng.range(0.5, 0.8);
    let trunk_h = h - crown * 0.7;
    let bark =
        scene.mat(Material::new(Tex::Timber, rng.jitter_rgb([0.18, 0.13, 0.09], 0.3), 51).var(0.3));
    scene.beam(
        v3(x, 0.0, z),
        v3(x, trunk_h, z),
        rng.range(0.15, 0.35),
        bark,
    );
    let green = palette::pick(
        rng,
        &[[0.12, 0.22, 0.06], [0.16, 0.2, 0.08], [0.08, 0.14, 0.06]],
        0.2,
    );
    let cw = crown * rng.range(0.7, 1.2);
    let leaf = Material::new(Tex::Foliage, green, rng.next_u64() as u32)
        .params([cw * 0.5, crown * 0.5, 0.0, 0.0])
        .alt(rng.jitter_rgb([0.03, 0.06, 0.02], 0.3));
    let leaf = scene.mat(leaf);
    let toward = eye - v3(x, 0.0, z);
    scene.billboard(v3(x, h - crown, z), cw, crown, toward, leaf);
}

fn hoarding(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec) {
    let col = palette::pick(
        rng,
        &[
            [0.1, 0.25, 0.12],
            [0.5, 0.5, 0.52],
            [0.15, 0.2, 0.4],
            [0.55, 0.5, 0.4],
        ],
        0.1,
    );
    let m = scene.mat(Material::new(Tex::Plain, col, 61).var(0.1).scale(1.0));
    let post =
        scene.mat(Material::new(Tex::Metal, rng.jitter_rgb(palette::GALVANISED, 0.1), 62).var(0.1));
    let z = rng.range(4.0, 12.0);
    let h = rng.range(2.0, 2.5);
    let x0 = -rng.range(2.0, 10.0);
    let x1 = b.w + rng.range(2.0, 10.0);
    scene.face(
        v3(x0, 0.0, z),
        v3(x1 - x0, 0.0, 0.0),
        v3(0.0, h, 0.0),
        m,
        0,
        true,
    );
    let sp = rng.range(2.0, 3.5);
    let mut x = x0;
    while x < x1 {
        scene.beam(v3(x, 0.0, z + 0.05), v3(x, h + 0.1, z + 0.05), 0.06, post);
        x += sp;
    }
}

fn cabin(scene: &mut Scene, rng: &mut Rng, b: &BuildingSpec) {
    let col = palette::pick(
        rng,
        &[
            [0.6, 0.6, 0.6],
            [0.2, 0.3, 0.5],
            [0.6, 0.45, 0.1],
            [0.2, 0.4, 0.25],
        ],
        0.1,
    );
    let m = Material::new(Tex::Windows, col, rng.next_u64() as u32)
        .params([rng.range(2.0, 3.0), 2.6, 0.9, 0.8])
        .var(0.08);
    let m = scene.mat(m);
    let x = rng.range(-12.0, b.w + 8.0);
    let z = rng.range(2.0, 15.0);
    let l = rng.range(4.0, 7.0);
    let stacks = if rng.chance(0.3) { 2 } else { 1 };
    for s in 0..stacks {
        let y = s as f32 * 2.6;
        scene.abox(v3(x, y, z), v3(x + l, y + 2.6, z + 2.4), m, 0);
    }
}
