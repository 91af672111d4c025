//! The shared-memory contract of the vdpg pipeline: topology-optimisation
//! producer → planner daemon (`vdpg serve`) → G-code streamer
//! (`vdpg stream`), over iceoryx2.
//!
//! - [`wire`]: the `#[repr(C)]` message types, their versioned type names
//!   and the [`PROTOCOL_VERSION`]; `docs/ipc.md` gives every byte, so a
//!   peer in Python or C++ can speak the protocol without this crate.
//! - [`codec`]: the same bytes as plain byte strings, field by field, for
//!   transports beyond shared memory (the Zenoh bridge).
//! - [`validate`]: checks of untrusted messages (every length, index and
//!   dimension, no overflow, nothing allocated from an unchecked header).
//! - [`transport`]: the iceoryx2 node, services and ports with the no-loss
//!   settings every peer must share.
//! - [`assembly`]: the daemon's block assembly (limits, generation order,
//!   abandonment) as sans-IO state; [`sender`]: its segment-stream
//!   counters (sequence, lost sends, heartbeat).
//! - [`producer`]: the producer's tiling, block headers, deltas and
//!   verdicts, without I/O; [`publish`]: [`FieldProducer`], that state
//!   over the transport (a Rust TO code publishes a field with it).
//! - [`mirror`]: the streamer's mirror of the plan, without I/O.
//!
//! The crate depends on no planner code. It builds iceoryx2 with its
//! `tracing` logger instead of the console one, so iceoryx2's own log
//! lines reach the application's `tracing` subscriber (none installed:
//! they are dropped); a dependent that also enables iceoryx2's default
//! `console` feature fails to link (two default loggers).
//!
//! ```no_run
//! use vdpg_ipc::transport::{Endpoint, send_copy};
//! use vdpg_ipc::wire::{ControlMessage, CONTROL_HELLO, PROTOCOL_VERSION};
//! let ep = Endpoint::open("demo", "example").unwrap();
//! let control = ep.control_publisher().unwrap();
//! let hello = ControlMessage { protocol_version: PROTOCOL_VERSION, kind: CONTROL_HELLO, nonce: 1 };
//! let receivers = send_copy(&control, "control", hello).unwrap();
//! println!("delivered to {receivers} daemon(s)");
//! ```

pub mod assembly;
pub mod codec;
pub mod mirror;
pub mod producer;
pub mod publish;
pub mod sender;
pub mod transport;
pub mod validate;
pub mod wire;

pub use publish::FieldProducer;
pub use wire::PROTOCOL_VERSION;
