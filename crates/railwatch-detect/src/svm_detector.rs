//! The linear-SVM sliding-window post detector.
//!
//! Scoring a pyramid level correlates the weight template with the block
//! grid: the template is `blocks_h` rows of `blocks_w` blocks; the window at
//! cell `(cx, cy)` scores `bias + sum_r w_r . grid_row(cy + r)[cx ..]`, where
//! each term is one dot product of two contiguous slices (`blocks_w *
//! block_len` values). Windows scoring at least the threshold that are
//! local maxima of their level's score map become candidates; their
//! position is refined to sub-cell precision by fitting a parabola through
//! the score and its two neighbours in x and in y (posts are a few pixels
//! wide, a cell step is not precise enough for IoU 0.5), then candidates of
//! all levels go through [`nms`].
//!
//! Training lives in [`crate::train`].

use railwatch_core::{BBox, Detection, DetectorKind};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::detector::Detector;
use crate::error::DetectError;
use crate::hog::{HogGrid, HogParams};
use crate::mining::SampleConfig;
use crate::nms::{nms, NmsConfig};
use crate::pyramid::{FeaturePyramid, PyramidConfig, PyramidLevel};
use crate::simd::dot;
use crate::svm::SvmParams;
use crate::window::WindowShape;

/// Cross-validated detection quality of one value of C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CvScore {
    pub c: f32,
    /// Strict-IoU F1 over all held-out images at the best threshold.
    pub f1: f64,
    pub precision: f64,
    pub recall: f64,
    /// The score threshold giving that F1.
    pub threshold: f32,
}

/// A trained linear-SVM detector. Serialised into model files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvmDetector {
    pub hog: HogParams,
    pub window: WindowShape,
    pub pyramid: PyramidConfig,
    /// Template, laid out as the window descriptor ([`WindowShape::descriptor`]).
    pub weights: Vec<f32>,
    pub bias: f32,
    /// Operating threshold on `w.x + b`.
    pub threshold: f32,
    pub nms: NmsConfig,
    /// Refine window positions to sub-cell precision (see the module documentation).
    #[serde(default = "yes")]
    pub subcell: bool,
    /// The solver parameters of the final model (including the chosen C).
    pub svm: SvmParams,
    /// How training windows were drawn.
    pub samples: SampleConfig,
    /// Cross-validation results, one per C tried.
    pub cv: Vec<CvScore>,
}

fn yes() -> bool {
    true
}

/// Scores of every window position of one level, row-major `ny x nx`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreMap {
    pub nx: usize,
    pub ny: usize,
    pub scores: Vec<f32>,
}

impl ScoreMap {
    /// Score at `(cx, cy)`.
    pub fn at(&self, cx: usize, cy: usize) -> f32 {
        self.scores[cy * self.nx + cx]
    }
}

impl SvmDetector {
    /// Checks that the parts fit together: valid HOG parameters, window,
    /// pyramid, and a template of the window's descriptor length.
    ///
    /// # Errors
    /// [`DetectError::InvalidModel`] naming the first mismatch.
    pub fn validate(&self) -> Result<(), DetectError> {
        if !self.hog.is_valid() {
            return Err(DetectError::InvalidModel(format!(
                "invalid HOG parameters {:?}",
                self.hog
            )));
        }
        if !self.window.is_valid(&self.hog) {
            return Err(DetectError::InvalidModel(format!(
                "window {:?} does not fit HOG blocks of {} cells",
                self.window, self.hog.block
            )));
        }
        if !self.pyramid.is_valid() {
            return Err(DetectError::InvalidModel(format!(
                "invalid pyramid {:?}",
                self.pyramid
            )));
        }
        let want = self.window.descriptor_len(&self.hog);
        if self.weights.len() != want {
            return Err(DetectError::InvalidModel(format!(
                "{} weights, the window descriptor has {want}",
                self.weights.len()
            )));
        }
        if !self.weights.iter().all(|w| w.is_finite())
            || !self.bias.is_finite()
            || !self.threshold.is_finite()
        {
            return Err(DetectError::InvalidModel(
                "non-finite weight, bias or threshold".into(),
            ));
        }
        Ok(())
    }

    /// `w.x + b` of the window at cell `(cx, cy)` of `grid` (must fit, see
    /// [`WindowShape::positions`]).
    pub fn score_window(&self, grid: &HogGrid, cx: usize, cy: usize) -> f32 {
        let p = grid.params();
        let bw = self.window.blocks_w(p);
        let run = bw * p.block_len();
        let mut s = self.bias;
        for r in 0..self.window.blocks_h(p) {
            s += dot(
                &self.weights[r * run..(r + 1) * run],
                grid.block_run(cx, cy + r, bw),
            );
        }
        s
    }

    /// The score map of one grid: every window position, in parallel over rows.
    pub fn score_map(&self, grid: &HogGrid) -> ScoreMap {
        let (nx, ny) = self.window.positions(grid);
        let mut scores = vec![self.bias; nx * ny];
        if nx == 0 || ny == 0 || grid.params() != &self.hog {
            return ScoreMap {
                nx: 0,
                ny: 0,
                scores: Vec::new(),
            };
        }
        let p = grid.params();
        let l = p.block_len();
        let bw = self.window.blocks_w(p);
        let run = bw * l;
        let bh = self.window.blocks_h(p);
        scores.par_chunks_mut(nx).enumerate().for_each(|(cy, row)| {
            for r in 0..bh {
                let wr = &self.weights[r * run..(r + 1) * run];
                let g = grid.block_row(cy + r);
                for (cx, s) in row.iter_mut().enumerate() {
                    *s += dot(wr, &g[cx * l..cx * l + run]);
                }
            }
        });
        ScoreMap { nx, ny, scores }
    }

    /// Detections of one level scoring at least `threshold` (before NMS).
    pub fn level_candidates(&self, level: &PyramidLevel, threshold: f32) -> Vec<Detection> {
        let map = self.score_map(&level.grid);
        let mut out = Vec::new();
        let (nx, ny) = (map.nx, map.ny);
        for cy in 0..ny {
            for cx in 0..nx {
                let s = map.at(cx, cy);
                if s.is_nan() || s < threshold || !is_local_max(&map, cx, cy) {
                    continue;
                }
                let (mut fx, mut fy) = (cx as f32, cy as f32);
                if self.subcell {
                    if cx > 0 && cx + 1 < nx {
                        fx += parabola_peak(map.at(cx - 1, cy), s, map.at(cx + 1, cy));
                    }
                    if cy > 0 && cy + 1 < ny {
                        fy += parabola_peak(map.at(cx, cy - 1), s, map.at(cx, cy + 1));
                    }
                }
                let b: BBox = self.window.object_box(level, fx, fy);
                out.push(Detection::new(b, s, DetectorKind::Svm));
            }
        }
        out
    }

    /// Detections of the whole pyramid at `threshold` instead of the stored
    /// operating threshold, after NMS (used for threshold selection).
    pub fn detect_with_threshold(&self, pyr: &FeaturePyramid, threshold: f32) -> Vec<Detection> {
        if pyr.hog != self.hog || self.weights.len() != self.window.descriptor_len(&self.hog) {
            return Vec::new();
        }
        let cands: Vec<Detection> = pyr
            .levels
            .iter()
            .flat_map(|l| self.level_candidates(l, threshold))
            .collect();
        nms(cands, &self.nms)
    }
}

/// True when no 8-neighbour scores higher (ties keep the first in raster order).
fn is_local_max(m: &ScoreMap, cx: usize, cy: usize) -> bool {
    let s = m.at(cx, cy);
    for dy in -1i64..=1 {
        for dx in -1i64..=1 {
            if dx == 0 && dy == 0 {
                continue;
            }
            let (x, y) = (cx as i64 + dx, cy as i64 + dy);
            if x < 0 || y < 0 || x >= m.nx as i64 || y >= m.ny as i64 {
                continue;
            }
            let o = m.at(x as usize, y as usize);
            // Strictly higher neighbours win; equal ones only if earlier in raster order.
            if o > s || (o == s && (dy < 0 || (dy == 0 && dx < 0))) {
                return false;
            }
        }
    }
    true
}

/// Offset in `[-0.5, 0.5]` of the peak of the parabola through `(-1, a)`, `(0, b)`, `(1, c)`.
fn parabola_peak(a: f32, b: f32, c: f32) -> f32 {
    let den = a - 2.0 * b + c;
    if den < 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

impl Detector for SvmDetector {
    fn kind(&self) -> DetectorKind {
        DetectorKind::Svm
    }

    fn hog(&self) -> &HogParams {
        &self.hog
    }

    fn pyramid_config(&self) -> &PyramidConfig {
        &self.pyramid
    }

    fn detect_pyramid(&self, pyr: &FeaturePyramid) -> Vec<Detection> {
        self.detect_with_threshold(pyr, self.threshold)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Rgb, RgbImage};

    fn model(hog: HogParams, window: WindowShape, weights: Vec<f32>) -> SvmDetector {
        SvmDetector {
            hog,
            window,
            pyramid: PyramidConfig {
                min_scale: 1.0,
                max_scale: 1.0,
                scales_per_octave: 1,
            },
            weights,
            bias: -0.5,
            threshold: 0.0,
            nms: NmsConfig::default(),
            subcell: true,
            svm: SvmParams::default(),
            samples: SampleConfig::default(),
            cv: Vec::new(),
        }
    }

    #[test]
    fn score_map_equals_descriptor_dot_products() {
        let img = RgbImage::from_fn(64, 48, |x, y| {
            Rgb([((x * 5) ^ (y * 3)) as u8, (y * 7) as u8, 9])
        });
        let hog = HogParams {
            cell: 4,
            ..HogParams::default()
        };
        let w = WindowShape::default();
        let n = w.descriptor_len(&hog);
        let weights: Vec<f32> = (0..n).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1).collect();
        let m = model(hog, w, weights.clone());
        m.validate().unwrap();
        let g = HogGrid::compute(&img, &hog);
        let map = m.score_map(&g);
        assert_eq!((map.nx, map.ny), w.positions(&g));
        for (cx, cy) in [(0, 0), (3, 2), (map.nx - 1, map.ny - 1)] {
            let d = w.descriptor(&g, cx, cy);
            let want: f32 = d.iter().zip(&weights).map(|(a, b)| a * b).sum::<f32>() + m.bias;
            assert!((map.at(cx, cy) - want).abs() < 1e-4);
            assert!((m.score_window(&g, cx, cy) - want).abs() < 1e-4);
        }
    }

    #[test]
    fn validate_rejects_wrong_template_length() {
        let m = model(HogParams::default(), WindowShape::default(), vec![0.0; 3]);
        assert!(matches!(m.validate(), Err(DetectError::InvalidModel(_))));
    }

    #[test]
    fn parabola_peak_finds_the_vertex() {
        // y = -(x - 0.25)^2 at -1, 0, 1.
        let f = |x: f32| -(x - 0.25) * (x - 0.25);
        assert!((parabola_peak(f(-1.0), f(0.0), f(1.0)) - 0.25).abs() < 1e-6);
        assert_eq!(parabola_peak(1.0, 0.0, 1.0), 0.0);
    }

    #[test]
    fn serde_round_trip() {
        let m = model(HogParams::default(), WindowShape::default(), vec![0.5; 360]);
        let s = serde_json::to_string(&m).unwrap();
        let back: SvmDetector = serde_json::from_str(&s).unwrap();
        assert_eq!(back, m);
    }
}
