//! railwatch-cascade: a boosted attentional cascade (Viola-Jones) of Gentle
//! AdaBoost stages over single HOG values, the paper's best post detector.

pub mod boost;
pub mod features;
pub mod stage;
