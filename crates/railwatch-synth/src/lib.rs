//! railwatch-synth: synthetic, labelled drone views of buildings under construction.
//!
//! No public data set of labelled guardrail posts exists, so this crate makes
//! the training and test data: a 3-D building (slabs, columns, dark cluttered
//! interiors, enclosed lower storeys, a top deck with rebar), guardrails on the
//! slab edges (posts on a module with jitter, half spans and missing posts,
//! rails, toe boards), distractors that look like posts (mullions, scaffold,
//! shoring props, rebar, ladders, cranes, neighbours, trees), seen through a
//! pinhole camera and rendered with a z-buffer, 4x multisampling, a sun with a
//! shadow map, sky and haze, then blur, noise, white balance and JPEG.
//!
//! Labels come from the 3-D ground truth: one box per visible post (ignored
//! when less than half visible or too small), the slab-edge lines with their
//! state and viewing angle (don't-care when seen at a grazing angle), missing-post boxes, the facade's horizontal vanishing point and the
//! camera. Everything is deterministic in `(seed, split, index)`.
//!
//! ```no_run
//! use railwatch_synth::{render_sample, Split, SynthConfig};
//! let cfg = SynthConfig { width: 960, height: 540, ..Default::default() };
//! let s = render_sample(&cfg, Split::Train, 0);
//! println!("{} posts", s.annotations.len());
//! ```
//!
//! Not here: reading other label formats (railwatch-data), detectors.

// Pixel and channel loops index several parallel arrays at once.
#![allow(clippy::needless_range_loop)]

pub mod building;
pub mod camera;
pub mod distractors;
pub mod flight;
pub mod labels;
pub mod math;
pub mod palette;
pub mod photo;
pub mod raster;
pub mod rng;
pub mod scene;
pub mod shading;
pub mod sheet;
pub mod style;
pub mod texture;
pub mod world;

use std::path::{Path, PathBuf};

use image::RgbImage;
use railwatch_core::dataset::{Annotation, Dataset, ImageRecord};
use railwatch_core::fsutil::{write_atomic, write_json_atomic, WriteError};
use railwatch_core::Progress;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map};

pub use flight::{render_flight, FlightConfig};
pub use labels::LabelParams;
pub use sheet::contact_sheet;
pub use style::{ParseStyleError, Style};

use crate::rng::Rng;

/// Parameters of the generator. Stored with data sets and models, so serde.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthConfig {
    /// Image size in pixels.
    pub width: u32,
    pub height: u32,
    pub style: Style,
    /// Master seed: the same seed gives byte-identical data sets.
    pub seed: u64,
    /// Samples per pixel: 4 (anti-aliased thin posts) or 1 (fast previews).
    pub spp: usize,
    /// Shadow-map resolution (texels on the longer side); 0 turns cast shadows off.
    pub shadow_res: usize,
    /// JPEG quality range; each image draws one.
    pub jpeg_quality: (u8, u8),
    /// Labelling thresholds (ignore flags, shortest floor line).
    pub labels: LabelParams,
    /// How many floors each view frames, drawn uniformly from this range,
    /// instead of the style's (3-8 for the default style): fewer floors is a
    /// closer flight or a narrower lens, with taller posts. Only the camera's
    /// distance changes; the rest of each scene is the same.
    pub floors_in_view: Option<(f32, f32)>,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            width: 1920,
            height: 1080,
            style: Style::Default,
            seed: 1,
            spp: 4,
            shadow_res: 2048,
            jpeg_quality: (55, 95),
            labels: LabelParams::default(),
            floors_in_view: None,
        }
    }
}

/// Which part of a data set an image belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

impl Split {
    fn key(self) -> u64 {
        match self {
            Split::Train => 0x0074_7261_696e,
            Split::Test => 0x7465_7374,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One rendered, labelled image (before JPEG).
#[derive(Debug, Clone)]
pub struct Sample {
    pub image: RgbImage,
    /// `id` is `index + 1`; `file_name` is `images/<split>_<index>.jpg`.
    pub record: ImageRecord,
    /// Post boxes; ids from 1 within the image. Extra fields: `foot` (projected
    /// post base centre), `visible` (fraction), `floor` (index into `floor_lines`).
    pub annotations: Vec<Annotation>,
}

/// What [`write_dataset`] produced.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SynthSummary {
    pub train_images: usize,
    pub test_images: usize,
    /// Counted (not ignored) post boxes.
    pub train_posts: usize,
    pub test_posts: usize,
    pub ignored_posts: usize,
    pub missing_posts: usize,
    pub train_json: PathBuf,
    pub test_json: PathBuf,
}

/// Why generation failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{path}: cannot encode image: {source}")]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("{path}: cannot read image: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("invalid synth configuration: {0}")]
    Config(String),
    #[error("ffmpeg: {0}")]
    Ffmpeg(String),
}

impl SynthConfig {
    /// Checks sizes and ranges.
    pub fn validate(&self) -> Result<(), SynthError> {
        // The multisampled frame takes 80 bytes a pixel: keep it within ~1.3 GB.
        if self.width < 64 || self.height < 64 || self.width > 4096 || self.height > 4096 {
            return Err(SynthError::Config(format!(
                "image size {}x{} outside 64..4096",
                self.width, self.height
            )));
        }
        if let Some((lo, hi)) = self.floors_in_view {
            if !((0.5..=30.0).contains(&lo) && (lo..=30.0).contains(&hi)) {
                return Err(SynthError::Config(format!(
                    "floors in view {lo}..{hi} invalid: need 0.5 <= min <= max <= 30"
                )));
            }
        }
        let (a, b) = self.jpeg_quality;
        if a == 0 || b > 100 || a > b {
            return Err(SynthError::Config(format!(
                "jpeg quality range {a}..{b} invalid"
            )));
        }
        Ok(())
    }
}

/// The draw [`Style::for_scene`] picks a mixed set's style from, for a
/// scene keyed `key`.
pub(crate) fn scene_draw(key: u64) -> u64 {
    rng::mix64(key.wrapping_add(0x9E37_79B9_7F4A_7C15))
}

/// Renders image `index` of `split`: deterministic in `(cfg.seed, split, index)`.
///
/// Panics never; invalid sizes are clamped by the caller's [`SynthConfig::validate`].
pub fn render_sample(cfg: &SynthConfig, split: Split, index: u64) -> Sample {
    let width = cfg.width.clamp(16, 4096);
    let height = cfg.height.clamp(16, 4096);
    let style = cfg.style.for_scene(scene_draw(
        cfg.seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(split.key().rotate_left(17))
            .wrapping_add(index),
    ));
    let mut knobs = style.knobs();
    if let Some(range) = cfg.floors_in_view {
        knobs.floors = range;
    }
    let mut rng = Rng::from_keys(&[cfg.seed, split.key(), index]);
    let b = building::BuildingSpec::sample(&mut rng.fork(10));
    let (cam, pose) = world::sample_camera(&mut rng.fork(11), &knobs, &b, width, height);
    let (light, atmos) = world::sample_light(&mut rng.fork(12), &knobs);
    let w = world::build_world(
        &mut rng.fork(13),
        &knobs,
        b,
        light,
        atmos,
        Some(cam.c),
        cam.c,
    );
    let (frame, lin) = world::render(&w, &cam, cfg.spp, cfg.shadow_res);
    let lab = labels::label(&w.scene, &cam, &frame, &cfg.labels);
    let ph = photo::Photo::sample(&mut rng.fork(14), &knobs);
    let image = photo::develop(lin, width, height, &ph, &mut rng.fork(15));
    let (qa, qb) = cfg.jpeg_quality;
    let quality = rng
        .fork(16)
        .int(qa.max(1) as i64, qb.clamp(qa.max(1), 100) as i64) as u8;
    let id = index + 1;
    let mut extra = Map::new();
    extra.insert("style".into(), json!(style));
    extra.insert("seed".into(), json!(cfg.seed));
    extra.insert("split".into(), json!(split));
    extra.insert("index".into(), json!(index));
    extra.insert("jpeg_quality".into(), json!(quality));
    extra.insert(
        "pose".into(),
        json!({"yaw_deg": pose.yaw_deg, "pitch_deg": pose.pitch_deg, "roll_deg": pose.roll_deg,
               "hfov_deg": pose.hfov_deg, "floors_in_view": pose.floors_in_view, "distance_m": pose.distance}),
    );
    extra.insert("photo".into(), json!(ph));
    let file_name = format!("images/{}_{:06}.jpg", split.name(), index);
    let (record, annotations) = to_coco(&lab, &cam, id, file_name, extra);
    Sample {
        image,
        record,
        annotations,
    }
}

/// The COCO record and annotations of one labelled view; `extra` gets the
/// floor lines, missing posts, vanishing point and camera added.
pub(crate) fn to_coco(
    lab: &labels::Labels,
    cam: &camera::Camera,
    id: u64,
    file_name: String,
    mut extra: Map<String, serde_json::Value>,
) -> (ImageRecord, Vec<Annotation>) {
    extra.insert("floor_lines".into(), json!(lab.floors));
    extra.insert("missing_posts".into(), json!(lab.missing));
    extra.insert(
        "vanishing_point".into(),
        json!(cam.vanishing(math::v3(1.0, 0.0, 0.0))),
    );
    extra.insert("camera".into(), cam.to_json());
    let record = ImageRecord {
        id,
        file_name,
        width: cam.width,
        height: cam.height,
        extra,
    };
    let annotations = lab
        .posts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut ex = Map::new();
            ex.insert("foot".into(), json!(p.foot));
            ex.insert(
                "visible".into(),
                json!((p.visible * 1000.0).round() / 1000.0),
            );
            if let Some(f) = p.floor {
                ex.insert("floor".into(), json!(f));
            }
            Annotation {
                id: i as u64 + 1,
                image_id: id,
                category_id: 1,
                bbox: p.bbox,
                area: Some(p.bbox.area()),
                iscrowd: false,
                ignore: p.ignore,
                extra: ex,
            }
        })
        .collect();
    (record, annotations)
}

/// Encodes an image as JPEG at `quality`.
pub fn encode_jpeg(img: &RgbImage, quality: u8, path: &Path) -> Result<Vec<u8>, SynthError> {
    let mut bytes = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100));
    img.write_with_encoder(enc)
        .map_err(|source| SynthError::Encode {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(bytes)
}

/// Renders `n_train + n_test` images into `out_dir` (`images/*.jpg`,
/// `train.json`, `test.json`, COCO with `file_name` relative to `out_dir`).
///
/// Images are rendered in parallel with rayon; every file is written
/// atomically, so the same config gives byte-identical files.
///
/// # Errors
/// An invalid config, or a file that cannot be encoded or written (the error names it).
pub fn write_dataset(
    out_dir: &Path,
    cfg: &SynthConfig,
    n_train: usize,
    n_test: usize,
    progress: &dyn Progress,
) -> Result<SynthSummary, SynthError> {
    cfg.validate()?;
    let jobs: Vec<(Split, u64)> = (0..n_train as u64)
        .map(|i| (Split::Train, i))
        .chain((0..n_test as u64).map(|i| (Split::Test, i)))
        .collect();
    progress.start("rendering synthetic images", jobs.len() as u64);
    type Rendered = (Split, ImageRecord, Vec<Annotation>);
    let results: Vec<Result<Rendered, SynthError>> = jobs
        .par_iter()
        .map(|&(split, index)| {
            let s = render_sample(cfg, split, index);
            let path = out_dir.join(&s.record.file_name);
            let q = s
                .record
                .extra
                .get("jpeg_quality")
                .and_then(|v| v.as_u64())
                .unwrap_or(85) as u8;
            let bytes = encode_jpeg(&s.image, q, &path)?;
            write_atomic(&path, &bytes)?;
            progress.inc(1);
            Ok((split, s.record, s.annotations))
        })
        .collect();
    progress.finish();
    let mut train = Dataset::new_posts();
    let mut test = Dataset::new_posts();
    let mut sum = SynthSummary::default();
    for r in results {
        let (split, rec, anns) = r?;
        let ds = match split {
            Split::Train => &mut train,
            Split::Test => &mut test,
        };
        let counted = anns.iter().filter(|a| !a.ignore).count();
        sum.ignored_posts += anns.len() - counted;
        sum.missing_posts += rec.missing_posts().map_or(0, |m| m.len());
        match split {
            Split::Train => {
                sum.train_images += 1;
                sum.train_posts += counted;
            }
            Split::Test => {
                sum.test_images += 1;
                sum.test_posts += counted;
            }
        }
        let first = ds.next_annotation_id();
        for (id, mut a) in (first..).zip(anns) {
            a.id = id;
            ds.annotations.push(a);
        }
        ds.images.push(rec);
    }
    for ds in [&mut train, &mut test] {
        ds.extra.insert(
            "info".into(),
            json!({"description": "railwatch synthetic guardrail scenes", "generator": "railwatch-synth",
                   "version": env!("CARGO_PKG_VERSION"), "config": cfg}),
        );
    }
    sum.train_json = out_dir.join("train.json");
    sum.test_json = out_dir.join("test.json");
    write_json_atomic(&sum.train_json, &train)?;
    write_json_atomic(&sum.test_json, &test)?;
    Ok(sum)
}
