//! CPU time of the SVM detector stage on real frames with a real model, on
//! one thread (a one-thread rayon pool, whose thread's CPU time is read),
//! split into building the pyramid levels (resize + HOG) and scoring them.
//!
//! ```sh
//! RAILWATCH_BENCH_MODEL=model.json RAILWATCH_BENCH_IMAGES=a.jpg:b.jpg \
//!   cargo bench -p railwatch-detect --bench svm_frames
//! ```
//!
//! `RAILWATCH_BENCH_MODEL` is a model file (its `svm` object is read),
//! `RAILWATCH_BENCH_IMAGES` a `:`-separated list of images,
//! `RAILWATCH_BENCH_REPS` the passes per image (default 3). Prints the
//! medians over all passes of thread CPU time (not wall time, so a busy
//! machine disturbs it less). Without the variables it says so and exits.

use std::time::Instant;

use railwatch_detect::{Detector, FeaturePyramid, SvmDetector};

#[path = "support/cpu_time.rs"]
mod cpu_time;

/// CPU time of the calling thread in milliseconds (Linux), 0 elsewhere.
fn thread_cpu_ms() -> f64 {
    cpu_time::cpu_seconds(cpu_time::Clock::Thread).map_or(0.0, |s| s * 1e3)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn main() {
    let (Ok(model), Ok(images)) = (
        std::env::var("RAILWATCH_BENCH_MODEL"),
        std::env::var("RAILWATCH_BENCH_IMAGES"),
    ) else {
        println!("set RAILWATCH_BENCH_MODEL and RAILWATCH_BENCH_IMAGES (see the file's doc)");
        return;
    };
    let reps: usize = std::env::var("RAILWATCH_BENCH_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(3);
    let text = std::fs::read_to_string(&model).expect("model file");
    let json: serde_json::Value = serde_json::from_str(&text).expect("model JSON");
    let det: SvmDetector = serde_json::from_value(json["svm"].clone()).expect("svm object");
    det.validate().expect("valid SVM");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool");
    pool.install(|| run(&det, &images, reps));
}

/// Times `reps` passes of `det` over each of the `:`-separated `images`.
fn run(det: &SvmDetector, images: &str, reps: usize) {
    let (mut total, mut levels, mut scoring, mut rest, mut wall) =
        (vec![], vec![], vec![], vec![], vec![]);
    for path in images.split(':') {
        let img = image::open(path).expect("image").to_rgb8();
        for _ in 0..reps {
            let (t0, w0) = (thread_cpu_ms(), Instant::now());
            let mut cands = Vec::new();
            let mut score_ms = 0.0;
            FeaturePyramid::for_each_level(&img, det.hog(), det.pyramid_config(), |l| {
                let t = thread_cpu_ms();
                cands.extend(det.level_detections(l));
                score_ms += thread_cpu_ms() - t;
            });
            let t1 = thread_cpu_ms();
            let dets = det.finish(&img, cands);
            let t2 = thread_cpu_ms();
            wall.push(w0.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(dets);
            total.push(t2 - t0);
            levels.push(t1 - t0 - score_ms);
            scoring.push(score_ms);
            rest.push(t2 - t1);
        }
    }
    println!(
        "svm detector stage, {} runs: CPU ms median {:.1} (levels: resize + HOG {:.1}, \
         scoring {:.1}, NMS + second stage {:.1}); wall ms median {:.1}",
        total.len(),
        median(total.clone()),
        median(levels),
        median(scoring),
        median(rest),
        median(wall)
    );
}
