//! A YOLO label file and a class list from arbitrary bytes; boxes are converted to pixels.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use railwatch_data::yolo;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(boxes) = yolo::parse_labels(text, Path::new("fuzz.txt")) {
        for b in boxes {
            let _ = b.to_bbox(640, 480);
        }
    }
    let _ = yolo::parse_classes(text);
});
