//! File formats, to and from bytes (no file I/O here): orientation fields
//! through [`fieldio`] in every format ([`json`], [`snapshot`], [`vtk`]
//! legacy and XML), deposition paths as [`json`] and VTK PolyData
//! ([`vtk`]), the solid as an [`stl`] mesh, and the [`svg`] preview.

pub mod fieldio;
pub mod json;
pub mod snapshot;
pub mod stl;
pub mod svg;
pub mod vtk;
