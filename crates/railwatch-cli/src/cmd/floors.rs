//! `railwatch floors`: vanishing points and floor lines of images, as JSON or annotated images.

use railwatch::core::image_io::{self, DecodeLimits};
use railwatch::core::Progress;
use railwatch::floors::{self, FloorParams};
use rayon::prelude::*;

use crate::args::FloorsArgs;
use crate::progress::Bars;
use crate::{usage, Outcome};

pub fn run(a: FloorsArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    if let Some(f) = a.focal_px {
        if !(f > 0.0 && f.is_finite()) {
            usage!("--focal-px must be positive, got {f}");
        }
    }
    if let Some(out) = &a.out {
        super::check_out_dir(out, &a.images, true)?;
    }
    let params = FloorParams::default();
    let limits = DecodeLimits::default();
    bars.start("finding floors", a.images.len() as u64);
    let results: Vec<Result<serde_json::Value, String>> = a
        .images
        .par_iter()
        .map(|path| {
            let r = (|| {
                let img = image_io::load_rgb(path, &limits).map_err(|e| e.to_string())?;
                let an = floors::analyze(&img, &params, a.focal_px).map_err(|e| e.to_string())?;
                if let Some(out) = &a.out {
                    let drawn = railwatch::report::annotate::draw_floor_analysis(
                        &img,
                        &an.segments.iter().map(|s| (s.p, s.q, s.vp)).collect::<Vec<_>>(),
                        &an.floors,
                    );
                    let name = path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "image".into());
                    railwatch::batch::write_jpeg(&out.join(format!("{name}_floors.jpg")), &drawn, 90)
                        .map_err(|e| e.to_string())?;
                }
                Ok(serde_json::json!({
                    "file": path.display().to_string(),
                    "width": img.width(),
                    "height": img.height(),
                    "vanishing_points": an.vanishing_points.iter().map(|v| v.vp.h).collect::<Vec<_>>(),
                    "vanishing_point_support": an.vanishing_points.iter().map(|v| v.vp.support).collect::<Vec<_>>(),
                    "floors": an.floors,
                    "segments": an.segments.len(),
                }))
            })();
            bars.inc(1);
            r.map_err(|e: String| {
                let name = path.display().to_string();
                if e.starts_with(&name) {
                    e
                } else {
                    format!("{name}: {e}")
                }
            })
        })
        .collect();
    bars.finish();
    let mut entries = Vec::new();
    let mut failed = Vec::new();
    for r in results {
        match r {
            Ok(v) => entries.push(v),
            Err(e) => failed.push(e),
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&entries)?);
    } else {
        for e in &entries {
            println!(
                "{}: {} vanishing points, {} floor lines",
                e["file"].as_str().unwrap_or("?"),
                e["vanishing_points"].as_array().map_or(0, |v| v.len()),
                e["floors"].as_array().map_or(0, |v| v.len())
            );
        }
    }
    super::report_failures(&failed)
}
