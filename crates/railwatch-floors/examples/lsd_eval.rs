//! Line segments on the York Urban DB against its hand-labelled segments, by the
//! crate's detector and by the `lsdetect` crate it replaced (run on the same
//! prepared working copy, alternately per image, so that the times share the load).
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
use railwatch_floors::segments::{
    detect_gray, downscale, lsd_working_copy, stretch_contrast, to_gray, Segment, SegmentParams,
};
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

/// Totals of one detector over the images.
#[derive(Default)]
struct Tally {
    rec_hit: f64,
    rec_tot: f64,
    pre_hit: f64,
    pre_tot: f64,
    count: usize,
    times: Vec<f64>,
}

impl Tally {
    fn add(&mut self, segs: &[Segment], gts: &[Segment], ms: f64) {
        self.times.push(ms);
        self.count += segs.len();
        for g in gts {
            let (h, t) = covered(g.p, g.q, segs);
            self.rec_hit += h as f64;
            self.rec_tot += t as f64;
        }
        for s in segs {
            let (h, t) = covered(s.p, s.q, gts);
            self.pre_hit += h as f64;
            self.pre_tot += t as f64;
        }
    }

    fn report(&mut self, name: &str, n: usize) {
        self.times.sort_by(f64::total_cmp);
        println!(
            "{name} on {n} York Urban images: {:.0} segments/image, GT-length recall {:.1}%, detected length near GT {:.1}%, median {:.2} ms/image (LSD on the prepared 640x480 grey copy)",
            self.count as f64 / n as f64,
            100.0 * self.rec_hit / self.rec_tot,
            100.0 * self.pre_hit / self.pre_tot,
            self.times[self.times.len() / 2]
        );
    }
}

/// `lsdetect` on the same working copy as [`detect_gray`], mapped the same way.
fn lsdetect_segments(
    gray: &image::GrayImage,
    params: &SegmentParams,
) -> Result<Vec<Segment>, Box<dyn std::error::Error>> {
    let (work, back) = lsd_working_copy(gray, params)?;
    let work = work.as_ref().unwrap_or(gray);
    let raw = lsdetect::detect(
        work.as_raw(),
        work.width() as usize,
        work.height() as usize,
        1.0,
    )?;
    let min_len = params.min_length_frac * gray.width().max(gray.height()) as f32;
    let map = |v: f64| (v as f32 + 0.5) * back;
    Ok(raw
        .iter()
        .map(|s| {
            Segment::new(
                Point::new(map(s.x1), map(s.y1)),
                Point::new(map(s.x2), map(s.y2)),
                s.width as f32 * back,
                s.log_nfa as f32,
            )
        })
        .filter(|s| s.length() >= min_len)
        .collect())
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
    let (mut ours, mut theirs) = (Tally::default(), Tally::default());
    let mut same = 0usize;
    for img in &gt.images {
        let rgb = load_rgb(
            &dir.join("images").join(&img.file),
            &DecodeLimits::default(),
        )?;
        let (gray, _) = downscale(to_gray(&rgb), params.max_side)?;
        let gray = stretch_contrast(gray, params.stretch_clip_frac);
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
        let t0 = Instant::now();
        let a = detect_gray(&gray, &params)?;
        let ta = t0.elapsed().as_secs_f64() * 1e3;
        let t0 = Instant::now();
        let b = lsdetect_segments(&gray, &params)?;
        let tb = t0.elapsed().as_secs_f64() * 1e3;
        same += usize::from(a.len() == b.len());
        ours.add(&a, &gts, ta);
        theirs.add(&b, &gts, tb);
    }
    let n = gt.images.len();
    ours.report("railwatch-floors LSD", n);
    theirs.report("lsdetect 0.4       ", n);
    println!("images with the same number of segments from both: {same}/{n}");
    Ok(())
}
