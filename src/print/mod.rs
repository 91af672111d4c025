//! From paths to a printer: the print [`order`] of a planar plan, the
//! [`printer`] profiles, the [`gcode`] emitter and reader, and the
//! Marlin/RepRap [`host`] protocol as pure state; [`check`], an
//! independent checker of where the head meets printed material;
//! [`kinematics`], the rotary axes of a 5-axis machine (tip and tool axis
//! to machine pose and back); [`sequence`], the print order of a
//! volumetric plan (a precedence graph and a tour through it); [`replay`],
//! G-code text through the kinematics into the checker's moves;
//! [`orient`], the build direction (which of the field's axes points up).

pub mod check;
pub mod gcode;
pub mod host;
pub mod kinematics;
pub mod nonplanar;
pub mod order;
pub mod orient;
pub mod printer;
pub mod replay;
pub mod sequence;
