//! A version-1 peer is refused when it opens a service (docs/ipc.md:
//! every type name ends in the protocol version, so iceoryx2 reports
//! `IncompatibleTypes`), in both orders: a v1 producer meeting the current
//! daemon's service, and a current daemon meeting a service a v1 peer created.
//! One process, no waiting: nothing can hang (each test has its own
//! prefix, and its files are removed however it ends).
//!
//! The v1 wire types are written here, as an old peer had them: the same
//! field block layout under `.v1` names, and the 56-byte segment header of
//! version 1 (no `daemon_id`). Version 3's segment header has the same
//! size and field offsets as version 4's (4 turned its reserved word into
//! `layer_height_nm`): only the type name tells them apart, so a v3
//! streamer is tested against the current segment service too.

// The ZeroCopySend derive expands to `unsafe impl` (the same promise as
// ipc/src/wire.rs: only primitives and arrays of them, `#[repr(C)]`).
#![allow(unsafe_code)]

use crate::harness::rig::IpcPrefix;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use vdpg_ipc::transport::Endpoint;

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("vdpg.Cell.v1")]
#[repr(C)]
struct CellV1 {
    density: f32,
    orientation: [f32; 3],
}

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("vdpg.FieldBlockHeader.v1")]
#[repr(C)]
struct FieldBlockHeaderV1 {
    protocol_version: u32,
    flags: u32,
    field_id: u64,
    generation: u64,
    grid_dims: [u32; 3],
    block_index: u32,
    element_size: f64,
    origin: [f64; 3],
    block_origin: [u32; 3],
    block_dims: [u32; 3],
    block_count: u32,
    reserved: u32,
}

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("vdpg.Point.v1")]
#[repr(C)]
struct PointV1 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("vdpg.SegmentHeader.v1")]
#[repr(C)]
struct SegmentHeaderV1 {
    protocol_version: u32,
    op: u32,
    sequence: u64,
    plan_generation: u64,
    field_id: u64,
    field_generation: u64,
    path_id: u64,
    layer: u32,
    reserved: u32,
}

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("vdpg.Point.v3")]
#[repr(C)]
struct PointV3 {
    x: f64,
    y: f64,
    z: f64,
}

/// Version 3's segment header: 64 bytes like version 4's, `reserved`
/// where version 4 has `layer_height_nm`.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("vdpg.SegmentHeader.v3")]
#[repr(C)]
struct SegmentHeaderV3 {
    protocol_version: u32,
    op: u32,
    sequence: u64,
    plan_generation: u64,
    field_id: u64,
    field_generation: u64,
    path_id: u64,
    layer: u32,
    reserved: u32,
    daemon_id: u64,
}

/// Opening `service` from `old` with payload `[P]` and user header `H`
/// (another version's types) is refused as `IncompatibleTypes`.
fn assert_open_refused<P, H>(old: &Endpoint, service: &str, what: &str)
where
    P: std::fmt::Debug + Copy + ZeroCopySend + 'static,
    H: std::fmt::Debug + Copy + ZeroCopySend + 'static,
{
    let name = ServiceName::new(service).unwrap();
    let r = old
        .node()
        .service_builder(&name)
        .publish_subscribe::<[P]>()
        .user_header::<H>()
        .open();
    assert!(
        matches!(r, Err(PublishSubscribeOpenError::IncompatibleTypes)),
        "{what} opened: {:?}",
        r.err()
    );
}

#[test]
fn a_version_3_streamer_cannot_open_the_current_segment_service() {
    assert_eq!(
        core::mem::size_of::<SegmentHeaderV3>(),
        core::mem::size_of::<vdpg_ipc::wire::SegmentHeader>()
    );
    let prefix = IpcPrefix::for_test(test_name!());
    let p = prefix.as_str();
    let daemon = Endpoint::open(p, "current-daemon").unwrap();
    let _segments = daemon.segment_publisher(&Default::default()).unwrap();
    let old = Endpoint::open(p, "v3-streamer").unwrap();
    assert_open_refused::<PointV3, SegmentHeaderV3>(
        &old,
        &old.names().segments(),
        "v3 segment service",
    );
}

#[test]
fn a_version_1_producer_cannot_open_the_current_block_or_segment_service() {
    let prefix = IpcPrefix::for_test(test_name!());
    let p = prefix.as_str();
    let daemon = Endpoint::open(p, "current-daemon").unwrap();
    let _blocks = daemon.block_subscriber().unwrap();
    let _segments = daemon.segment_publisher(&Default::default()).unwrap();

    let old = Endpoint::open(p, "v1-peer").unwrap();
    assert_open_refused::<CellV1, FieldBlockHeaderV1>(
        &old,
        &old.names().field(),
        "v1 field service",
    );
    assert_open_refused::<PointV1, SegmentHeaderV1>(
        &old,
        &old.names().segments(),
        "v1 segment service",
    );
    // open_or_create is refused too (the service exists with other types).
    let name = ServiceName::new(&old.names().segments()).unwrap();
    let r = old
        .node()
        .service_builder(&name)
        .publish_subscribe::<[PointV1]>()
        .user_header::<SegmentHeaderV1>()
        .open_or_create();
    assert!(r.is_err(), "v1 segment service opened or created");
}

#[test]
fn the_current_daemon_refuses_a_service_a_version_1_peer_created() {
    let prefix = IpcPrefix::for_test(test_name!());
    let p = prefix.as_str();
    let old = Endpoint::open(p, "v1-peer").unwrap();
    let name = ServiceName::new(&old.names().field()).unwrap();
    let _v1 = old
        .node()
        .service_builder(&name)
        .publish_subscribe::<[CellV1]>()
        .user_header::<FieldBlockHeaderV1>()
        .create()
        .unwrap();
    let daemon = Endpoint::open(p, "current-daemon").unwrap();
    let Err(e) = daemon.block_subscriber() else {
        panic!("the current daemon attached to a v1 service");
    };
    let text = e.to_string();
    assert!(
        text.contains(&old.names().field()) && text.contains("IncompatibleTypes"),
        "{text}"
    );
}
