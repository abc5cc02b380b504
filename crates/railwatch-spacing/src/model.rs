//! The spacing model: what step 3 learns from labelled floors and stores in the model file.
//!
//! [`SpacingModel::fit`] collects the normalised gaps of every training floor
//! ([`crate::gaps`]), fits a Gaussian mixture with the number of components
//! chosen by BIC ([`crate::gmm`]), tabulates its log-density
//! ([`crate::ubiquity`]) and sets the threshold at a low quantile of the
//! training gaps' log-densities, so that almost every training gap scores
//! non-negative. The "module" is the mean of the one-module mode (the tallest
//! peak near 1, merged with concentric components), the "spread" its standard
//! deviation.
//!
//! Selection, hazards and tuning live in their own modules and read this model.

use railwatch_core::DetectorKind;
use serde::{Deserialize, Serialize};

use crate::gaps::{normalised_gaps, FloorPosts, Normalisation};
use crate::gmm::{Component, Gmm, GmmConfig, GmmError};
use crate::hazards::HazardConfig;
use crate::openness::OpennessModel;
use crate::select::SelectConfig;
use crate::ubiquity::{TableConfig, UbiquityTable};

/// Errors of fitting or using a spacing model.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SpacingError {
    /// The training floors hold too few gaps for a mixture.
    #[error("spacing model needs at least {need} gaps from floors with >= {min_posts} posts, the training set has {have}")]
    TooFewGaps {
        have: usize,
        need: usize,
        min_posts: usize,
    },
    /// A training box has a non-finite coordinate.
    #[error("training floor #{floor}, post #{post}: box is not finite or has no size")]
    BadBox { floor: usize, post: usize },
    /// The mixture fit failed.
    #[error("spacing mixture: {0}")]
    Gmm(#[from] GmmError),
    /// A configuration value out of range.
    #[error("spacing config: {0}")]
    Config(String),
}

/// Parameters of [`SpacingModel::fit`]. Stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpacingConfig {
    pub gmm: GmmConfig,
    /// Smallest and largest number of mixture components tried by BIC.
    pub k_min: usize,
    pub k_max: usize,
    pub normalisation: Normalisation,
    pub table: TableConfig,
    /// Fraction of training gaps allowed to score below zero (sets the threshold).
    pub threshold_quantile: f64,
    /// Weight of the detector score in the selection objective (see [`crate::select`](fn@crate::select)).
    pub score_weight: f64,
    /// Floors with fewer labelled posts are left out of the training gaps.
    pub min_floor_posts: usize,
    /// Fewest gaps a fit accepts.
    pub min_gaps: usize,
    /// Leave out the gap that defines a floor's median (odd counts): it is 1 by
    /// construction, carries no information, and piles up into a spike at 1.
    pub drop_median_gap: bool,
    /// Training gaps longer than this (normalised) are open spans between guarded
    /// runs, not spacing, and are left out.
    pub max_training_gap: f64,
    pub select: SelectConfig,
    pub hazards: HazardConfig,
}

impl Default for SpacingConfig {
    fn default() -> Self {
        Self {
            gmm: GmmConfig::default(),
            k_min: 1,
            k_max: 6,
            normalisation: Normalisation::default(),
            table: TableConfig::default(),
            threshold_quantile: 0.02,
            score_weight: 0.0,
            min_floor_posts: 3,
            min_gaps: 20,
            drop_median_gap: true,
            max_training_gap: 4.0,
            select: SelectConfig::default(),
            hazards: HazardConfig::default(),
        }
    }
}

/// The learnt spacing rule. Stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpacingModel {
    pub gmm: Gmm,
    /// `(k, BIC)` of every component count tried.
    pub bic: Vec<(usize, f64)>,
    pub table: UbiquityTable,
    /// Subtracted from the log-density: gaps below it score negative.
    pub threshold: f64,
    pub normalisation: Normalisation,
    /// Weight of the detector score in the selection objective.
    pub score_weight: f64,
    /// Normalised gap of one module: the mean of the one-module mode (see `module_moments`).
    pub module: f64,
    /// Standard deviation of the one-module mode (normalised units).
    pub spread: f64,
    pub select: SelectConfig,
    pub hazards: HazardConfig,
    /// The enclosed/open classifier of slab edges.
    #[serde(default)]
    pub openness: OpennessModel,
    /// The normalised training gaps (for the report's histogram and for tuning).
    pub training_gaps: Vec<f32>,
    /// Per-detector selection parameters; a detector without an entry uses
    /// [`SpacingModel::threshold`] and [`SpacingModel::score_weight`].
    #[serde(default)]
    pub tuning: Vec<DetectorTuning>,
}

/// Selection parameters tuned for one detector's detections.
///
/// Detector scores are on each detector's own scale (the cascade's sit near its
/// stage count, the SVM's are margins below 1), so one score weight cannot serve
/// both; [`crate::tune::tune_detector`] fits one set per detector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectorTuning {
    pub detector: DetectorKind,
    /// Subtracted from the log-density (as [`SpacingModel::threshold`]).
    pub threshold: f64,
    /// Weight of the detector score in the selection objective.
    pub score_weight: f64,
    /// Detections scoring at least this are kept whatever their gaps (`None`: no such rule).
    // Absent rather than `null` when unset: model files refuse `null` (the JSON
    // of a non-finite number).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_score: Option<f32>,
    /// Floors with fewer detections than this are left as they are (all kept).
    #[serde(default)]
    pub min_dets: usize,
    /// A missing post is reported only when its slot's [`crate::hazards::post_evidence`]
    /// is at most this share of its neighbours' (`None`: always reported).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub missing_evidence_ratio: Option<f32>,
    /// A missing post's slot holding a detector candidate (one below the
    /// detector's operating threshold) scoring at least this is taken for a
    /// post the detector missed: the candidate is kept as a post and no
    /// missing post is reported (`None`: slots are not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recover_score: Option<f32>,
    /// Responsibility of the mixture's multi-module components a gap between
    /// this detector's posts needs to be called missing posts (`None`: the
    /// model's [`crate::HazardConfig::min_responsibility`]). Tuned on the
    /// training images: gaps between detections spread wider than the labelled
    /// gaps the mixture was fitted on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_responsibility: Option<f64>,
}

/// What the report's spacing histogram (the paper's figure 8) needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlotData {
    /// The normalised training gaps.
    pub gaps: Vec<f32>,
    /// The mixture's components (weight, mean, sd), sorted by mean.
    pub components: Vec<Component>,
    /// Index of the one-module component in `components`.
    pub module_component: usize,
    pub threshold: f64,
    pub bic: Vec<(usize, f64)>,
}

/// Index of the one-module component: the tallest peak (`weight / sd`) among
/// components with a mean in `0.5..1.5`, else the component nearest 1.
pub(crate) fn module_component(comps: &[Component]) -> usize {
    let near: Option<usize> = comps
        .iter()
        .enumerate()
        .filter(|(_, c)| (0.5..1.5).contains(&c.mean))
        .max_by(|a, b| (a.1.weight / a.1.sd).total_cmp(&(b.1.weight / b.1.sd)))
        .map(|(i, _)| i);
    near.unwrap_or_else(|| {
        comps
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1.mean - 1.0).abs().total_cmp(&(b.1.mean - 1.0).abs()))
            .map_or(0, |(i, _)| i)
    })
}

/// Relative distance of components merged into the one-module mode.
const MODULE_MERGE: f64 = 0.25;

/// Mean and standard deviation of the one-module mode: the one-module
/// component merged (by moments) with every sharp component (sd under 25 % of
/// the module) whose mean is within 25 % of it; broad background components
/// are not part of the mode. When module spacing jitter differs between buildings, BIC
/// represents the one-module mode by several concentric components (a scale
/// mixture); the merged moments are its honest spread.
pub(crate) fn module_moments(comps: &[Component]) -> (f64, f64) {
    let Some(c0) = comps.get(module_component(comps)) else {
        return (1.0, 0.0);
    };
    let near: Vec<&Component> = comps
        .iter()
        .filter(|c| {
            (c.mean - c0.mean).abs() <= MODULE_MERGE * c0.mean && c.sd <= MODULE_MERGE * c0.mean
        })
        .collect();
    let w: f64 = near.iter().map(|c| c.weight).sum();
    let mean = near.iter().map(|c| c.weight * c.mean).sum::<f64>() / w;
    let var = near
        .iter()
        .map(|c| c.weight * (c.sd * c.sd + (c.mean - mean).powi(2)))
        .sum::<f64>()
        / w;
    (mean, var.sqrt())
}

/// The `q`-quantile of `v` (nearest rank); `None` when empty.
pub(crate) fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q.clamp(0.0, 1.0) * (s.len() - 1) as f64).round() as usize).min(s.len() - 1);
    Some(s[i])
}

/// The normalised gaps of one training floor, as [`SpacingConfig`] says.
fn training_gaps(fp: &FloorPosts, cfg: &SpacingConfig) -> Vec<f64> {
    let mut g = normalised_gaps(fp, cfg.normalisation);
    if cfg.drop_median_gap && g.len() % 2 == 1 {
        let mut order: Vec<usize> = (0..g.len()).collect();
        order.sort_by(|&a, &b| g[a].total_cmp(&g[b]));
        g.remove(order[g.len() / 2]);
    }
    g.retain(|&x| x <= cfg.max_training_gap);
    g
}

impl SpacingModel {
    /// Learns the spacing rule from labelled floors.
    ///
    /// # Errors
    /// [`SpacingError::BadBox`] for a non-finite training box,
    /// [`SpacingError::TooFewGaps`] when fewer than `cfg.min_gaps` gaps come
    /// from floors with at least `cfg.min_floor_posts` posts,
    /// [`SpacingError::Config`] for an empty component range or a quantile
    /// outside `[0, 1)`, and mixture errors.
    pub fn fit(training: &[FloorPosts], cfg: &SpacingConfig) -> Result<SpacingModel, SpacingError> {
        if cfg.k_min == 0 || cfg.k_max < cfg.k_min {
            return Err(SpacingError::Config(format!(
                "component range {}..={} is empty",
                cfg.k_min, cfg.k_max
            )));
        }
        if !(0.0..1.0).contains(&cfg.threshold_quantile) {
            return Err(SpacingError::Config(format!(
                "threshold_quantile {} is not in [0, 1)",
                cfg.threshold_quantile
            )));
        }
        let mut gaps = Vec::new();
        for (fi, fp) in training.iter().enumerate() {
            if let Some(pi) = fp.posts.iter().position(|b| !b.is_valid()) {
                return Err(SpacingError::BadBox {
                    floor: fi,
                    post: pi,
                });
            }
            if fp.posts.len() >= cfg.min_floor_posts.max(2) {
                gaps.extend(training_gaps(fp, cfg));
            }
        }
        if gaps.len() < cfg.min_gaps.max(2) {
            return Err(SpacingError::TooFewGaps {
                have: gaps.len(),
                need: cfg.min_gaps.max(2),
                min_posts: cfg.min_floor_posts,
            });
        }
        let fit = Gmm::fit_bic(&gaps, cfg.k_min..=cfg.k_max, &cfg.gmm)?;
        tracing::debug!(k = fit.gmm.components.len(), bic = ?fit.bic, "spacing mixture fitted");
        let table = UbiquityTable::from_gmm(&fit.gmm, &cfg.table);
        let (module, spread) = module_moments(&fit.gmm.components);
        let lds: Vec<f64> = gaps.iter().map(|&g| table.log_density(g)).collect();
        let threshold = quantile(&lds, cfg.threshold_quantile).unwrap_or(0.0);
        Ok(SpacingModel {
            gmm: fit.gmm,
            bic: fit.bic,
            table,
            threshold,
            normalisation: cfg.normalisation,
            score_weight: cfg.score_weight,
            module,
            spread,
            select: cfg.select.clone(),
            hazards: cfg.hazards.clone(),
            openness: OpennessModel::default(),
            training_gaps: gaps.iter().map(|&g| g as f32).collect(),
            tuning: Vec::new(),
        })
    }

    /// Ubiquity of a normalised gap: table log-density minus the threshold.
    pub fn ubiquity(&self, g: f64) -> f64 {
        self.table.ubiquity(g, self.threshold)
    }

    /// The selection parameters for `kind`'s detections: its tuned entry, else the
    /// model-wide threshold and score weight with no keep rule.
    pub fn tuning_for(&self, kind: DetectorKind) -> DetectorTuning {
        self.tuning
            .iter()
            .find(|t| t.detector == kind)
            .copied()
            .unwrap_or(DetectorTuning {
                detector: kind,
                threshold: self.threshold,
                score_weight: self.score_weight,
                keep_score: None,
                min_dets: 0,
                missing_evidence_ratio: None,
                recover_score: None,
                min_responsibility: None,
            })
    }

    /// Sets (replaces) the tuned parameters of `t.detector`.
    pub fn set_tuning(&mut self, t: DetectorTuning) {
        self.tuning.retain(|x| x.detector != t.detector);
        self.tuning.push(t);
    }

    /// The smallest normalised gap with non-negative ubiquity (`+inf` if none).
    pub fn smallest_plausible_gap(&self) -> f64 {
        self.table
            .smallest_plausible(self.threshold)
            .unwrap_or(f64::INFINITY)
    }

    /// The training gaps and mixture components for the report's histogram.
    pub fn plot_data(&self) -> PlotData {
        PlotData {
            gaps: self.training_gaps.clone(),
            components: self.gmm.components.clone(),
            module_component: module_component(&self.gmm.components),
            threshold: self.threshold,
            bic: self.bic.clone(),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use railwatch_core::rng::SplitMix64;
    use railwatch_core::{BBox, FloorLine, Point};

    /// Frontal floors with jittered module spacing and some missing posts.
    pub(crate) fn training_floors(n_floors: usize, seed: u64) -> Vec<FloorPosts> {
        let mut rng = SplitMix64::new(seed);
        (0..n_floors)
            .map(|f| {
                let module = 40.0 + 30.0 * rng.next_f64();
                let y = 100.0 + 60.0 * f as f32;
                let mut x = 20.0;
                let mut posts = Vec::new();
                for _ in 0..15 {
                    posts.push(BBox::new(x as f32 - 2.0, y - 20.0, 4.0, 20.0));
                    let skip = if rng.next_f64() < 0.15 { 2.0 } else { 1.0 };
                    x += skip * module * (1.0 + 0.04 * rng.normal());
                }
                FloorPosts {
                    line: FloorLine::new(Point::new(0.0, y), Point::new(x as f32 + 20.0, y), 1.0),
                    vp: None,
                    posts,
                }
            })
            .collect()
    }

    /// The model of [`training_floors`], fitted once per test binary.
    pub(crate) fn fitted() -> SpacingModel {
        static MODEL: std::sync::OnceLock<SpacingModel> = std::sync::OnceLock::new();
        MODEL
            .get_or_init(|| {
                SpacingModel::fit(&training_floors(30, 11), &SpacingConfig::default()).unwrap()
            })
            .clone()
    }

    #[test]
    fn fit_finds_the_module_and_the_double_gap() {
        let m = fitted();
        assert!((m.module - 1.0).abs() < 0.05, "module {}", m.module);
        assert!(m.spread < 0.1, "spread {}", m.spread);
        assert!(
            m.gmm.components.iter().any(|c| (c.mean - 2.0).abs() < 0.15),
            "a two-module component: {:?}",
            m.gmm.components
        );
        assert!(
            m.ubiquity(1.0) > 0.0 && m.ubiquity(0.4) < 0.0 && m.ubiquity(1.5) < m.ubiquity(1.0)
        );
        let pd = m.plot_data();
        // 14 gaps per floor, an even count: none is dropped as the median.
        assert_eq!(pd.gaps.len(), 30 * 14);
        assert_eq!(pd.components.len(), m.gmm.components.len());
        let below = pd
            .gaps
            .iter()
            .filter(|&&g| m.ubiquity(f64::from(g)) < 0.0)
            .count();
        assert!(
            below as f64 <= 0.03 * pd.gaps.len() as f64,
            "{below} training gaps below zero"
        );
    }

    #[test]
    fn the_median_gap_is_left_out_and_long_spans_too() {
        let mut fl = training_floors(1, 3);
        fl[0].posts.truncate(6); // 5 gaps: the middle one is the median
        let g = training_gaps(&fl[0], &SpacingConfig::default());
        let all = normalised_gaps(&fl[0], Normalisation::default());
        assert_eq!(all.len(), 5);
        assert!(all.iter().any(|x| (x - 1.0).abs() < 1e-12));
        assert_eq!(g.len(), 4);
        assert!(
            g.iter().all(|x| (x - 1.0).abs() > 1e-12)
                || all.iter().filter(|x| (**x - 1.0).abs() < 1e-12).count() > 1
        );
        let far = BBox::new(5000.0, 80.0, 4.0, 20.0);
        fl[0].posts.push(far);
        fl[0].line.p2.x = 6000.0;
        assert!(training_gaps(&fl[0], &SpacingConfig::default())
            .iter()
            .all(|&x| x <= 4.0));
    }

    #[test]
    fn model_round_trips_through_json() {
        let m = fitted();
        let s = serde_json::to_string(&m).unwrap();
        let back: SpacingModel = serde_json::from_str(&s).unwrap();
        assert_eq!(back.gmm.components.len(), m.gmm.components.len());
        assert!((back.threshold - m.threshold).abs() < 1e-9);
        assert_eq!(back.table.log_density, m.table.log_density);
    }

    #[test]
    fn fit_rejects_bad_training() {
        let cfg = SpacingConfig::default();
        assert!(matches!(
            SpacingModel::fit(&[], &cfg),
            Err(SpacingError::TooFewGaps { .. })
        ));
        let mut fl = training_floors(3, 1);
        fl[1].posts[2].w = f32::NAN;
        assert!(matches!(
            SpacingModel::fit(&fl, &cfg),
            Err(SpacingError::BadBox { floor: 1, post: 2 })
        ));
        let bad = SpacingConfig {
            k_min: 3,
            k_max: 2,
            ..cfg
        };
        assert!(matches!(
            SpacingModel::fit(&training_floors(3, 1), &bad),
            Err(SpacingError::Config(_))
        ));
    }
}
