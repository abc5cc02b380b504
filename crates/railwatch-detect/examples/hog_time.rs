//! Quick one-shot HOG timing (best of N) for profiling; the benches are the reference.
//! `RAYON_NUM_THREADS=1 cargo run --release -p railwatch-detect --example hog_time [N] [WIDTH CELL]`
//! (`WIDTH CELL`, e.g. `3840 4`, times only that 16:9 size and cell side).
//! Prints the best wall time and, on Linux, the best process CPU time, which
//! other processes on a loaded machine disturb less. With `FHOG=1` each size
//! and cell is also timed with Felzenszwalb features (18 signed bins, 3-cell
//! blocks), right after the default Dalal-Triggs grid.
use image::{Rgb, RgbImage};
use railwatch_detect::hog::{HogFeatures, HogGrid, HogParams};
use std::time::Instant;

#[path = "../benches/support/cpu_time.rs"]
mod cpu_time;

/// CPU time of the whole process in seconds (Linux), `None` elsewhere.
fn process_cpu_seconds() -> Option<f64> {
    cpu_time::cpu_seconds(cpu_time::Clock::Process)
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    let args: Vec<usize> = std::env::args()
        .skip(2)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (sizes, cells) = match args[..] {
        [w, c, ..] => (vec![(w as u32, (w * 9 / 16) as u32)], vec![c]),
        _ => (vec![(1920u32, 1080u32), (3840, 2160)], vec![8usize, 4]),
    };
    for (w, h) in sizes {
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
        let fhog = std::env::var("FHOG").is_ok_and(|v| v == "1");
        let kinds: Vec<HogParams> = cells
            .iter()
            .flat_map(|&cell| {
                let dt = HogParams {
                    cell,
                    ..HogParams::default()
                };
                let f = HogParams::felzenszwalb(cell);
                if fhog {
                    vec![dt, f]
                } else {
                    vec![dt]
                }
            })
            .collect();
        for p in kinds {
            let cell = p.cell;
            let (mut best, mut best_cpu) = (f64::MAX, f64::MAX);
            for _ in 0..n {
                let c0 = process_cpu_seconds();
                let t = Instant::now();
                let g = HogGrid::compute(&img, &p);
                std::hint::black_box(&g);
                best = best.min(t.elapsed().as_secs_f64());
                if let (Some(a), Some(b)) = (c0, process_cpu_seconds()) {
                    best_cpu = best_cpu.min(b - a);
                }
            }
            let name = match p.features {
                HogFeatures::DalalTriggs => "",
                HogFeatures::Felzenszwalb => " felzenszwalb",
            };
            print!("{w}x{h} cell {cell}{name}: best {:.1} ms", best * 1e3);
            if best_cpu < f64::MAX {
                print!(" (cpu {:.1} ms)", best_cpu * 1e3);
            }
            println!();
        }
    }
}
