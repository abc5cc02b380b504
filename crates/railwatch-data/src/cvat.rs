//! CVAT "for images 1.1" labels: one XML file.
//!
//! ```xml
//! <annotations>
//!   <version>1.1</version>
//!   <meta><task><labels><label><name>guardrail_post</name></label></labels></task></meta>
//!   <image id="0" name="a.jpg" width="640" height="480">
//!     <box label="guardrail_post" occluded="0" xtl="10" ytl="5" xbr="20" ybr="45">
//!       <attribute name="ignore">true</attribute>
//!     </box>
//!   </image>
//! </annotations>
//! ```
//!
//! CVAT corners are continuous pixel coordinates, so `x = xtl`, `w = xbr - xtl`
//! exactly. Image ids are CVAT's. `occluded`, `z_order`, `source` (when not
//! CVAT's defaults `0`, `0`, `manual`) and the box `<attribute>`s are kept as annotation fields (`occluded`, `z_order`,
//! `source`, `attributes`); an attribute `ignore` (or `difficult`) that is true
//! sets railwatch's `ignore` flag and `iscrowd` its crowd flag. Shapes other
//! than boxes (polygons, points, ...) are skipped with a warning. Categories
//! come from the `<meta>` labels, then from box labels not listed there.

use std::fmt::Write as _;
use std::path::Path;

use railwatch_core::{fsutil, Annotation, BBox, Dataset, ImageRecord};
use serde_json::{Map, Value};

use crate::common::{self, Dropped};
use crate::error::DataError;
use crate::format::{LoadOptions, Loaded};
use crate::validate::{validate, Warning};
use crate::xml::{esc, line_col, parse_xml, Element};

/// Shapes of CVAT that are not boxes and are skipped.
const OTHER_SHAPES: &[&str] = &[
    "polygon", "polyline", "points", "mask", "tag", "cuboid", "ellipse", "skeleton",
];

/// CVAT's `source` of hand-drawn boxes, written when a box has no other.
const DEFAULT_SOURCE: &str = "manual";

fn at(path: &Path, text: &str, el: &Element, message: String) -> DataError {
    let (line, column) = line_col(text, el.offset);
    DataError::Syntax {
        path: path.to_path_buf(),
        line,
        column,
        message,
    }
}

fn req<T: std::str::FromStr>(
    path: &Path,
    text: &str,
    el: &Element,
    name: &str,
) -> Result<T, DataError> {
    let s = el.attr(name).ok_or_else(|| {
        at(
            path,
            text,
            el,
            format!("<{}> has no `{name}` attribute", el.name),
        )
    })?;
    common::parse_num::<T>(s, &format!("`{name}`")).map_err(|m| at(path, text, el, m))
}

/// The label names listed in `<meta>` (task, project or job labels).
fn meta_labels(root: &Element) -> Vec<String> {
    let Some(meta) = root.child("meta") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for holder in ["task", "project", "job"] {
        if let Some(labels) = meta.child(holder).and_then(|h| h.child("labels")) {
            for l in labels.children_named("label") {
                if let Some(n) = l.child_text("name").filter(|n| !n.is_empty()) {
                    out.push(n.to_string());
                }
            }
        }
    }
    out
}

/// Parses a CVAT XML document from memory without validating it; `path` names it in errors.
///
/// `Dataset::root` is left empty.
///
/// # Errors
/// [`DataError::Syntax`] with line and column for malformed XML, a root that is
/// not `<annotations>`, or an image or box with a missing or non-numeric attribute.
pub fn from_str(text: &str, path: &Path) -> Result<Loaded, DataError> {
    let text = common::strip_bom(text);
    let root = parse_xml(text, path)?;
    if root.name != "annotations" {
        return Err(at(
            path,
            text,
            &root,
            format!("root element is <{}>, not CVAT's <annotations>", root.name),
        ));
    }
    let mut names = meta_labels(&root);
    for img in root.children_named("image") {
        for b in img.children_named("box") {
            if let Some(l) = b.attr("label") {
                names.push(l.to_string());
            }
        }
    }
    let mut ds = Dataset {
        categories: common::categories_from_names(names.iter().map(String::as_str)),
        ..Default::default()
    };
    let mut warnings = Vec::new();
    for img in root.children_named("image") {
        let id: u64 = req(path, text, img, "id")?;
        let file_name = img
            .attr("name")
            .ok_or_else(|| at(path, text, img, "<image> has no `name` attribute".into()))?
            .to_string();
        let width: u32 = req(path, text, img, "width")?;
        let height: u32 = req(path, text, img, "height")?;
        for el in &img.children {
            if el.name != "box" {
                if OTHER_SHAPES.contains(&el.name.as_str()) {
                    warnings.push(Warning {
                        path: path.to_path_buf(),
                        record: format!("image {id} ({file_name:?})"),
                        message: format!("skipped a <{}>: only boxes are read", el.name),
                    });
                }
                continue;
            }
            ds.annotations.push(read_box(path, text, el, id, &ds)?);
        }
        ds.images.push(ImageRecord {
            id,
            file_name,
            width,
            height,
            extra: Map::new(),
        });
    }
    Ok(Loaded {
        dataset: ds,
        warnings,
    })
}

fn read_box(
    path: &Path,
    text: &str,
    el: &Element,
    image_id: u64,
    ds: &Dataset,
) -> Result<Annotation, DataError> {
    let label = el
        .attr("label")
        .ok_or_else(|| at(path, text, el, "<box> has no `label` attribute".into()))?;
    let xtl: f32 = req(path, text, el, "xtl")?;
    let ytl: f32 = req(path, text, el, "ytl")?;
    let xbr: f32 = req(path, text, el, "xbr")?;
    let ybr: f32 = req(path, text, el, "ybr")?;
    let mut extra = Map::new();
    // CVAT writes these on every box; only values other than its defaults are kept.
    if el.attr("occluded").is_some_and(common::truthy) {
        extra.insert("occluded".into(), Value::Bool(true));
    }
    if let Some(z) = el
        .attr("z_order")
        .and_then(|z| z.trim().parse::<i64>().ok())
    {
        if z != 0 {
            extra.insert("z_order".into(), Value::from(z));
        }
    }
    if let Some(s) = el.attr("source").filter(|s| *s != DEFAULT_SOURCE) {
        extra.insert("source".into(), Value::String(s.to_string()));
    }
    let (mut ignore, mut iscrowd) = (false, false);
    let mut attrs = Map::new();
    for a in el.children_named("attribute") {
        let Some(name) = a.attr("name") else {
            return Err(at(path, text, a, "<attribute> has no `name`".into()));
        };
        let value = a.text.trim();
        match name {
            "ignore" | "difficult" => ignore |= common::truthy(value),
            "iscrowd" => iscrowd |= common::truthy(value),
            _ => {
                attrs.insert(name.to_string(), Value::String(value.to_string()));
            }
        }
    }
    if !attrs.is_empty() {
        extra.insert("attributes".into(), Value::Object(attrs));
    }
    Ok(Annotation {
        id: ds.annotations.len() as u64 + 1,
        image_id,
        category_id: common::category_id(&ds.categories, label).unwrap_or(0),
        bbox: BBox::new(xtl, ytl, xbr - xtl, ybr - ytl),
        area: None,
        iscrowd,
        ignore,
        extra,
    })
}

/// Reads and validates a CVAT XML file; images are resolved against
/// `opts.images_dir`, else the XML file's folder.
///
/// # Errors
/// [`DataError::Io`], the errors of [`from_str`], and [`DataError::Invalid`]
/// for validation problems.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Loaded, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let mut loaded = from_str(&text, path)?;
    loaded.dataset.root = match &opts.images_dir {
        Some(d) => d.clone(),
        None => path.parent().map(Path::to_path_buf).unwrap_or_default(),
    };
    let more = validate(&mut loaded.dataset, path, opts.check_files)?;
    loaded.warnings.extend(more);
    Ok(loaded)
}

/// Renders `ds` as a CVAT "for images 1.1" document.
///
/// # Errors
/// [`DataError::Invalid`] when a box's category is unknown.
pub fn to_string(ds: &Dataset, path: &Path) -> Result<(String, Vec<Warning>), DataError> {
    let mut dropped = Dropped::default();
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(s, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(
        s,
        "<annotations>\n  <version>1.1</version>\n  <meta>\n    <task>\n      <labels>"
    );
    let mut cats: Vec<_> = ds.categories.iter().collect();
    cats.sort_by_key(|c| c.id);
    for c in cats {
        let _ = writeln!(
            s,
            "        <label>\n          <name>{}</name>\n          <type>rectangle</type>\n          <attributes>\n          </attributes>\n        </label>",
            esc(&c.name)
        );
    }
    let _ = writeln!(s, "      </labels>\n    </task>\n  </meta>");
    let mut problems = Vec::new();
    for img in &ds.images {
        for k in img.extra.keys() {
            dropped.image_field(k);
        }
        let _ = writeln!(
            s,
            "  <image id=\"{}\" name=\"{}\" width=\"{}\" height=\"{}\">",
            img.id,
            esc(&img.file_name),
            img.width,
            img.height
        );
        for a in ds.annotations_of(img.id) {
            let Some(label) = common::category_name(ds, a.category_id) else {
                problems.push(crate::error::Problem {
                    record: format!("annotation {} (image {})", a.id, a.image_id),
                    message: format!("unknown category id {}", a.category_id),
                });
                continue;
            };
            write_box(&mut s, a, label, &mut dropped);
        }
        let _ = writeln!(s, "  </image>");
    }
    let _ = writeln!(s, "</annotations>");
    if !problems.is_empty() {
        return Err(DataError::Invalid {
            path: path.to_path_buf(),
            problems,
        });
    }
    Ok((s, dropped.into_warnings(path, "CVAT")))
}

fn write_box(s: &mut String, a: &Annotation, label: &str, dropped: &mut Dropped) {
    for k in a.extra.keys() {
        if !matches!(k.as_str(), "occluded" | "z_order" | "source" | "attributes") {
            dropped.annotation_field(k);
        }
    }
    let occluded = a
        .extra
        .get("occluded")
        .and_then(Value::as_bool)
        .unwrap_or(false);
    let z = a.extra.get("z_order").and_then(Value::as_i64).unwrap_or(0);
    let source = a
        .extra
        .get("source")
        .and_then(Value::as_str)
        .unwrap_or(DEFAULT_SOURCE);
    let b = a.bbox;
    let _ = writeln!(
        s,
        "    <box label=\"{}\" source=\"{}\" occluded=\"{}\" xtl=\"{}\" ytl=\"{}\" xbr=\"{}\" ybr=\"{}\" z_order=\"{z}\">",
        esc(label),
        esc(source),
        u8::from(occluded),
        b.x,
        b.y,
        b.x2(),
        b.y2()
    );
    if a.ignore {
        let _ = writeln!(s, "      <attribute name=\"ignore\">true</attribute>");
    }
    if a.iscrowd {
        let _ = writeln!(s, "      <attribute name=\"iscrowd\">true</attribute>");
    }
    if let Some(attrs) = a.extra.get("attributes").and_then(Value::as_object) {
        for (k, v) in attrs {
            let text = match v {
                Value::String(t) => t.clone(),
                other => other.to_string(),
            };
            let _ = writeln!(
                s,
                "      <attribute name=\"{}\">{}</attribute>",
                esc(k),
                esc(&text)
            );
        }
    }
    let _ = writeln!(s, "    </box>");
}

/// Writes `ds` as a CVAT XML file, atomically. Returns warnings naming the
/// fields CVAT cannot carry.
///
/// # Errors
/// As [`to_string`], and [`DataError::Write`] naming the file.
pub fn save(ds: &Dataset, path: &Path) -> Result<Vec<Warning>, DataError> {
    let (text, warnings) = to_string(ds, path)?;
    fsutil::write_atomic(path, text.as_bytes())?;
    Ok(warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = r#"<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta><task><labels><label><name>crane</name></label><label><name>guardrail_post</name></label></labels></task></meta>
  <image id="7" name="frames/a.jpg" width="640" height="480">
    <box label="guardrail_post" occluded="1" xtl="10.5" ytl="5" xbr="20.5" ybr="45" z_order="0">
      <attribute name="ignore">true</attribute>
      <attribute name="colour">red &amp; white</attribute>
    </box>
    <polygon label="crane" points="1,2;3,4;5,6"/>
  </image>
</annotations>"#;

    #[test]
    fn parses_boxes_attributes_and_labels() {
        let l = from_str(DOC, Path::new("c.xml")).unwrap();
        let ds = &l.dataset;
        assert_eq!(ds.categories[0].name, "guardrail_post", "post first");
        assert_eq!(ds.categories.len(), 2);
        assert_eq!(ds.images[0].id, 7);
        let a = &ds.annotations[0];
        assert_eq!(a.bbox, BBox::new(10.5, 5.0, 10.0, 40.0));
        assert!(a.ignore && !a.iscrowd);
        assert_eq!(a.extra["occluded"], true);
        assert_eq!(a.extra["attributes"]["colour"], "red & white");
        assert_eq!(l.warnings.len(), 1, "polygon skipped");
    }

    #[test]
    fn writes_what_it_reads() {
        let l = from_str(DOC, Path::new("c.xml")).unwrap();
        let (text, w) = to_string(&l.dataset, Path::new("o.xml")).unwrap();
        assert!(w.is_empty(), "{w:?}");
        let back = from_str(&text, Path::new("o.xml")).unwrap().dataset;
        assert_eq!(back.annotations, l.dataset.annotations);
        assert_eq!(back.images, l.dataset.images);
    }

    #[test]
    fn errors_point_at_the_element() {
        let bad = DOC.replace("xbr=\"20.5\"", "xbr=\"wide\"");
        let e = from_str(&bad, Path::new("c.xml")).unwrap_err();
        assert!(e.to_string().starts_with("c.xml:6:5: `xbr`"), "{e}");
        let bad = DOC.replace(" width=\"640\"", "");
        let e = from_str(&bad, Path::new("c.xml")).unwrap_err();
        assert!(e.to_string().contains("`width`"), "{e}");
        let e = from_str("<annotation/>", Path::new("c.xml")).unwrap_err();
        assert!(e.to_string().contains("not CVAT"), "{e}");
    }
}
