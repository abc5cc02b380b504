//! One Pascal VOC XML file from arbitrary bytes.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use railwatch_data::voc;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = voc::from_str(text, Path::new("fuzz.xml"));
});
