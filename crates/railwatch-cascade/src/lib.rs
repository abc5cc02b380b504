//! railwatch-cascade: under construction.
