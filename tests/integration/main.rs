//! Integration tests: one binary, a module per concern.

mod baseline;
mod cli;
mod gcode_output;
mod golden;
mod invariance;
mod pipeline;
mod properties;
mod replan_parity;
mod util;
mod vtk_python;
