//! A CVAT "for images 1.1" XML file from arbitrary bytes: parse, validate, write back.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use railwatch_data::{cvat, validate};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.xml");
    if let Ok(mut loaded) = cvat::from_str(text, path) {
        if validate::validate(&mut loaded.dataset, path, false).is_ok() {
            // What was read must be writable and read back.
            let (out, _) =
                cvat::to_string(&loaded.dataset, path).expect("a valid data set is writable");
            cvat::from_str(&out, path).expect("what the writer writes the reader reads");
        }
    }
});
