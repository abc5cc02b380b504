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
    /// The failure of `input`. Errors that already begin with the input's path
    /// (image decoding names its file) keep only what follows, so that a report
    /// line `input: error` names the file once.
    pub fn new(input: &Path, error: impl std::fmt::Display) -> Self {
        let input = input.display().to_string();
        let error = error.to_string();
        let error = match error
            .strip_prefix(input.as_str())
            .and_then(|r| r.strip_prefix(": "))
        {
            Some(rest) if !rest.is_empty() => rest.to_string(),
            _ => error,
        };
        Self { input, error }
    }
}

#[cfg(test)]
mod failure_tests {
    use super::*;

    #[test]
    fn a_failure_names_its_file_once() {
        let p = Path::new("/data/a b.jpg");
        let f = Failure::new(p, "/data/a b.jpg: not a supported image");
        assert_eq!(
            (f.input.as_str(), f.error.as_str()),
            ("/data/a b.jpg", "not a supported image")
        );
        // Other messages, and a path that is only a prefix of another, are kept whole.
        assert_eq!(
            Failure::new(p, "cannot read folder").error,
            "cannot read folder"
        );
        let other = Failure::new(Path::new("/data/a"), "/data/a b.jpg: broken");
        assert_eq!(other.error, "/data/a b.jpg: broken");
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
