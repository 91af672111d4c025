//! Integration tests: one binary, a module per concern.

mod baseline;
mod cli;
mod daemon_replan;
mod fuzz_replay;
mod gcode_output;
mod gcode_safety;
mod golden;
mod invariance;
mod ipc_version;
mod overload;
mod pipeline;
mod properties;
mod python_producer;
mod replan_parity;
mod serial;
mod soak;
mod systemd_unit;
mod threads;
mod upload;
mod util;
mod vtk_python;
mod wire_layout;
