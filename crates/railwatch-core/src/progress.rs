//! Progress reporting from long library work to whatever front end runs it.
//!
//! The library never draws progress bars itself; it calls a [`Progress`]
//! given by the caller (the CLI draws `indicatif` bars). [`NoProgress`] does
//! nothing and is what tests pass.

/// Receives progress of long work. All methods have do-nothing defaults.
pub trait Progress: Sync {
    /// A new phase starts, with `total` steps (0 when unknown).
    fn start(&self, _label: &str, _total: u64) {}
    /// `n` more steps of the current phase are done.
    fn inc(&self, _n: u64) {}
    /// A line for the user (a chosen parameter, a stop reason, ...).
    fn message(&self, _msg: &str) {}
    /// The current phase is over.
    fn finish(&self) {}
}

/// A [`Progress`] that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {}
