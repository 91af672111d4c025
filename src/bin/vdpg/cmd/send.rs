//! `vdpg send FILE --to SINK`: a G-code file straight to a printer or print
//! host, without the pipeline.

use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT};
use crate::files::load_printer;
use crate::sink::{deliver, Sink, SinkArgs};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// Flags of `vdpg send`.
#[derive(Args)]
pub(crate) struct SendArgs {
    /// The G-code file.
    file: PathBuf,
    /// Where to: `serial:PATH[@BAUD]` (default baud 250000),
    /// `octoprint:URL`, `moonraker:URL` or `file:PATH` (docs/streaming.md).
    #[arg(long, value_name = "SINK")]
    to: String,
    #[command(flatten)]
    sink: SinkArgs,
    /// Printer profile for the default cancel sequence (its `end`
    /// template): a built-in name or a TOML file.
    #[arg(long, value_name = "PROFILE", default_value = vdpg::printer::DEFAULT_PRINTER)]
    printer: String,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

pub(crate) fn run(args: SendArgs) -> std::result::Result<(), Failure> {
    crate::log::init(args.quiet, crate::log::LogFormat::Text);
    let sink = Sink::parse(&args.to).code(EXIT_INPUT)?;
    let printer = load_printer(&args.printer).code(EXIT_INPUT)?;
    let text = crate::files::read_input_text(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))
        .code(EXIT_INPUT)?;
    if matches!(sink, Sink::Serial { .. }) {
        // Refused lines are bad input (exit 3), found before the port opens.
        vdpg::host::prepare(&text)
            .with_context(|| format!("{}", args.file.display()))
            .code(EXIT_INPUT)?;
    }
    let name = args.file.file_name().map_or_else(
        || "vdpg.gcode".to_owned(),
        |n| n.to_string_lossy().into_owned(),
    );
    deliver(&sink, &text, &args.sink, &printer, &name, args.quiet).code(EXIT_FAILURE)
}
