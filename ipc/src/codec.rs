//! The wire bytes of every message, encoded and decoded field by field
//! (little-endian, the offsets of `docs/ipc.md`): what a transport other
//! than shared memory carries — the Zenoh bridge (`vdpg bridge`) sends
//! exactly these bytes, so the one wire specification stays the contract.
//! Decoding checks sizes only; the receiving peer validates the content
//! as it would from shared memory ([`crate::validate`]).

use crate::wire::{
    Cell, ControlMessage, FieldBlockHeader, Heartbeat, Point, SegmentHeader, StatusMessage,
    STATUS_MESSAGE_BYTES,
};
use thiserror::Error;

/// Size of a [`FieldBlockHeader`] on the wire.
pub const BLOCK_HEADER_BYTES: usize = 104;
/// Size of a [`Cell`] on the wire.
pub const CELL_BYTES: usize = 16;
/// Size of a [`SegmentHeader`] on the wire.
pub const SEGMENT_HEADER_BYTES: usize = 64;
/// Size of a [`Point`] on the wire.
pub const POINT_BYTES: usize = 24;
/// Size of a [`ControlMessage`] on the wire.
pub const CONTROL_BYTES: usize = 16;
/// Size of a [`Heartbeat`] on the wire.
pub const HEARTBEAT_BYTES: usize = 40;
/// Size of a [`StatusMessage`] on the wire.
pub const STATUS_BYTES: usize = 368;

/// Bytes that are not a message of the kind expected.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CodecError {
    /// A fixed-size message of another size.
    #[error("a {what} is {expected} bytes, got {got}")]
    Size {
        /// The message kind.
        what: &'static str,
        /// Its wire size.
        expected: usize,
        /// The bytes given.
        got: usize,
    },
    /// A header and items whose bytes do not divide into whole items.
    #[error("a {what} is a {header}-byte header and {item}-byte items, got {got} bytes")]
    Items {
        /// The message kind.
        what: &'static str,
        /// Header size.
        header: usize,
        /// Item size.
        item: usize,
        /// The bytes given.
        got: usize,
    },
}

/// Appends little-endian values.
struct Out(Vec<u8>);

impl Out {
    fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f32(&mut self, v: f32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32x3(&mut self, v: [u32; 3]) -> &mut Self {
        v.iter().for_each(|&x| {
            self.u32(x);
        });
        self
    }
    fn f64x3(&mut self, v: [f64; 3]) -> &mut Self {
        v.iter().for_each(|&x| {
            self.f64(x);
        });
        self
    }
}

/// Reads little-endian values in order from bytes whose length was
/// checked by the caller.
struct In<'a>(&'a [u8]);

impl In<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("split at N")
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn u32x3(&mut self) -> [u32; 3] {
        [self.u32(), self.u32(), self.u32()]
    }
    fn f64x3(&mut self) -> [f64; 3] {
        [self.f64(), self.f64(), self.f64()]
    }
}

fn fixed<'a>(what: &'static str, bytes: &'a [u8], expected: usize) -> Result<In<'a>, CodecError> {
    if bytes.len() == expected {
        Ok(In(bytes))
    } else {
        Err(CodecError::Size {
            what,
            expected,
            got: bytes.len(),
        })
    }
}

fn items<'a>(
    what: &'static str,
    bytes: &'a [u8],
    header: usize,
    item: usize,
) -> Result<(In<'a>, usize), CodecError> {
    if bytes.len() < header || !(bytes.len() - header).is_multiple_of(item) {
        return Err(CodecError::Items {
            what,
            header,
            item,
            got: bytes.len(),
        });
    }
    Ok((In(bytes), (bytes.len() - header) / item))
}

/// A field block: its header's 104 bytes, then 16 bytes per cell.
pub fn encode_block(h: &FieldBlockHeader, cells: &[Cell]) -> Vec<u8> {
    let mut o = Out(Vec::with_capacity(
        BLOCK_HEADER_BYTES + CELL_BYTES * cells.len(),
    ));
    o.u32(h.protocol_version)
        .u32(h.flags)
        .u64(h.field_id)
        .u64(h.generation)
        .u32x3(h.grid_dims)
        .u32(h.block_index)
        .f64(h.element_size)
        .f64x3(h.origin)
        .u32x3(h.block_origin)
        .u32x3(h.block_dims)
        .u32(h.block_count)
        .u32(h.reserved);
    for c in cells {
        o.f32(c.density)
            .f32(c.orientation[0])
            .f32(c.orientation[1])
            .f32(c.orientation[2]);
    }
    o.0
}

/// The inverse of [`encode_block`].
pub fn decode_block(bytes: &[u8]) -> Result<(FieldBlockHeader, Vec<Cell>), CodecError> {
    let (mut r, n) = items("field block", bytes, BLOCK_HEADER_BYTES, CELL_BYTES)?;
    let h = FieldBlockHeader {
        protocol_version: r.u32(),
        flags: r.u32(),
        field_id: r.u64(),
        generation: r.u64(),
        grid_dims: r.u32x3(),
        block_index: r.u32(),
        element_size: r.f64(),
        origin: r.f64x3(),
        block_origin: r.u32x3(),
        block_dims: r.u32x3(),
        block_count: r.u32(),
        reserved: r.u32(),
    };
    let cells = (0..n)
        .map(|_| Cell {
            density: r.f32(),
            orientation: [r.f32(), r.f32(), r.f32()],
        })
        .collect();
    Ok((h, cells))
}

/// A segment message: its header's 64 bytes, then 24 bytes per point.
pub fn encode_segment(h: &SegmentHeader, points: &[Point]) -> Vec<u8> {
    let mut o = Out(Vec::with_capacity(
        SEGMENT_HEADER_BYTES + POINT_BYTES * points.len(),
    ));
    o.u32(h.protocol_version)
        .u32(h.op)
        .u64(h.sequence)
        .u64(h.plan_generation)
        .u64(h.field_id)
        .u64(h.field_generation)
        .u64(h.path_id)
        .u32(h.layer)
        .u32(h.layer_height_nm)
        .u64(h.daemon_id);
    for p in points {
        o.f64(p.x).f64(p.y).f64(p.z);
    }
    o.0
}

/// The inverse of [`encode_segment`].
pub fn decode_segment(bytes: &[u8]) -> Result<(SegmentHeader, Vec<Point>), CodecError> {
    let (mut r, n) = items("segment message", bytes, SEGMENT_HEADER_BYTES, POINT_BYTES)?;
    let h = SegmentHeader {
        protocol_version: r.u32(),
        op: r.u32(),
        sequence: r.u64(),
        plan_generation: r.u64(),
        field_id: r.u64(),
        field_generation: r.u64(),
        path_id: r.u64(),
        layer: r.u32(),
        layer_height_nm: r.u32(),
        daemon_id: r.u64(),
    };
    let points = (0..n)
        .map(|_| Point {
            x: r.f64(),
            y: r.f64(),
            z: r.f64(),
        })
        .collect();
    Ok((h, points))
}

/// A control message's 16 bytes.
pub fn encode_control(m: &ControlMessage) -> Vec<u8> {
    let mut o = Out(Vec::with_capacity(CONTROL_BYTES));
    o.u32(m.protocol_version).u32(m.kind).u64(m.nonce);
    o.0
}

/// The inverse of [`encode_control`].
pub fn decode_control(bytes: &[u8]) -> Result<ControlMessage, CodecError> {
    let mut r = fixed("control message", bytes, CONTROL_BYTES)?;
    Ok(ControlMessage {
        protocol_version: r.u32(),
        kind: r.u32(),
        nonce: r.u64(),
    })
}

/// A heartbeat's 40 bytes.
pub fn encode_heartbeat(m: &Heartbeat) -> Vec<u8> {
    let mut o = Out(Vec::with_capacity(HEARTBEAT_BYTES));
    o.u32(m.protocol_version)
        .u32(m.reserved)
        .u64(m.daemon_id)
        .u64(m.last_sequence)
        .u64(m.plan_generation)
        .u64(m.beat);
    o.0
}

/// The inverse of [`encode_heartbeat`].
pub fn decode_heartbeat(bytes: &[u8]) -> Result<Heartbeat, CodecError> {
    let mut r = fixed("heartbeat", bytes, HEARTBEAT_BYTES)?;
    Ok(Heartbeat {
        protocol_version: r.u32(),
        reserved: r.u32(),
        daemon_id: r.u64(),
        last_sequence: r.u64(),
        plan_generation: r.u64(),
        beat: r.u64(),
    })
}

/// A status message's 368 bytes.
pub fn encode_status(m: &StatusMessage) -> Vec<u8> {
    let mut o = Out(Vec::with_capacity(STATUS_BYTES));
    o.u32(m.protocol_version)
        .u32(m.kind)
        .u64(m.nonce)
        .u64(m.accepted_field_id)
        .u64(m.accepted_generation)
        .u64(m.rejected_field_id)
        .u64(m.rejected_generation)
        .u64(m.plan_generation)
        .u64(m.path_count)
        .u64(m.plan_micros)
        .u64(m.blocks_received)
        .u64(m.rejected_count)
        .u64(m.last_sequence)
        .u32(m.message_len)
        .u32(m.reserved);
    o.0.extend_from_slice(&m.message);
    o.u64(m.coalesced_count)
        .u64(m.abandoned_count)
        .u64(m.oversize_count);
    o.0
}

/// The inverse of [`encode_status`].
pub fn decode_status(bytes: &[u8]) -> Result<StatusMessage, CodecError> {
    let mut r = fixed("status message", bytes, STATUS_BYTES)?;
    Ok(StatusMessage {
        protocol_version: r.u32(),
        kind: r.u32(),
        nonce: r.u64(),
        accepted_field_id: r.u64(),
        accepted_generation: r.u64(),
        rejected_field_id: r.u64(),
        rejected_generation: r.u64(),
        plan_generation: r.u64(),
        path_count: r.u64(),
        plan_micros: r.u64(),
        blocks_received: r.u64(),
        rejected_count: r.u64(),
        last_sequence: r.u64(),
        message_len: r.u32(),
        reserved: r.u32(),
        message: r.take::<STATUS_MESSAGE_BYTES>(),
        coalesced_count: r.u64(),
        abandoned_count: r.u64(),
        oversize_count: r.u64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    /// Every byte of `bytes` from `at` for `n` bytes equals `value`'s
    /// little-endian bytes.
    fn at(bytes: &[u8], offset: usize, value: &[u8]) {
        assert_eq!(&bytes[offset..offset + value.len()], value, "at {offset}");
    }

    /// The encoders write each field at the offset the `#[repr(C)]` type
    /// has it (which `docs_tables_match_the_wire_types` ties to
    /// docs/ipc.md), the sizes are the types', and decoding inverts.
    #[test]
    fn each_field_lies_where_the_type_has_it_and_round_trips() {
        let h = FieldBlockHeader {
            protocol_version: 0x0102_0304,
            flags: 5,
            field_id: 6,
            generation: 7,
            grid_dims: [8, 9, 10],
            block_index: 11,
            element_size: 12.5,
            origin: [13.0, 14.0, 15.0],
            block_origin: [16, 17, 18],
            block_dims: [19, 20, 21],
            block_count: 22,
            reserved: 23,
        };
        let cells = [
            Cell {
                density: 0.5,
                orientation: [1.0, 2.0, 3.0],
            },
            Cell {
                density: 0.25,
                orientation: [-1.0, 0.0, 4.0],
            },
        ];
        let b = encode_block(&h, &cells);
        assert_eq!(size_of::<FieldBlockHeader>(), BLOCK_HEADER_BYTES);
        assert_eq!(size_of::<Cell>(), CELL_BYTES);
        assert_eq!(b.len(), BLOCK_HEADER_BYTES + 2 * CELL_BYTES);
        at(
            &b,
            offset_of!(FieldBlockHeader, generation),
            &7u64.to_le_bytes(),
        );
        at(
            &b,
            offset_of!(FieldBlockHeader, element_size),
            &12.5f64.to_le_bytes(),
        );
        at(
            &b,
            offset_of!(FieldBlockHeader, block_count),
            &22u32.to_le_bytes(),
        );
        at(
            &b,
            offset_of!(FieldBlockHeader, reserved),
            &23u32.to_le_bytes(),
        );
        at(
            &b,
            BLOCK_HEADER_BYTES + CELL_BYTES + offset_of!(Cell, orientation) + 8,
            &4f32.to_le_bytes(),
        );
        assert_eq!(decode_block(&b).unwrap(), (h, cells.to_vec()));

        let s = SegmentHeader {
            protocol_version: 1,
            op: 2,
            sequence: 3,
            plan_generation: 4,
            field_id: 5,
            field_generation: 6,
            path_id: 7,
            layer: 8,
            layer_height_nm: 9,
            daemon_id: 10,
        };
        let points = [Point {
            x: 1.5,
            y: -2.5,
            z: 3.25,
        }];
        let b = encode_segment(&s, &points);
        assert_eq!(size_of::<SegmentHeader>(), SEGMENT_HEADER_BYTES);
        assert_eq!(size_of::<Point>(), POINT_BYTES);
        at(
            &b,
            offset_of!(SegmentHeader, layer_height_nm),
            &9u32.to_le_bytes(),
        );
        at(
            &b,
            offset_of!(SegmentHeader, daemon_id),
            &10u64.to_le_bytes(),
        );
        at(
            &b,
            SEGMENT_HEADER_BYTES + offset_of!(Point, z),
            &3.25f64.to_le_bytes(),
        );
        assert_eq!(decode_segment(&b).unwrap(), (s, points.to_vec()));

        let c = ControlMessage {
            protocol_version: 1,
            kind: 2,
            nonce: 0xdead_beef,
        };
        let b = encode_control(&c);
        assert_eq!(size_of::<ControlMessage>(), CONTROL_BYTES);
        at(
            &b,
            offset_of!(ControlMessage, nonce),
            &0xdead_beefu64.to_le_bytes(),
        );
        assert_eq!(decode_control(&b).unwrap(), c);

        let hb = Heartbeat {
            protocol_version: 1,
            reserved: 2,
            daemon_id: 3,
            last_sequence: 4,
            plan_generation: 5,
            beat: 6,
        };
        let b = encode_heartbeat(&hb);
        assert_eq!(size_of::<Heartbeat>(), HEARTBEAT_BYTES);
        at(&b, offset_of!(Heartbeat, beat), &6u64.to_le_bytes());
        assert_eq!(decode_heartbeat(&b).unwrap(), hb);

        let mut st = StatusMessage {
            protocol_version: 1,
            kind: 2,
            nonce: 3,
            accepted_field_id: 4,
            accepted_generation: 5,
            rejected_field_id: 6,
            rejected_generation: 7,
            plan_generation: 8,
            path_count: 9,
            plan_micros: 10,
            blocks_received: 11,
            rejected_count: 12,
            last_sequence: 13,
            coalesced_count: 14,
            abandoned_count: 15,
            oversize_count: 16,
            ..StatusMessage::default()
        };
        st.set_message("über 240 bytes? no");
        let b = encode_status(&st);
        assert_eq!(size_of::<StatusMessage>(), STATUS_BYTES);
        at(
            &b,
            offset_of!(StatusMessage, message_len),
            &st.message_len.to_le_bytes(),
        );
        at(&b, offset_of!(StatusMessage, message), &st.message[..8]);
        at(
            &b,
            offset_of!(StatusMessage, coalesced_count),
            &14u64.to_le_bytes(),
        );
        at(
            &b,
            offset_of!(StatusMessage, oversize_count),
            &16u64.to_le_bytes(),
        );
        assert_eq!(decode_status(&b).unwrap(), st);
    }

    #[test]
    fn wrong_sizes_are_refused_with_the_sizes() {
        assert_eq!(
            decode_control(&[0; 15]),
            Err(CodecError::Size {
                what: "control message",
                expected: 16,
                got: 15
            })
        );
        assert!(decode_status(&[0; 367]).is_err());
        assert!(decode_heartbeat(&[0; 41]).is_err());
        assert!(decode_block(&[0; 103]).is_err());
        assert!(decode_block(&[0; 104 + 15]).is_err());
        assert_eq!(decode_block(&[0; 104]).unwrap().1.len(), 0);
        let e = decode_segment(&[0; 64 + 25]).unwrap_err();
        assert!(
            e.to_string().contains("64-byte header and 24-byte items"),
            "{e}"
        );
    }
}
