//! railwatch-spacing: step 3 of the method — which detected posts are plausible,
//! where a post is missing, which slab edge is unprotected.
//!
//! * [`gmm`]: 1-D Gaussian mixture by EM, number of components by BIC.
//! * [`gaps`]: positions of posts along a floor line (image or projectively
//!   rectified) and gaps normalised by the floor's median gap.
//! * [`ubiquity`]: the paper's space-ubiquity table (log-density minus a threshold).
//! * [`model`]: [`SpacingModel`], fitted from labelled floors, stored in the model file.
//! * [`select`](mod@select): per-floor dynamic programming over the detections, with a
//!   searched (not circular) module; [`group_by_floor`].
//! * [`tune`](mod@tune): threshold and detector-score weight by grid search on validation floors.
//! * [`hazards`]: missing posts and unprotected edges; [`openness`]: is the
//!   floor behind an edge open or enclosed by a facade.
//!
//! The crate does not detect posts or floors; it takes them from
//! `railwatch-detect`/`railwatch-cascade` and `railwatch-floors`.

pub mod gaps;
pub mod gmm;
pub mod hazards;
pub mod model;
pub mod openness;
pub mod select;
pub mod tune;
pub mod ubiquity;

pub use gaps::{normalised_gaps, FloorPosts, LineFrame, Normalisation};
pub use gmm::{BicFit, Component, Gmm, GmmConfig, GmmError};
pub use hazards::{
    edge_candidates, end_slots, missing_posts, missing_posts_with, open_spans, post_evidence,
    unprotected_edges, EndSlot, HazardConfig, MissingPost, OpenSpan, UnprotectedEdge,
};
pub use model::{DetectorTuning, PlotData, SpacingConfig, SpacingError, SpacingModel};
pub use openness::{
    edge_openness, fit_openness, fit_openness_trees, fit_openness_weighted, openness_trees_config,
    EdgeFeatures, Openness, OpennessModel,
};
pub use select::{group_by_floor, select, select_fixed_module, SelectConfig, Selection};
pub use tune::{evaluate, tune, tune_detector, DetectorGrid, TuneCase, TuneScore};
pub use ubiquity::{TableConfig, UbiquityTable};

/// A model fitted on regular synthetic floors, for documentation examples only.
#[doc(hidden)]
pub fn doc_model() -> SpacingModel {
    use railwatch_core::{BBox, FloorLine, Point};
    let floors: Vec<FloorPosts> = (0..20)
        .map(|f| {
            let module = 40.0 + 2.0 * f as f32;
            let y = 100.0;
            let posts = (0..12)
                .map(|i| {
                    // A double gap (one missing post) every seventh post, a little jitter.
                    let slot = (i + (i + f) / 7) as f32;
                    let jitter = ((i * 7 + f * 3) % 5) as f32 - 2.0;
                    BBox::new(20.0 + module * slot + 0.5 * jitter, y - 20.0, 4.0, 20.0)
                })
                .collect();
            FloorPosts {
                line: FloorLine::new(Point::new(0.0, y), Point::new(1000.0, y), 1.0),
                vp: None,
                posts,
            }
        })
        .collect();
    SpacingModel::fit(&floors, &SpacingConfig::default())
        .unwrap_or_else(|e| panic!("doc model: {e}"))
}
