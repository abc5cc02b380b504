//! Vanishing points on a few York Urban training images: sane errors.
//! Skips (with a message) when the shared data is absent.

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_floors::vp::{Camera, VpKind};
use railwatch_floors::yud::{angular_error_deg, locate_shared_data, YudGroundTruth};
use railwatch_floors::{analyze_with_camera, FloorParams};

#[test]
fn yud_vanishing_points_are_accurate_on_a_few_images() {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let Some(dir) = locate_shared_data(here)
        .map(|d| d.join("yud"))
        .filter(|d| d.is_dir())
    else {
        eprintln!("SKIPPED: York Urban data not found (set RAILWATCH_DATA or put it at ../shared/data/yud)");
        return;
    };
    let gt = YudGroundTruth::load(&dir).expect("ground truth parses");
    let cam = Camera {
        focal_px: gt.camera.focal_px,
        principal_point: gt.camera.principal_point,
    };
    let mut errs = Vec::new();
    for img in gt.images.iter().filter(|i| i.split == "train").take(6) {
        let rgb = load_rgb(
            &dir.join("images").join(&img.file),
            &DecodeLimits::default(),
        )
        .unwrap();
        let a = analyze_with_camera(&rgb, &FloorParams::default(), &cam).unwrap();
        let gv = YudGroundTruth::vertical_index(img).unwrap();
        let best = a
            .vanishing_points
            .iter()
            .filter(|v| v.kind == VpKind::Horizontal)
            .take(2)
            .flat_map(|v| {
                (0..3)
                    .filter(|&k| k != gv)
                    .filter_map(|k| img.direction(k, &gt.camera))
                    .map(|d| angular_error_deg(v.vp.h, d, &gt.camera))
                    .collect::<Vec<_>>()
            })
            .fold(90.0, f64::min);
        let vert = a
            .vanishing_points
            .iter()
            .find(|v| v.kind == VpKind::Vertical)
            .map_or(90.0, |v| {
                img.direction(gv, &gt.camera)
                    .map_or(90.0, |d| angular_error_deg(v.vp.h, d, &gt.camera))
            });
        errs.push((img.file.clone(), best, vert));
    }
    let mut b: Vec<f64> = errs.iter().map(|e| e.1).collect();
    b.sort_by(f64::total_cmp);
    let median = b[b.len() / 2];
    assert!(
        median < 3.0,
        "median best-horizontal error {median} deg: {errs:?}"
    );
    let vert_ok = errs.iter().filter(|e| e.2 < 5.0).count();
    assert!(vert_ok >= errs.len() - 1, "vertical VP errors: {errs:?}");
}
