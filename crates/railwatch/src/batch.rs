//! Inspecting a batch of inputs and writing the results.
//!
//! [`run`] takes the [`Input`]s of a `railwatch detect` call, runs the
//! [`Pipeline`] on every image and video keyframe (images in parallel), and
//! writes into the output folder, each file atomically:
//!
//! - `annotated/` — every image with its posts, removed posts, floors and hazards drawn;
//! - `detections.json` — the kept posts as a COCO results list;
//! - `inspection.json` — everything per image plus a summary;
//! - `report.html` — see [`crate::reporting`].
//!
//! A bad input is recorded as a [`Failure`] and the batch goes on. Images are
//! dropped as soon as they are annotated, so memory stays flat however many
//! images there are. Setting the `cancel` flag (Ctrl-C) stops before the next
//! image; what was finished is still written.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use image::RgbImage;
use rayon::prelude::*;
use serde::Serialize;

use railwatch_core::image_io::{self, DecodeLimits};
use railwatch_core::{fsutil, Inspection, Progress};
use railwatch_data::results::CocoResult;
use railwatch_report::ReportBuilder;

use crate::inputs::{Failure, Input};
use crate::pipeline::Pipeline;

/// How to run a batch.
#[derive(Debug, Clone)]
pub struct BatchOptions {
    /// Output folder (must exist).
    pub out_dir: PathBuf,
    /// Write annotated images, thumbnails and hazard close-ups for the HTML report.
    pub annotate: bool,
    /// Video sampling.
    pub keyframes: railwatch_video::KeyframeConfig,
    /// Decoder limits for images.
    pub limits: DecodeLimits,
}

impl BatchOptions {
    pub fn new(out_dir: PathBuf) -> Self {
        Self {
            out_dir,
            annotate: true,
            keyframes: railwatch_video::KeyframeConfig::default(),
            limits: DecodeLimits::default(),
        }
    }
}

/// One inspected image and where its annotated copy went.
#[derive(Debug, Clone, Serialize)]
pub struct InspectedImage {
    #[serde(flatten)]
    pub inspection: Inspection,
    /// Annotated image, relative to the output folder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub annotated: Option<String>,
}

/// Totals over a batch.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    pub images: usize,
    pub posts: usize,
    pub missing_posts: usize,
    pub unprotected_edges: usize,
    pub floors: usize,
    pub failed_inputs: usize,
    /// Mean wall-clock milliseconds per inspected image (decode to annotated file).
    pub ms_per_image: f64,
}

/// What a batch produced.
#[derive(Debug, Default, Serialize)]
pub struct BatchResult {
    pub images: Vec<InspectedImage>,
    pub summary: Summary,
    pub failures: Vec<Failure>,
    /// True when the batch was stopped early by the cancel flag.
    pub cancelled: bool,
    /// Things the reader should know that are not failures (a video's unknown duration, ...).
    pub notes: Vec<String>,
}

impl BatchResult {
    /// The kept posts as a COCO results list.
    pub fn coco_results(&self) -> Vec<CocoResult> {
        let mut out = Vec::new();
        for (i, img) in self.images.iter().enumerate() {
            let id = img.inspection.image_id.unwrap_or(i as u64 + 1);
            for d in &img.inspection.detections {
                out.push(CocoResult {
                    image_id: id,
                    category_id: 1,
                    bbox: d.bbox,
                    score: d.score,
                });
            }
        }
        out
    }
}

/// Inspects every input; see the module documentation.
///
/// Returns the results and, when `opts.annotate`, the report under construction
/// (annotated images, thumbnails and hazard close-ups already written) for
/// [`crate::reporting::finish`] to complete.
pub fn run(
    pipeline: &Pipeline<'_>,
    inputs: &[Input],
    opts: &BatchOptions,
    progress: &dyn Progress,
    cancel: &AtomicBool,
) -> (BatchResult, Option<ReportBuilder>) {
    let started = std::time::Instant::now();
    let failures = Mutex::new(Vec::new());
    let images: Vec<&Input> = inputs
        .iter()
        .filter(|i| matches!(i, Input::Image { .. }))
        .collect();
    let mut notes = Vec::new();
    let builder = opts.annotate.then(|| {
        Mutex::new(ReportBuilder::new(
            &opts.out_dir,
            "Guardrail inspection",
            &crate::reporting::now_utc(),
        ))
    });
    let builder_ref = builder.as_ref();
    progress.start("inspecting images", images.len() as u64);
    let mut done: Vec<(usize, InspectedImage)> = images
        .par_iter()
        .enumerate()
        .filter_map(|(i, input)| {
            if cancel.load(Ordering::Relaxed) {
                return None;
            }
            let Input::Image { path, image_id } = input else {
                return None;
            };
            let r = image_io::load_rgb(path, &opts.limits)
                .map_err(|e| e.to_string())
                .and_then(|img| {
                    let mut insp = pipeline.inspect(&img);
                    insp.image_id = *image_id;
                    insp.file = path.display().to_string();
                    finish_image(&img, insp, builder_ref)
                });
            progress.inc(1);
            match r {
                Ok(x) => Some((i, x)),
                Err(e) => {
                    if let Ok(mut f) = failures.lock() {
                        f.push(Failure::new(path, e));
                    }
                    None
                }
            }
        })
        .collect();
    progress.finish();
    done.sort_by_key(|(i, _)| *i);
    let mut out: Vec<InspectedImage> = done.into_iter().map(|(_, x)| x).collect();
    let mut failures = failures.into_inner().unwrap_or_default();

    for input in inputs {
        let Input::Video { path } = input else {
            continue;
        };
        if cancel.load(Ordering::Relaxed) {
            break;
        }
        progress.start("inspecting video", 0);
        let mut frames = Vec::new();
        let r = railwatch_video::for_each_keyframe_with_progress(
            path,
            &opts.keyframes,
            progress,
            |kf| {
                if cancel.load(Ordering::Relaxed) {
                    return Err(Cancelled);
                }
                let mut insp = pipeline.inspect(&kf.image);
                insp.file = format!("{}#frame={}", path.display(), kf.index);
                insp.frame = Some(kf.index);
                insp.time_s = Some(kf.time_s);
                match finish_image(&kf.image, insp, builder_ref) {
                    Ok(x) => frames.push(x),
                    Err(e) => failures.push(Failure::new(path, format!("frame {}: {e}", kf.index))),
                }
                Ok(())
            },
        );
        progress.finish();
        match r {
            Ok(summary) => {
                for w in &summary.warnings {
                    tracing::warn!("{}: {w}", path.display());
                    notes.push(format!("{}: {w}", path.display()));
                }
                if let Some(why) = summary.stopped_early {
                    failures.push(Failure::new(
                        path,
                        format!(
                            "video read only partly ({} keyframes kept): {why}",
                            frames.len()
                        ),
                    ));
                }
            }
            Err(_) if cancel.load(Ordering::Relaxed) => {}
            Err(e) => failures.push(Failure::new(path, e)),
        }
        out.extend(frames);
    }

    // Number images that have no COCO id after those that do, so ids are unique.
    let mut next_id = out
        .iter()
        .filter_map(|x| x.inspection.image_id)
        .max()
        .unwrap_or(0)
        + 1;
    for x in &mut out {
        if x.inspection.image_id.is_none() {
            x.inspection.image_id = Some(next_id);
            next_id += 1;
        }
    }
    let n = out.len();
    let summary = Summary {
        images: n,
        posts: out.iter().map(|x| x.inspection.detections.len()).sum(),
        missing_posts: out.iter().map(|x| x.inspection.missing_posts.len()).sum(),
        unprotected_edges: out
            .iter()
            .map(|x| x.inspection.unprotected_edges.len())
            .sum(),
        floors: out.iter().map(|x| x.inspection.floors.len()).sum(),
        failed_inputs: failures.len(),
        ms_per_image: if n > 0 {
            started.elapsed().as_secs_f64() * 1000.0 / n as f64
        } else {
            0.0
        },
    };
    let result = BatchResult {
        images: out,
        summary,
        failures,
        cancelled: cancel.load(Ordering::Relaxed),
        notes,
    };
    let builder = builder.map(|b| b.into_inner().unwrap_or_else(|p| p.into_inner()));
    (result, builder)
}

/// The error a keyframe callback returns to stop decoding when the batch is cancelled.
#[derive(Debug, thiserror::Error)]
#[error("cancelled")]
struct Cancelled;

fn finish_image(
    img: &RgbImage,
    insp: Inspection,
    builder: Option<&Mutex<ReportBuilder>>,
) -> Result<InspectedImage, String> {
    let Some(b) = builder else {
        return Ok(InspectedImage {
            inspection: insp,
            annotated: None,
        });
    };
    let mut guard = b
        .lock()
        .map_err(|_| "report writer failed earlier".to_string())?;
    let entry = guard
        .add_image(&insp, img, None)
        .map_err(|e| e.to_string())?;
    let annotated = Some(entry.annotated.clone());
    Ok(InspectedImage {
        inspection: insp,
        annotated,
    })
}

/// Writes a JPEG atomically.
pub fn write_jpeg(path: &Path, img: &RgbImage, quality: u8) -> Result<(), fsutil::WriteError> {
    let mut buf = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality);
    img.write_with_encoder(enc)
        .map_err(|e| fsutil::WriteError {
            path: path.to_path_buf(),
            source: std::io::Error::other(e),
        })?;
    fsutil::write_atomic(path, &buf)
}

/// Writes `detections.json` and `inspection.json` into the output folder.
pub fn write_results(out_dir: &Path, result: &BatchResult) -> Result<(), fsutil::WriteError> {
    fsutil::write_json_atomic(&out_dir.join("detections.json"), &result.coco_results())?;
    fsutil::write_json_atomic(&out_dir.join("inspection.json"), result)
}
