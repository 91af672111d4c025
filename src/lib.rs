//! # vdpg — volumetric deposition path generation
//!
//! Field-aligned toolpaths for material-extrusion 3D printing, after
//! Kubalak, Wicks and Williams, *Deposition path planning for material
//! extrusion using specified orientation fields*. A topology optimiser gives
//! element densities and one bi-directional orientation per element on a hex
//! grid; vdpg lays deposition paths through that field as evenly spaced
//! streamlines:
//!
//! 1. [`nodes`] — map element orientations to nodes (flip against the
//!    densest neighbour, average);
//! 2. [`interpolate`] — 8-node hexahedral shape functions, each corner
//!    aligned with the travel direction first;
//! 3. [`integrate`] — RK4 steps that continue the previous direction;
//! 4. [`seed`] — element-centre seeds and the hexagon of six seeds at
//!    `d_sep` in the plane normal to the path;
//! 5. [`place`] — the placement loop: stop within `d_term` of another path
//!    (exact segment distances, every RK stage), drop paths shorter than
//!    `L_min`;
//! 6. [`linearize`] — chord-length linearisation within `d_lin` that keeps
//!    the spacing;
//! 7. [`metrics`] — spacing, volumetric coverage, overlap, alignment;
//! 8. [`order`] — layers by Z and a short-travel order per layer;
//! 9. [`gcode::emit`] with a [`printer`] profile — printable G-code.
//!
//! [`replan`] replans only where a new field generation changed, keeping
//! the other paths with stable ids (docs/incremental.md).
//!
//! [`topopt`] is the producer of fields: a SIMP topology optimiser on the
//! same grid whose result carries principal stress directions.
//!
//! Beside the pipeline: [`baseline`] lays the standard-slicer reference
//! (rectilinear ±45° roads on the same layers, ignoring the field) for
//! "field-aligned vs standard" comparisons, and [`stl`] writes the solid as
//! a closed mesh for a real slicer.
//!
//! The library is pure: no files, processes or IPC. The `vdpg` binary and the
//! `vdpg-ipc` crate sit on top of it.
//!
//! ```
//! use vdpg::{cases, plan, PlanParams};
//! let field = cases::mbb(0.5).unwrap();
//! let plan = plan::plan(&field, &PlanParams::default());
//! assert!(!plan.paths.is_empty());
//! ```
#![forbid(unsafe_code)]

/// Scalar type of all computation; the wire uses `f32`.
pub type Real = f64;
/// Vector type of all computation.
pub type Vec3 = glam::DVec3;

pub mod baseline;
pub mod cases;
pub mod config;
pub mod field;
pub mod fieldio;
#[doc(hidden)]
pub mod fuzzing;
pub mod gcode;
pub mod geometry;
pub mod grid;
pub mod host;
pub mod integrate;
pub mod interpolate;
pub mod io;
pub mod linearize;
pub mod metrics;
pub mod nodes;
pub mod order;
pub mod place;
pub mod plan;
pub mod preview;
pub mod printer;
pub mod proximity;
pub mod replan;
pub mod seed;
pub mod snapshot;
pub mod stl;
pub mod topopt;
pub mod vtk;

pub use field::{FieldError, OrientationField};
pub use grid::{Grid, GridError};
pub use params::{ParamError, PlanConfig, PlanParams, ProximityKind, SeedOrder};
pub mod params;
