//! What the planner works on: the hexahedral [`grid`] of the topology
//! optimiser, the orientation [`field`] on it, the planner's [`params`] and
//! the [`config`] files that set them, and the exact distances of
//! [`geometry`] that the planner and the metrics share.

pub mod config;
pub mod field;
pub mod geometry;
pub mod grid;
pub mod params;

/// A deposition path: the polyline the nozzle follows while extruding, one
/// road (mm; world or local coordinates, as the function taking it says).
pub type DepositionPath = Vec<crate::Vec3>;
