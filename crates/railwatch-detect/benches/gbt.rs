//! Fitting the second stage's boosted trees at the size training meets:
//! 100 000 candidates of 40 features (the SVM's candidates on 50 synthetic
//! 1080p training scenes number about 109 000), 150 trees of depth 4.
//! Run: `cargo bench -p railwatch-detect --bench gbt`
//! (one core: `RAYON_NUM_THREADS=1 cargo bench -p railwatch-detect --bench gbt`).

use railwatch_detect::gbt::{Gbt, GbtConfig};

fn main() {
    divan::main();
}

/// Rows of `nf` features, 15 % positives that differ from negatives in a
/// few features, with noise (so the trees keep splitting).
fn data(n: usize, nf: usize) -> (Vec<Vec<f32>>, Vec<bool>) {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut rows = Vec::with_capacity(n);
    let mut labels = Vec::with_capacity(n);
    for _ in 0..n {
        let pos = next() < 0.15;
        let row: Vec<f32> = (0..nf)
            .map(|f| {
                let shift = if pos && f % 5 == 0 { 0.3 } else { 0.0 };
                next() + shift + 0.2 * next()
            })
            .collect();
        rows.push(row);
        labels.push(pos);
    }
    (rows, labels)
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn fit_100k_x_40(b: divan::Bencher) {
    let (rows, labels) = data(100_000, 40);
    let cfg = GbtConfig::default();
    b.bench(|| Gbt::fit(divan::black_box(&rows), &labels, &cfg));
}
