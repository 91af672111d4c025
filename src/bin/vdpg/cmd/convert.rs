//! `vdpg convert`: a field file (or a built-in case) to another format.

use crate::args::FieldArgs;
use crate::exit::{Code, Failure, EXIT_INPUT, EXIT_OUTPUT};
use crate::files::{load, write_field_file};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;
use vdpg::fieldio::Format;

/// Flags of `vdpg convert`.
#[derive(Args)]
pub(crate) struct ConvertArgs {
    #[command(flatten)]
    input: FieldArgs,
    /// The field file to write; its extension picks the format.
    #[arg(long, short = 'o', value_name = "FILE")]
    output: PathBuf,
}

/// `vdpg convert`.
pub(crate) fn run(args: ConvertArgs) -> Result<(), Failure> {
    // Refuse an unknown output extension before reading anything.
    Format::from_path(&args.output)
        .context("-o")
        .code(EXIT_INPUT)?;
    let loaded = load(&args.input).code(EXIT_INPUT)?;
    write_field_file(&args.output, &loaded.field).code(EXIT_OUTPUT)?;
    let [nx, ny, nz] = loaded.field.grid().dims();
    println!(
        "{}: {nx} x {ny} x {nz} elements written to {}",
        loaded.source,
        args.output.display()
    );
    Ok(())
}
