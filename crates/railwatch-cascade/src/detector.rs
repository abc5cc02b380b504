//! The cascade as a sliding-window post detector: every window of every
//! pyramid level in the detector's scale range goes through the cascade
//! (reading features in place from the level's HOG grid), windows scoring at
//! least the operating threshold become detections, then non-maximum
//! suppression. Same pyramid, NMS and output as the SVM detector.
//!
//! This module does not train; see [`crate::training`].

use image::RgbImage;
use railwatch_core::{Detection, DetectorKind};
use railwatch_detect::hog::HogParams;
use railwatch_detect::nms::{nms, NmsConfig};
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig, PyramidLevel};
use railwatch_detect::regress::BoxRegressor;
use railwatch_detect::rescore::Rescorer;
use railwatch_detect::window::WindowShape;
use railwatch_detect::Detector;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cascade::Cascade;
use crate::error::CascadeError;
use crate::grid::OffsetTable;

/// Relative tolerance when deciding whether a pyramid level is in the detector's scale range.
const SCALE_TOLERANCE: f32 = 1e-3;

/// A trained boosted-cascade detector. Serialised into the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CascadeDetector {
    /// HOG parameters the pyramid must be built with.
    pub hog: HogParams,
    /// The detection window.
    pub window: WindowShape,
    /// The scales searched.
    pub pyramid: PyramidConfig,
    /// Non-maximum suppression of the windows kept.
    pub nms: NmsConfig,
    /// The classifier.
    pub cascade: Cascade,
    /// Operating point: windows scoring at least this are detections (see
    /// [`Cascade::score_of`]; `cascade.accept_score()` keeps exactly the
    /// windows that pass every stage).
    pub score_threshold: f32,
    /// Place each detection between window positions by fitting a parabola to
    /// its score and its neighbours' (windows step by a whole cell, which is
    /// a large fraction of a thin post's width).
    #[serde(default = "default_true")]
    pub subcell_refine: bool,
    /// Box regression from the window descriptor
    /// (`railwatch_detect::regress`); when present it replaces the sub-cell
    /// refinement.
    #[serde(default)]
    pub regressor: Option<BoxRegressor>,
    /// The second stage (`railwatch_detect::rescore`): when present, windows
    /// scoring at least its candidate threshold are rescored by it and its
    /// threshold decides; `score_threshold` is then only the cascade's own
    /// operating point, kept for the record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rescorer: Option<Rescorer>,
}

fn default_true() -> bool {
    true
}

/// Offset in `[-0.5, 0.5]` of the maximum of the parabola through
/// `(-1, l), (0, c), (1, r)`; 0 when `c` is not above the chord.
fn parabola_peak(l: Option<f32>, c: f32, r: Option<f32>) -> f32 {
    match (l, r) {
        (Some(l), Some(r)) => {
            let d = l - 2.0 * c + r;
            if d < 0.0 {
                (0.5 * (l - r) / d).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        }
        _ => 0.0,
    }
}

impl CascadeDetector {
    /// Checks that the parts fit together: valid HOG and window, a cascade over
    /// the window's descriptor length that reads no feature beyond it, a finite
    /// threshold.
    ///
    /// # Errors
    /// [`CascadeError::Config`] or [`CascadeError::FeatureOutOfRange`] naming the problem.
    pub fn validate(&self) -> Result<(), CascadeError> {
        if !self.hog.is_valid() {
            return Err(CascadeError::Config(format!(
                "invalid HOG parameters {:?}",
                self.hog
            )));
        }
        if !self.window.is_valid(&self.hog) {
            return Err(CascadeError::Config(format!(
                "window {:?} does not fit HOG parameters {:?}",
                self.window, self.hog
            )));
        }
        if !self.pyramid.is_valid() {
            return Err(CascadeError::Config(format!(
                "invalid pyramid {:?}",
                self.pyramid
            )));
        }
        let len = self.window.descriptor_len(&self.hog);
        if self.cascade.n_features as usize != len {
            return Err(CascadeError::DescriptorLength {
                expected: len,
                got: self.cascade.n_features as usize,
            });
        }
        let bound = self.cascade.feature_bound();
        if bound > self.cascade.n_features {
            return Err(CascadeError::FeatureOutOfRange {
                feature: bound - 1,
                n_features: self.cascade.n_features,
            });
        }
        if !self.score_threshold.is_finite() {
            return Err(CascadeError::Config(format!(
                "score threshold {} is not finite",
                self.score_threshold
            )));
        }
        if self.rescorer.as_ref().is_some_and(|r| !r.is_valid()) {
            return Err(CascadeError::Config(
                "the second stage (rescorer) does not fit this version's candidate features".into(),
            ));
        }
        if let Some(r) = &self.regressor {
            let want = self.window.descriptor_len(&self.hog);
            if !r.is_valid_for(want) {
                return Err(CascadeError::Config(format!(
                    "box regressor for descriptors of {} values, the window descriptor has {want}",
                    r.dim
                )));
            }
        }
        Ok(())
    }

    /// Reads a detector from JSON and validates it.
    ///
    /// # Errors
    /// [`CascadeError::Config`] for malformed JSON, or what [`Self::validate`] finds.
    pub fn from_json(text: &str) -> Result<Self, CascadeError> {
        let d: CascadeDetector = serde_json::from_str(text)
            .map_err(|e| CascadeError::Config(format!("cascade model JSON: {e}")))?;
        d.validate()?;
        Ok(d)
    }

    /// True when pyramid level `l` lies in this detector's scale range.
    fn uses_level(&self, l: &PyramidLevel) -> bool {
        l.scale >= self.pyramid.min_scale * (1.0 - SCALE_TOLERANCE)
            && l.scale <= self.pyramid.max_scale * (1.0 + SCALE_TOLERANCE)
    }

    /// Every window of `level` scoring at least `min_score`, before NMS, in image
    /// coordinates. Rows of windows are scored in parallel.
    pub fn level_windows(&self, level: &PyramidLevel, min_score: f32) -> Vec<Detection> {
        let grid = &level.grid;
        if grid.params() != &self.hog {
            return Vec::new();
        }
        let table = OffsetTable::new(&self.window, grid);
        if table.len() != self.cascade.n_features as usize {
            return Vec::new();
        }
        let (nx, ny) = self.window.positions(grid);
        (0..ny)
            .into_par_iter()
            .flat_map_iter(|cy| {
                let table = &table;
                (0..nx).filter_map(move |cx| {
                    let score = |x: usize, y: usize| self.cascade.score(&table.window(grid, x, y));
                    let s = self
                        .cascade
                        .score_at_least(&table.window(grid, cx, cy), min_score)?;
                    if let Some(r) = &self.regressor {
                        let desc = self.window.descriptor(grid, cx, cy);
                        let b = self.window.object_box(level, cx as f32, cy as f32);
                        return Some(Detection::new(r.apply(&desc, &b), s, DetectorKind::Cascade));
                    }
                    let (mut fx, mut fy) = (cx as f32, cy as f32);
                    if self.subcell_refine {
                        let left = cx.checked_sub(1).map(|x| score(x, cy));
                        let right = (cx + 1 < nx).then(|| score(cx + 1, cy));
                        let up = cy.checked_sub(1).map(|y| score(cx, y));
                        let down = (cy + 1 < ny).then(|| score(cx, cy + 1));
                        fx += parabola_peak(left, s, right);
                        fy += parabola_peak(up, s, down);
                    }
                    Some(Detection::new(
                        self.window.object_box(level, fx, fy),
                        s,
                        DetectorKind::Cascade,
                    ))
                })
            })
            .collect()
    }

    /// All windows of the pyramid's levels in range scoring at least
    /// `min_score`, before NMS.
    pub fn raw_windows(&self, pyr: &FeaturePyramid, min_score: f32) -> Vec<Detection> {
        if pyr.hog != self.hog || self.validate().is_err() {
            return Vec::new();
        }
        pyr.levels
            .iter()
            .filter(|l| self.uses_level(l))
            .flat_map(|l| self.level_windows(l, min_score))
            .collect()
    }

    /// The cascade score a window needs to go on: the second stage's
    /// candidate threshold when there is one, else the operating threshold.
    pub fn candidate_threshold(&self) -> f32 {
        self.rescorer
            .as_ref()
            .map_or(self.score_threshold, |r| r.candidate_threshold)
    }

    /// Cascade detections at `min_score` instead of the stored threshold
    /// (after NMS, without the second stage).
    pub fn detect_at(&self, pyr: &FeaturePyramid, min_score: f32) -> Vec<Detection> {
        nms(self.raw_windows(pyr, min_score), &self.nms)
    }
}

impl Detector for CascadeDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Cascade
    }

    fn hog(&self) -> &HogParams {
        &self.hog
    }

    fn pyramid_config(&self) -> &PyramidConfig {
        &self.pyramid
    }

    /// Windows scoring at least [`CascadeDetector::score_threshold`], after
    /// NMS, or with a second stage its candidates rescored and kept at its
    /// threshold. A pyramid with other HOG parameters, or an invalid
    /// detector, gives none.
    fn detect_pyramid(&self, img: &RgbImage, pyr: &FeaturePyramid) -> Vec<Detection> {
        self.finish(img, self.raw_windows(pyr, self.candidate_threshold()))
    }

    fn level_detections(&self, level: &PyramidLevel) -> Vec<Detection> {
        if !self.uses_level(level) || self.validate().is_err() {
            return Vec::new();
        }
        self.level_windows(level, self.candidate_threshold())
    }

    fn finish(&self, img: &RgbImage, cands: Vec<Detection>) -> Vec<Detection> {
        railwatch_detect::rescore::finish(self.rescorer.as_ref(), img, cands, &self.nms)
    }

    fn nms_config(&self) -> &NmsConfig {
        &self.nms
    }

    fn threshold(&self) -> f32 {
        self.rescorer
            .as_ref()
            .map_or(self.score_threshold, |r| r.threshold)
    }

    fn with_threshold(&self, threshold: f32) -> Box<dyn Detector> {
        let mut d = self.clone();
        match &mut d.rescorer {
            Some(r) => r.threshold = threshold,
            None => d.score_threshold = threshold,
        }
        Box::new(d)
    }
}

#[cfg(test)]
mod tests {
    use super::parabola_peak;

    #[test]
    fn parabola_peak_lies_towards_the_stronger_neighbour() {
        assert_eq!(parabola_peak(Some(1.0), 2.0, Some(1.0)), 0.0);
        let o = parabola_peak(Some(1.5), 2.0, Some(0.5));
        assert!(o < 0.0 && o > -0.5);
        assert_eq!(parabola_peak(None, 2.0, Some(1.0)), 0.0);
        assert_eq!(parabola_peak(Some(3.0), 2.0, Some(3.0)), 0.0);
    }
}
