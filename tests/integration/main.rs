//! Integration tests: one binary, a module per concern.

mod cli;
mod invariance;
mod properties;
mod util;
