//! One-dimensional Gaussian mixtures fitted by expectation–maximisation, with
//! the number of components chosen by the Bayesian information criterion.
//!
//! This is step 3a of the paper: the distribution of normalised gaps between
//! neighbouring posts is a mixture of a few normal distributions (the paper
//! found three). [`Gmm::fit`] runs EM for a fixed `k` from several seeded
//! k-means++-style starts and keeps the best likelihood; [`Gmm::fit_bic`] does
//! that for each `k` of a range and keeps the lowest BIC
//! (`-2 ln L + (3k - 1) ln n`).
//!
//! All likelihood arithmetic is done in logs with log-sum-exp, and variances
//! are floored at `GmmConfig::min_sd²` so that a component cannot collapse on
//! a single repeated value. The module knows nothing of posts or floors.

use serde::{Deserialize, Serialize};

use railwatch_core::rng::SplitMix64;

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Errors of a mixture fit.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GmmError {
    /// Fewer data than the fit needs.
    #[error("mixture fit needs at least {need} values, got {have}")]
    TooFewData { have: usize, need: usize },
    /// A value that is NaN or infinite.
    #[error("mixture data value #{index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
    /// A component count of zero or an empty range.
    #[error("invalid component count range {min}..={max}")]
    BadK { min: usize, max: usize },
}

/// Parameters of the EM fit. Stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GmmConfig {
    /// Independent random starts per component count; the best likelihood wins.
    pub restarts: usize,
    /// Upper bound on EM iterations per start.
    pub max_iter: usize,
    /// Stop when the mean log-likelihood per value improves by less than this.
    pub tol: f64,
    /// Floor on every component's standard deviation (data units).
    pub min_sd: f64,
    /// Seed of the initialisation; the same seed gives the same fit.
    pub seed: u64,
}

impl Default for GmmConfig {
    fn default() -> Self {
        Self {
            restarts: 6,
            max_iter: 300,
            tol: 1e-9,
            min_sd: 0.02,
            seed: 0x5EED_0007,
        }
    }
}

/// One normal component of a mixture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Component {
    /// Mixing proportion, the weights of a mixture sum to one.
    pub weight: f64,
    pub mean: f64,
    /// Standard deviation (not variance).
    pub sd: f64,
}

impl Component {
    fn log_weighted_pdf(&self, x: f64) -> f64 {
        let z = (x - self.mean) / self.sd;
        self.weight.ln() - self.sd.ln() - LN_SQRT_2PI - 0.5 * z * z
    }
}

/// A one-dimensional Gaussian mixture, components sorted by mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gmm {
    pub components: Vec<Component>,
    /// Log-likelihood of the training data under the fit.
    pub log_likelihood: f64,
    /// Number of training values.
    pub n: usize,
}

/// The result of [`Gmm::fit_bic`]: the chosen mixture and every candidate's BIC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BicFit {
    pub gmm: Gmm,
    /// `(k, BIC)` for every component count tried, in increasing `k`.
    pub bic: Vec<(usize, f64)>,
}

fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + v.iter().map(|&x| (x - m).exp()).sum::<f64>().ln()
}

fn check_data(data: &[f64]) -> Result<(), GmmError> {
    match data.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(GmmError::NonFinite {
            index,
            value: data[index],
        }),
        None => Ok(()),
    }
}

impl Gmm {
    /// Fits a `k`-component mixture to `data` by EM from `cfg.restarts` seeded starts.
    ///
    /// Each start places the means k-means++-style (first a uniformly drawn value,
    /// then values drawn with probability proportional to the squared distance to
    /// the nearest mean so far), all standard deviations at the data's spread over
    /// `k`, equal weights. The start with the highest final likelihood is kept.
    ///
    /// # Errors
    /// [`GmmError::BadK`] for `k == 0`, [`GmmError::TooFewData`] when there are
    /// fewer than `k` values, [`GmmError::NonFinite`] for NaN/infinite data.
    ///
    /// ```
    /// use railwatch_spacing::gmm::{Gmm, GmmConfig};
    /// let data: Vec<f64> = (0..200).map(|i| if i % 2 == 0 { 1.0 } else { 2.0 } + (i as f64 * 0.37).sin() * 0.05).collect();
    /// let g = Gmm::fit(&data, 2, &GmmConfig::default()).unwrap();
    /// assert!((g.components[0].mean - 1.0).abs() < 0.05 && (g.components[1].mean - 2.0).abs() < 0.05);
    /// ```
    pub fn fit(data: &[f64], k: usize, cfg: &GmmConfig) -> Result<Gmm, GmmError> {
        if k == 0 {
            return Err(GmmError::BadK { min: k, max: k });
        }
        if data.len() < k.max(1) {
            return Err(GmmError::TooFewData {
                have: data.len(),
                need: k,
            });
        }
        check_data(data)?;
        let mut rng = SplitMix64::new(cfg.seed ^ (k as u64).wrapping_mul(0x9E37_79B9));
        let mut best: Option<Gmm> = None;
        for _ in 0..cfg.restarts.max(1) {
            let init = init_kmeanspp(data, k, cfg, &mut rng);
            let fit = run_em(data, init, cfg);
            if best
                .as_ref()
                .is_none_or(|b| fit.log_likelihood > b.log_likelihood)
            {
                best = Some(fit);
            }
        }
        // restarts >= 1, so `best` is set; the fallback is never taken.
        Ok(best.unwrap_or_else(|| run_em(data, init_kmeanspp(data, k, cfg, &mut rng), cfg)))
    }

    /// Fits mixtures for every `k` in `ks` and keeps the one with the lowest BIC.
    ///
    /// Component counts that need more parameters than there are values
    /// (`3k - 1 >= n`) are skipped.
    ///
    /// # Errors
    /// [`GmmError::BadK`] for an empty range or one starting at 0; the errors of
    /// [`Gmm::fit`] otherwise.
    pub fn fit_bic(
        data: &[f64],
        ks: std::ops::RangeInclusive<usize>,
        cfg: &GmmConfig,
    ) -> Result<BicFit, GmmError> {
        let (lo, hi) = (*ks.start(), *ks.end());
        if lo == 0 || hi < lo {
            return Err(GmmError::BadK { min: lo, max: hi });
        }
        check_data(data)?;
        let mut bic = Vec::new();
        let mut best: Option<(f64, Gmm)> = None;
        for k in lo..=hi {
            if 3 * k > data.len() && k > lo {
                break;
            }
            let g = Gmm::fit(data, k, cfg)?;
            let b = g.bic();
            bic.push((k, b));
            if best.as_ref().is_none_or(|(bb, _)| b < *bb) {
                best = Some((b, g));
            }
        }
        match best {
            Some((_, gmm)) => Ok(BicFit { gmm, bic }),
            None => Err(GmmError::TooFewData {
                have: data.len(),
                need: 3 * lo,
            }),
        }
    }

    /// Bayesian information criterion of the fit on its training data (lower is better).
    pub fn bic(&self) -> f64 {
        let p = (3 * self.components.len()).saturating_sub(1) as f64;
        -2.0 * self.log_likelihood + p * (self.n.max(1) as f64).ln()
    }

    /// Log of the mixture density at `x`.
    pub fn log_pdf(&self, x: f64) -> f64 {
        let mut buf = [0.0f64; 16];
        if self.components.len() <= buf.len() {
            for (b, c) in buf.iter_mut().zip(&self.components) {
                *b = c.log_weighted_pdf(x);
            }
            log_sum_exp(&buf[..self.components.len()])
        } else {
            let v: Vec<f64> = self
                .components
                .iter()
                .map(|c| c.log_weighted_pdf(x))
                .collect();
            log_sum_exp(&v)
        }
    }

    /// The mixture density at `x`.
    pub fn pdf(&self, x: f64) -> f64 {
        self.log_pdf(x).exp()
    }

    /// Posterior probability of each component given `x` (sums to one).
    pub fn responsibilities(&self, x: f64) -> Vec<f64> {
        let l: Vec<f64> = self
            .components
            .iter()
            .map(|c| c.log_weighted_pdf(x))
            .collect();
        let z = log_sum_exp(&l);
        l.iter().map(|v| (v - z).exp()).collect()
    }

    /// Total log-likelihood of `data` under the mixture.
    pub fn log_likelihood_of(&self, data: &[f64]) -> f64 {
        data.iter().map(|&x| self.log_pdf(x)).sum()
    }
}

fn mean_sd(data: &[f64]) -> (f64, f64) {
    let n = data.len() as f64;
    let m = data.iter().sum::<f64>() / n;
    let v = data.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

fn init_kmeanspp(data: &[f64], k: usize, cfg: &GmmConfig, rng: &mut SplitMix64) -> Vec<Component> {
    let (_, sd) = mean_sd(data);
    let mut means = vec![data[rng.below(data.len())]];
    let mut d2: Vec<f64> = data.iter().map(|x| (x - means[0]).powi(2)).collect();
    while means.len() < k {
        let total: f64 = d2.iter().sum();
        let pick = if total <= 0.0 {
            rng.below(data.len())
        } else {
            let mut r = rng.next_f64() * total;
            let mut idx = data.len() - 1;
            for (i, &d) in d2.iter().enumerate() {
                if r < d {
                    idx = i;
                    break;
                }
                r -= d;
            }
            idx
        };
        let m = data[pick];
        means.push(m);
        for (d, x) in d2.iter_mut().zip(data) {
            *d = d.min((x - m).powi(2));
        }
    }
    let sd0 = (sd / k as f64).max(cfg.min_sd);
    means
        .into_iter()
        .map(|mean| Component {
            weight: 1.0 / k as f64,
            mean,
            sd: sd0,
        })
        .collect()
}

fn run_em(data: &[f64], mut comps: Vec<Component>, cfg: &GmmConfig) -> Gmm {
    let n = data.len();
    let k = comps.len();
    let var_floor = cfg.min_sd * cfg.min_sd;
    let mut resp = vec![0.0f64; n * k];
    let mut row = vec![0.0f64; k];
    let mut prev = f64::NEG_INFINITY;
    let mut ll = f64::NEG_INFINITY;
    for _ in 0..cfg.max_iter.max(1) {
        // E-step.
        ll = 0.0;
        for (i, &x) in data.iter().enumerate() {
            for (r, c) in row.iter_mut().zip(&comps) {
                *r = c.log_weighted_pdf(x);
            }
            let z = log_sum_exp(&row);
            ll += z;
            for (j, r) in row.iter().enumerate() {
                resp[i * k + j] = (r - z).exp();
            }
        }
        if (ll - prev).abs() < cfg.tol * n as f64 {
            break;
        }
        prev = ll;
        // M-step.
        for (j, c) in comps.iter_mut().enumerate() {
            let nj: f64 = (0..n).map(|i| resp[i * k + j]).sum();
            if nj < 1e-9 {
                // An empty component: keep it but make it negligible.
                c.weight = 1e-12;
                continue;
            }
            let mean = (0..n).map(|i| resp[i * k + j] * data[i]).sum::<f64>() / nj;
            let var = (0..n)
                .map(|i| resp[i * k + j] * (data[i] - mean).powi(2))
                .sum::<f64>()
                / nj;
            c.weight = nj / n as f64;
            c.mean = mean;
            c.sd = var.max(var_floor).sqrt();
        }
        let wsum: f64 = comps.iter().map(|c| c.weight).sum();
        for c in comps.iter_mut() {
            c.weight /= wsum;
        }
    }
    comps.sort_by(|a, b| a.mean.total_cmp(&b.mean));
    Gmm {
        components: comps,
        log_likelihood: ll,
        n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(parts: &[(usize, f64, f64)], seed: u64) -> Vec<f64> {
        let mut rng = SplitMix64::new(seed);
        let mut v = Vec::new();
        for &(n, m, s) in parts {
            for _ in 0..n {
                v.push(m + s * rng.normal());
            }
        }
        v
    }

    #[test]
    fn recovers_a_known_three_component_sample() {
        let data = sample(&[(600, 1.0, 0.08), (250, 2.0, 0.12), (150, 3.0, 0.15)], 1);
        let g = Gmm::fit(&data, 3, &GmmConfig::default()).unwrap();
        let want = [(0.6, 1.0, 0.08), (0.25, 2.0, 0.12), (0.15, 3.0, 0.15)];
        for (c, (w, m, s)) in g.components.iter().zip(want) {
            assert!((c.weight - w).abs() < 0.04, "weight {c:?} vs {w}");
            assert!((c.mean - m).abs() < 0.04, "mean {c:?} vs {m}");
            assert!((c.sd - s).abs() < 0.03, "sd {c:?} vs {s}");
        }
    }

    #[test]
    fn bic_picks_one_for_a_single_gaussian() {
        let data = sample(&[(800, 1.0, 0.1)], 2);
        let fit = Gmm::fit_bic(&data, 1..=6, &GmmConfig::default()).unwrap();
        assert_eq!(fit.gmm.components.len(), 1, "bic {:?}", fit.bic);
        assert_eq!(fit.bic.len(), 6);
    }

    #[test]
    fn bic_picks_three_for_three_clear_modes() {
        let data = sample(&[(400, 1.0, 0.07), (200, 2.0, 0.1), (120, 3.0, 0.12)], 3);
        let fit = Gmm::fit_bic(&data, 1..=6, &GmmConfig::default()).unwrap();
        assert_eq!(fit.gmm.components.len(), 3, "bic {:?}", fit.bic);
    }

    #[test]
    fn deterministic_for_a_seed() {
        let data = sample(&[(300, 1.0, 0.1), (100, 2.2, 0.2)], 4);
        let cfg = GmmConfig::default();
        let a = Gmm::fit_bic(&data, 1..=4, &cfg).unwrap();
        let b = Gmm::fit_bic(&data, 1..=4, &cfg).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn densities_are_consistent() {
        let data = sample(&[(300, 1.0, 0.1), (100, 2.0, 0.2)], 5);
        let g = Gmm::fit(&data, 2, &GmmConfig::default()).unwrap();
        // The density integrates to one (Riemann sum on a fine grid).
        let integral: f64 = (0..6000)
            .map(|i| g.pdf(-1.0 + i as f64 * 0.001))
            .sum::<f64>()
            * 0.001;
        assert!((integral - 1.0).abs() < 1e-3, "integral {integral}");
        let r = g.responsibilities(1.0);
        assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(r[0] > 0.9, "1.0 belongs to the first component: {r:?}");
        assert!((g.log_likelihood_of(&data) - g.log_likelihood).abs() < 1e-3 * data.len() as f64);
    }

    #[test]
    fn variance_floor_holds_on_repeated_values() {
        let mut data = vec![1.0; 50];
        data.extend(sample(&[(50, 2.0, 0.3)], 6));
        let cfg = GmmConfig::default();
        let g = Gmm::fit(&data, 2, &cfg).unwrap();
        assert!(g.components.iter().all(|c| c.sd >= cfg.min_sd - 1e-12));
        assert!(g.log_likelihood.is_finite());
    }

    #[test]
    fn bad_input_is_an_error() {
        let cfg = GmmConfig::default();
        assert!(matches!(
            Gmm::fit(&[1.0, f64::NAN], 1, &cfg),
            Err(GmmError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            Gmm::fit(&[1.0], 2, &cfg),
            Err(GmmError::TooFewData { .. })
        ));
        assert!(matches!(
            Gmm::fit(&[1.0], 0, &cfg),
            Err(GmmError::BadK { .. })
        ));
        #[allow(clippy::reversed_empty_ranges)]
        let r = Gmm::fit_bic(&[1.0, 2.0], 3..=1, &cfg);
        assert!(matches!(r, Err(GmmError::BadK { .. })));
    }
}
