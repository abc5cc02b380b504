//! The label formats railwatch reads and writes, and telling them apart.
//!
//! [`Format`] names a format; [`detect_format`] tells which one a path holds
//! (file or folder, extension, then the content: JSON object, XML root
//! element, `classes.txt`); [`load_any`] and [`save_as`] dispatch to the
//! format modules. [`rebase_file_names`] keeps image paths valid when labels
//! are written to another folder. The formats themselves live in
//! [`crate::coco`], [`crate::voc`], [`crate::yolo`] and [`crate::cvat`].

use std::io::Read;
use std::path::{Component, Path, PathBuf};

use quick_xml::events::Event;
use quick_xml::Reader;
use railwatch_core::Dataset;
use serde::{Deserialize, Serialize};

use crate::error::DataError;
use crate::validate::Warning;
use crate::{coco, common, cvat, voc, yolo};

/// How many bytes of a file are read to recognise its format.
const SNIFF_BYTES: u64 = 64 * 1024;

/// A label format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// One COCO detection JSON file (railwatch's own format).
    Coco,
    /// A folder of Pascal VOC XML files, one per image.
    Voc,
    /// A folder of YOLO `.txt` files plus `classes.txt`.
    Yolo,
    /// One CVAT "for images 1.1" XML file.
    Cvat,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Coco => "COCO",
            Format::Voc => "Pascal VOC",
            Format::Yolo => "YOLO",
            Format::Cvat => "CVAT",
        })
    }
}

/// How labels are read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadOptions {
    /// Folder the images are in, when it is not the format's usual place (the
    /// label file's folder for COCO and CVAT; `JPEGImages/` or the annotation
    /// folder for VOC; `images/` or the label folder for YOLO).
    pub images_dir: Option<std::path::PathBuf>,
    /// Check that every image file exists and has the labelled size.
    pub check_files: bool,
}

/// A data set as read, with what was repaired on the way.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub dataset: railwatch_core::Dataset,
    /// Repairs made while reading (boxes clipped to their image, shapes skipped, ...).
    pub warnings: Vec<crate::validate::Warning>,
}

impl std::str::FromStr for Format {
    type Err = String;
    /// Parses `coco`, `voc`, `yolo` or `cvat` (any case).
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "coco" => Ok(Format::Coco),
            "voc" | "pascal" | "pascal-voc" => Ok(Format::Voc),
            "yolo" => Ok(Format::Yolo),
            "cvat" => Ok(Format::Cvat),
            other => Err(format!(
                "unknown label format {other:?} (coco, voc, yolo, cvat)"
            )),
        }
    }
}

fn unknown(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::UnknownFormat {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The name of the root element of an XML prefix, if one is found.
fn xml_root(prefix: &str) -> Option<String> {
    let mut r = Reader::from_str(prefix);
    loop {
        match r.read_event() {
            Ok(Event::Start(e) | Event::Empty(e)) => return Some(e.name().0.to_string()),
            Ok(Event::Eof) | Err(_) => return None,
            Ok(_) => {}
        }
    }
}

fn sniff_file(path: &Path) -> Result<Format, DataError> {
    let f = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut buf = Vec::new();
    f.take(SNIFF_BYTES)
        .read_to_end(&mut buf)
        .map_err(|e| DataError::io(path, e))?;
    let text = String::from_utf8_lossy(&buf);
    let body = text.trim_start_matches('\u{feff}').trim_start();
    match body.chars().next() {
        None => Err(unknown(path, "the file is empty")),
        Some('{') => Ok(Format::Coco),
        Some('[') => Err(unknown(
            path,
            "a JSON list: this looks like COCO detection results, not labels",
        )),
        Some('<') => match xml_root(body).as_deref() {
            Some("annotations") => Ok(Format::Cvat),
            Some("annotation") => Ok(Format::Voc),
            Some(other) => Err(unknown(
                path,
                format!("XML with root <{other}>: neither CVAT <annotations> nor VOC <annotation>"),
            )),
            None => Err(unknown(path, "XML without a readable root element")),
        },
        Some(_) if common::has_ext(path, "txt") => Err(unknown(
            path,
            "a text file: for YOLO labels give the folder holding classes.txt",
        )),
        Some(_) => Err(unknown(path, "neither JSON nor XML")),
    }
}

/// The folder a VOC or YOLO reader should read for folder `dir`: `dir`
/// itself, or its `Annotations/` (VOC) or `labels/` (YOLO) subfolder.
fn label_folder(dir: &Path, format: Format) -> PathBuf {
    let sub = match format {
        Format::Voc => "Annotations",
        Format::Yolo => "labels",
        _ => return dir.to_path_buf(),
    };
    let has_own = match format {
        Format::Voc => list(dir).iter().any(|p| common::has_ext(p, "xml")),
        _ => is_yolo_dir(dir),
    };
    if !has_own && dir.join(sub).is_dir() {
        dir.join(sub)
    } else {
        dir.to_path_buf()
    }
}

fn is_yolo_dir(dir: &Path) -> bool {
    dir.join(yolo::CLASSES_FILE).is_file() || dir.join(yolo::DARKNET_NAMES_FILE).is_file()
}

/// The files directly in `dir`, sorted (empty when unreadable).
fn list(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn sniff_dir(dir: &Path) -> Result<Format, DataError> {
    if is_yolo_dir(dir) {
        return Ok(Format::Yolo);
    }
    let xml = common::files_with_ext(dir, "xml")?;
    if let Some(x) = xml.first() {
        let x = dir.join(x);
        return match sniff_file(&x)? {
            Format::Voc => Ok(Format::Voc),
            found => Err(unknown(
                dir,
                format!(
                    "a folder holding {found} file {}: give the file itself",
                    x.display()
                ),
            )),
        };
    }
    if dir.join("Annotations").is_dir() {
        return Ok(Format::Voc);
    }
    if is_yolo_dir(&dir.join("labels")) {
        return Ok(Format::Yolo);
    }
    if !common::files_with_ext(dir, "txt")?.is_empty() {
        return Ok(Format::Yolo);
    }
    if let Some(j) = list(dir).iter().find(|p| common::has_ext(p, "json")) {
        return Err(unknown(
            dir,
            format!(
                "a folder holding {}: give the COCO file itself",
                j.display()
            ),
        ));
    }
    Err(unknown(
        dir,
        "no label files (.json, .xml, .txt with classes.txt) found",
    ))
}

/// Tells the label format of `path`: a COCO or CVAT file, or a VOC or YOLO folder.
///
/// Files are recognised by content (a JSON object is COCO; an XML root
/// `<annotations>` is CVAT, `<annotation>` a single VOC file). Folders holding
/// `classes.txt`/`obj.names` are YOLO; folders holding VOC XML files (at any
/// depth), or an `Annotations/` subfolder, are VOC; other folders holding
/// `.txt` files are YOLO.
///
/// # Errors
/// [`DataError::Io`] when the path cannot be read, [`DataError::UnknownFormat`]
/// saying what was found instead.
pub fn detect_format(path: &Path) -> Result<Format, DataError> {
    let meta = std::fs::metadata(path).map_err(|e| DataError::io(path, e))?;
    if meta.is_dir() {
        sniff_dir(path)
    } else {
        sniff_file(path)
    }
}

/// Reads labels in any format, validated.
///
/// With `format` given, the path must hold that format (when it can be
/// recognised at all); without it, [`detect_format`] decides.
///
/// # Errors
/// [`DataError::WrongFormat`] when the path holds another format than the one
/// named, [`DataError::UnknownFormat`], and the errors of the format's `load`.
///
/// # Example
/// ```no_run
/// use railwatch_data::{format::load_any, LoadOptions};
/// let loaded = load_any("labels/".as_ref(), None, &LoadOptions::default())?;
/// println!("{} boxes", loaded.dataset.annotations.len());
/// # Ok::<(), railwatch_data::DataError>(())
/// ```
pub fn load_any(
    path: &Path,
    format: Option<Format>,
    opts: &LoadOptions,
) -> Result<Loaded, DataError> {
    let detected = detect_format(path);
    let fmt = match (format, detected) {
        (Some(f), Ok(d)) if f != d => {
            return Err(DataError::WrongFormat {
                path: path.to_path_buf(),
                expected: f,
                found: d,
            })
        }
        (Some(f), _) => f,
        (None, Ok(d)) => d,
        (None, Err(e)) => return Err(e),
    };
    let is_dir = path.is_dir();
    match fmt {
        Format::Coco | Format::Cvat if is_dir => Err(unknown(
            path,
            format!("{fmt} labels are one file, and this is a folder"),
        )),
        Format::Coco => coco::load(path, opts),
        Format::Cvat => cvat::load(path, opts),
        Format::Voc => voc::load(&label_folder(path, fmt), opts),
        Format::Yolo if !is_dir => Err(unknown(
            path,
            "YOLO labels are a folder, and this is a file",
        )),
        Format::Yolo => yolo::load(&label_folder(path, fmt), opts),
    }
}

/// Writes `ds` in `format`: a file for COCO and CVAT, a folder for VOC and YOLO.
///
/// Returns warnings naming what the format could not carry (extra fields,
/// ignored boxes in YOLO). Image files are not copied; see
/// [`rebase_file_names`] for COCO and CVAT files written to another folder.
///
/// # Errors
/// The errors of the format's `save`.
pub fn save_as(ds: &Dataset, format: Format, out: &Path) -> Result<Vec<Warning>, DataError> {
    match format {
        Format::Coco => coco::save(ds, out).map(|()| Vec::new()),
        Format::Cvat => cvat::save(ds, out),
        Format::Voc => voc::save(ds, out),
        Format::Yolo => yolo::save(ds, out),
    }
}

/// Converts labels from one format to another: [`load_any`], then, for COCO
/// and CVAT output, [`rebase_file_names`] onto the output file's folder, then
/// [`save_as`]. Returns the reader's and the writer's warnings.
///
/// VOC and YOLO outputs keep `file_name`s relative to the input's image
/// folder (their label files are named after them); read them back with
/// `LoadOptions::images_dir` set to that folder.
///
/// # Errors
/// Those of [`load_any`] and [`save_as`].
///
/// # Example
/// ```no_run
/// use railwatch_data::{format::convert, Format, LoadOptions};
/// for w in convert("labels.xml".as_ref(), None, Format::Coco, "labels.json".as_ref(), &LoadOptions::default())? {
///     eprintln!("warning: {w}");
/// }
/// # Ok::<(), railwatch_data::DataError>(())
/// ```
pub fn convert(
    input: &Path,
    from: Option<Format>,
    to: Format,
    out: &Path,
    opts: &LoadOptions,
) -> Result<Vec<Warning>, DataError> {
    let Loaded {
        mut dataset,
        mut warnings,
    } = load_any(input, from, opts)?;
    if matches!(to, Format::Coco | Format::Cvat) {
        let dir = out.parent().map(Path::to_path_buf).unwrap_or_default();
        rebase_file_names(&mut dataset, &dir);
    }
    warnings.extend(save_as(&dataset, to, out)?);
    Ok(warnings)
}

/// Rewrites relative `file_name`s so that they still name the same images
/// when resolved against `new_root` instead of `ds.root`, and sets `ds.root`.
///
/// Use it before writing a COCO or CVAT file into another folder than the one
/// the labels came from (pass the output file's folder). Paths are made
/// absolute lexically (no file system access); where no relative path exists
/// the absolute one is written.
pub fn rebase_file_names(ds: &mut Dataset, new_root: &Path) {
    let (Ok(old), Ok(new)) = (std::path::absolute(&ds.root), std::path::absolute(new_root)) else {
        return;
    };
    let old = normalise(&old);
    let new = normalise(&new);
    for img in &mut ds.images {
        let p = Path::new(&img.file_name);
        if p.is_absolute() {
            continue;
        }
        let target = normalise(&old.join(p));
        let rel = relative(&target, &new).unwrap_or(target);
        img.file_name = rel.to_string_lossy().replace('\\', "/");
    }
    ds.root = new_root.to_path_buf();
}

/// Removes `.` and resolves `..` lexically.
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// `target` relative to `base` (both absolute and normalised), if they share a root.
fn relative(target: &Path, base: &Path) -> Option<PathBuf> {
    let t: Vec<Component> = target.components().collect();
    let b: Vec<Component> = base.components().collect();
    if t.first() != b.first() {
        return None;
    }
    let common = t.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c);
    }
    Some(out)
}
