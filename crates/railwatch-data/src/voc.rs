//! Pascal VOC labels: a folder of XML files, one per image.
//!
//! Each file is `<annotation>` with `<filename>`, `<size><width><height>` and
//! one `<object>` per box (`<name>`, `<bndbox><xmin><ymin><xmax><ymax>`,
//! `<difficult>`, `<truncated>`, `<pose>`, `<occluded>`). VOC pixel
//! coordinates are 1-based and inclusive: a box `x, y, w, h` is written as
//! `xmin = x + 1`, `xmax = x + w` (rounded to whole pixels) and read back the
//! same way, so a round trip moves an edge by at most half a pixel.
//!
//! `difficult` maps to railwatch's `ignore` flag; `truncated`, `pose` and
//! `occluded` are kept as annotation fields. VOC has no ids: images are
//! numbered in file-name order, annotations in reading order, categories by
//! first appearance (`guardrail_post` first). Other fields cannot be written
//! and are reported in the writer's warnings.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use railwatch_core::{fsutil, image_io, Annotation, BBox, Dataset, ImageRecord};
use serde_json::{Map, Value};

use crate::common::{self, Dropped};
use crate::error::{DataError, Problem};
use crate::format::{LoadOptions, Loaded};
use crate::validate::{validate, Warning};
use crate::xml::{esc, line_col, parse_xml, Element};

/// Folder holding the images in the standard VOC layout, next to `Annotations/`.
pub const VOC_IMAGES_DIR: &str = "JPEGImages";

/// One object of a VOC file.
#[derive(Debug, Clone, PartialEq)]
pub struct VocObject {
    pub name: String,
    /// The box in railwatch's 0-based `x, y, w, h`.
    pub bbox: BBox,
    pub difficult: bool,
    pub truncated: bool,
    pub occluded: Option<bool>,
    pub pose: Option<String>,
}

/// One parsed VOC XML file.
#[derive(Debug, Clone, PartialEq)]
pub struct VocFile {
    /// `<filename>` (or the last part of `<path>` when there is no `<filename>`).
    pub filename: String,
    /// `<size>`; 0 when absent.
    pub width: u32,
    pub height: u32,
    pub objects: Vec<VocObject>,
}

fn field_err(path: &Path, text: &str, el: &Element, message: String) -> DataError {
    let (line, column) = line_col(text, el.offset);
    DataError::Syntax {
        path: path.to_path_buf(),
        line,
        column,
        message,
    }
}

fn coord(path: &Path, text: &str, bb: &Element, name: &str) -> Result<f32, DataError> {
    let s = bb
        .child_text(name)
        .ok_or_else(|| field_err(path, text, bb, format!("<bndbox> has no <{name}>")))?;
    common::parse_num::<f32>(s, &format!("<{name}>"))
        .map_err(|m| field_err(path, text, bb.child(name).unwrap_or(bb), m))
}

/// Parses one VOC XML document from memory; `path` names it in errors.
///
/// # Errors
/// [`DataError::Syntax`] with line and column for malformed XML, a root that is
/// not `<annotation>`, or an object without a name or a readable `<bndbox>`.
pub fn from_str(text: &str, path: &Path) -> Result<VocFile, DataError> {
    let text = common::strip_bom(text);
    let root = parse_xml(text, path)?;
    if root.name != "annotation" {
        return Err(field_err(
            path,
            text,
            &root,
            format!(
                "root element is <{}>, not a Pascal VOC <annotation>",
                root.name
            ),
        ));
    }
    let filename = match root.child_text("filename").filter(|s| !s.is_empty()) {
        Some(f) => f.to_string(),
        None => root
            .child_text("path")
            .and_then(|p| p.rsplit(['/', '\\']).next())
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .ok_or_else(|| field_err(path, text, &root, "no <filename> or <path>".into()))?,
    };
    let (mut width, mut height) = (0, 0);
    if let Some(size) = root.child("size") {
        for (name, out) in [("width", &mut width), ("height", &mut height)] {
            if let Some(s) = size.child_text(name) {
                *out = common::parse_num::<u32>(s, &format!("<{name}>"))
                    .map_err(|m| field_err(path, text, size, m))?;
            }
        }
    }
    let mut objects = Vec::new();
    for obj in root.children_named("object") {
        let name = obj
            .child_text("name")
            .filter(|s| !s.is_empty())
            .ok_or_else(|| field_err(path, text, obj, "<object> has no <name>".into()))?;
        let bb = obj.child("bndbox").ok_or_else(|| {
            field_err(path, text, obj, format!("object {name:?} has no <bndbox>"))
        })?;
        let x0 = coord(path, text, bb, "xmin")?;
        let y0 = coord(path, text, bb, "ymin")?;
        let x1 = coord(path, text, bb, "xmax")?;
        let y1 = coord(path, text, bb, "ymax")?;
        let flag = |n: &str| obj.child_text(n).is_some_and(common::truthy);
        objects.push(VocObject {
            name: name.to_string(),
            bbox: BBox::new(x0 - 1.0, y0 - 1.0, x1 - x0 + 1.0, y1 - y0 + 1.0),
            difficult: flag("difficult"),
            truncated: flag("truncated"),
            occluded: obj.child_text("occluded").map(common::truthy),
            pose: obj
                .child_text("pose")
                .filter(|p| !p.is_empty() && *p != "Unspecified")
                .map(str::to_string),
        });
    }
    Ok(VocFile {
        filename,
        width,
        height,
        objects,
    })
}

/// Reads a folder of VOC XML files (searched recursively), or a single file.
///
/// Images are looked for in `opts.images_dir`, else in a `JPEGImages/`
/// folder beside the annotation folder, else in the annotation folder itself.
/// A file without a `<size>` takes its size from the image's header.
///
/// # Errors
/// [`DataError::Io`], [`DataError::Syntax`] naming the XML file, line and
/// column, and [`DataError::Invalid`] for validation problems.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Loaded, DataError> {
    let (dir, files) = if path.is_file() {
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let name = path.file_name().map(PathBuf::from).unwrap_or_default();
        (dir, vec![name])
    } else {
        (path.to_path_buf(), common::files_with_ext(path, "xml")?)
    };
    let root = match &opts.images_dir {
        Some(d) => d.clone(),
        None => {
            let beside = dir.parent().map(|p| p.join(VOC_IMAGES_DIR));
            match beside {
                Some(b) if b.is_dir() => b,
                _ => dir.clone(),
            }
        }
    };
    let mut parsed = Vec::with_capacity(files.len());
    for rel in &files {
        let file = dir.join(rel);
        let text = std::fs::read_to_string(&file).map_err(|e| DataError::io(&file, e))?;
        let voc = from_str(&text, &file)?;
        let sub = rel.parent().unwrap_or(Path::new(""));
        let file_name = sub.join(&voc.filename).to_string_lossy().replace('\\', "/");
        parsed.push((file, file_name, voc));
    }
    let mut ds = Dataset {
        categories: common::categories_from_names(
            parsed
                .iter()
                .flat_map(|(_, _, v)| v.objects.iter().map(|o| o.name.as_str())),
        ),
        root: root.clone(),
        ..Default::default()
    };
    for ((file, file_name, voc), id) in parsed.into_iter().zip(1u64..) {
        let (mut width, mut height) = (voc.width, voc.height);
        if width == 0 || height == 0 {
            let img = root.join(&file_name);
            (width, height) = image_io::dimensions(&img).map_err(|e| DataError::Field {
                path: file.clone(),
                record: format!("image {file_name:?}"),
                message: format!("no <size> in the XML and the image cannot be read: {e}"),
            })?;
        }
        for o in voc.objects {
            let mut extra = Map::new();
            if o.truncated {
                extra.insert("truncated".into(), Value::Bool(true));
            }
            if let Some(occ) = o.occluded {
                extra.insert("occluded".into(), Value::Bool(occ));
            }
            if let Some(p) = o.pose {
                extra.insert("pose".into(), Value::String(p));
            }
            ds.annotations.push(Annotation {
                id: ds.annotations.len() as u64 + 1,
                image_id: id,
                category_id: common::category_id(&ds.categories, &o.name).unwrap_or(0),
                bbox: o.bbox,
                area: None,
                iscrowd: false,
                ignore: o.difficult,
                extra,
            });
        }
        ds.images.push(ImageRecord {
            id,
            file_name,
            width,
            height,
            extra: Map::new(),
        });
    }
    let warnings = validate(&mut ds, path, opts.check_files)?;
    Ok(Loaded {
        dataset: ds,
        warnings,
    })
}

/// The path of the label file for image `file_name`, relative to the output
/// folder, with extension `ext`; only plain path parts are kept (no `..`, no root).
pub(crate) fn label_path(file_name: &str, ext: &str) -> PathBuf {
    let p = Path::new(file_name);
    let mut out = PathBuf::new();
    for c in p.components() {
        if let Component::Normal(s) = c {
            out.push(s);
        }
    }
    if out.as_os_str().is_empty() {
        out.push("unnamed");
    }
    out.set_extension(ext);
    out
}

/// Writes `ds` as one VOC XML file per image under `dir` (atomically, file by file).
///
/// The XML for image `frames/a.jpg` is `dir/frames/a.xml`. Returns warnings
/// naming the fields VOC cannot carry.
///
/// # Errors
/// [`DataError::Invalid`] when two images would share an XML file or a box's
/// category is unknown; [`DataError::Write`] naming the file.
pub fn save(ds: &Dataset, dir: &Path) -> Result<Vec<Warning>, DataError> {
    let mut dropped = Dropped::default();
    let mut problems = Vec::new();
    let mut outputs = Vec::new();
    let mut used = HashSet::new();
    for img in &ds.images {
        let rel = label_path(&img.file_name, "xml");
        if !used.insert(rel.clone()) {
            problems.push(Problem {
                record: format!("image {} ({:?})", img.id, img.file_name),
                message: format!("another image is also written to {}", rel.display()),
            });
            continue;
        }
        for k in img.extra.keys() {
            dropped.image_field(k);
        }
        match to_xml(ds, img, &mut dropped) {
            Ok(xml) => outputs.push((dir.join(rel), xml)),
            Err(p) => problems.push(p),
        }
    }
    if !problems.is_empty() {
        return Err(DataError::Invalid {
            path: dir.to_path_buf(),
            problems,
        });
    }
    for (p, xml) in outputs {
        fsutil::write_atomic(&p, xml.as_bytes())?;
    }
    Ok(dropped.into_warnings(dir, "Pascal VOC"))
}

fn to_xml(ds: &Dataset, img: &ImageRecord, dropped: &mut Dropped) -> Result<String, Problem> {
    let p = Path::new(&img.file_name);
    let filename = p
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let folder = p.parent().and_then(|d| d.file_name()).map_or_else(
        || VOC_IMAGES_DIR.to_string(),
        |s| s.to_string_lossy().into_owned(),
    );
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(s, "<annotation>");
    let _ = writeln!(s, "\t<folder>{}</folder>", esc(&folder));
    let _ = writeln!(s, "\t<filename>{}</filename>", esc(&filename));
    let _ = writeln!(
        s,
        "\t<size>\n\t\t<width>{}</width>\n\t\t<height>{}</height>\n\t\t<depth>3</depth>\n\t</size>",
        img.width, img.height
    );
    let _ = writeln!(s, "\t<segmented>0</segmented>");
    for a in ds.annotations_of(img.id) {
        let name = common::category_name(ds, a.category_id).ok_or_else(|| Problem {
            record: format!("annotation {} (image {})", a.id, a.image_id),
            message: format!("unknown category id {}", a.category_id),
        })?;
        for k in a.extra.keys() {
            if !matches!(k.as_str(), "truncated" | "occluded" | "pose") {
                dropped.annotation_field(k);
            }
        }
        if a.iscrowd && !a.ignore {
            dropped.other("Pascal VOC has no crowd flag: crowd boxes written as difficult");
        }
        let flag = |k: &str| a.extra.get(k).and_then(Value::as_bool).unwrap_or(false);
        let pose = a
            .extra
            .get("pose")
            .and_then(Value::as_str)
            .unwrap_or("Unspecified");
        let xmin = a.bbox.x.round() + 1.0;
        let ymin = a.bbox.y.round() + 1.0;
        let xmax = a.bbox.x2().round().max(xmin);
        let ymax = a.bbox.y2().round().max(ymin);
        let _ = writeln!(s, "\t<object>");
        let _ = writeln!(s, "\t\t<name>{}</name>", esc(name));
        let _ = writeln!(s, "\t\t<pose>{}</pose>", esc(pose));
        let _ = writeln!(
            s,
            "\t\t<truncated>{}</truncated>",
            u8::from(flag("truncated"))
        );
        let _ = writeln!(s, "\t\t<difficult>{}</difficult>", u8::from(a.is_ignored()));
        if a.extra.contains_key("occluded") {
            let _ = writeln!(s, "\t\t<occluded>{}</occluded>", u8::from(flag("occluded")));
        }
        let _ = writeln!(
            s,
            "\t\t<bndbox>\n\t\t\t<xmin>{xmin}</xmin>\n\t\t\t<ymin>{ymin}</ymin>\n\t\t\t<xmax>{xmax}</xmax>\n\t\t\t<ymax>{ymax}</ymax>\n\t\t</bndbox>"
        );
        let _ = writeln!(s, "\t</object>");
    }
    let _ = writeln!(s, "</annotation>");
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "<annotation>\n  <filename>a.jpg</filename>\n  <size><width>100</width><height>50</height></size>\n  <object><name>guardrail_post</name><difficult>1</difficult><truncated>1</truncated>\n    <bndbox><xmin>11</xmin><ymin>6</ymin><xmax>20</xmax><ymax>45</ymax></bndbox></object>\n</annotation>";

    #[test]
    fn parses_one_file() {
        let v = from_str(DOC, Path::new("a.xml")).unwrap();
        assert_eq!((v.filename.as_str(), v.width, v.height), ("a.jpg", 100, 50));
        let o = &v.objects[0];
        assert_eq!(o.bbox, BBox::new(10.0, 5.0, 10.0, 40.0));
        assert!(o.difficult && o.truncated && o.occluded.is_none());
    }

    #[test]
    fn errors_point_at_the_element() {
        let bad = DOC.replace("<xmin>11</xmin>", "<xmin>eleven</xmin>");
        let e = from_str(&bad, Path::new("a.xml")).unwrap_err();
        match &e {
            DataError::Syntax { line, message, .. } => {
                assert_eq!(*line, 5);
                assert!(message.contains("<xmin>"), "{message}");
            }
            other => panic!("{other}"),
        }
        let e = from_str(
            &DOC.replace("<name>guardrail_post</name>", ""),
            Path::new("a.xml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("a.xml:4:"), "{e}");
        let e = from_str("<annotations/>", Path::new("a.xml")).unwrap_err();
        assert!(e.to_string().contains("not a Pascal VOC"), "{e}");
    }

    #[test]
    fn label_paths_stay_inside_the_output_folder() {
        assert_eq!(
            label_path("../../etc/x.jpg", "xml"),
            PathBuf::from("etc/x.xml")
        );
        assert_eq!(label_path("/abs/y.png", "txt"), PathBuf::from("abs/y.txt"));
        assert_eq!(label_path("f/z.jpg", "xml"), PathBuf::from("f/z.xml"));
    }
}
