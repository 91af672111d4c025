//! `vdpg publish`: send a field file to the daemon in blocks and wait until
//! it accepted (or rejected) the generation.

use crate::cli::{read_raw_field_file, Code, Failure, PipelineArgs, EXIT_FAILURE, EXIT_INPUT};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vdpg::io;
use vdpg_ipc::transport::{
    self, fresh_nonce, request_ready, send_slice, ClientPorts, Endpoint, UpdateConnections,
};
use vdpg_ipc::wire::{
    Cell, FieldBlockHeader, CONTROL_HELLO, FLAG_END_OF_GENERATION, FLAG_FINAL, PROTOCOL_VERSION,
};

/// Flags of `vdpg publish`.
#[derive(Args)]
pub(crate) struct PublishArgs {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// The field file: .json, .vtk, .vti or .vdpg, by extension (VTK arrays
    /// by their default names, docs/field-format.md).
    #[arg(long)]
    field: PathBuf,
    /// Largest block, in elements.
    #[arg(long, default_value_t = 4096)]
    block_elements: u32,
    /// Field id (identifies the part).
    #[arg(long, default_value_t = 1)]
    field_id: u64,
    /// Generation number; default: one more than the daemon's accepted
    /// generation of this field id.
    #[arg(long)]
    generation: Option<u64>,
    /// Mark the generation final (the producer sends no more).
    #[arg(long = "final")]
    final_flag: bool,
    /// Seconds to wait for the daemon.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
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
    let raw = read_raw_field_file(&args.field).code(EXIT_INPUT)?;
    let outcome = publish(&args, &raw).code(EXIT_FAILURE)?;
    match outcome {
        Outcome::Accepted { generation } => {
            if !args.pipeline.quiet {
                println!(
                    "field {} generation {generation}: accepted by the daemon",
                    args.field_id
                );
            }
            Ok(())
        }
        Outcome::Rejected { generation, reason } => Err(anyhow!(
            "field {} generation {generation} rejected by the daemon: {reason}",
            args.field_id
        ))
        .code(EXIT_INPUT),
    }
}

enum Outcome {
    Accepted { generation: u64 },
    Rejected { generation: u64, reason: String },
}

fn publish(args: &PublishArgs, raw: &io::RawField) -> Result<Outcome> {
    let [nx, ny, nz] = raw.grid.dims();
    let dims = [nx, ny, nz].map(|d| u32::try_from(d).unwrap_or(u32::MAX));
    let cells: Vec<Cell> = raw
        .densities
        .iter()
        .zip(&raw.orientations)
        .map(|(&d, o)| Cell {
            density: d as f32,
            orientation: o.to_array().map(|v| v as f32),
        })
        .collect();
    let timeout = Duration::from_secs_f64(args.timeout.clamp(0.0, 1e6));
    let ep = Endpoint::open(&args.pipeline.prefix, "vdpg-publish")?;
    let listener = ep.client_listener()?;
    let status = ep.status_subscriber()?;
    let control = ep.control_publisher()?;
    let daemon = ep.daemon_notifier()?;
    let blocks = tile(dims, args.block_elements);
    let largest = blocks
        .iter()
        .map(|(_, d)| d.iter().map(|&v| v as usize).product::<usize>())
        .max()
        .unwrap_or(1);
    let publisher = ep.block_publisher(largest)?;
    let ports = ClientPorts {
        endpoint: &ep,
        control: &control,
        daemon: &daemon,
        status: &status,
        listener: &listener,
    };
    let ready = request_ready(&ports, CONTROL_HELLO, fresh_nonce(), timeout, &mut |_| {})?;
    let generation = args
        .generation
        .unwrap_or(if ready.accepted_field_id == args.field_id {
            ready.accepted_generation + 1
        } else {
            1
        });
    let rejected_before = ready.rejected_count;
    let _ = publisher.update_connections();
    let count = u32::try_from(blocks.len()).context("too many blocks")?;
    let [snx, sny, _] = [nx, ny, nz];
    for (index, (origin, bd)) in blocks.iter().enumerate() {
        let mut flags = 0;
        if index + 1 == blocks.len() {
            flags |= FLAG_END_OF_GENERATION;
            if args.final_flag {
                flags |= FLAG_FINAL;
            }
        }
        let header = FieldBlockHeader {
            protocol_version: PROTOCOL_VERSION,
            flags,
            field_id: args.field_id,
            generation,
            grid_dims: dims,
            block_index: index as u32,
            element_size: raw.grid.element_size(),
            origin: raw.grid.origin().to_array(),
            block_origin: *origin,
            block_dims: *bd,
            block_count: count,
            reserved: 0,
        };
        let mut payload = Vec::with_capacity(bd.iter().map(|&v| v as usize).product());
        for z in origin[2]..origin[2] + bd[2] {
            for y in origin[1]..origin[1] + bd[1] {
                let row = origin[0] as usize + snx * (y as usize + sny * z as usize);
                payload.extend_from_slice(&cells[row..row + bd[0] as usize]);
            }
        }
        let delivered = send_slice(&publisher, "field", header, &payload)?;
        if delivered == 0 {
            bail!("block {index} was not delivered: the daemon is not connected");
        }
        transport::notify(&daemon);
    }
    // Wait for the daemon's verdict on this generation.
    let started = Instant::now();
    loop {
        if ep.termination_requested() {
            bail!("interrupted");
        }
        if started.elapsed() > timeout {
            bail!("the daemon did not acknowledge generation {generation} within {timeout:?}");
        }
        transport::wait(&listener, Duration::from_millis(100));
        while let Some(s) = status
            .receive()
            .map_err(|e| anyhow!("status receive failed: {e:?}"))?
        {
            let m = s.payload();
            if m.rejected_count > rejected_before
                && m.rejected_field_id == args.field_id
                && m.rejected_generation == generation
            {
                return Ok(Outcome::Rejected {
                    generation,
                    reason: m.message_text(),
                });
            }
            if m.accepted_field_id == args.field_id && m.accepted_generation == generation {
                return Ok(Outcome::Accepted { generation });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::tile;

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
