//! Opening a video file: the container, its main video stream and a decoder for it.
//!
//! Shared by [`crate::probe`] and [`crate::for_each_keyframe`]; turns every way a file
//! can fail to be a usable video into a [`VideoError`] that names the file.

use std::path::Path;

use ffmpeg_next::{codec, decoder, format, media, Rational};
use serde::{Deserialize, Serialize};

use crate::ffmpeg_init::{check_path, init};
use crate::VideoError;

/// FFmpeg's "no timestamp" value (`AV_NOPTS_VALUE`).
const NO_PTS: i64 = i64::MIN;
/// FFmpeg's microsecond time base for container durations (`AV_TIME_BASE`).
const AV_TIME_BASE: f64 = 1_000_000.0;

/// Demuxers that turn non-video files into a "video" stream: text files become ANSI
/// art (`tty`), single pictures become one-frame videos. A flight video is none of these.
const NOT_VIDEO_FORMATS: &[&str] = &[
    "tty",
    "bin",
    "xbin",
    "idf",
    "adf",
    "image2",
    "jpeg_pipe",
    "png_pipe",
    "bmp_pipe",
    "webp_pipe",
    "tiff_pipe",
    "gif",
];

/// What a video file holds, as far as the container tells without decoding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VideoInfo {
    pub width: u32,
    pub height: u32,
    /// Average frame rate (frames per second); 0 when the container does not say.
    pub fps: f64,
    /// Frame count: the container's own count, else duration x fps; `None` when neither is known.
    pub frames: Option<u64>,
    /// Length in seconds from the stream (else the container); `None` when unknown.
    pub duration_s: Option<f64>,
    /// Codec short name as FFmpeg calls it (`h264`, `hevc`, ...).
    pub codec: String,
}

/// An opened video: container, chosen stream and decoder.
pub(crate) struct Source {
    pub ictx: format::context::Input,
    pub stream_index: usize,
    pub time_base: Rational,
    /// Presentation time of the first frame in `time_base` units, when the container says.
    pub start_pts: Option<i64>,
    pub decoder: decoder::Video,
    pub info: VideoInfo,
    /// Frame count the container itself lists (not estimated), when it does.
    pub listed_frames: Option<u64>,
}

/// Opens `path` and sets up a decoder for its main video stream.
///
/// `threads`: decode with frame threads (as many as cores) when true.
pub(crate) fn open(path: &Path, threads: bool) -> Result<Source, VideoError> {
    init();
    check_path(path)?;
    // FFmpeg's own message for a missing file is "No such file or directory" without the
    // path; say it with the path and the OS error.
    std::fs::metadata(path).map_err(|source| VideoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let ictx = format::input(path).map_err(|source| VideoError::Open {
        path: path.to_path_buf(),
        source,
    })?;

    // The largest video stream that is not cover art.
    let stream = ictx
        .streams()
        .filter(|s| {
            s.parameters().medium() == media::Type::Video
                && !s
                    .disposition()
                    .contains(format::stream::Disposition::ATTACHED_PIC)
        })
        .max_by_key(|s| {
            let p = s.parameters();
            // SAFETY: reading two plain integer fields of a valid AVCodecParameters.
            unsafe {
                let raw = p.as_ptr();
                ((*raw).width as i64) * ((*raw).height as i64)
            }
        });
    let Some(stream) = stream else {
        return Err(VideoError::NoVideoStream {
            path: path.to_path_buf(),
            streams: describe_streams(&ictx),
        });
    };

    let format_name = ictx.format().name().to_string();
    if NOT_VIDEO_FORMATS.contains(&format_name.as_str()) {
        return Err(VideoError::NotAVideo {
            path: path.to_path_buf(),
            reason: format!(
                "FFmpeg can only read it as `{format_name}` ({})",
                ictx.format().description()
            ),
        });
    }
    let stream_index = stream.index();
    let time_base = stream.time_base();
    let codec_id = stream.parameters().id();
    let codec_name = codec_id.name().to_string();
    let unsupported = |reason: String| VideoError::UnsupportedCodec {
        path: path.to_path_buf(),
        codec: codec_name.clone(),
        reason,
    };
    let Some(dec_codec) = decoder::find(codec_id) else {
        return Err(unsupported("no decoder for it in libavcodec".into()));
    };
    let mut ctx = codec::context::Context::from_parameters(stream.parameters())
        .map_err(|e| unsupported(format!("cannot read its parameters: {e}")))?;
    if threads {
        ctx.set_threading(codec::threading::Config {
            kind: codec::threading::Type::Frame,
            count: 0,
            ..Default::default()
        });
    }
    let decoder = ctx
        .decoder()
        .open_as(dec_codec)
        .and_then(|o| o.video())
        .map_err(|e| unsupported(format!("the decoder does not open: {e}")))?;

    let rate = [stream.avg_frame_rate(), stream.rate()]
        .into_iter()
        .find(|r| r.numerator() > 0 && r.denominator() > 0)
        .map(f64::from)
        .unwrap_or(0.0);
    let tb = f64::from(time_base);
    let duration_s = if stream.duration() > 0 && stream.duration() != NO_PTS && tb > 0.0 {
        Some(stream.duration() as f64 * tb)
    } else if ictx.duration() > 0 && ictx.duration() != NO_PTS {
        Some(ictx.duration() as f64 / AV_TIME_BASE)
    } else {
        None
    };
    let listed_frames = (stream.frames() > 0).then_some(stream.frames() as u64);
    let frames = listed_frames.or_else(|| {
        duration_s
            .filter(|_| rate > 0.0)
            .map(|d| (d * rate).round() as u64)
    });
    let start_pts = (stream.start_time() != NO_PTS).then_some(stream.start_time());
    let info = VideoInfo {
        width: decoder.width(),
        height: decoder.height(),
        fps: rate,
        frames,
        duration_s,
        codec: codec_name,
    };
    Ok(Source {
        ictx,
        stream_index,
        time_base,
        start_pts,
        decoder,
        info,
        listed_frames,
    })
}

/// "1 audio stream (mp3)" style summary of a file's streams, for error messages.
fn describe_streams(ictx: &format::context::Input) -> String {
    let parts: Vec<String> = ictx
        .streams()
        .map(|s| {
            let p = s.parameters();
            let kind = match p.medium() {
                media::Type::Video => "cover picture",
                media::Type::Audio => "audio",
                media::Type::Subtitle => "subtitle",
                media::Type::Data => "data",
                media::Type::Attachment => "attachment",
                _ => "unknown",
            };
            format!("{kind} ({})", p.id().name())
        })
        .collect();
    if parts.is_empty() {
        "no streams at all".into()
    } else {
        parts.join(", ")
    }
}

/// Reads size, frame rate, length and codec of the video at `path`.
///
/// # Errors
/// [`VideoError::Open`] when FFmpeg does not recognise the file, [`VideoError::NoVideoStream`]
/// for e.g. audio-only files, [`VideoError::UnsupportedCodec`] when it cannot be decoded.
pub fn probe(path: &Path) -> Result<VideoInfo, VideoError> {
    open(path, false).map(|s| s.info)
}
