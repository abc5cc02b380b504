//! railwatch-spacing: step 3 of the method.
pub mod gmm;
mod rng;
