//! HOG grid and pyramid speed at 1080p and 4K on procedural images.
//! Run: `cargo bench -p railwatch-detect --bench hog`.
//! One-core figures: `RAYON_NUM_THREADS=1 cargo bench -p railwatch-detect --bench hog`.

use image::{Rgb, RgbImage};
use railwatch_detect::hog::{HogGrid, HogParams};
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig};

fn main() {
    divan::main();
}

/// A textured test frame: smooth gradients, noise and thin vertical bars.
fn frame(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let n = x
            .wrapping_mul(2_654_435_761)
            .wrapping_add(y.wrapping_mul(40_503))
            .rotate_left(11)
            .wrapping_mul(2_246_822_519)
            >> 27;
        let bar = (x % 97) < 6 && (y % 300) < 80;
        let base = if bar {
            40
        } else {
            120 + ((x / 7 + y / 5) % 60)
        };
        Rgb([(base + n) as u8, (base / 2 + n) as u8, (base + 2 * n) as u8])
    })
}

#[divan::bench(args = [(1920, 1080, 8), (1920, 1080, 4), (3840, 2160, 8), (3840, 2160, 4)])]
fn hog_grid(bencher: divan::Bencher, (w, h, cell): (u32, u32, usize)) {
    let img = frame(w, h);
    let p = HogParams {
        cell,
        ..HogParams::default()
    };
    bencher.bench(|| HogGrid::compute(divan::black_box(&img), &p));
}

#[divan::bench]
fn pyramid_1080p_cell4(bencher: divan::Bencher) {
    let img = frame(1920, 1080);
    let p = HogParams {
        cell: 4,
        ..HogParams::default()
    };
    let c = PyramidConfig {
        min_scale: 0.2,
        max_scale: 1.0,
        scales_per_octave: 3,
        approx_levels: 0,
        frame_min_scale_px: None,
    };
    bencher.bench(|| FeaturePyramid::build(divan::black_box(&img), &p, &c));
}
