//! YOLO labels: a folder of `.txt` files, one per image, plus `classes.txt`.
//!
//! Each line of a label file is `class cx cy w h`: a 0-based class index
//! into `classes.txt` (one name per line; `obj.names` is accepted too) and
//! the box centre and size as fractions of the image width and height. The
//! format stores no image size, so the reader opens each image's header
//! ([`railwatch_core::image_io::dimensions`]); images are looked for in
//! `LoadOptions::images_dir`, else in the `images/` folder that YOLO layouts
//! keep beside `labels/`, else beside the label files.
//!
//! Category ids are the class index plus one. YOLO has no ids, no
//! don't-care flag and no extra fields: the writer leaves ignored boxes out
//! and says so in its warnings. An image without boxes gets an empty file so
//! that it survives a round trip.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use railwatch_core::{fsutil, image_io, Annotation, BBox, Category, Dataset, ImageRecord};
use serde_json::Map;

use crate::common::{self, Dropped};
use crate::error::{DataError, Problem};
use crate::format::{LoadOptions, Loaded};
use crate::validate::{validate, Warning};
use crate::voc::label_path;

/// The class-name file written and looked for first.
pub const CLASSES_FILE: &str = "classes.txt";
/// The Darknet spelling of the class-name file, also accepted.
pub const DARKNET_NAMES_FILE: &str = "obj.names";
/// Image extensions looked for next to a label file, in this order.
pub const IMAGE_EXTENSIONS: &[&str] = &["jpg", "jpeg", "png", "JPG", "JPEG", "PNG"];
/// Decimal places of the normalised coordinates written.
const DECIMALS: usize = 6;

/// One line of a YOLO label file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YoloBox {
    /// 0-based index into the class names.
    pub class: usize,
    /// Centre and size as fractions of the image width and height.
    pub cx: f32,
    pub cy: f32,
    pub w: f32,
    pub h: f32,
}

impl YoloBox {
    /// The box in pixels of a `width` x `height` image.
    pub fn to_bbox(&self, width: u32, height: u32) -> BBox {
        let (iw, ih) = (width as f32, height as f32);
        BBox::new(
            (self.cx - 0.5 * self.w) * iw,
            (self.cy - 0.5 * self.h) * ih,
            self.w * iw,
            self.h * ih,
        )
    }
}

fn line_err(path: &Path, line: usize, message: String) -> DataError {
    DataError::Syntax {
        path: path.to_path_buf(),
        line,
        column: 0,
        message,
    }
}

/// Parses the text of one label file; `path` names it in errors.
///
/// Blank lines are skipped.
///
/// # Errors
/// [`DataError::Syntax`] naming the file and line for a line without exactly
/// five fields, a class that is not a non-negative integer, or a coordinate
/// that is not a finite number.
pub fn parse_labels(text: &str, path: &Path) -> Result<Vec<YoloBox>, DataError> {
    let mut out = Vec::new();
    for (i, line) in common::strip_bom(text).lines().enumerate() {
        let n = i + 1;
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != 5 {
            return Err(line_err(
                path,
                n,
                format!(
                    "expected 5 fields `class cx cy w h`, found {}",
                    fields.len()
                ),
            ));
        }
        let class = fields[0].parse::<usize>().map_err(|_| {
            line_err(
                path,
                n,
                format!(
                    "class must be a non-negative integer, found {:?}",
                    fields[0]
                ),
            )
        })?;
        let mut v = [0f32; 4];
        for (k, (slot, name)) in v.iter_mut().zip(["cx", "cy", "w", "h"]).enumerate() {
            let x =
                common::parse_num::<f32>(fields[k + 1], name).map_err(|m| line_err(path, n, m))?;
            if !x.is_finite() {
                return Err(line_err(path, n, format!("{name} is not finite")));
            }
            *slot = x;
        }
        out.push(YoloBox {
            class,
            cx: v[0],
            cy: v[1],
            w: v[2],
            h: v[3],
        });
    }
    Ok(out)
}

/// Parses a class-name file: one name per line, blank lines skipped, names trimmed.
pub fn parse_classes(text: &str) -> Vec<String> {
    common::strip_bom(text)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect()
}

/// Where the images of label folder `dir` are, by YOLO convention.
fn images_root(dir: &Path, opts: &LoadOptions) -> PathBuf {
    if let Some(d) = &opts.images_dir {
        return d.clone();
    }
    let parts: Vec<Component> = dir.components().collect();
    if let Some(i) = parts.iter().rposition(|c| c.as_os_str() == "labels") {
        let mut p = PathBuf::new();
        for (k, c) in parts.iter().enumerate() {
            p.push(if k == i {
                "images".as_ref()
            } else {
                c.as_os_str()
            });
        }
        if p.is_dir() {
            return p;
        }
    }
    dir.to_path_buf()
}

/// Reads a YOLO label folder (searched recursively).
///
/// # Errors
/// [`DataError::Io`] (including a missing `classes.txt`), [`DataError::Syntax`]
/// naming the label file and line, [`DataError::Field`] when an image is not
/// found or a class index is beyond the class list, [`DataError::Image`]
/// when an image header cannot be read, and [`DataError::Invalid`] for
/// validation problems.
pub fn load(dir: &Path, opts: &LoadOptions) -> Result<Loaded, DataError> {
    let classes_path = [CLASSES_FILE, DARKNET_NAMES_FILE]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.is_file())
        .unwrap_or_else(|| dir.join(CLASSES_FILE));
    let classes_text =
        std::fs::read_to_string(&classes_path).map_err(|e| DataError::io(&classes_path, e))?;
    let classes = parse_classes(&classes_text);
    let root = images_root(dir, opts);
    let mut ds = Dataset {
        categories: classes
            .iter()
            .zip(1u64..)
            .map(|(name, id)| Category {
                id,
                name: name.clone(),
                supercategory: None,
                extra: Map::new(),
            })
            .collect(),
        root: root.clone(),
        ..Default::default()
    };
    let files = common::files_with_ext(dir, "txt")?;
    let label_files = files.iter().filter(|f| {
        let top = f.components().count() == 1;
        !(top && (f.as_os_str() == CLASSES_FILE || f.as_os_str() == DARKNET_NAMES_FILE))
    });
    for (rel, id) in label_files.zip(1u64..) {
        let file = dir.join(rel);
        let text = std::fs::read_to_string(&file).map_err(|e| DataError::io(&file, e))?;
        let boxes = parse_labels(&text, &file)?;
        let image_rel = IMAGE_EXTENSIONS
            .iter()
            .map(|ext| rel.with_extension(ext))
            .find(|p| root.join(p).is_file())
            .ok_or_else(|| DataError::Field {
                path: file.clone(),
                record: format!("labels {}", rel.display()),
                message: format!(
                    "no image {} with extension jpg/jpeg/png in {} (set the images folder)",
                    rel.with_extension("*").display(),
                    root.display()
                ),
            })?;
        let (width, height) = image_io::dimensions(&root.join(&image_rel))?;
        for (k, b) in boxes.iter().enumerate() {
            if b.class >= classes.len() {
                return Err(line_err(
                    &file,
                    nth_box_line(&text, k),
                    format!(
                        "class {} but {} lists {} class(es)",
                        b.class,
                        classes_path.display(),
                        classes.len()
                    ),
                ));
            }
            ds.annotations.push(Annotation {
                id: ds.annotations.len() as u64 + 1,
                image_id: id,
                category_id: b.class as u64 + 1,
                bbox: b.to_bbox(width, height),
                area: None,
                iscrowd: false,
                ignore: false,
                extra: Map::new(),
            });
        }
        ds.images.push(ImageRecord {
            id,
            file_name: image_rel.to_string_lossy().replace('\\', "/"),
            width,
            height,
            extra: Map::new(),
        });
    }
    let warnings = validate(&mut ds, dir, opts.check_files)?;
    Ok(Loaded {
        dataset: ds,
        warnings,
    })
}

/// The 1-based line of the `k`-th non-blank line of `text`.
fn nth_box_line(text: &str, k: usize) -> usize {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .nth(k)
        .map_or(0, |(i, _)| i + 1)
}

/// Writes `ds` as YOLO labels under `dir`: `classes.txt` (categories in id
/// order) and one `.txt` per image (`frames/a.jpg` -> `dir/frames/a.txt`).
/// Images are not copied.
///
/// # Errors
/// [`DataError::Invalid`] when two images would share a label file, an image
/// has an empty size, or a box's category is unknown; [`DataError::Write`].
pub fn save(ds: &Dataset, dir: &Path) -> Result<Vec<Warning>, DataError> {
    let mut dropped = Dropped::default();
    let mut cats: Vec<&Category> = ds.categories.iter().collect();
    cats.sort_by_key(|c| c.id);
    let mut problems = Vec::new();
    let mut outputs = Vec::new();
    let mut used: HashSet<PathBuf> = HashSet::from([PathBuf::from(CLASSES_FILE)]);
    let mut n_ignored = 0;
    for img in &ds.images {
        let rec = format!("image {} ({:?})", img.id, img.file_name);
        let rel = label_path(&img.file_name, "txt");
        if !used.insert(rel.clone()) {
            problems.push(Problem {
                record: rec,
                message: format!("another file is also written to {}", rel.display()),
            });
            continue;
        }
        if img.width == 0 || img.height == 0 {
            problems.push(Problem {
                record: rec,
                message: "image size is empty, boxes cannot be normalised".into(),
            });
            continue;
        }
        for k in img.extra.keys() {
            dropped.image_field(k);
        }
        let (iw, ih) = (img.width as f32, img.height as f32);
        let mut text = String::new();
        for a in ds.annotations_of(img.id) {
            for k in a.extra.keys() {
                dropped.annotation_field(k);
            }
            if a.is_ignored() {
                n_ignored += 1;
                continue;
            }
            let Some(class) = cats.iter().position(|c| c.id == a.category_id) else {
                problems.push(Problem {
                    record: format!("annotation {} (image {})", a.id, a.image_id),
                    message: format!("unknown category id {}", a.category_id),
                });
                continue;
            };
            let c = a.bbox.center();
            // Writing to a String cannot fail.
            let _ = writeln!(
                text,
                "{class} {:.d$} {:.d$} {:.d$} {:.d$}",
                c.x / iw,
                c.y / ih,
                a.bbox.w / iw,
                a.bbox.h / ih,
                d = DECIMALS
            );
        }
        outputs.push((dir.join(rel), text));
    }
    if !problems.is_empty() {
        return Err(DataError::Invalid {
            path: dir.to_path_buf(),
            problems,
        });
    }
    if n_ignored > 0 {
        dropped.other(&format!(
            "YOLO has no don't-care flag: {n_ignored} ignored/crowd box(es) left out"
        ));
    }
    let mut classes = String::new();
    for c in &cats {
        let _ = writeln!(classes, "{}", c.name);
    }
    fsutil::write_atomic(&dir.join(CLASSES_FILE), classes.as_bytes())?;
    for (p, text) in outputs {
        fsutil::write_atomic(&p, text.as_bytes())?;
    }
    Ok(dropped.into_warnings(dir, "YOLO"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_lines_and_skips_blanks() {
        let b = parse_labels(
            "0 0.5 0.5 0.1 0.2\n\n  1 0.25 0.75 0.5 0.5  \n",
            Path::new("a.txt"),
        )
        .unwrap();
        assert_eq!(b.len(), 2);
        assert_eq!(b[1].class, 1);
        assert_eq!(b[0].to_bbox(100, 50), BBox::new(45.0, 20.0, 10.0, 10.0));
    }

    #[test]
    fn bad_lines_name_file_and_line() {
        let e = parse_labels("0 0.5 0.5 0.1 0.2\n0 0.5 0.5 0.1\n", Path::new("a.txt")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.txt:2: expected 5 fields `class cx cy w h`, found 4"
        );
        let e = parse_labels("-1 0.5 0.5 0.1 0.2", Path::new("a.txt")).unwrap_err();
        assert!(e.to_string().starts_with("a.txt:1: class"), "{e}");
        let e = parse_labels("0 0.5 nan 0.1 0.2", Path::new("a.txt")).unwrap_err();
        assert!(e.to_string().contains("cy"), "{e}");
        let e = parse_labels("0 0.5 x 0.1 0.2", Path::new("a.txt")).unwrap_err();
        assert!(e.to_string().contains("cy must be a number"), "{e}");
    }

    #[test]
    fn class_beyond_the_list_is_an_error_with_its_line() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(CLASSES_FILE), "guardrail_post\n").unwrap();
        std::fs::write(
            dir.path().join("a.txt"),
            "\n0 0.5 0.5 0.1 0.1\n3 0.5 0.5 0.1 0.1\n",
        )
        .unwrap();
        image::RgbImage::new(40, 20)
            .save(dir.path().join("a.png"))
            .unwrap();
        let e = load(dir.path(), &LoadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("a.txt:3: class 3"), "{e}");
        std::fs::remove_file(dir.path().join("a.png")).unwrap();
        let e = load(dir.path(), &LoadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("no image"), "{e}");
        std::fs::remove_file(dir.path().join(CLASSES_FILE)).unwrap();
        let e = load(dir.path(), &LoadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("classes.txt"), "{e}");
    }

    #[test]
    fn finds_images_in_the_sibling_images_folder() {
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("labels/train");
        let images = dir.path().join("images/train");
        std::fs::create_dir_all(&labels).unwrap();
        std::fs::create_dir_all(&images).unwrap();
        std::fs::write(labels.join(CLASSES_FILE), "guardrail_post\n").unwrap();
        std::fs::write(labels.join("a.txt"), "0 0.5 0.5 0.5 0.5\n").unwrap();
        image::RgbImage::new(40, 20)
            .save(images.join("a.jpg"))
            .unwrap();
        let l = load(&labels, &LoadOptions::default()).unwrap();
        assert_eq!(l.dataset.root, images);
        assert_eq!(l.dataset.images[0].file_name, "a.jpg");
        assert_eq!(
            l.dataset.annotations[0].bbox,
            BBox::new(10.0, 5.0, 20.0, 10.0)
        );
    }
}
