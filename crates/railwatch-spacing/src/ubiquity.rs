//! The paper's "space-ubiquity" table: how plausible a normalised gap is.
//!
//! The table holds the mixture's log-density on a fine grid of normalised gaps
//! (by default `0..=4` in steps of `0.01`), clamped below at a floor so sums of
//! many implausible gaps stay finite. The ubiquity of a gap is the interpolated
//! log-density minus a threshold: plausible gaps score above zero, implausible
//! ones below. Gaps off the grid score the floor.
//!
//! This module only tabulates; choosing the threshold is [`crate::model`]'s job.

use serde::{Deserialize, Serialize};

use crate::gmm::Gmm;

/// A tabulated log-density of normalised gaps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UbiquityTable {
    /// Gap of the first entry.
    pub start: f64,
    /// Grid step.
    pub step: f64,
    /// Log-density at `start + i * step`, clamped at `floor`.
    pub log_density: Vec<f32>,
    /// The value for gaps off the grid and the clamp of very small densities.
    pub floor: f32,
}

/// The grid of the table. Stored in the model file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TableConfig {
    pub start: f64,
    pub end: f64,
    pub step: f64,
    /// Lowest log-density kept (natural log).
    pub floor: f32,
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            start: 0.0,
            end: 4.0,
            step: 0.01,
            floor: -30.0,
        }
    }
}

impl UbiquityTable {
    /// Tabulates `gmm.log_pdf` on the grid of `cfg` (at least two entries).
    pub fn from_gmm(gmm: &Gmm, cfg: &TableConfig) -> Self {
        let step = if cfg.step > 0.0 { cfg.step } else { 0.01 };
        let n = (((cfg.end - cfg.start) / step).round() as usize).max(1) + 1;
        let log_density = (0..n)
            .map(|i| (gmm.log_pdf(cfg.start + i as f64 * step) as f32).max(cfg.floor))
            .collect();
        Self {
            start: cfg.start,
            step,
            log_density,
            floor: cfg.floor,
        }
    }

    /// The last gap on the grid.
    pub fn end(&self) -> f64 {
        self.start + (self.log_density.len().saturating_sub(1)) as f64 * self.step
    }

    /// Linearly interpolated log-density at gap `g`; `floor` off the grid or for NaN.
    pub fn log_density(&self, g: f64) -> f64 {
        let f = (g - self.start) / self.step;
        if f.is_nan() || f < 0.0 || self.log_density.is_empty() {
            return f64::from(self.floor);
        }
        let i = f.floor() as usize;
        let last = self.log_density.len() - 1;
        if i >= last {
            return if i == last && f - i as f64 == 0.0 {
                f64::from(self.log_density[last])
            } else {
                f64::from(self.floor)
            };
        }
        let t = f - i as f64;
        f64::from(self.log_density[i]) * (1.0 - t) + f64::from(self.log_density[i + 1]) * t
    }

    /// Ubiquity of gap `g`: log-density minus `threshold`.
    pub fn ubiquity(&self, g: f64, threshold: f64) -> f64 {
        self.log_density(g) - threshold
    }

    /// The smallest grid gap whose ubiquity is non-negative; `None` when none is.
    pub fn smallest_plausible(&self, threshold: f64) -> Option<f64> {
        self.log_density
            .iter()
            .position(|&v| f64::from(v) >= threshold)
            .map(|i| self.start + i as f64 * self.step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::Component;

    fn one() -> Gmm {
        Gmm {
            components: vec![Component {
                weight: 1.0,
                mean: 1.0,
                sd: 0.1,
            }],
            log_likelihood: 0.0,
            n: 1,
        }
    }

    #[test]
    fn table_matches_the_mixture_and_threshold_shifts_sign() {
        let g = one();
        let t = UbiquityTable::from_gmm(&g, &TableConfig::default());
        assert_eq!(t.log_density.len(), 401);
        assert!((t.end() - 4.0).abs() < 1e-9);
        for x in [0.8, 0.95, 1.0, 1.234, 1.3] {
            assert!((t.log_density(x) - g.log_pdf(x)).abs() < 0.01, "at {x}");
        }
        let thr = g.log_pdf(1.2);
        assert!(t.ubiquity(1.0, thr) > 0.0);
        assert!(t.ubiquity(1.5, thr) < 0.0);
        assert!(t.ubiquity(0.2, thr) < 0.0);
        let lo = t.smallest_plausible(thr).unwrap();
        assert!((lo - 0.8).abs() < 0.011, "symmetric about 1: {lo}");
        assert_eq!(t.log_density(-1.0), -30.0);
        assert_eq!(t.log_density(9.0), -30.0);
        assert_eq!(t.log_density(f64::NAN), -30.0);
        assert!(t.smallest_plausible(100.0).is_none());
    }
}
