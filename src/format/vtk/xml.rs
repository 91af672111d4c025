//! Fields as VTK XML ImageData (`.vti`), as ParaView, VTK's
//! `vtkXMLImageDataWriter`, pyvista and meshio write them.
//!
//! The reader takes `WholeExtent`, `Origin`, `Spacing` (and an identity
//! `Direction`), one `Piece`, and `CellData` `DataArray`s of any numeric
//! type (`Int8` … `UInt64`, `Float32`, `Float64`) in every encoding VTK
//! writes: `ascii`; `binary` (base64 with a `UInt32` or `UInt64` size
//! header); and `appended` data, raw or base64 — each optionally
//! zlib-compressed (`compressor="vtkZLibDataCompressor"`, VTK's block
//! header) and in either byte order. VTK's writers default to appended,
//! base64 and zlib. Every size in a header is checked against the bytes
//! actually there before memory is reserved, and zlib output is capped at
//! the size the array must have.

use super::image::{DataArray, Image, Ty};
use crate::field::OrientationField;
use crate::Real;
use base64::Engine as _;
use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;
use std::fmt::Write as _;
use std::io::Read as _;
use thiserror::Error;

/// Why a `.vti` file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VtiError {
    /// The XML is not well formed.
    #[error("VTK XML is not well formed at byte {offset}: {message}")]
    Xml {
        /// Byte offset of the error.
        offset: u64,
        /// quick-xml's description.
        message: String,
    },
    /// The root element is not `VTKFile`, or it is not ImageData.
    #[error("not a VTK ImageData file: {0}")]
    NotImageData(String),
    /// An attribute is missing or malformed.
    #[error("VTK XML: {element} attribute {attribute}: {message}")]
    Attribute {
        /// Element name (with the array name for a `DataArray`).
        element: String,
        /// Attribute name.
        attribute: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A feature vdpg does not read (several pieces, a rotated image, an
    /// LZ4/LZMA compressor, an unknown encoding).
    #[error("VTK XML: unsupported {0}")]
    Unsupported(String),
    /// An array's data is malformed, truncated, or its header disagrees with
    /// the size the array must have.
    #[error("VTK XML: DataArray {array:?}: {message}")]
    Data {
        /// Array name.
        array: String,
        /// What is wrong.
        message: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Binary,
    Appended(usize),
}

#[derive(Debug)]
struct ArrayDecl {
    name: String,
    ty: Ty,
    components: usize,
    format: Format,
    cells: bool,
    text: String,
}

/// File-wide settings from the `VTKFile` element.
#[derive(Debug, Clone, Copy)]
struct Settings {
    big_endian: bool,
    header64: bool,
    zlib: bool,
}

fn attr(e: &BytesStart, name: &str) -> Result<Option<String>, VtiError> {
    for a in e.attributes() {
        let a = a.map_err(|err| VtiError::Xml {
            offset: 0,
            message: err.to_string(),
        })?;
        if a.key.as_ref() == name.as_bytes() {
            let v = a
                .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                .map_err(|err| VtiError::Xml {
                    offset: 0,
                    message: err.to_string(),
                })?;
            return Ok(Some(v.into_owned()));
        }
    }
    Ok(None)
}

fn numbers<T: std::str::FromStr>(
    element: &str,
    attribute: &'static str,
    text: &str,
    count: usize,
) -> Result<Vec<T>, VtiError> {
    let bad = |message: String| VtiError::Attribute {
        element: element.to_owned(),
        attribute,
        message,
    };
    let v: Vec<T> = text
        .split_whitespace()
        .map(|t| t.parse().map_err(|_| bad(format!("{t:?} is not a number"))))
        .collect::<Result<_, _>>()?;
    if v.len() != count {
        return Err(bad(format!("{} values, expected {count}", v.len())));
    }
    Ok(v)
}

fn data_err(array: &str, message: impl Into<String>) -> VtiError {
    VtiError::Data {
        array: array.to_owned(),
        message: message.into(),
    }
}

/// Decodes base64 that may be several padded pieces in a row (VTK encodes a
/// compressed array's header and its blocks separately).
fn base64_pieces(text: &[u8], array: &str) -> Result<Vec<u8>, VtiError> {
    let clean: Vec<u8> = text
        .iter()
        .copied()
        .filter(|c| !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(clean.len() / 4 * 3 + 3);
    let mut start = 0;
    while start < clean.len() {
        let end = match clean[start..].iter().position(|&c| c == b'=') {
            None => clean.len(),
            Some(p) => {
                let mut e = start + p;
                while e < clean.len() && clean[e] == b'=' {
                    e += 1;
                }
                e
            }
        };
        base64::engine::general_purpose::STANDARD
            .decode_vec(&clean[start..end], &mut out)
            .map_err(|e| data_err(array, format!("bad base64 at character {start}: {e}")))?;
        start = end;
    }
    Ok(out)
}

/// zlib never expands more than about 1032:1; a block claiming more is a lie.
const ZLIB_MAX_RATIO: usize = 1032;

/// The array's raw bytes from a size header and its data, as VTK's
/// `binary` and `appended` encodings lay them out; `want` is the exact byte
/// count the array must have.
fn unpack(b: &[u8], s: Settings, want: usize, array: &str) -> Result<Vec<u8>, VtiError> {
    let h = if s.header64 { 8 } else { 4 };
    let word = |i: usize| -> Result<usize, VtiError> {
        let Some(w) = b.get(i * h..(i + 1) * h) else {
            return Err(data_err(
                array,
                format!(
                    "truncated: the size header needs word {i}, the data has {} bytes",
                    b.len()
                ),
            ));
        };
        let mut a = [0u8; 8];
        a[..h].copy_from_slice(w);
        if s.big_endian {
            a[..h].reverse();
        }
        usize::try_from(u64::from_le_bytes(a))
            .map_err(|_| data_err(array, "size header does not fit in memory"))
    };
    if !s.zlib {
        let n = word(0)?;
        if n != want {
            return Err(data_err(
                array,
                format!("size header says {n} bytes, the array needs {want}"),
            ));
        }
        return match b.get(h..h + n) {
            Some(d) => Ok(d.to_vec()),
            None => Err(data_err(
                array,
                format!(
                    "truncated: {n} bytes announced, {} present",
                    b.len().saturating_sub(h)
                ),
            )),
        };
    }
    let blocks = word(0)?;
    let block_size = word(1)?;
    let last = word(2)?;
    // The header itself must fit in what is there.
    let header_words = blocks
        .checked_add(3)
        .filter(|&w| w.saturating_mul(h) <= b.len())
        .ok_or_else(|| {
            data_err(
                array,
                format!(
                    "truncated: header announces {blocks} blocks, the data has {} bytes",
                    b.len()
                ),
            )
        })?;
    let total = match blocks {
        0 => 0,
        k => (k - 1)
            .checked_mul(block_size)
            .and_then(|t| t.checked_add(if last == 0 { block_size } else { last }))
            .unwrap_or(usize::MAX),
    };
    if total != want {
        return Err(data_err(
            array,
            format!(
                "compression header says {total} bytes uncompressed ({blocks} blocks of \
                 {block_size}, last {last}), the array needs {want}"
            ),
        ));
    }
    let mut offset = header_words * h;
    let mut out = Vec::with_capacity(want.min(b.len().saturating_mul(ZLIB_MAX_RATIO)));
    for k in 0..blocks {
        let c = word(3 + k)?;
        let Some(data) = offset.checked_add(c).and_then(|end| b.get(offset..end)) else {
            return Err(data_err(
                array,
                format!("truncated: block {k} of {c} compressed bytes runs past the data"),
            ));
        };
        let size = if k + 1 == blocks && last != 0 {
            last
        } else {
            block_size
        };
        let before = out.len();
        flate2::read::ZlibDecoder::new(data)
            .take(size as u64 + 1)
            .read_to_end(&mut out)
            .map_err(|e| data_err(array, format!("zlib block {k}: {e}")))?;
        if out.len() - before != size {
            return Err(data_err(
                array,
                format!(
                    "zlib block {k} inflates to {} bytes, header says {size}",
                    out.len() - before
                ),
            ));
        }
        offset += c;
    }
    Ok(out)
}

fn to_values(bytes: &[u8], ty: Ty, big: bool) -> Vec<Real> {
    bytes
        .chunks_exact(ty.size())
        .map(|c| ty.decode(c, big))
        .collect()
}

/// Parses a `.vti` file into an [`Image`].
pub fn read(bytes: &[u8]) -> Result<Image, VtiError> {
    read_limited(bytes, usize::MAX)
}

/// [`read`], refusing an image of more than `max_cells` cells before any
/// array is decoded.
pub fn read_limited(bytes: &[u8], max_cells: usize) -> Result<Image, VtiError> {
    // Appended data is raw bytes after the XML proper, so it is cut off and
    // the XML parsed alone.
    let (xml, appended) = match find(bytes, b"<AppendedData") {
        Some(start) => {
            let close = bytes[start..]
                .iter()
                .position(|&c| c == b'>')
                .map(|p| start + p)
                .ok_or_else(|| VtiError::Xml {
                    offset: start as u64,
                    message: "unterminated <AppendedData> tag".into(),
                })?;
            let tag = &bytes[start..=close];
            let mut r = Reader::from_reader(tag);
            let encoding = match r.read_event() {
                Ok(Event::Start(e)) | Ok(Event::Empty(e)) => attr(&e, "encoding")?,
                _ => None,
            };
            let rest = &bytes[close + 1..];
            let underscore = rest.iter().position(|&c| c == b'_').ok_or_else(|| {
                VtiError::Unsupported("AppendedData without the '_' marker".into())
            })?;
            let data = &rest[underscore + 1..];
            let Some(end) = rfind(data, b"</AppendedData>") else {
                return Err(VtiError::Xml {
                    offset: bytes.len() as u64,
                    message: "no </AppendedData>: the file is truncated".into(),
                });
            };
            let data = &data[..end];
            let base64 = match encoding.as_deref() {
                Some("raw") => false,
                Some("base64") => true,
                other => {
                    return Err(VtiError::Unsupported(format!(
                        "AppendedData encoding {other:?} (raw or base64 expected)"
                    )))
                }
            };
            (&bytes[..start], Some((base64, data)))
        }
        None => (bytes, None),
    };

    let mut reader = Reader::from_reader(xml);
    let mut settings = Settings {
        big_endian: false,
        header64: false,
        zlib: false,
    };
    let mut image = Image::default();
    let mut whole: Option<Vec<i64>> = None;
    let mut pieces = 0;
    let mut stack: Vec<Vec<u8>> = Vec::new();
    let mut arrays: Vec<ArrayDecl> = Vec::new();
    let mut in_array = false;
    let mut buf = Vec::new();
    loop {
        let event = reader
            .read_event_into(&mut buf)
            .map_err(|e| VtiError::Xml {
                offset: reader.error_position(),
                message: e.to_string(),
            })?;
        let (start, empty) = match &event {
            Event::Start(e) => (Some(e.clone().into_owned()), false),
            Event::Empty(e) => (Some(e.clone().into_owned()), true),
            _ => (None, false),
        };
        if let Some(e) = start {
            let name = e.name().as_ref().to_vec();
            match name.as_slice() {
                b"VTKFile" => {
                    let ty = attr(&e, "type")?.unwrap_or_default();
                    if ty != "ImageData" {
                        return Err(VtiError::NotImageData(format!(
                            "VTKFile type is {ty:?} (only ImageData is read)"
                        )));
                    }
                    settings.big_endian = match attr(&e, "byte_order")?.as_deref() {
                        None | Some("LittleEndian") => false,
                        Some("BigEndian") => true,
                        Some(o) => {
                            return Err(VtiError::Unsupported(format!("byte_order {o:?}")));
                        }
                    };
                    settings.header64 = match attr(&e, "header_type")?.as_deref() {
                        None | Some("UInt32") => false,
                        Some("UInt64") => true,
                        Some(o) => {
                            return Err(VtiError::Unsupported(format!("header_type {o:?}")));
                        }
                    };
                    settings.zlib = match attr(&e, "compressor")?.as_deref() {
                        None | Some("") => false,
                        Some("vtkZLibDataCompressor") => true,
                        Some(o) => {
                            return Err(VtiError::Unsupported(format!(
                                "compressor {o:?} (only vtkZLibDataCompressor)"
                            )));
                        }
                    };
                }
                b"ImageData" => {
                    if stack.last().map(Vec::as_slice) != Some(b"VTKFile") {
                        return Err(VtiError::NotImageData("ImageData outside VTKFile".into()));
                    }
                    let get = |a: &'static str| -> Result<String, VtiError> {
                        attr(&e, a)?.ok_or_else(|| VtiError::Attribute {
                            element: "ImageData".into(),
                            attribute: a,
                            message: "missing".into(),
                        })
                    };
                    whole = Some(numbers(
                        "ImageData",
                        "WholeExtent",
                        &get("WholeExtent")?,
                        6,
                    )?);
                    let o: Vec<Real> = match attr(&e, "Origin")? {
                        Some(t) => numbers("ImageData", "Origin", &t, 3)?,
                        None => vec![0.0; 3],
                    };
                    let s: Vec<Real> = match attr(&e, "Spacing")? {
                        Some(t) => numbers("ImageData", "Spacing", &t, 3)?,
                        None => vec![1.0; 3],
                    };
                    if let Some(t) = attr(&e, "Direction")? {
                        let d: Vec<Real> = numbers("ImageData", "Direction", &t, 9)?;
                        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
                        if d != id {
                            return Err(VtiError::Unsupported(format!(
                                "rotated image (Direction {t}); vdpg's grid is axis-aligned"
                            )));
                        }
                    }
                    image.origin = [o[0], o[1], o[2]];
                    image.spacing = [s[0], s[1], s[2]];
                }
                b"Piece" => {
                    pieces += 1;
                    if pieces > 1 {
                        return Err(VtiError::Unsupported(
                            "image in several pieces (save it as one piece)".into(),
                        ));
                    }
                    if let (Some(t), Some(w)) = (attr(&e, "Extent")?, &whole) {
                        let ext: Vec<i64> = numbers("Piece", "Extent", &t, 6)?;
                        if &ext != w {
                            return Err(VtiError::Unsupported(format!(
                                "a piece (Extent {t}) smaller than the whole image"
                            )));
                        }
                    }
                }
                b"DataArray" => {
                    let parent = stack.last().map(Vec::as_slice);
                    if matches!(parent, Some(b"CellData") | Some(b"PointData")) {
                        let cells = parent == Some(b"CellData");
                        let name = attr(&e, "Name")?.unwrap_or_default();
                        let element = format!("DataArray {name:?}");
                        let bad = |attribute: &'static str, message: String| VtiError::Attribute {
                            element: element.clone(),
                            attribute,
                            message,
                        };
                        let ty_name = attr(&e, "type")?.unwrap_or_default();
                        let ty = Ty::parse_xml(&ty_name)
                            .ok_or_else(|| bad("type", format!("unsupported type {ty_name:?}")))?;
                        let components = match attr(&e, "NumberOfComponents")? {
                            None => 1,
                            Some(t) => t
                                .trim()
                                .parse::<usize>()
                                .ok()
                                .filter(|&c| c >= 1)
                                .ok_or_else(|| bad("NumberOfComponents", format!("{t:?}")))?,
                        };
                        let format = match attr(&e, "format")?.as_deref() {
                            Some("ascii") => Format::Ascii,
                            Some("binary") => Format::Binary,
                            Some("appended") => {
                                let t = attr(&e, "offset")?
                                    .ok_or_else(|| bad("offset", "missing".into()))?;
                                let o = t
                                    .trim()
                                    .parse::<usize>()
                                    .map_err(|_| bad("offset", format!("{t:?}")))?;
                                Format::Appended(o)
                            }
                            other => return Err(bad("format", format!("{other:?}"))),
                        };
                        arrays.push(ArrayDecl {
                            name,
                            ty,
                            components,
                            format,
                            cells,
                            text: String::new(),
                        });
                        in_array = !empty;
                    }
                }
                _ => {}
            }
            if !empty {
                stack.push(name);
            }
            buf.clear();
            continue;
        }
        match event {
            // Only the DataArray's own text: VTK nests InformationKey
            // elements (with their own numbers) inside arrays.
            Event::Text(t) if in_array && stack.last().map(Vec::as_slice) == Some(b"DataArray") => {
                let s = t.decode().map_err(|e| VtiError::Xml {
                    offset: reader.buffer_position(),
                    message: e.to_string(),
                })?;
                if let Some(a) = arrays.last_mut() {
                    a.text.push_str(&s);
                }
            }
            Event::CData(t)
                if in_array && stack.last().map(Vec::as_slice) == Some(b"DataArray") =>
            {
                if let Some(a) = arrays.last_mut() {
                    a.text.push_str(&String::from_utf8_lossy(&t));
                }
            }
            Event::End(_) => {
                let closed = stack.pop();
                in_array &= closed.as_deref() != Some(b"DataArray");
            }
            Event::Eof => break,
            _ => {}
        }
        buf.clear();
    }
    let Some(w) = whole else {
        return Err(VtiError::NotImageData("no ImageData element".into()));
    };
    // A cut-off file must not pass: every element closed, or only VTKFile
    // open before the appended data.
    let open_ok = match appended {
        None => stack.is_empty(),
        Some(_) => stack.len() == 1,
    };
    if !open_ok {
        return Err(VtiError::Xml {
            offset: xml.len() as u64,
            message: format!(
                "file ends with <{}> still open (truncated?)",
                String::from_utf8_lossy(stack.last().map_or(&b"?"[..], Vec::as_slice))
            ),
        });
    }
    for a in 0..3 {
        let n = w[2 * a + 1]
            .checked_sub(w[2 * a])
            .and_then(|d| d.checked_add(1))
            .filter(|&d| d >= 1)
            .and_then(|d| usize::try_from(d).ok());
        image.point_dims[a] = n.ok_or_else(|| VtiError::Attribute {
            element: "ImageData".into(),
            attribute: "WholeExtent",
            message: format!("{} {} along {} is empty", w[2 * a], w[2 * a + 1], a),
        })?;
    }
    let cells = image.cell_count().ok_or_else(|| VtiError::Attribute {
        element: "ImageData".into(),
        attribute: "WholeExtent",
        message: "too many cells".into(),
    })?;
    if cells > max_cells {
        return Err(VtiError::Attribute {
            element: "ImageData".into(),
            attribute: "WholeExtent",
            message: format!(
                "{cells} cells, more than the limit of {max_cells} (--max-elements); \
                 nothing was decoded"
            ),
        });
    }
    // Appended offsets sorted, so each array's base64 ends where the next begins.
    let mut offsets: Vec<usize> = arrays
        .iter()
        .filter_map(|a| match a.format {
            Format::Appended(o) => Some(o),
            _ => None,
        })
        .collect();
    offsets.sort_unstable();
    for a in arrays {
        if !a.cells {
            image.point_arrays.push(a.name);
            continue;
        }
        let count = cells
            .checked_mul(a.components)
            .ok_or_else(|| data_err(&a.name, "too many values"))?;
        let want = count
            .checked_mul(a.ty.size())
            .ok_or_else(|| data_err(&a.name, "too many values"))?;
        let values = match a.format {
            Format::Ascii => {
                let mut v = Vec::with_capacity(count.min(a.text.len() / 2 + 1));
                for (i, t) in a.text.split_whitespace().enumerate() {
                    if i >= count {
                        return Err(data_err(&a.name, format!("more than {count} values")));
                    }
                    v.push(t.parse::<Real>().map_err(|_| {
                        data_err(&a.name, format!("value {i} is not a number: {t:?}"))
                    })?);
                }
                if v.len() != count {
                    return Err(data_err(
                        &a.name,
                        format!("{} values, expected {count} (cells × components)", v.len()),
                    ));
                }
                v
            }
            Format::Binary => {
                let raw = base64_pieces(a.text.as_bytes(), &a.name)?;
                to_values(
                    &unpack(&raw, settings, want, &a.name)?,
                    a.ty,
                    settings.big_endian,
                )
            }
            Format::Appended(o) => {
                let Some((b64, data)) = appended else {
                    return Err(data_err(&a.name, "appended format but no AppendedData"));
                };
                let Some(tail) = data.get(o..) else {
                    return Err(data_err(
                        &a.name,
                        format!(
                            "offset {o} is past the appended data ({} bytes)",
                            data.len()
                        ),
                    ));
                };
                let raw: std::borrow::Cow<[u8]> = if b64 {
                    let end = offsets
                        .iter()
                        .find(|&&n| n > o)
                        .map_or(tail.len(), |&n| n - o);
                    base64_pieces(&tail[..end], &a.name)?.into()
                } else {
                    tail.into()
                };
                to_values(
                    &unpack(&raw, settings, want, &a.name)?,
                    a.ty,
                    settings.big_endian,
                )
            }
        };
        image.cell_arrays.push(DataArray {
            name: a.name,
            components: a.components,
            values,
        });
    }
    Ok(image)
}

fn find(h: &[u8], n: &[u8]) -> Option<usize> {
    h.windows(n.len()).position(|w| w == n)
}

fn rfind(h: &[u8], n: &[u8]) -> Option<usize> {
    h.windows(n.len()).rposition(|w| w == n)
}

/// `.vti` encodings [`write()`] can produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VtiEncoding {
    /// `format="ascii"`: readable text, shortest round-trip decimals.
    Ascii,
    /// `format="binary"`: base64 of little-endian doubles, `UInt64` header.
    Base64,
    /// Like [`Base64`](Self::Base64), zlib-compressed in 64 KiB blocks.
    #[default]
    Base64Zlib,
}

const BLOCK: usize = 1 << 16;

fn encode_array(values: &[u8], encoding: VtiEncoding) -> String {
    let b64 = &base64::engine::general_purpose::STANDARD;
    let word = |n: usize| (n as u64).to_le_bytes();
    if encoding == VtiEncoding::Base64 {
        let mut raw = Vec::with_capacity(values.len() + 8);
        raw.extend_from_slice(&word(values.len()));
        raw.extend_from_slice(values);
        return b64.encode(raw);
    }
    let chunks: Vec<&[u8]> = values.chunks(BLOCK).collect();
    let mut header = Vec::new();
    header.extend_from_slice(&word(chunks.len()));
    header.extend_from_slice(&word(BLOCK));
    header.extend_from_slice(&word(chunks.last().map_or(0, |c| c.len() % BLOCK)));
    let mut body = Vec::new();
    for c in &chunks {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        // Writing to a Vec cannot fail.
        let _ = std::io::Write::write_all(&mut z, c);
        let z = z.finish().unwrap_or_default();
        header.extend_from_slice(&word(z.len()));
        body.extend_from_slice(&z);
    }
    // VTK's layout: the header and the blocks are base64-encoded apart.
    let mut out = b64.encode(header);
    out.push_str(&b64.encode(body));
    out
}

/// Writes `field` as `.vti` ImageData with cell arrays `density` and
/// `orientation` (Float64); reading it back gives the same field bit for bit.
pub fn write(field: &OrientationField, encoding: VtiEncoding) -> Vec<u8> {
    let g = field.grid();
    let [nx, ny, nz] = g.dims();
    let o = g.origin();
    let e = g.element_size();
    let mut s = String::with_capacity(g.element_count() * 40 + 1024);
    let compressor = if encoding == VtiEncoding::Base64Zlib {
        " compressor=\"vtkZLibDataCompressor\""
    } else {
        ""
    };
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" \
         byte_order=\"LittleEndian\" header_type=\"UInt64\"{compressor}>\n\
         <ImageData WholeExtent=\"0 {nx} 0 {ny} 0 {nz}\" Origin=\"{} {} {}\" \
         Spacing=\"{e} {e} {e}\" Direction=\"1 0 0 0 1 0 0 0 1\">\n\
         <Piece Extent=\"0 {nx} 0 {ny} 0 {nz}\">\n<PointData>\n</PointData>\n\
         <CellData Scalars=\"density\" Vectors=\"orientation\">\n",
        o.x, o.y, o.z
    );
    let format = if encoding == VtiEncoding::Ascii {
        "ascii"
    } else {
        "binary"
    };
    let vectors: Vec<Real> = field
        .orientations()
        .iter()
        .flat_map(|v| v.to_array())
        .collect();
    for (name, comps, values) in [
        ("density", 1, field.densities()),
        ("orientation", 3, &vectors[..]),
    ] {
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"{comps}\" \
             format=\"{format}\">"
        );
        if encoding == VtiEncoding::Ascii {
            for (i, v) in values.iter().enumerate() {
                s.push_str(if i == 0 {
                    ""
                } else if i % comps == 0 {
                    "\n"
                } else {
                    " "
                });
                let _ = write!(s, "{v}");
            }
        } else {
            let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            s.push_str(&encode_array(&bytes, encoding));
        }
        s.push_str("\n</DataArray>\n");
    }
    s.push_str("</CellData>\n</Piece>\n</ImageData>\n</VTKFile>\n");
    s.into_bytes()
}

#[cfg(test)]
mod tests {

    #[test]
    fn an_image_beyond_the_cell_limit_is_refused_before_decoding() {
        // 1024³ cells declared, an array that would inflate to 4 GiB: the
        // limit answers first (the data is not even valid).
        let text = b"<VTKFile type=\"ImageData\" header_type=\"UInt64\" \
            compressor=\"vtkZLibDataCompressor\"><ImageData WholeExtent=\"0 1024 0 1024 0 1024\" \
            Origin=\"0 0 0\" Spacing=\"1 1 1\"><Piece Extent=\"0 1024 0 1024 0 1024\"><CellData>\
            <DataArray type=\"Float32\" Name=\"density\" format=\"binary\">AAAA</DataArray>\
            </CellData></Piece></ImageData></VTKFile>";
        let e = read_limited(text, 1 << 26).unwrap_err().to_string();
        assert!(
            e.contains("1073741824 cells") && e.contains("67108864"),
            "{e}"
        );
    }

    use super::*;
    use crate::vtk::image::ArrayNames;

    fn doc(compressor: &str, body: &str) -> String {
        format!(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" \
             byte_order=\"LittleEndian\" header_type=\"UInt32\"{compressor}>\n\
             <ImageData WholeExtent=\"0 2 0 1 0 1\" Origin=\"0 0 0\" Spacing=\"1 1 1\">\n\
             <Piece Extent=\"0 2 0 1 0 1\"><CellData>{body}</CellData></Piece>\n\
             </ImageData>\n</VTKFile>\n"
        )
    }

    #[test]
    fn reads_ascii_and_uint32_binary() {
        let b64 = &base64::engine::general_purpose::STANDARD;
        let mut raw = 16u32.to_le_bytes().to_vec();
        raw.extend(1.0f64.to_le_bytes());
        raw.extend(0.5f64.to_le_bytes());
        let body = format!(
            "<DataArray type=\"Float64\" Name=\"rho\" format=\"binary\">{}</DataArray>\
             <DataArray type=\"Int32\" Name=\"dir\" NumberOfComponents=\"3\" format=\"ascii\">\
             1 0 0\n0 1 0</DataArray>",
            b64.encode(raw)
        );
        let raw = read(doc("", &body).as_bytes())
            .unwrap()
            .to_raw_field(&ArrayNames::default())
            .unwrap();
        assert_eq!(raw.densities, [1.0, 0.5]);
        assert_eq!(raw.orientations[1].y, 1.0);
    }

    #[test]
    fn reads_appended_raw_and_base64_big_endian_with_information_keys() {
        let b64 = &base64::engine::general_purpose::STANDARD;
        // Two arrays in appended data: UInt64 big-endian headers, zlib blocks.
        let block = |values: &[f64]| {
            let raw: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
            std::io::Write::write_all(&mut z, &raw).unwrap();
            let z = z.finish().unwrap();
            let mut h: Vec<u8> = Vec::new();
            for w in [1u64, raw.len() as u64, raw.len() as u64, z.len() as u64] {
                h.extend(w.to_be_bytes());
            }
            (h, z)
        };
        let (h1, z1) = block(&[1.0, 0.5]);
        let (h2, z2) = block(&[0.0, 0.0, 1.0, 0.0, 1.0, 0.0]);
        for encoding in ["raw", "base64"] {
            let (a1, a2) = if encoding == "raw" {
                (
                    [h1.clone(), z1.clone()].concat(),
                    [h2.clone(), z2.clone()].concat(),
                )
            } else {
                let e = |h: &[u8], z: &[u8]| format!("{}{}", b64.encode(h), b64.encode(z));
                (e(&h1, &z1).into_bytes(), e(&h2, &z2).into_bytes())
            };
            let head = format!(
                "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" \
                 byte_order=\"BigEndian\" header_type=\"UInt64\" \
                 compressor=\"vtkZLibDataCompressor\">\n\
                 <ImageData WholeExtent=\"0 2 0 1 0 1\" Origin=\"0 0 0\" Spacing=\"1 1 1\">\n\
                 <Piece Extent=\"0 2 0 1 0 1\"><CellData>\
                 <DataArray type=\"Float64\" Name=\"density\" format=\"appended\" offset=\"0\"/>\
                 <DataArray type=\"Float64\" Name=\"orientation\" NumberOfComponents=\"3\" \
                 format=\"appended\" offset=\"{}\"><InformationKey name=\"L2_NORM_RANGE\" \
                 location=\"vtkDataArray\" length=\"2\"><Value index=\"0\">1</Value>\
                 </InformationKey></DataArray>\
                 </CellData></Piece></ImageData>\n<AppendedData encoding=\"{encoding}\">\n_",
                a1.len()
            );
            let mut file = head.into_bytes();
            file.extend(&a1);
            file.extend(&a2);
            file.extend(b"\n</AppendedData>\n</VTKFile>\n");
            let raw = read(&file)
                .unwrap_or_else(|e| panic!("{encoding}: {e}"))
                .to_raw_field(&ArrayNames::default())
                .unwrap();
            assert_eq!(raw.densities, [1.0, 0.5], "{encoding}");
            assert_eq!(raw.orientations[0].z, 1.0, "{encoding}");
            // Cut inside the appended data: an error, not a short field.
            let cut = file.len() - 40;
            assert!(read(&file[..cut]).is_err(), "{encoding}");
        }
    }

    #[test]
    fn lying_headers_and_bad_data_are_refused() {
        let b64 = &base64::engine::general_purpose::STANDARD;
        let ascii_dir = "<DataArray type=\"Float32\" Name=\"dir\" NumberOfComponents=\"3\" \
            format=\"ascii\">1 0 0 0 1 0</DataArray>";
        let mk = |header: Vec<u32>, data: &[u8], zlib: bool| {
            let mut raw: Vec<u8> = header.iter().flat_map(|w| w.to_le_bytes()).collect();
            raw.extend_from_slice(data);
            let body = format!(
                "<DataArray type=\"Float64\" Name=\"rho\" format=\"binary\">{}</DataArray>{ascii_dir}",
                b64.encode(raw)
            );
            let c = if zlib {
                " compressor=\"vtkZLibDataCompressor\""
            } else {
                ""
            };
            read(doc(c, &body).as_bytes()).map(|_| ())
        };
        let sixteen = [0u8; 16];
        for (r, want) in [
            (mk(vec![4_000_000_000], &sixteen, false), "size header says"),
            (mk(vec![16], &sixteen[..8], false), "truncated"),
            (mk(vec![1_000_000, 16, 0], &[], true), "truncated"),
            (mk(vec![1, 1 << 30, 0, 10], &[], true), "compression header"),
            (
                mk(vec![1, 16, 0, 5], &[1, 2, 3, 4, 5], true),
                "zlib block 0",
            ),
        ] {
            let e = r.unwrap_err().to_string();
            assert!(
                e.contains(want) && e.contains("\"rho\""),
                "{want:?} not in {e:?}"
            );
        }
        let e = read(
            doc("", ascii_dir)
                .replace("1 0 0 0 1 0", "1 0 0 0 1")
                .as_bytes(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("5 values, expected 6"), "{e}");
        let e = read(b"<VTKFile type=\"UnstructuredGrid\"></VTKFile>").unwrap_err();
        assert!(matches!(e, VtiError::NotImageData(_)), "{e}");
        let e = read(b"<VTKFile type=\"ImageData\"><ImageData WholeExtent=\"0 1\">")
            .unwrap_err()
            .to_string();
        assert!(e.contains("WholeExtent") && e.contains("2 values"), "{e}");
    }
}
