//! A small seeded pseudo-random generator (SplitMix64) shared by every stage.
//!
//! Training samples negatives, assigns folds and initialises EM only through
//! this generator, so a seed fixes every result. It is not cryptographic and
//! not a statistics library: uniform draws, indices, shuffles and a normal.

/// SplitMix64 (Steele, Lea & Flood 2014): a Weyl sequence mixed by two multiply-xorshifts.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose sequence is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Stream `k` of `seed`: independent-looking generators per image, fold, restart, ...
    pub fn stream(seed: u64, k: u64) -> Self {
        let mut g = Self::new(seed ^ k.wrapping_mul(0xA24B_AED4_963E_E407));
        g.next_u64();
        g
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 24 random bits.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[-1, 1)`.
    pub fn symmetric(&mut self) -> f32 {
        2.0 * self.next_f32() - 1.0
    }

    /// Uniform integer in `0..n` by 128-bit multiply; 0 when `n == 0`.
    pub fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Fisher-Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }

    /// `k` distinct indices of `0..n` (all when `k >= n`), increasing, by a partial shuffle.
    ///
    /// For `k` much smaller than `n` the shuffled array is kept sparse (only
    /// the entries the swaps moved), so memory is `O(k)`; the indices are the
    /// same either way.
    pub fn sample_indices(&mut self, n: usize, k: usize) -> Vec<usize> {
        if k >= n {
            return (0..n).collect();
        }
        let mut idx: Vec<usize> = if k < n / 8 {
            // Entry `i` of the virtual array is `moved[i]`, or `i` if it never moved.
            let mut moved: std::collections::HashMap<usize, usize> =
                std::collections::HashMap::with_capacity(2 * k);
            let mut out = Vec::with_capacity(k);
            for i in 0..k {
                let j = i + self.below(n - i);
                let at_i = moved.get(&i).copied().unwrap_or(i);
                let at_j = moved.get(&j).copied().unwrap_or(j);
                moved.insert(j, at_i);
                out.push(at_j);
            }
            out
        } else {
            let mut idx: Vec<usize> = (0..n).collect();
            for i in 0..k {
                let j = i + self.below(n - i);
                idx.swap(i, j);
            }
            idx.truncate(k);
            idx
        };
        idx.sort_unstable();
        idx
    }

    /// A standard normal draw (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.next_f64().max(f64::MIN_POSITIVE);
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_and_dense_sampling_pick_the_same_indices() {
        // The dense partial shuffle, as the reference.
        fn dense(rng: &mut SplitMix64, n: usize, k: usize) -> Vec<usize> {
            let mut idx: Vec<usize> = (0..n).collect();
            for i in 0..k.min(n) {
                let j = i + rng.below(n - i);
                idx.swap(i, j);
            }
            idx.truncate(k.min(n));
            idx.sort_unstable();
            idx
        }
        for (n, k) in [
            (1000, 3),
            (1000, 124),
            (1000, 125),
            (100_000, 2000),
            (17, 2),
            (9, 9),
        ] {
            for seed in 0..5 {
                let got = SplitMix64::new(seed).sample_indices(n, k);
                assert_eq!(got, dense(&mut SplitMix64::new(seed), n, k), "n {n} k {k}");
                assert_eq!(got.len(), k.min(n));
                assert!(got.windows(2).all(|w| w[0] < w[1]));
            }
        }
    }

    #[test]
    fn deterministic_and_in_range() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        for _ in 0..1000 {
            let x = a.next_f64();
            assert_eq!(x, b.next_f64());
            assert!((0.0..1.0).contains(&x));
            assert!(a.below(7) < 7);
            b.below(7);
            let f = a.next_f32();
            assert!((0.0..1.0).contains(&f));
            b.next_f32();
        }
        assert_ne!(SplitMix64::new(8).next_u64(), SplitMix64::new(7).next_u64());
        assert_ne!(
            SplitMix64::stream(1, 0).next_u64(),
            SplitMix64::stream(1, 1).next_u64()
        );
        let mut v: Vec<u32> = (0..20).collect();
        a.shuffle(&mut v);
        let mut s = v.clone();
        s.sort();
        assert_eq!(s, (0..20).collect::<Vec<_>>());
        let idx = a.sample_indices(10, 4);
        assert_eq!(idx.len(), 4);
        assert!(idx.windows(2).all(|w| w[0] < w[1]));
    }
}
