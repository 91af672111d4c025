"""The vdpg wire protocol (version 4) as ctypes structures.

The reference definition for Python peers of the shared-memory pipeline:
every type of ``ipc/src/wire.rs`` with the same field order, sizes and
iceoryx2 type names, the constants, the service names under a prefix and
the service settings every peer must share. ``docs/ipc.md`` is the
contract; ``ipc/include/vdpg_ipc.h`` is the same definition in C, and
``tests/integration/wire_layout.rs`` checks all three against the Rust
types (``python3 vdpg_wire.py --layout`` prints what it compares).

This module needs only the standard library; the iceoryx2 bindings are
imported by the programs that talk to a daemon (``vdpg_producer.py``).
The iceoryx2 Python bindings call the static ``type_name()`` of a payload
or header class for the service's type name, which is what makes a Python
peer's types match the Rust ``#[type_name]``.
"""

import ctypes
import json
import re
import sys

#: Must be in every header; a message with another value is refused.
PROTOCOL_VERSION = 4

# FieldBlockHeader.flags
FLAG_END_OF_GENERATION = 1
FLAG_FINAL = 2
FLAGS_KNOWN = FLAG_END_OF_GENERATION | FLAG_FINAL

# SegmentHeader.op
OP_PATH_ADDED = 1
OP_PATH_REMOVED = 2
OP_GENERATION_COMPLETE = 3
OP_RESET = 4

# ControlMessage.kind
CONTROL_HELLO = 1
CONTROL_RESYNC = 2

# StatusMessage.kind
STATUS_READY = 1
STATUS_ACCEPTED = 2
STATUS_PLANNED = 3
STATUS_REJECTED = 4
STATUS_SHUTDOWN = 5
STATUS_ABANDONED = 6

#: Capacity of StatusMessage.message in bytes.
STATUS_MESSAGE_BYTES = 240

#: Largest grid the daemon accepts, in elements.
MAX_ELEMENTS = 1 << 24

# Service settings (ipc/src/transport.rs); a peer opening a service must
# ask for exactly these (asking for more fails, and a peer that creates the
# service first fixes them for everyone).
MAX_SUBSCRIBERS = 8
MAX_PUBLISHERS = 8
MAX_NODES = 32
BLOCK_BUFFER = 8
SEGMENT_BUFFER = 64
SMALL_BUFFER = 32
SEGMENT_PUBLISHERS = 2
HEARTBEAT_PUBLISHERS = 2
EVENT_MAX_NOTIFIERS = 2 * MAX_PUBLISHERS
EVENT_MAX_LISTENERS = MAX_SUBSCRIBERS
#: Seconds a full subscriber buffer is retried before a send fails.
BACKPRESSURE_TIMEOUT = 5.0
#: Longest pipeline prefix.
MAX_PREFIX_LEN = 24

_PREFIX = re.compile(r"^[A-Za-z0-9_-]{1,%d}$" % MAX_PREFIX_LEN)


def _named(name):
    """Class decorator: the iceoryx2 type name (the Rust ``#[type_name]``)."""

    def wrap(cls):
        cls.type_name = staticmethod(lambda: name)
        return cls

    return wrap


@_named("vdpg.Cell.v4")
class Cell(ctypes.Structure):
    """One element of a field block (16 bytes, align 4)."""

    _fields_ = [
        ("density", ctypes.c_float),
        ("orientation", ctypes.c_float * 3),
    ]


@_named("vdpg.FieldBlockHeader.v4")
class FieldBlockHeader(ctypes.Structure):
    """User header of a field block, producer -> daemon (104 bytes, align 8)."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("field_id", ctypes.c_uint64),
        ("generation", ctypes.c_uint64),
        ("grid_dims", ctypes.c_uint32 * 3),
        ("block_index", ctypes.c_uint32),
        ("element_size", ctypes.c_double),
        ("origin", ctypes.c_double * 3),
        ("block_origin", ctypes.c_uint32 * 3),
        ("block_dims", ctypes.c_uint32 * 3),
        ("block_count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]


@_named("vdpg.Point.v4")
class Point(ctypes.Structure):
    """One path point, mm (24 bytes, align 8)."""

    _fields_ = [
        ("x", ctypes.c_double),
        ("y", ctypes.c_double),
        ("z", ctypes.c_double),
    ]


@_named("vdpg.SegmentHeader.v4")
class SegmentHeader(ctypes.Structure):
    """User header of a segment message, daemon -> streamers (64 bytes)."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("op", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("plan_generation", ctypes.c_uint64),
        ("field_id", ctypes.c_uint64),
        ("field_generation", ctypes.c_uint64),
        ("path_id", ctypes.c_uint64),
        ("layer", ctypes.c_uint32),
        # The plan's layer height in nanometres; 0: no plan yet.
        ("layer_height_nm", ctypes.c_uint32),
        ("daemon_id", ctypes.c_uint64),
    ]


@_named("vdpg.Heartbeat.v4")
class Heartbeat(ctypes.Structure):
    """The daemon's latest-value heartbeat, daemon -> streamers (40 bytes)."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("daemon_id", ctypes.c_uint64),
        ("last_sequence", ctypes.c_uint64),
        ("plan_generation", ctypes.c_uint64),
        ("beat", ctypes.c_uint64),
    ]


@_named("vdpg.ControlMessage.v4")
class ControlMessage(ctypes.Structure):
    """A request to the daemon, any client -> daemon (16 bytes)."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("nonce", ctypes.c_uint64),
    ]


@_named("vdpg.StatusMessage.v4")
class StatusMessage(ctypes.Structure):
    """The daemon's whole state after an event, daemon -> anyone (368 bytes)."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("nonce", ctypes.c_uint64),
        ("accepted_field_id", ctypes.c_uint64),
        ("accepted_generation", ctypes.c_uint64),
        ("rejected_field_id", ctypes.c_uint64),
        ("rejected_generation", ctypes.c_uint64),
        ("plan_generation", ctypes.c_uint64),
        ("path_count", ctypes.c_uint64),
        ("plan_micros", ctypes.c_uint64),
        ("blocks_received", ctypes.c_uint64),
        ("rejected_count", ctypes.c_uint64),
        ("last_sequence", ctypes.c_uint64),
        ("message_len", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("message", ctypes.c_uint8 * STATUS_MESSAGE_BYTES),
        ("coalesced_count", ctypes.c_uint64),
        ("abandoned_count", ctypes.c_uint64),
        ("oversize_count", ctypes.c_uint64),
    ]

    def message_text(self):
        """The UTF-8 text in ``message`` (lossy; the length is clamped)."""
        n = min(self.message_len, STATUS_MESSAGE_BYTES)
        return bytes(self.message[:n]).decode("utf-8", "replace")


#: Every wire type, in the order of docs/ipc.md.
TYPES = [
    Cell,
    FieldBlockHeader,
    Point,
    SegmentHeader,
    Heartbeat,
    ControlMessage,
    StatusMessage,
]


class ServiceNames:
    """The service names of the pipeline ``prefix`` (docs/ipc.md, Services)."""

    def __init__(self, prefix):
        if not isinstance(prefix, str) or not _PREFIX.match(prefix):
            raise ValueError(
                "service prefix %r must be 1 to %d characters of [A-Za-z0-9_-]"
                % (prefix, MAX_PREFIX_LEN)
            )
        self.prefix = prefix
        #: The iceoryx2 config ``global.prefix`` of every node of the pipeline.
        self.file_prefix = "vdpg_%s_" % prefix
        self.field = prefix + "/field"
        self.segments = prefix + "/segments"
        self.control = prefix + "/control"
        self.status = prefix + "/status"
        self.heartbeat = prefix + "/heartbeat"
        self.to_daemon = prefix + "/to-daemon"
        self.from_daemon = prefix + "/from-daemon"


def layout():
    """Name, size, alignment and fields (name, offset, size) of every type."""
    out = []
    for t in TYPES:
        fields = [
            {"name": n, "offset": getattr(t, n).offset, "size": getattr(t, n).size}
            for n, _ in t._fields_
        ]
        out.append(
            {
                "struct": t.__name__,
                "type_name": t.type_name(),
                "size": ctypes.sizeof(t),
                "align": ctypes.alignment(t),
                "fields": fields,
            }
        )
    return out


#: The constants the layout test compares with the Rust crate.
CONSTANTS = [
    "PROTOCOL_VERSION",
    "FLAG_END_OF_GENERATION",
    "FLAG_FINAL",
    "FLAGS_KNOWN",
    "OP_PATH_ADDED",
    "OP_PATH_REMOVED",
    "OP_GENERATION_COMPLETE",
    "OP_RESET",
    "CONTROL_HELLO",
    "CONTROL_RESYNC",
    "STATUS_READY",
    "STATUS_ACCEPTED",
    "STATUS_PLANNED",
    "STATUS_REJECTED",
    "STATUS_SHUTDOWN",
    "STATUS_ABANDONED",
    "STATUS_MESSAGE_BYTES",
    "MAX_ELEMENTS",
    "MAX_SUBSCRIBERS",
    "MAX_PUBLISHERS",
    "MAX_NODES",
    "BLOCK_BUFFER",
    "SEGMENT_BUFFER",
    "SMALL_BUFFER",
    "MAX_PREFIX_LEN",
    "BACKPRESSURE_TIMEOUT",
]


if __name__ == "__main__":
    if sys.argv[1:] == ["--layout"]:
        g = globals()
        out = {"types": layout(), "constants": {c: g[c] for c in CONSTANTS}}
        json.dump(out, sys.stdout, indent=1)
        print()
    else:
        print("usage: python3 vdpg_wire.py --layout", file=sys.stderr)
        sys.exit(2)
