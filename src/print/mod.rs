//! From paths to a printer: the print [`order`] of a planar plan, the
//! [`printer`] profiles, the [`gcode`] emitter and reader, and the
//! Marlin/RepRap [`host`] protocol as pure state; [`check`], an
//! independent checker of where the head meets printed material.

pub mod check;
pub mod gcode;
pub mod host;
pub mod order;
pub mod printer;
