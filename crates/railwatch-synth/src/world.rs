//! One complete synthetic view: samples the building, the camera, the sun and
//! the sky from a seeded generator, and renders the scene into a linear RGB
//! buffer with sky and depth haze (before the photometric pipeline).

use crate::building::{self, BuildingSpec};
use crate::camera::Camera;
use crate::distractors;
use crate::math::{v3, V3};
use crate::raster::Frame;
use crate::rng::Rng;
use crate::scene::Scene;
use crate::shading::{shade, Light, ShadeCtx, ShadowMap};
use crate::style::Knobs;
use crate::texture::fbm;

/// Sky and haze.
#[derive(Debug, Clone, Copy)]
pub struct Atmosphere {
    pub zenith: [f32; 3],
    pub horizon: [f32; 3],
    pub cloud: f32,
    pub cloud_seed: u32,
    /// Haze extinction per metre.
    pub beta: f32,
    pub haze: [f32; 3],
}

/// How the camera was chosen (recorded in the labels).
#[derive(Debug, Clone, Copy)]
pub struct CameraPose {
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    pub roll_deg: f32,
    pub hfov_deg: f32,
    pub floors_in_view: f32,
    pub distance: f32,
}

/// A sampled world: scene, light, sky, building.
pub struct World {
    /// Texture detail: multiplier on the pixel footprint (1 full detail).
    pub px_scale: f32,
    pub scene: Scene,
    pub light: Light,
    pub atmos: Atmosphere,
    pub building: BuildingSpec,
}

/// Samples the camera looking at building `b`.
pub fn sample_camera(
    rng: &mut Rng,
    k: &Knobs,
    b: &BuildingSpec,
    width: u32,
    height: u32,
) -> (Camera, CameraPose) {
    let hfov = rng.range(60.0, 90.0).to_radians();
    let vfov = 2.0 * ((0.5 * hfov).tan() * height as f32 / width as f32).atan();
    let n_vis = rng.range(k.floors.0, k.floors.1);
    let span = n_vis * b.fh;
    let d = span / (2.0 * (0.5 * vfov).tan());
    let mut yaw = rng.range(0.0, k.yaw_max).to_radians();
    let corner = rng.chance(0.35);
    let tx = if corner {
        yaw = yaw.max(18f32.to_radians());
        let off = rng.range(0.05, 0.45) * b.w.min(25.0);
        if rng.chance(0.5) {
            yaw = -yaw;
            b.w - off
        } else {
            off
        }
    } else {
        if rng.chance(0.5) {
            yaw = -yaw;
        }
        rng.range(0.15, 0.85) * b.w
    };
    let top = b.top();
    let ty = if top > span {
        rng.range(0.35 * span, top - 0.1 * span)
    } else {
        0.5 * top
    };
    let pitch = rng.range(-k.pitch_max, k.pitch_max).to_radians();
    let roll = rng.range(-k.roll_max, k.roll_max).to_radians();
    let fwd = v3(
        yaw.sin() * pitch.cos(),
        pitch.sin(),
        -yaw.cos() * pitch.cos(),
    );
    let mut c = v3(tx, ty, 0.0) - fwd * d;
    c.y = c.y.max(2.0);
    c.z = c.z.max(3.0);
    let cam = Camera::look(c, yaw, pitch, roll, hfov, width, height);
    let pose = CameraPose {
        yaw_deg: yaw.to_degrees(),
        pitch_deg: pitch.to_degrees(),
        roll_deg: roll.to_degrees(),
        hfov_deg: hfov.to_degrees(),
        floors_in_view: n_vis,
        distance: d,
    };
    (cam, pose)
}

/// Samples sun, ambient and sky.
pub fn sample_light(rng: &mut Rng, k: &Knobs) -> (Light, Atmosphere) {
    let overcast = rng.chance(0.3);
    let el = rng.range(12.0, 70.0).to_radians();
    let az = rng.range(-std::f32::consts::PI, std::f32::consts::PI);
    let sun_dir = v3(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
    let warm = rng.range(0.0, 0.15) * if el < 0.4 { 2.0 } else { 1.0 };
    let (si, ai) = if overcast {
        (rng.range(0.1, 0.4), rng.range(0.8, 1.1))
    } else {
        (rng.range(1.8, 3.0), rng.range(0.22, 0.45))
    };
    let light = Light {
        sun_dir,
        sun_rgb: [
            si * (1.0 + warm),
            si * (0.96 + 0.2 * warm),
            si * (0.88 - warm * 0.5),
        ],
        amb_rgb: if overcast {
            [ai * 0.95, ai, ai * 1.05]
        } else {
            [ai * 0.7, ai * 0.82, ai * 1.05]
        },
        ao_floor: rng.range(0.015, 0.08),
        falloff: rng.range(0.8, 3.0),
    };
    let zenith = if overcast {
        rng.jitter_rgb([0.75, 0.77, 0.8], 0.1)
    } else {
        rng.jitter_rgb([0.25, 0.42, 0.85], 0.15)
    };
    let horizon = rng.jitter_rgb([0.8, 0.83, 0.88], 0.08);
    // The sky is brighter than most lit surfaces.
    let gain = rng.range(1.1, 1.6) * (0.8 * ai + 0.45 * si);
    let zenith = zenith.map(|c| c * gain);
    let horizon = horizon.map(|c| c * gain);
    let atmos = Atmosphere {
        zenith,
        horizon,
        cloud: if overcast {
            rng.range(0.5, 1.0)
        } else {
            rng.range(0.0, 0.7)
        },
        cloud_seed: rng.next_u64() as u32,
        beta: rng.range(0.0002, 0.003) * k.photo,
        haze: [horizon[0] * 0.9, horizon[1] * 0.92, horizon[2] * 0.95],
    };
    (light, atmos)
}

/// Builds the world for a camera whose centre is `eye` (`None`: seen from
/// anywhere in front, as in a flight); billboards face `toward`.
pub fn build_world(
    rng: &mut Rng,
    k: &Knobs,
    b: BuildingSpec,
    light: Light,
    atmos: Atmosphere,
    eye: Option<V3>,
    toward: V3,
) -> World {
    let mut scene = Scene::default();
    building::build(&mut scene, &mut rng.fork(1), k, &b, eye);
    distractors::add(&mut scene, &mut rng.fork(2), k, &b, toward);
    World {
        px_scale: 1.0,
        scene,
        light,
        atmos,
        building: b,
    }
}

/// Sky colour along world direction `d` (unit).
pub fn sky(a: &Atmosphere, d: V3) -> [f32; 3] {
    let e = d.y;
    let t = e.max(0.0).sqrt().min(1.0);
    let mut c = [0.0; 3];
    for i in 0..3 {
        c[i] = a.horizon[i] + (a.zenith[i] - a.horizon[i]) * t;
    }
    if e > 0.02 && a.cloud > 0.0 {
        let (u, v) = (d.x / e * 0.4, d.z / e * 0.4);
        let n = fbm(u, v, a.cloud_seed, 4, 0.0);
        let cov = ((n - (1.0 - a.cloud) * 0.7 - 0.25) * 3.0).clamp(0.0, 1.0);
        let shade = 0.8 + 0.25 * fbm(u * 2.0 + 3.0, v * 2.0, a.cloud_seed ^ 5, 2, 0.0);
        for ch in c.iter_mut() {
            *ch += (0.95 * shade - *ch) * cov;
        }
    }
    if e < 0.0 {
        for ch in c.iter_mut() {
            *ch *= 0.9;
        }
    }
    c
}

/// Renders `world` through `cam` into a multisampled frame and resolves it
/// (sky, haze) into linear RGB, `width * height * 3`.
pub fn render(world: &World, cam: &Camera, spp: usize, shadow_res: usize) -> (Frame, Vec<f32>) {
    let shadow = shadow_map(world, shadow_res);
    render_with(world, cam, spp, shadow.as_ref())
}

/// The sun's shadow map over the building region (`None` when `res` is 0).
pub fn shadow_map(world: &World, res: usize) -> Option<ShadowMap> {
    let b = &world.building;
    (res > 0).then(|| {
        ShadowMap::build(
            &world.scene,
            &world.light,
            v3(-20.0, -0.5, -b.d - 20.0),
            v3(b.w + 20.0, b.top() + 6.0, 25.0),
            res,
        )
    })
}

/// As [`render`], with a shadow map made once (flights reuse it for every frame).
pub fn render_with(
    world: &World,
    cam: &Camera,
    spp: usize,
    shadow: Option<&ShadowMap>,
) -> (Frame, Vec<f32>) {
    let scene = &world.scene;
    let ctx = ShadeCtx {
        light: world.light,
        shadow,
        footprint: scene.footprint,
        eye: cam.c,
        px_scale: world.px_scale,
    };
    let mut order: Vec<(f32, usize)> = Vec::with_capacity(scene.quads.len());
    for (i, q) in scene.quads.iter().enumerate() {
        if !q.two_sided && q.n.dot(cam.c - q.pts[0]) <= 0.0 {
            continue;
        }
        let key = q
            .pts
            .iter()
            .map(|p| cam.to_cam(*p).z)
            .fold(f32::INFINITY, f32::min);
        if q.pts
            .iter()
            .all(|p| cam.to_cam(*p).z <= crate::camera::NEAR)
        {
            continue;
        }
        order.push((key, i));
    }
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut fr = Frame::new(cam.width, cam.height, spp);
    for &(_, i) in &order {
        let q = &scene.quads[i];
        let m = &scene.materials[q.mat as usize];
        fr.draw(cam, &q.pts, q.n, q.id, |f| shade(f, q, m, &ctx));
    }
    let out = resolve(&fr, cam, &world.atmos);
    (fr, out)
}

fn resolve(fr: &Frame, cam: &Camera, a: &Atmosphere) -> Vec<f32> {
    let (w, h) = (fr.width as usize, fr.height as usize);
    let spp = fr.spp;
    let rinv = cam.r.transpose();
    let mut out = vec![0.0f32; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let ray = v3(
                (x as f32 + 0.5 - cam.cx) / cam.f,
                (y as f32 + 0.5 - cam.cy) / cam.f,
                1.0,
            );
            let rl = ray.len();
            let base = (y * w + x) * spp;
            let mut skyc: Option<[f32; 3]> = None;
            let mut acc = [0.0f32; 3];
            for s in 0..spp {
                let d = fr.depth[base + s];
                let c = if d.is_finite() {
                    let t = (-a.beta * d * rl).exp();
                    let c = fr.color[base + s];
                    [
                        c[0] * t + a.haze[0] * (1.0 - t),
                        c[1] * t + a.haze[1] * (1.0 - t),
                        c[2] * t + a.haze[2] * (1.0 - t),
                    ]
                } else {
                    *skyc.get_or_insert_with(|| sky(a, rinv.mul_v(ray).norm()))
                };
                acc[0] += c[0];
                acc[1] += c[1];
                acc[2] += c[2];
            }
            let o = (y * w + x) * 3;
            let k = 1.0 / spp as f32;
            out[o] = acc[0] * k;
            out[o + 1] = acc[1] * k;
            out[o + 2] = acc[2] * k;
        }
    }
    out
}
