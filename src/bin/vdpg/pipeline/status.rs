//! `vdpg status`: ask the daemon for its state and print it.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE};
use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use std::time::Duration;
use vdpg_ipc::transport::{fresh_nonce, request_ready, ClientPorts, Endpoint};
use vdpg_ipc::wire::{StatusMessage, CONTROL_HELLO};

/// Flags of `vdpg status`.
#[derive(Args)]
pub(crate) struct StatusArgs {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Seconds to wait for the daemon.
    #[arg(long, default_value_t = 5.0)]
    timeout: f64,
}

pub(crate) fn run(args: StatusArgs) -> std::result::Result<(), Failure> {
    let s = query(&args).code(EXIT_FAILURE)?;
    if args.json {
        let v = json!({
            "accepted_field_id": s.accepted_field_id,
            "accepted_generation": s.accepted_generation,
            "plan_generation": s.plan_generation,
            "path_count": s.path_count,
            "plan_seconds": s.plan_micros as f64 / 1e6,
            "blocks_received": s.blocks_received,
            "rejected_count": s.rejected_count,
            "rejected_field_id": s.rejected_field_id,
            "rejected_generation": s.rejected_generation,
            "last_sequence": s.last_sequence,
            "coalesced_count": s.coalesced_count,
            "abandoned_count": s.abandoned_count,
            "oversize_count": s.oversize_count,
            "last_error": s.message_text(),
        });
        println!("{v}");
    } else {
        println!(
            "field {} generation {} accepted; plan generation {}: {} paths in {:.3} s",
            s.accepted_field_id,
            s.accepted_generation,
            s.plan_generation,
            s.path_count,
            s.plan_micros as f64 / 1e6
        );
        println!(
            "{} blocks received, {} rejected ({} over the size limits); last segment sequence {}",
            s.blocks_received, s.rejected_count, s.oversize_count, s.last_sequence
        );
        println!(
            "{} generation(s) coalesced (accepted, not planned: a newer one was complete), {} incomplete generation(s) abandoned",
            s.coalesced_count, s.abandoned_count
        );
        let e = s.message_text();
        if !e.is_empty() {
            println!("last error: {e}");
        }
    }
    Ok(())
}

fn query(args: &StatusArgs) -> Result<StatusMessage> {
    let ep = Endpoint::open(&args.pipeline.prefix, "vdpg-status")?;
    let listener = ep.client_listener()?;
    let status = ep.status_subscriber()?;
    let control = ep.control_publisher()?;
    let daemon = ep.daemon_notifier()?;
    let ports = ClientPorts {
        endpoint: &ep,
        control: &control,
        daemon: &daemon,
        status: &status,
        listener: &listener,
    };
    let timeout = Duration::from_secs_f64(args.timeout.clamp(0.0, 1e6));
    request_ready(&ports, CONTROL_HELLO, fresh_nonce(), timeout, &mut |_| {})
        .with_context(|| format!("asking the daemon under prefix {:?}", args.pipeline.prefix))
}
