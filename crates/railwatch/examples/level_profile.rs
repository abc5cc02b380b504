//! Where a detector's time goes, level by level: building each pyramid level
//! (resize and HOG grid, in reused memory) and scoring its windows; for the
//! cascade also how many windows pass its first stages.
//!
//! ```text
//! RAYON_NUM_THREADS=1 cargo run --release -p railwatch --example level_profile -- MODEL IMAGE...
//! ```
//! Prints one table per detector: per level its scale, its windows (cascade),
//! the median milliseconds of each part over the images, and for the cascade
//! the mean number of windows per image that pass at least 1, 2, 3, 5, 10 and
//! 17 stages (counted in an untimed pass over every window). Then, per
//! detector, the median over the images of the fastest of five runs of what
//! runs after all levels (NMS and the second stage: `Detector::finish`), and
//! how many candidates it got.

use std::path::Path;
use std::time::Instant;

use railwatch::model::Model;
use railwatch_detect::pyramid::{FeaturePyramid, LevelBuffers};
use railwatch_detect::Detector;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (model_path, images) = args.split_first().ok_or("usage: MODEL IMAGE...")?;
    let model = Model::load(Path::new(model_path))?;
    let imgs: Vec<image::RgbImage> = images
        .iter()
        .map(|p| image::open(p).map(|i| i.to_rgb8()))
        .collect::<Result<_, _>>()?;
    if let Some(c) = &model.cascade {
        let (w, h) = imgs[0].dimensions();
        let scales = FeaturePyramid::scales_for(w, h, &c.hog, &c.pyramid);
        let n_st = c.cascade.stages.len();
        println!("cascade: {} levels, {} stages", scales.len(), n_st);
        println!("| scale | windows | level ms | score ms | passing 1, 2, 3, 5, 10, 17 stages |");
        let (mut th, mut ts) = (0.0, 0.0);
        let mut buffers = LevelBuffers::default();
        for &s in &scales {
            let (mut g, mut e) = (Vec::new(), Vec::new());
            let mut reach = vec![0usize; n_st + 1];
            let mut windows = 0;
            for img in &imgs {
                let t = Instant::now();
                let level = FeaturePyramid::level_reusing(img, &c.hog, s, &mut buffers)
                    .ok_or("resize failed")?;
                g.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                let kept = c.level_windows(&level, c.candidate_threshold());
                e.push(t.elapsed().as_secs_f64() * 1e3);
                std::hint::black_box(kept);
                let d = c.level_windows(&level, f32::NEG_INFINITY);
                windows = d.len();
                buffers.recycle(level);
                for x in &d {
                    reach[(x.score.floor().max(0.0) as usize).min(n_st)] += 1;
                }
            }
            // reach[k]: windows that passed k stages (all of them: the last).
            let n = imgs.len().max(1);
            let at_least = |k: usize| reach[k..].iter().sum::<usize>() / n;
            let (mg, me) = (median(&mut g), median(&mut e));
            th += mg;
            ts += me;
            println!(
                "| {s:.3} | {windows} | {mg:.1} | {me:.1} | {} {} {} {} {} {} |",
                at_least(1),
                at_least(2),
                at_least(3),
                at_least(5),
                at_least(10),
                at_least(17.min(n_st))
            );
        }
        println!("| total | | {th:.1} | {ts:.1} | |");
        finish_time("cascade", c, &imgs);
    }
    if let Some(svm) = &model.svm {
        let (w, h) = imgs[0].dimensions();
        let scales = FeaturePyramid::scales_for(w, h, svm.hog(), svm.pyramid_config());
        println!("svm: {} levels", scales.len());
        println!("| scale | level ms | candidates ms | candidates |");
        let (mut th, mut ts) = (0.0, 0.0);
        let mut buffers = LevelBuffers::default();
        for &s in &scales {
            let (mut g, mut e) = (Vec::new(), Vec::new());
            let mut n = 0;
            for img in &imgs {
                let t = Instant::now();
                let level = FeaturePyramid::level_reusing(img, svm.hog(), s, &mut buffers)
                    .ok_or("resize failed")?;
                g.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                n = svm.level_detections(&level).len();
                e.push(t.elapsed().as_secs_f64() * 1e3);
                buffers.recycle(level);
            }
            let (mg, me) = (median(&mut g), median(&mut e));
            th += mg;
            ts += me;
            println!("| {s:.3} | {mg:.1} | {me:.1} | {n} |");
        }
        println!("| total | {th:.1} | {ts:.1} | |");
        finish_time("svm", svm, &imgs);
    }
    Ok(())
}

/// Prints the median over `imgs` of the fastest of five runs of `det`'s NMS
/// and second stage, and the median number of candidates they got.
fn finish_time(name: &str, det: &dyn Detector, imgs: &[image::RgbImage]) {
    let mut buffers = LevelBuffers::default();
    let (mut t_ms, mut n) = (Vec::new(), Vec::new());
    for img in imgs {
        let cands = det.candidates_with(img, &mut buffers);
        n.push(cands.len() as f64);
        // The fastest of five runs: the machine's noise only adds.
        let best = (0..5)
            .map(|_| {
                let c = cands.clone();
                let t = Instant::now();
                std::hint::black_box(det.finish(img, c));
                t.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min);
        t_ms.push(best);
    }
    println!(
        "{name}: NMS and second stage {:.1} ms for {:.0} candidates (medians)",
        median(&mut t_ms),
        median(&mut n)
    );
}
