//! How much the SVM's early rejection buys at each allowed loss of training positives.
//!
//! `cargo run --release -p railwatch --example early_reject -- MODEL TRAIN.json TEST.json [LOSS...]`
//!
//! Refits the early-rejection table of MODEL's SVM on the positive windows of
//! TRAIN (as `railwatch train` draws them) for each LOSS (default 0 0.005 0.01
//! 0.02 0.05), then detects on the images of TEST on one thread and prints per
//! LOSS the median detector time per image (against the same detector without
//! early rejection, timed in the same run) and the strict (IoU 0.5) F1.

use std::path::PathBuf;
use std::time::Instant;

use railwatch::model::Model;
use railwatch::training::load_labelled;
use railwatch_core::image_io::DecodeLimits;
use railwatch_core::NoProgress;
use railwatch_data::eval::{evaluate, ImageEval};
use railwatch_data::LoadOptions;
use railwatch_detect::mining::positive_samples;
use railwatch_detect::{Detector, SvmDetector};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: early_reject MODEL TRAIN.json TEST.json [LOSS...]".into());
    }
    let model = Model::load(&PathBuf::from(&args[0]))?;
    let svm = model.svm.clone().ok_or("the model has no SVM")?;
    let load = |p: &str| -> Result<_, Box<dyn std::error::Error>> {
        let ds = railwatch_data::format::load_any(p.as_ref(), None, &LoadOptions::default())?;
        Ok(load_labelled(&ds.dataset, &DecodeLimits::default(), &NoProgress).0)
    };
    let train = load(&args[1])?;
    let test = load(&args[2])?;
    let losses: Vec<f32> = if args.len() > 3 {
        args[3..]
            .iter()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()?
    } else {
        vec![0.0, 0.005, 0.01, 0.02, 0.05]
    };
    let (pos, _) = positive_samples(&train, &svm.hog, &svm.window, &svm.samples);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let run = |d: &SvmDetector| -> (f64, f64) {
        pool.install(|| {
            let mut times = Vec::new();
            let mut evals = Vec::new();
            for li in &test {
                let t = Instant::now();
                let dets = d.detect(&li.image);
                times.push(t.elapsed().as_secs_f64() * 1e3);
                evals.push(ImageEval {
                    gt: li.posts.clone(),
                    ignored: li.ignored.clone(),
                    dets: dets.iter().map(|d| (d.bbox, d.score)).collect(),
                });
            }
            times.sort_by(f64::total_cmp);
            let m = evaluate(&evals, 0.5);
            let s = &m.strict;
            let f1 = 2.0 * s.tp as f64 / (2 * s.tp + s.fp + s.fn_).max(1) as f64;
            (times[times.len() / 2], f1)
        })
    };
    let mut none = svm.clone();
    none.early = None;
    let (t0, f0) = run(&none);
    println!(
        "{} test images, {} training positives",
        test.len(),
        pos.len()
    );
    println!("| early rejection | median ms | x none | strict F1 |");
    println!("| --- | ---: | ---: | ---: |");
    println!("| none | {t0:.1} | 1.00 | {f0:.3} |");
    for loss in losses {
        let mut d = svm.clone();
        d.early = d.fit_early_reject_with((0..pos.len()).map(|i| pos.row(i)), loss);
        let (t, f) = run(&d);
        println!("| loss {loss} | {t:.1} | {:.2} | {f:.3} |", t / t0);
    }
    Ok(())
}
