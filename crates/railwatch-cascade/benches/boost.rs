//! Boosting rounds at the size cascade training meets: 24 000 samples (one
//! stage's 8 000 positives and 16 000 negatives on 50 synthetic 1080p scenes)
//! of 1 188 features (a 4 x 12-cell window's HOG blocks), depth-2 trees.
//! Run: `cargo bench -p railwatch-cascade --bench boost`.

use railwatch_cascade::boost::{BoostConfig, Booster};
use railwatch_cascade::features::{BinnedFeatures, BinningConfig, FeatureMatrix};
use railwatch_core::rng::SplitMix64;

fn main() {
    divan::main();
}

/// A third positives, shifted in every 50th feature; the rest is noise.
fn data(n: usize, nf: usize) -> (BinnedFeatures, Vec<bool>) {
    let mut rng = SplitMix64::new(3);
    let mut rows = Vec::with_capacity(n);
    let mut labels = Vec::with_capacity(n);
    for _ in 0..n {
        let pos = rng.below(3) == 0;
        let row: Vec<f32> = (0..nf)
            .map(|f| {
                let v = (rng.next_u64() % 10_000) as f32 / 10_000.0;
                if pos && f % 50 == 0 {
                    v + 0.2
                } else {
                    v
                }
            })
            .collect();
        rows.push(row);
        labels.push(pos);
    }
    let m = FeatureMatrix::from_rows(&rows, nf).expect("rows of one length");
    (BinnedFeatures::new(&m, &BinningConfig::default()), labels)
}

#[divan::bench(sample_count = 5, sample_size = 1)]
fn ten_rounds_24k_x_1188(b: divan::Bencher) {
    let (x, y) = data(24_000, 1188);
    let cfg = BoostConfig {
        max_depth: 2,
        ..BoostConfig::default()
    };
    b.bench(|| {
        let mut boost = Booster::new(&x, &y, cfg);
        for _ in 0..10 {
            divan::black_box(boost.round());
        }
    });
}
