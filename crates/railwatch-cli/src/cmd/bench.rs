//! `railwatch bench`: per-stage medians of the real pipeline, as a table or JSON.

use railwatch::inputs::{self, Input};

use crate::args::BenchArgs;
use crate::progress::Bars;
use crate::{usage, Outcome};

pub fn run(a: BenchArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    if a.images == 0 || a.reps == 0 {
        usage!("--images and --reps must be at least 1");
    }
    let model = super::load_model(&a.model, a.min_post_px)?;
    let expanded = inputs::expand(&a.inputs, None);
    let paths: Vec<_> = expanded
        .inputs
        .iter()
        .filter_map(|i| match i {
            Input::Image { path, .. } => Some(path.clone()),
            Input::Video { .. } => None,
        })
        .take(a.images)
        .collect();
    if paths.is_empty() {
        usage!("no images to time among the inputs");
    }
    let report = railwatch::benchmark::run(&model, &a.model, &paths, a.reps, a.memory_4k, bars)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(Outcome::Ok);
    }
    println!(
        "{} frames of {}x{}, {} thread(s), {} passes; medians (p90) in ms and as a multiple of the frame's JPEG decode",
        paths.len(),
        report.frame_size.0,
        report.frame_size.1,
        report.threads,
        a.reps
    );
    println!("| stage | median ms | p90 ms | x JPEG decode |");
    println!("| --- | ---: | ---: | ---: |");
    for r in &report.rows {
        println!(
            "| {} | {:.1} | {:.1} | {:.2} |",
            r.name, r.median_ms, r.p90_ms, r.x_decode
        );
    }
    if let Some(m) = report.peak_rss_mib_4k {
        println!("peak resident memory after a 3840x2160 frame: {m:.0} MiB");
    }
    Ok(Outcome::Ok)
}
