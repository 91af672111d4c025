//! Integration tests: one binary, a module per concern.

mod baseline;
mod cli;
mod fuzz_replay;
mod gcode_output;
mod gcode_safety;
mod golden;
mod invariance;
mod ipc_version;
mod pipeline;
mod properties;
mod util;
mod vtk_python;
