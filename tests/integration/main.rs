//! Integration tests: one binary, a module per concern.

mod baseline;
mod cli;
mod gcode_output;
mod golden;
mod invariance;
mod overload;
mod pipeline;
mod properties;
mod python_producer;
mod serial;
mod upload;
mod soak;
mod util;
mod vtk_python;
mod wire_layout;
