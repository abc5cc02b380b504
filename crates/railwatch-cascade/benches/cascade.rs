//! Speed of the cascade detector on a 1080p image, on one core.
//!
//! The cascade is read from the JSON model named by `RAILWATCH_CASCADE_MODEL`
//! (e.g. written by `examples/cascade_eval.rs --model`), or else trained in the
//! setup on small procedural scenes. The image is procedural: a textured
//! facade with dark posts on bright rails, or the image named by
//! `RAILWATCH_BENCH_IMAGE`.
//!
//! `cargo bench -p railwatch-cascade --bench cascade`

use std::sync::OnceLock;

use image::{Rgb, RgbImage};
use railwatch_cascade::{train_cascade, CascadeDetector, CascadeTrainConfig, StageLoopConfig};
use railwatch_core::rng::SplitMix64;
use railwatch_core::{BBox, LabelledImage, NoProgress};
use railwatch_detect::pyramid::FeaturePyramid;
use railwatch_detect::Detector;

fn main() {
    divan::main();
}

/// A textured scene with posts `post_h` tall along rails every `row_gap` pixels.
fn scene(w: u32, h: u32, post_h: u32, row_gap: u32, seed: u64) -> LabelledImage {
    let mut rng = SplitMix64::new(seed);
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let v = ((x.wrapping_mul(73) ^ y.wrapping_mul(151)) % 60) as u8;
        let band = if (y / 37) % 3 == 0 { 30 } else { 0 };
        Rgb([120 + v + band, 118 + v, 110 + v / 2])
    });
    let mut posts = Vec::new();
    let mut y0 = 20;
    while y0 + post_h + 4 < h {
        let mut x = 10 + rng.below(20) as u32;
        let pw = (post_h / 5).max(3);
        while x + pw + 4 < w {
            for yy in y0..y0 + post_h {
                for xx in x..x + pw {
                    img.put_pixel(xx, yy, Rgb([40, 35, 45]));
                }
            }
            posts.push(BBox::new(x as f32, y0 as f32, pw as f32, post_h as f32));
            x += 5 * post_h / 2 + rng.below(post_h as usize) as u32;
        }
        for xx in 0..w {
            img.put_pixel(xx, y0 + 3, Rgb([235, 230, 220]));
        }
        y0 += row_gap;
    }
    LabelledImage {
        image_id: seed,
        image: img,
        posts,
        ignored: vec![],
    }
}

fn detector() -> &'static CascadeDetector {
    static D: OnceLock<CascadeDetector> = OnceLock::new();
    D.get_or_init(|| {
        if let Ok(path) = std::env::var("RAILWATCH_CASCADE_MODEL") {
            let text = std::fs::read_to_string(&path).expect("read RAILWATCH_CASCADE_MODEL");
            return CascadeDetector::from_json(&text).expect("valid cascade model");
        }
        let train: Vec<LabelledImage> = (1..=4).map(|s| scene(640, 360, 40, 90, s)).collect();
        let cfg = CascadeTrainConfig {
            stages: StageLoopConfig {
                num_cascade_stages: 10,
                ..StageLoopConfig::default()
            },
            ..CascadeTrainConfig::default()
        };
        train_cascade(&train, &cfg, &NoProgress)
            .expect("training")
            .0
    })
}

fn one_core<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    static POOL: OnceLock<rayon::ThreadPool> = OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("thread pool")
    })
    .install(f)
}

/// The procedural 1080p scene, or the image named by `RAILWATCH_BENCH_IMAGE`
/// (a real or `railwatch synth` frame: its windows pass the first stages at
/// other rates than the procedural scene's).
fn image_1080p() -> RgbImage {
    match std::env::var("RAILWATCH_BENCH_IMAGE") {
        Ok(path) => image::open(&path)
            .expect("read RAILWATCH_BENCH_IMAGE")
            .to_rgb8(),
        Err(_) => scene(1920, 1080, 40, 150, 77).image,
    }
}

/// The detector stage alone: every window of a prebuilt pyramid through the cascade, then NMS.
#[divan::bench(sample_count = 20)]
fn cascade_on_pyramid_1080p(b: divan::Bencher) {
    let det = detector();
    let img = image_1080p();
    let pyr = one_core(|| FeaturePyramid::build(&img, det.hog(), det.pyramid_config()));
    b.bench(|| one_core(|| det.detect_pyramid(&img, divan::black_box(&pyr))));
}

/// Pyramid (HOG at every scale) plus cascade plus NMS.
#[divan::bench(sample_count = 10)]
fn detect_1080p_with_pyramid(b: divan::Bencher) {
    let det = detector();
    let img = image_1080p();
    b.bench(|| one_core(|| det.detect(divan::black_box(&img))));
}
