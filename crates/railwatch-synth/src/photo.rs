//! The camera's photometric pipeline on the linear render: auto exposure with
//! a random offset, white balance, vignetting, defocus and motion blur, sensor
//! noise, a tone curve and sRGB encoding to 8 bits. JPEG compression happens
//! when files are written.

use image::RgbImage;

use crate::rng::Rng;
use crate::style::Knobs;

/// The sampled photometric settings of one image.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Photo {
    pub ev: f32,
    pub wb: [f32; 3],
    pub vignette: f32,
    pub blur_sigma: f32,
    pub motion_px: f32,
    pub motion_angle: f32,
    pub noise: f32,
    pub contrast: f32,
}

impl Photo {
    /// Samples settings; `k.photo` scales how harsh they get.
    pub fn sample(rng: &mut Rng, k: &Knobs) -> Photo {
        let s = k.photo;
        let t = rng.range(-0.12, 0.12) * s.min(1.3);
        let tint = rng.range(-0.04, 0.04) * s;
        Photo {
            ev: rng.range(-0.8, 0.6) * s.min(1.3),
            wb: [1.0 + t, 1.0 + tint, 1.0 - t],
            vignette: rng.range(0.0, 0.35) * s.min(1.2),
            blur_sigma: if rng.chance(0.6) {
                rng.range(0.2, 1.1) * s
            } else {
                0.0
            },
            motion_px: if rng.chance(0.3 * s) {
                rng.range(1.0, 5.0) * s
            } else {
                0.0
            },
            motion_angle: rng.range(0.0, std::f32::consts::PI),
            noise: rng.range(0.002, 0.02) * s,
            contrast: rng.range(0.85, 1.2),
        }
    }
}

fn gauss_kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i32;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    for v in &mut k {
        *v /= s;
    }
    k
}

/// Separable Gaussian blur of a 3-channel buffer.
fn blur(buf: &mut [f32], w: usize, h: usize, sigma: f32) {
    let k = gauss_kernel(sigma);
    let r = (k.len() / 2) as i64;
    let mut tmp = vec![0.0f32; buf.len()];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (i, kv) in k.iter().enumerate() {
                let xx = (x as i64 + i as i64 - r).clamp(0, w as i64 - 1) as usize;
                let o = (y * w + xx) * 3;
                acc[0] += kv * buf[o];
                acc[1] += kv * buf[o + 1];
                acc[2] += kv * buf[o + 2];
            }
            let o = (y * w + x) * 3;
            tmp[o..o + 3].copy_from_slice(&acc);
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (i, kv) in k.iter().enumerate() {
                let yy = (y as i64 + i as i64 - r).clamp(0, h as i64 - 1) as usize;
                let o = (yy * w + x) * 3;
                acc[0] += kv * tmp[o];
                acc[1] += kv * tmp[o + 1];
                acc[2] += kv * tmp[o + 2];
            }
            let o = (y * w + x) * 3;
            buf[o..o + 3].copy_from_slice(&acc);
        }
    }
}

/// Linear motion blur: average of taps along a segment of `len` pixels.
fn motion(buf: &mut [f32], w: usize, h: usize, len: f32, angle: f32) {
    let taps = (len.ceil() as usize + 1).max(2);
    let (dx, dy) = (angle.cos() * len, angle.sin() * len);
    let src = buf.to_vec();
    let sample = |x: f32, y: f32, c: usize| {
        let xi = x.round().clamp(0.0, w as f32 - 1.0) as usize;
        let yi = y.round().clamp(0.0, h as f32 - 1.0) as usize;
        src[(yi * w + xi) * 3 + c]
    };
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for t in 0..taps {
                let f = t as f32 / (taps - 1) as f32 - 0.5;
                let (sx, sy) = (x as f32 + f * dx, y as f32 + f * dy);
                for (c, a) in acc.iter_mut().enumerate() {
                    *a += sample(sx, sy, c);
                }
            }
            let o = (y * w + x) * 3;
            for c in 0..3 {
                buf[o + c] = acc[c] / taps as f32;
            }
        }
    }
}

/// Entries of the sRGB table.
const LUT_N: usize = 4096;

/// A cheap approximately standard-normal draw: the sum of four 16-bit uniforms.
fn approx_normal(r: u64) -> f32 {
    let s = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
    // Sum of 4 U(0,1): mean 2, variance 1/3.
    (s as f32 / 65535.0 - 2.0) * 1.732_050_8
}

fn srgb(x: f32) -> f32 {
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// Applies the pipeline to the linear buffer and returns the 8-bit image.
pub fn develop(mut buf: Vec<f32>, w: u32, h: u32, p: &Photo, rng: &mut Rng) -> RgbImage {
    let (wu, hu) = (w as usize, h as usize);
    // Auto exposure on the mean log luminance, then the sampled offset.
    let mut logsum = 0.0f64;
    let n = (wu * hu).max(1);
    for px in buf.chunks_exact(3) {
        let l = 0.2126 * px[0] + 0.7152 * px[1] + 0.0722 * px[2];
        logsum += ((l + 1e-3) as f64).ln();
    }
    let mean = (logsum / n as f64).exp() as f32;
    // Keep the bright end (sky, sunlit concrete) from blowing out: the 97th
    // percentile of luminance (on a subsample) should land below the shoulder.
    let mut lums: Vec<f32> = buf
        .chunks_exact(3)
        .step_by(7)
        .map(|px| 0.2126 * px[0] + 0.7152 * px[1] + 0.0722 * px[2])
        .collect();
    let hi = if lums.is_empty() {
        1.0
    } else {
        let k = (lums.len() as f32 * 0.97) as usize;
        let k = k.min(lums.len() - 1);
        *lums.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
    };
    let gain = (0.2 / mean.max(1e-4)).min(1.6 / hi.max(1e-4)) * 2f32.powf(p.ev);
    let (cx, cy) = (0.5 * w as f32, 0.5 * h as f32);
    let rn = 1.0 / (cx * cx + cy * cy);
    for y in 0..hu {
        for x in 0..wu {
            let dx = x as f32 + 0.5 - cx;
            let dy = y as f32 + 0.5 - cy;
            let v = 1.0 - p.vignette * (dx * dx + dy * dy) * rn;
            let o = (y * wu + x) * 3;
            for c in 0..3 {
                buf[o + c] *= gain * p.wb[c] * v;
            }
        }
    }
    if p.blur_sigma > 0.15 {
        blur(&mut buf, wu, hu, p.blur_sigma);
    }
    if p.motion_px >= 1.0 {
        motion(&mut buf, wu, hu, p.motion_px, p.motion_angle);
    }
    // Tone curve + sRGB as a table over the tone-mapped value.
    let lut: Vec<f32> = (0..=LUT_N)
        .map(|i| srgb(i as f32 / LUT_N as f32) * 255.0)
        .collect();
    let mut img = RgbImage::new(w, h);
    for (i, px) in img.pixels_mut().enumerate() {
        let o = i * 3;
        let l = (buf[o] + buf[o + 1] + buf[o + 2]) / 3.0;
        let shot = p.noise * (l.max(0.0) + 0.02).sqrt();
        let r = rng.next_u64();
        let common = approx_normal(r) * shot;
        let r2 = rng.next_u64();
        for c in 0..3 {
            let x = buf[o + c] + common + 0.4 * shot * approx_normal(r2.rotate_left(16 * c as u32));
            // Filmic shoulder then a contrast tweak around mid grey.
            let t = x.max(0.0) / (1.0 + 0.35 * x.max(0.0));
            let t = (0.45 + (t - 0.45) * p.contrast).clamp(0.0, 1.0);
            let dither = ((r >> (8 * c + 40)) & 0xff) as f32 / 255.0 - 0.5;
            let v = lut[(t * LUT_N as f32) as usize] + dither + 0.5;
            px.0[c] = v.clamp(0.0, 255.0) as u8;
        }
    }
    img
}
