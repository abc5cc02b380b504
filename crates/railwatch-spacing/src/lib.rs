//! railwatch-spacing: see Cargo.toml description. Under construction.
