//! A railwatch model file from arbitrary bytes: load (envelope, contents, consistency
//! checks); a model that loads must save and load back, and its detectors must run
//! on a small image without panicking.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use railwatch::core::DetectorKind;
use railwatch::model::Model;

/// Side of the test image the detectors run on (small: every input pays for it).
const SIDE: u32 = 48;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz-model.json");
    let Ok(model) = Model::from_slice(data, path) else {
        return;
    };
    let bytes = serde_json::to_vec(&model).expect("a loaded model serialises");
    Model::from_slice(&bytes, path).expect("what a model saves, a model loads");
    let img = image::RgbImage::from_fn(SIDE, SIDE, |x, y| {
        let v = ((x * 29) ^ (y * 53)) as u8;
        image::Rgb([v, 255 - v, v / 2])
    });
    for kind in [DetectorKind::Cascade, DetectorKind::Svm] {
        if let Ok(d) = model.detector(kind, path) {
            let _ = d.detect(&img);
        }
    }
});
