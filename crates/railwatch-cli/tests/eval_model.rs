//! `railwatch eval --model`: table 7 of a trained model, with the options that
//! shape it.

mod common;

use common::*;

#[test]
fn eval_model_by_height_splits_each_rows_recall_over_the_bins() {
    let model = trained_model();
    let data = model.parent().unwrap().join("synth").join("train.json");
    let o = run([
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--by-height",
        "0,40,1e9",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 6, "two detectors x three stages");
    for r in rows {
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
    let o = run([
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(rows[0].get("recall_by_height").is_none());
}
