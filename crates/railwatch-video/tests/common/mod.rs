//! Test videos whose frames carry their own frame number, so a test can tell WHICH frame it got.

#![allow(dead_code)]

use std::path::Path;

use image::{Rgb, RgbImage};
use railwatch_video::VideoWriter;

pub const W: u32 = 160;
pub const H: u32 = 120;
/// Bits of the frame number drawn as blocks across the top half of the frame.
const BITS: u32 = 8;

/// Frame `i`: bit k of `i` is a white (1) or black (0) block of 20x60 px, on a grey
/// background; the bottom half is a gradient so the encoder sees some texture.
pub fn frame(i: u64) -> RgbImage {
    let bw = W / BITS;
    RgbImage::from_fn(W, H, |x, y| {
        if y < H / 2 {
            let bit = (x / bw).min(BITS - 1);
            if (i >> bit) & 1 == 1 {
                Rgb([255, 255, 255])
            } else {
                Rgb([0, 0, 0])
            }
        } else {
            let v = (x + y) as u8;
            Rgb([v, 128, 255 - v])
        }
    })
}

/// Reads back the frame number drawn by [`frame`] (sampling each block's centre).
pub fn read_index(img: &RgbImage) -> u64 {
    let bw = img.width() / BITS;
    let mut i = 0;
    for bit in 0..BITS {
        let p = img.get_pixel(bit * bw + bw / 2, img.height() / 4);
        let luma = (p[0] as u32 + p[1] as u32 + p[2] as u32) / 3;
        if luma > 128 {
            i |= 1 << bit;
        }
    }
    i
}

/// Writes `n` numbered frames at `fps` as H.264 MP4.
pub fn make_video(path: &Path, n: u64, fps: f64) {
    let mut w = VideoWriter::create(path, W, H, fps).expect("create writer");
    for i in 0..n {
        w.push(&frame(i)).expect("push frame");
    }
    w.finish().expect("finish");
}

/// Whether the `ffmpeg` program is on PATH (for tests that make audio-only or HEVC files).
pub fn have_ffmpeg_program() -> bool {
    std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}
