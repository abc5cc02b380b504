//! Small dense kernels (dot product, four dot products at once, axpy)
//! written so the compiler vectorises them: eight independent accumulators
//! over `chunks_exact(8)`. On x86-64 CPUs with AVX2 and FMA a copy compiled
//! for those features is picked at run time; [`dot4`]'s is written with
//! intrinsics, because the compiler vectorises its portable loop across the
//! four outputs instead of along them.

const LANES: usize = 8;

#[inline(always)]
fn dot_portable(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; LANES];
    let ca = a.chunks_exact(LANES);
    let cb = b.chunks_exact(LANES);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..LANES {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = 0f32;
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    // Pairwise reduction of the accumulators.
    let a4 = [
        acc[0] + acc[4],
        acc[1] + acc[5],
        acc[2] + acc[6],
        acc[3] + acc[7],
    ];
    s + (a4[0] + a4[2]) + (a4[1] + a4[3])
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_avx2(a: &[f32], b: &[f32]) -> f32 {
    dot_portable(a, b)
}

/// True when the CPU has AVX2 and FMA (cached).
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_avx2() -> bool {
    use std::sync::OnceLock;
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
}

/// Dot product of the common prefix of `a` and `b`.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            return unsafe { dot_avx2(a, b) };
        }
    }
    dot_portable(a, b)
}

#[inline(always)]
fn dot4_portable(w: [&[f32]; 4], x: &[f32]) -> [f32; 4] {
    let n = w.iter().map(|v| v.len()).fold(x.len(), usize::min);
    let x = &x[..n];
    let w = w.map(|v| &v[..n]);
    let mut acc = [[0f32; LANES]; 4];
    let full = n / LANES * LANES;
    for i in (0..full).step_by(LANES) {
        let xs = &x[i..i + LANES];
        for (a, wk) in acc.iter_mut().zip(&w) {
            let ws = &wk[i..i + LANES];
            for l in 0..LANES {
                a[l] += ws[l] * xs[l];
            }
        }
    }
    let mut out = [0f32; 4];
    for (k, o) in out.iter_mut().enumerate() {
        let a = &acc[k];
        let mut s = 0f32;
        for i in full..n {
            s += w[k][i] * x[i];
        }
        let a4 = [a[0] + a[4], a[1] + a[5], a[2] + a[6], a[3] + a[7]];
        *o = s + (a4[0] + a4[2]) + (a4[1] + a4[3]);
    }
    out
}

/// [`dot4_portable`] with explicit AVX2 intrinsics (the compiler vectorises
/// the portable loop across the four outputs, with shuffles, instead of
/// along them).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot4_avx2(w: [&[f32]; 4], x: &[f32]) -> [f32; 4] {
    use std::arch::x86_64::*;
    let n = w.iter().map(|v| v.len()).fold(x.len(), usize::min);
    let full = n / LANES * LANES;
    let mut acc = [_mm256_setzero_ps(); 4];
    let mut i = 0;
    while i < full {
        // SAFETY: i + LANES <= n, which every slice holds.
        let xv = _mm256_loadu_ps(x.as_ptr().add(i));
        for k in 0..4 {
            let wv = _mm256_loadu_ps(w[k].as_ptr().add(i));
            acc[k] = _mm256_fmadd_ps(wv, xv, acc[k]);
        }
        i += LANES;
    }
    let mut out = [0f32; 4];
    for k in 0..4 {
        let mut lanes = [0f32; LANES];
        _mm256_storeu_ps(lanes.as_mut_ptr(), acc[k]);
        let mut s = 0f32;
        for j in full..n {
            s += w[k][j] * x[j];
        }
        let a4 = [
            lanes[0] + lanes[4],
            lanes[1] + lanes[5],
            lanes[2] + lanes[6],
            lanes[3] + lanes[7],
        ];
        out[k] = s + (a4[0] + a4[2]) + (a4[1] + a4[3]);
    }
    out
}

/// The dot products of `x` with four weight vectors at once, over the
/// common prefix of all five: one pass over `x` with four independent
/// accumulators (faster than four calls of [`dot`]).
#[inline]
pub fn dot4(w: [&[f32]; 4], x: &[f32]) -> [f32; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            return unsafe { dot4_avx2(w, x) };
        }
    }
    dot4_portable(w, x)
}

/// `y += a * x` over the common prefix.
#[inline]
pub fn axpy(y: &mut [f32], x: &[f32], a: f32) {
    for (d, s) in y.iter_mut().zip(x) {
        *d += a * s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_matches_naive_sum() {
        for n in [0usize, 1, 7, 8, 9, 36, 72, 101] {
            let a: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..n).map(|i| (i as f32 * 0.11).cos()).collect();
            let naive: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot(&a, &b) - naive).abs() < 1e-4, "n = {n}");
        }
        for n in [0usize, 5, 8, 36, 108, 111] {
            let x: Vec<f32> = (0..n).map(|i| (i as f32 * 0.23).sin()).collect();
            let w: Vec<Vec<f32>> = (0..4)
                .map(|k| (0..n).map(|i| ((i + 3 * k) as f32 * 0.19).cos()).collect())
                .collect();
            let got = dot4([&w[0], &w[1], &w[2], &w[3]], &x);
            for k in 0..4 {
                assert!((got[k] - dot(&w[k], &x)).abs() < 1e-4, "n = {n}, k = {k}");
            }
        }
        let mut y = vec![1.0, 2.0];
        axpy(&mut y, &[3.0, 4.0], 0.5);
        assert_eq!(y, vec![2.5, 4.0]);
    }
}
