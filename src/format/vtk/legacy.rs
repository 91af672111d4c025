//! Fields in the legacy VTK format (`.vtk`): `STRUCTURED_POINTS` and
//! uniform `RECTILINEAR_GRID` datasets, ASCII or BINARY (big-endian), as
//! ParaView, VTK's `vtkDataSetWriter`, meshio and pyvista write them.
//!
//! The reader takes `DIMENSIONS` (point counts), `ORIGIN`, `SPACING` (or its
//! old name `ASPECT_RATIO`) or `X/Y/Z_COORDINATES`, and the `CELL_DATA` and
//! `POINT_DATA` attributes `SCALARS` (with or without `LOOKUP_TABLE`),
//! `VECTORS`, `NORMALS`, `TENSORS`, `TEXTURE_COORDINATES`, `COLOR_SCALARS`
//! and `FIELD` arrays; `METADATA` blocks and dataset-level `FIELD` data are
//! skipped. Array names have `%20`-style escapes decoded. Sizes are checked
//! against the bytes actually left in the file before anything is allocated.

use super::image::{DataArray, Image, Ty};
use crate::field::OrientationField;
use crate::Real;
use std::fmt::Write as _;
use thiserror::Error;

/// Where in a legacy file something went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// 1-based line (for binary data: the line the data starts on).
    pub line: usize,
    /// Byte offset from the start of the file.
    pub offset: usize,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {} (byte {})", self.line, self.offset)
    }
}

/// Why a legacy VTK file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LegacyVtkError {
    /// The first line is not `# vtk DataFile Version …`.
    #[error("not a legacy VTK file: the first line must start with \"# vtk DataFile\"")]
    NotVtk,
    /// The third line is neither `ASCII` nor `BINARY`.
    #[error("legacy VTK at {at}: expected ASCII or BINARY, found {found:?}")]
    BadEncoding {
        /// Where.
        at: Location,
        /// What was there.
        found: String,
    },
    /// A dataset other than structured points or a rectilinear grid.
    #[error(
        "legacy VTK at {at}: dataset {found:?} is not supported \
         (only STRUCTURED_POINTS and RECTILINEAR_GRID)"
    )]
    UnsupportedDataset {
        /// Where.
        at: Location,
        /// The dataset type.
        found: String,
    },
    /// A keyword that has no place here.
    #[error("legacy VTK at {at}: unexpected {found:?}{context}")]
    Unexpected {
        /// Where.
        at: Location,
        /// The keyword or line found.
        found: String,
        /// What was expected instead (may be empty).
        context: String,
    },
    /// A header line has missing or malformed fields.
    #[error("legacy VTK at {at}: malformed {keyword} line {line:?}")]
    Malformed {
        /// Where.
        at: Location,
        /// The section keyword.
        keyword: String,
        /// The whole line.
        line: String,
    },
    /// An unknown or unsupported data type name.
    #[error("legacy VTK at {at}: unsupported data type {found:?}")]
    DataType {
        /// Where.
        at: Location,
        /// The type name.
        found: String,
    },
    /// The file ends inside a header or an array.
    #[error("legacy VTK: file ends at {at} while reading {what}")]
    Truncated {
        /// Where.
        at: Location,
        /// What was being read.
        what: String,
    },
    /// An ASCII value is not a number.
    #[error("legacy VTK at {at}: array {array:?} value {index} is not a number: {found:?}")]
    BadNumber {
        /// Where.
        at: Location,
        /// Array name.
        array: String,
        /// Index of the value.
        index: usize,
        /// The token.
        found: String,
    },
    /// A header number that a count or size must be is not one.
    #[error("legacy VTK at {at}: {what} is {found:?}, not a valid number")]
    BadHeaderNumber {
        /// Where.
        at: Location,
        /// What it is (e.g. `DIMENSIONS`).
        what: &'static str,
        /// The token.
        found: String,
    },
    /// `CELL_DATA`/`POINT_DATA` count disagrees with `DIMENSIONS`, or a
    /// section is missing.
    #[error("legacy VTK at {at}: {message}")]
    Inconsistent {
        /// Where.
        at: Location,
        /// What disagrees.
        message: String,
    },
}

struct Parser<'a> {
    b: &'a [u8],
    pos: usize,
    binary: bool,
}

impl<'a> Parser<'a> {
    fn at(&self, offset: usize) -> Location {
        let offset = offset.min(self.b.len());
        Location {
            line: 1 + self.b[..offset].iter().filter(|&&c| c == b'\n').count(),
            offset,
        }
    }

    fn here(&self) -> Location {
        self.at(self.pos)
    }

    /// The next line (without `\r\n`), lossily decoded; `None` at the end.
    fn line(&mut self) -> Option<(usize, String)> {
        if self.pos >= self.b.len() {
            return None;
        }
        let start = self.pos;
        let end = self.b[start..]
            .iter()
            .position(|&c| c == b'\n')
            .map_or(self.b.len(), |p| start + p);
        self.pos = (end + 1).min(self.b.len());
        let text = String::from_utf8_lossy(&self.b[start..end]);
        Some((start, text.trim_end_matches('\r').to_owned()))
    }

    /// The next line with something on it, trimmed.
    fn content_line(&mut self) -> Option<(usize, String)> {
        loop {
            let (start, l) = self.line()?;
            let t = l.trim();
            if !t.is_empty() {
                return Some((start, t.to_owned()));
            }
        }
    }

    /// Like [`content_line`](Self::content_line) but does not consume it.
    fn peek_content_line(&mut self) -> Option<(usize, String)> {
        let save = self.pos;
        let out = self.content_line();
        self.pos = save;
        out
    }

    /// Reads `count` values of type `ty` for array `name`.
    fn values(&mut self, count: usize, ty: Ty, name: &str) -> Result<Vec<Real>, LegacyVtkError> {
        let left = self.b.len() - self.pos;
        if self.binary {
            let need = count.checked_mul(ty.size()).filter(|&n| n <= left);
            let Some(need) = need else {
                return Err(LegacyVtkError::Truncated {
                    at: self.at(self.b.len()),
                    what: format!(
                        "array {name:?}: {count} binary values of {} bytes need more than the \
                         {left} bytes left",
                        ty.size()
                    ),
                });
            };
            let out = self.b[self.pos..self.pos + need]
                .chunks_exact(ty.size())
                .map(|c| ty.decode(c, true))
                .collect();
            self.pos += need;
            return Ok(out);
        }
        // Each ASCII value takes at least two bytes (digit and separator),
        // so the file length caps the allocation.
        let mut out = Vec::with_capacity(count.min(left / 2 + 1));
        for index in 0..count {
            while self.pos < self.b.len() && self.b[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            let start = self.pos;
            while self.pos < self.b.len() && !self.b[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            if start == self.pos {
                return Err(LegacyVtkError::Truncated {
                    at: self.here(),
                    what: format!("array {name:?}: value {index} of {count}"),
                });
            }
            let tok = String::from_utf8_lossy(&self.b[start..self.pos]);
            match tok.parse::<Real>() {
                Ok(v) => out.push(v),
                Err(_) => {
                    return Err(LegacyVtkError::BadNumber {
                        at: self.at(start),
                        array: name.to_owned(),
                        index,
                        found: tok.into_owned(),
                    })
                }
            }
        }
        Ok(out)
    }
}

fn decode_name(raw: &str) -> String {
    // VTK writes spaces and other specials in names as %XX.
    let b = raw.as_bytes();
    let hex = |c: u8| (c as char).to_digit(16);
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn number<T: std::str::FromStr>(
    p: &Parser,
    start: usize,
    what: &'static str,
    tok: &str,
) -> Result<T, LegacyVtkError> {
    tok.parse().map_err(|_| LegacyVtkError::BadHeaderNumber {
        at: p.at(start),
        what,
        found: tok.to_owned(),
    })
}

fn triple<T: std::str::FromStr + Copy + Default>(
    p: &Parser,
    start: usize,
    line: &str,
    what: &'static str,
) -> Result<[T; 3], LegacyVtkError> {
    let toks: Vec<&str> = line.split_whitespace().collect();
    if toks.len() != 4 {
        return Err(LegacyVtkError::Malformed {
            at: p.at(start),
            keyword: what.to_owned(),
            line: line.to_owned(),
        });
    }
    let mut out = [T::default(); 3];
    for a in 0..3 {
        out[a] = number(p, start, what, toks[a + 1])?;
    }
    Ok(out)
}

fn data_type(p: &Parser, start: usize, name: &str) -> Result<Ty, LegacyVtkError> {
    Ty::parse_legacy(name).ok_or_else(|| LegacyVtkError::DataType {
        at: p.at(start),
        found: name.to_owned(),
    })
}

/// Skips a `METADATA` block: lines up to the next blank one, which is how
/// VTK's own reader delimits it.
fn skip_metadata(p: &mut Parser) {
    while let Some((_, l)) = p.line() {
        if l.trim().is_empty() {
            break;
        }
    }
}

fn malformed(p: &Parser, start: usize, keyword: &str, line: &str) -> LegacyVtkError {
    LegacyVtkError::Malformed {
        at: p.at(start),
        keyword: keyword.to_owned(),
        line: line.to_owned(),
    }
}

/// Reads a `FIELD name n` block's arrays (the `FIELD` line already read).
fn field_arrays(
    p: &mut Parser,
    start: usize,
    line: &str,
    tuples_expected: Option<usize>,
) -> Result<Vec<DataArray>, LegacyVtkError> {
    let toks: Vec<&str> = line.split_whitespace().collect();
    if toks.len() != 3 {
        return Err(malformed(p, start, "FIELD", line));
    }
    let n: usize = number(p, start, "FIELD array count", toks[2])?;
    let mut out = Vec::new();
    for _ in 0..n {
        let Some((s, l)) = p.content_line() else {
            return Err(LegacyVtkError::Truncated {
                at: p.here(),
                what: "a FIELD array header".into(),
            });
        };
        if l.trim() == "NULL_ARRAY" {
            continue;
        }
        if l.starts_with("METADATA") {
            skip_metadata(p);
            continue;
        }
        let t: Vec<&str> = l.split_whitespace().collect();
        if t.len() != 4 {
            return Err(malformed(p, s, "FIELD array", &l));
        }
        let name = decode_name(t[0]);
        let comps: usize = number(p, s, "FIELD array components", t[1])?;
        let tuples: usize = number(p, s, "FIELD array tuples", t[2])?;
        let ty = data_type(p, s, t[3])?;
        if let Some(e) = tuples_expected {
            if tuples != e {
                return Err(LegacyVtkError::Inconsistent {
                    at: p.at(s),
                    message: format!("FIELD array {name:?} has {tuples} tuples, expected {e}"),
                });
            }
        }
        let count = comps.saturating_mul(tuples);
        let values = p.values(count, ty, &name)?;
        out.push(DataArray {
            name,
            components: comps,
            values,
        });
    }
    Ok(out)
}

/// Parses a legacy VTK file into an [`Image`].
pub fn read(bytes: &[u8]) -> Result<Image, LegacyVtkError> {
    let mut p = Parser {
        b: bytes,
        pos: 0,
        binary: false,
    };
    match p.line() {
        Some((_, l))
            if l.trim_start()
                .to_ascii_lowercase()
                .starts_with("# vtk datafile") => {}
        _ => return Err(LegacyVtkError::NotVtk),
    }
    let truncated = |p: &Parser, what: &str| LegacyVtkError::Truncated {
        at: p.here(),
        what: what.to_owned(),
    };
    p.line().ok_or_else(|| truncated(&p, "the title line"))?;
    let (s, enc) = p.line().ok_or_else(|| truncated(&p, "ASCII/BINARY"))?;
    p.binary = match enc.trim().to_ascii_uppercase().as_str() {
        "ASCII" => false,
        "BINARY" => true,
        other => {
            return Err(LegacyVtkError::BadEncoding {
                at: p.at(s),
                found: other.to_owned(),
            })
        }
    };
    let (s, ds) = p
        .content_line()
        .ok_or_else(|| truncated(&p, "the DATASET line"))?;
    let t: Vec<&str> = ds.split_whitespace().collect();
    if t.len() != 2 || !t[0].eq_ignore_ascii_case("DATASET") {
        return Err(LegacyVtkError::Unexpected {
            at: p.at(s),
            found: ds.clone(),
            context: ", expected DATASET".into(),
        });
    }
    let rectilinear = match t[1].to_ascii_uppercase().as_str() {
        "STRUCTURED_POINTS" => false,
        "RECTILINEAR_GRID" => true,
        other => {
            return Err(LegacyVtkError::UnsupportedDataset {
                at: p.at(s),
                found: other.to_owned(),
            })
        }
    };
    let mut image = Image {
        spacing: [1.0; 3],
        ..Default::default()
    };
    let mut dims: Option<[usize; 3]> = None;
    let mut have_coords = [false; 3];
    // Which attribute section we are in: Some(true) cells, Some(false) points.
    let mut section: Option<(bool, usize)> = None;
    while let Some((s, l)) = p.content_line() {
        let t: Vec<&str> = l.split_whitespace().collect();
        let kw = t[0].to_ascii_uppercase();
        match kw.as_str() {
            "DIMENSIONS" if section.is_none() => {
                dims = Some(triple(&p, s, &l, "DIMENSIONS")?);
                image.point_dims = dims.unwrap_or_default();
            }
            "ORIGIN" if section.is_none() && !rectilinear => {
                image.origin = triple(&p, s, &l, "ORIGIN")?;
            }
            "SPACING" | "ASPECT_RATIO" if section.is_none() && !rectilinear => {
                image.spacing = triple(&p, s, &l, "SPACING")?;
            }
            "X_COORDINATES" | "Y_COORDINATES" | "Z_COORDINATES"
                if section.is_none() && rectilinear =>
            {
                let axis = (kw.as_bytes()[0] - b'X') as usize;
                let Some(d) = dims else {
                    return Err(LegacyVtkError::Inconsistent {
                        at: p.at(s),
                        message: format!("{kw} before DIMENSIONS"),
                    });
                };
                if t.len() != 3 {
                    return Err(malformed(&p, s, &kw, &l));
                }
                let n: usize = number(&p, s, "coordinate count", t[1])?;
                if n != d[axis] {
                    return Err(LegacyVtkError::Inconsistent {
                        at: p.at(s),
                        message: format!("{kw} has {n} values but DIMENSIONS says {}", d[axis]),
                    });
                }
                let ty = data_type(&p, s, t[2])?;
                let coords = p.values(n, ty, &kw)?;
                // vdpg's grid is uniform: uneven coordinates are refused
                // here, with the first one off the even spacing.
                let (o, e) = super::image::uniform_axis(axis, &coords).map_err(|err| {
                    LegacyVtkError::Inconsistent {
                        at: p.at(s),
                        message: err.to_string(),
                    }
                })?;
                image.origin[axis] = o;
                image.spacing[axis] = e;
                have_coords[axis] = true;
            }
            "METADATA" => skip_metadata(&mut p),
            "FIELD" if section.is_none() => {
                // Dataset-level field data (time values and the like).
                field_arrays(&mut p, s, &l, None)?;
            }
            "CELL_DATA" | "POINT_DATA" => {
                let Some(d) = dims else {
                    return Err(LegacyVtkError::Inconsistent {
                        at: p.at(s),
                        message: format!("{kw} before DIMENSIONS"),
                    });
                };
                if t.len() != 2 {
                    return Err(malformed(&p, s, &kw, &l));
                }
                let n: usize = number(&p, s, "attribute count", t[1])?;
                let cells = kw == "CELL_DATA";
                let expected = if cells {
                    image.cell_count()
                } else {
                    d[0].checked_mul(d[1]).and_then(|x| x.checked_mul(d[2]))
                };
                if Some(n) != expected {
                    return Err(LegacyVtkError::Inconsistent {
                        at: p.at(s),
                        message: format!(
                            "{kw} {n}, but DIMENSIONS {} {} {} give {} {}",
                            d[0],
                            d[1],
                            d[2],
                            expected.map_or("too many".into(), |e| e.to_string()),
                            if cells { "cells" } else { "points" }
                        ),
                    });
                }
                section = Some((cells, n));
            }
            "SCALARS"
            | "VECTORS"
            | "NORMALS"
            | "TENSORS"
            | "TEXTURE_COORDINATES"
            | "COLOR_SCALARS"
            | "FIELD"
            | "LOOKUP_TABLE" => {
                let Some((cells, n)) = section else {
                    return Err(LegacyVtkError::Unexpected {
                        at: p.at(s),
                        found: kw,
                        context: " before CELL_DATA or POINT_DATA".into(),
                    });
                };
                let arrays = match kw.as_str() {
                    "FIELD" => field_arrays(&mut p, s, &l, Some(n))?,
                    "LOOKUP_TABLE" => {
                        // A colour table: `LOOKUP_TABLE name size`, RGBA.
                        if t.len() != 3 {
                            return Err(malformed(&p, s, &kw, &l));
                        }
                        let size: usize = number(&p, s, "LOOKUP_TABLE size", t[2])?;
                        let ty = if p.binary { Ty::U8 } else { Ty::F64 };
                        p.values(size.saturating_mul(4), ty, "LOOKUP_TABLE")?;
                        vec![]
                    }
                    _ => {
                        let (comps, ty) = match kw.as_str() {
                            "SCALARS" => {
                                if !(3..=4).contains(&t.len()) {
                                    return Err(malformed(&p, s, &kw, &l));
                                }
                                let c: usize = match t.get(3) {
                                    Some(c) => number(&p, s, "SCALARS components", c)?,
                                    None => 1,
                                };
                                (c, data_type(&p, s, t[2])?)
                            }
                            "TEXTURE_COORDINATES" => {
                                if t.len() != 4 {
                                    return Err(malformed(&p, s, &kw, &l));
                                }
                                let c: usize = number(&p, s, "texture dimension", t[2])?;
                                (c, data_type(&p, s, t[3])?)
                            }
                            "COLOR_SCALARS" => {
                                if t.len() != 3 {
                                    return Err(malformed(&p, s, &kw, &l));
                                }
                                let c: usize = number(&p, s, "COLOR_SCALARS components", t[2])?;
                                (c, if p.binary { Ty::U8 } else { Ty::F64 })
                            }
                            _ => {
                                if t.len() != 3 {
                                    return Err(malformed(&p, s, &kw, &l));
                                }
                                let c = if kw == "TENSORS" { 9 } else { 3 };
                                (c, data_type(&p, s, t[2])?)
                            }
                        };
                        let name = decode_name(t[1]);
                        if kw == "SCALARS" {
                            if let Some((_, next)) = p.peek_content_line() {
                                if next.to_ascii_uppercase().starts_with("LOOKUP_TABLE") {
                                    p.content_line();
                                }
                            }
                        }
                        let count = comps.saturating_mul(n);
                        let values = p.values(count, ty, &name)?;
                        vec![DataArray {
                            name,
                            components: comps,
                            values,
                        }]
                    }
                };
                for a in arrays {
                    if cells {
                        image.cell_arrays.push(a);
                    } else {
                        image.point_arrays.push(a.name);
                    }
                }
            }
            _ => {
                return Err(LegacyVtkError::Unexpected {
                    at: p.at(s),
                    found: t[0].to_owned(),
                    context: String::new(),
                })
            }
        }
    }
    if dims.is_none() {
        return Err(LegacyVtkError::Inconsistent {
            at: p.here(),
            message: "no DIMENSIONS".into(),
        });
    }
    if rectilinear {
        if let Some(a) = (0..3).find(|&a| !have_coords[a]) {
            return Err(LegacyVtkError::Inconsistent {
                at: p.here(),
                message: format!("no {}_COORDINATES", ['X', 'Y', 'Z'][a]),
            });
        }
    }
    Ok(image)
}

/// Legacy VTK encodings [`write()`] can produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegacyEncoding {
    /// Text, shortest round-trip decimals: readable and exact.
    Ascii,
    /// Big-endian `double`s: exact and about a third of the ASCII size.
    #[default]
    Binary,
}

/// Writes `field` as legacy VTK `STRUCTURED_POINTS` with cell data
/// `density` (SCALARS) and `orientation` (VECTORS), doubles; reading it back
/// gives the same field bit for bit.
pub fn write(field: &OrientationField, encoding: LegacyEncoding) -> Vec<u8> {
    let g = field.grid();
    let [nx, ny, nz] = g.dims();
    let o = g.origin();
    let e = g.element_size();
    let n = g.element_count();
    let mut head = String::new();
    let _ = write!(
        head,
        "# vtk DataFile Version 3.0\nvdpg orientation field\n{}\nDATASET STRUCTURED_POINTS\n\
         DIMENSIONS {} {} {}\nORIGIN {} {} {}\nSPACING {e} {e} {e}\nCELL_DATA {n}\n\
         SCALARS density double 1\nLOOKUP_TABLE default\n",
        if encoding == LegacyEncoding::Binary {
            "BINARY"
        } else {
            "ASCII"
        },
        nx + 1,
        ny + 1,
        nz + 1,
        o.x,
        o.y,
        o.z
    );
    let mut out = head.into_bytes();
    match encoding {
        LegacyEncoding::Binary => {
            out.reserve(n * 32 + 64);
            for &d in field.densities() {
                out.extend_from_slice(&d.to_be_bytes());
            }
            out.extend_from_slice(b"\nVECTORS orientation double\n");
            for v in field.orientations() {
                for c in v.to_array() {
                    out.extend_from_slice(&c.to_be_bytes());
                }
            }
            out.push(b'\n');
        }
        LegacyEncoding::Ascii => {
            let mut s = String::with_capacity(n * 64);
            for &d in field.densities() {
                let _ = writeln!(s, "{d}");
            }
            s.push_str("VECTORS orientation double\n");
            for v in field.orientations() {
                let _ = writeln!(s, "{} {} {}", v.x, v.y, v.z);
            }
            out.extend_from_slice(s.as_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vtk::image::ArrayNames;

    const ASCII: &str = "# vtk DataFile Version 5.1\nmade by hand\nASCII\n\
        DATASET STRUCTURED_POINTS\nDIMENSIONS 3 2 2\nSPACING 2 2 2\nORIGIN 1 0 -1\n\
        CELL_DATA 2\nFIELD FieldData 1\nxPhys 1 2 double\n1 0.75\n\
        METADATA\nINFORMATION 0\n\n\
        VECTORS fiber%20dir float\n1 0 0\n0 3 0\n";

    #[test]
    fn reads_ascii_with_field_data_metadata_and_escaped_names() {
        let im = read(ASCII.as_bytes()).unwrap();
        assert_eq!(im.point_dims, [3, 2, 2]);
        assert_eq!(im.origin, [1.0, 0.0, -1.0]);
        assert_eq!(im.cell_arrays[1].name, "fiber dir");
        let raw = im.to_raw_field(&ArrayNames::default()).unwrap();
        assert_eq!(raw.grid.dims(), [2, 1, 1]);
        assert_eq!(raw.densities, [1.0, 0.75]);
    }

    #[test]
    fn malformed_inputs_give_located_errors() {
        let cases: Vec<(String, &str)> = vec![
            (ASCII.replace("CELL_DATA 2", "CELL_DATA 3"), "CELL_DATA 3"),
            (ASCII.replace("0 3 0\n", "0 3\n"), "ends"),
            (ASCII.replace("0.75", "zz"), "value 1 is not a number"),
            (ASCII.replace("ASCII", "UTF8"), "ASCII or BINARY"),
            (
                ASCII.replace("STRUCTURED_POINTS", "POLYDATA"),
                "not supported",
            ),
            (ASCII.replace("double\n1", "quad\n1"), "data type"),
            (
                ASCII.replace("DIMENSIONS 3 2 2", "DIMENSIONS 3 2"),
                "malformed DIMENSIONS",
            ),
            (
                ASCII.replace("DIMENSIONS 3 2 2", "DIMENSIONS 3 -2 2"),
                "not a valid number",
            ),
            ("hello".into(), "not a legacy VTK"),
        ];
        for (text, want) in cases {
            let e = read(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(want), "{want:?} not in {e:?}");
        }
        let e = read(ASCII.replace("0.75", "zz").as_bytes()).unwrap_err();
        assert!(matches!(e, LegacyVtkError::BadNumber { at, .. } if at.line == 11));
    }

    #[test]
    fn binary_sizes_are_checked_against_the_file() {
        let head = "# vtk DataFile Version 3.0\nx\nBINARY\nDATASET STRUCTURED_POINTS\n\
            DIMENSIONS 1001 1001 1001\nCELL_DATA 1000000000\nSCALARS density double\n\
            LOOKUP_TABLE default\n";
        let mut b = head.as_bytes().to_vec();
        b.extend_from_slice(&[0; 64]);
        let e = read(&b).unwrap_err();
        assert!(matches!(e, LegacyVtkError::Truncated { .. }), "{e}");
    }

    #[test]
    fn rectilinear_grid_must_be_uniform() {
        let text = "# vtk DataFile Version 3.0\nx\nASCII\nDATASET RECTILINEAR_GRID\n\
            DIMENSIONS 3 2 1\nX_COORDINATES 3 float\n0 0.5 1\nY_COORDINATES 2 double\n2 2.5\n\
            Z_COORDINATES 1 float\n0\nCELL_DATA 2\nSCALARS rho float 1\nLOOKUP_TABLE t\n1 1\n\
            VECTORS v double\n1 0 0 1 0 0\n";
        let raw = read(text.as_bytes())
            .unwrap()
            .to_raw_field(&ArrayNames::default())
            .unwrap();
        assert_eq!(raw.grid.element_size(), 0.5);
        assert_eq!(raw.grid.origin().y, 2.0);
        let bad = text.replace("0 0.5 1", "0 0.4 1");
        let e = read(bad.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("x coordinate 1"), "{e}");
    }
}
