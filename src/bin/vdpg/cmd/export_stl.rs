//! `vdpg export-stl`: the solid of a field as a binary STL file.

use crate::args::FieldArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT, EXIT_OUTPUT};
use crate::files::{load, write_atomic};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// Flags of `vdpg export-stl`.
#[derive(Args)]
pub(crate) struct ExportStlArgs {
    #[command(flatten)]
    input: FieldArgs,
    /// The STL file to write (binary STL, mm, world coordinates).
    #[arg(long, short = 'o', value_name = "FILE")]
    output: PathBuf,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

pub(crate) fn run(args: ExportStlArgs) -> Result<(), Failure> {
    let loaded = load(&args.input).code(EXIT_INPUT)?;
    let mesh = vdpg::stl::boundary_mesh(&loaded.field)
        .context("building the surface")
        .code(EXIT_INPUT)?;
    let report = mesh.edge_report();
    if report.unmatched != 0 {
        return Err(anyhow::anyhow!(
            "internal error: the surface has {} unmatched edges",
            report.unmatched
        ))
        .code(EXIT_FAILURE);
    }
    let header = format!("vdpg solid of {}", loaded.source);
    write_atomic(&args.output, &mesh.to_binary_stl(&header)).code(EXIT_OUTPUT)?;
    if !args.quiet {
        println!(
            "{}: {} solid elements, {} triangles, {} vertices, enclosed volume {:.1} mm³; \
             closed ({} edges, {} where solids touch along an edge only)",
            loaded.source,
            loaded.field.solid_count(),
            mesh.triangles.len(),
            mesh.vertices.len(),
            mesh.volume(),
            report.edges,
            report.non_manifold
        );
    }
    Ok(())
}
