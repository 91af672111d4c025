//! Fuzz target bodies for the message validators: raw bytes, laid out as
//! the wire types lie in shared memory (`docs/ipc.md`, little-endian),
//! decoded field by field and handed to the validators. The cargo-fuzz
//! crate (`fuzz/`) and the stable corpus-replay test call these same
//! functions. Not part of the API.

use super::{
    block_indices, element_count, validate_block, validate_control, validate_heartbeat,
    validate_segment,
};
use crate::wire::{
    Cell, ControlMessage, FieldBlockHeader, Heartbeat, Point, SegmentHeader, StatusMessage,
    STATUS_MESSAGE_BYTES,
};

/// Little-endian reads at fixed offsets; bytes past the end read as zero,
/// so a short input is a header with trailing zero fields.
struct Le<'a>(&'a [u8]);

impl Le<'_> {
    fn bytes<const N: usize>(&self, at: usize) -> [u8; N] {
        let mut a = [0u8; N];
        for (k, b) in a.iter_mut().enumerate() {
            *b = at
                .checked_add(k)
                .and_then(|i| self.0.get(i))
                .copied()
                .unwrap_or(0);
        }
        a
    }
    fn u32(&self, at: usize) -> u32 {
        u32::from_le_bytes(self.bytes(at))
    }
    fn u64(&self, at: usize) -> u64 {
        u64::from_le_bytes(self.bytes(at))
    }
    fn f32(&self, at: usize) -> f32 {
        f32::from_le_bytes(self.bytes(at))
    }
    fn f64(&self, at: usize) -> f64 {
        f64::from_le_bytes(self.bytes(at))
    }
    fn u32x3(&self, at: usize) -> [u32; 3] {
        [self.u32(at), self.u32(at + 4), self.u32(at + 8)]
    }
    fn f64x3(&self, at: usize) -> [f64; 3] {
        [self.f64(at), self.f64(at + 8), self.f64(at + 16)]
    }
}

/// Size of a [`FieldBlockHeader`] on the wire.
pub const BLOCK_HEADER_BYTES: usize = 104;
/// Size of a [`SegmentHeader`] on the wire.
pub const SEGMENT_HEADER_BYTES: usize = 64;

/// A [`FieldBlockHeader`] from its wire bytes (offsets of `docs/ipc.md`).
pub fn block_header(bytes: &[u8]) -> FieldBlockHeader {
    let r = Le(bytes);
    FieldBlockHeader {
        protocol_version: r.u32(0),
        flags: r.u32(4),
        field_id: r.u64(8),
        generation: r.u64(16),
        grid_dims: r.u32x3(24),
        block_index: r.u32(36),
        element_size: r.f64(40),
        origin: r.f64x3(48),
        block_origin: r.u32x3(72),
        block_dims: r.u32x3(84),
        block_count: r.u32(96),
        reserved: r.u32(100),
    }
}

/// The wire bytes of `h` (the inverse of [`block_header`]), for seeds.
pub fn block_header_bytes(h: &FieldBlockHeader) -> Vec<u8> {
    let mut out = Vec::with_capacity(BLOCK_HEADER_BYTES);
    out.extend_from_slice(&h.protocol_version.to_le_bytes());
    out.extend_from_slice(&h.flags.to_le_bytes());
    out.extend_from_slice(&h.field_id.to_le_bytes());
    out.extend_from_slice(&h.generation.to_le_bytes());
    h.grid_dims
        .iter()
        .for_each(|d| out.extend_from_slice(&d.to_le_bytes()));
    out.extend_from_slice(&h.block_index.to_le_bytes());
    out.extend_from_slice(&h.element_size.to_le_bytes());
    h.origin
        .iter()
        .for_each(|d| out.extend_from_slice(&d.to_le_bytes()));
    h.block_origin
        .iter()
        .for_each(|d| out.extend_from_slice(&d.to_le_bytes()));
    h.block_dims
        .iter()
        .for_each(|d| out.extend_from_slice(&d.to_le_bytes()));
    out.extend_from_slice(&h.block_count.to_le_bytes());
    out.extend_from_slice(&h.reserved.to_le_bytes());
    out
}

/// A field block from raw bytes: the header's 104 bytes, then 16-byte
/// cells (a trailing partial cell is dropped). If [`validate_block`]
/// accepts it, every grid index the daemon would write must lie inside the
/// grid and there must be one per cell.
pub fn field_block(data: &[u8]) {
    let h = block_header(data);
    let body = data.get(BLOCK_HEADER_BYTES..).unwrap_or(&[]);
    let cells: Vec<Cell> = body
        .chunks_exact(16)
        .map(|c| {
            let r = Le(c);
            Cell {
                density: r.f32(0),
                orientation: [r.f32(4), r.f32(8), r.f32(12)],
            }
        })
        .collect();
    if validate_block(&h, &cells).is_ok() {
        let Some(elements) = element_count(h.grid_dims) else {
            panic!("accepted a block of an invalid grid {:?}", h.grid_dims);
        };
        let mut n = 0usize;
        for i in block_indices(&h) {
            assert!(
                (i as u64) < elements,
                "index {i} outside {elements} elements"
            );
            n += 1;
        }
        assert_eq!(n, cells.len(), "indices and cells differ in number");
    }
}

/// Segment, heartbeat, control and status messages from the same bytes:
/// a segment header (64 bytes) and 24-byte points after it; a heartbeat,
/// a control message and a status message from the leading bytes.
pub fn messages(data: &[u8]) {
    let r = Le(data);
    let seg = SegmentHeader {
        protocol_version: r.u32(0),
        op: r.u32(4),
        sequence: r.u64(8),
        plan_generation: r.u64(16),
        field_id: r.u64(24),
        field_generation: r.u64(32),
        path_id: r.u64(40),
        layer: r.u32(48),
        layer_height_nm: r.u32(52),
        daemon_id: r.u64(56),
    };
    let points: Vec<Point> = data
        .get(SEGMENT_HEADER_BYTES..)
        .unwrap_or(&[])
        .chunks_exact(24)
        .map(|c| {
            let p = Le(c);
            Point {
                x: p.f64(0),
                y: p.f64(8),
                z: p.f64(16),
            }
        })
        .collect();
    let _ = validate_segment(&seg, &points);
    let _ = validate_heartbeat(&Heartbeat {
        protocol_version: r.u32(0),
        reserved: r.u32(4),
        daemon_id: r.u64(8),
        last_sequence: r.u64(16),
        plan_generation: r.u64(24),
        beat: r.u64(32),
    });
    let _ = validate_control(&ControlMessage {
        protocol_version: r.u32(0),
        kind: r.u32(4),
        nonce: r.u64(8),
    });
    // A status message as a hostile daemon could fill it: the text is
    // read with an untrusted length.
    let status = StatusMessage {
        message_len: r.u32(96),
        message: r.bytes(104),
        ..StatusMessage::default()
    };
    let text = status.message_text();
    assert!(text.len() <= 3 * STATUS_MESSAGE_BYTES, "text too long");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::PROTOCOL_VERSION;

    #[test]
    fn header_bytes_round_trip() {
        let h = FieldBlockHeader {
            protocol_version: PROTOCOL_VERSION,
            flags: 1,
            field_id: 7,
            generation: 9,
            grid_dims: [4, 3, 2],
            block_index: 1,
            element_size: 0.5,
            origin: [1.0, -2.0, 3.5],
            block_origin: [2, 0, 1],
            block_dims: [2, 3, 1],
            block_count: 4,
            reserved: 0,
        };
        let b = block_header_bytes(&h);
        assert_eq!(b.len(), BLOCK_HEADER_BYTES);
        assert_eq!(block_header(&b), h);
    }
}
