//! The per-image pipeline: detector, floor filter, spacing selection, hazards.
//!
//! [`Pipeline::inspect`] takes one decoded image and returns its
//! [`Inspection`]: kept posts, posts each stage removed, floor lines,
//! vanishing points, missing posts and unprotected edges. Each stage is a plain
//! call into its crate on owned data; no stage reaches back into an earlier one.
//! The detector runs on a copy of the frame shrunk to the model's training
//! frame height when the frame is more than [`RESIZE_TOLERANCE`] times
//! taller ([`working_scale`]); its boxes are mapped back, and every later
//! stage works on the frame itself.
//!
//! This module reads no files and writes none: [`crate::batch`] does the I/O.

use std::borrow::Cow;
use std::path::Path;
use std::time::Instant;

use image::RgbImage;

use railwatch_core::{BBox, Detection, DetectorKind, Inspection, Removed, Stage};
use railwatch_detect::Detector;
use railwatch_floors::FloorAnalysis;

use crate::model::{Model, ModelError};

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineOptions {
    /// Which of the model's detectors proposes posts.
    pub detector: DetectorKind,
    /// The last stage to run.
    pub last_stage: Stage,
    /// Run the detector at this threshold instead of its operating one (lower
    /// reports more, weaker detections; higher fewer).
    pub score_threshold: Option<f32>,
    /// Focal length in pixels, when known.
    pub focal_px: Option<f32>,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        Self {
            detector: DetectorKind::Cascade,
            last_stage: Stage::Spacing,
            score_threshold: None,
            focal_px: None,
        }
    }
}

/// Wall-clock milliseconds of each stage of one [`Pipeline::inspect_timed`] call.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Pyramid, window scoring and NMS.
    pub detector_ms: f64,
    /// Segments, vanishing points, floor lines and the floor filter.
    pub floors_ms: f64,
    /// Grouping by floor, selection, missing posts and open edges.
    pub spacing_ms: f64,
}

impl StageTimes {
    pub fn total_ms(&self) -> f64 {
        self.detector_ms + self.floors_ms + self.spacing_ms
    }
}

/// Frames up to this factor taller than the model's training frame height
/// ([`crate::model::TrainingRecord::frame_height`]) are detected as they
/// are: the pyramid's slack covers posts that much taller.
pub const RESIZE_TOLERANCE: f32 = 1.25;

/// The factor (below 1) by which a frame `height` pixels tall is shrunk
/// before detection with a model trained on frames `frame_height` tall;
/// `None` (not resized) for a frame at most [`RESIZE_TOLERANCE`] times the
/// training height, or when the model does not record it.
///
/// The detectors search the post heights of their training frames, in
/// pixels. The same view filmed at 4K instead of 1080p shows every post
/// twice as tall, beyond the largest the pyramid searches: on 10 unseen
/// 1080p scenes upscaled to 3840x2160, strict F1 fell from 0.783 to 0.335
/// (cascade; 0.780 with the frames shrunk to 1080p). Shrinking assumes that
/// the footage frames the building as the training scenes did (posts take
/// the same share of the frame height); `--min-post-px` then counts pixels
/// of the shrunk frame. Smaller frames are not enlarged: the same scenes at
/// 1280x720 scored 0.794 as they are and 0.772 enlarged to 1080p (the
/// pyramid's largest level already upsamples, and enlarged frames are
/// blurred).
pub fn working_scale(frame_height: Option<u32>, height: u32) -> Option<f32> {
    let f = frame_height? as f32 / height.max(1) as f32;
    (f < 1.0 / RESIZE_TOLERANCE).then_some(f)
}

/// `det`'s detections of `img`, detected on a copy shrunk by `scale` when
/// one is given and mapped back to `img`'s pixels.
fn detect_scaled(det: &dyn Detector, img: &RgbImage, scale: Option<f32>) -> Vec<Detection> {
    let Some(f) = scale else {
        return det.detect(img);
    };
    let w = ((img.width() as f32 * f).round() as u32).max(1);
    let h = ((img.height() as f32 * f).round() as u32).max(1);
    tracing::debug!(
        "detecting on the {}x{} frame shrunk to {w}x{h} (the model's training frame height)",
        img.width(),
        img.height()
    );
    match railwatch_detect::pyramid::resize_rgb(img, w, h) {
        Ok(small) => {
            let (sx, sy) = (
                img.width() as f32 / w as f32,
                img.height() as f32 / h as f32,
            );
            det.detect(&small)
                .into_iter()
                .map(|d| Detection {
                    bbox: BBox::new(d.bbox.x * sx, d.bbox.y * sy, d.bbox.w * sx, d.bbox.h * sy),
                    ..d
                })
                .collect()
        }
        Err(e) => {
            tracing::warn!("could not resize the frame for detection ({e}); detecting at its size");
            det.detect(img)
        }
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1000.0
}

/// A model ready to inspect images.
pub struct Pipeline<'m> {
    model: &'m Model,
    detector: &'m dyn Detector,
    /// The model's detector at [`PipelineOptions::score_threshold`], when one is set.
    rethresholded: Option<Box<dyn Detector>>,
    /// The detector returning every candidate its second stage scored, when it
    /// has one and the spacing stage runs (see [`Model::candidate_detector`]).
    all_candidates: Option<Box<dyn Detector>>,
    opts: PipelineOptions,
}

impl<'m> Pipeline<'m> {
    /// Prepares `model` for inspection; `model_path` is only used in messages.
    ///
    /// # Errors
    /// [`ModelError::MissingDetector`] when the model lacks the detector asked for.
    pub fn new(
        model: &'m Model,
        opts: PipelineOptions,
        model_path: &Path,
    ) -> Result<Self, ModelError> {
        let detector = model.detector(opts.detector, model_path)?;
        let rethresholded = opts.score_threshold.map(|t| detector.with_threshold(t));
        let all_candidates = (opts.last_stage >= Stage::Spacing)
            .then(|| model.candidate_detector(opts.detector))
            .flatten();
        Ok(Self {
            model,
            detector,
            rethresholded,
            all_candidates,
            opts,
        })
    }

    /// The detector proposing posts, at the threshold the options ask for.
    fn detector(&self) -> &dyn Detector {
        self.rethresholded.as_deref().unwrap_or(self.detector)
    }

    /// The options this pipeline runs with.
    pub fn options(&self) -> &PipelineOptions {
        &self.opts
    }

    /// Runs every stage up to the last one asked for on one image.
    ///
    /// The returned inspection has `file`, `image_id`, `frame` and `time_s` empty;
    /// the caller fills them in.
    pub fn inspect(&self, img: &RgbImage) -> Inspection {
        self.inspect_timed(img).0
    }

    /// [`Pipeline::inspect`], also returning how long each stage took.
    pub fn inspect_timed(&self, img: &RgbImage) -> (Inspection, StageTimes) {
        self.inspect_with_floors(img, None)
    }

    /// Segments, vanishing points and floor lines of `img` with this model's floor
    /// parameters, or `None` (with a warning) when the analysis fails.
    ///
    /// The analysis depends on the image and the model only, not on the detector:
    /// callers running several detectors on one image compute it once and pass it
    /// to [`Pipeline::inspect_with_floors`].
    pub fn analyze_floors(&self, img: &RgbImage) -> Option<FloorAnalysis> {
        match railwatch_floors::analyze(img, &self.model.floors, self.opts.focal_px) {
            Ok(a) => Some(a),
            Err(e) => {
                tracing::warn!("floor analysis failed, no floors for this image: {e}");
                None
            }
        }
    }

    /// [`Pipeline::inspect_timed`] reusing a floor analysis of the same image
    /// (from [`Pipeline::analyze_floors`]); `None` computes it here.
    pub fn inspect_with_floors(
        &self,
        img: &RgbImage,
        floors: Option<&FloorAnalysis>,
    ) -> (Inspection, StageTimes) {
        let mut times = StageTimes::default();
        let t = Instant::now();
        let mut insp = Inspection {
            width: img.width(),
            height: img.height(),
            ..Default::default()
        };
        // With a second stage, its candidates below the threshold cost nothing
        // more and let the spacing stage look for posts the detector missed.
        let scale = working_scale(self.model.training.frame_height, img.height());
        let (mut dets, reserve) = match &self.all_candidates {
            Some(all) => crate::spacing_stage::split_reserve(
                detect_scaled(all.as_ref(), img, scale),
                self.detector().threshold(),
            ),
            None => (detect_scaled(self.detector(), img, scale), Vec::new()),
        };
        times.detector_ms = ms(t);
        let t = Instant::now();
        let analysis = match floors {
            Some(a) => Some(Cow::Borrowed(a)),
            None => self.analyze_floors(img).map(Cow::Owned),
        };
        let horizontal_vp = analysis
            .as_deref()
            .and_then(crate::spacing_stage::horizontal_vp);
        if let Some(a) = analysis {
            insp.vanishing_points = a.vanishing_points.iter().map(|v| v.vp).collect();
            insp.floors = a.into_owned().floors;
        }
        let tol = self.model.floors.tolerance;

        if self.opts.last_stage >= Stage::Floors {
            let (kept, removed) = railwatch_floors::floor_filter(dets, &insp.floors, &tol);
            insp.removed.extend(removed.into_iter().map(|d| Removed {
                detection: d,
                removed_by: Stage::Floors,
            }));
            dets = kept;
        }

        times.floors_ms = ms(t);
        let t = Instant::now();
        if self.opts.last_stage >= Stage::Spacing {
            if let Some(spacing) = &self.model.spacing {
                let out = crate::spacing_stage::run(
                    spacing,
                    img,
                    &insp.floors,
                    horizontal_vp.as_ref(),
                    &dets,
                    &reserve,
                    &tol,
                );
                let mut keep = vec![false; dets.len()];
                for &i in &out.kept {
                    keep[i] = true;
                }
                let mut kept = Vec::with_capacity(out.kept.len());
                for (d, k) in dets.into_iter().zip(keep) {
                    if k {
                        kept.push(Detection {
                            stage: Stage::Spacing,
                            ..d
                        });
                    } else {
                        insp.removed.push(Removed {
                            detection: d,
                            removed_by: Stage::Spacing,
                        });
                    }
                }
                insp.recovered = out.recovered.iter().map(|d| d.bbox).collect();
                kept.extend(out.recovered.into_iter().map(|d| Detection {
                    stage: Stage::Spacing,
                    ..d
                }));
                dets = kept;
                insp.missing_posts = out.missing_posts;
                insp.unprotected_edges = out.unprotected_edges;
            }
        }
        insp.detections = dets;
        times.spacing_ms = ms(t);
        (insp, times)
    }
}

#[cfg(test)]
mod tests {
    use super::working_scale;

    #[test]
    fn only_frames_much_taller_than_the_training_frames_are_shrunk() {
        assert_eq!(working_scale(Some(1080), 2160), Some(0.5));
        assert_eq!(working_scale(Some(1080), 1440), Some(0.75));
        // Within the tolerance, smaller, or no record: as they are.
        assert_eq!(working_scale(Some(1080), 1300), None);
        assert_eq!(working_scale(Some(1080), 1080), None);
        assert_eq!(working_scale(Some(1080), 720), None);
        assert_eq!(working_scale(None, 2160), None);
    }
}
