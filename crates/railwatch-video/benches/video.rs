//! Speed of keyframe decoding and of H.264 encoding.
//!
//! The clips are made in the setup with [`VideoWriter`] (x264 `ultrafast`): 1080p30 and
//! 2160p (4K) 60 fps, 2 s each, moving gradient content. Decoding uses FFmpeg's frame
//! threads (all cores).
//!
//! `cargo bench -p railwatch-video --bench video`

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use image::{Rgb, RgbImage};
use railwatch_video::{for_each_keyframe, EncoderConfig, KeyframeConfig, VideoWriter};

fn main() {
    divan::main();
}

fn frame(w: u32, h: u32, i: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        Rgb([
            (x / 8 + i * 3) as u8,
            (y / 8 + i) as u8,
            ((x ^ y) / 16) as u8,
        ])
    })
}

fn clip(w: u32, h: u32, fps: f64, seconds: u32) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("railwatch-video-bench-{}", std::process::id()));
    let p = dir.join(format!("clip_{w}x{h}_{fps}.mp4"));
    if !p.exists() {
        let cfg = EncoderConfig {
            preset: "ultrafast".into(),
            ..Default::default()
        };
        let mut wr = VideoWriter::create_with(&p, w, h, fps, &cfg).expect("writer");
        for i in 0..(fps as u32 * seconds) {
            wr.push(&frame(w, h, i)).expect("push");
        }
        wr.finish().expect("finish");
    }
    p
}

fn hd() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| clip(1920, 1080, 30.0, 2))
}

fn uhd() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| clip(3840, 2160, 60.0, 2))
}

fn keyframes(path: &Path, every: u64) -> u64 {
    let cfg = KeyframeConfig {
        every,
        every_seconds: None,
        skip_start_s: 0.0,
        skip_end_s: 0.0,
    };
    let s = for_each_keyframe(path, &cfg, |kf| {
        divan::black_box(kf.image.as_raw().len());
        Ok::<(), std::io::Error>(())
    })
    .expect("decode");
    s.frames_decoded
}

/// 60 frames of 1080p: decode all, convert every 100th (paper setting) to RGB.
#[divan::bench(sample_count = 10)]
fn decode_1080p_60_frames_every_100(b: divan::Bencher) {
    let p = hd();
    b.bench(|| keyframes(p, 100));
}

/// 60 frames of 1080p: decode and convert every frame to RGB.
#[divan::bench(sample_count = 10)]
fn decode_1080p_60_frames_all_rgb(b: divan::Bencher) {
    let p = hd();
    b.bench(|| keyframes(p, 1));
}

/// 120 frames of 4K60: decode all, convert every 100th to RGB.
#[divan::bench(sample_count = 5)]
fn decode_4k_120_frames_every_100(b: divan::Bencher) {
    let p = uhd();
    b.bench(|| keyframes(p, 100));
}

/// Encoding 30 frames of 1080p with the default settings (x264 `veryfast`, CRF 18).
#[divan::bench(sample_count = 5)]
fn encode_1080p_30_frames(b: divan::Bencher) {
    let frames: Vec<RgbImage> = (0..30).map(|i| frame(1920, 1080, i)).collect();
    let dir = tempfile::tempdir().expect("tempdir");
    b.bench(|| {
        let mut w =
            VideoWriter::create(&dir.path().join("enc.mp4"), 1920, 1080, 30.0).expect("writer");
        for f in &frames {
            w.push(f).expect("push");
        }
        w.finish().expect("finish")
    });
}
