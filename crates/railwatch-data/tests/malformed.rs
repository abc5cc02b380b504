//! Malformed and hostile label inputs: each gives an error naming the file and
//! place (never a panic), and the in-memory parsers survive arbitrary bytes.

use std::path::Path;

use proptest::prelude::*;
use railwatch_data::{coco, cvat, results, voc, yolo, DataError, LoadOptions};

const COCO: &str = r#"{"images": [{"id": 1, "file_name": "a.jpg", "width": 64, "height": 48}],
 "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4]}],
 "categories": [{"id": 1, "name": "guardrail_post"}]}"#;

const VOC: &str = "<annotation><filename>a.jpg</filename><size><width>64</width><height>48</height></size>\
<object><name>guardrail_post</name><bndbox><xmin>2</xmin><ymin>3</ymin><xmax>4</xmax><ymax>6</ymax></bndbox></object></annotation>";

const CVAT: &str = r#"<annotations><image id="1" name="a.jpg" width="64" height="48">
<box label="guardrail_post" xtl="1" ytl="2" xbr="4" ybr="6" occluded="0"/></image></annotations>"#;

fn p() -> &'static Path {
    Path::new("in.lbl")
}

fn syntax_line(e: &DataError) -> usize {
    match e {
        DataError::Syntax { line, .. } => *line,
        other => panic!("expected a syntax error, got {other}"),
    }
}

#[test]
fn byte_order_marks_are_accepted() {
    assert!(coco::from_str(&format!("\u{feff}{COCO}"), p()).is_ok());
    assert!(voc::from_str(&format!("\u{feff}{VOC}"), p()).is_ok());
    assert!(cvat::from_str(&format!("\u{feff}{CVAT}"), p()).is_ok());
    assert_eq!(
        yolo::parse_labels("\u{feff}0 0.5 0.5 0.1 0.1", p())
            .unwrap()
            .len(),
        1
    );
}

#[test]
fn truncated_inputs_are_syntax_errors() {
    for cut in [1, COCO.len() / 2, COCO.len() - 1] {
        let e = coco::from_str(&COCO[..cut], p()).unwrap_err();
        assert!(e.to_string().starts_with("in.lbl:"), "{e}");
    }
    for cut in [5, VOC.len() / 2, VOC.len() - 1] {
        assert!(matches!(
            voc::from_str(&VOC[..cut], p()),
            Err(DataError::Syntax { .. })
        ));
    }
    for cut in [5, CVAT.len() / 2, CVAT.len() - 1] {
        assert!(matches!(
            cvat::from_str(&CVAT[..cut], p()),
            Err(DataError::Syntax { .. })
        ));
    }
}

#[test]
fn errors_give_the_line() {
    let text = COCO.replace("\"width\": 64", "\"width\": 64,,");
    assert_eq!(syntax_line(&coco::from_str(&text, p()).unwrap_err()), 1);
    let text = CVAT.replace("xtl=\"1\"", "xtl=\"one\"");
    assert_eq!(syntax_line(&cvat::from_str(&text, p()).unwrap_err()), 2);
    let e = yolo::parse_labels("0 0.5 0.5 0.1 0.1\n\n0 0.5 0.5 0.1 0.1 0.9\n", p()).unwrap_err();
    assert_eq!(syntax_line(&e), 3);
}

#[test]
fn out_of_range_numbers_name_the_field() {
    let e = coco::from_str(&COCO.replace("\"width\": 64", "\"width\": 1e30"), p()).unwrap_err();
    assert!(e.to_string().contains("`width`"), "{e}");
    let e = coco::from_str(
        &COCO.replace("\"id\": 1, \"file_name\"", "\"id\": -1, \"file_name\""),
        p(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("`id`"), "{e}");
    let e =
        voc::from_str(&VOC.replace("<width>64</width>", "<width>-64</width>"), p()).unwrap_err();
    assert!(e.to_string().contains("<width>"), "{e}");
}

#[test]
fn deep_nesting_is_refused_not_overflowed() {
    let deep_json = format!(
        "{{\"info\": {}{}}}",
        "[".repeat(100_000),
        "]".repeat(100_000)
    );
    assert!(coco::from_str(&deep_json, p()).is_err());
    let deep_xml = format!("<annotation>{}", "<a>".repeat(100_000));
    assert!(voc::from_str(&deep_xml, p()).is_err());
    assert!(cvat::from_str(&deep_xml, p()).is_err());
}

#[test]
fn huge_float_boxes_are_rejected_by_validation() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("l.json");
    std::fs::write(&f, COCO.replace("[1, 2, 3, 4]", "[1, 2, 1e39, 4]")).unwrap();
    let e = coco::load(&f, &LoadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("non-finite"), "{e}");
}

#[test]
fn non_utf8_files_are_io_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.json");
    std::fs::write(&f, [0xff, 0xfe, b'{', 0x80]).unwrap();
    let e = coco::load(&f, &LoadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("bad.json"), "{e}");
}

/// Replaces one byte-range of `base` by `patch`.
fn mutate(base: &str, at: usize, len: usize, patch: &str) -> String {
    let b = base.as_bytes();
    let at = at.min(b.len());
    let end = (at + len).min(b.len());
    let mut v = b[..at].to_vec();
    v.extend_from_slice(patch.as_bytes());
    v.extend_from_slice(&b[end..]);
    String::from_utf8_lossy(&v).into_owned()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn parsers_never_panic_on_arbitrary_text(s in ".{0,200}") {
        let _ = coco::from_str(&s, p());
        let _ = results::results_from_str(&s, p());
        let _ = voc::from_str(&s, p());
        let _ = cvat::from_str(&s, p());
        let _ = yolo::parse_labels(&s, p());
    }

    #[test]
    fn parsers_never_panic_on_mutated_documents(at in 0usize..400, len in 0usize..8,
                                                patch in prop::sample::select(vec!["", "<", ">", "\"", "}", "{", "[", "-1", "1e99", "NaN", "&amp;", "&#0;", "<x>", "</a>", "\u{fffd}", " 0 "])) {
        let _ = coco::from_str(&mutate(COCO, at, len, patch), p());
        let _ = voc::from_str(&mutate(VOC, at, len, patch), p());
        let _ = cvat::from_str(&mutate(CVAT, at, len, patch), p());
        let _ = yolo::parse_labels(&mutate("0 0.5 0.5 0.1 0.1\n1 0.2 0.2 0.1 0.1\n", at % 40, len, patch), p());
    }
}
