//! Behaviour of the generator: determinism, box sanity, agreement of boxes with
//! the 3-D ground truth, floor lines through post feet, ignore flags.

use railwatch_core::geometry::{FloorLine, Point};
use railwatch_core::{Dataset, NoProgress};
use railwatch_synth::building::POST_HEIGHT;
use railwatch_synth::camera::Camera;
use railwatch_synth::labels::{label, LabelParams};
use railwatch_synth::math::v3;
use railwatch_synth::scene::{Edge, Post, Scene};
use railwatch_synth::shading::Light;
use railwatch_synth::texture::{Material, Tex};
use railwatch_synth::world::{render_with, Atmosphere, World};
use railwatch_synth::{render_sample, write_dataset, Split, Style, SynthConfig};

fn small(seed: u64) -> SynthConfig {
    SynthConfig {
        width: 480,
        height: 270,
        seed,
        shadow_res: 512,
        ..Default::default()
    }
}

#[test]
fn same_seed_same_bytes_different_seed_different_scene() {
    let a = render_sample(&small(7), Split::Train, 3);
    let b = render_sample(&small(7), Split::Train, 3);
    assert_eq!(a.image.as_raw(), b.image.as_raw());
    assert_eq!(
        serde_json::to_string(&a.record).unwrap(),
        serde_json::to_string(&b.record).unwrap()
    );
    assert_eq!(a.annotations, b.annotations);
    let c = render_sample(&small(8), Split::Train, 3);
    assert_ne!(a.image.as_raw(), c.image.as_raw());
    let d = render_sample(&small(7), Split::Test, 3);
    assert_ne!(a.image.as_raw(), d.image.as_raw());
}

#[test]
fn boxes_inside_taller_than_wide_and_on_their_floor_lines() {
    let mut counted = 0;
    let mut checked_lines = 0;
    for i in 0..6 {
        let s = render_sample(&small(11), Split::Train, i);
        let (w, h) = (s.record.width, s.record.height);
        let floors = s.record.floor_lines().expect("floor_lines present");
        assert!(s.record.vanishing_point().is_some());
        assert!(s.record.extra.get("camera").is_some());
        for a in &s.annotations {
            let b = a.bbox;
            assert!(
                b.is_valid() && b.is_inside(w, h),
                "box {b:?} outside {w}x{h}"
            );
            assert!(b.h > b.w, "box {b:?} not taller than wide");
            if a.ignore {
                continue;
            }
            counted += 1;
            assert!(b.h >= 6.0);
            // The projected 3-D foot sits at the bottom centre of the box.
            let foot: Point = serde_json::from_value(a.extra["foot"].clone()).unwrap();
            let touches =
                b.x <= 0.5 || b.y <= 0.5 || b.x2() >= w as f32 - 0.5 || b.y2() >= h as f32 - 0.5;
            if !touches {
                assert!(
                    foot.x >= b.x - 0.5 && foot.x <= b.x2() + 0.5,
                    "foot {foot:?} box {b:?}"
                );
                let tol = (0.12 * b.h).max(2.0);
                assert!((foot.y - b.y2()).abs() <= tol, "foot {foot:?} box {b:?}");
            }
            // Bottom centre close to its slab-edge line (unless the border cut the box).
            if let (false, Some(fi)) = (touches, a.extra.get("floor").and_then(|v| v.as_u64())) {
                let f = &floors[fi as usize];
                let line = FloorLine::new(f.p1, f.p2, 0.0);
                let d = line.distance_to(b.bottom_center());
                // Posts stand up to ~0.2 m (a fifth of their height) behind
                // the edge and may lean a little.
                assert!(
                    d <= 0.2 * b.h + 2.0,
                    "post {b:?} {d} px from its floor line"
                );
                checked_lines += 1;
            }
        }
    }
    assert!(counted > 20, "only {counted} counted posts in 6 images");
    assert!(checked_lines > 20);
}

/// A scene with one post (and optionally a blocker in front), seen from z = 6 m.
fn lone_post(pitch_deg: f32, blocker: bool) -> (World, Camera) {
    let mut scene = Scene::default();
    let m = scene.mat(Material::new(Tex::Metal, [0.5, 0.5, 0.5], 1));
    let o = v3(-0.05, 0.0, -0.05);
    let corners = scene.obox(
        o,
        v3(0.1, 0.0, 0.0),
        v3(0.0, POST_HEIGHT, 0.0),
        v3(0.0, 0.0, 0.1),
        m,
        1,
    );
    scene.posts.push(Post {
        corners,
        foot: v3(0.0, 0.0, 0.0),
        edge: 0,
    });
    scene.edges.push(Edge {
        start: v3(-5.0, 0.0, 0.05),
        dir: v3(1.0, 0.0, 0.0),
        out: v3(0.0, 0.0, 1.0),
        len: 10.0,
        state: railwatch_core::dataset::EdgeState::Guarded,
        guarded: vec![(0.0, 10.0)],
        facade: 0,
        floor: 1,
    });
    if blocker {
        scene.abox(v3(-0.5, -0.1, 0.5), v3(0.5, 0.7, 0.6), m, 0);
    }
    let light = Light {
        sun_dir: v3(0.0, 1.0, 0.0),
        sun_rgb: [1.0; 3],
        amb_rgb: [0.5; 3],
        ao_floor: 0.1,
        falloff: 1.0,
    };
    let atmos = Atmosphere {
        zenith: [0.5; 3],
        horizon: [0.6; 3],
        cloud: 0.0,
        cloud_seed: 0,
        beta: 0.0,
        haze: [0.6; 3],
    };
    let building = railwatch_synth::building::BuildingSpec {
        w: 10.0,
        d: 10.0,
        fh: 4.0,
        nf: 1,
        slab_t: 0.3,
        band: None,
        n_enclosed: 0,
        enclosure: railwatch_synth::building::Enclosure::Masonry,
        col_sp: 6.0,
    };
    let cam = Camera::look(
        v3(0.0, 0.5, 6.0),
        0.0,
        pitch_deg.to_radians(),
        0.0,
        0.6,
        320,
        180,
    );
    (
        World {
            px_scale: 1.0,
            scene,
            light,
            atmos,
            building,
        },
        cam,
    )
}

fn label_lone(pitch_deg: f32, blocker: bool) -> (bool, f32, f32) {
    let (w, cam) = lone_post(pitch_deg, blocker);
    let (fr, _) = render_with(&w, &cam, 4, None);
    let lab = label(&w.scene, &cam, &fr, &LabelParams::default());
    assert_eq!(lab.posts.len(), 1);
    let p = &lab.posts[0];
    (p.ignore, p.visible, p.bbox.h)
}

#[test]
fn ignore_flags_follow_visibility_and_the_border() {
    // Whole post in view: fully visible, counted.
    let (ign, vis, h_full) = label_lone(0.0, false);
    assert!(!ign && vis > 0.95, "vis {vis}");
    // Tilt down until the image top cuts the post: the image's half-height
    // spans `tan(vfov/2) * 6 m`; find pitches cutting ~25 % and ~75 % off.
    let cut = |keep: f32| {
        let (_, cam) = lone_post(0.0, false);
        let vhalf = (cam.cy / cam.f).atan();
        // Angle to the point of the post at height `keep * H` from the camera (y = 0.5).
        let ang = ((keep * POST_HEIGHT - 0.5) / 6.0).atan();
        (ang - vhalf).to_degrees()
    };
    let (ign, vis, h) = label_lone(cut(0.75), false);
    assert!(
        !ign && (0.6..0.9).contains(&vis) && h < h_full,
        "keep 75%: vis {vis}"
    );
    let (ign, vis, _) = label_lone(cut(0.3), false);
    assert!(ign && vis < 0.5, "keep 30%: vis {vis}");
    // A box hiding the lower two thirds.
    let (ign, vis, _) = label_lone(0.0, true);
    assert!(ign && vis < 0.5, "occluded: vis {vis}");
}

#[test]
fn dataset_files_are_byte_identical_for_a_seed() {
    let cfg = SynthConfig {
        width: 320,
        height: 180,
        shadow_res: 256,
        seed: 5,
        ..Default::default()
    };
    let d1 = tempfile::tempdir().unwrap();
    let d2 = tempfile::tempdir().unwrap();
    let s1 = write_dataset(d1.path(), &cfg, 2, 1, &NoProgress).unwrap();
    write_dataset(d2.path(), &cfg, 2, 1, &NoProgress).unwrap();
    assert_eq!((s1.train_images, s1.test_images), (2, 1));
    for f in [
        "train.json",
        "test.json",
        "images/train_000000.jpg",
        "images/train_000001.jpg",
        "images/test_000000.jpg",
    ] {
        let a = std::fs::read(d1.path().join(f)).unwrap();
        let b = std::fs::read(d2.path().join(f)).unwrap();
        assert!(a == b, "{f} differs");
    }
    let ds: Dataset =
        serde_json::from_slice(&std::fs::read(d1.path().join("train.json")).unwrap()).unwrap();
    assert_eq!(ds.images.len(), 2);
    assert_eq!(ds.categories[0].name, "guardrail_post");
    let ids: std::collections::HashSet<u64> = ds.annotations.iter().map(|a| a.id).collect();
    assert_eq!(ids.len(), ds.annotations.len(), "annotation ids unique");
    let mut ds = ds;
    ds.root = d1.path().to_path_buf();
    let sheet = d1.path().join("sheet.jpg");
    railwatch_synth::contact_sheet(&ds, 2, &sheet).unwrap();
    assert!(image::open(&sheet).is_ok());
}

#[test]
fn a_mixed_set_renders_each_scene_in_the_style_it_draws() {
    let cfg = |style| SynthConfig {
        width: 160,
        height: 96,
        spp: 1,
        shadow_res: 0,
        style,
        ..small(9)
    };
    let mut drawn = Vec::new();
    for i in 0..10 {
        let m = render_sample(&cfg(Style::Mixed), Split::Train, i);
        let style: Style = serde_json::from_value(m.record.extra["style"].clone()).unwrap();
        assert!(matches!(style, Style::Default | Style::Hard), "{style}");
        // The scene is the one that style renders, byte for byte.
        let same = render_sample(&cfg(style), Split::Train, i);
        assert_eq!(m.image.as_raw(), same.image.as_raw(), "scene {i}");
        assert_eq!(m.annotations, same.annotations);
        drawn.push(style);
    }
    assert!(
        drawn.contains(&Style::Default) && drawn.contains(&Style::Hard),
        "{drawn:?}"
    );
    assert_eq!("mixed".parse::<Style>().unwrap(), Style::Mixed);
}

#[test]
fn style_names_parse() {
    assert_eq!("hard".parse::<Style>().unwrap(), Style::Hard);
    assert_eq!("Easy".parse::<Style>().unwrap(), Style::Easy);
    assert!("medium".parse::<Style>().is_err());
    let bad = SynthConfig {
        width: 10,
        ..Default::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn fewer_floors_in_view_show_the_same_scenes_with_taller_posts() {
    let median_h = |cfg: &SynthConfig| {
        let mut hs: Vec<f32> = (0..4)
            .flat_map(|i| render_sample(cfg, Split::Test, i).annotations)
            .filter(|a| !a.ignore)
            .map(|a| a.bbox.h)
            .collect();
        hs.sort_by(f32::total_cmp);
        hs[hs.len() / 2]
    };
    let wide = small(5);
    let close = SynthConfig {
        floors_in_view: Some((1.5, 2.0)),
        ..small(5)
    };
    assert!(close.validate().is_ok());
    let (a, b) = (median_h(&wide), median_h(&close));
    assert!(b > 1.8 * a, "median post {a} px, closer {b} px");
    for bad in [(0.1, 2.0), (3.0, 2.0), (2.0, f32::NAN)] {
        let cfg = SynthConfig {
            floors_in_view: Some(bad),
            ..small(5)
        };
        assert!(cfg.validate().is_err(), "{bad:?} accepted");
    }
}
