//! `railwatch eval --model`: table 7 of a trained model, with the options that
//! shape it.

mod common;

use common::*;

/// The rows of `railwatch eval --model MODEL --data DATA --json EXTRA...`.
fn eval_json(
    model: &std::path::Path,
    data: &std::path::Path,
    extra: &[&str],
) -> Vec<serde_json::Value> {
    let mut args = vec![
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    rows.as_array().unwrap().clone()
}

/// The rows of `railwatch eval --json EXTRA...` on the shared small model and
/// its training scenes.
fn eval_rows(extra: &[&str]) -> Vec<serde_json::Value> {
    eval_json(trained_model(), &trained_model_data(), extra)
}

#[test]
fn eval_model_by_height_splits_each_rows_recall_over_the_bins() {
    let rows = eval_rows(&["--by-height", "0,40,1e9"]);
    assert_eq!(rows.len(), 6, "two detectors x three stages");
    for r in &rows {
        let bins = r["recall_by_height"].as_array().unwrap();
        assert_eq!(bins.len(), 2, "{r}");
        let n: u64 = bins.iter().map(|b| b["n_gt"].as_u64().unwrap()).sum();
        let tp: u64 = bins.iter().map(|b| b["tp"].as_u64().unwrap()).sum();
        // Every labelled post lies in one of the bins, matched as in the row.
        assert_eq!(
            n,
            r["tp"].as_u64().unwrap() + r["fn"].as_u64().unwrap(),
            "{r}"
        );
        assert_eq!(tp, r["tp"].as_u64().unwrap(), "{r}");
    }
    // Without --by-height the rows carry no bins.
    assert!(eval_rows(&[])[0].get("recall_by_height").is_none());
}

#[test]
fn frames_taller_than_the_training_frames_are_shrunk_for_detection() {
    let model = trained_model();
    let text = std::fs::read_to_string(model).unwrap();
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        m["training"]["frame_height"], 240,
        "train records its frame height"
    );
    // The training scenes again at twice the size, labels in their pixels.
    let dir = scratch("frames_2x");
    let src = trained_model_data();
    let mut coco: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&src).unwrap()).unwrap();
    std::fs::create_dir_all(dir.join("images")).unwrap();
    for im in coco["images"].as_array_mut().unwrap() {
        let name = im["file_name"].as_str().unwrap().to_string();
        let img = image::open(src.parent().unwrap().join(&name))
            .unwrap()
            .to_rgb8();
        let (w, h) = (img.width() * 2, img.height() * 2);
        let big = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
        let out = dir.join("images").join(format!("{}.png", im["id"]));
        big.save(&out).unwrap();
        im["file_name"] = format!("images/{}.png", im["id"]).into();
        im["width"] = w.into();
        im["height"] = h.into();
        // Only the posts are scored here.
        for key in ["missing_posts", "floor_lines"] {
            if let Some(o) = im.as_object_mut() {
                o.remove(key);
            }
        }
    }
    for a in coco["annotations"].as_array_mut().unwrap() {
        let b: Vec<f64> = serde_json::from_value(a["bbox"].clone()).unwrap();
        a["bbox"] = serde_json::json!(b.iter().map(|v| v * 2.0).collect::<Vec<_>>());
        if let Some(area) = a["area"].as_f64() {
            a["area"] = (area * 4.0).into();
        }
        if let Some(o) = a.as_object_mut() {
            o.remove("foot");
        }
    }
    let big_data = dir.join("train2x.json");
    std::fs::write(&big_data, serde_json::to_string(&coco).unwrap()).unwrap();
    // Without the levels for posts taller than the training ones (which
    // find some of the 2x posts on their own), so that only the shrinking
    // is measured.
    let mut m = m;
    for det in ["cascade", "svm"] {
        if let Some(p) = m[det]["pyramid"].as_object_mut() {
            p.remove("frame_min_scale_px");
        }
    }
    let trained_heights = dir.join("model_trained_heights.json");
    std::fs::write(&trained_heights, serde_json::to_string(&m).unwrap()).unwrap();
    let model = trained_heights.as_path();
    // The same model without the record: frames detected at their own size.
    let mut old = m.clone();
    old["training"]
        .as_object_mut()
        .unwrap()
        .remove("frame_height");
    let old_model = dir.join("old_model.json");
    std::fs::write(&old_model, serde_json::to_string(&old).unwrap()).unwrap();

    // The shrinking is the pipeline's, before either detector. The tiny
    // model's SVM (F1 about 0.4 on its own scenes) shows it clearly; its
    // cascade (about 0.2) less so since its window grew in session 23
    // (2x frames shrunk 0.151, detected at 2x 0.126).
    for name in ["cascade", "linear SVM"] {
        let at = |m: &std::path::Path, d: &std::path::Path| {
            eval_json(m, d, &[])
                .iter()
                .find(|r| r["name"] == name)
                .unwrap()["f1"]
                .as_f64()
                .unwrap()
        };
        let at_size = at(model, &src);
        let shrunk = at(model, &big_data);
        // Shrunk frames keep most of it (the upscale and shrink blur them
        // a little).
        assert!(
            shrunk >= 0.6 * at_size,
            "{name}: 2x frames shrunk: F1 {shrunk:.3} against {at_size:.3} at the training size"
        );
        if name == "linear SVM" {
            // Frames detected at 2x lose most of it (0.121 against 0.395).
            let unshrunk = at(&old_model, &big_data);
            assert!(
                shrunk >= 2.0 * unshrunk,
                "{name}: 2x frames shrunk: F1 {shrunk:.3}, detected at 2x: {unshrunk:.3}"
            );
        }
    }
}
