//! COCO -> each format -> COCO keeps every image, every box (within 1 px) and the categories.

use std::path::Path;

use railwatch_core::{Annotation, BBox, Category, Dataset, ImageRecord};
use railwatch_data::format::{detect_format, load_any, rebase_file_names, save_as};
use railwatch_data::{coco, DataError, Format, LoadOptions};
use serde_json::Map;

/// Three images (one without boxes) in `dir/images`, two categories, fractional boxes,
/// one don't-care box, and a box touching the image corner.
fn sample(dir: &Path) -> Dataset {
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let mut ds = Dataset::new_posts();
    ds.categories.push(Category {
        id: 2,
        name: "crane & hoist".into(),
        supercategory: None,
        extra: Map::new(),
    });
    for (id, name, w, h) in [
        (1, "a.png", 160, 120),
        (2, "b.png", 200, 100),
        (3, "c.png", 64, 48),
    ] {
        image::RgbImage::new(w, h).save(images.join(name)).unwrap();
        ds.images.push(ImageRecord {
            id,
            file_name: name.into(),
            width: w,
            height: h,
            extra: Map::new(),
        });
    }
    let boxes = [
        (1, 1, BBox::new(10.3, 20.6, 8.2, 30.1), false),
        (1, 1, BBox::new(50.0, 22.0, 9.0, 31.0), true),
        (1, 2, BBox::new(100.5, 0.0, 59.5, 119.5), false),
        (2, 1, BBox::new(0.0, 10.0, 12.0, 40.0), false),
        (2, 1, BBox::new(187.7, 60.2, 12.3, 39.8), false),
    ];
    for (k, (image_id, category_id, bbox, ignore)) in boxes.into_iter().enumerate() {
        ds.annotations.push(Annotation {
            id: k as u64 + 1,
            image_id,
            category_id,
            bbox,
            area: None,
            iscrowd: false,
            ignore,
            extra: Map::new(),
        });
    }
    ds.root = images;
    ds
}

/// One labelled box as compared: (category name, box, ignored).
type LabelledBox = (String, BBox, bool);

/// Boxes per image file name, sorted by position.
fn boxes_by_image(ds: &Dataset) -> Vec<(String, Vec<LabelledBox>)> {
    let mut out: Vec<_> = ds
        .images
        .iter()
        .map(|img| {
            let mut v: Vec<_> = ds
                .annotations_of(img.id)
                .map(|a| {
                    let cat = ds
                        .categories
                        .iter()
                        .find(|c| c.id == a.category_id)
                        .unwrap();
                    (cat.name.clone(), a.bbox, a.is_ignored())
                })
                .collect();
            v.sort_by(|a, b| a.1.x.total_cmp(&b.1.x));
            (img.file_name.clone(), v)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn round_trip(format: Format, out_name: &str, keeps_ignored: bool) {
    let dir = tempfile::tempdir().unwrap();
    let orig = sample(dir.path());
    let coco_path = dir.path().join("orig.json");
    let mut to_save = orig.clone();
    rebase_file_names(&mut to_save, dir.path());
    coco::save(&to_save, &coco_path).unwrap();
    let loaded = load_any(
        &coco_path,
        Some(Format::Coco),
        &LoadOptions {
            images_dir: None,
            check_files: true,
        },
    )
    .unwrap();
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    let ds = loaded.dataset;

    let out = dir.path().join(out_name);
    let warnings = save_as(&ds, format, &out).unwrap();
    assert_eq!(detect_format(&out).unwrap(), format);
    let opts = LoadOptions {
        images_dir: Some(dir.path().to_path_buf()),
        check_files: true,
    };
    let back = load_any(&out, None, &opts).unwrap().dataset;
    // Back to COCO and in again, as the CLI's convert would.
    let final_path = dir.path().join("final.json");
    let mut back2 = back.clone();
    rebase_file_names(&mut back2, dir.path());
    coco::save(&back2, &final_path).unwrap();
    let fin = coco::load(
        &final_path,
        &LoadOptions {
            images_dir: None,
            check_files: true,
        },
    )
    .unwrap()
    .dataset;

    let mut names_a: Vec<_> = orig.categories.iter().map(|c| c.name.clone()).collect();
    let mut names_b: Vec<_> = fin.categories.iter().map(|c| c.name.clone()).collect();
    names_a.sort();
    names_b.sort();
    assert_eq!(names_a, names_b, "{format}: categories");

    let a = boxes_by_image(&orig);
    let b = boxes_by_image(&fin);
    assert_eq!(a.len(), b.len(), "{format}: every image");
    for ((fa, ba), (fb, bb)) in a.iter().zip(&b) {
        assert_eq!(
            Path::new(fa).file_name(),
            Path::new(fb).file_name(),
            "{format}"
        );
        let ba: Vec<_> = ba.iter().filter(|x| keeps_ignored || !x.2).collect();
        assert_eq!(ba.len(), bb.len(), "{format}: boxes of {fa}");
        for (x, y) in ba.iter().zip(bb) {
            assert_eq!(x.0, y.0, "{format}: category");
            assert_eq!(x.2, y.2, "{format}: ignore flag");
            for (p, q) in x.1.to_array().iter().zip(y.1.to_array()) {
                assert!(
                    (p - q).abs() <= 1.0,
                    "{format}: {fa}: {:?} vs {:?}",
                    x.1,
                    y.1
                );
            }
        }
    }
    if !keeps_ignored {
        assert!(
            warnings.iter().any(|w| w.message.contains("ignored")),
            "{warnings:?}"
        );
    }
}

#[test]
fn coco_round_trip() {
    round_trip(Format::Coco, "out.json", true);
}

#[test]
fn voc_round_trip() {
    round_trip(Format::Voc, "voc", true);
}

#[test]
fn cvat_round_trip() {
    round_trip(Format::Cvat, "out.xml", true);
}

#[test]
fn yolo_round_trip() {
    round_trip(Format::Yolo, "yolo", false);
}

#[test]
fn a_file_in_another_format_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let ds = sample(dir.path());
    let p = dir.path().join("l.xml");
    save_as(&ds, Format::Cvat, &p).unwrap();
    let e = load_any(&p, Some(Format::Coco), &LoadOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            DataError::WrongFormat {
                found: Format::Cvat,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("expected COCO labels but this looks like CVAT"),
        "{e}"
    );
    let r = dir.path().join("dets.json");
    std::fs::write(&r, "[]").unwrap();
    let e = load_any(&r, None, &LoadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("results"), "{e}");
    let e = detect_format(&dir.path().join("images")).unwrap_err();
    assert!(matches!(e, DataError::UnknownFormat { .. }), "{e}");
}

#[test]
fn voc_layout_with_annotations_folder_is_found() {
    let dir = tempfile::tempdir().unwrap();
    let ds = sample(dir.path());
    let root = dir.path().join("VOC");
    save_as(&ds, Format::Voc, &root.join("Annotations")).unwrap();
    std::fs::rename(dir.path().join("images"), root.join("JPEGImages")).unwrap();
    assert_eq!(detect_format(&root).unwrap(), Format::Voc);
    let l = load_any(
        &root,
        None,
        &LoadOptions {
            images_dir: None,
            check_files: true,
        },
    )
    .unwrap();
    assert_eq!(l.dataset.images.len(), 3);
    assert_eq!(l.dataset.root, root.join("JPEGImages"));
}

#[test]
fn convert_keeps_image_paths_valid_in_another_folder() {
    let dir = tempfile::tempdir().unwrap();
    let ds = sample(dir.path());
    let cvat = dir.path().join("labels/in.xml");
    let mut to_save = ds.clone();
    rebase_file_names(&mut to_save, cvat.parent().unwrap());
    save_as(&to_save, Format::Cvat, &cvat).unwrap();
    let out = dir.path().join("elsewhere/deep/out.json");
    let opts = LoadOptions {
        images_dir: None,
        check_files: true,
    };
    let w = railwatch_data::convert(&cvat, Some(Format::Cvat), Format::Coco, &out, &opts).unwrap();
    assert!(w.is_empty(), "{w:?}");
    let back = coco::load(&out, &opts).unwrap().dataset;
    assert_eq!(back.images.len(), 3);
    assert_eq!(back.images[0].file_name, "../../images/a.png");
}
