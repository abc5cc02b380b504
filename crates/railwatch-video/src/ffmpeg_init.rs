//! One-time FFmpeg initialisation and path conversion shared by the reader and the writer.

use std::ffi::CString;
use std::path::Path;
use std::sync::Once;

use crate::VideoError;

static INIT: Once = Once::new();

/// Initialises FFmpeg once per process and silences its own log output:
/// this crate reports every problem through [`VideoError`] and
/// [`crate::KeyframeSummary`] instead of letting libav print to stderr.
pub(crate) fn init() {
    INIT.call_once(|| {
        // `init` only fails on FFmpeg builds older than 4.0; nothing to do then.
        let _ = ffmpeg_next::init();
        ffmpeg_next::log::set_level(ffmpeg_next::log::Level::Quiet);
    });
}

/// FFmpeg takes paths as C strings: reject what it cannot take instead of panicking
/// inside `ffmpeg-next` (which unwraps the conversion).
pub(crate) fn check_path(path: &Path) -> Result<(), VideoError> {
    let ok = path
        .to_str()
        .map(|s| CString::new(s).is_ok())
        .unwrap_or(false);
    if ok {
        Ok(())
    } else {
        Err(VideoError::InvalidInput {
            path: path.to_path_buf(),
            message: "FFmpeg needs a UTF-8 path without NUL bytes".into(),
        })
    }
}
