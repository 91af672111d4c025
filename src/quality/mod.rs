//! Figures of a plan, computed independently of the planner: the
//! [`metrics`] checker (spacing, volumetric coverage, overlap, alignment)
//! and the standard-slicer [`baseline`] to compare a plan against.

pub mod baseline;
pub mod metrics;
