//! The one error type of this crate, [`DataError`].
//!
//! Every variant names the file it concerns (or says there is none, for data
//! built in memory) and, where there is one, the image or annotation id and the
//! line and column. Messages are meant to be shown to a user as they are.

use std::fmt;
use std::path::PathBuf;

use railwatch_core::fsutil::WriteError;
use railwatch_core::image_io::ImageLoadError;

use crate::format::Format;

/// Why labels or results could not be read, checked, written or evaluated.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file (or folder) could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The bytes are not valid for the format at a known place.
    #[error("{}: {message}", location(path, *line, *column))]
    Syntax {
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        message: String,
    },
    /// A record is well-formed text but has a missing or wrongly typed field.
    #[error("{}: {record}: {message}", path.display())]
    Field {
        path: PathBuf,
        /// Which record, for example `annotations[3] (id 17)` or `image 5 ("a.jpg")`.
        record: String,
        message: String,
    },
    /// The labels break one or more validation rules (see [`crate::validate`]).
    #[error("{}: {} problem(s) in the labels:\n{}", path.display(), problems.len(), Problems(problems))]
    Invalid {
        path: PathBuf,
        problems: Vec<Problem>,
    },
    /// An image file could not be opened (its size was needed, or `check_files` was set).
    #[error(transparent)]
    Image(#[from] ImageLoadError),
    /// An output could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The input is in another format than the one asked for.
    #[error("{}: expected {expected} labels but this looks like {found}", path.display())]
    WrongFormat {
        path: PathBuf,
        expected: Format,
        found: Format,
    },
    /// The format of the input could not be recognised.
    #[error("{}: cannot tell the label format: {reason}", path.display())]
    UnknownFormat { path: PathBuf, reason: String },
    /// Detections refer to images the ground truth does not have.
    #[error(
        "{} detection(s) refer to image ids not in the ground truth, e.g. {}",
        count,
        fmt_ids(ids)
    )]
    UnknownImages {
        /// How many detections were affected.
        count: usize,
        /// The distinct unknown image ids (at most [`MAX_LISTED`]).
        ids: Vec<u64>,
    },
    /// The ground truth has no `guardrail_post` category to evaluate.
    #[error("no category named \"{name}\" in the ground truth")]
    NoPostCategory { name: String },
}

/// How many ids or problems an error message lists before it says "and N more".
pub const MAX_LISTED: usize = 20;

/// `path:line:column`, or `path:line` when the column is unknown (0).
fn location(path: &std::path::Path, line: usize, column: usize) -> String {
    if column == 0 {
        format!("{}:{line}", path.display())
    } else {
        format!("{}:{line}:{column}", path.display())
    }
}

fn fmt_ids(ids: &[u64]) -> String {
    let v: Vec<String> = ids.iter().map(u64::to_string).collect();
    v.join(", ")
}

/// One broken validation rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The image or annotation concerned, for example `annotation 12 (image 3)`.
    pub record: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.record, self.message)
    }
}

struct Problems<'a>(&'a [Problem]);

impl fmt::Display for Problems<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for p in self.0.iter().take(MAX_LISTED) {
            writeln!(f, "  {p}")?;
        }
        if self.0.len() > MAX_LISTED {
            writeln!(f, "  ... and {} more", self.0.len() - MAX_LISTED)?;
        }
        Ok(())
    }
}

impl DataError {
    /// An I/O error on `path`.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.into(),
            source,
        }
    }
}
