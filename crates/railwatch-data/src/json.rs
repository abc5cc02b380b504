//! JSON parsing with errors that name the file, line and column.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::DataError;

/// Parses `text` as `T`; failures become [`DataError::Syntax`] with serde_json's line and column.
pub(crate) fn parse_json<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T, DataError> {
    serde_json::from_str(crate::common::strip_bom(text)).map_err(|e| DataError::Syntax {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: json_message(&e),
    })
}

/// serde_json's message without its trailing " at line L column C".
fn json_message(e: &serde_json::Error) -> String {
    let s = e.to_string();
    match s.rfind(" at line ") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}
