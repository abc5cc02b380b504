//! railwatch-detect: see Cargo.toml description. Under construction.
