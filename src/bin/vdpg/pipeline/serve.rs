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
//! Overload rules (docs/reliability.md, "Overload"): blocks beyond
//! `--max-block-elements` or grids beyond `--max-grid-elements` are
//! rejected from their header alone; when several generations are complete
//! by the time the planner is free, only the newest is planned (the others
//! are *coalesced*: accepted and checkpointed, not planned); an incomplete
//! generation is *abandoned* when a block of another generation, field or
//! publisher arrives, or when none of its blocks came for
//! `--assembly-timeout` seconds. Each is counted in the status.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT};
use crate::files::load_config;
use crate::pipeline::replanning::{Planner, Policy, ReplanArgs};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vdpg::{Grid, OrientationField, PlanParams, Vec3};
use vdpg_ipc::transport::{
    self, fresh_nonce, send_copy, send_slice, Endpoint, HeartbeatPublisher, Notifier,
    SegmentPublisher, StatusPublisher, StuckPeers, UpdateConnections, HEARTBEAT_INTERVAL,
};
use vdpg_ipc::validate::{block_indices, validate_block, validate_control};
use vdpg_ipc::wire::{
    Cell, FieldBlockHeader, Heartbeat, Point, SegmentHeader, StatusMessage, CONTROL_RESYNC,
    FLAG_FINAL, OP_GENERATION_COMPLETE, OP_PATH_ADDED, OP_PATH_REMOVED, OP_RESET, PROTOCOL_VERSION,
    STATUS_ABANDONED, STATUS_ACCEPTED, STATUS_PLANNED, STATUS_READY, STATUS_REJECTED,
    STATUS_SHUTDOWN,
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
    /// rejected from its header (its payload is never read).
    #[arg(long, default_value_t = 1 << 20, value_name = "N")]
    max_block_elements: u64,
    /// Largest grid accepted, in elements (at most 2^24, the protocol's
    /// limit); the daemon allocates the assembled field from the grid.
    #[arg(long, default_value_t = vdpg_ipc::validate::MAX_ELEMENTS, value_name = "N")]
    max_grid_elements: u64,
    /// Seconds without a block after which an incomplete generation is
    /// abandoned (its producer is gone).
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    assembly_timeout: f64,
    #[command(flatten)]
    replan: ReplanArgs,
}

/// Most blocks taken in one pass of the loop before the newest complete
/// generation is planned: a producer that never pauses cannot starve the
/// planner.
const MAX_BLOCKS_PER_PASS: usize = 4096;

/// The daemon's limits (from the flags, validated).
#[derive(Debug, Clone, Copy)]
struct Limits {
    max_block_elements: u64,
    max_grid_elements: u64,
    assembly_timeout: Duration,
}

impl Limits {
    fn of(args: &ServeArgs) -> Result<Self> {
        let max = vdpg_ipc::validate::MAX_ELEMENTS;
        anyhow::ensure!(
            (1..=max).contains(&args.max_grid_elements),
            "--max-grid-elements {} is outside 1 ..= {max}",
            args.max_grid_elements
        );
        anyhow::ensure!(
            args.max_block_elements >= 1,
            "--max-block-elements must be at least 1"
        );
        anyhow::ensure!(
            args.assembly_timeout.is_finite() && args.assembly_timeout > 0.0,
            "--assembly-timeout {} must be a positive number of seconds",
            args.assembly_timeout
        );
        Ok(Self {
            max_block_elements: args.max_block_elements,
            max_grid_elements: args.max_grid_elements,
            assembly_timeout: Duration::from_secs_f64(args.assembly_timeout.min(1e6)),
        })
    }

    /// Refuses a block from its header alone when it or its grid exceeds
    /// the limits.
    fn check(&self, h: &FieldBlockHeader) -> std::result::Result<(), String> {
        let n = |d: [u32; 3]| d.iter().map(|&v| u64::from(v)).product::<u64>();
        let (block, grid) = (n(h.block_dims), n(h.grid_dims));
        if block > self.max_block_elements {
            return Err(format!(
                "block rejected: block {} of generation {} has {block} elements, more than the limit of {} (--max-block-elements)",
                h.block_index, h.generation, self.max_block_elements
            ));
        }
        if grid > self.max_grid_elements {
            return Err(format!(
                "block rejected: grid {:?} of generation {} has {grid} elements, more than the limit of {} (--max-grid-elements)",
                h.grid_dims, h.generation, self.max_grid_elements
            ));
        }
        Ok(())
    }
}

/// Why a block was refused.
struct Refusal {
    text: String,
    /// Over a size limit (counted apart in the status).
    oversize: bool,
}

impl From<String> for Refusal {
    fn from(text: String) -> Self {
        Self {
            text,
            oversize: false,
        }
    }
}

/// The grid part of a block header; blocks of one generation must agree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GridKey {
    pub dims: [u32; 3],
    pub element_size: f64,
    pub origin: [f64; 3],
}

impl GridKey {
    fn of(h: &FieldBlockHeader) -> Self {
        Self {
            dims: h.grid_dims,
            element_size: h.element_size,
            origin: h.origin,
        }
    }
    fn elements(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }
}

impl GridKey {
    /// The header of one block covering the whole grid (what a checkpoint
    /// is checked as).
    pub(crate) fn whole_block(&self, field_id: u64, generation: u64) -> FieldBlockHeader {
        FieldBlockHeader {
            protocol_version: PROTOCOL_VERSION,
            flags: 0,
            field_id,
            generation,
            grid_dims: self.dims,
            block_index: 0,
            element_size: self.element_size,
            origin: self.origin,
            block_origin: [0; 3],
            block_dims: self.dims,
            block_count: 1,
            reserved: 0,
        }
    }
}

/// A generation being assembled.
struct Assembly {
    field_id: u64,
    generation: u64,
    grid: GridKey,
    block_count: u32,
    received: Vec<bool>,
    remaining: u32,
    cells: Vec<Cell>,
    final_flag: bool,
    /// The iceoryx2 publisher its blocks came from.
    publisher: u128,
    /// When its last block arrived.
    last_block: Instant,
}

/// The accepted field.
pub(crate) struct Current {
    pub field_id: u64,
    pub generation: u64,
    pub grid: GridKey,
    pub cells: Vec<Cell>,
}

struct Daemon {
    params: PlanParams,
    limits: Limits,
    /// Random, chosen at start: tells streamers which daemon's sequence
    /// numbers they hold.
    daemon_id: u64,
    beats: u64,
    checkpoint: Option<PathBuf>,
    assembly: Option<Assembly>,
    current: Option<Current>,
    /// The plan state and the published paths.
    planner: Planner,
    sequence: u64,
    /// Segment sends failed since the last success.
    lost: u64,
    status: StatusMessage,
}

/// A field generation was complete and valid.
struct Completed {
    field_id: u64,
    generation: u64,
    field: OrientationField,
    final_flag: bool,
}

impl Daemon {
    fn log(&self, text: &str) {
        tracing::info!(target: "vdpg serve", "{text}");
    }

    /// Gives up the incomplete generation (if any), counted in the status.
    fn abandon(&mut self, why: &str) {
        if let Some(a) = self.assembly.take() {
            self.status.abandoned_count += 1;
            let text = format!(
                "generation {} of field {} abandoned with {} of {} blocks missing ({why})",
                a.generation, a.field_id, a.remaining, a.block_count
            );
            tracing::warn!(target: "vdpg serve", "{text}");
            self.status.set_message(&text);
        }
    }

    /// Takes one block from `publisher`; `Ok(Some)` when it completed a
    /// valid generation.
    fn take_block(
        &mut self,
        h: &FieldBlockHeader,
        cells: &[Cell],
        publisher: u128,
    ) -> std::result::Result<Option<Completed>, Refusal> {
        self.limits.check(h).map_err(|text| Refusal {
            text,
            oversize: true,
        })?;
        validate_block(h, cells).map_err(|e| format!("block rejected: {e}"))?;
        let key = GridKey::of(h);
        if let Some(c) = &self.current {
            if c.field_id == h.field_id && h.generation <= c.generation {
                return Err(format!(
                    "block rejected: generation {} of field {} is not newer than the accepted {}",
                    h.generation, h.field_id, c.generation
                )
                .into());
            }
        }
        let same = |a: &Assembly| {
            a.field_id == h.field_id && a.generation == h.generation && a.publisher == publisher
        };
        match &self.assembly {
            Some(a) if same(a) => {
                if a.grid != key || a.block_count != h.block_count {
                    return Err(format!(
                        "block rejected: grid or block count differs from earlier blocks of generation {}",
                        h.generation
                    )
                    .into());
                }
                if a.received[h.block_index as usize] {
                    return Err(format!(
                        "block rejected: block {} of generation {} arrived twice",
                        h.block_index, h.generation
                    )
                    .into());
                }
            }
            Some(a)
                if a.field_id == h.field_id
                    && a.publisher == publisher
                    && h.generation < a.generation =>
            {
                return Err(format!(
                    "block rejected: generation {} is older than the one being assembled ({})",
                    h.generation, a.generation
                )
                .into());
            }
            other => {
                if let Some(a) = other {
                    let why = if a.publisher != publisher {
                        "a block from another producer arrived"
                    } else {
                        "a block of another generation arrived"
                    };
                    self.abandon(why);
                }
                // Unsent blocks keep the accepted field's values when the
                // grid is the same (a delta), else they are void.
                let cells = match &self.current {
                    Some(c) if c.grid == key => c.cells.clone(),
                    _ => vec![Cell::default(); key.elements()],
                };
                self.assembly = Some(Assembly {
                    field_id: h.field_id,
                    generation: h.generation,
                    grid: key,
                    block_count: h.block_count,
                    received: vec![false; h.block_count as usize],
                    remaining: h.block_count,
                    cells,
                    final_flag: false,
                    publisher,
                    last_block: Instant::now(),
                });
            }
        }
        let Some(a) = self.assembly.as_mut() else {
            return Err(String::from("internal: no assembly").into());
        };
        a.last_block = Instant::now();
        // The validator's own index arithmetic (fuzzed: always inside the
        // grid for an accepted header); `get_mut` so that even a broken
        // invariant is an error, not a panic.
        for (i, cell) in block_indices(h).zip(cells) {
            *a.cells
                .get_mut(i)
                .ok_or_else(|| format!("internal: cell index {i} outside the grid"))? = *cell;
        }
        a.received[h.block_index as usize] = true;
        a.remaining -= 1;
        a.final_flag |= h.flags & FLAG_FINAL != 0;
        if a.remaining > 0 {
            return Ok(None);
        }
        let Some(a) = self.assembly.take() else {
            return Err(String::from("internal: no assembly").into());
        };
        let field = build_field(&a.grid, &a.cells, self.params.solid_threshold()).map_err(|e| {
            Refusal::from(format!(
                "generation {} of field {} rejected: {e:#}",
                a.generation, a.field_id
            ))
        })?;
        let done = Completed {
            field_id: a.field_id,
            generation: a.generation,
            field,
            final_flag: a.final_flag,
        };
        self.current = Some(Current {
            field_id: a.field_id,
            generation: a.generation,
            grid: a.grid,
            cells: a.cells,
        });
        Ok(Some(done))
    }
}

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

/// The ports the daemon sends on.
struct Out<'a> {
    endpoint: &'a Endpoint,
    segments: &'a SegmentPublisher,
    stuck: &'a StuckPeers,
    heartbeat: &'a HeartbeatPublisher,
    status: &'a StatusPublisher,
    clients: &'a Notifier,
}

impl Daemon {
    fn send_status(&mut self, out: &Out<'_>, kind: u32, nonce: u64) {
        self.status.kind = kind;
        self.status.nonce = nonce;
        self.status.last_sequence = self.sequence;
        if let Err(e) = send_copy(out.status, "status", self.status) {
            self.log(&format!("{e}"));
        }
        transport::notify(out.clients);
    }

    /// Publishes a heartbeat: the last sequence number sent. Never blocks
    /// (the heartbeat service overwrites the oldest sample).
    fn send_heartbeat(&mut self, out: &Out<'_>) {
        self.beats += 1;
        let beat = Heartbeat {
            protocol_version: PROTOCOL_VERSION,
            reserved: 0,
            daemon_id: self.daemon_id,
            last_sequence: self.sequence,
            plan_generation: self.status.plan_generation,
            beat: self.beats,
        };
        if let Err(e) = send_copy(out.heartbeat, "heartbeat", beat) {
            self.log(&format!("{e}"));
        }
    }

    fn reject(&mut self, out: &Out<'_>, h: &FieldBlockHeader, refusal: &Refusal) {
        let text = &refusal.text;
        tracing::warn!(target: "vdpg serve", "{text}");
        self.status.rejected_field_id = h.field_id;
        self.status.rejected_generation = h.generation;
        self.status.rejected_count += 1;
        if refusal.oversize {
            self.status.oversize_count += 1;
        }
        self.status.set_message(text);
        self.send_status(out, STATUS_REJECTED, 0);
    }

    /// Sends one segment message; a failed send (backpressure timeout) is
    /// logged: the sequence number still advances, so a streamer sees the
    /// gap and resyncs.
    fn send_segment(&mut self, out: &Out<'_>, op: u32, path_id: u64, layer: u32, points: &[Point]) {
        self.sequence += 1;
        let (field_id, field_generation) = self
            .current
            .as_ref()
            .map_or((0, 0), |c| (c.field_id, c.generation));
        let header = SegmentHeader {
            protocol_version: PROTOCOL_VERSION,
            op,
            sequence: self.sequence,
            plan_generation: self.status.plan_generation,
            field_id,
            field_generation,
            path_id,
            layer,
            reserved: 0,
            daemon_id: self.daemon_id,
        };
        match send_slice(out.segments, "segments", header, points) {
            Ok(_) => {
                if self.lost > 0 {
                    tracing::warn!(
                        target: "vdpg serve",
                        "{} segment message(s) did not reach every streamer",
                        self.lost
                    );
                    self.lost = 0;
                }
            }
            Err(e) => {
                // Logged once per run of failures: a stuck streamer fails
                // every message until it drains or dies.
                if self.lost == 0 {
                    tracing::warn!(
                        target: "vdpg serve",
                        "segment {} not delivered to every streamer: {e}",
                        self.sequence
                    );
                }
                self.lost += 1;
            }
        }
        transport::notify(out.clients);
    }

    /// Sends the whole current plan: reset, every path, generation
    /// complete (if there is a plan).
    fn send_snapshot(&mut self, out: &Out<'_>) {
        self.before_burst(out);
        self.send_segment(out, OP_RESET, 0, 0, &[]);
        let planner = std::mem::take(&mut self.planner);
        for (id, p) in planner.paths() {
            self.send_segment(out, OP_PATH_ADDED, id, p.layer, &p.points);
        }
        self.planner = planner;
        if self.status.plan_generation > 0 {
            let n = self.planner.len() as u64;
            self.send_segment(out, OP_GENERATION_COMPLETE, n, 0, &[]);
        }
        self.send_heartbeat(out);
    }

    /// Before many sends: remove dead peers (a SIGKILLed streamer still
    /// counts as connected and would stall every send for the backpressure
    /// timeout once its buffer is full) and attach new ones.
    fn before_burst(&mut self, out: &Out<'_>) {
        let n = out.endpoint.cleanup_dead_nodes();
        if n > 0 {
            self.log(&format!("removed {n} dead node(s)"));
        }
        let _ = out.segments.update_connections();
    }

    /// Accepts a completed generation: status and checkpoint. It is
    /// planned unless a newer one completes before the planner is free.
    fn accept(&mut self, out: &Out<'_>, done: &Completed) {
        self.status.accepted_field_id = done.field_id;
        self.status.accepted_generation = done.generation;
        self.save_checkpoint();
        self.send_status(out, STATUS_ACCEPTED, 0);
    }

    /// An accepted generation that will not be planned: a newer one is
    /// complete.
    fn coalesce(&mut self, old: &Completed, newer: &Completed) {
        self.status.coalesced_count += 1;
        self.log(&format!(
            "field {} generation {} not planned: generation {} is already complete (coalesced)",
            old.field_id, old.generation, newer.generation
        ));
    }

    /// Plans the completed (and accepted) generation and publishes the
    /// delta: `path removed` for the removed paths only, `path added` for
    /// the added ones, then `generation complete`. A planner failure is
    /// logged and reported (status `rejected`); the previous plan stays.
    fn plan_and_publish(&mut self, out: &Out<'_>, done: Completed) {
        let started = Instant::now();
        let result = self.planner.plan(done.field, done.final_flag);
        let micros = started.elapsed().as_micros() as u64;
        let update = match result {
            Ok(u) => u,
            Err(e) => {
                let text = format!(
                    "field {} generation {} not planned: {e}; the previous plan stays",
                    done.field_id, done.generation
                );
                tracing::warn!(target: "vdpg serve", "{text}");
                self.status.rejected_field_id = done.field_id;
                self.status.rejected_generation = done.generation;
                self.status.rejected_count += 1;
                self.status.set_message(&text);
                self.send_status(out, STATUS_REJECTED, 0);
                return;
            }
        };
        self.status.plan_generation += 1;
        self.before_burst(out);
        for &id in &update.removed {
            self.send_segment(out, OP_PATH_REMOVED, id, 0, &[]);
        }
        let planner = std::mem::take(&mut self.planner);
        for &id in &update.added {
            if let Some(p) = planner.path(id) {
                self.send_segment(out, OP_PATH_ADDED, id, p.layer, &p.points);
            }
        }
        self.planner = planner;
        let n = self.planner.len() as u64;
        self.send_segment(out, OP_GENERATION_COMPLETE, n, 0, &[]);
        self.send_heartbeat(out);
        self.status.path_count = n;
        self.status.plan_micros = micros;
        self.status.set_message("");
        self.send_status(out, STATUS_PLANNED, 0);
        self.log(&format!(
            "field {} generation {}: {} paths planned in {:.3} s{}: {}",
            done.field_id,
            done.generation,
            n,
            micros as f64 / 1e6,
            if done.final_flag { " (final)" } else { "" },
            update.describe(&self.planner)
        ));
    }
}

impl Daemon {
    /// Writes the accepted field to the checkpoint file (if any). A failure
    /// is logged and reported in the status message; the daemon keeps
    /// serving.
    fn save_checkpoint(&mut self) {
        let (Some(path), Some(c)) = (&self.checkpoint, &self.current) else {
            return;
        };
        if let Err(e) = crate::pipeline::checkpoint::save(path, c) {
            let text = format!("checkpoint not written: {e:#}");
            tracing::warn!(target: "vdpg serve", "{text}");
            self.status.set_message(&text);
        }
    }

    /// The generation in the checkpoint file, checked like a received
    /// block and field; `None` (logged) when there is none or it is bad.
    fn restore_checkpoint(&mut self) -> Option<Completed> {
        let path = self.checkpoint.clone()?;
        if !path.exists() {
            self.log(&format!("no checkpoint at {} yet", path.display()));
            return None;
        }
        let restored = crate::pipeline::checkpoint::load(&path).and_then(|c| {
            let field = build_field(&c.grid, &c.cells, self.params.solid_threshold())?;
            Ok((c, field))
        });
        match restored {
            Ok((c, field)) => {
                self.log(&format!(
                    "restored field {} generation {} from {}",
                    c.field_id,
                    c.generation,
                    path.display()
                ));
                let done = Completed {
                    field_id: c.field_id,
                    generation: c.generation,
                    field,
                    final_flag: false,
                };
                self.current = Some(c);
                Some(done)
            }
            Err(e) => {
                let text = format!("checkpoint {} ignored: {e:#}", path.display());
                tracing::warn!(target: "vdpg serve", "{text}");
                self.status.set_message(&text);
                None
            }
        }
    }
}

pub(crate) fn run(args: ServeArgs) -> std::result::Result<(), Failure> {
    let p = &args.pipeline;
    p.init_log();
    let (_, params) = load_config(p.config.as_deref(), &p.set).code(EXIT_INPUT)?;
    let limits = Limits::of(&args).code(EXIT_INPUT)?;
    let policy = Policy::of(&args.replan).code(EXIT_INPUT)?;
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
    // Listener first: a notification sent before it exists is lost.
    let listener = ep.daemon_listener()?;
    let clients = ep.client_notifier()?;
    let blocks = ep.block_subscriber()?;
    let control = ep.control_subscriber()?;
    let stuck = StuckPeers::default();
    let segments = ep.segment_publisher(&stuck)?;
    let heartbeat = ep.heartbeat_publisher()?;
    let status = ep.status_publisher()?;
    let out = Out {
        endpoint: &ep,
        segments: &segments,
        stuck: &stuck,
        heartbeat: &heartbeat,
        status: &status,
        clients: &clients,
    };
    let mut d = Daemon {
        planner: Planner::new(policy, params.clone()),
        params,
        limits,
        daemon_id: fresh_nonce(),
        beats: 0,
        checkpoint,
        assembly: None,
        current: None,
        sequence: 0,
        lost: 0,
        status: StatusMessage::default(),
    };
    d.log(&format!("serving under prefix {:?}", p.prefix));
    if let Some(done) = d.restore_checkpoint() {
        // Streamers of the previous daemon see the new daemon id and
        // resync; new ones get this plan in their first snapshot.
        d.accept(&out, &done);
        d.plan_and_publish(&out, done);
    }
    let mut last_cleanup = Instant::now();
    let mut last_beat: Option<Instant> = None;
    while !ep.termination_requested() {
        if last_beat.is_none_or(|t| t.elapsed() >= HEARTBEAT_INTERVAL) {
            d.send_heartbeat(&out);
            last_beat = Some(Instant::now());
        }
        transport::wait(&listener, Duration::from_millis(100));
        // All pending requests at once: one snapshot answers every resync
        // among them (streamers repeat theirs while the daemon plans).
        let mut requests = Vec::new();
        loop {
            let msg = match control.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => break,
                Err(e) => {
                    d.log(&format!("control receive failed: {e:?}"));
                    break;
                }
            };
            match validate_control(&msg) {
                Ok(()) => requests.push(msg),
                Err(e) => d.log(&format!("control message ignored: {e}")),
            }
        }
        if !requests.is_empty() {
            // Attach every peer that appeared, then answer.
            let _ = blocks.update_connections();
            let _ = status.update_connections();
            let _ = segments.update_connections();
            if requests.iter().any(|m| m.kind == CONTROL_RESYNC) {
                // The asker runs (again): wait for full buffers once more
                // instead of skipping a peer that was stuck a moment ago.
                out.stuck.forget_all();
                d.send_snapshot(&out);
            }
            for m in &requests {
                d.send_status(&out, STATUS_READY, m.nonce);
            }
        }
        // Every block waiting, then one plan of the newest complete
        // generation: a producer faster than the planner is coalesced to
        // its newest generation instead of being planned generation by
        // generation (the queue itself is bounded by the subscriber
        // buffer and the producer's backpressure).
        let mut newest: Option<Completed> = None;
        for _ in 0..MAX_BLOCKS_PER_PASS {
            let taken = match blocks.receive() {
                Ok(Some(s)) => {
                    d.status.blocks_received += 1;
                    let h = *s.user_header();
                    let publisher = s.header().publisher_id().value();
                    (h, d.take_block(&h, s.payload(), publisher))
                }
                Ok(None) => break,
                Err(e) => {
                    d.log(&format!("block receive failed: {e:?}"));
                    break;
                }
            };
            match taken {
                (_, Ok(None)) => {}
                (_, Ok(Some(done))) => {
                    d.accept(&out, &done);
                    if let Some(old) = newest.take() {
                        d.coalesce(&old, &done);
                    }
                    newest = Some(done);
                }
                (h, Err(refusal)) => d.reject(&out, &h, &refusal),
            }
        }
        if let Some(done) = newest {
            d.plan_and_publish(&out, done);
        }
        if d.assembly
            .as_ref()
            .is_some_and(|a| a.last_block.elapsed() > d.limits.assembly_timeout)
        {
            d.abandon("no block for the assembly timeout");
            d.send_status(&out, STATUS_ABANDONED, 0);
        }
        if last_cleanup.elapsed() > Duration::from_secs(1) {
            let n = ep.cleanup_dead_nodes();
            if n > 0 {
                d.log(&format!("removed {n} dead node(s)"));
            }
            last_cleanup = Instant::now();
        }
    }
    d.send_status(&out, STATUS_SHUTDOWN, 0);
    // Whatever peers killed since the last periodic cleanup left.
    ep.cleanup_dead_nodes();
    d.log("shutting down");
    Ok(())
}
