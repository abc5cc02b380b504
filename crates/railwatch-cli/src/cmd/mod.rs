//! One module per verb. Each `run` parses nothing itself (clap did), calls the
//! library, prints, and returns an [`Outcome`](crate::Outcome).

pub mod bench;
pub mod convert;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod floors;
pub mod keyframes;
pub mod synth;
pub mod train;

use std::path::{Path, PathBuf};

/// An error in how the command was called (exit code 2), as opposed to a failed input (exit 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// Fails with a [`UsageError`] built from a format string.
#[macro_export]
macro_rules! usage {
    ($($t:tt)*) => { return Err(anyhow::Error::new($crate::cmd::UsageError(format!($($t)*)))) };
}

/// Loads the model file and applies `--min-post-px` when given (out of range
/// is a usage error naming what the model searches); logs the post heights
/// each detector then searches.
pub fn load_model(
    path: &Path,
    min_post_px: Option<f32>,
) -> anyhow::Result<railwatch::model::Model> {
    let mut model = railwatch::model::Model::load(path)?;
    if let Some(px) = min_post_px {
        if let Err(e) = model.search_posts_from(px) {
            usage!("--min-post-px {px} with {}: {e}", path.display());
        }
    }
    for kind in [
        railwatch::core::DetectorKind::Cascade,
        railwatch::core::DetectorKind::Svm,
    ] {
        if let Some(h) = model.searched_heights(kind) {
            tracing::info!("{kind}: searching posts {h}");
        }
    }
    Ok(model)
}

/// Checks an output folder before anything is written to it.
///
/// Refuses a folder that exists and is not empty unless `overwrite`, and any
/// output folder that is one of the inputs or contains one, so that inputs are
/// never clobbered.
pub fn check_out_dir(out: &Path, inputs: &[PathBuf], overwrite: bool) -> anyhow::Result<()> {
    check_no_file_above(out)?;
    if out.exists() {
        if !out.is_dir() {
            usage!("--out {}: exists and is not a folder", out.display());
        }
        let non_empty = std::fs::read_dir(out)
            .map(|mut d| d.next().is_some())
            .unwrap_or(false);
        if non_empty && !overwrite {
            usage!(
                "--out {}: folder exists and is not empty; pass --overwrite to write into it",
                out.display()
            );
        }
    }
    let out_abs = absolute(out);
    for input in inputs {
        let in_abs = absolute(input);
        if in_abs == out_abs
            || (input.is_file() && in_abs.parent() == Some(out_abs.as_path()) && overwrite)
        {
            usage!(
                "--out {}: would write over the input {}; choose another output folder",
                out.display(),
                input.display()
            );
        }
        if input.is_dir() && out_abs.starts_with(&in_abs) {
            usage!(
                "--out {}: lies inside the input folder {}; outputs would be read back as inputs",
                out.display(),
                input.display()
            );
        }
    }
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("--out {}: cannot create folder: {e}", out.display()))?;
    Ok(())
}

/// Refuses to replace an existing output file unless `overwrite`.
pub fn check_out_file(out: &Path, overwrite: bool) -> anyhow::Result<()> {
    if out.exists() && !overwrite {
        usage!("{}: exists; pass --overwrite to replace it", out.display());
    }
    check_no_file_above(out)
}

/// Fails when a folder `out` would go in is an existing file (`--out notes.txt/result.json`),
/// naming that file; otherwise creating the folders would fail later with a bare
/// "File exists" or "Not a directory".
pub fn check_no_file_above(out: &Path) -> anyhow::Result<()> {
    for dir in out.ancestors().skip(1) {
        if dir.as_os_str().is_empty() {
            break;
        }
        if let Ok(meta) = std::fs::metadata(dir) {
            if !meta.is_dir() {
                anyhow::bail!(
                    "--out {}: cannot write there: {} is a file, not a folder",
                    out.display(),
                    dir.display()
                );
            }
            break;
        }
    }
    Ok(())
}

/// Checks, before a long computation, that an output file can be created: makes its
/// folder and a temporary file next to it (removed again).
pub fn check_writable(out: &Path) -> anyhow::Result<()> {
    railwatch::core::fsutil::AtomicFile::create(out)
        .map(drop)
        .map_err(|e| anyhow::anyhow!("--out {}: cannot write there: {}", out.display(), e.source))
}

pub fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    })
}

/// Prints the failed inputs at the end of a batch and picks the exit outcome.
pub fn report_failures(failed: &[String]) -> anyhow::Result<crate::Outcome> {
    if failed.is_empty() {
        return Ok(crate::Outcome::Ok);
    }
    eprintln!("{} input(s) failed:", failed.len());
    for f in failed {
        eprintln!("  {f}");
    }
    Ok(crate::Outcome::PartialFailure)
}
