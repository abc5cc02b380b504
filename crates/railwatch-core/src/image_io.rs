//! Decoding images from disk, safely.
//!
//! [`load_rgb`] reads a JPEG or PNG (any bit depth, grey, RGB or RGBA), refuses
//! files whose header claims more pixels than [`DecodeLimits`] allow *before*
//! allocating the pixel buffer (decompression bombs), honours the EXIF
//! orientation tag so that the returned pixels are the image as displayed
//! (labels follow the displayed image), and converts to 8-bit RGB. A JPEG cut
//! before its end-of-image marker (a half-copied file) is refused, although the
//! decoder itself would fill the missing part with grey.
//!
//! Errors name the file and the problem. This module does not resize or
//! build pyramids; the feature code does that.

use std::io::BufReader;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageDecoder, ImageReader, RgbImage};

/// Limits applied before an image is decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeLimits {
    /// Largest accepted width or height, pixels.
    pub max_side: u32,
    /// Largest accepted width x height.
    pub max_pixels: u64,
    /// Largest decoder allocation in bytes.
    pub max_alloc: u64,
}

impl Default for DecodeLimits {
    /// 16384 px a side, 100 megapixels (a 20 MP drone still is 5472x3648), 1 GiB of buffers.
    fn default() -> Self {
        Self {
            max_side: 16_384,
            max_pixels: 100_000_000,
            max_alloc: 1 << 30,
        }
    }
}

/// Why an image could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ImageLoadError {
    #[error("{path}: cannot read file: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: file is empty")]
    Empty { path: PathBuf },
    #[error("{path}: not a supported image (JPEG or PNG): {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: image is {width}x{height}, over the limit of {max_side} px a side or {max_pixels} pixels")]
    TooLarge {
        path: PathBuf,
        width: u32,
        height: u32,
        max_side: u32,
        max_pixels: u64,
    },
    #[error("{path}: image data is corrupt or truncated: {reason}")]
    Decode { path: PathBuf, reason: String },
}

/// Reads an image file as 8-bit RGB, as displayed (EXIF orientation applied).
///
/// # Errors
/// [`ImageLoadError`] naming the file: unreadable, empty, not an image, over the
/// limits, or corrupt.
pub fn load_rgb(path: &Path, limits: &DecodeLimits) -> Result<RgbImage, ImageLoadError> {
    load_dynamic(path, limits).map(|d| d.into_rgb8())
}

/// Reads an image file as decoded, with orientation applied but no colour conversion.
pub fn load_dynamic(path: &Path, limits: &DecodeLimits) -> Result<DynamicImage, ImageLoadError> {
    let p = || path.to_path_buf();
    let meta =
        std::fs::metadata(path).map_err(|source| ImageLoadError::Io { path: p(), source })?;
    if meta.len() == 0 {
        return Err(ImageLoadError::Empty { path: p() });
    }
    let mut decoder = open_decoder(path)?;
    let (width, height) = decoder.dimensions();
    if width == 0
        || height == 0
        || width > limits.max_side
        || height > limits.max_side
        || u64::from(width) * u64::from(height) > limits.max_pixels
    {
        return Err(ImageLoadError::TooLarge {
            path: p(),
            width,
            height,
            max_side: limits.max_side,
            max_pixels: limits.max_pixels,
        });
    }
    let mut lim = image::Limits::default();
    lim.max_image_width = Some(limits.max_side);
    lim.max_image_height = Some(limits.max_side);
    lim.max_alloc = Some(limits.max_alloc);
    decoder.set_limits(lim).map_err(|e| classify(path, e))?;
    check_jpeg_complete(path)?;
    let orientation = decoder.orientation().ok();
    let mut img = DynamicImage::from_decoder(decoder).map_err(|e| classify(path, e))?;
    if let Some(o) = orientation {
        img.apply_orientation(o);
    }
    Ok(img)
}

/// Reads only the header: `(width, height)` as displayed (EXIF rotation swaps them).
pub fn dimensions(path: &Path) -> Result<(u32, u32), ImageLoadError> {
    let mut decoder = open_decoder(path)?;
    let (w, h) = decoder.dimensions();
    let swap = matches!(
        decoder.orientation(),
        Ok(image::metadata::Orientation::Rotate90
            | image::metadata::Orientation::Rotate270
            | image::metadata::Orientation::Rotate90FlipH
            | image::metadata::Orientation::Rotate270FlipH)
    );
    Ok(if swap { (h, w) } else { (w, h) })
}

/// Opens `path` and reads its header: a decoder for a recognised JPEG or PNG.
fn open_decoder(path: &Path) -> Result<impl ImageDecoder, ImageLoadError> {
    let p = || path.to_path_buf();
    let file =
        std::fs::File::open(path).map_err(|source| ImageLoadError::Io { path: p(), source })?;
    let reader = ImageReader::new(BufReader::new(file))
        .with_guessed_format()
        .map_err(|source| ImageLoadError::Io { path: p(), source })?;
    if reader.format().is_none() {
        return Err(ImageLoadError::Format {
            path: p(),
            reason: "unrecognised file signature".into(),
        });
    }
    reader.into_decoder().map_err(|e| classify(path, e))
}

/// Refuses a JPEG that ends before its end-of-image marker.
///
/// The JPEG decoder fills a file cut inside its compressed data with grey and
/// reports no error, so a half-copied file would be inspected as if its lower
/// part were empty. Walks the marker segments (skipping each by its length, so
/// an embedded EXIF thumbnail's marker is not mistaken for the image's) and the
/// entropy-coded data of each scan up to the first EOI; data after it (camera
/// trailers, embedded previews) is allowed. Files that are not JPEG pass.
fn check_jpeg_complete(path: &Path) -> Result<(), ImageLoadError> {
    let bytes = std::fs::read(path).map_err(|source| ImageLoadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if jpeg_ends_before_eoi(&bytes) {
        return Err(ImageLoadError::Decode {
            path: path.to_path_buf(),
            reason: format!(
                "truncated JPEG: the data ends after {} bytes without an end-of-image marker \
                 (was the file copied completely?)",
                bytes.len()
            ),
        });
    }
    Ok(())
}

/// True when `b` starts like a JPEG and ends before its first EOI marker.
fn jpeg_ends_before_eoi(b: &[u8]) -> bool {
    const MARKER: u8 = 0xFF;
    const EOI: u8 = 0xD9;
    const SOS: u8 = 0xDA;
    let is_rst = |m: u8| (0xD0..=0xD7).contains(&m);
    if !b.starts_with(&[MARKER, 0xD8]) {
        return false;
    }
    let n = b.len();
    let mut i = 2;
    loop {
        if i >= n {
            return true;
        }
        if b[i] != MARKER {
            // Not where a marker should be: the decoder accepted it, so let it be.
            return false;
        }
        while i < n && b[i] == MARKER {
            i += 1; // fill bytes
        }
        let Some(&m) = b.get(i) else {
            return true;
        };
        i += 1;
        if m == EOI {
            return false;
        }
        if is_rst(m) || m == 0x01 {
            continue; // markers without a length
        }
        let (Some(&hi), Some(&lo)) = (b.get(i), b.get(i + 1)) else {
            return true;
        };
        i += usize::from(u16::from_be_bytes([hi, lo]));
        if m == SOS {
            // Entropy-coded data up to the next marker other than stuffing or RST.
            loop {
                if i + 1 >= n {
                    return true;
                }
                if b[i] == MARKER && b[i + 1] != 0x00 && !is_rst(b[i + 1]) && b[i + 1] != MARKER {
                    break;
                }
                i += 1;
            }
        }
    }
}

fn classify(path: &Path, e: image::ImageError) -> ImageLoadError {
    use image::ImageError as E;
    let path = path.to_path_buf();
    match e {
        E::Unsupported(u) => ImageLoadError::Format {
            path,
            reason: u.to_string(),
        },
        E::Limits(l) => ImageLoadError::Decode {
            path,
            reason: format!("decoder limit exceeded: {l}"),
        },
        E::IoError(io) => ImageLoadError::Decode {
            path,
            reason: io.to_string(),
        },
        other => ImageLoadError::Decode {
            path,
            reason: other.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_and_garbage_files_are_named_errors() {
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path().join("empty.jpg");
        std::fs::write(&empty, b"").unwrap();
        let e = load_rgb(&empty, &DecodeLimits::default()).unwrap_err();
        assert!(matches!(e, ImageLoadError::Empty { .. }));
        assert!(e.to_string().contains("empty.jpg"));

        let text = dir.path().join("notes.jpg");
        std::fs::write(&text, b"this is not an image at all").unwrap();
        let e = load_rgb(&text, &DecodeLimits::default()).unwrap_err();
        assert!(matches!(e, ImageLoadError::Format { .. }), "{e}");
    }

    #[test]
    fn grey_png_is_converted_to_rgb() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.png");
        image::GrayImage::from_pixel(3, 2, image::Luma([77]))
            .save(&path)
            .unwrap();
        let rgb = load_rgb(&path, &DecodeLimits::default()).unwrap();
        assert_eq!(rgb.dimensions(), (3, 2));
        assert_eq!(rgb.get_pixel(1, 1).0, [77, 77, 77]);
    }

    #[test]
    fn jpeg_completeness_scan() {
        let mut buf = Vec::new();
        let img = RgbImage::from_fn(32, 24, |x, y| image::Rgb([(x * 7) as u8, (y * 9) as u8, 3]));
        image::codecs::jpeg::JpegEncoder::new(&mut buf)
            .encode_image(&img)
            .unwrap();
        assert!(!jpeg_ends_before_eoi(&buf));
        let mut trailer = buf.clone();
        trailer.extend_from_slice(b"camera trailer");
        assert!(!jpeg_ends_before_eoi(&trailer), "data after EOI is allowed");
        for cut in [3, 10, buf.len() / 2, buf.len() - 1] {
            assert!(jpeg_ends_before_eoi(&buf[..cut]), "cut at {cut}");
        }
        assert!(!jpeg_ends_before_eoi(b"\x89PNG"), "not a JPEG");
    }

    #[test]
    fn limits_refuse_large_images() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.png");
        image::RgbImage::new(64, 64).save(&path).unwrap();
        let lim = DecodeLimits {
            max_side: 32,
            ..Default::default()
        };
        let e = load_rgb(&path, &lim).unwrap_err();
        assert!(
            matches!(e, ImageLoadError::TooLarge { width: 64, .. }),
            "{e}"
        );
    }
}
