//! Vanishing-point accuracy on the York Urban DB (scoring of /work/shared/data/README.md).
//!
//! `cargo run --release -p railwatch-floors --example yud_eval -- /work/shared/data/yud [test|train|all]`
//!
//! For each image: the error of the first estimated horizontal VP against the nearer
//! ground-truth horizontal direction, and the best of the first two horizontal VPs,
//! plus the vertical; then medians/means over the split.

use std::path::PathBuf;
use std::time::Instant;

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_floors::vp::{estimate_vps, Camera, VpKind};
use railwatch_floors::yud::{angular_error_deg, YudGroundTruth};
use railwatch_floors::{detect_segments, FloorParams};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(
        args.next()
            .unwrap_or_else(|| "/work/shared/data/yud".into()),
    );
    let split = args.next().unwrap_or_else(|| "test".into());
    let verbose = std::env::var_os("VERBOSE").is_some();
    let gt = YudGroundTruth::load(&dir)?;
    let cam = Camera {
        focal_px: gt.camera.focal_px,
        principal_point: gt.camera.principal_point,
    };
    // Optional overrides for tuning on the train split, e.g. FLOOR_PARAMS='{"vp": {"hypotheses": 100}}'.
    let params: FloorParams = std::env::var("FLOOR_PARAMS")
        .ok()
        .and_then(|j| serde_json::from_str(&j).ok())
        .unwrap_or_default();
    let (mut first, mut best2, mut vert, mut times) = (vec![], vec![], vec![], vec![]);
    for img in gt
        .images
        .iter()
        .filter(|i| split == "all" || i.split == split)
    {
        let rgb = load_rgb(
            &dir.join("images").join(&img.file),
            &DecodeLimits::default(),
        )?;
        let t0 = Instant::now();
        let mut segs = detect_segments(&rgb, &params.segments)?;
        let vps = estimate_vps(&mut segs, &cam, &params.vp);
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        let Some(gv) = YudGroundTruth::vertical_index(img) else {
            continue;
        };
        let gh: Vec<[f64; 3]> = (0..img.vp_directions_camera.len())
            .filter(|&k| k != gv)
            .filter_map(|k| img.direction(k, &gt.camera))
            .collect();
        let herr = |h: [f64; 3]| {
            gh.iter()
                .map(|d| angular_error_deg(h, *d, &gt.camera))
                .fold(90.0, f64::min)
        };
        let hs: Vec<f64> = vps
            .iter()
            .filter(|v| v.kind == VpKind::Horizontal)
            .map(|v| herr(v.vp.h))
            .collect();
        let e1 = hs.first().copied().unwrap_or(90.0);
        let e2 = hs.iter().take(2).copied().fold(90.0, f64::min);
        let ev = vps
            .iter()
            .find(|v| v.kind == VpKind::Vertical)
            .map_or(90.0, |v| {
                img.direction(gv, &gt.camera)
                    .map_or(90.0, |d| angular_error_deg(v.vp.h, d, &gt.camera))
            });
        if verbose {
            println!(
                "{:<16} segs {:>4} vps {} first {:>6.2} best2 {:>6.2} vert {:>6.2}",
                img.file,
                segs.len(),
                vps.len(),
                e1,
                e2,
                ev
            );
        }
        first.push(e1);
        best2.push(e2);
        vert.push(ev);
    }
    let n = first.len();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let within = |v: &[f64], t: f64| {
        100.0 * v.iter().filter(|&&e| e <= t).count() as f64 / v.len().max(1) as f64
    };
    println!(
        "York Urban {split} split, {n} images, focal {:.1}",
        cam.focal_px
    );
    println!("| VP | median err (deg) | mean err (deg) | <= 2 deg | <= 5 deg |");
    println!("| --- | --- | --- | --- | --- |");
    for (name, v) in [
        ("first horizontal", &mut first),
        ("best of first two horizontal", &mut best2),
        ("vertical", &mut vert),
    ] {
        let m = mean(v);
        let (w2, w5) = (within(v, 2.0), within(v, 5.0));
        println!(
            "| {name} | {:.2} | {:.2} | {:.0}% | {:.0}% |",
            median(v),
            m,
            w2,
            w5
        );
    }
    println!(
        "segments + VPs per image: median {:.1} ms",
        median(&mut times)
    );
    Ok(())
}
