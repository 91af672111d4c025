//! What the VTK readers produce: a uniform image (points, origin, spacing)
//! with named cell and point arrays, and its conversion to a field.
//!
//! VTK gives image sizes in *points*: an image of `p` points along an axis
//! has `p − 1` cells there. An axis with a single point (a 2-D image) is
//! taken as one layer of elements, from that point's coordinate to `+e`.
//! VTK orders cells x fastest, then y, then z, which is exactly the field's
//! flat index `ix + nx·(iy + ny·iz)`, so arrays are used as they are.

use crate::field::FieldError;
use crate::grid::Grid;
use crate::io::RawField;
use crate::{Real, Vec3};
use thiserror::Error;

/// Density array names tried, in order and ignoring case, when none is
/// configured: what topology optimisers and their VTK exports commonly call
/// it (`xPhys` is the physical density of the classic 88/99-line codes).
pub const DENSITY_NAMES: [&str; 6] = ["density", "densities", "rho", "xphys", "x_phys", "dens"];

/// Orientation array names tried, in order and ignoring case, when none is
/// configured.
pub const ORIENTATION_NAMES: [&str; 6] = [
    "orientation",
    "orientations",
    "direction",
    "directions",
    "fiber",
    "fibre",
];

/// Relative tolerance for "equal" spacings and uniform coordinates: far
/// above float noise in written coordinates, far below any real anisotropy.
const SPACING_TOLERANCE: Real = 1e-9;

/// One named array: `values.len() == tuples · components`.
#[derive(Debug, Clone, PartialEq)]
pub struct DataArray {
    /// The array's name as written.
    pub name: String,
    /// Components per tuple (1 for a scalar, 3 for a vector).
    pub components: usize,
    /// All values, tuple by tuple.
    pub values: Vec<Real>,
}

/// A uniform VTK image as read from a file, before it becomes a field.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Image {
    /// Points along x, y and z (VTK's `DIMENSIONS` / extent + 1).
    pub point_dims: [usize; 3],
    /// Position of the first point.
    pub origin: [Real; 3],
    /// Distance between points along each axis.
    pub spacing: [Real; 3],
    /// Cell arrays.
    pub cell_arrays: Vec<DataArray>,
    /// Names of the point arrays (read to be reported, never used).
    pub point_arrays: Vec<String>,
}

/// Which arrays hold the density and the orientation; `None` tries
/// [`DENSITY_NAMES`] / [`ORIENTATION_NAMES`], then the only cell array with
/// the right number of components.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ArrayNames {
    /// Name of the density array (1 component), matched exactly.
    pub density: Option<String>,
    /// Name of the orientation array (3 components), matched exactly.
    pub orientation: Option<String>,
}

/// Why an image could not become a field.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ImageError {
    /// A point count along an axis is zero.
    #[error("image has 0 points along {axis}")]
    NoPoints {
        /// `x`, `y` or `z`.
        axis: char,
    },
    /// Every axis has a single point, so no element size can be derived.
    #[error("image is a single point: no cells")]
    SinglePoint,
    /// A spacing is not a positive finite number.
    #[error("spacing along {axis} is {value}; it must be a positive finite number")]
    BadSpacing {
        /// `x`, `y` or `z`.
        axis: char,
        /// The spacing read.
        value: Real,
    },
    /// Elements must be cubes, so the spacing must be the same on every axis
    /// that has cells.
    #[error(
        "spacing [{}, {}, {}] is not equal on all axes; vdpg's elements are cubes",
        .0[0], .0[1], .0[2]
    )]
    UnequalSpacing([Real; 3]),
    /// The coordinates of a rectilinear grid are not evenly spaced.
    #[error("{axis} coordinate {index} is {got}, not {expected} as uniform spacing requires")]
    NonUniformCoordinates {
        /// `x`, `y` or `z`.
        axis: char,
        /// Index of the first coordinate off the uniform spacing.
        index: usize,
        /// The coordinate read.
        got: Real,
        /// The coordinate uniform spacing gives.
        expected: Real,
    },
    /// The data is on points, not cells.
    #[error(
        "the file has point data ({names}) but no cell data; vdpg needs one density and \
         one orientation per cell (in ParaView: Point Data to Cell Data)"
    )]
    PointDataOnly {
        /// The point arrays' names, comma separated.
        names: String,
    },
    /// No cell array matches.
    #[error("no {what} cell array: looked for {wanted}; the file has {found}")]
    MissingArray {
        /// `density` or `orientation`.
        what: &'static str,
        /// The names tried.
        wanted: String,
        /// The cell arrays present, with their component counts.
        found: String,
    },
    /// The chosen array has the wrong number of components.
    #[error("{what} array {name:?} has {got} components, expected {expected}")]
    Components {
        /// `density` or `orientation`.
        what: &'static str,
        /// Array name.
        name: String,
        /// Components found.
        got: usize,
        /// Components required.
        expected: usize,
    },
    /// The chosen array does not have one tuple per cell.
    #[error("{what} array {name:?} has {got} values, expected {expected} (cells × components)")]
    Length {
        /// `density` or `orientation`.
        what: &'static str,
        /// Array name.
        name: String,
        /// Values found.
        got: usize,
        /// Values required.
        expected: usize,
    },
    /// The grid (origin, size, count) is invalid.
    #[error("invalid grid")]
    Grid(#[source] FieldError),
    /// A value is NaN or infinite.
    #[error("{what} array {name:?}: value {index} (element {element}) is not finite ({value})")]
    NonFinite {
        /// `density` or `orientation`.
        what: &'static str,
        /// Array name.
        name: String,
        /// Index of the value in the array.
        index: usize,
        /// Flat element index.
        element: usize,
        /// The value read.
        value: Real,
    },
}

const AXES: [char; 3] = ['x', 'y', 'z'];

/// Origin and spacing of evenly spaced coordinates (a rectilinear grid's
/// axis); a single coordinate gives spacing 0 (no cells on that axis).
pub fn uniform_axis(axis: usize, coords: &[Real]) -> Result<(Real, Real), ImageError> {
    let Some(&first) = coords.first() else {
        return Err(ImageError::NoPoints { axis: AXES[axis] });
    };
    if coords.len() == 1 {
        return Ok((first, 0.0));
    }
    let last = coords[coords.len() - 1];
    let d = (last - first) / (coords.len() - 1) as Real;
    let tol = SPACING_TOLERANCE * (last - first).abs().max(first.abs());
    for (index, &got) in coords.iter().enumerate() {
        let expected = first + d * index as Real;
        let off = (got - expected).abs();
        if off.is_nan() || off > tol {
            return Err(ImageError::NonUniformCoordinates {
                axis: AXES[axis],
                index,
                got,
                expected,
            });
        }
    }
    Ok((first, d))
}

fn describe_arrays(arrays: &[DataArray]) -> String {
    if arrays.is_empty() {
        return "no cell arrays".into();
    }
    arrays
        .iter()
        .map(|a| format!("{:?} ({} components)", a.name, a.components))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Image {
    /// Cells along x, y, z: points − 1, or 1 for a single-point axis.
    pub fn cell_dims(&self) -> Result<[usize; 3], ImageError> {
        let mut out = [0; 3];
        for (a, o) in out.iter_mut().enumerate() {
            *o = match self.point_dims[a] {
                0 => return Err(ImageError::NoPoints { axis: AXES[a] }),
                1 => 1,
                p => p - 1,
            };
        }
        Ok(out)
    }

    /// Number of cells, or `None` if it overflows (the caller then refuses
    /// the header through [`Grid::new`]).
    pub fn cell_count(&self) -> Option<usize> {
        let [x, y, z] = self.cell_dims().ok()?;
        x.checked_mul(y)?.checked_mul(z)
    }

    /// The grid this image describes: cubic elements of the common spacing.
    pub fn grid(&self) -> Result<Grid, ImageError> {
        let dims = self.cell_dims()?;
        let mut e: Option<Real> = None;
        for (axis, (&p, &s)) in AXES.iter().zip(self.point_dims.iter().zip(&self.spacing)) {
            if p < 2 {
                continue;
            }
            if !(s.is_finite() && s > 0.0) {
                return Err(ImageError::BadSpacing {
                    axis: *axis,
                    value: s,
                });
            }
            match e {
                None => e = Some(s),
                Some(e0) if (s - e0).abs() <= SPACING_TOLERANCE * e0 => {}
                Some(_) => return Err(ImageError::UnequalSpacing(self.spacing)),
            }
        }
        let e = e.ok_or(ImageError::SinglePoint)?;
        Grid::new(dims[0], dims[1], dims[2], e, Vec3::from_array(self.origin))
            .map_err(|g| ImageError::Grid(g.into()))
    }

    fn pick(
        &self,
        what: &'static str,
        wanted: Option<&str>,
        defaults: &[&str],
        components: usize,
    ) -> Result<&DataArray, ImageError> {
        let found = match wanted {
            Some(name) => self.cell_arrays.iter().find(|a| a.name == name),
            None => defaults
                .iter()
                .find_map(|d| {
                    self.cell_arrays
                        .iter()
                        .find(|a| a.name.eq_ignore_ascii_case(d))
                })
                .or_else(|| {
                    let mut fit = self
                        .cell_arrays
                        .iter()
                        .filter(|a| a.components == components);
                    match (fit.next(), fit.next()) {
                        (Some(a), None) => Some(a),
                        _ => None,
                    }
                }),
        };
        let Some(array) = found else {
            if self.cell_arrays.is_empty() && !self.point_arrays.is_empty() {
                return Err(ImageError::PointDataOnly {
                    names: self.point_arrays.join(", "),
                });
            }
            let wanted = match wanted {
                Some(n) => format!("{n:?}"),
                None => format!(
                    "{} (any case) or the only {components}-component array",
                    defaults.join(", ")
                ),
            };
            return Err(ImageError::MissingArray {
                what,
                wanted,
                found: describe_arrays(&self.cell_arrays),
            });
        };
        if array.components != components {
            return Err(ImageError::Components {
                what,
                name: array.name.clone(),
                got: array.components,
                expected: components,
            });
        }
        Ok(array)
    }

    /// The field's values: the grid, the density array and the orientation
    /// array chosen by `names`. Values are checked to be finite here (with
    /// the array and index); ranges and zero orientations are checked when
    /// the [`OrientationField`](crate::OrientationField) is built.
    pub fn to_raw_field(&self, names: &ArrayNames) -> Result<RawField, ImageError> {
        let grid = self.grid()?;
        let n = grid.element_count();
        let dens = self.pick("density", names.density.as_deref(), &DENSITY_NAMES, 1)?;
        let orient = self.pick(
            "orientation",
            names.orientation.as_deref(),
            &ORIENTATION_NAMES,
            3,
        )?;
        for (what, a) in [("density", dens), ("orientation", orient)] {
            let expected = n * a.components;
            if a.values.len() != expected {
                return Err(ImageError::Length {
                    what,
                    name: a.name.clone(),
                    got: a.values.len(),
                    expected,
                });
            }
            if let Some(index) = a.values.iter().position(|v| !v.is_finite()) {
                return Err(ImageError::NonFinite {
                    what,
                    name: a.name.clone(),
                    index,
                    element: index / a.components,
                    value: a.values[index],
                });
            }
        }
        Ok(RawField {
            grid,
            units: None,
            densities: dens.values.clone(),
            orientations: orient
                .values
                .chunks_exact(3)
                .map(|c| Vec3::new(c[0], c[1], c[2]))
                .collect(),
        })
    }
}

#[derive(Clone, Copy, PartialEq, Debug)]
/// A VTK numeric data type, as both file flavours name them.
pub(crate) enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Ty {
    /// A legacy `.vtk` type name (case-insensitive).
    pub(crate) fn parse_legacy(name: &str) -> Option<Self> {
        Some(match name.to_ascii_lowercase().as_str() {
            "char" | "signed_char" => Ty::I8,
            "unsigned_char" => Ty::U8,
            "short" => Ty::I16,
            "unsigned_short" => Ty::U16,
            "int" => Ty::I32,
            "unsigned_int" => Ty::U32,
            // LP64, as VTK writes them on Linux and macOS.
            "long" | "vtktypeint64" | "vtkidtype" => Ty::I64,
            "unsigned_long" | "vtktypeuint64" => Ty::U64,
            "float" => Ty::F32,
            "double" => Ty::F64,
            _ => return None,
        })
    }

    /// A VTK XML `type` attribute.
    pub(crate) fn parse_xml(name: &str) -> Option<Self> {
        Some(match name {
            "Int8" | "Char" => Ty::I8,
            "UInt8" | "UChar" => Ty::U8,
            "Int16" => Ty::I16,
            "UInt16" => Ty::U16,
            "Int32" => Ty::I32,
            "UInt32" => Ty::U32,
            "Int64" => Ty::I64,
            "UInt64" => Ty::U64,
            "Float32" => Ty::F32,
            "Float64" => Ty::F64,
            _ => return None,
        })
    }

    /// Bytes per value.
    pub(crate) fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::I64 | Ty::U64 | Ty::F64 => 8,
        }
    }

    /// The value in `b` (exactly `size()` bytes), big- or little-endian.
    pub(crate) fn decode(self, b: &[u8], big: bool) -> Real {
        let mut a = [0u8; 8];
        let n = b.len();
        a[..n].copy_from_slice(b);
        if big {
            a[..n].reverse();
        }
        // `a` now holds the value little-endian.
        let a4 = [a[0], a[1], a[2], a[3]];
        match self {
            Ty::I8 => a[0] as i8 as Real,
            Ty::U8 => a[0] as Real,
            Ty::I16 => i16::from_le_bytes([a[0], a[1]]) as Real,
            Ty::U16 => u16::from_le_bytes([a[0], a[1]]) as Real,
            Ty::I32 => i32::from_le_bytes(a4) as Real,
            Ty::U32 => u32::from_le_bytes(a4) as Real,
            Ty::F32 => f32::from_le_bytes(a4) as Real,
            Ty::I64 => i64::from_le_bytes(a) as Real,
            Ty::U64 => u64::from_le_bytes(a) as Real,
            Ty::F64 => f64::from_le_bytes(a),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> Image {
        Image {
            point_dims: [3, 2, 1],
            origin: [1.0, 2.0, 3.0],
            spacing: [0.5, 0.5, 7.0],
            cell_arrays: vec![
                DataArray {
                    name: "xPhys".into(),
                    components: 1,
                    values: vec![1.0, 0.25],
                },
                DataArray {
                    name: "dir".into(),
                    components: 3,
                    values: vec![1.0, 0.0, 0.0, 0.0, 2.0, 0.0],
                },
            ],
            point_arrays: vec![],
        }
    }

    #[test]
    fn single_point_axis_is_one_layer_and_names_fall_back() {
        let raw = image().to_raw_field(&ArrayNames::default()).unwrap();
        assert_eq!(raw.grid.dims(), [2, 1, 1]);
        assert_eq!(raw.grid.element_size(), 0.5);
        assert_eq!(raw.grid.origin(), Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(raw.densities, [1.0, 0.25]);
        assert_eq!(raw.orientations[1], Vec3::new(0.0, 2.0, 0.0));
    }

    #[test]
    fn refusals_name_the_problem() {
        let mut im = image();
        im.point_dims = [3, 2, 2];
        assert_eq!(
            im.to_raw_field(&ArrayNames::default()),
            Err(ImageError::UnequalSpacing([0.5, 0.5, 7.0]))
        );
        let names = ArrayNames {
            density: Some("rho".into()),
            orientation: None,
        };
        let e = image().to_raw_field(&names).unwrap_err();
        assert!(e.to_string().contains("\"xPhys\" (1 components)"), "{e}");
        let mut im = image();
        im.cell_arrays[1].values[4] = Real::NAN;
        assert!(matches!(
            im.to_raw_field(&ArrayNames::default()),
            Err(ImageError::NonFinite {
                index: 4,
                element: 1,
                ..
            })
        ));
        let mut im = image();
        im.cell_arrays.clear();
        im.point_arrays = vec!["density".into()];
        assert!(matches!(
            im.to_raw_field(&ArrayNames::default()),
            Err(ImageError::PointDataOnly { .. })
        ));
        let mut im = image();
        im.cell_arrays[0].values.pop();
        assert!(matches!(
            im.to_raw_field(&ArrayNames::default()),
            Err(ImageError::Length { got: 1, .. })
        ));
    }

    #[test]
    fn uniform_axis_accepts_even_and_refuses_uneven() {
        assert_eq!(uniform_axis(0, &[1.0, 1.5, 2.0]), Ok((1.0, 0.5)));
        assert_eq!(uniform_axis(0, &[4.0]), Ok((4.0, 0.0)));
        assert!(matches!(
            uniform_axis(1, &[0.0, 1.0, 2.5]),
            Err(ImageError::NonUniformCoordinates { index: 1, .. })
        ));
    }
}
