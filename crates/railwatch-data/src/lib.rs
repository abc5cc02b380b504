//! railwatch-data: see Cargo.toml description. Under construction.
