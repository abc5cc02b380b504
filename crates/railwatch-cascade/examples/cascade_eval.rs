//! Trains the cascade on synthetic scenes and evaluates it on held-out scenes
//! of another seed (and, optionally, style).
//!
//! ```text
//! cargo run --release -p railwatch-cascade --example cascade_eval -- \
//!     [--train N] [--test N] [--train-seed S] [--test-seed S] \
//!     [--train-style easy|default|hard] [--test-style ...] [--size WxH] [--model out.json]
//! ```
//! Prints per-stage figures, the training time, and strict (IoU 0.5) and loose
//! precision / recall / F1 on the test scenes.

use std::time::Instant;

use railwatch_cascade::{train_cascade, CascadeTrainConfig};
use railwatch_core::{LabelledImage, Progress};
use railwatch_data::eval::{evaluate, ImageEval};
use railwatch_detect::Detector;
use railwatch_synth::{render_sample, Split, Style, SynthConfig};
use rayon::prelude::*;

struct Print;

impl Progress for Print {
    fn message(&self, msg: &str) {
        eprintln!("{msg}");
    }
}

fn render(cfg: &SynthConfig, split: Split, n: usize) -> Vec<LabelledImage> {
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let s = render_sample(cfg, split, i);
            LabelledImage {
                image_id: s.record.id,
                image: s.image,
                posts: s
                    .annotations
                    .iter()
                    .filter(|a| !a.is_ignored())
                    .map(|a| a.bbox)
                    .collect(),
                ignored: s
                    .annotations
                    .iter()
                    .filter(|a| a.is_ignored())
                    .map(|a| a.bbox)
                    .collect(),
            }
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let n_train: usize = get("--train").map_or(Ok(50), |v| v.parse())?;
    let n_test: usize = get("--test").map_or(Ok(20), |v| v.parse())?;
    let train_seed: u64 = get("--train-seed").map_or(Ok(1), |v| v.parse())?;
    let test_seed: u64 = get("--test-seed").map_or(Ok(1001), |v| v.parse())?;
    let train_style: Style = get("--train-style").map_or(Ok(Style::Default), |v| v.parse())?;
    let test_style: Style = get("--test-style").map_or(Ok(Style::Default), |v| v.parse())?;
    let (width, height) = match get("--size") {
        Some(s) => {
            let (w, h) = s.split_once('x').ok_or("--size WxH")?;
            (w.parse()?, h.parse()?)
        }
        None => (1920, 1080),
    };
    let mut cfg: CascadeTrainConfig = match get("--config") {
        Some(p) => serde_json::from_str(&std::fs::read_to_string(p)?)?,
        None => CascadeTrainConfig::default(),
    };
    if let Some(c) = get("--calibration") {
        cfg.calibration_fraction = c.parse()?;
    }

    let synth = |seed, style| SynthConfig {
        width,
        height,
        seed,
        style,
        ..SynthConfig::default()
    };
    let t = Instant::now();
    let train = render(&synth(train_seed, train_style), Split::Train, n_train);
    let test = render(&synth(test_seed, test_style), Split::Test, n_test);
    let n_posts: usize = train.iter().map(|l| l.posts.len()).sum();
    eprintln!(
        "rendered {} train ({} posts, seed {train_seed}, {train_style}) + {} test (seed {test_seed}, {test_style}) images {width}x{height} in {:.1} s",
        train.len(),
        n_posts,
        test.len(),
        t.elapsed().as_secs_f64()
    );

    let t = Instant::now();
    let (det, report) = train_cascade(&train, &cfg, &Print)?;
    let train_s = t.elapsed().as_secs_f64();
    drop(train);
    eprintln!(
        "training took {train_s:.1} s on {} threads",
        rayon::current_num_threads()
    );
    println!("{}", serde_json::to_string_pretty(&report)?);

    let t = Instant::now();
    let evals: Vec<ImageEval> = test
        .iter()
        .map(|li| ImageEval {
            gt: li.posts.clone(),
            ignored: li.ignored.clone(),
            dets: det
                .detect(&li.image)
                .into_iter()
                .map(|d| (d.bbox, d.score))
                .collect(),
        })
        .collect();
    let per_image = t.elapsed().as_secs_f64() / test.len().max(1) as f64;
    let m = evaluate(&evals, 0.5);
    println!(
        "test ({} images, {} posts): strict IoU 0.5 P {:.3} R {:.3} F1 {:.3} AP {:.3} | loose P {:.3} R {:.3} F1 {:.3} | detect {:.0} ms/image (HOG pyramid + cascade + NMS)",
        m.n_images,
        m.strict.n_gt,
        m.strict.precision,
        m.strict.recall,
        m.strict.f1,
        m.strict.ap,
        m.loose.precision,
        m.loose.recall,
        m.loose.f1,
        per_image * 1e3
    );
    let best = railwatch_data::eval::best_threshold(&evals, 0.5);
    println!(
        "(oracle threshold on test: {:.4} -> strict F1 {:.3})",
        best.0, best.1.strict.f1
    );
    if let Some(p) = get("--model") {
        std::fs::write(&p, serde_json::to_string(&det)?)?;
        eprintln!("model written to {p}");
    }
    Ok(())
}
