//! Quick one-shot HOG timing (best of N) for profiling; the benches are the reference.
//! `RAYON_NUM_THREADS=1 cargo run --release -p railwatch-detect --example hog_time`
use image::{Rgb, RgbImage};
use railwatch_detect::hog::{HogGrid, HogParams};
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    for (w, h) in [(1920u32, 1080u32), (3840, 2160)] {
        let img = RgbImage::from_fn(w, h, |x, y| {
            let v = x
                .wrapping_mul(2_654_435_761)
                .wrapping_add(y.wrapping_mul(40_503))
                .rotate_left(11)
                .wrapping_mul(2_246_822_519)
                >> 27;
            Rgb([
                (120 + v + x % 60) as u8,
                (60 + v) as u8,
                (120 + 2 * v) as u8,
            ])
        });
        for cell in [8usize, 4] {
            let p = HogParams {
                cell,
                ..HogParams::default()
            };
            let mut best = f64::MAX;
            for _ in 0..n {
                let t = Instant::now();
                let g = HogGrid::compute(&img, &p);
                std::hint::black_box(&g);
                best = best.min(t.elapsed().as_secs_f64());
            }
            println!("{w}x{h} cell {cell}: best {:.1} ms", best * 1e3);
        }
    }
}
