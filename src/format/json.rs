//! JSON interchange for orientation fields and deposition paths.
//!
//! Both formats are specified in `docs/field-format.md`. In brief, a field is
//!
//! ```json
//! {"nx": 2, "ny": 1, "nz": 1, "element_size": 4.0, "origin": [0, 0, 0],
//!  "densities": [1.0, 0.2], "orientations": [[1, 0, 0], [0, 0, 0]]}
//! ```
//!
//! where element `(ix, iy, iz)` occupies `origin + [ix, iy, iz]·e` to
//! `+ e` and is stored at flat index `ix + nx·(iy + ny·iz)`; unknown keys are
//! ignored. Paths are `{"paths": [[[x, y, z], …], …], …}` in world
//! coordinates, with any further keys as metadata.
//!
//! Parsing works on text (no file I/O here) and reports where the data is
//! wrong: a JSON syntax error with its line and column, a missing key, or a
//! value of the wrong type or length named by its position, such as
//! `orientations[17][1]`. Nothing is allocated from a declared size: arrays
//! are sized by what the text actually holds, and the grid header is checked
//! ([`Grid::new`]) before any array is compared with it. Memory use is a few
//! times the text size, as the text is first parsed into a
//! [`serde_json::Value`].
//!
//! Writing uses serde_json's shortest round-trip float formatting, and
//! parsing is exact (serde_json's `float_roundtrip` feature), so
//! [`field_from_json`]`(&`[`field_to_json`]`(f), t)` gives back `f` exactly.

use crate::field::{FieldError, OrientationField};
use crate::grid::Grid;
use crate::units::Units;
use crate::{DepositionPath, Real, Vec3};
use serde_json::{Map, Value};
use std::fmt::Write as _;
use thiserror::Error;

/// Why [`field_from_json`] refused its input.
#[derive(Debug, Error)]
pub enum FieldJsonError {
    /// The text is not JSON (or holds a number too large for an `f64`).
    #[error("field JSON is not valid JSON at line {line}, column {column}")]
    Syntax {
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// serde_json's description.
        #[source]
        source: serde_json::Error,
    },
    /// A required key is absent from the top-level object.
    #[error("field JSON has no {key:?} key")]
    MissingKey {
        /// The key.
        key: &'static str,
    },
    /// A value has the wrong JSON type (or is a number out of range).
    #[error("field JSON: {path} must be {expected}, found {found}")]
    WrongType {
        /// Where the value is, e.g. `orientations[17][1]` (`(top level)` for
        /// the document itself).
        path: String,
        /// What was expected, e.g. `a number`.
        expected: &'static str,
        /// What was found, e.g. `null`.
        found: String,
    },
    /// An array that must have a fixed length does not.
    #[error("field JSON: {path} must have {expected} entries, found {got}")]
    WrongLength {
        /// Where the array is, e.g. `origin` or `orientations[3]`.
        path: String,
        /// Entries required.
        expected: usize,
        /// Entries found.
        got: usize,
    },
    /// The data is well formed but describes an invalid grid or field.
    #[error("field JSON describes an invalid field")]
    Invalid(#[source] FieldError),
}

/// Why [`paths_from_json`] refused its input.
#[derive(Debug, Error)]
pub enum PathsJsonError {
    /// The text is not JSON (or holds a number too large for an `f64`, which
    /// is how a non-finite coordinate would have to be written).
    #[error("paths JSON is not valid JSON at line {line}, column {column}")]
    Syntax {
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// serde_json's description.
        #[source]
        source: serde_json::Error,
    },
    /// The top-level object has no `paths` key.
    #[error("paths JSON has no {key:?} key")]
    MissingKey {
        /// The key (`paths`).
        key: &'static str,
    },
    /// A value has the wrong JSON type; `null` or a string in place of a
    /// coordinate (the only ways JSON can try to carry NaN or infinity) is
    /// reported here.
    #[error("paths JSON: {path} must be {expected}, found {found}")]
    WrongType {
        /// Where the value is, e.g. `paths[2][40][2]`.
        path: String,
        /// What was expected.
        expected: &'static str,
        /// What was found.
        found: String,
    },
    /// A point does not have exactly three coordinates.
    #[error("paths JSON: {path} must have {expected} entries, found {got}")]
    WrongLength {
        /// Where the point is, e.g. `paths[2][40]`.
        path: String,
        /// Entries required (3).
        expected: usize,
        /// Entries found.
        got: usize,
    },
}

/// Shape errors shared by both parsers.
enum Shape {
    Syntax(serde_json::Error),
    Missing(&'static str),
    Type {
        path: String,
        expected: &'static str,
        found: String,
    },
    Length {
        path: String,
        expected: usize,
        got: usize,
    },
}

impl From<Shape> for FieldJsonError {
    fn from(s: Shape) -> Self {
        match s {
            Shape::Syntax(source) => Self::Syntax {
                line: source.line(),
                column: source.column(),
                source,
            },
            Shape::Missing(key) => Self::MissingKey { key },
            Shape::Type {
                path,
                expected,
                found,
            } => Self::WrongType {
                path,
                expected,
                found,
            },
            Shape::Length {
                path,
                expected,
                got,
            } => Self::WrongLength {
                path,
                expected,
                got,
            },
        }
    }
}

impl From<Shape> for PathsJsonError {
    fn from(s: Shape) -> Self {
        match s {
            Shape::Syntax(source) => Self::Syntax {
                line: source.line(),
                column: source.column(),
                source,
            },
            Shape::Missing(key) => Self::MissingKey { key },
            Shape::Type {
                path,
                expected,
                found,
            } => Self::WrongType {
                path,
                expected,
                found,
            },
            Shape::Length {
                path,
                expected,
                got,
            } => Self::WrongLength {
                path,
                expected,
                got,
            },
        }
    }
}

/// A short description of a JSON value for error messages.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("the boolean {b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => {
            let mut short: String = s.chars().take(24).collect();
            if short.len() < s.len() {
                short.push('…');
            }
            format!("the string {short:?}")
        }
        Value::Array(a) => format!("an array of {} entries", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

fn wrong(path: impl Into<String>, expected: &'static str, v: &Value) -> Shape {
    Shape::Type {
        path: path.into(),
        expected,
        found: describe(v),
    }
}

fn parse_object(text: &str) -> Result<Map<String, Value>, Shape> {
    match serde_json::from_str::<Value>(text).map_err(Shape::Syntax)? {
        Value::Object(map) => Ok(map),
        other => Err(wrong("(top level)", "an object", &other)),
    }
}

fn key<'a>(map: &'a Map<String, Value>, key: &'static str) -> Result<&'a Value, Shape> {
    map.get(key).ok_or(Shape::Missing(key))
}

fn number(v: &Value, path: impl FnOnce() -> String) -> Result<Real, Shape> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(wrong(path(), "a finite number", v)),
    }
}

fn array<'a>(v: &'a Value, path: &str) -> Result<&'a [Value], Shape> {
    v.as_array()
        .map(Vec::as_slice)
        .ok_or_else(|| wrong(path, "an array", v))
}

fn point(v: &Value, path: impl Fn() -> String) -> Result<Vec3, Shape> {
    let a = v.as_array().ok_or_else(|| wrong(path(), "an array", v))?;
    if a.len() != 3 {
        return Err(Shape::Length {
            path: path(),
            expected: 3,
            got: a.len(),
        });
    }
    let mut out = [0.0; 3];
    for (k, (o, c)) in out.iter_mut().zip(a).enumerate() {
        *o = number(c, || format!("{}[{k}]", path()))?;
    }
    Ok(Vec3::from_array(out))
}

fn count(map: &Map<String, Value>, name: &'static str) -> Result<usize, Shape> {
    let v = key(map, name)?;
    v.as_u64()
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| wrong(name, "a non-negative integer", v))
}

/// Parses and validates a field from the JSON format of the
/// [module documentation](self); an element is solid when its density is at
/// least `solid_threshold`.
pub fn field_from_json(
    text: &str,
    solid_threshold: Real,
) -> Result<OrientationField, FieldJsonError> {
    let raw = raw_field_from_json(text)?;
    OrientationField::new(raw.grid, raw.densities, raw.orientations, solid_threshold)
        .map_err(FieldJsonError::Invalid)
}

/// A field file's values as written: the grid is validated and both arrays
/// hold only finite numbers, but orientations are not yet normalised and
/// nothing else is checked (see [`field_from_json`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RawField {
    /// The validated grid.
    pub grid: Grid,
    /// The densities as written.
    pub densities: Vec<Real>,
    /// The orientations as written.
    pub orientations: Vec<Vec3>,
    /// The length unit the file declared (its lengths are already scaled
    /// to millimetres in `grid`); `None` if it declared none.
    pub units: Option<Units>,
}

/// Parses a field file without building an [`OrientationField`]: for a
/// producer that forwards the values exactly as written (the planner daemon
/// builds the field).
pub fn raw_field_from_json(text: &str) -> Result<RawField, FieldJsonError> {
    let map = parse_object(text)?;
    let (nx, ny, nz) = (count(&map, "nx")?, count(&map, "ny")?, count(&map, "nz")?);
    let element_size = number(key(&map, "element_size")?, || "element_size".into())?;
    let origin = point(key(&map, "origin")?, || "origin".into())?;
    // Lengths in another unit are scaled to millimetres here.
    let units = match map.get("units") {
        None => None,
        Some(v) => Some(
            v.as_str()
                .and_then(Units::parse)
                .ok_or_else(|| wrong("units", "\"mm\", \"m\" or \"in\"", v))?,
        ),
    };
    let scale = units.map_or(1.0, Units::to_mm);
    let (element_size, origin) = (element_size * scale, origin * scale);
    let densities = array(key(&map, "densities")?, "densities")?;
    let orientations = array(key(&map, "orientations")?, "orientations")?;
    // The header is checked before any array is compared with it.
    let grid = Grid::new(nx, ny, nz, element_size, origin)
        .map_err(|e| FieldJsonError::Invalid(e.into()))?;
    let densities = densities
        .iter()
        .enumerate()
        .map(|(i, v)| number(v, || format!("densities[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    let orientations = orientations
        .iter()
        .enumerate()
        .map(|(i, v)| point(v, || format!("orientations[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    let expected = grid.element_count();
    for (what, got) in [
        ("densities", densities.len()),
        ("orientations", orientations.len()),
    ] {
        if got != expected {
            return Err(FieldJsonError::Invalid(FieldError::LengthMismatch {
                what,
                got,
                expected,
            }));
        }
    }
    Ok(RawField {
        grid,
        densities,
        orientations,
        units,
    })
}

/// Appends `x` in serde_json's shortest round-trip form (`null` if it is not
/// finite, which a validated field never holds).
fn push_real(out: &mut String, x: Real) {
    match serde_json::Number::from_f64(x) {
        Some(n) => {
            let _ = write!(out, "{n}");
        }
        None => out.push_str("null"),
    }
}

fn push_point(out: &mut String, p: Vec3) {
    out.push('[');
    push_real(out, p.x);
    out.push(',');
    push_real(out, p.y);
    out.push(',');
    push_real(out, p.z);
    out.push(']');
}

/// Writes a field in the JSON format of the [module documentation](self):
/// one line of header, one of densities and one of orientations (the
/// normalised ones the field holds). [`field_from_json`] reads it back to an
/// identical field.
pub fn field_to_json(field: &OrientationField) -> String {
    let g = field.grid();
    let [nx, ny, nz] = g.dims();
    let n = g.element_count();
    let mut out = String::with_capacity(64 + n * 80);
    let _ = write!(
        out,
        "{{\"nx\":{nx},\"ny\":{ny},\"nz\":{nz},\"element_size\":"
    );
    push_real(&mut out, g.element_size());
    out.push_str(",\"origin\":");
    push_point(&mut out, g.origin());
    out.push_str(",\n\"densities\":[");
    for (i, &d) in field.densities().iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_real(&mut out, d);
    }
    out.push_str("],\n\"orientations\":[");
    for (i, &o) in field.orientations().iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_point(&mut out, o);
    }
    out.push_str("]}\n");
    out
}

/// Writes paths as `{"paths": [[[x, y, z], …], …], …}` (one path per line)
/// followed by the keys of `metadata`: an object's keys are appended in its
/// order (a `paths` key among them is skipped), `null` adds nothing, and any
/// other value is stored under the key `metadata`. A non-finite coordinate
/// cannot be written in JSON and comes out as `null`, which
/// [`paths_from_json`] rejects.
pub fn paths_to_json(paths: &[DepositionPath], metadata: Value) -> String {
    let points: usize = paths.iter().map(Vec::len).sum();
    let mut out = String::with_capacity(16 + points * 64);
    out.push_str("{\"paths\":[");
    for (i, path) in paths.iter().enumerate() {
        out.push_str(if i > 0 { ",\n[" } else { "\n[" });
        for (j, &p) in path.iter().enumerate() {
            if j > 0 {
                out.push(',');
            }
            push_point(&mut out, p);
        }
        out.push(']');
    }
    out.push_str(if paths.is_empty() { "]" } else { "\n]" });
    let mut push_entry = |k: &str, v: &Value| {
        let _ = write!(out, ",\n{}:{v}", Value::String(k.to_owned()));
    };
    match &metadata {
        Value::Null => {}
        Value::Object(map) => {
            for (k, v) in map.iter().filter(|(k, _)| k.as_str() != "paths") {
                push_entry(k, v);
            }
        }
        other => push_entry("metadata", other),
    }
    out.push_str("}\n");
    out
}

/// Parses the `paths` of a paths document (other keys are ignored). Every
/// point must be an array of exactly three finite numbers.
pub fn paths_from_json(text: &str) -> Result<Vec<DepositionPath>, PathsJsonError> {
    let map = parse_object(text)?;
    let paths = array(key(&map, "paths")?, "paths")?;
    let mut out = Vec::with_capacity(paths.len());
    for (i, path) in paths.iter().enumerate() {
        let points = array(path, &format!("paths[{i}]"))?;
        let path = points
            .iter()
            .enumerate()
            .map(|(j, v)| point(v, || format!("paths[{i}][{j}]")))
            .collect::<Result<Vec<_>, _>>()?;
        out.push(path);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cases;
    use rand::{Rng, SeedableRng};
    use serde_json::json;
    use std::error::Error as _;

    const SMALL: &str = r#"{"nx": 2, "ny": 1, "nz": 1, "element_size": 4.0,
        "origin": [1, -2, 0.5], "comment": "ignored", "densities": [1.0, 0.2],
        "orientations": [[2, 0, 0], [0, 0, 0]]}"#;

    fn small_with(key: &str, value: Value) -> String {
        let mut v: Value = serde_json::from_str(SMALL).unwrap();
        v[key] = value;
        v.to_string()
    }

    fn small_without(key: &str) -> String {
        let mut v: Value = serde_json::from_str(SMALL).unwrap();
        v.as_object_mut().unwrap().remove(key);
        v.to_string()
    }

    #[test]
    fn reads_the_documented_layout() {
        let f = field_from_json(SMALL, 0.5).unwrap();
        assert_eq!(f.grid().dims(), [2, 1, 1]);
        assert_eq!(f.grid().origin(), Vec3::new(1.0, -2.0, 0.5));
        assert_eq!(f.grid().element_size(), 4.0);
        assert_eq!(f.densities(), &[1.0, 0.2]);
        assert_eq!(f.orientations(), &[Vec3::X, Vec3::ZERO]);
        assert!(f.is_solid(0) && !f.is_solid(1));
        // Flat index ix + nx·(iy + ny·iz).
        let text = r#"{"nx":2,"ny":2,"nz":2,"element_size":1,"origin":[0,0,0],
            "densities":[0,0,0,0,0,0,1,0],
            "orientations":[[1,0,0],[1,0,0],[1,0,0],[1,0,0],[1,0,0],[1,0,0],[0,1,0],[1,0,0]]}"#;
        let f = field_from_json(text, 0.5).unwrap();
        assert_eq!(f.solid_count(), 1);
        assert!(f.is_solid_at(0, 1, 1));
    }

    #[test]
    fn round_trips_exactly() {
        for field in [
            cases::mbb(0.5).unwrap(),
            cases::bench3d(12, 8, 5, 0.37).unwrap(),
            field_from_json(SMALL, 0.5).unwrap(),
        ] {
            let text = field_to_json(&field);
            let back = field_from_json(&text, field.solid_threshold()).unwrap();
            assert!(back == field, "the field read back differs");
            assert!(
                field_to_json(&back) == text,
                "the text written back differs"
            );
        }
    }

    #[test]
    fn round_trips_random_values_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (nx, ny, nz) = (7, 5, 3);
        let n = nx * ny * nz;
        let grid = Grid::new(
            nx,
            ny,
            nz,
            rng.random_range(0.01..10.0),
            Vec3::new(
                rng.random_range(-1e3..1e3),
                rng.random_range(-1e-3..1e-3),
                -0.0,
            ),
        )
        .unwrap();
        let densities: Vec<Real> = (0..n).map(|_| rng.random::<Real>()).collect();
        let orientations: Vec<Vec3> = (0..n)
            .map(|_| Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5)
            .collect();
        let field = OrientationField::new(grid, densities, orientations, 0.3).unwrap();
        let back = field_from_json(&field_to_json(&field), 0.3).unwrap();
        assert_eq!(back.grid(), field.grid());
        assert_eq!(back.grid().origin().z.to_bits(), (-0.0f64).to_bits());
        for (a, b) in back.densities().iter().zip(field.densities()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        for (a, b) in back.orientations().iter().zip(field.orientations()) {
            assert_eq!(
                a.to_array().map(f64::to_bits),
                b.to_array().map(f64::to_bits)
            );
        }
    }

    #[test]
    fn syntax_errors_carry_line_and_column() {
        let e = field_from_json("{\"nx\": 2,\n  \"ny\": }", 0.5).unwrap_err();
        match &e {
            FieldJsonError::Syntax { line, column, .. } => assert_eq!((*line, *column), (2, 9)),
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().contains("line 2, column 9"), "{e}");
        assert!(e.source().is_some());
        // NaN is not JSON, and a number too large for f64 is refused.
        assert!(matches!(
            field_from_json(&SMALL.replace("4.0", "NaN"), 0.5),
            Err(FieldJsonError::Syntax { .. })
        ));
        assert!(matches!(
            field_from_json(&SMALL.replace("4.0", "1e999"), 0.5),
            Err(FieldJsonError::Syntax { line: 1, .. })
        ));
        assert!(matches!(
            field_from_json("", 0.5),
            Err(FieldJsonError::Syntax { .. })
        ));
    }

    #[test]
    fn missing_keys_are_named() {
        for k in [
            "nx",
            "ny",
            "nz",
            "element_size",
            "origin",
            "densities",
            "orientations",
        ] {
            match field_from_json(&small_without(k), 0.5) {
                Err(FieldJsonError::MissingKey { key }) => assert_eq!(key, k),
                other => panic!("{k}: {other:?}"),
            }
        }
    }

    fn wrong_type(text: &str) -> (String, String) {
        match field_from_json(text, 0.5) {
            Err(FieldJsonError::WrongType { path, found, .. }) => (path, found),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn wrong_types_are_located() {
        assert_eq!(wrong_type("[1, 2]").0, "(top level)");
        assert_eq!(wrong_type(&small_with("nx", json!(2.5))).0, "nx");
        assert_eq!(wrong_type(&small_with("ny", json!(-1))).0, "ny");
        assert_eq!(wrong_type(&small_with("nz", json!("1"))).0, "nz");
        assert_eq!(
            wrong_type(&small_with("element_size", json!(null))),
            ("element_size".into(), "null".into())
        );
        assert_eq!(
            wrong_type(&small_with("origin", json!([0, "x", 0]))).0,
            "origin[1]"
        );
        assert_eq!(
            wrong_type(&small_with("densities", json!({}))).0,
            "densities"
        );
        assert_eq!(
            wrong_type(&small_with("densities", json!([1.0, null]))),
            ("densities[1]".into(), "null".into())
        );
        assert_eq!(
            wrong_type(&small_with("orientations", json!([[1, 0, 0], 7]))).0,
            "orientations[1]"
        );
        let (path, found) = wrong_type(&small_with(
            "orientations",
            json!([[1, 0, 0], [0, "NaN", 0]]),
        ));
        assert_eq!(path, "orientations[1][1]");
        assert_eq!(found, "the string \"NaN\"");
        let e = field_from_json(
            &small_with("orientations", json!([[1, 0, 0], [0, 0, null]])),
            0.5,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "field JSON: orientations[1][2] must be a finite number, found null"
        );
    }

    #[test]
    fn wrong_lengths_are_located() {
        match field_from_json(&small_with("origin", json!([0, 0])), 0.5) {
            Err(FieldJsonError::WrongLength {
                path,
                expected: 3,
                got: 2,
            }) => assert_eq!(path, "origin"),
            other => panic!("{other:?}"),
        }
        match field_from_json(
            &small_with("orientations", json!([[1, 0, 0], [0, 0, 0, 1]])),
            0.5,
        ) {
            Err(FieldJsonError::WrongLength { path, got: 4, .. }) => {
                assert_eq!(path, "orientations[1]")
            }
            other => panic!("{other:?}"),
        }
    }

    fn invalid(text: &str) -> FieldError {
        match field_from_json(text, 0.5) {
            Err(e @ FieldJsonError::Invalid(_)) => {
                let source = e.source().and_then(|s| s.downcast_ref::<FieldError>());
                source.expect("FieldError kept as source").clone()
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn validation_errors_are_kept_as_source() {
        assert!(matches!(
            invalid(&small_with("densities", json!([1.0]))),
            FieldError::LengthMismatch {
                what: "densities",
                got: 1,
                expected: 2
            }
        ));
        assert!(matches!(
            invalid(&small_with("densities", json!([1.0, 1.5]))),
            FieldError::DensityOutOfRange { index: 1, .. }
        ));
        assert!(matches!(
            invalid(&small_with("orientations", json!([[0, 0, 0], [0, 0, 0]]))),
            FieldError::ZeroOrientation { index: 0, .. }
        ));
        assert!(matches!(
            invalid(&small_with("nx", json!(0))),
            FieldError::Grid(crate::GridError::ZeroDimension { axis: "nx" })
        ));
        assert!(matches!(
            invalid(&small_with("element_size", json!(-1))),
            FieldError::Grid(crate::GridError::BadElementSize(_))
        ));
        assert!(matches!(
            field_from_json(SMALL, 0.0),
            Err(FieldJsonError::Invalid(FieldError::BadThreshold(_)))
        ));
    }

    #[test]
    fn huge_headers_allocate_nothing() {
        // 2^62 elements would be an absurd allocation if trusted.
        let big = 1u64 << 21;
        let mut v: Value = serde_json::from_str(SMALL).unwrap();
        for k in ["nx", "ny", "nz"] {
            v[k] = json!(big);
        }
        assert!(matches!(
            invalid(&v.to_string()),
            FieldError::Grid(crate::GridError::TooManyElements { .. })
        ));
        // Within the grid limit but not matching the arrays: a length error,
        // with nothing sized by the header.
        v["nx"] = json!(1u64 << 29);
        v["ny"] = json!(1);
        v["nz"] = json!(1);
        assert!(matches!(
            invalid(&v.to_string()),
            FieldError::LengthMismatch { got: 2, .. }
        ));
        assert!(matches!(
            field_from_json(&small_with("nx", json!(u64::MAX)), 0.5),
            Err(FieldJsonError::Invalid(_))
        ));
    }

    /// The ```json blocks of docs/field-format.md, in order.
    fn doc_examples() -> Vec<&'static str> {
        let doc = include_str!("../../docs/field-format.md");
        doc.split("```json\n")
            .skip(1)
            .filter_map(|b| b.split("```").next())
            .collect()
    }

    #[test]
    fn documented_examples_parse() {
        let examples = doc_examples();
        assert_eq!(examples.len(), 2);
        let f = field_from_json(examples[0], 0.5).unwrap();
        assert_eq!(f.grid().dims(), [2, 1, 1]);
        assert_eq!(f.solid_count(), 1);
        let paths = paths_from_json(examples[1]).unwrap();
        assert_eq!(paths.len(), 2);
        assert_eq!(paths[0][2], Vec3::new(20.0, 1.5, 0.3));
    }

    #[test]
    fn paths_round_trip_with_metadata() {
        let paths = vec![
            vec![Vec3::new(0.1, 0.2, 0.3), Vec3::new(-1e-300, 5e300, -0.0)],
            vec![],
            vec![Vec3::new(1.0 / 3.0, 2.0, 3.0)],
        ];
        let text = paths_to_json(&paths, json!({"d_sep": 0.7, "case": "mbb", "paths": 1}));
        let back = paths_from_json(&text).unwrap();
        assert_eq!(back, paths);
        assert_eq!(back[0][1].z.to_bits(), (-0.0f64).to_bits());
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["d_sep"], json!(0.7));
        assert_eq!(v["case"], json!("mbb"));
        assert!(v["paths"].is_array());
        assert!(text.starts_with("{\"paths\":"));
        // Non-object metadata goes under "metadata"; null adds nothing.
        let v: Value = serde_json::from_str(&paths_to_json(&paths, json!([1, 2]))).unwrap();
        assert_eq!(v["metadata"], json!([1, 2]));
        let v: Value = serde_json::from_str(&paths_to_json(&[], Value::Null)).unwrap();
        assert_eq!(v, json!({"paths": []}));
    }

    #[test]
    fn paths_errors_are_located() {
        let e = paths_from_json(r#"{"paths": [[[0,0,0]], [[1,2,3],[4,5]]]}"#).unwrap_err();
        match e {
            PathsJsonError::WrongLength {
                path,
                expected: 3,
                got: 2,
            } => assert_eq!(path, "paths[1][1]"),
            other => panic!("{other:?}"),
        }
        let e = paths_from_json(r#"{"paths": [[[0,0,0],[1,null,3]]]}"#).unwrap_err();
        assert_eq!(
            e.to_string(),
            "paths JSON: paths[0][1][1] must be a finite number, found null"
        );
        // What a writer gives for NaN is refused on the way back.
        let text = paths_to_json(&[vec![Vec3::new(0.0, Real::NAN, 0.0)]], Value::Null);
        assert!(matches!(
            paths_from_json(&text),
            Err(PathsJsonError::WrongType { ref path, .. }) if path == "paths[0][0][1]"
        ));
        assert!(matches!(
            paths_from_json(r#"{"paths": [[[0, 0, 1e999]]]}"#),
            Err(PathsJsonError::Syntax { line: 1, .. })
        ));
        assert!(matches!(
            paths_from_json(r#"{"path": []}"#),
            Err(PathsJsonError::MissingKey { key: "paths" })
        ));
        assert!(matches!(
            paths_from_json(r#"{"paths": {}}"#),
            Err(PathsJsonError::WrongType { ref path, .. }) if path == "paths"
        ));
        assert!(matches!(
            paths_from_json(r#"{"paths": [7]}"#),
            Err(PathsJsonError::WrongType { ref path, .. }) if path == "paths[0]"
        ));
        assert!(matches!(
            paths_from_json("[]"),
            Err(PathsJsonError::WrongType { ref path, .. }) if path == "(top level)"
        ));
        assert!(matches!(
            paths_from_json("{\"paths\": [\n[[0,0,0]],\n x]}"),
            Err(PathsJsonError::Syntax { line: 3, .. })
        ));
    }
}
