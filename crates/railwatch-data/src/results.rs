//! COCO detection results: the `[{"image_id", "category_id", "bbox", "score"}, ...]` list.
//!
//! This is the format `railwatch detect --coco` writes and `railwatch eval`
//! reads, the same one pycocotools' `loadRes` accepts. This module only reads
//! and writes the list; matching it against ground truth is [`crate::eval`].

use std::path::Path;

use railwatch_core::fsutil;
use railwatch_core::BBox;
use serde::{Deserialize, Serialize};

use crate::error::DataError;
use crate::json::parse_json;

/// One detection in the COCO results format.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CocoResult {
    pub image_id: u64,
    pub category_id: u64,
    /// `[x, y, w, h]` in pixels.
    pub bbox: BBox,
    pub score: f32,
}

/// Parses a COCO results list from memory; `path` is only used in error messages.
///
/// # Errors
/// [`DataError::Syntax`] with line and column for malformed JSON or a wrongly
/// typed field.
pub fn results_from_str(text: &str, path: &Path) -> Result<Vec<CocoResult>, DataError> {
    parse_json(text, path)
}

/// Reads a COCO results file.
///
/// # Errors
/// [`DataError::Io`] when the file cannot be read, [`DataError::Syntax`] (with
/// line and column) when it is not a results list.
///
/// # Example
/// ```no_run
/// let dets = railwatch_data::results::load_results(std::path::Path::new("dets.json"))?;
/// println!("{} detections", dets.len());
/// # Ok::<(), railwatch_data::DataError>(())
/// ```
pub fn load_results(path: &Path) -> Result<Vec<CocoResult>, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    results_from_str(&text, path)
}

/// Writes a COCO results file atomically (pretty JSON).
///
/// # Errors
/// [`DataError::Write`] naming the file.
pub fn save_results(path: &Path, results: &[CocoResult]) -> Result<(), DataError> {
    fsutil::write_json_atomic(path, results)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_through_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.json");
        let r = vec![
            CocoResult {
                image_id: 3,
                category_id: 1,
                bbox: BBox::new(1.0, 2.0, 3.5, 4.0),
                score: 0.75,
            },
            CocoResult {
                image_id: 4,
                category_id: 1,
                bbox: BBox::new(0.0, 0.0, 1.0, 1.0),
                score: -2.0,
            },
        ];
        save_results(&p, &r).unwrap();
        assert_eq!(load_results(&p).unwrap(), r);
    }

    #[test]
    fn malformed_results_name_line_and_column() {
        let text =
            "[\n {\"image_id\": 1, \"category_id\": 1, \"bbox\": [1,2,3], \"score\": 0.5}\n]";
        let e = results_from_str(text, Path::new("d.json")).unwrap_err();
        match e {
            DataError::Syntax { line, .. } => assert_eq!(line, 2),
            other => panic!("wrong error {other}"),
        }
        assert!(results_from_str("", Path::new("d.json")).is_err());
    }
}
