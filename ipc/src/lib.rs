//! The shared-memory contract of the vdpg pipeline.
//!
//! This crate will hold the `#[repr(C)]` wire types, service names and the
//! protocol version that the topology-optimisation producer, the planner
//! daemon (`vdpg serve`) and the G-code streamer share. It depends on no
//! planner code, so a producer or streamer written elsewhere can link it
//! alone. The transport itself (iceoryx2) arrives with the pipeline issue;
//! until then only the version constant is defined.

/// Version of the wire protocol; every message header will carry it and a
/// peer with a different version is refused.
pub const PROTOCOL_VERSION: u32 = 1;
