/*
 * vdpg_ipc.h - the vdpg shared-memory pipeline protocol, version 4, in C11.
 *
 * The reference definition for C and C++ peers: every type of
 * ipc/src/wire.rs with the same field order, sizes and iceoryx2 type names,
 * and the protocol constants. docs/ipc.md is the contract (services, flow,
 * handshake, sequence numbers, resync); examples/python/vdpg_wire.py is the
 * same definition as Python ctypes. tests/integration/wire_layout.rs checks
 * the numbers in the VDPG_ASSERT_* lines below and the constants against
 * the Rust types and compiles this header, so the static asserts also hold
 * for the C compiler.
 *
 * Byte order: the host's (little-endian on every supported target); f32 and
 * f64 are IEEE 754 binary32 / binary64. No struct has padding the asserts
 * do not show.
 */
#ifndef VDPG_IPC_H
#define VDPG_IPC_H

#include <stddef.h>
#include <stdint.h>

#define VDPG_PROTOCOL_VERSION 4u

/* vdpg_FieldBlockHeader.flags */
#define VDPG_FLAG_END_OF_GENERATION 1u
#define VDPG_FLAG_FINAL 2u
#define VDPG_FLAGS_KNOWN 3u

/* vdpg_SegmentHeader.op */
#define VDPG_OP_PATH_ADDED 1u
#define VDPG_OP_PATH_REMOVED 2u
#define VDPG_OP_GENERATION_COMPLETE 3u
#define VDPG_OP_RESET 4u

/* vdpg_ControlMessage.kind */
#define VDPG_CONTROL_HELLO 1u
#define VDPG_CONTROL_RESYNC 2u

/* vdpg_StatusMessage.kind */
#define VDPG_STATUS_READY 1u
#define VDPG_STATUS_ACCEPTED 2u
#define VDPG_STATUS_PLANNED 3u
#define VDPG_STATUS_REJECTED 4u
#define VDPG_STATUS_SHUTDOWN 5u
/* an incomplete generation was given up: */
#define VDPG_STATUS_ABANDONED 6u

#define VDPG_STATUS_MESSAGE_BYTES 240u

/* iceoryx2 type names (the Rust #[type_name]); a service opened with
 * another name is refused with IncompatibleTypes. */
#define VDPG_TYPE_NAME_Cell "vdpg.Cell.v4"
#define VDPG_TYPE_NAME_FieldBlockHeader "vdpg.FieldBlockHeader.v4"
#define VDPG_TYPE_NAME_Point "vdpg.Point.v4"
#define VDPG_TYPE_NAME_SegmentHeader "vdpg.SegmentHeader.v4"
#define VDPG_TYPE_NAME_Heartbeat "vdpg.Heartbeat.v4"
#define VDPG_TYPE_NAME_ControlMessage "vdpg.ControlMessage.v4"
#define VDPG_TYPE_NAME_StatusMessage "vdpg.StatusMessage.v4"

/* One element of a field block: density in [0, 1] and a bi-directional
 * orientation (any non-zero length; zero for void). */
typedef struct vdpg_Cell {
    float density;
    float orientation[3];
} vdpg_Cell;

/* User header of a field block (producer -> daemon); the payload is
 * block_dims[0] * block_dims[1] * block_dims[2] cells, x fastest. */
typedef struct vdpg_FieldBlockHeader {
    uint32_t protocol_version; /* VDPG_PROTOCOL_VERSION */
    uint32_t flags;            /* VDPG_FLAG_* */
    uint64_t field_id;         /* the part / run */
    uint64_t generation;       /* increases per field id */
    uint32_t grid_dims[3];     /* [nx, ny, nz] */
    uint32_t block_index;      /* < block_count */
    double element_size;       /* mm, > 0 */
    double origin[3];          /* mm, grid minimum corner */
    uint32_t block_origin[3];  /* first element [ix, iy, iz] */
    uint32_t block_dims[3];    /* block size in elements */
    uint32_t block_count;      /* blocks of this generation */
    uint32_t reserved;         /* 0 */
} vdpg_FieldBlockHeader;

/* One path point, world coordinates in mm. */
typedef struct vdpg_Point {
    double x;
    double y;
    double z;
} vdpg_Point;

/* User header of a segment message (daemon -> streamers). */
typedef struct vdpg_SegmentHeader {
    uint32_t protocol_version;
    uint32_t op;               /* VDPG_OP_* */
    uint64_t sequence;         /* 1, 2, 3, ... per daemon */
    uint64_t plan_generation;
    uint64_t field_id;
    uint64_t field_generation;
    uint64_t path_id;          /* path count for VDPG_OP_GENERATION_COMPLETE */
    uint32_t layer;
    uint32_t layer_height_nm;  /* the plan's layer height (nm); 0: no plan yet */
    uint64_t daemon_id;        /* never 0 */
} vdpg_SegmentHeader;

/* The daemon's latest-value heartbeat (daemon -> streamers). */
typedef struct vdpg_Heartbeat {
    uint32_t protocol_version;
    uint32_t reserved;         /* 0 */
    uint64_t daemon_id;
    uint64_t last_sequence;
    uint64_t plan_generation;
    uint64_t beat;
} vdpg_Heartbeat;

/* A request to the daemon (any client -> daemon). */
typedef struct vdpg_ControlMessage {
    uint32_t protocol_version;
    uint32_t kind;             /* VDPG_CONTROL_* */
    uint64_t nonce;            /* echoed in the VDPG_STATUS_READY answer */
} vdpg_ControlMessage;

/* The daemon's whole state after an event (daemon -> anyone). */
typedef struct vdpg_StatusMessage {
    uint32_t protocol_version;
    uint32_t kind;             /* VDPG_STATUS_* */
    uint64_t nonce;
    uint64_t accepted_field_id;
    uint64_t accepted_generation;
    uint64_t rejected_field_id;
    uint64_t rejected_generation;
    uint64_t plan_generation;
    uint64_t path_count;
    uint64_t plan_micros;
    uint64_t blocks_received;
    uint64_t rejected_count;
    uint64_t last_sequence;
    uint32_t message_len;      /* <= VDPG_STATUS_MESSAGE_BYTES */
    uint32_t reserved;         /* 0 */
    uint8_t message[VDPG_STATUS_MESSAGE_BYTES]; /* UTF-8, zero-padded */
    uint64_t coalesced_count;  /* accepted, never planned (a newer one was complete) */
    uint64_t abandoned_count;  /* incomplete generations given up */
    uint64_t oversize_count;   /* blocks over the daemon's size limits */
} vdpg_StatusMessage;

/* Layout checks: size and alignment of every type, offset and size of
 * every field. One assert per line, in the form the layout test parses. */
#ifdef __cplusplus /* also usable from C++11 */
#define VDPG_STATIC_ASSERT(c, m) static_assert(c, m)
#define VDPG_ALIGNOF(T) alignof(T)
#else
#define VDPG_STATIC_ASSERT(c, m) _Static_assert(c, m)
#define VDPG_ALIGNOF(T) _Alignof(T)
#endif
#define VDPG_ASSERT_SIZE(T, size, align) \
    VDPG_STATIC_ASSERT(sizeof(T) == (size) && VDPG_ALIGNOF(T) == (align), #T ": size or alignment")
#define VDPG_ASSERT_FIELD(T, f, off, sz) \
    VDPG_STATIC_ASSERT(offsetof(T, f) == (off) && sizeof(((T *)0)->f) == (sz), #T "." #f)

VDPG_ASSERT_SIZE(vdpg_Cell, 16, 4);
VDPG_ASSERT_FIELD(vdpg_Cell, density, 0, 4);
VDPG_ASSERT_FIELD(vdpg_Cell, orientation, 4, 12);

VDPG_ASSERT_SIZE(vdpg_FieldBlockHeader, 104, 8);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, protocol_version, 0, 4);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, flags, 4, 4);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, field_id, 8, 8);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, generation, 16, 8);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, grid_dims, 24, 12);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, block_index, 36, 4);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, element_size, 40, 8);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, origin, 48, 24);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, block_origin, 72, 12);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, block_dims, 84, 12);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, block_count, 96, 4);
VDPG_ASSERT_FIELD(vdpg_FieldBlockHeader, reserved, 100, 4);

VDPG_ASSERT_SIZE(vdpg_Point, 24, 8);
VDPG_ASSERT_FIELD(vdpg_Point, x, 0, 8);
VDPG_ASSERT_FIELD(vdpg_Point, y, 8, 8);
VDPG_ASSERT_FIELD(vdpg_Point, z, 16, 8);

VDPG_ASSERT_SIZE(vdpg_SegmentHeader, 64, 8);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, protocol_version, 0, 4);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, op, 4, 4);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, sequence, 8, 8);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, plan_generation, 16, 8);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, field_id, 24, 8);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, field_generation, 32, 8);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, path_id, 40, 8);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, layer, 48, 4);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, layer_height_nm, 52, 4);
VDPG_ASSERT_FIELD(vdpg_SegmentHeader, daemon_id, 56, 8);

VDPG_ASSERT_SIZE(vdpg_Heartbeat, 40, 8);
VDPG_ASSERT_FIELD(vdpg_Heartbeat, protocol_version, 0, 4);
VDPG_ASSERT_FIELD(vdpg_Heartbeat, reserved, 4, 4);
VDPG_ASSERT_FIELD(vdpg_Heartbeat, daemon_id, 8, 8);
VDPG_ASSERT_FIELD(vdpg_Heartbeat, last_sequence, 16, 8);
VDPG_ASSERT_FIELD(vdpg_Heartbeat, plan_generation, 24, 8);
VDPG_ASSERT_FIELD(vdpg_Heartbeat, beat, 32, 8);

VDPG_ASSERT_SIZE(vdpg_ControlMessage, 16, 8);
VDPG_ASSERT_FIELD(vdpg_ControlMessage, protocol_version, 0, 4);
VDPG_ASSERT_FIELD(vdpg_ControlMessage, kind, 4, 4);
VDPG_ASSERT_FIELD(vdpg_ControlMessage, nonce, 8, 8);

VDPG_ASSERT_SIZE(vdpg_StatusMessage, 368, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, protocol_version, 0, 4);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, kind, 4, 4);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, nonce, 8, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, accepted_field_id, 16, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, accepted_generation, 24, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, rejected_field_id, 32, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, rejected_generation, 40, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, plan_generation, 48, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, path_count, 56, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, plan_micros, 64, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, blocks_received, 72, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, rejected_count, 80, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, last_sequence, 88, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, message_len, 96, 4);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, reserved, 100, 4);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, message, 104, 240);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, coalesced_count, 344, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, abandoned_count, 352, 8);
VDPG_ASSERT_FIELD(vdpg_StatusMessage, oversize_count, 360, 8);

#endif /* VDPG_IPC_H */
