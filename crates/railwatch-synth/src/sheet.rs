//! Contact sheets: a grid of thumbnails of a labelled data set with the labels
//! drawn on top (green counted posts, orange ignored posts, red missing posts,
//! blue floor lines), for looking at what the generator made.

use std::path::Path;

use image::{imageops, Rgb, RgbImage};
use railwatch_core::dataset::{Dataset, EdgeState};
use railwatch_core::fsutil::write_atomic;
use railwatch_core::geometry::{BBox, Point};

use crate::{encode_jpeg, SynthError};

/// Thumbnail width in pixels.
const THUMB_W: u32 = 480;
const GREEN: Rgb<u8> = Rgb([40, 255, 60]);
const ORANGE: Rgb<u8> = Rgb([255, 150, 0]);
const RED: Rgb<u8> = Rgb([255, 20, 20]);
const BLUE: Rgb<u8> = Rgb([40, 120, 255]);
const MAGENTA: Rgb<u8> = Rgb([255, 0, 255]);

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// Draws a 1-pixel line (DDA).
pub fn draw_line(img: &mut RgbImage, a: Point, b: Point, c: Rgb<u8>) {
    let n = (a.distance(b).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f32 / n as f32;
        put(
            img,
            (a.x + (b.x - a.x) * t).round() as i64,
            (a.y + (b.y - a.y) * t).round() as i64,
            c,
        );
    }
}

/// Draws a box outline.
pub fn draw_box(img: &mut RgbImage, b: &BBox, c: Rgb<u8>) {
    let (x0, y0, x1, y1) = (b.x, b.y, b.x2() - 1.0, b.y2() - 1.0);
    let p = Point::new;
    draw_line(img, p(x0, y0), p(x1, y0), c);
    draw_line(img, p(x1, y0), p(x1, y1), c);
    draw_line(img, p(x1, y1), p(x0, y1), c);
    draw_line(img, p(x0, y1), p(x0, y0), c);
}

/// Draws the labels of image `image_id` of `ds` onto `img`, scaled by `s`.
pub fn draw_labels(img: &mut RgbImage, ds: &Dataset, image_id: u64, s: f32) {
    if let Some(rec) = ds.images.iter().find(|r| r.id == image_id) {
        for f in rec.floor_lines().unwrap_or_default() {
            let sc = |p: Point| Point::new(p.x * s, p.y * s);
            let c = if f.state == EdgeState::Enclosed {
                MAGENTA
            } else {
                BLUE
            };
            draw_line(img, sc(f.p1), sc(f.p2), c);
            for sp in &f.open_spans {
                let off = Point::new(0.0, 2.0);
                let a = sc(sp[0]);
                let b = sc(sp[1]);
                draw_line(
                    img,
                    Point::new(a.x + off.x, a.y + off.y),
                    Point::new(b.x, b.y + off.y),
                    RED,
                );
            }
        }
        for m in rec.missing_posts().unwrap_or_default() {
            draw_box(img, &m.scaled(s), RED);
        }
    }
    for a in ds.annotations_of(image_id) {
        draw_box(
            img,
            &a.bbox.scaled(s),
            if a.is_ignored() { ORANGE } else { GREEN },
        );
    }
}

/// Writes a JPEG grid of the first `n` images of `ds` with their labels to `out`.
///
/// Images whose file cannot be read (for example video frames named
/// `flight.mp4#frame=12`) are skipped.
///
/// # Errors
/// When no image could be read, or the sheet cannot be encoded or written.
pub fn contact_sheet(ds: &Dataset, n: usize, out: &Path) -> Result<(), SynthError> {
    let mut thumbs = Vec::new();
    let mut last_err = None;
    for rec in ds.images.iter() {
        if thumbs.len() >= n {
            break;
        }
        let path = ds.image_path(rec);
        let img = match image::open(&path) {
            Ok(i) => i.to_rgb8(),
            Err(source) => {
                last_err = Some(SynthError::Read { path, source });
                continue;
            }
        };
        let s = THUMB_W as f32 / img.width().max(1) as f32;
        let th = ((img.height() as f32 * s).round() as u32).max(1);
        let mut t = imageops::resize(&img, THUMB_W, th, imageops::FilterType::Triangle);
        draw_labels(&mut t, ds, rec.id, s);
        thumbs.push(t);
    }
    if thumbs.is_empty() {
        return Err(last_err
            .unwrap_or_else(|| SynthError::Config("contact sheet of an empty data set".into())));
    }
    let cols = (thumbs.len() as f32).sqrt().ceil() as u32;
    let rows = (thumbs.len() as u32).div_ceil(cols);
    let th = thumbs.iter().map(|t| t.height()).max().unwrap_or(1);
    let gap = 4;
    let mut sheet = RgbImage::from_pixel(
        cols * (THUMB_W + gap) + gap,
        rows * (th + gap) + gap,
        Rgb([20, 20, 20]),
    );
    for (i, t) in thumbs.iter().enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        imageops::replace(
            &mut sheet,
            t,
            (gap + c * (THUMB_W + gap)) as i64,
            (gap + r * (th + gap)) as i64,
        );
    }
    let bytes = encode_jpeg(&sheet, 72, out)?;
    write_atomic(out, &bytes)?;
    Ok(())
}
