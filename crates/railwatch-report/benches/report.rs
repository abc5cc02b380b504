//! Speed of drawing an annotated 4K frame and of making a report folder entry
//! (annotated JPEG, thumbnail, hazard close-ups).
//!
//! `cargo bench -p railwatch-report --bench report`

use image::{Rgb, RgbImage};
use railwatch_core::{BBox, Detection, DetectorKind, FloorLine, Inspection, Point};
use railwatch_report::{annotate, ReportBuilder};

fn main() {
    divan::main();
}

/// A 4K frame with 3 floors of 40 posts, 2 missing posts and one open edge per floor.
fn scene() -> (RgbImage, Inspection) {
    let (w, h) = (3840u32, 2160u32);
    let img = RgbImage::from_fn(w, h, |x, y| Rgb([(x / 16) as u8, (y / 9) as u8, 128]));
    let mut insp = Inspection {
        file: "frame.jpg".into(),
        width: w,
        height: h,
        ..Default::default()
    };
    for f in 0..3 {
        let y = 600.0 + 600.0 * f as f32;
        insp.floors.push(FloorLine::new(
            Point::new(0.0, y),
            Point::new(w as f32, y + 20.0),
            1.0,
        ));
        for k in 0..40 {
            let b = BBox::new(60.0 + 80.0 * k as f32, y - 150.0, 16.0, 150.0);
            if k % 20 == 7 {
                insp.missing_posts.push(b);
            } else {
                insp.detections
                    .push(Detection::new(b, 1.0, DetectorKind::Cascade));
            }
        }
        insp.unprotected_edges
            .push([Point::new(3300.0, y + 17.0), Point::new(3800.0, y + 20.0)]);
    }
    (img, insp)
}

#[divan::bench(sample_count = 10)]
fn annotate_4k(b: divan::Bencher) {
    let (img, insp) = scene();
    b.bench(|| annotate(&img, &insp, None));
}

#[divan::bench(sample_count = 5)]
fn report_entry_4k(b: divan::Bencher) {
    let (img, insp) = scene();
    let dir = tempfile::tempdir().expect("tempdir");
    b.bench(|| {
        let mut r = ReportBuilder::new(dir.path(), "bench", "now");
        r.add_image(&insp, &img, None).expect("add").counts
    });
}
