//! The spacing stage on one image: 6 floors x 40 candidates (about 25 real
//! posts and 15 false positives per floor), grouping, selection with the
//! module search, missing posts and open spans.

use railwatch_core::rng::SplitMix64;
use railwatch_core::{BBox, Detection, DetectorKind, FloorLine, Point, VanishingPoint};
use railwatch_spacing::{
    group_by_floor, missing_posts, open_spans, select, FloorPosts, SpacingConfig, SpacingModel,
};

fn main() {
    divan::main();
}

fn training() -> Vec<FloorPosts> {
    let mut rng = SplitMix64::new(3);
    (0..40)
        .map(|f| {
            let module = 30.0 + 30.0 * rng.next_f64();
            let y = 100.0 + 10.0 * f as f32;
            let mut x = 10.0;
            let mut posts = Vec::new();
            for _ in 0..20 {
                posts.push(BBox::new(x as f32 - 2.0, y - 30.0, 4.0, 30.0));
                x += if rng.next_f64() < 0.1 { 2.0 } else { 1.0 }
                    * module
                    * (1.0 + 0.04 * rng.normal());
            }
            FloorPosts {
                line: FloorLine::new(Point::new(0.0, y), Point::new(x as f32, y), 1.0),
                vp: None,
                posts,
            }
        })
        .collect()
}

struct Scene {
    floors: Vec<FloorLine>,
    vp: VanishingPoint,
    dets: Vec<Detection>,
}

fn scene() -> Scene {
    let mut rng = SplitMix64::new(9);
    let vp = VanishingPoint {
        h: [6000.0, 400.0, 1.0],
        support: 1.0,
    };
    let mut floors = Vec::new();
    let mut dets = Vec::new();
    for f in 0..6 {
        let y = 150.0 + 120.0 * f as f32;
        let line = FloorLine::new(
            Point::new(20.0, y),
            Point::new(1900.0, y + 0.05 * (400.0 - y)),
            1.0,
        );
        for i in 0..25 {
            let p = line.point_at((i as f32 + 0.5) / 25.0);
            dets.push(Detection::new(
                BBox::new(p.x - 3.0, p.y - 36.0, 6.0, 36.0),
                1.0,
                DetectorKind::Cascade,
            ));
        }
        for _ in 0..15 {
            let p = line.point_at(rng.next_f32());
            dets.push(Detection::new(
                BBox::new(p.x - 3.0, p.y - 36.0, 6.0, 36.0),
                0.5,
                DetectorKind::Cascade,
            ));
        }
        floors.push(line);
    }
    Scene { floors, vp, dets }
}

#[divan::bench]
fn spacing_stage_6_floors_40_candidates(bencher: divan::Bencher) {
    let model = SpacingModel::fit(&training(), &SpacingConfig::default()).expect("bench model");
    let s = scene();
    bencher.bench(|| {
        let groups = group_by_floor(&s.dets, &s.floors, |d| 0.3 * d.bbox.h);
        let mut n = 0;
        for (line, idx) in s.floors.iter().zip(&groups) {
            let dets: Vec<Detection> = idx.iter().map(|&i| s.dets[i]).collect();
            let sel = select(&model, line, Some(&s.vp), &dets);
            let kept: Vec<BBox> = sel.kept.iter().map(|&k| dets[k].bbox).collect();
            n += missing_posts(&model, line, Some(&s.vp), &kept, sel.module_px).len();
            n += open_spans(&model, line, Some(&s.vp), &kept, sel.module_px).len();
            n += sel.kept.len();
        }
        divan::black_box(n)
    });
}
