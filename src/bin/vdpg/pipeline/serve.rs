//! `vdpg serve`: the planner daemon.
//!
//! Receives field blocks, assembles them into the next generation of the
//! field, validates every block (a bad one is rejected on the status
//! service and in the log; the previous field and plan stay), plans when a
//! generation is complete — incrementally on top of the previous plan by
//! default (`--replan`, `replanning.rs`) — and publishes the plan as a
//! delta (the paths removed, the paths added, generation complete).
//! Answers hello and resync requests, and publishes a heartbeat (the last
//! sequence number) so a streamer that missed the tail of a burst notices. With `--checkpoint` every accepted
//! generation is saved, and a restarted daemon plans it again at once.
//! Runs until SIGINT or SIGTERM.
//!
//! Plans run on a thread of their own (`Worker`): the loop keeps
//! receiving, accepting, answering and beating, and obeys SIGTERM, while a
//! plan runs.
//!
//! Overload rules (docs/reliability.md, "Overload"): blocks beyond
//! `--max-block-elements` or grids beyond `--max-grid-elements` are
//! rejected from their header alone; when several generations are complete
//! by the time the planner is free, only the newest is planned (the others
//! are *coalesced*: accepted and checkpointed, not planned); an incomplete
//! generation is *abandoned* when a block of another generation, field or
//! publisher arrives, or when none of its blocks came for
//! `--assembly-timeout` seconds. Each is counted in the status.
//!
//! The rules themselves are sans-IO state in `vdpg-ipc`: block assembly in
//! `vdpg_ipc::assembly`, the segment stream's sequence, lost-send and
//! heartbeat counters in `vdpg_ipc::sender`. This file is the loop around
//! them: it receives, plans (`replanning.rs`), sends and reports.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT};
use crate::files::{check_road, load_config_for, Printer};
use crate::pipeline::replanning::PlanFailure;
use crate::pipeline::replanning::{Planner, Policy, ReplanArgs, Update};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use vdpg::{Grid, OrientationField, PlanParams, Vec3};
use vdpg_ipc::assembly::{Abandoned, Assembler, Complete, GridKey, Limits, Progress};
use vdpg_ipc::sender::{Delivery, PlanRef, SegmentSender};
use vdpg_ipc::transport::{
    self, fresh_nonce, send_copy, send_slice, BlockSubscriber, ControlSubscriber, Endpoint,
    HeartbeatPublisher, Listener, Notifier, SegmentPublisher, StatusPublisher, StuckPeers,
    UpdateConnections, HEARTBEAT_INTERVAL,
};
use vdpg_ipc::validate::validate_control;
use vdpg_ipc::wire::{
    Cell, ControlMessage, Point, StatusMessage, CONTROL_RESYNC, OP_GENERATION_COMPLETE,
    OP_PATH_ADDED, OP_PATH_REMOVED, OP_RESET, STATUS_ABANDONED, STATUS_ACCEPTED, STATUS_PLANNED,
    STATUS_READY, STATUS_REJECTED, STATUS_SHUTDOWN,
};

/// Flags of `vdpg serve`.
#[derive(Args)]
pub(crate) struct ServeArgs {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Save every accepted generation to this file (written atomically),
    /// and on start plan the generation it holds: a daemon killed and
    /// restarted with the same file serves the same plan again.
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Largest field block accepted, in elements; a larger block is
    /// rejected from its header (its payload is never read). Default:
    /// `[serve] max_block_elements` (2^20).
    #[arg(long, value_name = "N")]
    max_block_elements: Option<u64>,
    /// Largest grid accepted, in elements (at most 2^24, the protocol's
    /// limit); the daemon allocates the assembled field from the grid.
    /// Default: `[serve] max_grid_elements` (2^24).
    #[arg(long, value_name = "N")]
    max_grid_elements: Option<u64>,
    /// Seconds without a block after which an incomplete generation is
    /// abandoned (its producer is gone). Default: `[serve]
    /// assembly_timeout` (10).
    #[arg(long, value_name = "SECONDS")]
    assembly_timeout: Option<f64>,
    #[command(flatten)]
    replan: ReplanArgs,
    /// Printer profile whose nozzle sets the road, as `vdpg plan
    /// --printer` does (d_sep, d_term, seed_clearance, d_lin unless the
    /// config file or --set names them); the daemon writes no G-code, so
    /// this is all it is used for. Give `vdpg stream` the same printer.
    /// Default: Table 1's road.
    #[arg(long, value_name = "PROFILE")]
    printer: Option<String>,
}

/// Most blocks taken in one pass of the loop before the newest complete
/// generation is planned: a producer that never pauses cannot starve the
/// planner.
const MAX_BLOCKS_PER_PASS: usize = 4096;

/// A field generation was complete and valid.
struct Completed {
    field_id: u64,
    generation: u64,
    field: OrientationField,
    final_flag: bool,
}

/// The daemon: what it has received (assembly, accepted field), what it
/// planned, and what it sends. Three parts, so that sending the planner's
/// paths borrows the planner and the outbox side by side.
struct Daemon<'a> {
    params: PlanParams,
    checkpoint: Option<PathBuf>,
    assembler: Assembler,
    /// The planning thread, the plan state and the published paths.
    worker: Worker,
    /// What the published plan is of (field id, generation, layer height):
    /// the segment messages carry it, also while a newer generation is
    /// accepted or being planned.
    published: PlanOf,
    /// A resync request that came while the worker planned: answered with
    /// the plan it publishes next.
    resync_waiting: bool,
    out: Outbox<'a>,
}

/// The field generation a published plan is of.
#[derive(Debug, Clone, Copy, Default)]
struct PlanOf {
    field_id: u64,
    generation: u64,
    layer_height_nm: u32,
}

/// A generation planned by the worker.
struct Planned {
    field_id: u64,
    generation: u64,
    final_flag: bool,
    result: std::result::Result<Update, PlanFailure>,
    micros: u64,
}

/// The planning thread: the loop hands it one generation at a time and
/// keeps receiving, answering, accepting and beating meanwhile; a
/// generation completed while it plans waits (the newest only: older ones
/// are coalesced).
struct Worker {
    /// The plan state and the published paths; the thread holds the lock
    /// while it plans, the loop while it publishes.
    planner: Arc<Mutex<Planner>>,
    jobs: mpsc::Sender<Completed>,
    done: mpsc::Receiver<Planned>,
    /// Set to stop a full plan in flight (a newer generation is waiting);
    /// cleared before each plan.
    cancel: Arc<std::sync::atomic::AtomicBool>,
    /// A generation is being planned.
    busy: bool,
    /// The newest generation completed while busy.
    waiting: Option<Completed>,
}

impl Worker {
    fn start(planner: Planner) -> Result<Self> {
        let planner = Arc::new(Mutex::new(planner));
        let (jobs, inbox) = mpsc::channel::<Completed>();
        let (outbox, done) = mpsc::channel::<Planned>();
        let shared = Arc::clone(&planner);
        let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = Arc::clone(&cancel);
        std::thread::Builder::new()
            .name("vdpg-plan".into())
            .spawn(move || {
                for job in inbox {
                    let started = Instant::now();
                    let result = shared.lock().unwrap_or_else(PoisonError::into_inner).plan(
                        job.field,
                        job.final_flag,
                        Some(&flag),
                    );
                    let planned = Planned {
                        field_id: job.field_id,
                        generation: job.generation,
                        final_flag: job.final_flag,
                        result,
                        micros: started.elapsed().as_micros() as u64,
                    };
                    if outbox.send(planned).is_err() {
                        break;
                    }
                }
            })
            .context("starting the planning thread")?;
        Ok(Self {
            planner,
            jobs,
            done,
            cancel,
            busy: false,
            waiting: None,
        })
    }

    /// The planner, when the thread is not planning.
    fn planner(&self) -> std::sync::MutexGuard<'_, Planner> {
        debug_assert!(!self.busy, "the planner is locked while the thread plans");
        self.planner.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The ports the daemon sends on.
struct Ports<'a> {
    endpoint: &'a Endpoint,
    segments: &'a SegmentPublisher,
    stuck: &'a StuckPeers,
    heartbeat: &'a HeartbeatPublisher,
    status: &'a StatusPublisher,
    clients: &'a Notifier,
}

/// What the daemon sends, with the state the messages carry: the segment
/// stream's counters and the status counters.
struct Outbox<'a> {
    ports: Ports<'a>,
    sender: SegmentSender,
    status: StatusMessage,
}

impl Outbox<'_> {
    fn send_status(&mut self, kind: u32, nonce: u64) {
        self.status.kind = kind;
        self.status.nonce = nonce;
        self.status.last_sequence = self.sender.sequence();
        if let Err(e) = send_copy(self.ports.status, "status", self.status) {
            tracing::info!(target: "vdpg serve", "{e}");
        }
        transport::notify(self.ports.clients);
    }

    /// Publishes a heartbeat: the last sequence number sent. Never blocks
    /// (the heartbeat service overwrites the oldest sample).
    fn send_heartbeat(&mut self) {
        let beat = self.sender.heartbeat(self.status.plan_generation);
        if let Err(e) = send_copy(self.ports.heartbeat, "heartbeat", beat) {
            tracing::info!(target: "vdpg serve", "{e}");
        }
    }

    /// Reports a refused block or generation (status `rejected`).
    fn reject(&mut self, field_id: u64, generation: u64, text: &str, oversize: bool) {
        tracing::warn!(target: "vdpg serve", "{text}");
        self.status.rejected_field_id = field_id;
        self.status.rejected_generation = generation;
        self.status.rejected_count += 1;
        if oversize {
            self.status.oversize_count += 1;
        }
        self.status.set_message(text);
        self.send_status(STATUS_REJECTED, 0);
    }

    /// Counts an abandoned generation (the caller sends the status when
    /// it is the event of its own).
    fn abandoned(&mut self, gone: &Abandoned) {
        self.status.abandoned_count += 1;
        let text = gone.to_string();
        tracing::warn!(target: "vdpg serve", "{text}");
        self.status.set_message(&text);
    }

    /// Sends one segment message; a failed send (backpressure timeout) is
    /// logged once per run of failures: the sequence number still
    /// advances, so a streamer sees the gap and resyncs.
    fn send_segment(
        &mut self,
        about: PlanRef,
        op: u32,
        path_id: u64,
        layer: u32,
        points: &[Point],
    ) {
        let header = self.sender.next_segment(op, path_id, layer, about);
        match send_slice(self.ports.segments, "segments", header, points) {
            Ok(_) => {
                if let Delivery::Recovered { lost } = self.sender.record(true) {
                    tracing::warn!(
                        target: "vdpg serve",
                        "{lost} segment message(s) did not reach every streamer"
                    );
                }
            }
            Err(e) => {
                if let Delivery::FirstLost { sequence } = self.sender.record(false) {
                    tracing::warn!(
                        target: "vdpg serve",
                        "segment {sequence} not delivered to every streamer: {e}"
                    );
                }
            }
        }
        transport::notify(self.ports.clients);
    }

    /// Sends the whole plan of `planner`: reset, every path, generation
    /// complete (if there is a plan).
    fn send_snapshot(&mut self, about: PlanRef, planner: &Planner) {
        self.before_burst();
        self.send_segment(about, OP_RESET, 0, 0, &[]);
        for (id, p) in planner.paths() {
            self.send_segment(about, OP_PATH_ADDED, id, p.layer, &p.points);
        }
        if self.status.plan_generation > 0 {
            let n = planner.len() as u64;
            self.send_segment(about, OP_GENERATION_COMPLETE, n, 0, &[]);
        }
        self.send_heartbeat();
    }

    /// Sends a plan's delta: `path removed` for the removed paths only,
    /// `path added` for the added ones, then `generation complete`.
    fn send_update(&mut self, about: PlanRef, planner: &Planner, update: &Update) {
        self.before_burst();
        for &id in &update.removed {
            self.send_segment(about, OP_PATH_REMOVED, id, 0, &[]);
        }
        for &id in &update.added {
            if let Some(p) = planner.path(id) {
                self.send_segment(about, OP_PATH_ADDED, id, p.layer, &p.points);
            }
        }
        let n = planner.len() as u64;
        self.send_segment(about, OP_GENERATION_COMPLETE, n, 0, &[]);
        self.send_heartbeat();
    }

    /// Before many sends: remove dead peers (a SIGKILLed streamer still
    /// counts as connected and would stall every send for the backpressure
    /// timeout once its buffer is full) and attach new ones.
    fn before_burst(&self) {
        let n = self.ports.endpoint.cleanup_dead_nodes();
        if n > 0 {
            tracing::info!(target: "vdpg serve", "removed {n} dead node(s)");
        }
        let _ = self.ports.segments.update_connections();
    }
}

impl Daemon<'_> {
    /// What the segment messages sent now are about: the plan generation,
    /// the field generation it is of and its layer height (so every
    /// message of a generation, and of a snapshot, carries the same one).
    fn about(&self) -> PlanRef {
        PlanRef {
            plan_generation: self.out.status.plan_generation,
            field_id: self.published.field_id,
            field_generation: self.published.generation,
            layer_height_nm: self.published.layer_height_nm,
        }
    }

    /// Sends the published plan whole (the answer to a resync); while the
    /// worker plans, after its plan instead.
    fn snapshot(&mut self) {
        if self.worker.busy {
            self.resync_waiting = true;
            return;
        }
        let about = self.about();
        let planner = self.worker.planner();
        self.out.send_snapshot(about, &planner);
    }

    /// Answers the control requests of one pass: one snapshot answers
    /// every resync among them (streamers repeat theirs while the daemon
    /// plans), then each gets its `ready`.
    fn answer(&mut self, requests: &[ControlMessage]) {
        let _ = self.out.ports.status.update_connections();
        let _ = self.out.ports.segments.update_connections();
        if requests.iter().any(|m| m.kind == CONTROL_RESYNC) {
            // The asker runs (again): wait for full buffers once more
            // instead of skipping a peer that was stuck a moment ago.
            self.out.ports.stuck.forget_all();
            self.snapshot();
        }
        for m in requests {
            self.out.send_status(STATUS_READY, m.nonce);
        }
    }

    /// Every block waiting (at most [`MAX_BLOCKS_PER_PASS`]), then one plan
    /// of the newest complete generation: a producer faster than the
    /// planner is coalesced to its newest generation instead of being
    /// planned generation by generation (the queue itself is bounded by
    /// the subscriber buffer and the producer's backpressure).
    fn take_blocks(&mut self, blocks: &BlockSubscriber) {
        let mut newest: Option<Completed> = None;
        for _ in 0..MAX_BLOCKS_PER_PASS {
            let (h, fed) = match blocks.receive() {
                Ok(Some(s)) => {
                    self.out.status.blocks_received += 1;
                    let h = *s.user_header();
                    let publisher = s.header().publisher_id().value();
                    let fed = self
                        .assembler
                        .feed(&h, s.payload(), publisher, Instant::now());
                    (h, fed)
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::info!(target: "vdpg serve", "block receive failed: {e:?}");
                    break;
                }
            };
            if let Some(gone) = &fed.abandoned {
                self.out.abandoned(gone);
            }
            let refusal = match fed.result {
                Ok(Progress::Assembling) => continue,
                Ok(Progress::Complete(c)) => match self.check_field(c) {
                    Ok(done) => {
                        self.accept(&done);
                        if let Some(old) = newest.take() {
                            self.coalesce(&old, &done);
                        }
                        newest = Some(done);
                        continue;
                    }
                    Err(text) => (text, false),
                },
                Err(r) => (r.to_string(), r.is_oversize()),
            };
            self.out
                .reject(h.field_id, h.generation, &refusal.0, refusal.1);
        }
        if let Some(done) = newest {
            self.schedule(done);
        }
    }

    /// Hands a completed generation to the worker, or, while it plans,
    /// keeps it as the next one (coalescing the one kept before).
    fn schedule(&mut self, done: Completed) {
        if !self.worker.busy {
            self.worker.busy = true;
            self.worker
                .cancel
                .store(false, std::sync::atomic::Ordering::Release);
            if let Err(mpsc::SendError(job)) = self.worker.jobs.send(done) {
                // The thread is gone (it only ends with the channel).
                self.worker.busy = false;
                self.out.reject(
                    job.field_id,
                    job.generation,
                    "the planning thread is gone; not planned",
                    false,
                );
            }
            return;
        }
        if let Some(old) = self.worker.waiting.take() {
            self.coalesce(&old, &done);
        }
        self.worker.waiting = Some(done);
        // A plan in full in flight is stopped for it, also the replanner's
        // own fallback to one (an incremental replan, which changes the
        // state as it goes, runs to its end).
        self.worker
            .cancel
            .store(true, std::sync::atomic::Ordering::Release);
    }

    /// Publishes the worker's plan when it is done, then gives it the
    /// generation waiting (if any).
    fn poll_worker(&mut self) {
        if !self.worker.busy {
            return;
        }
        let planned = match self.worker.done.try_recv() {
            Ok(p) => p,
            Err(mpsc::TryRecvError::Empty) => return,
            Err(mpsc::TryRecvError::Disconnected) => {
                self.worker.busy = false;
                tracing::error!(target: "vdpg serve", "the planning thread ended");
                return;
            }
        };
        self.worker.busy = false;
        self.publish(planned);
        if std::mem::take(&mut self.resync_waiting) {
            self.snapshot();
        }
        if let Some(next) = self.worker.waiting.take() {
            self.schedule(next);
        }
    }

    /// Checks a complete generation as a field (the planner's validation)
    /// and makes it the accepted one; the refusal's text if it is not a
    /// valid field.
    fn check_field(&mut self, c: Complete) -> std::result::Result<Completed, String> {
        let g = c.generation;
        let field = build_field(&g.grid, &g.cells, self.params.solid_threshold()).map_err(|e| {
            format!(
                "generation {} of field {} rejected: {e:#}",
                g.generation, g.field_id
            )
        })?;
        let done = Completed {
            field_id: g.field_id,
            generation: g.generation,
            field,
            final_flag: c.final_flag,
        };
        self.assembler.accept(g);
        Ok(done)
    }

    /// Accepts a completed generation: status and checkpoint. It is
    /// planned unless a newer one completes before the planner is free.
    fn accept(&mut self, done: &Completed) {
        self.out.status.accepted_field_id = done.field_id;
        self.out.status.accepted_generation = done.generation;
        self.save_checkpoint();
        self.out.send_status(STATUS_ACCEPTED, 0);
    }

    /// An accepted generation that will not be planned: a newer one is
    /// complete.
    fn coalesce(&mut self, old: &Completed, newer: &Completed) {
        self.out.status.coalesced_count += 1;
        tracing::info!(
            target: "vdpg serve",
            "field {} generation {} not planned: generation {} is already complete (coalesced)",
            old.field_id,
            old.generation,
            newer.generation
        );
    }

    /// Publishes the delta of a generation the worker planned. A planner
    /// failure is logged and reported (status `rejected`); the previous
    /// plan stays.
    fn publish(&mut self, done: Planned) {
        let micros = done.micros;
        let update = match done.result {
            Ok(u) => u,
            Err(PlanFailure::Cancelled) => {
                self.out.status.coalesced_count += 1;
                tracing::info!(
                    target: "vdpg serve",
                    "field {} generation {} not planned: a newer generation arrived during its plan (stopped after {:.3} s, coalesced)",
                    done.field_id,
                    done.generation,
                    done.micros as f64 / 1e6
                );
                return;
            }
            Err(e) => {
                let text = format!(
                    "field {} generation {} not planned: {e}; the previous plan stays",
                    done.field_id, done.generation
                );
                self.out
                    .reject(done.field_id, done.generation, &text, false);
                return;
            }
        };
        let planner = Arc::clone(&self.worker.planner);
        let planner = planner.lock().unwrap_or_else(PoisonError::into_inner);
        self.published = PlanOf {
            field_id: done.field_id,
            generation: done.generation,
            layer_height_nm: planner.layer_height_nm(),
        };
        self.out.status.plan_generation += 1;
        let about = self.about();
        self.out.send_update(about, &planner, &update);
        let n = planner.len() as u64;
        self.out.status.path_count = n;
        self.out.status.plan_micros = micros;
        self.out.status.set_message("");
        self.out.send_status(STATUS_PLANNED, 0);
        tracing::info!(
            target: "vdpg serve",
            "field {} generation {}: {} paths planned in {:.3} s{}: {}",
            done.field_id,
            done.generation,
            n,
            micros as f64 / 1e6,
            if done.final_flag { " (final)" } else { "" },
            update.describe(&planner)
        );
    }

    /// Gives up the incomplete generation when no block of it came for the
    /// assembly timeout (status `abandoned`).
    fn poll_assembly(&mut self) {
        if let Some(gone) = self.assembler.poll(Instant::now()) {
            self.out.abandoned(&gone);
            self.out.send_status(STATUS_ABANDONED, 0);
        }
    }

    /// Writes the accepted field to the checkpoint file (if any). A failure
    /// is logged and reported in the status message; the daemon keeps
    /// serving.
    fn save_checkpoint(&mut self) {
        let (Some(path), Some(c)) = (&self.checkpoint, self.assembler.current()) else {
            return;
        };
        if let Err(e) = crate::pipeline::checkpoint::save(path, c) {
            let text = format!("checkpoint not written: {e:#}");
            tracing::warn!(target: "vdpg serve", "{text}");
            self.out.status.set_message(&text);
        }
    }

    /// The generation in the checkpoint file, checked like a received
    /// block and field, accepted; `None` (logged) when there is none or it
    /// is bad.
    fn restore_checkpoint(&mut self) -> Option<Completed> {
        let path = self.checkpoint.clone()?;
        if !path.exists() {
            tracing::info!(target: "vdpg serve", "no checkpoint at {} yet", path.display());
            return None;
        }
        let restored = crate::pipeline::checkpoint::load(&path).and_then(|c| {
            let field = build_field(&c.grid, &c.cells, self.params.solid_threshold())?;
            Ok((c, field))
        });
        match restored {
            Ok((c, field)) => {
                tracing::info!(
                    target: "vdpg serve",
                    "restored field {} generation {} from {}",
                    c.field_id,
                    c.generation,
                    path.display()
                );
                let done = Completed {
                    field_id: c.field_id,
                    generation: c.generation,
                    field,
                    final_flag: false,
                };
                self.assembler.accept(c);
                Some(done)
            }
            Err(e) => {
                let text = format!("checkpoint {} ignored: {e:#}", path.display());
                tracing::warn!(target: "vdpg serve", "{text}");
                self.out.status.set_message(&text);
                None
            }
        }
    }
}

/// The planner's field of an assembled generation (its own validation:
/// grid, orientations of solid elements).
fn build_field(grid: &GridKey, cells: &[Cell], threshold: f64) -> Result<OrientationField> {
    let [nx, ny, nz] = grid.dims.map(|d| d as usize);
    let g = Grid::new(nx, ny, nz, grid.element_size, Vec3::from_array(grid.origin))?;
    let densities = cells.iter().map(|c| f64::from(c.density)).collect();
    let orientations = cells
        .iter()
        .map(|c| Vec3::from_array(c.orientation.map(f64::from)))
        .collect();
    Ok(OrientationField::new(
        g,
        densities,
        orientations,
        threshold,
    )?)
}

/// Every valid control request waiting (the invalid ones logged).
fn receive_requests(control: &ControlSubscriber) -> Vec<ControlMessage> {
    let mut requests = Vec::new();
    loop {
        let msg = match control.receive() {
            Ok(Some(s)) => *s.payload(),
            Ok(None) => break,
            Err(e) => {
                tracing::info!(target: "vdpg serve", "control receive failed: {e:?}");
                break;
            }
        };
        match validate_control(&msg) {
            Ok(()) => requests.push(msg),
            Err(e) => tracing::info!(target: "vdpg serve", "control message ignored: {e}"),
        }
    }
    requests
}

pub(crate) fn run(args: ServeArgs) -> std::result::Result<(), Failure> {
    let p = &args.pipeline;
    p.init_log();
    let printer = Printer::of(args.printer.as_deref()).code(EXIT_INPUT)?;
    let (config, params, road) =
        load_config_for(p.config.as_deref(), &p.set, &printer).code(EXIT_INPUT)?;
    if let Some(line) = road.describe(&params) {
        tracing::info!(target: "vdpg serve", "{line}");
        // The streamer will write this plan for this printer: a road it
        // cannot lay is refused before anything is planned.
        check_road(&params, params.layer_height(), &printer.profile).code(EXIT_INPUT)?;
    }
    let table = &config.serve;
    let limits = Limits::new(
        args.max_block_elements.unwrap_or(table.max_block_elements),
        args.max_grid_elements.unwrap_or(table.max_grid_elements),
        args.assembly_timeout.unwrap_or(table.assembly_timeout),
    )
    .map_err(anyhow::Error::from)
    .code(EXIT_INPUT)?;
    let policy = Policy::of(&args.replan, &config.replan).code(EXIT_INPUT)?;
    if let Some(path) = &args.checkpoint {
        // A checkpoint that could never be written is refused at start, not
        // logged at every generation.
        crate::files::check_writable(path).code(crate::exit::EXIT_OUTPUT)?;
    }
    serve(p, params, limits, policy, args.checkpoint.clone()).code(EXIT_FAILURE)
}

fn serve(
    p: &PipelineArgs,
    params: PlanParams,
    limits: Limits,
    policy: Policy,
    checkpoint: Option<PathBuf>,
) -> Result<()> {
    let ep = Endpoint::open(&p.prefix, "vdpg-serve").context("opening the pipeline")?;
    // Two daemons on one prefix would both answer the streamers, which then
    // resync for ever; a dead one was cleaned up above and is taken over.
    if let Some(pid) = ep.live_peers_named("vdpg-serve").first() {
        anyhow::bail!(
            "another vdpg serve (pid {pid}) is serving prefix {:?}: stop it first, or \
             use another --prefix",
            p.prefix
        );
    }
    // Listener first: a notification sent before it exists is lost.
    let listener = ep.daemon_listener()?;
    let clients = ep.client_notifier()?;
    let blocks = ep.block_subscriber()?;
    let control = ep.control_subscriber()?;
    let stuck = StuckPeers::default();
    let segments = ep.segment_publisher(&stuck)?;
    let heartbeat = ep.heartbeat_publisher()?;
    let status = ep.status_publisher()?;
    let mut d = Daemon {
        worker: Worker::start(Planner::new(policy, params.clone()))?,
        published: PlanOf::default(),
        resync_waiting: false,
        params,
        checkpoint,
        assembler: Assembler::new(limits),
        out: Outbox {
            ports: Ports {
                endpoint: &ep,
                segments: &segments,
                stuck: &stuck,
                heartbeat: &heartbeat,
                status: &status,
                clients: &clients,
            },
            // Random, chosen at start: tells streamers which daemon's
            // sequence numbers they hold.
            sender: SegmentSender::new(fresh_nonce()),
            status: StatusMessage::default(),
        },
    };
    tracing::info!(target: "vdpg serve", "serving under prefix {:?}", p.prefix);
    if let Some(done) = d.restore_checkpoint() {
        // Streamers of the previous daemon see the new daemon id and
        // resync; new ones get this plan in their first snapshot.
        d.accept(&done);
        d.schedule(done);
    }
    d.run(&listener, &control, &blocks);
    Ok(())
}

impl Daemon<'_> {
    /// The loop: heartbeat, wait for a notification, answer requests, take
    /// blocks and plan, give up a stale assembly, clean up dead peers;
    /// until SIGINT or SIGTERM.
    fn run(&mut self, listener: &Listener, control: &ControlSubscriber, blocks: &BlockSubscriber) {
        let ep = self.out.ports.endpoint;
        let mut last_cleanup = Instant::now();
        let mut last_beat: Option<Instant> = None;
        while !ep.termination_requested() {
            if last_beat.is_none_or(|t| t.elapsed() >= HEARTBEAT_INTERVAL) {
                self.out.send_heartbeat();
                last_beat = Some(Instant::now());
            }
            // While the worker plans, look for its plan every millisecond
            // (it cannot wake the listener).
            let nap = if self.worker.busy { 1 } else { 100 };
            transport::wait(listener, Duration::from_millis(nap));
            self.poll_worker();
            let requests = receive_requests(control);
            if !requests.is_empty() {
                // Attach every peer that appeared, then answer.
                let _ = blocks.update_connections();
                self.answer(&requests);
            }
            self.take_blocks(blocks);
            self.poll_assembly();
            if last_cleanup.elapsed() > Duration::from_secs(1) {
                let n = ep.cleanup_dead_nodes();
                if n > 0 {
                    tracing::info!(target: "vdpg serve", "removed {n} dead node(s)");
                }
                last_cleanup = Instant::now();
            }
        }
        self.out.send_status(STATUS_SHUTDOWN, 0);
        // Whatever peers killed since the last periodic cleanup left.
        ep.cleanup_dead_nodes();
        tracing::info!(target: "vdpg serve", "shutting down");
    }
}

#[cfg(test)]
mod tests {
    /// The library states the protocol's grid limit for `[serve]` without
    /// linking vdpg-ipc: the two must agree.
    #[test]
    fn the_config_default_grid_limit_is_the_protocols() {
        assert_eq!(
            vdpg::config::PROTOCOL_MAX_ELEMENTS,
            vdpg_ipc::validate::MAX_ELEMENTS
        );
        assert_eq!(
            vdpg::config::ServeSettings::default().max_grid_elements,
            vdpg_ipc::validate::MAX_ELEMENTS
        );
    }
}
