//! Latency and throughput of the shared-memory pipeline, against the
//! in-process plan of the same field in the same run.
//!
//! Run: `cargo bench --bench ipc` (a plain binary, `harness = false`);
//! with `--features bridge` it first compares shared memory with two
//! `vdpg bridge` processes over Zenoh (`ipc/bridge.rs`).
//! `VDPG_BENCH_ITERS` sets the repetitions (default 5);
//! `VDPG_BENCH_REPLAN` the daemon's `--replan` (default `full`, so every
//! generation is a whole plan to compare with the in-process one). Figures:
//! docs/benchmarks.md, section "IPC".
//!
//! The bench starts the real daemon (`vdpg serve`, its own prefix) and is
//! producer and streamer itself, speaking the wire protocol through
//! `vdpg-ipc`. Each measured generation records, from the moment the first
//! block is loaned:
//! - `accepted`: the daemon's "accepted" status arrived (blocks moved,
//!   validated, assembled, field built; no planning yet);
//! - `first segment`: the first segment message of the new plan arrived
//!   (the daemon plans before it sends anything);
//! - `complete`: "generation complete" arrived (every path received);
//! - the daemon's own plan time (`plan_micros` of its "planned" status).
//!
//! The time the IPC adds to a plan is `complete − daemon plan time`; the
//! in-process plan time of the same field is measured first, as baseline.

#[cfg(feature = "bridge")]
#[path = "ipc/bridge.rs"]
mod bridge;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use vdpg::{plan, Grid, OrientationField, PlanParams, Vec3};
use vdpg_ipc::transport::{
    self, fresh_nonce, request_ready, send_slice, BlockPublisher, ClientPorts, Endpoint, Listener,
    Notifier, SegmentSubscriber, StatusSubscriber, UpdateConnections,
};
use vdpg_ipc::wire::{
    Cell, FieldBlockHeader, CONTROL_HELLO, OP_GENERATION_COMPLETE, PROTOCOL_VERSION,
    STATUS_ACCEPTED, STATUS_PLANNED, STATUS_REJECTED,
};

const DEADLINE: Duration = Duration::from_secs(120);

/// The daemon, stopped with SIGTERM (and its files removed) on drop.
struct Daemon {
    child: Child,
    prefix: String,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        for f in transport::files_of_prefix(&self.prefix) {
            let _ = std::fs::remove_file(f);
        }
    }
}

/// The bench's ports: producer and streamer in one.
struct Client {
    ep: Endpoint,
    listener: Listener,
    status: StatusSubscriber,
    segments: SegmentSubscriber,
    control: vdpg_ipc::transport::ControlPublisher,
    daemon: Notifier,
    blocks: BlockPublisher,
    last_sequence: u64,
}

/// A field as cells on the wire, plus its grid.
struct WireField {
    dims: [u32; 3],
    element_size: f64,
    cells: Vec<Cell>,
}

impl WireField {
    /// The planner's field of exactly these (f32) values, as the daemon
    /// builds it.
    fn to_field(&self, threshold: f64) -> OrientationField {
        let [nx, ny, nz] = self.dims.map(|d| d as usize);
        let g = Grid::new(nx, ny, nz, self.element_size, Vec3::ZERO).expect("grid");
        OrientationField::new(
            g,
            self.cells.iter().map(|c| f64::from(c.density)).collect(),
            self.cells
                .iter()
                .map(|c| Vec3::from_array(c.orientation.map(f64::from)))
                .collect(),
            threshold,
        )
        .expect("field")
    }
}

/// One measured generation (seconds from the first loan).
#[derive(Clone, Copy)]
struct Timing {
    accepted: f64,
    first_segment: f64,
    complete: f64,
    daemon_plan: f64,
    segment_messages: u64,
    points: u64,
}

impl Client {
    fn connect(prefix: &str, largest_block: usize) -> Self {
        let ep = Endpoint::open(prefix, "bench-ipc").expect("endpoint");
        let listener = ep.client_listener().expect("listener");
        let status = ep.status_subscriber().expect("status");
        let segments = ep.segment_subscriber().expect("segments");
        let control = ep.control_publisher().expect("control");
        let daemon = ep.daemon_notifier().expect("notifier");
        let blocks = ep.block_publisher(largest_block).expect("blocks");
        let _ = segments.update_connections();
        let _ = blocks.update_connections();
        let c = Self {
            ep,
            listener,
            status,
            segments,
            control,
            daemon,
            blocks,
            last_sequence: 0,
        };
        c.hello();
        c
    }

    fn hello(&self) {
        let ports = ClientPorts {
            endpoint: &self.ep,
            control: &self.control,
            daemon: &self.daemon,
            status: &self.status,
            listener: &self.listener,
        };
        request_ready(&ports, CONTROL_HELLO, fresh_nonce(), DEADLINE, &mut |_| {})
            .expect("daemon ready");
    }

    /// Sends `blocks` (origin, dims, cells) as generation `generation` and
    /// waits for the plan; checks every segment sequence number.
    fn generation(
        &mut self,
        f: &WireField,
        generation: u64,
        blocks: &[([u32; 3], [u32; 3], Vec<Cell>)],
    ) -> Timing {
        let t0 = Instant::now();
        let count = blocks.len() as u32;
        for (i, (origin, dims, cells)) in blocks.iter().enumerate() {
            let h = FieldBlockHeader {
                protocol_version: PROTOCOL_VERSION,
                flags: 0,
                field_id: 1,
                generation,
                grid_dims: f.dims,
                block_index: i as u32,
                element_size: f.element_size,
                origin: [0.0; 3],
                block_origin: *origin,
                block_dims: *dims,
                block_count: count,
                reserved: 0,
            };
            let n = send_slice(&self.blocks, "field", h, cells).expect("send");
            assert_eq!(n, 1, "block not delivered");
            transport::notify(&self.daemon);
        }
        let mut t = Timing {
            accepted: 0.0,
            first_segment: 0.0,
            complete: 0.0,
            daemon_plan: 0.0,
            segment_messages: 0,
            points: 0,
        };
        let mut planned = false;
        let mut complete = false;
        while !(planned && complete) {
            assert!(t0.elapsed() < DEADLINE, "no plan within {DEADLINE:?}");
            transport::wait(&self.listener, Duration::from_millis(5));
            while let Some(s) = self.status.receive().expect("status") {
                let m = s.payload();
                assert!(m.kind != STATUS_REJECTED, "rejected: {}", m.message_text());
                if m.accepted_generation == generation {
                    if m.kind == STATUS_ACCEPTED {
                        t.accepted = t0.elapsed().as_secs_f64();
                    }
                    if m.kind == STATUS_PLANNED {
                        t.daemon_plan = m.plan_micros as f64 / 1e6;
                        planned = true;
                    }
                }
            }
            while let Some(s) = self.segments.receive().expect("segments") {
                let h = *s.user_header();
                if self.last_sequence != 0 {
                    assert_eq!(h.sequence, self.last_sequence + 1, "segment lost");
                }
                self.last_sequence = h.sequence;
                if h.field_generation != generation {
                    continue;
                }
                if t.segment_messages == 0 {
                    t.first_segment = t0.elapsed().as_secs_f64();
                }
                t.segment_messages += 1;
                t.points += s.payload().len() as u64;
                if h.op == OP_GENERATION_COMPLETE {
                    t.complete = t0.elapsed().as_secs_f64();
                    complete = true;
                }
            }
        }
        t
    }
}

/// Tiles the grid into blocks of at most `max` elements (whole rows).
fn blocks_of(f: &WireField, max: usize) -> Vec<([u32; 3], [u32; 3], Vec<Cell>)> {
    let [nx, ny, nz] = f.dims;
    let rows = (max / nx as usize).clamp(1, ny as usize) as u32;
    let mut out = Vec::new();
    for z in 0..nz {
        for y in (0..ny).step_by(rows as usize) {
            let by = rows.min(ny - y);
            let mut cells = Vec::with_capacity((nx * by) as usize);
            for yy in y..y + by {
                let row = (nx * (yy + ny * z)) as usize;
                cells.extend_from_slice(&f.cells[row..row + nx as usize]);
            }
            out.push(([0, y, z], [nx, by, 1], cells));
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn ms(s: f64) -> String {
    format!("{:.2} ms", s * 1e3)
}

fn main() {
    let iters: usize = std::env::var("VDPG_BENCH_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5)
        .max(1);
    // With the bridge built: its rows first (`VDPG_BENCH_ONLY=bridge`:
    // only them).
    #[cfg(feature = "bridge")]
    {
        bridge::rows(std::process::id());
        if std::env::var("VDPG_BENCH_ONLY").is_ok_and(|v| v == "bridge") {
            return;
        }
    }
    let config = vdpg::config::Config::from_toml("", &[]).expect("default config");
    let params = PlanParams::new(config.plan.clone()).expect("default parameters");
    let threshold = params.solid_threshold();

    // The MBB field as the wire carries it (f32).
    let mbb = vdpg::cases::mbb_beam(threshold).expect("mbb");
    let [nx, ny, nz] = mbb.grid().dims();
    let wire = WireField {
        dims: [nx as u32, ny as u32, nz as u32],
        element_size: mbb.grid().element_size(),
        cells: mbb
            .densities()
            .iter()
            .zip(mbb.orientations())
            .map(|(&d, o)| Cell {
                density: d as f32,
                orientation: o.to_array().map(|v| v as f32),
            })
            .collect(),
    };

    // Baseline: the in-process plan of the same field.
    let field = wire.to_field(threshold);
    let mut in_process = Vec::new();
    let mut paths = 0;
    for _ in 0..iters {
        let t = Instant::now();
        let r = plan::plan(&field, &params);
        in_process.push(t.elapsed().as_secs_f64());
        paths = r.paths.len();
    }

    let prefix = format!("bench{}", std::process::id());
    for f in transport::files_of_prefix(&prefix) {
        let _ = std::fs::remove_file(f);
    }
    // Every generation planned in full (`VDPG_BENCH_REPLAN=incremental`:
    // the daemon's default, under which a repeated field replans nothing),
    // so the daemon's figures compare with the in-process plan.
    let replan = std::env::var("VDPG_BENCH_REPLAN").unwrap_or_else(|_| "full".into());
    let child = Command::new(env!("CARGO_BIN_EXE_vdpg"))
        .args(["serve", "-q", "--prefix", &prefix, "--replan", &replan])
        .stdin(Stdio::null())
        .spawn()
        .expect("start vdpg serve");
    let _daemon = Daemon {
        child,
        prefix: prefix.clone(),
    };
    let block_cells = 1 << 16;
    let mut client = Client::connect(&prefix, block_cells);
    let mut generation = 0;

    // Transport latency alone: hello → ready round trips (control message,
    // event, status message, event; no planning).
    let mut round_trips = Vec::new();
    for _ in 0..200 {
        let t = Instant::now();
        client.hello();
        round_trips.push(t.elapsed().as_secs_f64());
    }

    // Full-field updates: every block (the MBB fits in one).
    let full_blocks = blocks_of(&wire, block_cells);
    let mut full = Vec::new();
    for _ in 0..iters {
        generation += 1;
        full.push(client.generation(&wire, generation, &full_blocks));
    }

    // The same field in one block per row (8 blocks): the per-block cost,
    // beside the Python producer's figures (docs/ipc.md, "Publish rate").
    let row_blocks = blocks_of(&wire, wire.dims[0] as usize);
    let mut rows = Vec::new();
    for _ in 0..iters {
        generation += 1;
        rows.push(client.generation(&wire, generation, &row_blocks));
    }

    // Small updates: one element of a solid cell, turned a little each
    // time, as a one-element delta block.
    let solid = wire
        .cells
        .iter()
        .position(|c| c.density > 0.9)
        .expect("a solid element");
    let (sx, sy) = (solid as u32 % wire.dims[0], solid as u32 / wire.dims[0]);
    let mut small = Vec::new();
    for k in 0..iters {
        generation += 1;
        let mut c = wire.cells[solid];
        c.orientation[1] += if k % 2 == 0 { 0.01 } else { 0.0 };
        small.push(client.generation(&wire, generation, &[([sx, sy, 0], [1, 1, 1], vec![c])]));
    }

    // Throughput of field blocks: a 1 M-element grid (16 MiB of cells) in
    // 64 Ki-cell blocks, void but for a small solid cube, so the plan is
    // short and `accepted` measures moving and assembling the blocks.
    let big_dims = [128u32, 128, 64];
    let n = big_dims.iter().map(|&d| d as usize).product::<usize>();
    let mut big_cells = vec![Cell::default(); n];
    for z in 0..4 {
        for y in 0..4 {
            for x in 0..4 {
                big_cells[x + 128 * (y + 128 * z)] = Cell {
                    density: 1.0,
                    orientation: [1.0, 0.0, 0.0],
                };
            }
        }
    }
    let big = WireField {
        dims: big_dims,
        element_size: 1.0,
        cells: big_cells,
    };
    let big_blocks = blocks_of(&big, block_cells);
    let mut bulk = Vec::new();
    for _ in 0..iters {
        generation += 1;
        bulk.push(client.generation(&big, generation, &big_blocks));
    }

    let col = |v: &[Timing], f: fn(&Timing) -> f64| median(v.iter().map(f).collect());
    println!("IPC bench, {iters} runs each, medians (prefix {prefix}, --replan {replan})");
    println!(
        "in-process plan of the MBB field ({paths} paths): {}",
        ms(median(in_process.clone()))
    );
    let p99 = {
        let mut v = round_trips.clone();
        v.sort_by(f64::total_cmp);
        v[v.len() * 99 / 100]
    };
    println!(
        "hello → ready round trip (200): median {:.1} µs, p99 {:.1} µs",
        median(round_trips) * 1e6,
        p99 * 1e6
    );
    println!("| update | blocks | cells | accepted | first segment | complete | daemon plan | IPC added (complete − plan) |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for (name, v, blocks, cells) in [
        ("MBB full field", &full, full_blocks.len(), wire.cells.len()),
        (
            "MBB full field, a block per row",
            &rows,
            row_blocks.len(),
            wire.cells.len(),
        ),
        ("MBB one element", &small, 1, 1),
        ("1 M void + cube", &bulk, big_blocks.len(), big.cells.len()),
    ] {
        println!(
            "| {name} | {blocks} | {cells} | {} | {} | {} | {} | {} |",
            ms(col(v, |t| t.accepted)),
            ms(col(v, |t| t.first_segment)),
            ms(col(v, |t| t.complete)),
            ms(col(v, |t| t.daemon_plan)),
            ms(col(v, |t| t.complete - t.daemon_plan)),
        );
    }
    let plan_in_process = median(in_process.clone());
    println!(
        "daemon, last block in to last segment out, over the in-process plan: {:.3}× (MBB full field), {:.3}× (a block per row); over the daemon's own plan: {:.3}×, {:.3}×",
        col(&full, |t| t.complete) / plan_in_process,
        col(&rows, |t| t.complete) / plan_in_process,
        col(&full, |t| t.complete / t.daemon_plan),
        col(&rows, |t| t.complete / t.daemon_plan),
    );
    let bytes = (big.cells.len() * std::mem::size_of::<Cell>()) as f64;
    let acc = col(&bulk, |t| t.accepted);
    println!(
        "field blocks: {:.1} MiB in {} → {:.0} MiB/s, {:.1} M cells/s (incl. validation, assembly, field build)",
        bytes / (1 << 20) as f64,
        ms(acc),
        bytes / (1 << 20) as f64 / acc,
        big.cells.len() as f64 / acc / 1e6
    );
    let t = full[full.len() / 2];
    let seg_time = col(&full, |t| t.complete - t.first_segment);
    println!(
        "segments (MBB plan): {} messages, {} points ({:.1} MiB) in {} → {:.0} k msg/s, {:.0} MiB/s",
        t.segment_messages,
        t.points,
        (t.points * 24) as f64 / (1 << 20) as f64,
        ms(seg_time),
        t.segment_messages as f64 / seg_time / 1e3,
        (t.points * 24) as f64 / (1 << 20) as f64 / seg_time
    );
}
