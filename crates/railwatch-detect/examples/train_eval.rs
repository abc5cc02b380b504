//! Trains the SVM detector on synthetic scenes of one style and seed and
//! measures strict-IoU-0.5 F1 on held-out scenes of other styles and seeds.
//!
//! ```text
//! cargo run --release -p railwatch-detect --example train_eval -- \
//!     [--train 30] [--test 10] [--train-style default] [--train-seed 1] \
//!     [--test-style hard] [--test-seed 7] [--cache /work/tmp-detect] [--out model.json] \
//!     [--cells-h 10] [--context 1] [--spo 4] [--mining-rounds 3] [--hard-per-image 150] \
//!     [--signed true] [--no-regress true]
//! ```
//! Data sets are rendered once with `railwatch_synth::write_dataset` (JPEG,
//! as real data would be) into the cache folder and reused.

use std::path::{Path, PathBuf};
use std::time::Instant;

use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_core::{LabelledImage, Progress};
use railwatch_data::eval::{evaluate, ImageEval};
use railwatch_detect::{train_svm, Detector, FeaturePyramid, SvmTrainConfig};
use railwatch_synth::{write_dataset, Style, SynthConfig};

struct Print;
impl Progress for Print {
    fn message(&self, m: &str) {
        eprintln!("  {m}");
    }
    fn start(&self, label: &str, _total: u64) {
        eprintln!("- {label}");
    }
}

fn arg<T: std::str::FromStr>(name: &str, default: T) -> T {
    let a: Vec<String> = std::env::args().collect();
    a.iter()
        .position(|x| x == name)
        .and_then(|i| a.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Renders (once) and loads `n` images of `split` for a style and seed.
fn dataset(
    cache: &Path,
    style: Style,
    seed: u64,
    n_train: usize,
    n_test: usize,
    test: bool,
) -> Vec<LabelledImage> {
    let dir = cache.join(format!("{style}-s{seed}-{n_train}-{n_test}"));
    let json = dir.join(if test { "test.json" } else { "train.json" });
    if !json.exists() {
        let cfg = SynthConfig {
            style,
            seed,
            ..SynthConfig::default()
        };
        let t = Instant::now();
        write_dataset(&dir, &cfg, n_train, n_test, &railwatch_core::NoProgress)
            .expect("render data set");
        eprintln!(
            "rendered {} in {:.1} s",
            dir.display(),
            t.elapsed().as_secs_f64()
        );
    }
    let text = std::fs::read_to_string(&json).expect("read COCO json");
    let mut ds = railwatch_data::coco::from_str(&text, &json).expect("parse COCO json");
    ds.root = dir.clone();
    ds.images
        .iter()
        .map(|r| {
            let image = load_rgb(&ds.image_path(r), &DecodeLimits::default()).expect("load image");
            let (posts, ignored) = ds.boxes_of(r.id);
            LabelledImage {
                image_id: r.id,
                image,
                posts,
                ignored,
            }
        })
        .collect()
}

fn main() {
    let n_train: usize = arg("--train", 30);
    let n_test: usize = arg("--test", 10);
    let train_style: Style = arg("--train-style", Style::Default);
    let train_seed: u64 = arg("--train-seed", 1);
    let test_style: Style = arg("--test-style", Style::Hard);
    let test_seed: u64 = arg("--test-seed", 7);
    let cache: PathBuf = arg("--cache", PathBuf::from("/work/tmp-detect"));
    let out: Option<PathBuf> = arg("--out", String::new())
        .parse()
        .ok()
        .filter(|p: &PathBuf| !p.as_os_str().is_empty());

    let train = dataset(&cache, train_style, train_seed, n_train, 0, false);
    let tests = [
        (
            format!("{train_style} seed {} (same style, new seed)", test_seed),
            dataset(&cache, train_style, test_seed, 0, n_test, true),
        ),
        (
            format!("{test_style} seed {test_seed} (other style)"),
            dataset(&cache, test_style, test_seed, 0, n_test, true),
        ),
    ];
    let posts: usize = train.iter().map(|i| i.posts.len()).sum();
    let heights: Vec<f32> = train
        .iter()
        .flat_map(|i| i.posts.iter().map(|b| b.h))
        .collect();
    let widths: Vec<f32> = train
        .iter()
        .flat_map(|i| i.posts.iter().map(|b| b.w))
        .collect();
    let q = |v: &[f32], f: f32| {
        let mut s = v.to_vec();
        s.sort_by(f32::total_cmp);
        s.get(((s.len() as f32 - 1.0) * f) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    eprintln!(
        "train: {} images, {posts} posts, height p5/p50/p95 {:.0}/{:.0}/{:.0}, width {:.1}/{:.1}/{:.1}",
        train.len(),
        q(&heights, 0.05), q(&heights, 0.5), q(&heights, 0.95),
        q(&widths, 0.05), q(&widths, 0.5), q(&widths, 0.95)
    );

    let d = SvmTrainConfig::default();
    let mut cfg = SvmTrainConfig {
        window_cells_h: arg("--cells-h", d.window_cells_h),
        window_context: arg("--context", d.window_context),
        scales_per_octave: arg("--spo", d.scales_per_octave),
        mining_rounds: arg("--mining-rounds", d.mining_rounds),
        ..d
    };
    cfg.samples.hard_per_image = arg("--hard-per-image", cfg.samples.hard_per_image);
    cfg.hog.signed = arg("--signed", cfg.hog.signed);
    cfg.hog.bins = arg("--bins", cfg.hog.bins);
    if arg("--no-regress", false) {
        cfg.regress.enabled = false;
    }
    let t = Instant::now();
    let (det, report) = train_svm(&train, &cfg, &Print).expect("training");
    let train_s = t.elapsed().as_secs_f64();
    eprintln!(
        "trained in {train_s:.1} s ({} threads)",
        rayon::current_num_threads()
    );
    println!(
        "{}",
        serde_json::to_string_pretty(&report).unwrap_or_default()
    );
    if let Some(p) = out {
        std::fs::write(&p, serde_json::to_string(&det).unwrap_or_default()).expect("write model");
    }
    for (name, set) in &tests {
        let mut evals = Vec::new();
        let mut secs = Vec::new();
        for li in set {
            let t = Instant::now();
            let pyr = FeaturePyramid::build(&li.image, det.hog(), det.pyramid_config());
            let d = det.detect_pyramid(&li.image, &pyr);
            secs.push(t.elapsed().as_secs_f64());
            evals.push(ImageEval {
                gt: li.posts.clone(),
                ignored: li.ignored.clone(),
                dets: d.iter().map(|d| (d.bbox, d.score)).collect(),
            });
        }
        let m = evaluate(&evals, 0.5);
        secs.sort_by(f64::total_cmp);
        println!(
            "TEST {name}: {} images, {} posts: strict P {:.3} R {:.3} F1 {:.3} AP {:.3} | loose P {:.3} R {:.3} | detector stage median {:.1} ms",
            set.len(), m.strict.n_gt, m.strict.precision, m.strict.recall, m.strict.f1, m.strict.ap,
            m.loose.precision, m.loose.recall, secs.get(secs.len() / 2).copied().unwrap_or(0.0) * 1e3
        );
    }
}
