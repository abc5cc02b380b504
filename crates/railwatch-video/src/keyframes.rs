//! Decoding a flight video and handing the selected frames to a callback as RGB images.
//!
//! The video is decoded once, front to back (no seeking, which is unreliable on
//! damaged files); only the kept frames are converted to RGB. A file that ends
//! early or has damaged packets yields the frames that could be read, and the
//! summary says where and why it stopped. Which frames are kept is decided in
//! [`crate::select`]; saving them to disk is [`crate::write_keyframes`].

use std::path::Path;

use ffmpeg_next::{color, format, frame, software, Packet};
use image::RgbImage;
use railwatch_core::{NoProgress, Progress};
use serde::{Deserialize, Serialize};

use crate::select::{Decision, KeyframeConfig, Selector};
use crate::source::{open, Source, VideoInfo};
use crate::VideoError;

/// Consecutive unreadable packets after which the rest of the file is given up.
const MAX_CONSECUTIVE_READ_ERRORS: u32 = 1000;
/// Frames the decoder may return fewer than the container lists before the file
/// counts as cut short (edit lists legitimately drop a frame or two).
const MISSING_FRAMES_TOLERANCE: u64 = 2;
/// Progress is reported every this many decoded frames.
const PROGRESS_STEP: u64 = 25;

/// One kept frame.
#[derive(Debug, Clone)]
pub struct Keyframe {
    /// Frame number from 0, in presentation order.
    pub index: u64,
    /// Presentation time in seconds from the first frame.
    pub time_s: f64,
    pub image: RgbImage,
}

/// How a keyframe run went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyframeSummary {
    /// What the container said about the video.
    pub video: VideoInfo,
    /// Frames decoded (decoding stops after the last frame that can be kept).
    pub frames_decoded: u64,
    /// Frames handed to the callback.
    pub keyframes: u64,
    /// Set when the file ended or broke before its stated end: where and why.
    pub stopped_early: Option<String>,
    /// Other things the user should know (unknown duration, damaged packets, ...).
    pub warnings: Vec<String>,
}

/// Decodes the video at `path` and calls `f` with every frame `cfg` keeps, in order.
///
/// Frame numbers count decoded frames from 0 in presentation order. See
/// [`KeyframeConfig`] for the selection rule.
///
/// # Errors
/// Opening errors ([`VideoError::Open`], [`VideoError::NoVideoStream`],
/// [`VideoError::UnsupportedCodec`]), [`VideoError::InvalidInput`] for a bad `cfg`, and
/// [`VideoError::Callback`] when `f` fails. A truncated or damaged file is not an error:
/// see [`KeyframeSummary::stopped_early`].
///
/// ```no_run
/// use railwatch_video::{for_each_keyframe, KeyframeConfig};
/// let summary = for_each_keyframe("flight.mp4".as_ref(), &KeyframeConfig::default(), |kf| {
///     println!("frame {} at {:.2}s: {}x{}", kf.index, kf.time_s, kf.image.width(), kf.image.height());
///     Ok::<(), std::io::Error>(())
/// })?;
/// if let Some(why) = &summary.stopped_early {
///     eprintln!("warning: {why}");
/// }
/// # Ok::<(), railwatch_video::VideoError>(())
/// ```
pub fn for_each_keyframe<F, E>(
    path: &Path,
    cfg: &KeyframeConfig,
    f: F,
) -> Result<KeyframeSummary, VideoError>
where
    F: FnMut(Keyframe) -> Result<(), E>,
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    for_each_keyframe_with_progress(path, cfg, &NoProgress, f)
}

/// [`for_each_keyframe`] reporting decoded frames to `progress` (total = estimated frame count).
pub fn for_each_keyframe_with_progress<F, E>(
    path: &Path,
    cfg: &KeyframeConfig,
    progress: &dyn Progress,
    mut f: F,
) -> Result<KeyframeSummary, VideoError>
where
    F: FnMut(Keyframe) -> Result<(), E>,
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    cfg.validate().map_err(|message| VideoError::InvalidInput {
        path: path.to_path_buf(),
        message,
    })?;
    let mut src = open(path, true)?;
    let mut warnings = Vec::new();
    match src.info.duration_s {
        None if cfg.skip_end_s > 0.0 => warnings.push(format!(
            "the video's duration is unknown, so the last {} s (landing) are not skipped",
            cfg.skip_end_s
        )),
        Some(d) if cfg.skip_start_s + cfg.skip_end_s >= d => warnings.push(format!(
            "the video is {d:.1} s long, not longer than the {} s skipped at the start plus \
             the {} s skipped at the end: no keyframes (lower the skips for short clips)",
            cfg.skip_start_s, cfg.skip_end_s
        )),
        _ => {}
    }
    let estimated = src.info.frames.unwrap_or(0);
    progress.start("decoding video", estimated);

    let mut run = Run {
        path,
        selector: Selector::new(cfg, src.info.duration_s),
        fps: src.info.fps,
        time_base: f64::from(src.time_base),
        origin: src.start_pts,
        frames_decoded: 0,
        keyframes: 0,
        last_time: None,
        decode_errors: 0,
        corrupt_frames: 0,
        scaler: None,
        decoded: frame::Video::empty(),
        progress,
    };

    let mut packet = Packet::empty();
    let mut consecutive_read_errors = 0u32;
    let mut read_errors = 0u64;
    let mut stopped: Option<String> = None;
    let mut done = false;
    loop {
        match packet.read(&mut src.ictx) {
            Ok(()) => {
                consecutive_read_errors = 0;
                if packet.stream() != src.stream_index {
                    continue;
                }
                if src.decoder.send_packet(&packet).is_err() {
                    run.decode_errors += 1;
                }
                if run.drain(&mut src, &mut f)? == Flow::Done {
                    done = true;
                    break;
                }
            }
            Err(ffmpeg_next::Error::Eof) => break,
            Err(ffmpeg_next::Error::InvalidData) => {
                read_errors += 1;
                consecutive_read_errors += 1;
                if consecutive_read_errors >= MAX_CONSECUTIVE_READ_ERRORS {
                    stopped = Some(format!(
                        "{consecutive_read_errors} packets in a row could not be read"
                    ));
                    break;
                }
            }
            Err(e) => {
                stopped = Some(format!("reading the file failed: {e}"));
                break;
            }
        }
    }
    if !done {
        // Frames still inside the decoder (reordering delay, frame threads).
        if src.decoder.send_eof().is_ok() {
            run.drain(&mut src, &mut f)?;
        }
        if stopped.is_none() {
            stopped = run.shortfall(&src);
        }
    }
    progress.finish();

    if read_errors > 0 && stopped.is_none() {
        warnings.push(format!("{read_errors} damaged packets were skipped"));
    }
    if run.decode_errors > 0 || run.corrupt_frames > 0 {
        warnings.push(format!(
            "{} packets failed to decode and {} frames were flagged as damaged; \
             frames near them may be smeared",
            run.decode_errors, run.corrupt_frames
        ));
    }
    let stopped_early = stopped.map(|why| match run.last_time {
        Some(t) => format!(
            "{}: stopped after frame {} (t={t:.2}s){}: {why}",
            path.display(),
            run.frames_decoded.saturating_sub(1),
            src.info
                .duration_s
                .map(|d| format!(" of {d:.2}s"))
                .unwrap_or_default()
        ),
        None => format!("{}: no frame could be decoded: {why}", path.display()),
    });
    for w in warnings.iter().chain(stopped_early.iter()) {
        tracing::warn!("{}", w);
        progress.message(w);
    }
    Ok(KeyframeSummary {
        video: src.info.clone(),
        frames_decoded: run.frames_decoded,
        keyframes: run.keyframes,
        stopped_early,
        warnings,
    })
}

#[derive(Debug, PartialEq, Eq)]
enum Flow {
    More,
    Done,
}

/// State of one decoding pass.
struct Run<'a> {
    path: &'a Path,
    selector: Selector,
    fps: f64,
    time_base: f64,
    origin: Option<i64>,
    frames_decoded: u64,
    keyframes: u64,
    last_time: Option<f64>,
    decode_errors: u64,
    corrupt_frames: u64,
    scaler: Option<(ScalerKey, software::scaling::Context)>,
    decoded: frame::Video,
    progress: &'a dyn Progress,
}

type ScalerKey = (format::Pixel, u32, u32, color::Space, color::Range);

impl Run<'_> {
    /// Takes every frame the decoder has ready.
    fn drain<F, E>(&mut self, src: &mut Source, f: &mut F) -> Result<Flow, VideoError>
    where
        F: FnMut(Keyframe) -> Result<(), E>,
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        loop {
            match src.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => {}
                Err(ffmpeg_next::Error::Eof) => return Ok(Flow::More),
                Err(ffmpeg_next::Error::Other { errno }) if errno == ffmpeg_next::error::EAGAIN => {
                    return Ok(Flow::More)
                }
                Err(_) => {
                    self.decode_errors += 1;
                    return Ok(Flow::More);
                }
            }
            let index = self.frames_decoded;
            self.frames_decoded += 1;
            if self.decoded.is_corrupt() {
                self.corrupt_frames += 1;
            }
            let time_s = self.time_of(index);
            self.last_time = Some(time_s);
            if self.frames_decoded % PROGRESS_STEP == 0 {
                self.progress.inc(PROGRESS_STEP);
            }
            match self.selector.decide(index, time_s) {
                Decision::Skip => {}
                Decision::Done => return Ok(Flow::Done),
                Decision::Keep => {
                    let image = self.current_as_rgb()?;
                    self.keyframes += 1;
                    f(Keyframe {
                        index,
                        time_s,
                        image,
                    })
                    .map_err(|e| VideoError::Callback {
                        path: self.path.to_path_buf(),
                        frame: index,
                        source: e.into(),
                    })?;
                }
            }
        }
    }

    /// Presentation time of the frame just decoded, in seconds from the first frame.
    fn time_of(&mut self, index: u64) -> f64 {
        match self.decoded.timestamp().or(self.decoded.pts()) {
            Some(ts) if self.time_base > 0.0 => {
                let origin = *self.origin.get_or_insert(ts);
                (ts - origin) as f64 * self.time_base
            }
            _ if self.fps > 0.0 => index as f64 / self.fps,
            _ => self.last_time.unwrap_or(0.0),
        }
    }

    /// Converts the frame just decoded to an RGB image.
    fn current_as_rgb(&mut self) -> Result<RgbImage, VideoError> {
        let key = (
            self.decoded.format(),
            self.decoded.width(),
            self.decoded.height(),
            self.decoded.color_space(),
            self.decoded.color_range(),
        );
        let ff = |what: &str, source| VideoError::Ffmpeg {
            path: self.path.to_path_buf(),
            what: what.into(),
            source,
        };
        if self.scaler.as_ref().map(|(k, _)| *k) != Some(key) {
            let ctx = software::scaling::Context::get(
                key.0,
                key.1,
                key.2,
                format::Pixel::RGB24,
                key.1,
                key.2,
                software::scaling::Flags::BILINEAR,
            )
            .map_err(|e| ff("cannot set up conversion to RGB", e))?;
            let mut ctx = ctx;
            set_source_colorspace(&mut ctx, key.3, key.4);
            self.scaler = Some((key, ctx));
        }
        let mut rgb = frame::Video::empty();
        if let Some((_, scaler)) = self.scaler.as_mut() {
            scaler
                .run(&self.decoded, &mut rgb)
                .map_err(|e| VideoError::Ffmpeg {
                    path: self.path.to_path_buf(),
                    what: "conversion to RGB failed".into(),
                    source: e,
                })?;
        }
        let (w, h) = (key.1 as usize, key.2 as usize);
        let stride = rgb.stride(0);
        let data = rgb.data(0);
        let mut out = Vec::with_capacity(3 * w * h);
        for y in 0..h {
            out.extend_from_slice(&data[y * stride..y * stride + 3 * w]);
        }
        RgbImage::from_raw(key.1, key.2, out).ok_or_else(|| VideoError::InvalidInput {
            path: self.path.to_path_buf(),
            message: format!("decoded frame has an impossible size {w}x{h}"),
        })
    }

    /// Why the file ended before its stated end, when it did.
    fn shortfall(&self, src: &Source) -> Option<String> {
        if let Some(listed) = src.listed_frames {
            if self.frames_decoded + MISSING_FRAMES_TOLERANCE < listed {
                return Some(format!(
                    "the file ends after {} of the {listed} frames its index lists \
                     (truncated or damaged file)",
                    self.frames_decoded
                ));
            }
            return None;
        }
        let (duration, last) = (src.info.duration_s?, self.last_time.unwrap_or(0.0));
        let frame_time = if self.fps > 0.0 { 1.0 / self.fps } else { 0.0 };
        let slack = (1.0f64).max((MISSING_FRAMES_TOLERANCE + 1) as f64 * frame_time);
        (last + slack < duration).then(|| {
            format!(
                "the last frame is at {last:.2}s but the file says it lasts {duration:.2}s \
                 (truncated or damaged file)"
            )
        })
    }
}

/// Tells swscale which YUV matrix and range the decoded frames use, as tagged in the
/// stream (drone cameras tag HD/4K video BT.709; untagged video is taken as BT.601,
/// swscale's default, which is also what [`crate::VideoWriter`] writes).
fn set_source_colorspace(
    ctx: &mut software::scaling::Context,
    space: color::Space,
    range: color::Range,
) {
    use ffmpeg_next::ffi;
    let cs = match space {
        color::Space::BT709 => ffi::SWS_CS_ITU709,
        color::Space::BT2020NCL | color::Space::BT2020CL => ffi::SWS_CS_BT2020,
        color::Space::SMPTE240M => ffi::SWS_CS_SMPTE240M,
        color::Space::FCC => ffi::SWS_CS_FCC,
        _ => ffi::SWS_CS_DEFAULT,
    };
    // SAFETY: `ctx` is a valid, initialised SwsContext owned by us; the pointers written by
    // sws_getColorspaceDetails point at swscale's static tables, valid for the process.
    unsafe {
        let c = ctx.as_mut_ptr();
        let mut inv_table: *mut CInt = std::ptr::null_mut();
        let mut table: *mut CInt = std::ptr::null_mut();
        let (mut src_range, mut dst_range, mut brightness, mut contrast, mut saturation) =
            (0, 0, 0, 0, 0);
        let got = ffi::sws_getColorspaceDetails(
            c,
            &mut inv_table,
            &mut src_range,
            &mut table,
            &mut dst_range,
            &mut brightness,
            &mut contrast,
            &mut saturation,
        );
        if got < 0 {
            return;
        }
        let src_full = match range {
            color::Range::JPEG => 1,
            color::Range::MPEG => 0,
            _ => src_range,
        };
        ffi::sws_setColorspaceDetails(
            c,
            ffi::sws_getCoefficients(cs),
            src_full,
            table,
            dst_range,
            brightness,
            contrast,
            saturation,
        );
    }
}

type CInt = std::os::raw::c_int;
