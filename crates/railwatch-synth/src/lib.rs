//! railwatch-synth: see Cargo.toml description. Under construction.
