//! `vdpg publish`: send field files to the daemon in blocks, one
//! generation per file, and wait until it accepted (or rejected) each.
//!
//! Several files (`--field A --field B`, or a numbered pattern
//! `--field 'dir/field-{:04}.json'`) are successive generations of one
//! field id. Between two generations the producer waits until the daemon
//! planned the earlier one (so it never blocks on a busy daemon); a file on
//! the same grid as the previous one is sent as a delta — only the blocks
//! that changed — when the daemon still holds the previous generation. The
//! command exits once the daemon accepted the last generation.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT};
use crate::files::read_raw_field_file;
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vdpg::io;
use vdpg_ipc::transport::{
    self, fresh_nonce, request_ready, send_slice, BlockPublisher, ClientPorts, ControlPublisher,
    Endpoint, Listener, Notifier, StatusSubscriber, UpdateConnections,
};
use vdpg_ipc::wire::{
    Cell, FieldBlockHeader, StatusMessage, CONTROL_HELLO, FLAG_END_OF_GENERATION, FLAG_FINAL,
    PROTOCOL_VERSION, STATUS_PLANNED,
};

/// Flags of `vdpg publish`.
#[derive(Args)]
pub(crate) struct PublishArgs {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// A field file (.json, .vtk, .vti or .vdpg, by extension; VTK arrays
    /// by their default names, docs/field-format.md), repeatable: successive
    /// generations in the order given. A value with `{}` or `{:0N}` (e.g.
    /// `out/field-{:04}.json`) stands for the numbered files from `--first`
    /// on, up to the first missing number.
    #[arg(long, required = true, num_args = 1..)]
    field: Vec<String>,
    /// First number of a `--field` pattern (default: 0, or 1 when there is
    /// no file numbered 0).
    #[arg(long)]
    first: Option<u64>,
    /// At most this many files of a `--field` pattern.
    #[arg(long)]
    count: Option<u64>,
    /// Largest block, in elements.
    #[arg(long, default_value_t = 4096)]
    block_elements: u32,
    /// Send every block of every generation (no deltas).
    #[arg(long)]
    all_blocks: bool,
    /// Field id (identifies the part).
    #[arg(long, default_value_t = 1)]
    field_id: u64,
    /// Generation number of the first file; default: one more than the
    /// daemon's accepted generation of this field id. Later files count up
    /// from it.
    #[arg(long)]
    generation: Option<u64>,
    /// Mark the last generation final (the producer sends no more).
    #[arg(long = "final")]
    final_flag: bool,
    /// Seconds to wait for the daemon (per generation).
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
}

/// Expands a `{}` / `{:0N}` / `{:N}` pattern with `n`; `None` when `spec`
/// has no pattern. A malformed pattern is an error.
pub(crate) fn expand_pattern(spec: &str, n: u64) -> Result<Option<String>> {
    let Some(open) = spec.find('{') else {
        return Ok(None);
    };
    let close = spec[open..]
        .find('}')
        .map(|c| open + c)
        .with_context(|| format!("unclosed '{{' in --field {spec:?}"))?;
    let inner = &spec[open + 1..close];
    let number = match inner {
        "" => n.to_string(),
        _ => {
            let width = inner
                .strip_prefix(':')
                .and_then(|w| w.parse::<usize>().ok())
                .filter(|&w| w <= 20)
                .with_context(|| {
                    format!("--field {spec:?}: expected {{}}, {{:N}} or {{:0N}}, found {{{inner}}}")
                })?;
            if inner.starts_with(":0") {
                format!("{n:0width$}")
            } else {
                format!("{n:width$}")
            }
        }
    };
    if spec[close + 1..].contains('{') {
        bail!("--field {spec:?} has more than one pattern");
    }
    Ok(Some(format!(
        "{}{number}{}",
        &spec[..open],
        &spec[close + 1..]
    )))
}

/// The files the `--field` values stand for, in order.
pub(crate) fn field_files(
    specs: &[String],
    first: Option<u64>,
    count: Option<u64>,
) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for spec in specs {
        if expand_pattern(spec, 0)?.is_none() {
            out.push(PathBuf::from(spec));
            continue;
        }
        let exists = |n: u64| -> Result<Option<PathBuf>> {
            let p = PathBuf::from(expand_pattern(spec, n)?.unwrap_or_default());
            Ok(p.is_file().then_some(p))
        };
        let start = match first {
            Some(f) => f,
            None if exists(0)?.is_none() => 1,
            None => 0,
        };
        let before = out.len();
        let mut n = start;
        while count.is_none_or(|c| ((out.len() - before) as u64) < c) {
            match exists(n)? {
                Some(p) => out.push(p),
                None => break,
            }
            n += 1;
        }
        if out.len() == before {
            bail!(
                "no file matches --field {spec:?} (first tried: {})",
                expand_pattern(spec, start)?.unwrap_or_default()
            );
        }
    }
    Ok(out)
}

/// A block of a field in elements: origin and size.
pub(crate) type BlockBox = ([u32; 3], [u32; 3]);

/// Tiles a grid into boxes of at most `max` elements: whole rows, planes
/// or stacks of planes when they fit, else pieces of a row.
pub(crate) fn tile(dims: [u32; 3], max: u32) -> Vec<BlockBox> {
    let max = max.max(1);
    let [nx, ny, nz] = dims;
    let bx = nx.min(max);
    let by = if bx == nx {
        ny.min((max / nx).max(1))
    } else {
        1
    };
    let bz = if bx == nx && by == ny {
        nz.min((max / (nx * ny).max(1)).max(1))
    } else {
        1
    };
    let mut out = Vec::new();
    for z in (0..nz).step_by(bz as usize) {
        for y in (0..ny).step_by(by as usize) {
            for x in (0..nx).step_by(bx as usize) {
                out.push(([x, y, z], [bx.min(nx - x), by.min(ny - y), bz.min(nz - z)]));
            }
        }
    }
    out
}

pub(crate) fn run(args: PublishArgs) -> std::result::Result<(), Failure> {
    args.pipeline.init_log();
    let files = field_files(&args.field, args.first, args.count).code(EXIT_INPUT)?;
    // Every file is read and checked before anything is sent.
    let mut fields = Vec::with_capacity(files.len());
    for f in &files {
        let raw = read_raw_field_file(f).code(EXIT_INPUT)?;
        fields.push(raw);
    }
    let mut producer = Producer::open(ProducerOptions {
        prefix: args.pipeline.prefix.clone(),
        block_elements: args.block_elements,
        field_id: args.field_id,
        all_blocks: args.all_blocks,
        first_generation: args.generation,
        timeout: args.timeout,
    })
    .code(EXIT_FAILURE)?;
    for (k, (file, raw)) in files.iter().zip(&fields).enumerate() {
        let last = k + 1 == files.len();
        // Before the next generation, wait for the plan (the daemon is busy
        // meanwhile); after the last, for the acceptance.
        let sent = producer
            .send(raw, last && args.final_flag, !last)
            .code(EXIT_FAILURE)?;
        if let Some(reason) = sent.rejected {
            return Err(anyhow!(
                "field {} generation {} ({}) rejected by the daemon: {reason}",
                args.field_id,
                sent.generation,
                file.display()
            ))
            .code(EXIT_INPUT);
        }
        if !args.pipeline.quiet {
            println!(
                "field {} generation {}: accepted by the daemon ({}; {} of {} blocks sent)",
                args.field_id,
                sent.generation,
                file.display(),
                sent.blocks_sent,
                sent.blocks_total
            );
        }
    }
    Ok(())
}

/// How a [`Producer`] publishes.
pub(crate) struct ProducerOptions {
    /// Service prefix of the pipeline.
    pub prefix: String,
    /// Largest block, in elements.
    pub block_elements: u32,
    /// Field id (identifies the part).
    pub field_id: u64,
    /// Send every block of every generation (no deltas).
    pub all_blocks: bool,
    /// Generation number of the first field; `None`: one more than the
    /// daemon's accepted generation of this field id.
    pub first_generation: Option<u64>,
    /// Seconds to wait for the daemon (per generation).
    pub timeout: f64,
}

/// What became of one generation.
pub(crate) struct Sent {
    /// Its generation number.
    pub generation: u64,
    /// Blocks sent (fewer than the tiling's when a delta).
    pub blocks_sent: usize,
    /// Blocks of the tiling.
    pub blocks_total: usize,
    /// `Some(reason)` when the daemon rejected it.
    pub rejected: Option<String>,
}

/// A producer: successive generations of one field id, sent in blocks
/// (a delta on top of the previous one when the daemon still holds it).
/// Shared by `vdpg publish` and `vdpg optimize --publish`.
pub(crate) struct Producer {
    session: Session,
    options: ProducerOptions,
    previous: Option<(u64, Wire)>,
}

impl Producer {
    /// Opens the ports under the prefix; nothing is sent yet.
    pub(crate) fn open(options: ProducerOptions) -> Result<Self> {
        let session = Session::open(&options.prefix, options.timeout)?;
        Ok(Self {
            session,
            options,
            previous: None,
        })
    }

    /// The ready handshake alone: fails when no daemon answers within the
    /// timeout.
    pub(crate) fn ready(&self) -> Result<StatusMessage> {
        self.session.hello()
    }

    /// Sends `raw` as the next generation (`final_flag`: the last one) and
    /// waits for the daemon's verdict: its acceptance, or with `planned`
    /// also its plan.
    pub(crate) fn send(
        &mut self,
        raw: &io::RawField,
        final_flag: bool,
        planned: bool,
    ) -> Result<Sent> {
        let o = &self.options;
        let wire = Wire::of(raw);
        let ready = self.session.hello()?;
        let generation = match (&self.previous, o.first_generation) {
            (Some((g, _)), _) => g + 1,
            (None, Some(g)) => g,
            (None, None) if ready.accepted_field_id == o.field_id => ready.accepted_generation + 1,
            (None, None) => 1,
        };
        // A delta only on top of what the daemon holds.
        let base = self.previous.as_ref().and_then(|(g, w)| {
            let held = ready.accepted_field_id == o.field_id && ready.accepted_generation == *g;
            (held && !o.all_blocks && w.same_grid(&wire)).then_some(w)
        });
        let (blocks_sent, blocks_total) = self.session.send_generation(
            o.block_elements,
            o.field_id,
            &wire,
            generation,
            base,
            final_flag,
        )?;
        let rejected =
            self.session
                .verdict(o.field_id, generation, ready.rejected_count, planned)?;
        if rejected.is_none() {
            self.previous = Some((generation, wire));
        }
        Ok(Sent {
            generation,
            blocks_sent,
            blocks_total,
            rejected,
        })
    }
}

/// A field as it goes on the wire.
struct Wire {
    dims: [u32; 3],
    element_size: f64,
    origin: [f64; 3],
    cells: Vec<Cell>,
}

impl Wire {
    fn of(raw: &io::RawField) -> Self {
        let [nx, ny, nz] = raw.grid.dims();
        Self {
            dims: [nx, ny, nz].map(|d| u32::try_from(d).unwrap_or(u32::MAX)),
            element_size: raw.grid.element_size(),
            origin: raw.grid.origin().to_array(),
            cells: raw
                .densities
                .iter()
                .zip(&raw.orientations)
                .map(|(&d, o)| Cell {
                    density: d as f32,
                    orientation: o.to_array().map(|v| v as f32),
                })
                .collect(),
        }
    }

    fn same_grid(&self, other: &Self) -> bool {
        self.dims == other.dims
            && self.element_size.to_bits() == other.element_size.to_bits()
            && self.origin.map(f64::to_bits) == other.origin.map(f64::to_bits)
    }

    /// The cells of one block, `x` fastest.
    fn block(&self, (origin, bd): &BlockBox) -> Vec<Cell> {
        let [nx, ny, _] = self.dims.map(|d| d as usize);
        let mut payload = Vec::with_capacity(bd.iter().map(|&v| v as usize).product());
        for z in origin[2]..origin[2] + bd[2] {
            for y in origin[1]..origin[1] + bd[1] {
                let row = origin[0] as usize + nx * (y as usize + ny * z as usize);
                payload.extend_from_slice(&self.cells[row..row + bd[0] as usize]);
            }
        }
        payload
    }
}

/// The producer's ports.
struct Session {
    ep: Endpoint,
    listener: Listener,
    status: StatusSubscriber,
    control: ControlPublisher,
    daemon: Notifier,
    publisher: Option<(usize, BlockPublisher)>,
    timeout: Duration,
}

impl Session {
    fn open(prefix: &str, timeout: f64) -> Result<Self> {
        let ep = Endpoint::open(prefix, "vdpg-publish")?;
        let listener = ep.client_listener()?;
        let status = ep.status_subscriber()?;
        let control = ep.control_publisher()?;
        let daemon = ep.daemon_notifier()?;
        Ok(Self {
            ep,
            listener,
            status,
            control,
            daemon,
            publisher: None,
            timeout: Duration::from_secs_f64(timeout.clamp(0.0, 1e6)),
        })
    }

    /// The ready handshake; the daemon's state.
    fn hello(&self) -> Result<StatusMessage> {
        let ports = ClientPorts {
            endpoint: &self.ep,
            control: &self.control,
            daemon: &self.daemon,
            status: &self.status,
            listener: &self.listener,
        };
        if let Some((_, p)) = &self.publisher {
            let _ = p.update_connections();
        }
        Ok(request_ready(
            &ports,
            CONTROL_HELLO,
            fresh_nonce(),
            self.timeout,
            &mut |_| {},
        )?)
    }

    /// Sends one generation: every block, or with `base` only the blocks
    /// that differ from it. Returns (blocks sent, blocks of the tiling).
    fn send_generation(
        &mut self,
        block_elements: u32,
        field_id: u64,
        wire: &Wire,
        generation: u64,
        base: Option<&Wire>,
        final_flag: bool,
    ) -> Result<(usize, usize)> {
        let tiles = tile(wire.dims, block_elements);
        let mut chosen: Vec<(&BlockBox, Vec<Cell>)> = tiles
            .iter()
            .map(|t| (t, wire.block(t)))
            .filter(|(t, cells)| base.is_none_or(|b| b.block(t) != *cells))
            .collect();
        if chosen.is_empty() {
            // Nothing changed: one block still makes it a generation.
            chosen.push((&tiles[0], wire.block(&tiles[0])));
        }
        let largest = chosen.iter().map(|(_, c)| c.len()).max().unwrap_or(1);
        // One publisher for the whole session; a larger block than its
        // first segment makes it grow (power-of-two allocation).
        if self.publisher.is_none() {
            let p = self.ep.block_publisher(largest)?;
            // A new publisher must be attached by the daemon: handshake again.
            self.publisher = Some((largest, p));
            self.hello()?;
        }
        let Some((_, publisher)) = &self.publisher else {
            bail!("internal: no publisher");
        };
        let _ = publisher.update_connections();
        let count = u32::try_from(chosen.len()).context("too many blocks")?;
        for (index, ((origin, bd), payload)) in chosen.iter().enumerate() {
            let mut flags = 0;
            if index + 1 == chosen.len() {
                flags |= FLAG_END_OF_GENERATION;
                if final_flag {
                    flags |= FLAG_FINAL;
                }
            }
            let header = FieldBlockHeader {
                protocol_version: PROTOCOL_VERSION,
                flags,
                field_id,
                generation,
                grid_dims: wire.dims,
                block_index: index as u32,
                element_size: wire.element_size,
                origin: wire.origin,
                block_origin: *origin,
                block_dims: *bd,
                block_count: count,
                reserved: 0,
            };
            let delivered = send_slice(publisher, "field", header, payload)?;
            if delivered == 0 {
                bail!("block {index} was not delivered: the daemon is not connected");
            }
            transport::notify(&self.daemon);
        }
        Ok((chosen.len(), tiles.len()))
    }

    /// Waits for the daemon's verdict on `generation`: `Ok(None)` accepted
    /// (and, with `planned`, planned), `Ok(Some(reason))` rejected.
    fn verdict(
        &self,
        field_id: u64,
        generation: u64,
        rejected_before: u64,
        planned: bool,
    ) -> Result<Option<String>> {
        let started = Instant::now();
        loop {
            if self.ep.termination_requested() {
                bail!("interrupted");
            }
            if started.elapsed() > self.timeout {
                bail!(
                    "the daemon did not {} generation {generation} within {:?}",
                    if planned { "plan" } else { "acknowledge" },
                    self.timeout
                );
            }
            transport::wait(&self.listener, Duration::from_millis(100));
            while let Some(s) = self
                .status
                .receive()
                .map_err(|e| anyhow!("status receive failed: {e:?}"))?
            {
                let m = s.payload();
                if m.rejected_count > rejected_before
                    && m.rejected_field_id == field_id
                    && m.rejected_generation == generation
                {
                    return Ok(Some(m.message_text()));
                }
                let accepted =
                    m.accepted_field_id == field_id && m.accepted_generation == generation;
                if accepted && (!planned || m.kind == STATUS_PLANNED) {
                    return Ok(None);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{expand_pattern, field_files, tile};

    #[test]
    fn patterns_expand() {
        let e = |s: &str, n| expand_pattern(s, n).unwrap();
        assert_eq!(e("a/f.json", 3), None);
        assert_eq!(e("f-{}.json", 7).as_deref(), Some("f-7.json"));
        assert_eq!(e("f-{:04}.json", 7).as_deref(), Some("f-0007.json"));
        assert_eq!(e("f-{:3}.json", 7).as_deref(), Some("f-  7.json"));
        for bad in ["f-{.json", "f-{x}.json", "f-{:99}.json", "{}-{}"] {
            assert!(expand_pattern(bad, 1).is_err(), "{bad}");
        }
    }

    #[test]
    fn numbered_files_are_found_in_order() {
        let dir = std::env::temp_dir().join(format!("vdpg-publish-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for n in [1, 2, 3, 5] {
            std::fs::write(dir.join(format!("f-{n:02}.json")), "{}").unwrap();
        }
        let spec = format!("{}/f-{{:02}}.json", dir.display());
        let names = |v: Vec<std::path::PathBuf>| {
            v.iter()
                .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
        };
        // No file 0: starts at 1, stops at the first gap.
        let got = field_files(std::slice::from_ref(&spec), None, None).unwrap();
        assert_eq!(names(got), ["f-01.json", "f-02.json", "f-03.json"]);
        let got = field_files(std::slice::from_ref(&spec), Some(2), Some(1)).unwrap();
        assert_eq!(names(got), ["f-02.json"]);
        assert!(field_files(&[spec], Some(4), None).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn tiles_cover_the_grid_once() {
        for (dims, max) in [
            ([60, 8, 1], 100),
            ([60, 8, 1], 7),
            ([5, 4, 3], 20),
            ([5, 4, 3], 1000),
            ([3, 3, 3], 1),
        ] {
            let mut seen = vec![0u32; (dims[0] * dims[1] * dims[2]) as usize];
            for (o, d) in tile(dims, max) {
                assert!(d.iter().product::<u32>() <= max.max(1));
                for z in o[2]..o[2] + d[2] {
                    for y in o[1]..o[1] + d[1] {
                        for x in o[0]..o[0] + d[0] {
                            seen[(x + dims[0] * (y + dims[1] * z)) as usize] += 1;
                        }
                    }
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "{dims:?} {max}");
        }
    }
}
