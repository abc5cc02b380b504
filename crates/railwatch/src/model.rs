//! The model file: everything `railwatch train` produces, in one versioned JSON file.
//!
//! A model bundles the detectors (each with the HOG settings it was trained
//! with), the floor-line parameters and fitted floor tolerance, the spacing
//! model, and a record of how it was trained. The envelope (`format`,
//! `format_version`, `railwatch_version`) is checked before anything else is
//! parsed, so a file from another format version is refused with a message
//! naming both versions, and a truncated file is reported as truncated.
//!
//! This module does not train anything ([`crate::training`] does) and does not
//! run anything ([`crate::pipeline`] does).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use railwatch_cascade::CascadeDetector;
use railwatch_core::DetectorKind;
use railwatch_detect::{Detector, SvmDetector};
use railwatch_floors::FloorParams;
use railwatch_spacing::SpacingModel;

/// The `format` field of every railwatch model file.
pub const FORMAT_NAME: &str = "railwatch-model";
/// The newest format version this build writes and reads. Version 2 added
/// `hog.half_cells_from`, which version-1 readers would ignore (and so
/// compute other features than the model was trained on); version 3 added
/// `hog.features`, and is written only for a model with Felzenszwalb
/// features (see [`Model::required_format_version`]), so that other models
/// still load in builds that read version 2.
pub const FORMAT_VERSION: u32 = 3;
/// The version a model without Felzenszwalb features is written as.
const PLAIN_FORMAT_VERSION: u32 = 2;
/// The oldest format version this build reads: a version-1 file loads with
/// the defaults of the fields added since, which are what version 1 meant.
pub const OLDEST_FORMAT_VERSION: u32 = 1;

/// How a model was trained: recorded in the file for reproducibility.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TrainingRecord {
    /// The training label file.
    pub data: String,
    /// Number of training images and counted posts.
    pub images: usize,
    pub posts: usize,
    /// Seed of negative sampling and folds.
    pub seed: u64,
    /// Cross-validation folds.
    pub folds: usize,
    /// Median height in pixels of the training images: the frame size the
    /// detectors learnt their posts' sizes at. The pipeline shrinks taller
    /// frames to it before detection (see
    /// [`crate::pipeline::working_scale`]). `None` in models written before
    /// it was recorded: their frames are detected at their own size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_height: Option<u32>,
    /// Seconds since the Unix epoch when training finished.
    pub created_unix: u64,
    /// Wall-clock seconds each part of training took.
    #[serde(default)]
    pub seconds: serde_json::Map<String, serde_json::Value>,
    /// Free-form training reports of each part (chosen C, CV scores, cascade stages, ...).
    #[serde(default)]
    pub reports: serde_json::Map<String, serde_json::Value>,
}

/// Everything training produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Model {
    pub format: String,
    pub format_version: u32,
    /// The railwatch version that wrote the file.
    pub railwatch_version: String,
    pub training: TrainingRecord,
    #[serde(default)]
    pub cascade: Option<CascadeDetector>,
    #[serde(default)]
    pub svm: Option<SvmDetector>,
    /// Floor-line parameters, with the fitted floor-filter tolerance.
    pub floors: FloorParams,
    #[serde(default)]
    pub spacing: Option<SpacingModel>,
}

/// Why a model file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: cannot read model file: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: model file is truncated (it ends at line {line}, column {column}); was it copied completely?")]
    Truncated {
        path: PathBuf,
        line: usize,
        column: usize,
    },
    #[error("{path}: not a railwatch model file: {reason}")]
    NotAModel { path: PathBuf, reason: String },
    #[error("{path}: model format version {found} (written by railwatch {writer}), but this railwatch {ours} reads format versions {OLDEST_FORMAT_VERSION} to {expected}; retrain with `railwatch train`")]
    Version {
        path: PathBuf,
        found: u64,
        expected: u32,
        writer: String,
        ours: String,
    },
    #[error("{path}: model file is corrupt: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("{path}: model has no {kind} detector; train it with `railwatch train --detector {kind}` or `--detector both`")]
    MissingDetector { path: PathBuf, kind: DetectorKind },
    #[error("{0}")]
    Write(#[from] railwatch_core::fsutil::WriteError),
}

impl Model {
    /// A model with the envelope filled in and nothing trained yet.
    pub fn new(floors: FloorParams) -> Self {
        Model {
            format: FORMAT_NAME.to_string(),
            format_version: PLAIN_FORMAT_VERSION,
            railwatch_version: crate::VERSION.to_string(),
            training: TrainingRecord::default(),
            cascade: None,
            svm: None,
            floors,
            spacing: None,
        }
    }

    /// Reads and checks a model file.
    ///
    /// # Errors
    /// [`ModelError`] naming the file: unreadable, truncated, not a model, another format
    /// version, or contents that contradict themselves (for example weights whose length
    /// does not fit the HOG settings the file claims).
    pub fn load(path: &Path) -> Result<Model, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_slice(&bytes, path)
    }

    /// Parses and checks model bytes; `path` is only used in messages.
    pub fn from_slice(bytes: &[u8], path: &Path) -> Result<Model, ModelError> {
        let p = || path.to_path_buf();
        let value: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| {
            if e.is_eof() {
                ModelError::Truncated {
                    path: p(),
                    line: e.line(),
                    column: e.column(),
                }
            } else {
                ModelError::NotAModel {
                    path: p(),
                    reason: format!("not JSON: {e}"),
                }
            }
        })?;
        let obj = value.as_object().ok_or_else(|| ModelError::NotAModel {
            path: p(),
            reason: "top level is not a JSON object".into(),
        })?;
        match obj.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT_NAME) => {}
            Some(other) => {
                return Err(ModelError::NotAModel {
                    path: p(),
                    reason: format!("format is {other:?}, expected {FORMAT_NAME:?}"),
                })
            }
            None => {
                return Err(ModelError::NotAModel {
                    path: p(),
                    reason: format!("no \"format\": {FORMAT_NAME:?} field"),
                })
            }
        }
        let found = obj
            .get("format_version")
            .and_then(|v| v.as_u64())
            .ok_or_else(|| ModelError::NotAModel {
                path: p(),
                reason: "no numeric \"format_version\" field".into(),
            })?;
        if !(u64::from(OLDEST_FORMAT_VERSION)..=u64::from(FORMAT_VERSION)).contains(&found) {
            return Err(ModelError::Version {
                path: p(),
                found,
                expected: FORMAT_VERSION,
                writer: obj
                    .get("railwatch_version")
                    .and_then(|v| v.as_str())
                    .unwrap_or("unknown")
                    .to_string(),
                ours: crate::VERSION.to_string(),
            });
        }
        let model: Model = serde_json::from_value(value).map_err(|e| ModelError::Corrupt {
            path: p(),
            reason: e.to_string(),
        })?;
        model
            .check()
            .map_err(|reason| ModelError::Corrupt { path: p(), reason })?;
        Ok(model)
    }

    /// Checks that the parts agree with the settings the file claims.
    fn check(&self) -> Result<(), String> {
        if let Some(svm) = &self.svm {
            svm.validate().map_err(|e| format!("svm detector: {e}"))?;
        }
        if let Some(c) = &self.cascade {
            c.validate().map_err(|e| format!("cascade detector: {e}"))?;
        }
        // A number too large for f32 (say 1e39) parses as infinity and would be
        // written back as `null`, a file that no longer loads: refuse it now.
        non_finite(
            &serde_json::to_value(&self.floors).unwrap_or_default(),
            "floors",
        )?;
        if let Some(sp) = &self.spacing {
            non_finite(&serde_json::to_value(sp).unwrap_or_default(), "spacing")?;
            if let Some(why) = sp.openness.problem() {
                return Err(format!("spacing.openness: {why}"));
            }
        }
        let f = &self.floors;
        let checks = [
            (
                f.segments.max_side > 0,
                "floors.segments.max_side must be positive",
            ),
            (
                f.segments.lsd_scale > 0.0 && f.segments.lsd_scale <= 1.0,
                "floors.segments.lsd_scale must be in (0, 1]",
            ),
            (
                f.tolerance.k >= 0.0 && f.tolerance.c >= 0.0,
                "floors.tolerance.k and .c must not be negative",
            ),
        ];
        for (ok, why) in checks {
            if !ok {
                return Err(why.to_string());
            }
        }
        Ok(())
    }

    /// Writes the model atomically as JSON.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let need = self.required_format_version();
        if self.format_version == need {
            railwatch_core::fsutil::write_json_atomic(path, self)?;
        } else {
            let mut m = self.clone();
            m.format_version = need;
            railwatch_core::fsutil::write_json_atomic(path, &m)?;
        }
        Ok(())
    }

    /// The format version this model is written as: 3 when a detector uses
    /// Felzenszwalb features (which builds reading version 2 would take for
    /// Dalal-Triggs blocks), else 2.
    pub fn required_format_version(&self) -> u32 {
        use railwatch_detect::hog::HogFeatures;
        let fhog = self
            .cascade
            .as_ref()
            .is_some_and(|c| c.hog.features == HogFeatures::Felzenszwalb)
            || self
                .svm
                .as_ref()
                .is_some_and(|d| d.hog.features == HogFeatures::Felzenszwalb);
        if fhog {
            FORMAT_VERSION
        } else {
            PLAIN_FORMAT_VERSION
        }
    }

    /// Whether `kind`'s detector has a second stage (so that every candidate it
    /// scored can be had on the stage's scale at no extra cost, see
    /// [`Model::candidate_detector`]).
    pub fn has_second_stage(&self, kind: DetectorKind) -> bool {
        match kind {
            DetectorKind::Cascade => self.cascade.as_ref().is_some_and(|d| d.rescorer.is_some()),
            DetectorKind::Svm => self.svm.as_ref().is_some_and(|d| d.rescorer.is_some()),
        }
    }

    /// `kind`'s detector returning every candidate its second stage scored,
    /// below its operating threshold too (the spacing stage looks among them
    /// for posts the detector missed); `None` without a second stage, where
    /// lowering the threshold would cost a far larger candidate search.
    pub fn candidate_detector(&self, kind: DetectorKind) -> Option<Box<dyn Detector>> {
        if !self.has_second_stage(kind) {
            return None;
        }
        let d: &dyn Detector = match kind {
            DetectorKind::Cascade => self.cascade.as_ref()?,
            DetectorKind::Svm => self.svm.as_ref()?,
        };
        // The lowest finite threshold: validation refuses non-finite ones.
        Some(d.with_threshold(f32::MIN))
    }

    /// The detector of the given kind, or an error naming the file when the model lacks it.
    pub fn detector(&self, kind: DetectorKind, path: &Path) -> Result<&dyn Detector, ModelError> {
        let d: Option<&dyn Detector> = match kind {
            DetectorKind::Cascade => self.cascade.as_ref().map(|d| d as &dyn Detector),
            DetectorKind::Svm => self.svm.as_ref().map(|d| d as &dyn Detector),
        };
        d.ok_or(ModelError::MissingDetector {
            path: path.to_path_buf(),
            kind,
        })
    }
}

/// Post heights, in image pixels, that a detector's pyramid searches: a post
/// fills the window's object box at some level when its height lies between
/// the two.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchedHeights {
    /// The smallest: the object box at the largest level scale.
    pub min_px: f32,
    /// The largest: the object box at the smallest level scale.
    pub max_px: f32,
    /// In each frame, posts up to this share of its height are searched too,
    /// by levels below the trained ones (see [`Model::search_tall_posts`]);
    /// `None` when the model searches the trained heights only.
    pub frame_share: Option<f32>,
}

impl std::fmt::Display for SearchedHeights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.0}-{:.0} px tall", self.min_px, self.max_px)?;
        if let Some(share) = self.frame_share {
            write!(f, ", and up to {share:.2} of each frame's height")?;
        }
        Ok(())
    }
}

/// The searched heights of a detector with this window, cell size and pyramid.
fn searched(
    window: &railwatch_detect::window::WindowShape,
    cell: usize,
    pyramid: &railwatch_detect::PyramidConfig,
) -> SearchedHeights {
    let object = window.object_height_px(cell);
    SearchedHeights {
        min_px: object / pyramid.max_scale,
        max_px: object / pyramid.min_scale,
        frame_share: pyramid
            .frame_min_scale_px
            .filter(|p| p.is_finite() && *p > 0.0)
            .map(|p| object / p),
    }
}

/// Lowers `pyramid`'s largest scale to the largest of its own scales at
/// which the window's object box is at least `min_px` image pixels tall, so
/// that the levels kept are the very levels built before (the smallest one
/// when none is).
fn cap_pyramid(
    window: &railwatch_detect::window::WindowShape,
    cell: usize,
    pyramid: &mut railwatch_detect::PyramidConfig,
    min_px: f32,
) {
    let top = window.object_height_px(cell) / min_px;
    let scales = pyramid.scales();
    if let Some(&s) = scales
        .iter()
        .find(|&&s| s <= top * (1.0 + 1e-6))
        .or(scales.last())
    {
        pyramid.max_scale = s;
    }
}

/// Why [`Model::search_posts_from`] cannot limit a detector.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeightLimitError {
    #[error("the smallest post height must be a positive number of pixels, not {0}")]
    NotPositive(f32),
    #[error("the {kind} searches posts {searched}: no trained level is for posts of {min_px} px or taller")]
    AboveRange {
        kind: DetectorKind,
        searched: SearchedHeights,
        min_px: f32,
    },
}

impl Model {
    /// The post heights `kind`'s detector searches (`None` when the model lacks it).
    pub fn searched_heights(&self, kind: DetectorKind) -> Option<SearchedHeights> {
        match kind {
            DetectorKind::Cascade => self
                .cascade
                .as_ref()
                .map(|d| searched(&d.window, d.hog.cell, &d.pyramid)),
            DetectorKind::Svm => self
                .svm
                .as_ref()
                .map(|d| searched(&d.window, d.hog.cell, &d.pyramid)),
        }
    }

    /// Makes every detector of the model leave out posts shorter than `min_px`
    /// pixels: the pyramid levels that only such posts fill are not built,
    /// which are the largest and costliest (a level's cost grows with the
    /// square of its scale); the levels kept are the detector's own. For
    /// footage flown close enough that every post is at least that tall,
    /// detection gets faster at about the same accuracy (not exactly the same:
    /// a second stage sees fewer neighbouring windows); shorter posts are no
    /// longer found. A limit below what a detector searches changes nothing.
    ///
    /// # Errors
    /// [`HeightLimitError`] when `min_px` is not positive, or when it is above
    /// every height a detector searches (nothing would be searched); the model
    /// is then unchanged.
    pub fn search_posts_from(&mut self, min_px: f32) -> Result<(), HeightLimitError> {
        if !(min_px.is_finite() && min_px > 0.0) {
            return Err(HeightLimitError::NotPositive(min_px));
        }
        for kind in [DetectorKind::Cascade, DetectorKind::Svm] {
            if let Some(h) = self.searched_heights(kind) {
                if min_px > h.max_px {
                    return Err(HeightLimitError::AboveRange {
                        kind,
                        searched: h,
                        min_px,
                    });
                }
            }
        }
        if let Some(d) = &mut self.cascade {
            cap_pyramid(&d.window, d.hog.cell, &mut d.pyramid, min_px);
        }
        if let Some(d) = &mut self.svm {
            cap_pyramid(&d.window, d.hog.cell, &mut d.pyramid, min_px);
        }
        Ok(())
    }

    /// Makes every detector also search each frame for posts up to `share` of
    /// the frame's height (the frame the detector sees: frames shrunk to the
    /// training height are measured shrunk), by levels below its trained
    /// range ([`railwatch_detect::PyramidConfig::frame_min_scale_px`]); the
    /// trained levels stay as they are. Training posts rarely reach a tenth
    /// of the frame; a closer flight or a narrower lens shows taller ones,
    /// which the trained levels would not find at all. A `share` that is not
    /// positive and finite changes nothing.
    pub fn search_tall_posts(&mut self, share: f32) {
        if !(share.is_finite() && share > 0.0) {
            return;
        }
        let px = |window: &railwatch_detect::window::WindowShape, cell: usize| {
            Some(window.object_height_px(cell) / share)
        };
        if let Some(d) = &mut self.cascade {
            d.pyramid.frame_min_scale_px = px(&d.window, d.hog.cell);
        }
        if let Some(d) = &mut self.svm {
            d.pyramid.frame_min_scale_px = px(&d.window, d.hog.cell);
        }
    }
}

/// Fails on the first `null` inside `v` (the JSON form of a non-finite number
/// in parameters that have no optional fields), naming its path.
fn non_finite(v: &serde_json::Value, at: &str) -> Result<(), String> {
    match v {
        serde_json::Value::Null => Err(format!("{at} is not a finite number")),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .try_for_each(|(i, x)| non_finite(x, &format!("{at}[{i}]"))),
        serde_json::Value::Object(o) => o
            .iter()
            .try_for_each(|(k, x)| non_finite(x, &format!("{at}.{k}"))),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path() -> &'static Path {
        Path::new("m.json")
    }

    #[test]
    fn out_of_range_floor_parameters_are_refused_naming_the_field() {
        let m = Model::new(FloorParams::default());
        let mut v = serde_json::to_value(&m).unwrap();
        v["floors"]["tolerance"]["k"] = serde_json::json!(1e39);
        let e = Model::from_slice(&serde_json::to_vec(&v).unwrap(), path()).unwrap_err();
        assert!(e.to_string().contains("floors.tolerance.k"), "{e}");
        let mut v = serde_json::to_value(&m).unwrap();
        v["floors"]["segments"]["lsd_scale"] = serde_json::json!(-0.5);
        let e = Model::from_slice(&serde_json::to_vec(&v).unwrap(), path()).unwrap_err();
        assert!(e.to_string().contains("lsd_scale"), "{e}");
    }

    #[test]
    fn edge_trees_for_another_feature_count_are_refused_naming_the_field() {
        use railwatch_core::{BBox, FloorLine, Point};
        use railwatch_spacing::{FloorPosts, SpacingConfig};
        let floors: Vec<FloorPosts> = (0..10)
            .map(|k| {
                let y = 100.0 + 20.0 * k as f32;
                FloorPosts {
                    line: FloorLine::new(Point::new(0.0, y), Point::new(600.0, y), 1.0),
                    vp: None,
                    posts: (0..12)
                        .map(|i| {
                            BBox::new(50.0 + 40.0 * i as f32 + (i % 3) as f32, y - 18.0, 4.0, 18.0)
                        })
                        .collect(),
                }
            })
            .collect();
        let mut m = Model::new(FloorParams::default());
        m.spacing = Some(SpacingModel::fit(&floors, &SpacingConfig::default()).unwrap());
        let mut v = serde_json::to_value(&m).unwrap();
        let trees = |n: usize| serde_json::json!({"n_features": n, "base": 0.25, "trees": []});
        v["spacing"]["openness"]["trees"] = trees(railwatch_spacing::openness::N_FEATURES);
        let ok = Model::from_slice(&serde_json::to_vec(&v).unwrap(), path()).unwrap();
        let t = ok.spacing.unwrap().openness.trees.unwrap();
        assert_eq!(t.base, 0.25);
        v["spacing"]["openness"]["trees"] = trees(railwatch_spacing::openness::N_FEATURES + 1);
        let e = Model::from_slice(&serde_json::to_vec(&v).unwrap(), path()).unwrap_err();
        assert!(e.to_string().contains("spacing.openness"), "{e}");
    }

    #[test]
    fn capping_the_pyramid_keeps_its_own_levels_that_fit_the_smallest_post() {
        let window = railwatch_detect::WindowShape::default();
        let cell = 4;
        let full = railwatch_detect::PyramidConfig {
            min_scale: 0.4,
            max_scale: 1.9,
            scales_per_octave: 4,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        let object = window.object_height_px(cell);
        let before = full.scales();
        for min_px in [object / 1.9, object / 1.5, object, object / 0.5] {
            let mut p = full;
            cap_pyramid(&window, cell, &mut p, min_px);
            let after = p.scales();
            // The same levels, the largest ones dropped.
            assert_eq!(after[..], before[before.len() - after.len()..], "{min_px}");
            assert!(
                object / after[0] >= min_px * (1.0 - 1e-5),
                "{min_px}: {after:?}"
            );
            // The next larger level would have searched posts below min_px.
            if after.len() < before.len() {
                let next = before[before.len() - after.len() - 1];
                assert!(object / next < min_px, "{min_px}");
            }
        }
        // Nothing fits: the smallest level stays.
        let mut p = full;
        cap_pyramid(&window, cell, &mut p, object * 10.0);
        assert_eq!(p.scales(), vec![*before.last().unwrap()]);
    }

    #[test]
    fn a_height_limit_must_be_positive() {
        let mut m = Model::new(FloorParams::default());
        assert_eq!(
            m.search_posts_from(0.0),
            Err(HeightLimitError::NotPositive(0.0))
        );
        assert!(m.search_posts_from(f32::NAN).is_err());
        assert_eq!(m.search_posts_from(30.0), Ok(()));
    }

    #[test]
    fn an_untrained_model_round_trips() {
        let m = Model::new(FloorParams::default());
        let bytes = serde_json::to_vec(&m).unwrap();
        let back = Model::from_slice(&bytes, path()).unwrap();
        assert_eq!(back.format_version, PLAIN_FORMAT_VERSION);
        assert_eq!(back.required_format_version(), PLAIN_FORMAT_VERSION);
        assert!(back.cascade.is_none() && back.svm.is_none());
        assert!(matches!(
            back.detector(DetectorKind::Svm, path()),
            Err(ModelError::MissingDetector { .. })
        ));
    }

    #[test]
    fn the_envelope_is_checked_before_the_contents() {
        let m = Model::new(FloorParams::default());
        let text = serde_json::to_string(&m).unwrap();
        let cut = &text.as_bytes()[..text.len() / 2];
        assert!(matches!(
            Model::from_slice(cut, path()),
            Err(ModelError::Truncated { .. })
        ));

        let other = text.replace("\"format_version\":2", "\"format_version\":7");
        let e = Model::from_slice(other.as_bytes(), path()).unwrap_err();
        assert!(matches!(e, ModelError::Version { found: 7, .. }), "{e}");
        assert!(e.to_string().contains("version 7") && e.to_string().contains("versions 1 to 3"));
        // Version 1 files still load.
        let old = text.replace("\"format_version\":2", "\"format_version\":1");
        assert_eq!(
            Model::from_slice(old.as_bytes(), path())
                .unwrap()
                .format_version,
            1
        );

        let foreign = br#"{"format": "something-else", "format_version": 1}"#;
        assert!(matches!(
            Model::from_slice(foreign, path()),
            Err(ModelError::NotAModel { .. })
        ));
        // A well-formed envelope around contents of the wrong shape: named as corrupt.
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["floors"] = serde_json::json!("not a parameter object");
        let e = Model::from_slice(v.to_string().as_bytes(), path()).unwrap_err();
        assert!(matches!(e, ModelError::Corrupt { .. }), "{e}");
    }
}
