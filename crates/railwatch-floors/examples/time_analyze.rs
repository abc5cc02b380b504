//! Times [`analyze`] on one image: `time_analyze IMAGE [N] [WxH]` runs it N times
//! (default 50), optionally on a copy resized to WxH, and prints the per-call
//! median wall time. Run under `perf stat -e task-clock` for CPU time on a busy
//! machine.

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_floors::{analyze, FloorParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: time_analyze IMAGE [N] [WxH]")?;
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(50);
    let mut img = load_rgb(std::path::Path::new(&path), &DecodeLimits::default())?;
    if let Some((w, h)) = args.next().and_then(|s| {
        let (a, b) = s.split_once('x')?;
        Some((a.parse().ok()?, b.parse().ok()?))
    }) {
        img = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
    }
    let params: FloorParams = std::env::var("FLOOR_PARAMS")
        .ok()
        .and_then(|j| serde_json::from_str(&j).ok())
        .unwrap_or_default();
    let mut ms = Vec::with_capacity(n);
    let mut floors = 0;
    for _ in 0..n {
        let t0 = std::time::Instant::now();
        let a = analyze(&img, &params, None)?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        floors = a.floors.len();
    }
    ms.sort_by(f64::total_cmp);
    println!(
        "{}x{}: {n} runs, median {:.2} ms, fastest {:.2} ms ({floors} floors)",
        img.width(),
        img.height(),
        ms[n / 2],
        ms[0]
    );
    Ok(())
}
