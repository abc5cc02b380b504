//! Line segments on the York Urban DB against its hand-labelled segments.
//!
//! `cargo run --release -p railwatch-floors --example lsd_eval -- /work/shared/data/yud`
//!
//! Recall: the share of ground-truth segment length (sampled every pixel) lying
//! within 2 px of a detected segment whose direction is within 5 degrees.
//! GT labels only Manhattan segments, so "precision" is reported as the share of
//! detected length near some GT segment (a lower bound on the true precision).

use std::path::PathBuf;
use std::time::Instant;

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_core::Point;
use railwatch_floors::segments::{detect_segments, Segment, SegmentParams};
use railwatch_floors::yud::YudGroundTruth;

const DIST_PX: f32 = 2.0;
const ANGLE_DEG: f32 = 5.0;

fn near(p: Point, dir: (f32, f32), s: &Segment) -> bool {
    let (dx, dy) = (s.q.x - s.p.x, s.q.y - s.p.y);
    let l = (dx * dx + dy * dy).sqrt();
    if l < 1e-6 {
        return false;
    }
    let (ux, uy) = (dx / l, dy / l);
    let cos = (ux * dir.0 + uy * dir.1).abs();
    if cos < ANGLE_DEG.to_radians().cos() {
        return false;
    }
    let t = (p.x - s.p.x) * ux + (p.y - s.p.y) * uy;
    if t < -DIST_PX || t > l + DIST_PX {
        return false;
    }
    ((p.x - s.p.x) * uy - (p.y - s.p.y) * ux).abs() <= DIST_PX
}

fn covered(a: Point, b: Point, others: &[Segment]) -> (f32, f32) {
    let l = a.distance(b);
    let dir = ((b.x - a.x) / l.max(1e-6), (b.y - a.y) / l.max(1e-6));
    let n = l.ceil().max(1.0) as usize;
    let mut hit = 0;
    for i in 0..=n {
        let t = i as f32 / n as f32;
        let p = Point::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
        if others.iter().any(|s| near(p, dir, s)) {
            hit += 1;
        }
    }
    (l * hit as f32 / (n + 1) as f32, l)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "/work/shared/data/yud".into()),
    );
    let gt = YudGroundTruth::load(&dir)?;
    let params = SegmentParams {
        min_length_frac: 0.0,
        ..SegmentParams::default()
    };
    let (mut rec_hit, mut rec_tot, mut pre_hit, mut pre_tot) = (0f64, 0f64, 0f64, 0f64);
    let mut times = Vec::new();
    let mut count = 0usize;
    for img in &gt.images {
        let rgb = load_rgb(
            &dir.join("images").join(&img.file),
            &DecodeLimits::default(),
        )?;
        let t0 = Instant::now();
        let segs = detect_segments(&rgb, &params)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        count += segs.len();
        let gts: Vec<Segment> = img
            .segments
            .iter()
            .map(|s| {
                Segment::new(
                    Point::new(s.p[0] as f32, s.p[1] as f32),
                    Point::new(s.q[0] as f32, s.q[1] as f32),
                    1.0,
                    0.0,
                )
            })
            .collect();
        for g in &gts {
            let (h, t) = covered(g.p, g.q, &segs);
            rec_hit += h as f64;
            rec_tot += t as f64;
        }
        for s in &segs {
            let (h, t) = covered(s.p, s.q, &gts);
            pre_hit += h as f64;
            pre_tot += t as f64;
        }
    }
    times.sort_by(f64::total_cmp);
    println!(
        "lsdetect on {} York Urban images: {:.0} segments/image, GT-length recall {:.1}%, detected length near GT {:.1}%, median {:.2} ms/image (640x480, incl. grey conversion)",
        gt.images.len(),
        count as f64 / gt.images.len() as f64,
        100.0 * rec_hit / rec_tot,
        100.0 * pre_hit / pre_tot,
        times[times.len() / 2]
    );
    Ok(())
}
