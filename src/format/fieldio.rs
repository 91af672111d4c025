//! One entry point for orientation-field files in every format vdpg knows:
//! pick the [`Format`] from a file name, then [`read_field`] bytes or
//! [`write_field`] a field to bytes. No file I/O happens here.
//!
//! | extension | format | module |
//! |---|---|---|
//! | `.json` | JSON interchange | [`crate::io`] |
//! | `.vtk` | legacy VTK, `STRUCTURED_POINTS` / uniform `RECTILINEAR_GRID` | [`crate::vtk::legacy`] |
//! | `.vti` | VTK XML ImageData | [`crate::vtk::xml`] |
//! | `.vdpg` | native snapshot (bincode, versioned, checksummed) | [`crate::snapshot`] |
//!
//! ```
//! use vdpg::fieldio::{read_field, write_field, Format, ReadOptions};
//! let field = vdpg::cases::mbb(0.5).unwrap();
//! let format = Format::from_path("beam.vti").unwrap();
//! let bytes = write_field(&field, format);
//! let back = read_field(&bytes, format, &ReadOptions::default()).unwrap();
//! assert!(back == field);
//! ```

use crate::field::{FieldError, OrientationField, DEFAULT_SOLID_THRESHOLD};
use crate::io::{self, FieldJsonError, RawField};
use crate::snapshot::{self, SnapshotError};
use crate::units::Units;
use crate::vtk::image::{ArrayNames, ImageError};
use crate::vtk::legacy::{self, LegacyEncoding, LegacyVtkError};
use crate::vtk::xml::{self, VtiEncoding, VtiError};
use crate::Real;
use std::path::Path;
use thiserror::Error;

/// A field file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// JSON interchange (`docs/field-format.md`).
    Json,
    /// Legacy VTK (`.vtk`).
    Vtk,
    /// VTK XML ImageData (`.vti`).
    Vti,
    /// vdpg's native snapshot (`.vdpg`).
    Snapshot,
}

/// The file name has no extension vdpg knows.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("cannot tell the field format of {name:?}: use .json, .vtk, .vti or .vdpg")]
pub struct UnknownFormat {
    /// The file name given.
    pub name: String,
}

impl Format {
    /// Every format, in the order of the module table.
    pub const ALL: [Format; 4] = [Format::Json, Format::Vtk, Format::Vti, Format::Snapshot];

    /// The format of a file name, by its extension (ignoring case).
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, UnknownFormat> {
        let path = path.as_ref();
        path.extension()
            .and_then(|e| e.to_str())
            .and_then(Self::from_extension)
            .ok_or_else(|| UnknownFormat {
                name: path.display().to_string(),
            })
    }

    /// The format of an extension without its dot, ignoring case.
    pub fn from_extension(ext: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.extension().eq_ignore_ascii_case(ext))
    }

    /// The extension this format is written with, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Vtk => "vtk",
            Format::Vti => "vti",
            Format::Snapshot => "vdpg",
        }
    }
}

/// How files are read.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOptions {
    /// Density at or above which an element is solid.
    pub solid_threshold: Real,
    /// VTK array names (ignored by JSON and snapshots).
    pub arrays: ArrayNames,
    /// Largest grid (elements) read: a VTK ImageData file declaring more is
    /// refused before its arrays are decoded (a few MB of zlib can declare
    /// gigabytes of cells). JSON, legacy VTK and snapshots hold their values
    /// in the file, so what they allocate is bounded by its size; they are
    /// checked against it too.
    pub max_elements: usize,
    /// The length unit of the file's `element_size` and `origin` when it
    /// declares none (a JSON field's `units` key); `None`: millimetres. A
    /// file that declares another unit than this is refused.
    pub units: Option<Units>,
}

/// Default of [`ReadOptions::max_elements`]: 2^26 (a 406³ grid; about 4 GB
/// of planner state), far above the built-in cases (`bench3d`: 1.15 M).
pub const DEFAULT_MAX_ELEMENTS: usize = 1 << 26;

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            solid_threshold: DEFAULT_SOLID_THRESHOLD,
            arrays: ArrayNames::default(),
            max_elements: DEFAULT_MAX_ELEMENTS,
            units: None,
        }
    }
}

/// How files are written; the defaults are exact and compact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteOptions {
    /// Encoding of `.vtk` files (default binary).
    pub vtk: LegacyEncoding,
    /// Encoding of `.vti` files (default base64 + zlib).
    pub vti: VtiEncoding,
}

/// Why [`read_field`] refused its input.
#[derive(Debug, Error)]
pub enum ReadFieldError {
    /// A JSON file is wrong.
    #[error(transparent)]
    Json(#[from] FieldJsonError),
    /// A JSON file is not UTF-8.
    #[error("field JSON is not UTF-8 (byte {0})")]
    NotUtf8(usize),
    /// A legacy VTK file is malformed.
    #[error(transparent)]
    Vtk(#[from] LegacyVtkError),
    /// A `.vti` file is malformed.
    #[error(transparent)]
    Vti(#[from] VtiError),
    /// A VTK file is well formed but not usable as a field (spacing, arrays).
    #[error("the VTK file cannot be used as a field")]
    Image(#[source] ImageError),
    /// A snapshot is wrong.
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    /// The values describe an invalid field.
    #[error("the file describes an invalid field")]
    Invalid(#[source] FieldError),
    /// The file declares one length unit and the reader was told another.
    #[error("the file says its lengths are in {file} (its \"units\" key), but --units {given} was given")]
    UnitsConflict {
        /// The file's unit.
        file: &'static str,
        /// The unit given.
        given: &'static str,
    },
    /// Scaling to millimetres made the grid invalid (an element size or
    /// origin beyond the range of a float).
    #[error("the grid in {units} is out of range in millimetres")]
    Scaled {
        /// The unit scaled from.
        units: &'static str,
        /// Why the scaled grid was refused.
        #[source]
        source: crate::grid::GridError,
    },
    /// The grid has more elements than [`ReadOptions::max_elements`].
    #[error("the grid has {elements} elements, more than the limit of {max} (--max-elements)")]
    TooLarge {
        /// Elements of the grid.
        elements: usize,
        /// The limit.
        max: usize,
    },
}

/// Reads a field's values as written (see [`RawField`]): the grid checked,
/// values not yet validated; for producers that forward them as they are.
pub fn read_raw_field(
    bytes: &[u8],
    format: Format,
    options: &ReadOptions,
) -> Result<RawField, ReadFieldError> {
    let raw = match format {
        Format::Json => {
            let text =
                std::str::from_utf8(bytes).map_err(|e| ReadFieldError::NotUtf8(e.valid_up_to()))?;
            io::raw_field_from_json(text)?
        }
        Format::Vtk => legacy::read(bytes)?
            .to_raw_field(&options.arrays)
            .map_err(ReadFieldError::Image)?,
        Format::Vti => xml::read_limited(bytes, options.max_elements)?
            .to_raw_field(&options.arrays)
            .map_err(ReadFieldError::Image)?,
        Format::Snapshot => snapshot::read_raw(bytes)?,
    };
    let mut raw = raw;
    match (raw.units, options.units) {
        (Some(file), Some(given)) if file != given => {
            return Err(ReadFieldError::UnitsConflict {
                file: file.name(),
                given: given.name(),
            })
        }
        (None, Some(given)) if given != Units::Mm => {
            let g = raw.grid;
            let f = given.to_mm();
            let [nx, ny, nz] = g.dims();
            raw.grid = crate::grid::Grid::new(nx, ny, nz, g.element_size() * f, g.origin() * f)
                .map_err(|source| ReadFieldError::Scaled {
                    units: given.name(),
                    source,
                })?;
            raw.units = Some(given);
        }
        _ => {}
    }
    let elements = raw.grid.element_count();
    if elements > options.max_elements {
        return Err(ReadFieldError::TooLarge {
            elements,
            max: options.max_elements,
        });
    }
    Ok(raw)
}

/// Reads and validates a field in `format`.
pub fn read_field(
    bytes: &[u8],
    format: Format,
    options: &ReadOptions,
) -> Result<OrientationField, ReadFieldError> {
    let raw = read_raw_field(bytes, format, options)?;
    OrientationField::new(
        raw.grid,
        raw.densities,
        raw.orientations,
        options.solid_threshold,
    )
    .map_err(ReadFieldError::Invalid)
}

/// Writes `field` in `format` with the default [`WriteOptions`].
pub fn write_field(field: &OrientationField, format: Format) -> Vec<u8> {
    write_field_opt(field, format, &WriteOptions::default())
}

/// Writes `field` in `format`. Every format reads back to the same field
/// bit for bit (all write doubles, ASCII as shortest round-trip decimals).
pub fn write_field_opt(
    field: &OrientationField,
    format: Format,
    options: &WriteOptions,
) -> Vec<u8> {
    match format {
        Format::Json => io::field_to_json(field).into_bytes(),
        Format::Vtk => legacy::write(field, options.vtk),
        Format::Vti => xml::write(field, options.vti),
        Format::Snapshot => snapshot::write(field),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cases;
    use proptest::prelude::*;

    #[test]
    fn units_scale_every_format_and_conflicts_are_refused() {
        let f = cases::block(3, 2, 1, 0.5, crate::Vec3::X)
            .unwrap()
            .translated_to(crate::Vec3::new(1.0, -2.0, 0.5))
            .unwrap();
        let opts = |units| ReadOptions {
            units,
            ..ReadOptions::default()
        };
        for format in [Format::Json, Format::Vtk, Format::Vti, Format::Snapshot] {
            let bytes = write_field(&f, format);
            let mm = read_field(&bytes, format, &opts(None)).unwrap();
            assert_eq!(
                mm,
                read_field(&bytes, format, &opts(Some(Units::Mm))).unwrap()
            );
            let inch = read_field(&bytes, format, &opts(Some(Units::In))).unwrap();
            assert_eq!(inch.grid().element_size(), mm.grid().element_size() * 25.4);
            assert_eq!(inch.grid().origin(), mm.grid().origin() * 25.4);
            assert_eq!(inch.densities(), mm.densities());
        }
        // A JSON field's own unit, and the flag against it.
        let text = String::from_utf8(write_field(&f, Format::Json)).unwrap();
        let keyed = text.replacen('{', r#"{"units":"m","#, 1);
        let m = read_field(keyed.as_bytes(), Format::Json, &opts(None)).unwrap();
        assert_eq!(m.grid().element_size(), f.grid().element_size() * 1000.0);
        assert_eq!(
            m,
            read_field(keyed.as_bytes(), Format::Json, &opts(Some(Units::M))).unwrap()
        );
        let e = read_field(keyed.as_bytes(), Format::Json, &opts(Some(Units::Mm))).unwrap_err();
        assert!(
            matches!(
                e,
                ReadFieldError::UnitsConflict {
                    file: "m",
                    given: "mm"
                }
            ),
            "{e}"
        );
        let bad = text.replacen('{', r#"{"units":"cm","#, 1);
        let e = read_field(bad.as_bytes(), Format::Json, &opts(None)).unwrap_err();
        assert!(e.to_string().contains("units"), "{e}");
        // Scaled out of range.
        let huge = crate::OrientationField::new(
            crate::Grid::new(1, 1, 1, 1e306, crate::Vec3::ZERO).unwrap(),
            vec![1.0],
            vec![crate::Vec3::X],
            0.5,
        )
        .unwrap();
        let e = read_field(
            &write_field(&huge, Format::Snapshot),
            Format::Snapshot,
            &opts(Some(Units::M)),
        )
        .unwrap_err();
        assert!(
            matches!(e, ReadFieldError::Scaled { units: "m", .. }),
            "{e}"
        );
    }

    #[test]
    fn extensions_pick_formats() {
        assert_eq!(Format::from_path("a/b.VTI"), Ok(Format::Vti));
        assert_eq!(Format::from_path("x.vdpg"), Ok(Format::Snapshot));
        assert!(Format::from_path("x.vtu").is_err());
        assert!(Format::from_path("noext").is_err());
    }

    fn all_options() -> Vec<WriteOptions> {
        let mut out = Vec::new();
        for vtk in [LegacyEncoding::Ascii, LegacyEncoding::Binary] {
            for vti in [
                VtiEncoding::Ascii,
                VtiEncoding::Base64,
                VtiEncoding::Base64Zlib,
            ] {
                out.push(WriteOptions { vtk, vti });
            }
        }
        out
    }

    #[test]
    fn every_format_and_encoding_round_trips_the_built_in_cases() {
        for name in ["mbb", "bench3d"] {
            let f = cases::by_name(name, 0.5).unwrap();
            for format in Format::ALL {
                for o in all_options() {
                    let b = write_field_opt(&f, format, &o);
                    let back = read_field(&b, format, &ReadOptions::default())
                        .unwrap_or_else(|e| panic!("{name} {format:?} {o:?}: {e}"));
                    assert!(back == f, "{name} {format:?} {o:?} changed the field");
                }
            }
        }
    }

    #[test]
    fn truncation_anywhere_is_an_error_not_a_panic() {
        let g = crate::Grid::new(3, 2, 2, 0.5, crate::Vec3::new(1.0, 2.0, 3.0)).unwrap();
        let f = OrientationField::new(g, vec![1.0; 12], vec![crate::Vec3::X; 12], 0.5).unwrap();
        for format in [Format::Vtk, Format::Vti, Format::Snapshot] {
            for o in all_options() {
                let b = write_field_opt(&f, format, &o);
                for cut in 0..b.len() {
                    // Cutting only trailing whitespace may leave a valid file.
                    if b[cut..].iter().all(u8::is_ascii_whitespace) {
                        continue;
                    }
                    let r = read_field(&b[..cut], format, &ReadOptions::default());
                    if let Ok(back) = r {
                        // An ASCII number cut short still parses; it must
                        // not pass for the field, though.
                        assert!(back != f, "{format:?} {o:?} cut at {cut} read as intact");
                    }
                }
            }
        }
    }

    fn field_strategy() -> impl Strategy<Value = OrientationField> {
        (
            1usize..5,
            1usize..4,
            1usize..3,
            0.01f64..100.0,
            -1e3f64..1e3,
        )
            .prop_flat_map(|(nx, ny, nz, e, o)| {
                let n = nx * ny * nz;
                (
                    Just((nx, ny, nz, e, o)),
                    proptest::collection::vec(0.5f64..=1.0, n),
                    proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0.1f64..1.0), n),
                )
            })
            .prop_map(|((nx, ny, nz, e, o), d, v)| {
                let g = crate::Grid::new(nx, ny, nz, e, crate::Vec3::new(o, -o, o * 0.5)).unwrap();
                let v = v
                    .into_iter()
                    .map(|(x, y, z)| crate::Vec3::new(x, y, z))
                    .collect();
                OrientationField::new(g, d, v, 0.5).unwrap()
            })
    }

    proptest! {
        #[test]
        fn random_fields_round_trip_in_every_format(f in field_strategy()) {
            for format in Format::ALL {
                for o in all_options() {
                    let b = write_field_opt(&f, format, &o);
                    let back = read_field(&b, format, &ReadOptions::default()).unwrap();
                    prop_assert!(back == f, "{:?} {:?}", format, o);
                }
            }
        }

        #[test]
        fn mutated_files_never_panic(
            format in 0usize..4,
            ascii in any::<bool>(),
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..4),
        ) {
            let g = crate::Grid::new(3, 2, 2, 0.5, crate::Vec3::ZERO).unwrap();
            let f = OrientationField::new(g, vec![1.0; 12], vec![crate::Vec3::Y; 12], 0.5).unwrap();
            let o = if ascii {
                WriteOptions { vtk: LegacyEncoding::Ascii, vti: VtiEncoding::Ascii }
            } else {
                WriteOptions::default()
            };
            let format = Format::ALL[format];
            let mut b = write_field_opt(&f, format, &o);
            for (i, v) in edits {
                let i = i.index(b.len());
                b[i] = v;
            }
            // Any result but a panic; an accepted file is a valid field.
            let _ = read_field(&b, format, &ReadOptions::default());
        }

        #[test]
        fn arbitrary_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..400)) {
            for format in Format::ALL {
                let _ = read_field(&b, format, &ReadOptions::default());
            }
        }
    }
}
