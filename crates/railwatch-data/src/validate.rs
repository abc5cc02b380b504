//! Checks a loaded [`Dataset`] for the mistakes labelling tools and scripts make.
//!
//! [`validate`] is run by every reader after parsing. It refuses (all problems
//! at once, each naming the image or annotation id):
//! duplicate image, annotation or category ids; images of zero width or
//! height; annotations of unknown images or categories; boxes with a
//! non-finite coordinate or a size that is not positive; boxes entirely
//! outside their image; and, when asked, image files that are missing or whose
//! size differs from the labelled one.
//!
//! Boxes partly outside their image are clipped to it with a [`Warning`].
//! Overshoots under [`CLIP_SILENT_PX`] (rounding in a format conversion) are
//! clipped without a warning. Nothing here reads labels from disk.

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use railwatch_core::{image_io, Dataset};

use crate::error::{DataError, Problem};

/// Boxes overshooting their image by less than this many pixels are clipped silently.
pub const CLIP_SILENT_PX: f32 = 1e-3;

/// Something in the labels that was repaired or dropped rather than refused.
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    /// The label file concerned.
    pub path: PathBuf,
    /// The record concerned, for example `annotation 12 (image 3 "a.jpg")`.
    pub record: String,
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {}: {}",
            self.path.display(),
            self.record,
            self.message
        )
    }
}

/// Validates `ds` (read from `path`) in place, clipping boxes that stick out of their image.
///
/// With `check_files`, every image file must exist under the data set's root
/// and have the labelled size (read from its header only).
///
/// # Errors
/// [`DataError::Invalid`] listing every problem found; `ds` may have had boxes
/// clipped already.
pub fn validate(
    ds: &mut Dataset,
    path: &Path,
    check_files: bool,
) -> Result<Vec<Warning>, DataError> {
    let mut problems = Vec::new();
    let mut warnings = Vec::new();
    let mut images: HashMap<u64, (u32, u32, String)> = HashMap::new();
    for img in &ds.images {
        let rec = format!("image {} ({:?})", img.id, img.file_name);
        if images
            .insert(img.id, (img.width, img.height, img.file_name.clone()))
            .is_some()
        {
            problems.push(Problem {
                record: rec.clone(),
                message: "duplicate image id".into(),
            });
        }
        if img.width == 0 || img.height == 0 {
            problems.push(Problem {
                record: rec.clone(),
                message: format!("image size {}x{} is empty", img.width, img.height),
            });
        }
        if check_files {
            check_file(ds, img, &rec, &mut problems);
        }
    }
    let mut cats = HashSet::new();
    for c in &ds.categories {
        if !cats.insert(c.id) {
            problems.push(Problem {
                record: format!("category {} ({:?})", c.id, c.name),
                message: "duplicate category id".into(),
            });
        }
    }
    let mut ann_ids = HashSet::new();
    for a in &mut ds.annotations {
        let rec = match images.get(&a.image_id) {
            Some((_, _, name)) => format!("annotation {} (image {} {:?})", a.id, a.image_id, name),
            None => format!("annotation {} (image {})", a.id, a.image_id),
        };
        let mut problem = |message: String| {
            problems.push(Problem {
                record: rec.clone(),
                message,
            })
        };
        if !ann_ids.insert(a.id) {
            problem("duplicate annotation id".into());
        }
        if !cats.contains(&a.category_id) {
            problem(format!("unknown category id {}", a.category_id));
        }
        let b = a.bbox;
        if ![b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite()) {
            problem(format!(
                "box {:?} has a non-finite coordinate",
                b.to_array()
            ));
            continue;
        }
        if b.w <= 0.0 || b.h <= 0.0 {
            problem(format!(
                "box {:?} has a size that is not positive",
                b.to_array()
            ));
            continue;
        }
        let Some(&(w, h, _)) = images.get(&a.image_id) else {
            problem("refers to an image id that is not in the file".into());
            continue;
        };
        if w == 0 || h == 0 || b.is_inside(w, h) {
            continue;
        }
        match b.clip(w, h) {
            None => problem(format!(
                "box {:?} lies entirely outside the {w}x{h} image",
                b.to_array()
            )),
            Some(c) => {
                let overshoot = (c.x - b.x)
                    .max(c.y - b.y)
                    .max(b.x2() - c.x2())
                    .max(b.y2() - c.y2());
                if overshoot >= CLIP_SILENT_PX {
                    warnings.push(Warning {
                        path: path.to_path_buf(),
                        record: rec.clone(),
                        message: format!(
                            "box {:?} extends outside the {w}x{h} image; clipped to {:?}",
                            b.to_array(),
                            c.to_array()
                        ),
                    });
                }
                a.bbox = c;
            }
        }
    }
    if problems.is_empty() {
        Ok(warnings)
    } else {
        Err(DataError::Invalid {
            path: path.to_path_buf(),
            problems,
        })
    }
}

fn check_file(
    ds: &Dataset,
    img: &railwatch_core::ImageRecord,
    rec: &str,
    problems: &mut Vec<Problem>,
) {
    let file = ds.image_path(img);
    if !file.is_file() {
        problems.push(Problem {
            record: rec.to_string(),
            message: format!("image file {} not found", file.display()),
        });
        return;
    }
    match image_io::dimensions(&file) {
        Ok((w, h)) if (w, h) != (img.width, img.height) => problems.push(Problem {
            record: rec.to_string(),
            message: format!(
                "image file {} is {w}x{h} but labelled {}x{}",
                file.display(),
                img.width,
                img.height
            ),
        }),
        Ok(_) => {}
        Err(e) => problems.push(Problem {
            record: rec.to_string(),
            message: e.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use railwatch_core::{Annotation, BBox, ImageRecord};
    use serde_json::Map;

    fn ds() -> Dataset {
        let mut ds = Dataset::new_posts();
        ds.images.push(ImageRecord {
            id: 1,
            file_name: "a.png".into(),
            width: 100,
            height: 50,
            extra: Map::new(),
        });
        ds
    }

    fn ann(id: u64, image_id: u64, bbox: BBox) -> Annotation {
        Annotation {
            id,
            image_id,
            category_id: 1,
            bbox,
            area: None,
            iscrowd: false,
            ignore: false,
            extra: Map::new(),
        }
    }

    fn problems(ds: &mut Dataset) -> Vec<Problem> {
        match validate(ds, Path::new("l.json"), false) {
            Err(DataError::Invalid { problems, .. }) => problems,
            other => panic!("expected problems, got {other:?}"),
        }
    }

    #[test]
    fn a_clean_dataset_passes() {
        let mut d = ds();
        d.annotations
            .push(ann(1, 1, BBox::new(0.0, 0.0, 100.0, 50.0)));
        assert!(validate(&mut d, Path::new("l.json"), false)
            .unwrap()
            .is_empty());
    }

    #[test]
    fn boxes_partly_outside_are_clipped_with_a_warning() {
        let mut d = ds();
        d.annotations
            .push(ann(7, 1, BBox::new(90.0, 40.0, 20.0, 20.0)));
        d.annotations
            .push(ann(8, 1, BBox::new(0.0, 0.0, 100.0001, 50.0)));
        let w = validate(&mut d, Path::new("l.json"), false).unwrap();
        assert_eq!(w.len(), 1, "rounding-size overshoot is silent: {w:?}");
        assert!(w[0].record.contains("annotation 7") && w[0].record.contains("image 1"));
        assert_eq!(d.annotations[0].bbox, BBox::new(90.0, 40.0, 10.0, 10.0));
        assert_eq!(d.annotations[1].bbox.x2(), 100.0);
    }

    #[test]
    fn every_problem_is_reported_with_its_id() {
        let mut d = ds();
        d.images.push(d.images[0].clone()); // duplicate image id 1
        d.images.push(ImageRecord {
            id: 2,
            file_name: "z.png".into(),
            width: 0,
            height: 10,
            extra: Map::new(),
        });
        d.annotations = vec![
            ann(1, 1, BBox::new(200.0, 0.0, 5.0, 5.0)), // fully outside
            ann(1, 1, BBox::new(0.0, 0.0, 5.0, 5.0)),   // duplicate id
            ann(3, 9, BBox::new(0.0, 0.0, 5.0, 5.0)),   // unknown image
            ann(4, 1, BBox::new(0.0, 0.0, 0.0, 5.0)),   // zero width
            ann(5, 1, BBox::new(f32::NAN, 0.0, 5.0, 5.0)), // NaN
            ann(6, 1, BBox::new(0.0, 0.0, f32::INFINITY, 5.0)),
            ann(7, 1, BBox::new(0.0, 0.0, -3.0, 5.0)),
        ];
        d.annotations.push(Annotation {
            category_id: 42,
            ..ann(8, 1, BBox::new(0.0, 0.0, 5.0, 5.0))
        });
        let p = problems(&mut d);
        let has = |rec: &str, msg: &str| {
            p.iter()
                .any(|x| x.record.starts_with(rec) && x.message.contains(msg))
        };
        assert!(has("image 1", "duplicate image id"), "{p:?}");
        assert!(has("image 2", "empty"));
        assert!(has("annotation 1 ", "entirely outside"));
        assert!(has("annotation 1 ", "duplicate annotation id"));
        assert!(has("annotation 3 (image 9)", "not in the file"));
        assert!(has("annotation 4", "not positive"));
        assert!(has("annotation 5", "non-finite"));
        assert!(has("annotation 6", "non-finite"));
        assert!(has("annotation 7", "not positive"));
        assert!(has("annotation 8", "unknown category id 42"));
        assert_eq!(p.len(), 10);
    }

    #[test]
    fn missing_and_mis_sized_files_are_found() {
        let dir = tempfile::tempdir().unwrap();
        let mut d = ds();
        d.root = dir.path().to_path_buf();
        let p = validate(&mut d.clone(), Path::new("l.json"), true).unwrap_err();
        assert!(p.to_string().contains("not found"), "{p}");
        image::RgbImage::new(100, 50)
            .save(dir.path().join("a.png"))
            .unwrap();
        assert!(validate(&mut d.clone(), Path::new("l.json"), true).is_ok());
        d.images[0].width = 99;
        let e = validate(&mut d, Path::new("l.json"), true).unwrap_err();
        assert!(
            e.to_string().contains("is 100x50 but labelled 99x50"),
            "{e}"
        );
    }
}
