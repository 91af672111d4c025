//! Wire types: the exact bytes every peer exchanges (see `docs/ipc.md`).
//!
//! Every type is `#[repr(C)]`, holds only fixed-size primitives and arrays,
//! and carries an explicit, versioned iceoryx2 type name. Changing a layout
//! means new type names (`…v4`) **and** a new [`PROTOCOL_VERSION`]: iceoryx2
//! refuses a peer with a different type name or size, but reordered fields of
//! equal size would corrupt silently.

// SAFETY: the derive expands to `unsafe impl ZeroCopySend`. That promise
// (no pointers, no heap, position-independent, same layout in every process)
// holds because every field below is a primitive, an array of primitives or
// another such `#[repr(C)]` struct, and there are no padding-dependent
// invariants.
#![allow(unsafe_code)]

use iceoryx2::prelude::ZeroCopySend;

/// Version of the wire protocol. Every header carries it; a message with any
/// other value is refused. Every type name ends in `.v` and this number, so
/// a peer of another version is refused by iceoryx2 already when it opens a
/// service (`IncompatibleTypes`).
///
/// Version 2 added the [`Heartbeat`] service and [`SegmentHeader::daemon_id`];
/// version 3 the overload counters of [`StatusMessage`] (368 bytes, was 344);
/// version 4 [`SegmentHeader::layer_height_nm`] (the field that was
/// reserved, same size and offset).
pub const PROTOCOL_VERSION: u32 = 4;

/// [`FieldBlockHeader::flags`]: the last block the producer sends for this
/// generation (informative; completeness is decided by the block count).
pub const FLAG_END_OF_GENERATION: u32 = 1;
/// [`FieldBlockHeader::flags`]: the producer will send no further generation.
pub const FLAG_FINAL: u32 = 2;
/// Every defined flag bit; any other bit set is an error.
pub const FLAGS_KNOWN: u32 = FLAG_END_OF_GENERATION | FLAG_FINAL;

/// One element of a field block: density and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vdpg.Cell.v4")]
#[repr(C)]
pub struct Cell {
    /// Element density in `[0, 1]`.
    pub density: f32,
    /// Bi-directional orientation (any non-zero length; zero for void).
    pub orientation: [f32; 3],
}

/// User header of a field block (producer → daemon); the payload is
/// `block_dims[0]·block_dims[1]·block_dims[2]` [`Cell`]s, `x` fastest.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vdpg.FieldBlockHeader.v4")]
#[repr(C)]
pub struct FieldBlockHeader {
    /// Must equal [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Identifies the part / optimisation run; a new id starts a new field.
    pub field_id: u64,
    /// Generation (topology-optimisation iteration), increasing per field.
    pub generation: u64,
    /// Grid size in elements `[nx, ny, nz]`.
    pub grid_dims: [u32; 3],
    /// Index of this block within its generation, `< block_count`.
    pub block_index: u32,
    /// Edge of one cubic element (mm).
    pub element_size: f64,
    /// World position of the grid's minimum corner (mm).
    pub origin: [f64; 3],
    /// First element of the block `[ix, iy, iz]`.
    pub block_origin: [u32; 3],
    /// Size of the block in elements.
    pub block_dims: [u32; 3],
    /// Number of blocks that make up this generation.
    pub block_count: u32,
    /// Reserved, must be zero.
    pub reserved: u32,
}

/// One path point (world coordinates, mm). `f64`, not `f32`: the G-code
/// writes coordinates to 0.001 mm and accumulates extrusion from segment
/// lengths, and `f32` would change those digits, so the streamer's G-code
/// would no longer equal the in-process plan's.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vdpg.Point.v4")]
#[repr(C)]
pub struct Point {
    /// x (mm).
    pub x: f64,
    /// y (mm).
    pub y: f64,
    /// z (mm).
    pub z: f64,
}

/// [`SegmentHeader::op`]: a path was added; the payload is its points.
pub const OP_PATH_ADDED: u32 = 1;
/// [`SegmentHeader::op`]: the path `path_id` was removed; no payload.
pub const OP_PATH_REMOVED: u32 = 2;
/// [`SegmentHeader::op`]: plan generation `plan_generation` is complete and
/// consistent; `path_id` holds its path count; no payload.
pub const OP_GENERATION_COMPLETE: u32 = 3;
/// [`SegmentHeader::op`]: forget every path; a full snapshot follows (the
/// answer to a resync request). No payload.
pub const OP_RESET: u32 = 4;

/// User header of a segment message (daemon → streamers); the payload is
/// the path's points for [`OP_PATH_ADDED`], empty otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vdpg.SegmentHeader.v4")]
#[repr(C)]
pub struct SegmentHeader {
    /// Must equal [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// One of the `OP_*` values.
    pub op: u32,
    /// Sequence number: +1 per segment message of this daemon, from 1.
    pub sequence: u64,
    /// The plan generation this message belongs to (+1 per plan).
    pub plan_generation: u64,
    /// The field id the plan answers.
    pub field_id: u64,
    /// The field generation the plan answers.
    pub field_generation: u64,
    /// Path id (unique over the daemon's life), or the path count for
    /// [`OP_GENERATION_COMPLETE`].
    pub path_id: u64,
    /// Layer index of the path (0 for a non-planar path or no path).
    pub layer: u32,
    /// The layer height the plan is printed with, in nanometres: its layer
    /// lattice's (whole micrometres, so exact) or, for a volumetric plan,
    /// `d_sep·sin 60°` rounded; 0 only before the daemon's first plan.
    /// Every [`OP_PATH_ADDED`] and the
    /// [`OP_GENERATION_COMPLETE`] of one plan generation carry the same
    /// value; receivers ignore it on the other operations.
    pub layer_height_nm: u32,
    /// Identifies the daemon process that sent the message (a random value
    /// chosen at its start, never 0): sequence numbers are only comparable
    /// between messages of one daemon.
    pub daemon_id: u64,
}

/// The daemon's periodic heartbeat (daemon → streamers), on its own
/// latest-value service: safe overflow is **on** there, so a heartbeat
/// never blocks the daemon and a subscriber always holds the newest one.
///
/// It tells a streamer how far the segment stream has gone: the daemon
/// sends it after the segment messages it counts, so a streamer that reads
/// a heartbeat and then drains its segment buffer must have reached
/// `last_sequence`; if not, it missed the tail of a burst (it was stopped
/// while the daemon skipped it) and resyncs. A new `daemon_id` means the
/// daemon was restarted.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vdpg.Heartbeat.v4")]
#[repr(C)]
pub struct Heartbeat {
    /// Must equal [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// Reserved, must be zero.
    pub reserved: u32,
    /// The daemon's [`SegmentHeader::daemon_id`].
    pub daemon_id: u64,
    /// Sequence number of the last segment message sent (0: none yet).
    pub last_sequence: u64,
    /// Current plan generation (0: no plan yet).
    pub plan_generation: u64,
    /// Heartbeat counter, from 1.
    pub beat: u64,
}

/// [`ControlMessage::kind`]: "I am connected; answer with a
/// [`STATUS_READY`] carrying my nonce."
pub const CONTROL_HELLO: u32 = 1;
/// [`ControlMessage::kind`]: "send the whole current plan again" (a
/// streamer that started late or saw a gap). Also answered with
/// [`STATUS_READY`].
pub const CONTROL_RESYNC: u32 = 2;

/// A request to the daemon (any client → daemon).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("vdpg.ControlMessage.v4")]
#[repr(C)]
pub struct ControlMessage {
    /// Must equal [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// One of the `CONTROL_*` values.
    pub kind: u32,
    /// Chosen by the client; echoed in the daemon's [`STATUS_READY`].
    pub nonce: u64,
}

/// [`StatusMessage::kind`]: answer to a control message (`nonce` echoed).
pub const STATUS_READY: u32 = 1;
/// [`StatusMessage::kind`]: a generation was assembled and accepted.
pub const STATUS_ACCEPTED: u32 = 2;
/// [`StatusMessage::kind`]: a plan was published.
pub const STATUS_PLANNED: u32 = 3;
/// [`StatusMessage::kind`]: a block or generation was rejected; see
/// `message`.
pub const STATUS_REJECTED: u32 = 4;
/// [`StatusMessage::kind`]: the daemon is shutting down.
pub const STATUS_SHUTDOWN: u32 = 5;
/// [`StatusMessage::kind`]: an incomplete generation was abandoned (no
/// block of it for the daemon's assembly timeout); see `message`.
pub const STATUS_ABANDONED: u32 = 6;

/// Capacity of [`StatusMessage::message`] in bytes.
pub const STATUS_MESSAGE_BYTES: usize = 240;

/// The daemon's state after an event (daemon → anyone). Every message holds
/// the whole state, so a lost status message loses no information.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vdpg.StatusMessage.v4")]
#[repr(C)]
pub struct StatusMessage {
    /// Must equal [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// One of the `STATUS_*` values: the event that caused this message.
    pub kind: u32,
    /// The nonce answered ([`STATUS_READY`]), else 0.
    pub nonce: u64,
    /// Field id of the last accepted generation (0: none yet).
    pub accepted_field_id: u64,
    /// Last accepted field generation.
    pub accepted_generation: u64,
    /// Field id of the last rejected block or generation.
    pub rejected_field_id: u64,
    /// Generation of the last rejected block or generation.
    pub rejected_generation: u64,
    /// Current plan generation (0: no plan yet).
    pub plan_generation: u64,
    /// Paths in the current plan.
    pub path_count: u64,
    /// Time the last plan took (µs).
    pub plan_micros: u64,
    /// Blocks received in total.
    pub blocks_received: u64,
    /// Blocks or generations rejected in total.
    pub rejected_count: u64,
    /// Sequence number of the last segment message sent.
    pub last_sequence: u64,
    /// Length of the UTF-8 text in `message`.
    pub message_len: u32,
    /// Reserved, must be zero.
    pub reserved: u32,
    /// The last error (UTF-8, `message_len` bytes, rest zero).
    pub message: [u8; STATUS_MESSAGE_BYTES],
    /// Complete generations accepted but never planned because a newer one
    /// was already complete when the planner became free (coalesced).
    pub coalesced_count: u64,
    /// Incomplete generations given up (their producer vanished or another
    /// producer took over, or no block came for the assembly timeout).
    pub abandoned_count: u64,
    /// Blocks rejected for exceeding the daemon's size limits (also counted
    /// in `rejected_count`).
    pub oversize_count: u64,
}

impl Default for StatusMessage {
    fn default() -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            kind: 0,
            nonce: 0,
            accepted_field_id: 0,
            accepted_generation: 0,
            rejected_field_id: 0,
            rejected_generation: 0,
            plan_generation: 0,
            path_count: 0,
            plan_micros: 0,
            blocks_received: 0,
            rejected_count: 0,
            last_sequence: 0,
            message_len: 0,
            reserved: 0,
            message: [0; STATUS_MESSAGE_BYTES],
            coalesced_count: 0,
            abandoned_count: 0,
            oversize_count: 0,
        }
    }
}

impl StatusMessage {
    /// Stores `text`, cut at a character boundary to fit
    /// [`STATUS_MESSAGE_BYTES`].
    pub fn set_message(&mut self, text: &str) {
        let mut end = text.len().min(STATUS_MESSAGE_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.message = [0; STATUS_MESSAGE_BYTES];
        self.message[..end].copy_from_slice(&text.as_bytes()[..end]);
        self.message_len = end as u32;
    }

    /// The text in `message` (lossy: a peer may send invalid UTF-8, and an
    /// out-of-range length is clamped).
    pub fn message_text(&self) -> String {
        let n = (self.message_len as usize).min(STATUS_MESSAGE_BYTES);
        String::from_utf8_lossy(&self.message[..n]).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    /// The sizes and offsets `docs/ipc.md` promises.
    #[test]
    fn layouts_match_the_spec() {
        assert_eq!((size_of::<Cell>(), align_of::<Cell>()), (16, 4));
        assert_eq!((size_of::<Point>(), align_of::<Point>()), (24, 8));
        assert_eq!(size_of::<FieldBlockHeader>(), 104);
        assert_eq!(align_of::<FieldBlockHeader>(), 8);
        assert_eq!(offset_of!(FieldBlockHeader, field_id), 8);
        assert_eq!(offset_of!(FieldBlockHeader, generation), 16);
        assert_eq!(offset_of!(FieldBlockHeader, grid_dims), 24);
        assert_eq!(offset_of!(FieldBlockHeader, block_index), 36);
        assert_eq!(offset_of!(FieldBlockHeader, element_size), 40);
        assert_eq!(offset_of!(FieldBlockHeader, origin), 48);
        assert_eq!(offset_of!(FieldBlockHeader, block_origin), 72);
        assert_eq!(offset_of!(FieldBlockHeader, block_dims), 84);
        assert_eq!(offset_of!(FieldBlockHeader, block_count), 96);
        assert_eq!(offset_of!(FieldBlockHeader, reserved), 100);
        assert_eq!(size_of::<SegmentHeader>(), 64);
        assert_eq!(offset_of!(SegmentHeader, layer_height_nm), 52);
        assert_eq!(offset_of!(SegmentHeader, daemon_id), 56);
        assert_eq!((size_of::<Heartbeat>(), align_of::<Heartbeat>()), (40, 8));
        assert_eq!(offset_of!(Heartbeat, daemon_id), 8);
        assert_eq!(offset_of!(Heartbeat, last_sequence), 16);
        assert_eq!(offset_of!(Heartbeat, plan_generation), 24);
        assert_eq!(offset_of!(Heartbeat, beat), 32);
        assert_eq!(offset_of!(SegmentHeader, sequence), 8);
        assert_eq!(offset_of!(SegmentHeader, plan_generation), 16);
        assert_eq!(offset_of!(SegmentHeader, field_id), 24);
        assert_eq!(offset_of!(SegmentHeader, field_generation), 32);
        assert_eq!(offset_of!(SegmentHeader, path_id), 40);
        assert_eq!(offset_of!(SegmentHeader, layer), 48);
        assert_eq!(size_of::<ControlMessage>(), 16);
        assert_eq!(size_of::<StatusMessage>(), 368);
        assert_eq!(offset_of!(StatusMessage, coalesced_count), 344);
        assert_eq!(offset_of!(StatusMessage, abandoned_count), 352);
        assert_eq!(offset_of!(StatusMessage, oversize_count), 360);
        assert_eq!(offset_of!(StatusMessage, message_len), 96);
        assert_eq!(offset_of!(StatusMessage, message), 104);
    }

    #[test]
    fn status_message_text_is_cut_at_a_char_boundary() {
        let mut s = StatusMessage::default();
        let long = "é".repeat(200); // 400 bytes
        s.set_message(&long);
        assert!(s.message_len as usize <= STATUS_MESSAGE_BYTES);
        assert_eq!(s.message_len % 2, 0);
        assert!(s.message_text().chars().all(|c| c == 'é'));
        s.message_len = u32::MAX; // a hostile peer
        assert_eq!(s.message_text().len(), STATUS_MESSAGE_BYTES);
    }
}
