//! The detector stage (pyramid + template scoring + NMS) on a procedural 1080p frame.
//! Run: `cargo bench -p railwatch-detect --bench detect`
//! (one core: `RAYON_NUM_THREADS=1 cargo bench -p railwatch-detect --bench detect`).
//!
//! The model has the shape `train_svm` picks by default (cell 4, a 4x12-cell
//! window with 2 cells of context, 4 scales per octave) for the post heights
//! of the synthetic 1080p scenes (24.5-94.6 px, their 1-99 % quantiles) and
//! fixed pseudo-random weights; the cost does not depend on the weight values.
//! `score_map_*` compare the vectorised template correlation with the
//! per-window dot products it replaced, on the scale-1 level.

use image::{Rgb, RgbImage};
use railwatch_detect::mining::SampleConfig;
use railwatch_detect::svm::SvmParams;
use railwatch_detect::{
    Detector, FeaturePyramid, HogParams, NmsConfig, PyramidConfig, SvmDetector, WindowShape,
};

fn main() {
    divan::main();
}

fn frame(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let n = x
            .wrapping_mul(2_654_435_761)
            .wrapping_add(y.wrapping_mul(40_503))
            .rotate_left(11)
            .wrapping_mul(2_246_822_519)
            >> 27;
        let bar = (x % 97) < 6 && (y % 300) < 80;
        let base = if bar {
            40
        } else {
            120 + ((x / 7 + y / 5) % 60)
        };
        Rgb([(base + n) as u8, (base / 2 + n) as u8, (base + 2 * n) as u8])
    })
}

fn model() -> SvmDetector {
    let hog = HogParams {
        cell: 4,
        ..HogParams::default()
    };
    let window = WindowShape {
        cells_w: 4,
        cells_h: 12,
        context: 2.0,
        aspect: 0.15,
    };
    let n = window.descriptor_len(&hog);
    let weights = (0..n)
        .map(|i| ((i * 7919 % 101) as f32 - 50.0) * 0.002)
        .collect();
    let mut pyramid =
        PyramidConfig::for_object_heights(window.object_height_px(hog.cell), 24.5, 94.6, 4);
    pyramid.max_scale = pyramid.max_scale.min(2.0);
    SvmDetector {
        hog,
        window,
        pyramid,
        weights,
        bias: 0.0,
        threshold: 0.3,
        nms: NmsConfig::default(),
        subcell: true,
        svm: SvmParams::default(),
        samples: SampleConfig::default(),
        cv: Vec::new(),
        early: None,
        regressor: None,
        components: Vec::new(),
        rescorer: None,
    }
}

#[divan::bench]
fn detector_stage_1080p(bencher: divan::Bencher) {
    let img = frame(1920, 1080);
    let det = model();
    bencher.bench(|| det.detect(divan::black_box(&img)));
}

#[divan::bench]
fn scoring_and_nms_1080p(bencher: divan::Bencher) {
    let img = frame(1920, 1080);
    let det = model();
    let pyr = FeaturePyramid::build(&img, det.hog(), det.pyramid_config());
    bencher.bench(|| det.detect_pyramid(&img, divan::black_box(&pyr)));
}

/// The model and the HOG grid of a 1080p frame at scale 1.
fn scale1_grid() -> (SvmDetector, railwatch_detect::HogGrid) {
    let det = model();
    let grid = railwatch_detect::HogGrid::compute(&frame(1920, 1080), det.hog());
    (det, grid)
}

#[divan::bench]
fn score_map_vectorised_1080p(bencher: divan::Bencher) {
    let (det, grid) = scale1_grid();
    bencher.bench(|| det.score_map(divan::black_box(&grid)));
}

#[divan::bench]
fn score_map_per_window_1080p(bencher: divan::Bencher) {
    let (det, grid) = scale1_grid();
    bencher.bench(|| det.score_map_per_window(divan::black_box(&grid)));
}

/// 500 candidates of a 1080p frame (about what the SVM passes to its second
/// stage on the synthetic 1080p test scenes) in rows of posts.
fn candidates() -> Vec<railwatch_core::Detection> {
    (0..500)
        .map(|i| {
            let h = 24.0 + (i % 7) as f32 * 10.0;
            let b = railwatch_core::BBox::new(
                40.0 + (i * 37 % 1800) as f32,
                60.0 + (i % 10) as f32 * 95.0,
                h * 0.15,
                h,
            );
            railwatch_core::Detection::new(
                b,
                (i % 13) as f32 * 0.1 - 0.3,
                railwatch_core::DetectorKind::Svm,
            )
        })
        .collect()
}

/// The second stage on those candidates: feature vectors (summed-area tables
/// of the frame, bar, rail and row features, and the support features with
/// the candidates standing in for the windows before NMS) and 150 depth-4
/// trees, the default size.
#[divan::bench]
fn second_stage_1080p(bencher: divan::Bencher) {
    use railwatch_detect::gbt::{Gbt, GbtConfig};
    use railwatch_detect::rescore::{features_of, FeatureSet, Rescorer};
    let img = frame(1920, 1080);
    let cands = candidates();
    let rows = features_of(FeatureSet::Support, &img, &cands, &cands);
    let labels: Vec<bool> = (0..rows.len()).map(|i| i % 3 == 0).collect();
    let cfg = GbtConfig::default();
    let r = Rescorer {
        candidate_threshold: -1.0,
        threshold: 0.0,
        config: cfg,
        features: FeatureSet::Support,
        before_nms: false,
        model: Gbt::fit(&rows, &labels, &cfg),
    };
    bencher.bench(|| {
        r.apply(
            divan::black_box(&img),
            divan::black_box(&cands),
            divan::black_box(&cands),
        )
    });
}

/// The summed-area tables alone (the part of the second stage that grows with the frame).
#[divan::bench]
fn second_stage_tables_1080p(bencher: divan::Bencher) {
    let img = frame(1920, 1080);
    bencher.bench(|| railwatch_detect::rescore::ColourIntegral::new(divan::black_box(&img)));
}
