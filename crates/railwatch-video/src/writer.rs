//! H.264-in-MP4 encoding of a sequence of RGB frames (the synthetic flight renderer's output).
//!
//! Frames go through libx264 inside libavcodec (no external program). The MP4
//! is written under a temporary name next to the destination and renamed into
//! place by [`VideoWriter::finish`], so a crash or an early drop never leaves a
//! half-written video at the destination. The index (`moov` box) is moved to
//! the front of the file (`faststart`), which also lets a reader recover the
//! frames of a copy that was cut short. This module does not read video; see
//! [`crate::for_each_keyframe`].

use std::path::{Path, PathBuf};

use ffmpeg_next::{codec, encoder, format, frame, software, Dictionary, Packet, Rational};
use image::RgbImage;
use serde::{Deserialize, Serialize};

use crate::ffmpeg_init::{check_path, init};
use crate::VideoError;

/// Encoder settings. The defaults give visually lossless 8-bit H.264 that any player opens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EncoderConfig {
    /// x264 constant rate factor: 0 lossless, 18 visually lossless, 23 x264's default.
    pub crf: u32,
    /// x264 speed preset (`ultrafast` .. `veryslow`).
    pub preset: String,
    /// Frames between forced keyframes (GOP length); 0 lets x264 choose.
    pub keyframe_interval: u32,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            crf: 18,
            preset: "veryfast".into(),
            keyframe_interval: 0,
        }
    }
}

/// Writes RGB frames as an H.264 MP4 file.
///
/// ```no_run
/// # fn main() -> Result<(), railwatch_video::VideoError> {
/// let mut w = railwatch_video::VideoWriter::create("flight.mp4".as_ref(), 640, 480, 30.0)?;
/// for i in 0..90u8 {
///     w.push(&image::RgbImage::from_pixel(640, 480, image::Rgb([i, i, i])))?;
/// }
/// w.finish()?;
/// # Ok(()) }
/// ```
pub struct VideoWriter {
    path: PathBuf,
    tmp: PathBuf,
    octx: format::context::Output,
    encoder: encoder::Video,
    scaler: software::scaling::Context,
    rgb: frame::Video,
    yuv: frame::Video,
    stream_index: usize,
    encoder_time_base: Rational,
    width: u32,
    height: u32,
    frames: i64,
    finished: bool,
}

impl VideoWriter {
    /// Starts an H.264 MP4 at `path` with [`EncoderConfig::default`].
    ///
    /// `width` and `height` must be even (4:2:0 chroma) and `fps` positive and finite.
    ///
    /// # Errors
    /// [`VideoError::InvalidInput`] for bad sizes or rates, [`VideoError::UnsupportedCodec`]
    /// when FFmpeg has no H.264 encoder, [`VideoError::Ffmpeg`] / [`VideoError::Io`] when the
    /// file cannot be created.
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<Self, VideoError> {
        Self::create_with(path, width, height, fps, &EncoderConfig::default())
    }

    /// Like [`VideoWriter::create`] with explicit encoder settings.
    pub fn create_with(
        path: &Path,
        width: u32,
        height: u32,
        fps: f64,
        cfg: &EncoderConfig,
    ) -> Result<Self, VideoError> {
        init();
        check_path(path)?;
        let invalid = |message: String| VideoError::InvalidInput {
            path: path.to_path_buf(),
            message,
        };
        if width == 0 || height == 0 || width % 2 != 0 || height % 2 != 0 {
            return Err(invalid(format!(
                "frame size {width}x{height}: H.264 4:2:0 needs a positive even width and height"
            )));
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(invalid(format!("frame rate {fps} must be positive")));
        }
        let ff = |what: &str| {
            let what = what.to_string();
            let path = path.to_path_buf();
            move |source| VideoError::Ffmpeg { path, what, source }
        };

        let tmp = temp_name(path);
        if let Some(dir) = tmp.parent() {
            std::fs::create_dir_all(dir).map_err(|source| VideoError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let codec = encoder::find_by_name("libx264")
            .or_else(|| encoder::find(codec::Id::H264))
            .ok_or_else(|| VideoError::UnsupportedCodec {
                path: path.to_path_buf(),
                codec: "h264".into(),
                reason: "no H.264 encoder (libx264) in libavcodec".into(),
            })?;
        let mut octx = format::output_as(&tmp, "mp4").map_err(ff("cannot create the MP4 file"))?;
        // From here on, a failure must remove the temporary file.
        let guard = TempGuard(Some(tmp.clone()));
        let global_header = octx.format().flags().contains(format::Flags::GLOBAL_HEADER);
        let rate = Rational::from(fps);
        let time_base = rate.invert();

        let mut enc = codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(ff("cannot set up the H.264 encoder"))?;
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(format::Pixel::YUV420P);
        enc.set_time_base(time_base);
        enc.set_frame_rate(Some(rate));
        if cfg.keyframe_interval > 0 {
            enc.set_gop(cfg.keyframe_interval);
        }
        if global_header {
            enc.set_flags(codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = Dictionary::new();
        opts.set("preset", &cfg.preset);
        opts.set("crf", &cfg.crf.to_string());
        let encoder = enc
            .open_with(opts)
            .map_err(ff("cannot open the H.264 encoder with these settings"))?;

        let stream_index = {
            let mut ost = octx
                .add_stream(codec)
                .map_err(ff("cannot add a video stream"))?;
            ost.set_parameters(&encoder);
            ost.set_time_base(time_base);
            ost.set_avg_frame_rate(rate);
            ost.set_rate(rate);
            ost.index()
        };
        let mut mux_opts = Dictionary::new();
        mux_opts.set("movflags", "+faststart");
        octx.write_header_with(mux_opts)
            .map_err(ff("cannot write the MP4 header"))?;

        let scaler = software::scaling::Context::get(
            format::Pixel::RGB24,
            width,
            height,
            format::Pixel::YUV420P,
            width,
            height,
            software::scaling::Flags::BICUBIC,
        )
        .map_err(ff("cannot set up RGB to YUV conversion"))?;

        let mut guard = guard;
        guard.0 = None;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            octx,
            encoder,
            scaler,
            rgb: frame::Video::new(format::Pixel::RGB24, width, height),
            yuv: frame::Video::empty(),
            stream_index,
            encoder_time_base: time_base,
            width,
            height,
            frames: 0,
            finished: false,
        })
    }

    /// Appends one frame. It must have the size given to [`VideoWriter::create`].
    ///
    /// # Errors
    /// [`VideoError::InvalidInput`] on a size mismatch, [`VideoError::Ffmpeg`] when encoding fails.
    pub fn push(&mut self, img: &RgbImage) -> Result<(), VideoError> {
        if img.dimensions() != (self.width, self.height) {
            return Err(VideoError::InvalidInput {
                path: self.path.clone(),
                message: format!(
                    "frame {} is {}x{}, the video is {}x{}",
                    self.frames,
                    img.width(),
                    img.height(),
                    self.width,
                    self.height
                ),
            });
        }
        let row = 3 * self.width as usize;
        let stride = self.rgb.stride(0);
        let data = self.rgb.data_mut(0);
        for (y, src) in img.as_raw().chunks_exact(row).enumerate() {
            data[y * stride..y * stride + row].copy_from_slice(src);
        }
        let path = self.path.clone();
        let ff = |what: &'static str| {
            let path = path.clone();
            move |source| VideoError::Ffmpeg {
                path,
                what: what.into(),
                source,
            }
        };
        self.scaler
            .run(&self.rgb, &mut self.yuv)
            .map_err(ff("RGB to YUV conversion failed"))?;
        self.yuv.set_pts(Some(self.frames));
        self.encoder
            .send_frame(&self.yuv)
            .map_err(ff("H.264 encoding failed"))?;
        self.frames += 1;
        self.drain()
    }

    /// Number of frames pushed so far.
    pub fn frames(&self) -> u64 {
        self.frames as u64
    }

    /// Flushes the encoder, writes the MP4 index and renames the file into place.
    ///
    /// Returns the path written. Dropping a writer without calling `finish` discards the video.
    pub fn finish(mut self) -> Result<PathBuf, VideoError> {
        let path = self.path.clone();
        let ff = |what: &'static str| {
            let path = path.clone();
            move |source| VideoError::Ffmpeg {
                path,
                what: what.into(),
                source,
            }
        };
        self.encoder
            .send_eof()
            .map_err(ff("cannot flush the H.264 encoder"))?;
        self.drain()?;
        self.octx
            .write_trailer()
            .map_err(ff("cannot write the MP4 index"))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|source| VideoError::Io {
            path: self.path.clone(),
            source,
        })?;
        self.finished = true;
        Ok(path)
    }

    /// Moves every packet the encoder has ready into the file.
    fn drain(&mut self) -> Result<(), VideoError> {
        let mut packet = Packet::empty();
        let stream_tb = self
            .octx
            .stream(self.stream_index)
            .map(|s| s.time_base())
            .unwrap_or(self.encoder_time_base);
        loop {
            match self.encoder.receive_packet(&mut packet) {
                Ok(()) => {
                    packet.set_stream(self.stream_index);
                    packet.rescale_ts(self.encoder_time_base, stream_tb);
                    packet.write_interleaved(&mut self.octx).map_err(|source| {
                        VideoError::Ffmpeg {
                            path: self.path.clone(),
                            what: "cannot write to the MP4 file".into(),
                            source,
                        }
                    })?;
                }
                Err(ffmpeg_next::Error::Eof) => return Ok(()),
                Err(ffmpeg_next::Error::Other { errno }) if errno == ffmpeg_next::error::EAGAIN => {
                    return Ok(())
                }
                Err(source) => {
                    return Err(VideoError::Ffmpeg {
                        path: self.path.clone(),
                        what: "H.264 encoding failed".into(),
                        source,
                    })
                }
            }
        }
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Removes a temporary file unless disarmed (used while the writer is being set up).
struct TempGuard(Option<PathBuf>);

impl Drop for TempGuard {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// `dir/.name.partial-<pid>.mp4`: same folder (so the rename is atomic), hidden, unique per process.
fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "video".into());
    let tmp = format!(".{name}.partial-{}.mp4", std::process::id());
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.join(tmp),
        _ => PathBuf::from(tmp),
    }
}
