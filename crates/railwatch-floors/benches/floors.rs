//! Speed of segments + vanishing points + floors (`cargo bench -p railwatch-floors`).
//!
//! Uses a York Urban image (640x480) and a drone frame upscaled to 3840x2160 from
//! the shared data when present, else procedural facades of those sizes.

use image::{Rgb, RgbImage};
use railwatch_floors::yud::locate_shared_data;
use railwatch_floors::{analyze, FloorParams};

fn main() {
    divan::main();
}

/// A procedural facade: floor bands converging to a VP, posts, noise-free.
fn procedural(w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(w, h, Rgb([150, 150, 160]));
    let vp = (3.0 * w as f32, 0.45 * h as f32);
    for k in 1..8 {
        let y0 = k as f32 * h as f32 / 8.0;
        for x in 0..w {
            let t = x as f32 / vp.0;
            let y = y0 + (vp.1 - y0) * t;
            let th = (0.012 * h as f32).max(2.0) as i32;
            for dy in 0..th {
                let yy = y as i32 + dy;
                if yy >= 0 && (yy as u32) < h {
                    img.put_pixel(x, yy as u32, Rgb([60, 60, 60]));
                }
            }
        }
    }
    img
}

fn load(rel: &[&str], w: u32, h: u32) -> RgbImage {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    if let Some(dir) = locate_shared_data(here) {
        let mut p = dir;
        for r in rel {
            p = p.join(r);
        }
        if let Ok(img) = image::open(&p) {
            let img = img.to_rgb8();
            return if img.dimensions() == (w, h) {
                img
            } else {
                image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle)
            };
        }
    }
    eprintln!("shared data absent: benchmarking a procedural {w}x{h} facade");
    procedural(w, h)
}

#[divan::bench(sample_count = 30)]
fn analyze_640x480(b: divan::Bencher) {
    let img = load(&["yud", "images", "P1020171.jpg"], 640, 480);
    let params = FloorParams::default();
    b.bench(|| analyze(divan::black_box(&img), &params, Some(674.9)));
}

#[divan::bench(sample_count = 10)]
fn analyze_3840x2160(b: divan::Bencher) {
    let img = load(
        &["drone-facade", "images", "001_new_bakul3_001_000100.jpg"],
        3840,
        2160,
    );
    let params = FloorParams::default();
    b.bench(|| analyze(divan::black_box(&img), &params, None));
}

/// Baseline in the same run: the grey conversion alone (the machine is shared and
/// noisy; ratios to this are more stable than absolute times).
/// [`FloorParams`] with the full-resolution refinement off (the stage's cost).
fn no_refine() -> FloorParams {
    let mut p = FloorParams::default();
    p.floors.refine.search_px = 0.0;
    p
}

#[divan::bench(sample_count = 30)]
fn analyze_640x480_no_refine(b: divan::Bencher) {
    let img = load(&["yud", "images", "P1020171.jpg"], 640, 480);
    let params = no_refine();
    b.bench(|| analyze(divan::black_box(&img), &params, Some(674.9)));
}

#[divan::bench(sample_count = 10)]
fn analyze_3840x2160_no_refine(b: divan::Bencher) {
    let img = load(
        &["drone-facade", "images", "001_new_bakul3_001_000100.jpg"],
        3840,
        2160,
    );
    let params = no_refine();
    b.bench(|| analyze(divan::black_box(&img), &params, None));
}

#[divan::bench(sample_count = 30)]
fn baseline_gray_640x480(b: divan::Bencher) {
    let img = load(&["yud", "images", "P1020171.jpg"], 640, 480);
    b.bench(|| image::imageops::grayscale(divan::black_box(&img)));
}

/// Baseline for the 4K frame (see [`baseline_gray_640x480`]).
#[divan::bench(sample_count = 10)]
fn baseline_gray_3840x2160(b: divan::Bencher) {
    let img = load(
        &["drone-facade", "images", "001_new_bakul3_001_000100.jpg"],
        3840,
        2160,
    );
    b.bench(|| image::imageops::grayscale(divan::black_box(&img)));
}

/// The segment stage alone on the 640x480 image (LSD and its input preparation).
#[divan::bench(sample_count = 30)]
fn segments_640x480(b: divan::Bencher) {
    let img = load(&["yud", "images", "P1020171.jpg"], 640, 480);
    let params = FloorParams::default();
    b.bench(|| railwatch_floors::detect_segments(divan::black_box(&img), &params.segments));
}

/// The vanishing-point stage alone on the 640x480 image's segments.
#[divan::bench(sample_count = 30)]
fn vps_640x480(b: divan::Bencher) {
    let img = load(&["yud", "images", "P1020171.jpg"], 640, 480);
    let params = FloorParams::default();
    let segs = railwatch_floors::detect_segments(&img, &params.segments).unwrap_or_default();
    let cam = railwatch_floors::Camera::for_image(640, 480, Some(674.9));
    b.bench(|| {
        let mut s = segs.clone();
        railwatch_floors::estimate_vps(divan::black_box(&mut s), &cam, &params.vp)
    });
}
