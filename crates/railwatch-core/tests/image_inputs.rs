//! Images as a field tool meets them: empty, cut, mislabelled, tiny, 16-bit, grey,
//! with alpha, or rotated by an EXIF tag. `load_rgb` either returns the image as
//! displayed in 8-bit RGB or an error naming the file; it never panics.

use std::path::{Path, PathBuf};

use image::{ImageBuffer, Luma, LumaA, Rgb, RgbImage, Rgba};
use railwatch_core::image_io::{self, DecodeLimits, ImageLoadError};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn load(p: &Path) -> Result<RgbImage, ImageLoadError> {
    image_io::load_rgb(p, &DecodeLimits::default())
}

/// A 64x48 JPEG with texture everywhere (so that the entropy-coded data is long).
fn textured_jpeg() -> Vec<u8> {
    let img = RgbImage::from_fn(64, 48, |x, y| {
        let v = ((x * 37 + y * 91) ^ (x * y)) as u8;
        Rgb([v, v.wrapping_mul(3), 255 - v])
    });
    jpeg_bytes(&img)
}

fn jpeg_bytes(img: &RgbImage) -> Vec<u8> {
    let mut buf = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 95)
        .encode_image(img)
        .unwrap();
    buf
}

#[test]
fn zero_byte_file_is_named_as_empty() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "card-0001.jpg", b"");
    let e = load(&p).unwrap_err();
    assert!(matches!(e, ImageLoadError::Empty { .. }), "{e}");
    assert!(e.to_string().contains("card-0001.jpg"), "{e}");
}

#[test]
fn text_file_named_jpg_is_not_an_image() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "notes.jpg", b"flight log: battery 87%\n");
    let e = load(&p).unwrap_err();
    assert!(matches!(e, ImageLoadError::Format { .. }), "{e}");
    assert!(e.to_string().contains("notes.jpg"), "{e}");
}

#[test]
fn truncated_jpeg_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let full = textured_jpeg();
    // Cut inside the headers, and inside the entropy-coded data.
    for cut in [20, full.len() / 2, full.len() - 2] {
        let p = write(dir.path(), &format!("cut-{cut}.jpg"), &full[..cut]);
        let e = load(&p).expect_err("a cut JPEG is refused");
        assert!(
            matches!(
                e,
                ImageLoadError::Decode { .. } | ImageLoadError::Format { .. }
            ),
            "cut at {cut}: {e}"
        );
        assert!(e.to_string().contains(&format!("cut-{cut}.jpg")), "{e}");
    }
}

#[test]
fn one_pixel_image_loads() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("dot.png");
    RgbImage::from_pixel(1, 1, Rgb([10, 20, 30]))
        .save(&p)
        .unwrap();
    let img = load(&p).unwrap();
    assert_eq!(img.dimensions(), (1, 1));
    assert_eq!(img.get_pixel(0, 0).0, [10, 20, 30]);
}

#[test]
fn sixteen_bit_png_is_scaled_to_eight_bits() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("deep.png");
    ImageBuffer::<Rgb<u16>, Vec<u16>>::from_pixel(5, 3, Rgb([65535, 0, 32896]))
        .save(&p)
        .unwrap();
    let img = load(&p).unwrap();
    assert_eq!(img.dimensions(), (5, 3));
    assert_eq!(img.get_pixel(4, 2).0, [255, 0, 128]);

    let pg = dir.path().join("deep-grey.png");
    ImageBuffer::<Luma<u16>, Vec<u16>>::from_pixel(2, 2, Luma([65535]))
        .save(&pg)
        .unwrap();
    assert_eq!(load(&pg).unwrap().get_pixel(1, 1).0, [255, 255, 255]);
}

#[test]
fn grey_and_grey_alpha_become_rgb() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("grey.jpg");
    image::GrayImage::from_pixel(8, 8, Luma([200]))
        .save(&p)
        .unwrap();
    let img = load(&p).unwrap();
    let px = img.get_pixel(3, 3).0;
    assert!(px.iter().all(|&c| c.abs_diff(200) <= 2), "{px:?}");

    let pa = dir.path().join("grey-alpha.png");
    ImageBuffer::<LumaA<u8>, Vec<u8>>::from_pixel(4, 2, LumaA([90, 10]))
        .save(&pa)
        .unwrap();
    assert_eq!(load(&pa).unwrap().get_pixel(0, 1).0, [90, 90, 90]);
}

#[test]
fn rgba_is_accepted_and_alpha_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rgba.png");
    let mut img = image::RgbaImage::from_pixel(6, 4, Rgba([1, 2, 3, 255]));
    img.put_pixel(5, 3, Rgba([200, 100, 50, 0]));
    img.save(&p).unwrap();
    let rgb = load(&p).unwrap();
    assert_eq!(rgb.dimensions(), (6, 4));
    assert_eq!(rgb.get_pixel(0, 0).0, [1, 2, 3]);
    // Colour is kept as stored, even where fully transparent (no premultiplication).
    assert_eq!(rgb.get_pixel(5, 3).0, [200, 100, 50]);
}

/// `jpeg` with an APP1 EXIF segment holding only `Orientation = orientation`,
/// inserted right after the SOI marker (little-endian TIFF).
fn with_exif_orientation(jpeg: &[u8], orientation: u16) -> Vec<u8> {
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "starts with SOI");
    let mut tiff = Vec::new();
    tiff.extend_from_slice(b"II*\0");
    tiff.extend_from_slice(&8u32.to_le_bytes()); // offset of IFD0
    tiff.extend_from_slice(&1u16.to_le_bytes()); // one entry
    tiff.extend_from_slice(&0x0112u16.to_le_bytes()); // tag: Orientation
    tiff.extend_from_slice(&3u16.to_le_bytes()); // type: SHORT
    tiff.extend_from_slice(&1u32.to_le_bytes()); // count
    tiff.extend_from_slice(&orientation.to_le_bytes());
    tiff.extend_from_slice(&[0, 0]); // value padded to 4 bytes
    tiff.extend_from_slice(&0u32.to_le_bytes()); // no next IFD
    let mut payload = b"Exif\0\0".to_vec();
    payload.extend_from_slice(&tiff);
    let mut out = vec![0xFF, 0xD8, 0xFF, 0xE1];
    out.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&jpeg[2..]);
    out
}

#[test]
fn exif_orientation_6_is_honoured() {
    // 40x20 stored: left half red, right half blue. Orientation 6 means "rotate 90
    // degrees clockwise to display": displayed 20x40, red on top, blue below.
    let stored = RgbImage::from_fn(40, 20, |x, _| {
        if x < 20 {
            Rgb([230, 20, 20])
        } else {
            Rgb([20, 20, 230])
        }
    });
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "rotated.jpg",
        &with_exif_orientation(&jpeg_bytes(&stored), 6),
    );
    let img = load(&p).unwrap();
    assert_eq!(img.dimensions(), (20, 40), "width and height swapped");
    let top = img.get_pixel(10, 5).0;
    let bottom = img.get_pixel(10, 34).0;
    assert!(top[0] > 180 && top[2] < 80, "top is red: {top:?}");
    assert!(
        bottom[2] > 180 && bottom[0] < 80,
        "bottom is blue: {bottom:?}"
    );
    // The header-only size agrees with the decoded one (label checks use it).
    assert_eq!(image_io::dimensions(&p).unwrap(), (20, 40));

    // Orientation 1 (normal) leaves the stored layout.
    let q = write(
        dir.path(),
        "upright.jpg",
        &with_exif_orientation(&jpeg_bytes(&stored), 1),
    );
    assert_eq!(load(&q).unwrap().dimensions(), (40, 20));
    assert_eq!(image_io::dimensions(&q).unwrap(), (40, 20));
}
