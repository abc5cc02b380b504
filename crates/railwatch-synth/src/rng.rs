//! A small deterministic pseudo-random generator (SplitMix64) and the draws the
//! scene sampler needs.
//!
//! Every image gets its own generator seeded from `(seed, split, index)`, so
//! images can be rendered in any order or in parallel and stay byte-identical.
//! This is not a cryptographic generator.

/// SplitMix64 generator.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

/// Mixes a 64-bit value (the SplitMix64 finaliser).
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator for one stream, from any number of key words.
    pub fn from_keys(keys: &[u64]) -> Self {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        for &k in keys {
            s = mix64(s ^ k.wrapping_add(0x632b_e59b_d9b4_e019));
        }
        Self { state: s }
    }

    /// A child generator for a sub-part of the scene (keeps parts independent).
    pub fn fork(&mut self, tag: u64) -> Rng {
        Rng::from_keys(&[self.next_u64(), tag])
    }

    /// Next raw 64-bit value.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in `[0, 1)`.
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }

    /// Uniform integer in `[lo, hi]` (inclusive).
    pub fn int(&mut self, lo: i64, hi: i64) -> i64 {
        if hi <= lo {
            return lo;
        }
        lo + (self.next_u64() % ((hi - lo + 1) as u64)) as i64
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f32) -> bool {
        self.f32() < p
    }

    /// Standard normal draw (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.f32().max(1e-7);
        let u2 = self.f32();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }

    /// Index chosen with the given (unnormalised) weights.
    pub fn weighted(&mut self, w: &[f32]) -> usize {
        let total: f32 = w.iter().sum();
        let mut t = self.f32() * total;
        for (i, &x) in w.iter().enumerate() {
            if t < x {
                return i;
            }
            t -= x;
        }
        w.len().saturating_sub(1)
    }

    /// A colour jittered around `c` by relative amount `amt` per channel.
    pub fn jitter_rgb(&mut self, c: [f32; 3], amt: f32) -> [f32; 3] {
        let g = 1.0 + amt * (self.f32() * 2.0 - 1.0);
        [
            (c[0] * g * (1.0 + 0.3 * amt * self.normal())).max(0.0),
            (c[1] * g * (1.0 + 0.3 * amt * self.normal())).max(0.0),
            (c[2] * g * (1.0 + 0.3 * amt * self.normal())).max(0.0),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_keys_same_stream_and_ranges_hold() {
        let mut a = Rng::from_keys(&[1, 2, 3]);
        let mut b = Rng::from_keys(&[1, 2, 3]);
        let mut c = Rng::from_keys(&[1, 2, 4]);
        let va: Vec<u64> = (0..8).map(|_| a.next_u64()).collect();
        let vb: Vec<u64> = (0..8).map(|_| b.next_u64()).collect();
        let vc: Vec<u64> = (0..8).map(|_| c.next_u64()).collect();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
        for _ in 0..1000 {
            let x = a.range(2.0, 3.0);
            assert!((2.0..3.0).contains(&x));
            let k = a.int(-2, 2);
            assert!((-2..=2).contains(&k));
        }
    }
}
