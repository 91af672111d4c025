//! The shared-memory pipeline's processes: the daemon (`serve`, with its
//! incremental `replanning` and `checkpoint`), the producer (`publish`),
//! the streamer (`stream`) and `status`. The protocol state they share
//! lives in `vdpg-ipc`. `bridge` (feature `bridge`) carries them over
//! Zenoh between hosts.

#[cfg(feature = "bridge")]
pub(crate) mod bridge;
pub(crate) mod checkpoint;
pub(crate) mod publish;
pub(crate) mod replanning;
pub(crate) mod serve;
pub(crate) mod status;
pub(crate) mod stream;
