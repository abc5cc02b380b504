//! `railwatch eval --model`: table 7 of a trained model, with the options that
//! shape it.

mod common;

use common::*;

/// The rows of `railwatch eval --model M --data D --json EXTRA...` on the
/// shared small model and its training scenes.
fn eval_rows(extra: &[&str]) -> Vec<serde_json::Value> {
    let model = trained_model();
    let data = trained_model_data();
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
