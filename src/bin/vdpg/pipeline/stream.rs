//! `vdpg stream`: mirror the daemon's plan from the segment stream and
//! write the G-code of every committed generation.
//!
//! With `--to` a printer or print host (`serial:`, `octoprint:`,
//! `moonraker:`), the first committed generation is printed and the
//! streamer exits: a print cannot be replanned half-way, and a later
//! generation would start a second print on a bed that holds the first.
//!
//! The mirror is only trusted after a reset (the daemon's answer to a
//! resync request): on start, on a sequence gap, on a heartbeat announcing
//! messages it never received (the tail of a burst it missed), on a new
//! daemon id (a restarted daemon) or on an inconsistent commit the streamer
//! clears it and asks again, so a streamer that starts late, is stopped,
//! or misses a message still ends up with the whole plan.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure};
use crate::exit::{EXIT_FAILURE, EXIT_INPUT};
use crate::files::{load_config, load_printer};
use crate::sink::{deliver, Sink, SinkArgs};
use anyhow::{anyhow, bail, Result};
use clap::Args;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vdpg::gcode::emit::{self, EmitOptions};
use vdpg::printer::PrinterProfile;
use vdpg::{PlanParams, Vec3};
use vdpg_ipc::transport::{self, fresh_nonce, send_copy, Endpoint, UpdateConnections};
use vdpg_ipc::validate::{validate_heartbeat, validate_segment};
use vdpg_ipc::wire::{
    ControlMessage, CONTROL_RESYNC, OP_GENERATION_COMPLETE, OP_PATH_ADDED, OP_PATH_REMOVED,
    OP_RESET, PROTOCOL_VERSION,
};

/// Flags of `vdpg stream`.
#[derive(Args)]
pub(crate) struct StreamArgs {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Where to write the G-code (`-` for standard output); rewritten
    /// atomically on every committed generation. Same as `--to file:PATH`.
    #[arg(long, short, required_unless_present = "to", conflicts_with = "to")]
    output: Option<PathBuf>,
    /// Where the G-code goes: `file:PATH` (every generation, as `-o`), or
    /// a printer — `serial:PATH[@BAUD]`, `octoprint:URL`, `moonraker:URL` —
    /// which gets the first committed generation only, after which the
    /// streamer exits (docs/streaming.md).
    #[arg(long, value_name = "SINK")]
    to: Option<String>,
    #[command(flatten)]
    sink: SinkArgs,
    /// Printer profile: a built-in name (see `vdpg printers`) or a TOML
    /// file (docs/gcode.md), as for `vdpg plan`.
    #[arg(long, value_name = "PROFILE", default_value = vdpg::printer::DEFAULT_PRINTER)]
    printer: String,
    /// Exit after writing the first committed generation.
    #[arg(long)]
    once: bool,
    /// With `--once`: give up after this many seconds without a commit.
    #[arg(long, default_value_t = 600.0)]
    timeout: f64,
}

pub(crate) fn run(args: StreamArgs) -> std::result::Result<(), Failure> {
    let p = &args.pipeline;
    p.init_log();
    let (_, params) = load_config(p.config.as_deref(), &p.set).code(EXIT_INPUT)?;
    let printer = load_printer(&args.printer).code(EXIT_INPUT)?;
    let sink = match (&args.to, &args.output) {
        (Some(t), _) => Sink::parse(t).code(EXIT_INPUT)?,
        (None, Some(o)) => Sink::File(o.clone()),
        (None, None) => unreachable!("clap requires -o or --to"),
    };
    stream(&args, &sink, &params, &printer).code(EXIT_FAILURE)
}

/// The mirrored plan.
#[derive(Default)]
struct Mirror {
    /// Trusted: a reset was seen and no gap since.
    synced: bool,
    /// The daemon whose sequence numbers these are.
    daemon_id: u64,
    last_sequence: u64,
    /// Paths by id; ids grow in plan order, so this is the plan's order.
    paths: BTreeMap<u64, Vec<Vec3>>,
}

fn stream(
    args: &StreamArgs,
    sink: &Sink,
    params: &PlanParams,
    printer: &PrinterProfile,
) -> Result<()> {
    let quiet = args.pipeline.quiet;
    let log = |t: &str| tracing::info!(target: "vdpg stream", "{t}");
    let ep = Endpoint::open(&args.pipeline.prefix, "vdpg-stream")?;
    let listener = ep.client_listener()?;
    let heartbeats = ep.heartbeat_subscriber()?;
    let segments = ep.segment_subscriber()?;
    let control = ep.control_publisher()?;
    let daemon = ep.daemon_notifier()?;
    let timeout = Duration::from_secs_f64(args.timeout.clamp(0.0, 1e6));
    let started = Instant::now();
    let mut mirror = Mirror::default();
    let mut last_request: Option<Instant> = None;
    let mut written = 0u64;
    while !ep.termination_requested() {
        if args.once && started.elapsed() > timeout {
            bail!("no committed generation within {timeout:?}");
        }
        // Not trusted: ask for a snapshot, again every 500 ms until the
        // reset arrives (the daemon may not be up yet).
        if !mirror.synced && last_request.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
            let _ = segments.update_connections();
            let _ = heartbeats.update_connections();
            let msg = ControlMessage {
                protocol_version: PROTOCOL_VERSION,
                kind: CONTROL_RESYNC,
                nonce: fresh_nonce(),
            };
            // A daemon busy planning for long fills the control buffer and
            // the send fails after the backpressure timeout: not fatal, the
            // request is repeated.
            if let Err(e) = send_copy(&control, "control", msg) {
                log(&format!("resync request not delivered ({e}); retrying"));
            }
            transport::notify(&daemon);
            last_request = Some(Instant::now());
        }
        transport::wait(&listener, Duration::from_millis(100));
        // The heartbeat first: every segment message it counts was queued
        // before it, so once the segment buffer is drained below, the
        // mirror must have reached its sequence number.
        let mut beat = None;
        while let Some(b) = heartbeats
            .receive()
            .map_err(|e| anyhow!("heartbeat receive failed: {e:?}"))?
        {
            match validate_heartbeat(b.payload()) {
                Ok(()) => beat = Some(*b.payload()),
                Err(e) => log(&format!("bad heartbeat ignored ({e})")),
            }
        }
        loop {
            let sample = segments
                .receive()
                .map_err(|e| anyhow!("segment receive failed: {e:?}"))?;
            let Some(sample) = sample else { break };
            let h = *sample.user_header();
            if let Err(e) = validate_segment(&h, sample.payload()) {
                log(&format!("bad segment message ({e}); resyncing"));
                mirror = Mirror::default();
                continue;
            }
            if h.op == OP_RESET {
                mirror = Mirror {
                    synced: true,
                    daemon_id: h.daemon_id,
                    last_sequence: h.sequence,
                    paths: BTreeMap::new(),
                };
                continue;
            }
            if !mirror.synced {
                continue;
            }
            if h.daemon_id != mirror.daemon_id {
                log("segment from another daemon (restarted); resyncing");
                mirror = Mirror::default();
                last_request = None;
                continue;
            }
            if h.sequence != mirror.last_sequence.wrapping_add(1) {
                log(&format!(
                    "sequence gap: expected {}, got {}; resyncing",
                    mirror.last_sequence.wrapping_add(1),
                    h.sequence
                ));
                mirror = Mirror::default();
                last_request = None;
                continue;
            }
            mirror.last_sequence = h.sequence;
            match h.op {
                OP_PATH_ADDED => {
                    let pts = sample
                        .payload()
                        .iter()
                        .map(|p| Vec3::new(p.x, p.y, p.z))
                        .collect();
                    mirror.paths.insert(h.path_id, pts);
                }
                OP_PATH_REMOVED => {
                    mirror.paths.remove(&h.path_id);
                }
                OP_GENERATION_COMPLETE => {
                    if mirror.paths.len() as u64 != h.path_id {
                        log(&format!(
                            "plan generation {} has {} paths, mirror holds {}; resyncing",
                            h.plan_generation,
                            h.path_id,
                            mirror.paths.len()
                        ));
                        mirror = Mirror::default();
                        last_request = None;
                        continue;
                    }
                    let paths: Vec<Vec<Vec3>> = mirror.paths.values().cloned().collect();
                    // A plan the emitter refuses (non-planar, off the bed)
                    // is logged; the streamer keeps mirroring.
                    let text = match emit::emit(&paths, &EmitOptions::for_plan(params, printer)) {
                        Ok(e) => e.text,
                        Err(e) => {
                            log(&format!(
                                "plan generation {}: no G-code written: {e}",
                                h.plan_generation
                            ));
                            continue;
                        }
                    };
                    if sink.is_printer() {
                        log(&format!(
                            "plan generation {} (field {} generation {}): {} paths; printing it (later generations are not printed)",
                            h.plan_generation,
                            h.field_id,
                            h.field_generation,
                            paths.len(),
                        ));
                        let name = format!("vdpg-plan-{}.gcode", h.plan_generation);
                        return deliver(sink, &text, &args.sink, printer, &name, quiet);
                    }
                    deliver(sink, &text, &args.sink, printer, "", quiet)?;
                    written += 1;
                    let Sink::File(out) = sink else {
                        unreachable!("printers returned above")
                    };
                    log(&format!(
                        "plan generation {} (field {} generation {}): {} paths written to {}",
                        h.plan_generation,
                        h.field_id,
                        h.field_generation,
                        paths.len(),
                        out.display()
                    ));
                    if args.once {
                        return Ok(());
                    }
                }
                _ => {}
            }
        }
        if let (Some(b), true) = (beat, mirror.synced) {
            if b.daemon_id != mirror.daemon_id {
                log("heartbeat of another daemon (restarted); resyncing");
                mirror = Mirror::default();
                last_request = None;
            } else if b.last_sequence > mirror.last_sequence {
                log(&format!(
                    "sequence gap at the tail: the daemon sent up to {}, received up to {}; resyncing",
                    b.last_sequence, mirror.last_sequence
                ));
                mirror = Mirror::default();
                last_request = None;
            }
        }
    }
    log(&format!("shutting down after {written} generation(s)"));
    Ok(())
}
