//! The daemon's checkpoint: the accepted field generation in one binary
//! file, so that a daemon killed (even with SIGKILL) and restarted serves
//! the same plan again without the producer resending.
//!
//! Layout (little-endian; `docs/ipc.md`, "Daemon restart"):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `VDPGCKPT` |
//! | 8 | 4 | u32 format version = 1 |
//! | 12 | 4 | u32 reserved = 0 |
//! | 16 | 8 | u64 field id |
//! | 24 | 8 | u64 generation |
//! | 32 | 12 | u32[3] grid dims |
//! | 44 | 4 | u32 reserved = 0 |
//! | 48 | 8 | f64 element size |
//! | 56 | 24 | f64[3] origin |
//! | 80 | 8 | u64 cell count (= nx·ny·nz) |
//! | 88 | 16·n | cells: f32 density, f32[3] orientation |
//! | 88 + 16·n | 8 | u64 FNV-1a-64 of every byte before it |
//!
//! Written atomically (temporary file, fsync, rename), so a crash leaves
//! the old or the new checkpoint, never half of one. Read back, it is
//! checked like a received block (the same validator, as one block
//! covering the grid) and then like a received field.
//!
//! What it holds is the daemon's accepted field,
//! `vdpg_ipc::assembly::Generation`: the checkpoint is that type's file
//! format, private to the daemon.

use anyhow::{bail, ensure, Context, Result};
use std::path::Path;
use vdpg_ipc::assembly::{Generation, GridKey};
use vdpg_ipc::validate::validate_block;
use vdpg_ipc::wire::Cell;

const MAGIC: &[u8; 8] = b"VDPGCKPT";
const FORMAT_VERSION: u32 = 1;
const HEADER_BYTES: usize = 88;

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The bytes of a checkpoint of `c`.
pub(crate) fn encode(c: &Generation) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + 16 * c.cells.len() + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&c.field_id.to_le_bytes());
    out.extend_from_slice(&c.generation.to_le_bytes());
    for d in c.grid.dims {
        out.extend_from_slice(&d.to_le_bytes());
    }
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&c.grid.element_size.to_le_bytes());
    for o in c.grid.origin {
        out.extend_from_slice(&o.to_le_bytes());
    }
    out.extend_from_slice(&(c.cells.len() as u64).to_le_bytes());
    for cell in &c.cells {
        out.extend_from_slice(&cell.density.to_le_bytes());
        for v in cell.orientation {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    let sum = fnv1a(&out);
    out.extend_from_slice(&sum.to_le_bytes());
    out
}

/// Little-endian reader over a checked buffer.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N]> {
        let end = self.at.checked_add(N).context("offset overflow")?;
        let chunk = self
            .bytes
            .get(self.at..end)
            .context("checkpoint is truncated")?;
        self.at = end;
        let mut a = [0u8; N];
        a.copy_from_slice(chunk);
        Ok(a)
    }
    fn u32(&mut self) -> Result<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Result<u64> {
        self.take().map(u64::from_le_bytes)
    }
    fn f32(&mut self) -> Result<f32> {
        self.take().map(f32::from_le_bytes)
    }
    fn f64(&mut self) -> Result<f64> {
        self.take().map(f64::from_le_bytes)
    }
}

/// Decodes and checks a checkpoint: magic, version, reserved words,
/// checksum, cell count against the grid, then every header field and
/// cell with the block validator.
pub(crate) fn decode(bytes: &[u8]) -> Result<Generation> {
    ensure!(
        bytes.len() >= HEADER_BYTES + 8,
        "checkpoint is truncated ({} bytes)",
        bytes.len()
    );
    ensure!(&bytes[..8] == MAGIC, "not a vdpg checkpoint (bad magic)");
    let (body, sum) = bytes.split_at(bytes.len() - 8);
    let mut stored = [0u8; 8];
    stored.copy_from_slice(sum);
    ensure!(
        u64::from_le_bytes(stored) == fnv1a(body),
        "checkpoint checksum mismatch (corrupt file)"
    );
    let mut r = Reader { bytes: body, at: 8 };
    let version = r.u32()?;
    ensure!(
        version == FORMAT_VERSION,
        "checkpoint format {version}, expected {FORMAT_VERSION}"
    );
    ensure!(
        r.u32()? == 0,
        "checkpoint reserved word at offset 12 is set"
    );
    let field_id = r.u64()?;
    let generation = r.u64()?;
    let dims = [r.u32()?, r.u32()?, r.u32()?];
    ensure!(
        r.u32()? == 0,
        "checkpoint reserved word at offset 44 is set"
    );
    let element_size = r.f64()?;
    let origin = [r.f64()?, r.f64()?, r.f64()?];
    let count = r.u64()?;
    let grid = GridKey {
        dims,
        element_size,
        origin,
    };
    // The header is validated before the count is trusted for anything.
    let header = grid.whole_block(field_id, generation);
    let elements = vdpg_ipc::validate::element_count(dims)
        .with_context(|| format!("grid {dims:?} is empty or too large"))?;
    if count != elements || (body.len() - HEADER_BYTES) as u64 != 16 * elements {
        bail!(
            "checkpoint holds {count} cells in {} bytes, grid {dims:?} needs {elements}",
            body.len() - HEADER_BYTES
        );
    }
    let mut cells = Vec::with_capacity(elements as usize);
    for _ in 0..elements {
        cells.push(Cell {
            density: r.f32()?,
            orientation: [r.f32()?, r.f32()?, r.f32()?],
        });
    }
    validate_block(&header, &cells).context("checkpoint content")?;
    Ok(Generation {
        field_id,
        generation,
        grid,
        cells,
    })
}

/// Writes the checkpoint of `c` to `path` atomically.
pub(crate) fn save(path: &Path, c: &Generation) -> Result<()> {
    crate::files::write_atomic(path, &encode(c))
}

/// Reads and checks the checkpoint at `path`.
pub(crate) fn load(path: &Path) -> Result<Generation> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    decode(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Generation {
        let cells = (0..24)
            .map(|i| Cell {
                density: (i % 5) as f32 / 4.0,
                orientation: [1.0, i as f32 * 0.1, -0.5],
            })
            .collect();
        Generation {
            field_id: 7,
            generation: 42,
            grid: GridKey {
                dims: [4, 3, 2],
                element_size: 2.5,
                origin: [-1.0, 0.5, 3.0],
            },
            cells,
        }
    }

    #[test]
    fn round_trips_exactly() {
        let c = sample();
        let d = decode(&encode(&c)).expect("decode");
        assert_eq!((d.field_id, d.generation), (7, 42));
        assert_eq!(d.grid, c.grid);
        assert_eq!(d.cells, c.cells);
    }

    /// The bytes sit where the layout table in the module docs says (a
    /// checkpoint of an earlier daemon must still load).
    #[test]
    fn the_bytes_follow_the_layout_table() {
        let b = encode(&sample());
        let at = |o: usize, n: usize| &b[o..o + n];
        assert_eq!(at(0, 8), b"VDPGCKPT");
        assert_eq!(at(8, 4), 1u32.to_le_bytes());
        assert_eq!(at(12, 4), [0; 4]);
        assert_eq!(at(16, 8), 7u64.to_le_bytes());
        assert_eq!(at(24, 8), 42u64.to_le_bytes());
        assert_eq!(at(32, 4), 4u32.to_le_bytes());
        assert_eq!(at(36, 4), 3u32.to_le_bytes());
        assert_eq!(at(40, 4), 2u32.to_le_bytes());
        assert_eq!(at(44, 4), [0; 4]);
        assert_eq!(at(48, 8), 2.5f64.to_le_bytes());
        assert_eq!(at(56, 8), (-1.0f64).to_le_bytes());
        assert_eq!(at(72, 8), 3.0f64.to_le_bytes());
        assert_eq!(at(80, 8), 24u64.to_le_bytes());
        // Cell 1: density 0.25, orientation (1, 0.1, -0.5).
        assert_eq!(at(88 + 16, 4), 0.25f32.to_le_bytes());
        assert_eq!(at(88 + 16 + 8, 4), 0.1f32.to_le_bytes());
        assert_eq!(b.len(), 88 + 16 * 24 + 8);
        assert_eq!(at(b.len() - 8, 8), fnv1a(&b[..b.len() - 8]).to_le_bytes());
    }

    /// The reason of a refusal, as the daemon reports it.
    fn refusal(bytes: &[u8]) -> String {
        match decode(bytes) {
            Ok(_) => panic!("accepted"),
            Err(e) => format!("{e:#}"),
        }
    }

    /// Re-sums a modified checkpoint, as a writer of another format or a
    /// buggy writer would.
    fn resum(mut bytes: Vec<u8>) -> Vec<u8> {
        let n = bytes.len() - 8;
        let sum = fnv1a(&bytes[..n]);
        bytes[n..].copy_from_slice(&sum.to_le_bytes());
        bytes
    }

    #[test]
    fn truncated_corrupt_and_foreign_checkpoints_are_refused_with_the_reason() {
        let good = encode(&sample());
        assert!(refusal(&good[..good.len() - 1]).contains("checksum"));
        assert!(refusal(&good[..40]).contains("truncated (40 bytes)"));
        let mut flipped = good.clone();
        flipped[100] ^= 1;
        assert!(refusal(&flipped).contains("checksum mismatch"));
        // Foreign files: a field file, G-code, nothing.
        let json = br#"{"nx":1,"ny":1,"nz":1,"element_size":1,"origin":[0,0,0],"densities":[1],"orientations":[[1,0,0]],"padding":"0123456789012345678901234567890123456789012345678901234567890123456789012345678901234567890123456789"}"#;
        assert!(refusal(json).contains("not a vdpg checkpoint"));
        let gcode = "G28\nG1 X10 Y10 E1\n".repeat(10);
        assert!(refusal(gcode.as_bytes()).contains("not a vdpg checkpoint"));
        assert!(refusal(&[]).contains("truncated (0 bytes)"));
        // A newer format with a consistent checksum.
        let mut newer = good.clone();
        newer[8..12].copy_from_slice(&2u32.to_le_bytes());
        assert!(refusal(&resum(newer)).contains("checkpoint format 2, expected 1"));
        let mut reserved = good.clone();
        reserved[44] = 1;
        assert!(refusal(&resum(reserved)).contains("offset 44"));
        // More cells than the grid holds, consistently summed.
        let mut longer = good[..good.len() - 8].to_vec();
        longer.extend_from_slice(&[0u8; 16]);
        longer.extend_from_slice(&[0u8; 8]);
        assert!(refusal(&resum(longer)).contains("needs 24"));
    }

    #[test]
    fn every_corruption_is_refused_without_panicking() {
        let good = encode(&sample());
        // Every truncation, and every single flipped byte, is refused.
        for n in 0..good.len() {
            assert!(decode(&good[..n]).is_err(), "truncated to {n}");
        }
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] ^= 0x40;
            assert!(decode(&bad).is_err(), "byte {i} flipped");
        }
        assert!(decode(&[]).is_err());
        // A consistent checksum over invalid content (NaN density) is
        // refused by the validator.
        let mut c = sample();
        c.cells[3].density = f32::NAN;
        let Err(e) = decode(&encode(&c)) else {
            panic!("a NaN density was accepted");
        };
        assert!(format!("{e:#}").contains("cell 3"), "{e:#}");
        // A grid too large for its cells.
        let mut c = sample();
        c.grid.dims = [4, 3, 3];
        assert!(decode(&encode(&c)).is_err());
    }
}
