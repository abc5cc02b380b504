//! `railwatch bench`: per-stage timings of the real pipeline on real frames, and peak memory.
//!
//! [`run`] decodes each image, runs every detector of the model through the
//! whole pipeline a few times, and reports medians per stage next to the
//! JPEG decode of the same frame, the baseline measured in the same run (a
//! ratio survives a noisy shared machine better than milliseconds do). Peak
//! resident memory is read from `/proc/self/status` (`VmHWM`) after a
//! 3840x2160 frame has been inspected.
//!
//! Run it on one thread (`--threads 1`) to compare with single-core targets.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use railwatch_core::image_io::{self, DecodeLimits};
use railwatch_core::{DetectorKind, Progress, Stage};

use crate::model::{Model, ModelError};
use crate::pipeline::{Pipeline, PipelineOptions};

/// One line of the table.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub name: String,
    pub median_ms: f64,
    pub p90_ms: f64,
    /// `median_ms` divided by the median JPEG decode time of the same frames.
    pub x_decode: f64,
    pub samples: usize,
}

/// The benchmark's result.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub frame_size: (u32, u32),
    pub threads: usize,
    pub rows: Vec<BenchRow>,
    /// Peak resident memory (MiB) after inspecting a 3840x2160 frame, when measured.
    pub peak_rss_mib_4k: Option<f64>,
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Peak resident set size of this process in MiB (Linux), if it can be read.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Times the pipeline on `images` (`reps` passes each); see the module documentation.
///
/// # Errors
/// [`ModelError`] when the model has no detector at all.
pub fn run(
    model: &Model,
    model_path: &Path,
    images: &[PathBuf],
    reps: usize,
    with_4k: bool,
    progress: &dyn Progress,
) -> Result<BenchReport, ModelError> {
    let kinds: Vec<DetectorKind> = [DetectorKind::Cascade, DetectorKind::Svm]
        .into_iter()
        .filter(|k| model.detector(*k, model_path).is_ok())
        .collect();
    if kinds.is_empty() {
        return Err(model
            .detector(DetectorKind::Cascade, model_path)
            .err()
            .unwrap_or(ModelError::MissingDetector {
                path: model_path.to_path_buf(),
                kind: DetectorKind::Cascade,
            }));
    }
    let limits = DecodeLimits::default();
    let mut decode = Vec::new();
    // Per detector: detector, floors, spacing, total.
    let mut per: Vec<[Vec<f64>; 4]> = kinds.iter().map(|_| Default::default()).collect();
    let mut frame_size = (0, 0);
    progress.start("benchmarking", (images.len() * reps) as u64);
    for path in images {
        for _ in 0..reps {
            let t = Instant::now();
            let Ok(img) = image_io::load_rgb(path, &limits) else {
                continue;
            };
            decode.push(t.elapsed().as_secs_f64() * 1000.0);
            frame_size = img.dimensions();
            for (ki, k) in kinds.iter().enumerate() {
                let p = Pipeline::new(
                    model,
                    PipelineOptions {
                        detector: *k,
                        last_stage: Stage::Spacing,
                        ..Default::default()
                    },
                    model_path,
                )?;
                let (_, times) = p.inspect_timed(&img);
                per[ki][0].push(times.detector_ms);
                per[ki][1].push(times.floors_ms);
                per[ki][2].push(times.spacing_ms);
                per[ki][3].push(times.total_ms());
            }
            progress.inc(1);
        }
    }
    progress.finish();
    let base = quantile(&mut decode.clone(), 0.5).max(1e-9);
    let mut rows = vec![BenchRow {
        name: "JPEG decode (baseline)".into(),
        median_ms: base,
        p90_ms: quantile(&mut decode.clone(), 0.9),
        x_decode: 1.0,
        samples: decode.len(),
    }];
    for (ki, k) in kinds.iter().enumerate() {
        let names = [
            "detector stage",
            "floors stage",
            "spacing stage",
            "whole pipeline",
        ];
        for (si, name) in names.iter().enumerate() {
            let mut v = per[ki][si].clone();
            let med = quantile(&mut v, 0.5);
            rows.push(BenchRow {
                name: format!("{k}: {name}"),
                median_ms: med,
                p90_ms: quantile(&mut v, 0.9),
                x_decode: med / base,
                samples: v.len(),
            });
        }
    }
    let peak_rss_mib_4k = if with_4k {
        images
            .first()
            .and_then(|p| image_io::load_rgb(p, &limits).ok())
            .and_then(|img| {
                let big = image::imageops::resize(
                    &img,
                    3840,
                    2160,
                    image::imageops::FilterType::Triangle,
                );
                drop(img);
                for k in &kinds {
                    let p = Pipeline::new(
                        model,
                        PipelineOptions {
                            detector: *k,
                            ..Default::default()
                        },
                        model_path,
                    )
                    .ok()?;
                    let _ = p.inspect(&big);
                }
                peak_rss_mib()
            })
    } else {
        None
    };
    Ok(BenchReport {
        frame_size,
        threads: rayon::current_num_threads(),
        rows,
        peak_rss_mib_4k,
    })
}
