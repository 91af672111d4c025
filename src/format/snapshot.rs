//! vdpg's native field snapshot (`.vdpg`): a small fixed header, then the
//! field encoded with bincode 2. This is the only module that uses bincode.
//!
//! Layout (all integers little-endian; specified in `docs/field-format.md`):
//!
//! | bytes | content |
//! |---|---|
//! | 0..8 | magic `89 56 44 50 47 0D 0A 1A` (`\x89VDPG\r\n\x1a`) |
//! | 8..12 | format version, `u32` ([`VERSION`]) |
//! | 12..20 | payload length in bytes, `u64` |
//! | 20..24 | CRC-32 (IEEE, as zlib and PNG) of the payload, `u32` |
//! | 24.. | payload: bincode 2, standard configuration |
//!
//! The magic's first byte is not ASCII and its `\r\n` / `\x1a` catch a file
//! mangled by a text-mode transfer, as PNG's do. Every way a file can be
//! wrong gives its own [`SnapshotError`] variant, checked in this order:
//! short header, magic, version, length, checksum, payload.

use crate::field::{FieldError, OrientationField};
use crate::grid::Grid;
use crate::io::RawField;
use crate::{Real, Vec3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The eight bytes every snapshot starts with.
pub const MAGIC: [u8; 8] = *b"\x89VDPG\r\n\x1a";

/// The format version this build writes and the newest it reads.
pub const VERSION: u32 = 1;

/// Bytes before the payload.
pub const HEADER_LEN: usize = 24;

/// Why a snapshot was refused.
#[derive(Debug, Error)]
pub enum SnapshotError {
    /// Fewer bytes than the header.
    #[error("snapshot is {len} bytes, shorter than its {HEADER_LEN}-byte header")]
    ShortHeader {
        /// Bytes present.
        len: usize,
    },
    /// The file does not start with [`MAGIC`].
    #[error("not a vdpg snapshot (the file starts with {found:02x?}){hint}")]
    BadMagic {
        /// The first bytes found.
        found: Vec<u8>,
        /// A guess at what the file is, e.g. `; it looks like JSON`.
        hint: &'static str,
    },
    /// Written by a newer vdpg.
    #[error(
        "snapshot format version {found} is newer than this vdpg reads ({VERSION}); \
         upgrade vdpg or convert the file with the newer one"
    )]
    NewerVersion {
        /// Version in the file.
        found: u32,
    },
    /// Version 0, never written by any vdpg.
    #[error("snapshot format version 0 is invalid")]
    ZeroVersion,
    /// The payload is shorter than the header says.
    #[error("snapshot is truncated: header announces {expected} payload bytes, {got} present")]
    Truncated {
        /// Payload bytes announced.
        expected: u64,
        /// Payload bytes present.
        got: u64,
    },
    /// Bytes after the announced payload.
    #[error("snapshot has {extra} bytes after its announced {expected}-byte payload")]
    TrailingBytes {
        /// Payload bytes announced.
        expected: u64,
        /// Extra bytes.
        extra: u64,
    },
    /// The payload's CRC-32 differs from the header's: the file is corrupt.
    #[error("snapshot checksum mismatch: header {stored:08x}, payload {computed:08x}")]
    Checksum {
        /// CRC in the header.
        stored: u32,
        /// CRC of the payload.
        computed: u32,
    },
    /// The payload does not decode (only possible for a file whose checksum
    /// was forged or that another program wrote).
    #[error("snapshot payload does not decode")]
    Decode(#[source] bincode::error::DecodeError),
    /// The payload decodes but leaves bytes over.
    #[error("snapshot payload has {0} undecoded bytes at its end")]
    PayloadTail(usize),
    /// The decoded values describe an invalid grid or field.
    #[error("snapshot describes an invalid field")]
    Invalid(#[source] FieldError),
}

/// Version 1 payload. Changing it means a new [`VERSION`].
#[derive(Serialize, Deserialize)]
struct FieldV1 {
    dims: [u64; 3],
    element_size: Real,
    origin: [Real; 3],
    densities: Vec<Real>,
    orientations: Vec<[Real; 3]>,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
}

/// Encodes `field` (densities and normalised orientations) as a snapshot.
pub fn write(field: &OrientationField) -> Vec<u8> {
    let g = field.grid();
    let body = FieldV1 {
        dims: g.dims().map(|d| d as u64),
        element_size: g.element_size(),
        origin: g.origin().to_array(),
        densities: field.densities().to_vec(),
        orientations: field.orientations().iter().map(|v| v.to_array()).collect(),
    };
    // Encoding plain numbers and vectors into a Vec cannot fail.
    let payload = bincode::serde::encode_to_vec(&body, config()).unwrap_or_default();
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

fn hint(bytes: &[u8]) -> &'static str {
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(32)]).to_ascii_lowercase();
    let head = head.trim_start();
    if head.starts_with('{') {
        "; it looks like JSON (use a .json name)"
    } else if head.starts_with("# vtk") {
        "; it looks like legacy VTK (use a .vtk name)"
    } else if head.starts_with('<') {
        "; it looks like XML (a .vti name for VTK ImageData)"
    } else {
        ""
    }
}

/// Decodes a snapshot to the values it holds (grid checked; values not yet
/// validated as a field).
pub fn read_raw(bytes: &[u8]) -> Result<RawField, SnapshotError> {
    if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
        return Err(SnapshotError::ShortHeader { len: bytes.len() });
    }
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(SnapshotError::BadMagic {
            found: bytes[..bytes.len().min(8)].to_vec(),
            hint: hint(bytes),
        });
    }
    if bytes.len() < HEADER_LEN {
        return Err(SnapshotError::ShortHeader { len: bytes.len() });
    }
    let u32_at =
        |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    let version = u32_at(8);
    match version {
        0 => return Err(SnapshotError::ZeroVersion),
        v if v > VERSION => return Err(SnapshotError::NewerVersion { found: v }),
        _ => {}
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[12..20]);
    let expected = u64::from_le_bytes(len);
    let stored = u32_at(20);
    let payload = &bytes[HEADER_LEN..];
    let got = payload.len() as u64;
    if got < expected {
        return Err(SnapshotError::Truncated { expected, got });
    }
    if got > expected {
        return Err(SnapshotError::TrailingBytes {
            expected,
            extra: got - expected,
        });
    }
    let computed = crc32fast::hash(payload);
    if computed != stored {
        return Err(SnapshotError::Checksum { stored, computed });
    }
    // serde's sequence decoding reserves at most 1 MiB ahead of the data, so
    // a forged length cannot make it allocate more than the file backs.
    let (body, used): (FieldV1, usize) =
        bincode::serde::decode_from_slice(payload, config()).map_err(SnapshotError::Decode)?;
    if used != payload.len() {
        return Err(SnapshotError::PayloadTail(payload.len() - used));
    }
    let dim = |d: u64| usize::try_from(d).unwrap_or(usize::MAX);
    let grid = Grid::new(
        dim(body.dims[0]),
        dim(body.dims[1]),
        dim(body.dims[2]),
        body.element_size,
        Vec3::from_array(body.origin),
    )
    .map_err(|e| SnapshotError::Invalid(e.into()))?;
    Ok(RawField {
        grid,
        units: None,
        densities: body.densities,
        orientations: body
            .orientations
            .into_iter()
            .map(Vec3::from_array)
            .collect(),
    })
}

/// Decodes and validates a snapshot; an element is solid when its density
/// is at least `solid_threshold`.
pub fn read(bytes: &[u8], solid_threshold: Real) -> Result<OrientationField, SnapshotError> {
    let raw = read_raw(bytes)?;
    OrientationField::new(raw.grid, raw.densities, raw.orientations, solid_threshold)
        .map_err(SnapshotError::Invalid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cases;

    #[test]
    fn round_trips_exactly() {
        let f = cases::mbb(0.5).unwrap();
        let b = write(&f);
        assert_eq!(&b[..8], &MAGIC);
        assert!(read(&b, 0.5).unwrap() == f);
    }

    #[test]
    fn each_kind_of_damage_has_its_own_error() {
        let f = cases::mbb(0.5).unwrap();
        let good = write(&f);
        let mut newer = good.clone();
        newer[8..12].copy_from_slice(&2u32.to_le_bytes());
        let mut zero = good.clone();
        zero[8..12].copy_from_slice(&0u32.to_le_bytes());
        let mut flipped = good.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 1;
        let mut longer = good.clone();
        longer.push(0);
        let e = |b: &[u8]| read(b, 0.5).unwrap_err();
        assert!(matches!(
            e(&good[..10]),
            SnapshotError::ShortHeader { len: 10 }
        ));
        assert!(matches!(
            e(b"{\"nx\": 1}"),
            SnapshotError::BadMagic { hint, .. } if hint.contains("JSON")
        ));
        assert!(matches!(
            e(&newer),
            SnapshotError::NewerVersion { found: 2 }
        ));
        assert!(matches!(e(&zero), SnapshotError::ZeroVersion));
        assert!(matches!(
            e(&good[..good.len() - 3]),
            SnapshotError::Truncated { .. }
        ));
        assert!(matches!(
            e(&longer),
            SnapshotError::TrailingBytes { extra: 1, .. }
        ));
        assert!(matches!(e(&flipped), SnapshotError::Checksum { .. }));
    }

    #[test]
    fn forged_checksum_with_a_lying_length_is_refused_without_a_huge_allocation() {
        // A payload claiming 2^60 densities, with a valid header and CRC.
        let mut payload = Vec::new();
        payload.extend_from_slice(&[1, 1, 1]); // dims, varint
        payload.extend_from_slice(&1.0f64.to_le_bytes());
        payload.extend_from_slice(&[0u8; 24]);
        payload.push(255); // varint marker: u64 follows
        payload.extend_from_slice(&(1u64 << 60).to_le_bytes());
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        b.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        b.extend_from_slice(&payload);
        assert!(matches!(read(&b, 0.5), Err(SnapshotError::Decode(_))));
    }
}
