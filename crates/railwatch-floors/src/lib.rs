//! railwatch-floors: see Cargo.toml description. Under construction.
