//! Integration tests: one binary, a module per concern, and the harness
//! they share (`harness/`: processes, the pipeline rig, fixtures, G-code
//! checks, and the macros that name scratch folders after their test).

// First: its macros (`test_name!`, `scratch!`) are textually scoped.
#[macro_use]
mod harness;

mod baseline;
#[cfg(feature = "bridge")]
mod bridge;
mod cli;
mod daemon_replan;
mod example_producer;
mod fuzz_replay;
mod gcode_output;
mod gcode_safety;
mod golden;
mod invariance;
mod ipc_version;
mod mechanics;
mod nonplanar_gcode;
mod overload;
mod pipeline;
mod printer_road;
mod properties;
mod python_producer;
mod replan_parity;
mod serial;
mod soak;
mod systemd_unit;
mod threads;
mod upload;
mod vtk_python;
mod wire_layout;
