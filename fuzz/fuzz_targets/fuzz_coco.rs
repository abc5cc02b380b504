//! COCO labels and COCO results lists from arbitrary bytes: parse, then validate.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use railwatch_data::{coco, results, validate};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.json");
    if let Ok(mut ds) = coco::from_str(text, path) {
        let _ = validate::validate(&mut ds, path, false);
    }
    let _ = results::results_from_str(text, path);
});
