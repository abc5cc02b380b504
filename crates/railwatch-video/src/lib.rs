//! railwatch-video: see Cargo.toml description. Under construction.
