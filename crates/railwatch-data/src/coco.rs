//! COCO detection labels: one JSON file with `images`, `annotations`, `categories`.
//!
//! COCO is railwatch's reference format: [`Dataset`] mirrors it, and every
//! field railwatch does not know is kept and written back. [`from_str`] parses
//! (syntax errors give line and column; a wrongly typed or missing field names
//! the field and the record's index and id), [`load`] also reads the file,
//! resolves image paths and runs [`validate`](crate::validate::validate()), and
//! [`save`] writes atomically. Segmentation masks are kept as opaque extra
//! fields; nothing here interprets them.

use std::path::Path;

use railwatch_core::{fsutil, Annotation, Category, Dataset, ImageRecord};
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};

use crate::error::DataError;
pub use crate::format::{LoadOptions, Loaded};
use crate::json::parse_json;
use crate::validate::validate;

type FieldCheck = (&'static str, fn(&Value) -> Result<(), String>);

fn as_type<T: DeserializeOwned>(v: &Value) -> Result<(), String> {
    T::deserialize(v).map(|_| ()).map_err(|e| e.to_string())
}

fn as_flag(v: &Value) -> Result<(), String> {
    match v {
        Value::Null | Value::Bool(_) => Ok(()),
        Value::Number(n) if n.as_f64() == Some(0.0) || n.as_f64() == Some(1.0) => Ok(()),
        other => Err(format!("must be 0, 1, true or false, got {other}")),
    }
}

const IMAGE_FIELDS: &[FieldCheck] = &[
    ("id", as_type::<u64>),
    ("file_name", as_type::<String>),
    ("width", as_type::<u32>),
    ("height", as_type::<u32>),
];

const ANNOTATION_FIELDS: &[FieldCheck] = &[
    ("id", as_type::<u64>),
    ("image_id", as_type::<u64>),
    ("category_id", as_type::<u64>),
    ("bbox", as_type::<[f32; 4]>),
    ("area", as_type::<Option<f32>>),
    ("iscrowd", as_flag),
    ("ignore", as_flag),
];

const CATEGORY_FIELDS: &[FieldCheck] = &[
    ("id", as_type::<u64>),
    ("name", as_type::<String>),
    ("supercategory", as_type::<Option<String>>),
];

/// Deserialises each element of `section`, naming the failing field and record.
fn records<T: DeserializeOwned>(
    top: &mut Map<String, Value>,
    section: &str,
    fields: &[FieldCheck],
    path: &Path,
) -> Result<Vec<T>, DataError> {
    let items = match top.remove(section) {
        None | Some(Value::Null) => return Ok(Vec::new()),
        Some(Value::Array(a)) => a,
        Some(other) => {
            return Err(DataError::Field {
                path: path.to_path_buf(),
                record: "top level".into(),
                message: format!("`{section}` must be a list, found {}", kind(&other)),
            })
        }
    };
    let mut out = Vec::with_capacity(items.len());
    for (i, item) in items.into_iter().enumerate() {
        let id = item.get("id").and_then(Value::as_u64);
        let record = match id {
            Some(id) => format!("{section}[{i}] (id {id})"),
            None => format!("{section}[{i}]"),
        };
        if !item.is_object() {
            return Err(DataError::Field {
                path: path.to_path_buf(),
                record,
                message: format!("must be an object, found {}", kind(&item)),
            });
        }
        match T::deserialize(&item) {
            Ok(v) => out.push(v),
            Err(e) => {
                let message = fields
                    .iter()
                    .find_map(|(name, check)| {
                        let v = item.get(*name)?;
                        check(v).err().map(|m| format!("field `{name}`: {m}"))
                    })
                    .unwrap_or_else(|| e.to_string());
                return Err(DataError::Field {
                    path: path.to_path_buf(),
                    record,
                    message,
                });
            }
        }
    }
    Ok(out)
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

/// Parses COCO labels from memory without validating them; `path` names the source in errors.
///
/// `Dataset::root` is left empty.
///
/// # Errors
/// [`DataError::Syntax`] with line and column for malformed JSON;
/// [`DataError::Field`] naming the section, index, id and field for a record
/// with a missing or wrongly typed field, or for a results list (a JSON array)
/// given where labels are expected.
pub fn from_str(text: &str, path: &Path) -> Result<Dataset, DataError> {
    let value: Value = parse_json(text, path)?;
    let mut top = match value {
        Value::Object(m) => m,
        Value::Array(_) => {
            return Err(DataError::Field {
                path: path.to_path_buf(),
                record: "top level".into(),
                message: "a JSON list: this looks like a COCO results (detections) file, \
                          not a labelled data set"
                    .into(),
            })
        }
        other => {
            return Err(DataError::Field {
                path: path.to_path_buf(),
                record: "top level".into(),
                message: format!("must be a JSON object, found {}", kind(&other)),
            })
        }
    };
    let images: Vec<ImageRecord> = records(&mut top, "images", IMAGE_FIELDS, path)?;
    let annotations: Vec<Annotation> = records(&mut top, "annotations", ANNOTATION_FIELDS, path)?;
    let categories: Vec<Category> = records(&mut top, "categories", CATEGORY_FIELDS, path)?;
    Ok(Dataset {
        images,
        annotations,
        categories,
        extra: top,
        root: Default::default(),
    })
}

/// Reads, validates and resolves a COCO label file.
///
/// Relative `file_name`s are resolved against `opts.images_dir` when given,
/// else against the JSON file's folder (this becomes `Dataset::root`).
///
/// # Errors
/// [`DataError::Io`] when the file cannot be read, those of [`from_str`], and
/// [`DataError::Invalid`] listing the validation problems.
///
/// # Example
/// ```no_run
/// use railwatch_data::{coco, LoadOptions};
/// let loaded = coco::load("labels.json".as_ref(), &LoadOptions::default())?;
/// for w in &loaded.warnings {
///     eprintln!("warning: {w}");
/// }
/// println!("{} images", loaded.dataset.images.len());
/// # Ok::<(), railwatch_data::DataError>(())
/// ```
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Loaded, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let mut dataset = from_str(&text, path)?;
    dataset.root = match &opts.images_dir {
        Some(d) => d.clone(),
        None => path.parent().map(Path::to_path_buf).unwrap_or_default(),
    };
    let warnings = validate(&mut dataset, path, opts.check_files)?;
    Ok(Loaded { dataset, warnings })
}

/// Writes `ds` as pretty COCO JSON, atomically. `file_name`s are written as they are.
///
/// # Errors
/// [`DataError::Write`] naming the file.
pub fn save(ds: &Dataset, path: &Path) -> Result<(), DataError> {
    fsutil::write_json_atomic(path, ds)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> DataError {
        from_str(text, Path::new("l.json")).unwrap_err()
    }

    #[test]
    fn malformed_json_gives_line_and_column() {
        match err("{\n  \"images\": [\n    {\"id\": 1,,}\n  ]\n}") {
            DataError::Syntax {
                line, column, path, ..
            } => {
                assert_eq!((line, column), (3, 14));
                assert_eq!(path, Path::new("l.json"));
            }
            e => panic!("{e}"),
        }
        let e = err("{\"images\": [");
        assert!(e.to_string().starts_with("l.json:1:"), "{e}");
    }

    #[test]
    fn wrong_types_name_the_field_and_record() {
        let e =
            err(r#"{"images": [{"id": 4, "file_name": "a.jpg", "width": "640", "height": 480}]}"#);
        let s = e.to_string();
        assert!(
            s.contains("images[0] (id 4)") && s.contains("`width`"),
            "{s}"
        );
        let e = err(
            r#"{"images": [], "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2]}, {}]}"#,
        );
        let s = e.to_string();
        assert!(
            s.contains("annotations[0] (id 1)") && s.contains("`bbox`"),
            "{s}"
        );
        let e = err(r#"{"annotations": [{"id": 9, "image_id": 1, "bbox": [1, 2, 3, 4]}]}"#);
        let s = e.to_string();
        assert!(
            s.contains("annotations[0] (id 9)") && s.contains("category_id"),
            "{s}"
        );
        let e = err(
            r#"{"annotations": [{"id": 9, "image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4], "iscrowd": 3}]}"#,
        );
        assert!(e.to_string().contains("`iscrowd`"), "{e}");
        let e = err(r#"{"images": {}}"#);
        assert!(e.to_string().contains("`images` must be a list"), "{e}");
        let e = err(r#"[{"image_id": 1, "category_id": 1, "bbox": [1,2,3,4], "score": 1}]"#);
        assert!(e.to_string().contains("results"), "{e}");
        assert!(matches!(err("3"), DataError::Field { .. }));
    }

    #[test]
    fn load_resolves_paths_and_validates() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/l.json");
        let mut ds = Dataset::new_posts();
        ds.images.push(ImageRecord {
            id: 1,
            file_name: "a.png".into(),
            width: 10,
            height: 10,
            extra: Map::new(),
        });
        ds.extra.insert("info".into(), serde_json::json!({"v": 1}));
        save(&ds, &p).unwrap();
        let l = load(&p, &LoadOptions::default()).unwrap();
        assert_eq!(
            l.dataset.image_path(&l.dataset.images[0]),
            dir.path().join("sub/a.png")
        );
        assert_eq!(l.dataset.extra["info"]["v"], 1);
        let opts = LoadOptions {
            images_dir: Some(dir.path().join("imgs")),
            check_files: true,
        };
        let e = load(&p, &opts).unwrap_err();
        assert!(e.to_string().contains("not found"), "{e}");
        assert!(matches!(
            load(&dir.path().join("none.json"), &LoadOptions::default()),
            Err(DataError::Io { .. })
        ));
    }
}
