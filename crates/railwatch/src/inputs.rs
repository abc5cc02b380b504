//! What the user pointed railwatch at: images, folders, COCO label files, videos.
//!
//! [`expand`] turns command-line paths into a flat list of [`Input`]s without
//! decoding anything, and lists the paths it could not use as [`Failure`]s so
//! that a batch goes on with the rest. Folders are read one level deep, sorted
//! by name; COCO files contribute their images with their ids (and their
//! ground truth for evaluation).

use std::path::{Path, PathBuf};

use railwatch_core::Dataset;

/// Extensions read as still images.
pub const IMAGE_EXTENSIONS: &[&str] = &["jpg", "jpeg", "png"];
/// Extensions read as videos.
pub const VIDEO_EXTENSIONS: &[&str] = &["mp4", "mov", "m4v", "mkv", "avi"];

/// One thing to inspect.
#[derive(Debug, Clone)]
pub enum Input {
    /// A still image file; `image_id` when it came from a COCO file.
    Image {
        path: PathBuf,
        image_id: Option<u64>,
    },
    /// A flight video, sampled into keyframes.
    Video { path: PathBuf },
}

impl Input {
    /// The file this input reads.
    pub fn path(&self) -> &Path {
        match self {
            Input::Image { path, .. } | Input::Video { path } => path,
        }
    }
}

/// An input that could not be processed, and why.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Failure {
    pub input: String,
    pub error: String,
}

impl Failure {
    pub fn new(input: &Path, error: impl std::fmt::Display) -> Self {
        Self {
            input: input.display().to_string(),
            error: error.to_string(),
        }
    }
}

/// The inputs found, the COCO data sets they came from, and the paths that failed.
#[derive(Debug, Default)]
pub struct Expanded {
    pub inputs: Vec<Input>,
    /// Every COCO file given, loaded (its images are among `inputs`).
    pub datasets: Vec<Dataset>,
    pub failures: Vec<Failure>,
}

fn has_ext(p: &Path, exts: &[&str]) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)))
        .unwrap_or(false)
}

/// Expands command-line paths into inputs.
///
/// A `.json` file is read as COCO labels (`images_dir` overrides the folder its
/// file names are relative to); a folder contributes its image and video files;
/// anything else is an image or a video by extension.
pub fn expand(paths: &[PathBuf], images_dir: Option<&Path>) -> Expanded {
    let mut out = Expanded::default();
    for p in paths {
        if p.is_dir() {
            let mut entries: Vec<PathBuf> = match std::fs::read_dir(p) {
                Ok(rd) => rd.filter_map(|e| e.ok().map(|e| e.path())).collect(),
                Err(e) => {
                    out.failures
                        .push(Failure::new(p, format!("cannot read folder: {e}")));
                    continue;
                }
            };
            entries.sort();
            let before = out.inputs.len();
            for e in entries {
                if has_ext(&e, IMAGE_EXTENSIONS) {
                    out.inputs.push(Input::Image {
                        path: e,
                        image_id: None,
                    });
                } else if has_ext(&e, VIDEO_EXTENSIONS) {
                    out.inputs.push(Input::Video { path: e });
                }
            }
            if out.inputs.len() == before {
                out.failures
                    .push(Failure::new(p, "folder holds no JPEG, PNG or video files"));
            }
        } else if has_ext(p, &["json"]) {
            let opts = railwatch_data::coco::LoadOptions {
                images_dir: images_dir.map(Path::to_path_buf),
                check_files: false,
            };
            match railwatch_data::coco::load(p, &opts) {
                Ok(loaded) => {
                    for w in &loaded.warnings {
                        tracing::warn!("{w}");
                    }
                    let ds = loaded.dataset;
                    for img in &ds.images {
                        out.inputs.push(Input::Image {
                            path: ds.image_path(img),
                            image_id: Some(img.id),
                        });
                    }
                    out.datasets.push(ds);
                }
                Err(e) => out.failures.push(Failure::new(p, e)),
            }
        } else if has_ext(p, VIDEO_EXTENSIONS) {
            out.inputs.push(Input::Video { path: p.clone() });
        } else if p.exists() {
            out.inputs.push(Input::Image {
                path: p.clone(),
                image_id: None,
            });
        } else {
            out.failures.push(Failure::new(p, "no such file or folder"));
        }
    }
    out
}
