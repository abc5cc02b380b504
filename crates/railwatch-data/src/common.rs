//! Helpers the VOC, YOLO and CVAT readers and writers share.
//!
//! Listing label files in a folder, giving categories ids by name, and
//! reporting the fields a format cannot carry. No format knowledge lives here.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use railwatch_core::dataset::POST_CATEGORY;
use railwatch_core::{Category, Dataset};
use serde_json::Map;

use crate::error::DataError;
use crate::validate::Warning;

/// Deepest folder nesting searched for label files.
const MAX_WALK_DEPTH: usize = 16;

/// Files under `dir` whose extension is `ext` (case-insensitive), as paths
/// relative to `dir`, sorted. Symbolic links to folders are not followed.
pub(crate) fn files_with_ext(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, DataError> {
    let mut out = Vec::new();
    let mut todo = vec![(PathBuf::new(), 0usize)];
    while let Some((rel, depth)) = todo.pop() {
        let here = dir.join(&rel);
        let entries = std::fs::read_dir(&here).map_err(|e| DataError::io(&here, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| DataError::io(&here, e))?;
            let ft = entry
                .file_type()
                .map_err(|e| DataError::io(entry.path(), e))?;
            let name = rel.join(entry.file_name());
            if ft.is_dir() {
                if depth < MAX_WALK_DEPTH {
                    todo.push((name, depth + 1));
                }
            } else if has_ext(&name, ext) {
                out.push(name);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// True when `p`'s extension is `ext`, ignoring case.
pub(crate) fn has_ext(p: &Path, ext: &str) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

/// Makes the categories of a data set from the names seen, in order of first
/// appearance but with `guardrail_post` first, ids from 1.
pub(crate) fn categories_from_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Vec<Category> {
    let mut seen: Vec<&str> = Vec::new();
    for n in names {
        if !seen.contains(&n) {
            seen.push(n);
        }
    }
    if let Some(i) = seen.iter().position(|n| *n == POST_CATEGORY) {
        let post = seen.remove(i);
        seen.insert(0, post);
    }
    seen.into_iter()
        .zip(1u64..)
        .map(|(name, id)| Category {
            id,
            name: name.to_string(),
            supercategory: None,
            extra: Map::new(),
        })
        .collect()
}

/// The id of the category called `name`.
pub(crate) fn category_id(cats: &[Category], name: &str) -> Option<u64> {
    cats.iter().find(|c| c.name == name).map(|c| c.id)
}

/// The name of category `id`, for writers of formats that label boxes by name.
pub(crate) fn category_name(ds: &Dataset, id: u64) -> Option<&str> {
    ds.categories
        .iter()
        .find(|c| c.id == id)
        .map(|c| c.name.as_str())
}

/// Collects the names of fields a writer had to leave out, for one warning at the end.
#[derive(Debug, Default)]
pub(crate) struct Dropped {
    image_fields: BTreeSet<String>,
    annotation_fields: BTreeSet<String>,
    other: BTreeSet<String>,
}

impl Dropped {
    pub fn image_field(&mut self, name: &str) {
        self.image_fields.insert(name.to_string());
    }
    pub fn annotation_field(&mut self, name: &str) {
        self.annotation_fields.insert(name.to_string());
    }
    /// Something else that was lost, described in words.
    pub fn other(&mut self, what: &str) {
        self.other.insert(what.to_string());
    }

    /// The warnings to return from a writer of `format` to `path`.
    pub fn into_warnings(self, path: &Path, format: &str) -> Vec<Warning> {
        let mut out = Vec::new();
        let join = |s: &BTreeSet<String>| s.iter().cloned().collect::<Vec<_>>().join(", ");
        if !self.image_fields.is_empty() {
            out.push(Warning {
                path: path.to_path_buf(),
                record: "images".into(),
                message: format!(
                    "{format} cannot carry these fields, left out: {}",
                    join(&self.image_fields)
                ),
            });
        }
        if !self.annotation_fields.is_empty() {
            out.push(Warning {
                path: path.to_path_buf(),
                record: "annotations".into(),
                message: format!(
                    "{format} cannot carry these fields, left out: {}",
                    join(&self.annotation_fields)
                ),
            });
        }
        for o in self.other {
            out.push(Warning {
                path: path.to_path_buf(),
                record: "data set".into(),
                message: o,
            });
        }
        out
    }
}

/// Parses a number field of a text format, naming it in the error message.
pub(crate) fn parse_num<T: std::str::FromStr>(s: &str, what: &str) -> Result<T, String> {
    s.trim()
        .parse::<T>()
        .map_err(|_| format!("{what} must be a number, found {:?}", s.trim()))
}

/// `text` without a leading UTF-8 byte-order mark (Windows tools write one).
pub(crate) fn strip_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// True for the usual spellings of "yes" in label files.
pub(crate) fn truthy(s: &str) -> bool {
    matches!(
        s.trim().to_ascii_lowercase().as_str(),
        "1" | "true" | "yes" | "y"
    )
}
