//! Times the parts of [`railwatch_floors::analyze`] on one image:
//! `time_parts IMAGE [N] [WxH] [FOCAL]` runs each part N times (default 50) in
//! turn, interleaved (part 1, part 2, ..., part 1, ...), and prints per-part
//! medians in milliseconds, so that all parts see the same machine load.
//!
//! Parts: grey conversion + contrast stretch, the Gaussian sub-sampling, LSD
//! itself (the `lsdetect` call on the sub-sampled copy), the whole segment stage,
//! the vanishing points, the floors (merging, contrast, refinement) and the whole
//! analysis.

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_floors::segments::{downscale, stretch_contrast, to_gray};
use railwatch_floors::{
    analyze, detect_segments, estimate_vps, find_floors_in_image, Camera, FloorParams, VpKind,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: time_parts IMAGE [N] [WxH] [FOCAL]")?;
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(50);
    let mut img = load_rgb(std::path::Path::new(&path), &DecodeLimits::default())?;
    if let Some((w, h)) = args.next().and_then(|s| {
        let (a, b) = s.split_once('x')?;
        Some((a.parse().ok()?, b.parse().ok()?))
    }) {
        if (w, h) != img.dimensions() {
            img = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
        }
    }
    let focal: Option<f32> = args.next().and_then(|a| a.parse().ok());
    let params: FloorParams = std::env::var("FLOOR_PARAMS")
        .ok()
        .and_then(|j| serde_json::from_str(&j).ok())
        .unwrap_or_default();
    let cam = Camera::for_image(img.width(), img.height(), focal);
    let sp = &params.segments;
    let (gray, _) = downscale(to_gray(&img), sp.max_side)?;
    let gray = stretch_contrast(gray, sp.stretch_clip_frac);
    let segs = detect_segments(&img, sp)?;
    let mut assigned = segs.clone();
    let vps = estimate_vps(&mut assigned, &cam, &params.vp);
    let pts: Vec<_> = vps
        .iter()
        .map(|v| (v.vp, v.kind == VpKind::Horizontal))
        .collect();
    let names = [
        "gray+stretch",
        "segments (detect_gray)",
        "segments (whole stage)",
        "vanishing points",
        "floors (merge+refine)",
        "analyze (all)",
    ];
    let mut times = vec![Vec::with_capacity(n); names.len()];
    let mut sink = 0usize;
    for _ in 0..n {
        for (k, t) in times.iter_mut().enumerate() {
            let t0 = std::time::Instant::now();
            sink += match k {
                0 => {
                    let (g, _) = downscale(to_gray(&img), sp.max_side)?;
                    stretch_contrast(g, sp.stretch_clip_frac).width() as usize
                }
                1 => railwatch_floors::segments::detect_gray(&gray, sp)?.len(),
                2 => detect_segments(&img, sp)?.len(),
                3 => {
                    let mut s = segs.clone();
                    estimate_vps(&mut s, &cam, &params.vp).len()
                }
                4 => find_floors_in_image(&assigned, &pts, &img, &params.floors).len(),
                _ => analyze(&img, &params, focal)?.floors.len(),
            };
            t.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    println!(
        "{}x{}, {n} interleaved runs, {} segments, {} VPs (checksum {sink})",
        img.width(),
        img.height(),
        segs.len(),
        vps.len()
    );
    for (name, t) in names.iter().zip(&mut times) {
        t.sort_by(f64::total_cmp);
        println!(
            "{name:>24}: median {:7.3} ms, fastest {:7.3} ms",
            t[n / 2],
            t[0]
        );
    }
    Ok(())
}
