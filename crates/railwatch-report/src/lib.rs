//! railwatch-report: see Cargo.toml description. Under construction.
