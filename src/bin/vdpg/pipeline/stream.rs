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
use crate::files::{check_road, load_config_for, Printer};
use crate::sink::{deliver, Sink, SinkArgs};
use anyhow::{anyhow, bail, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vdpg::gcode::emit::{self, EmitOptions};
use vdpg::printer::PrinterProfile;
use vdpg::{PlanParams, Vec3};
use vdpg_ipc::mirror::{Action, Commit, Mirror};
use vdpg_ipc::transport::{self, fresh_nonce, send_copy, Endpoint, UpdateConnections};
use vdpg_ipc::validate::validate_heartbeat;
use vdpg_ipc::wire::{ControlMessage, CONTROL_RESYNC, PROTOCOL_VERSION};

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
    /// file (docs/gcode.md), as for `vdpg plan`. Given, it also sets the
    /// road the G-code is written with, as for `vdpg plan`: give
    /// `vdpg serve` the same `--printer`, so both use the same road.
    /// Default: generic-175-08 with Table 1's road.
    #[arg(long, value_name = "PROFILE")]
    printer: Option<String>,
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
    let printer = Printer::of(args.printer.as_deref()).code(EXIT_INPUT)?;
    let (_, params, road) =
        load_config_for(p.config.as_deref(), &p.set, &printer).code(EXIT_INPUT)?;
    if let Some(line) = road.describe(&params) {
        tracing::info!(target: "vdpg stream", "{line}");
    }
    // Every generation would be refused with this road: refuse it now.
    check_road(&params, params.layer_height(), &printer.profile).code(EXIT_INPUT)?;
    let printer = printer.profile;
    let sink = match (&args.to, &args.output) {
        (Some(t), _) => Sink::parse(t).code(EXIT_INPUT)?,
        (None, Some(o)) => {
            // An output that cannot be written is refused before mirroring.
            if o.as_os_str() != "-" {
                crate::files::check_writable(o).code(crate::exit::EXIT_OUTPUT)?;
            }
            Sink::File(o.clone())
        }
        (None, None) => unreachable!("clap requires -o or --to"),
    };
    stream(&args, &sink, &params, &printer).code(EXIT_FAILURE)
}

/// What became of a committed generation.
enum Progress {
    /// The emitter refused it (logged); keep mirroring.
    Skipped,
    /// Written; keep mirroring.
    Written,
    /// Done: the printer got it, or `--once` wrote it.
    Done,
}

/// Writes a committed generation: G-code through the emitter, to the sink.
fn commit(
    args: &StreamArgs,
    sink: &Sink,
    params: &PlanParams,
    printer: &PrinterProfile,
    c: &Commit,
) -> Result<Progress> {
    let log = |t: &str| tracing::info!(target: "vdpg stream", "{t}");
    let paths: Vec<Vec<Vec3>> = c
        .paths
        .iter()
        .map(|p| p.iter().map(|&q| Vec3::from_array(q)).collect())
        .collect();
    // A plan the emitter refuses (non-planar, off the bed): with `--once`
    // that is the end, at once; otherwise it is logged, saying what the
    // output now holds, and the streamer keeps mirroring.
    let text = match emit::emit(&paths, &emit_options(params, printer, c)) {
        Ok(e) => e.text,
        Err(e) if args.once => {
            bail!(
                "plan generation {} (field {} generation {}) cannot be written as G-code: {e}",
                c.plan_generation,
                c.field_id,
                c.field_generation
            );
        }
        Err(e) => {
            let stale = match sink {
                Sink::File(out) if out.exists() => format!(
                    "; {} still holds an earlier generation's G-code and is now stale",
                    out.display()
                ),
                _ => String::new(),
            };
            log(&format!(
                "plan generation {}: no G-code written: {e}{stale}",
                c.plan_generation
            ));
            return Ok(Progress::Skipped);
        }
    };
    let quiet = args.pipeline.quiet;
    if sink.is_printer() {
        log(&format!(
            "plan generation {} (field {} generation {}): {} paths; printing it (later generations are not printed)",
            c.plan_generation,
            c.field_id,
            c.field_generation,
            paths.len(),
        ));
        let name = format!("vdpg-plan-{}.gcode", c.plan_generation);
        deliver(sink, &text, &args.sink, printer, &name, quiet)?;
        return Ok(Progress::Done);
    }
    deliver(sink, &text, &args.sink, printer, "", quiet)?;
    let Sink::File(out) = sink else {
        unreachable!("printers returned above")
    };
    log(&format!(
        "plan generation {} (field {} generation {}): {} paths written to {}",
        c.plan_generation,
        c.field_id,
        c.field_generation,
        paths.len(),
        out.display()
    ));
    Ok(if args.once {
        Progress::Done
    } else {
        Progress::Written
    })
}

/// The emitter's settings for a commit: the plan's layer height from the
/// segment stream (so the G-code equals `vdpg plan`'s, whose planner chose
/// the height), the rest from the streamer's configuration. A plan without
/// a layer lattice (height 0) keeps the configured height.
fn emit_options<'a>(
    params: &PlanParams,
    printer: &'a PrinterProfile,
    c: &Commit,
) -> EmitOptions<'a> {
    let configured = EmitOptions::for_plan(params, printer);
    if c.layer_height_nm == 0 {
        return configured;
    }
    EmitOptions {
        layer_height: emit::layer_height_of_nm(c.layer_height_nm),
        ..configured
    }
}

fn stream(
    args: &StreamArgs,
    sink: &Sink,
    params: &PlanParams,
    printer: &PrinterProfile,
) -> Result<()> {
    let log = |t: &str| tracing::info!(target: "vdpg stream", "{t}");
    let ep = Endpoint::open(&args.pipeline.prefix, "vdpg-stream")?;
    let listener = ep.client_listener()?;
    let heartbeats = ep.heartbeat_subscriber()?;
    let segments = ep.segment_subscriber()?;
    let control = ep.control_publisher()?;
    let daemon = ep.daemon_notifier()?;
    let timeout = Duration::from_secs_f64(args.timeout.clamp(0.0, 1e6));
    let started = Instant::now();
    let mut mirror = Mirror::new();
    let mut last_request: Option<Instant> = None;
    let mut written = 0u64;
    while !ep.termination_requested() {
        if args.once && started.elapsed() > timeout {
            bail!("no committed generation within {timeout:?}");
        }
        // Not trusted: ask for a snapshot, again every 500 ms until the
        // reset arrives (the daemon may not be up yet).
        if !mirror.is_synced()
            && last_request.is_none_or(|t| t.elapsed() > Duration::from_millis(500))
        {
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
        while let Some(sample) = segments
            .receive()
            .map_err(|e| anyhow!("segment receive failed: {e:?}"))?
        {
            match mirror.on_segment(sample.user_header(), sample.payload()) {
                Action::Commit(c) => match commit(args, sink, params, printer, &c)? {
                    Progress::Skipped => {}
                    Progress::Written => written += 1,
                    Progress::Done => return Ok(()),
                },
                Action::Resync(reason) => {
                    log(&format!("{reason}; resyncing"));
                    if reason.request_now() {
                        last_request = None;
                    }
                }
                Action::Applied | Action::Ignored => {}
            }
        }
        if let Some(b) = beat {
            if let Action::Resync(reason) = mirror.on_heartbeat(&b) {
                log(&format!("{reason}; resyncing"));
                last_request = None;
            }
        }
    }
    log(&format!("shutting down after {written} generation(s)"));
    Ok(())
}
