//! `vdpg` — plan field-aligned deposition paths from the command line.
//!
//! Exit codes: 0 success; 1 an unexpected failure; 2 a usage error (bad
//! flags); 3 invalid input (field file, configuration, parameters); 4 an
//! output file could not be written.
//!
//! Layout: this file parses the flags and dispatches; `args` holds the
//! argument groups commands share, `exit` the exit codes, `files` the
//! loaders and atomic writes, `report` the printed reports; `cmd/` has one
//! file per one-shot command and `pipeline/` the shared-memory pipeline's
//! processes (over the sans-IO state in `vdpg-ipc`); `sink/` is where
//! G-code goes (file, serial port, print host). No command imports from
//! another.

mod args;
mod cmd;
mod exit;
mod files;
mod log;
mod pipeline;
mod report;
mod sink;

use clap::{Parser, Subcommand};
use exit::Failure;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "vdpg",
    version,
    about = "Field-aligned deposition paths for material-extrusion 3D printing (VDPG)"
)]
struct Cli {
    /// Create an output file's missing directories (without it, an output
    /// in a directory that does not exist is refused, exit 4).
    #[arg(long, global = true)]
    mkdir: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan deposition paths through an orientation field.
    ///
    /// Writes the plan's paths, previews, VTK, summary and G-code as the
    /// flags ask. G-code (`-o`) is planar for a plan in flat layers; a
    /// volumetric plan is written as non-planar G-code for the printer's
    /// machine (3-axis, or 5-axis with a `[kinematics]` profile), printing
    /// what it can and reporting what it cannot (`--planar-only` refuses
    /// it instead).
    Plan(cmd::plan::PlanArgs),
    /// Quality figures of a plan (paths JSON) or of a G-code file.
    Metrics(cmd::metrics::MetricsArgs),
    /// Predicted stiffness and strength of the part a G-code (or a plan)
    /// prints, under the load case.
    Evaluate(cmd::evaluate::EvaluateArgs),
    /// Replay a G-code file (or a plan's paths) with the printer's head
    /// and report collisions with printed material and support.
    Check(cmd::check::CheckArgs),
    /// Convert a field file (or a built-in case) to another format, chosen
    /// by the output's extension: .json, .vtk, .vti or .vdpg.
    Convert(cmd::convert::ConvertArgs),
    /// List the built-in cases.
    Cases,
    /// List the built-in printer profiles.
    Printers,
    /// Run the planner daemon: receive field blocks, plan, publish paths.
    Serve(pipeline::serve::ServeArgs),
    /// Publish a field file to the daemon in blocks.
    Publish(pipeline::publish::PublishArgs),
    /// Mirror the daemon's plan and write G-code per committed generation.
    Stream(pipeline::stream::StreamArgs),
    /// Send a G-code file to a printer (serial port) or print host
    /// (OctoPrint, Moonraker).
    Send(cmd::send::SendArgs),
    /// A Marlin-like virtual printer on a pseudo-terminal (tests, benches).
    #[command(hide = true)]
    VirtualPrinter(cmd::virtual_printer::VirtualPrinterArgs),
    /// Carry a pipeline's services between hosts over Zenoh (feature
    /// `bridge`).
    #[cfg(feature = "bridge")]
    Bridge(pipeline::bridge::BridgeArgs),
    /// Print the daemon's status.
    Status(pipeline::status::StatusArgs),
    /// Write the field's solid as a closed STL mesh (for slicers).
    ExportStl(cmd::export_stl::ExportStlArgs),
    /// Run the whole pipeline on the MBB beam: producer, daemon and
    /// streamer as separate processes; writes G-code and a preview.
    Demo(cmd::demo::DemoArgs),
    /// Topology-optimise a load case and write its orientation field.
    Optimize(cmd::optimize::OptimizeArgs),
}

fn run() -> Result<(), Failure> {
    let cli = Cli::parse();
    files::set_make_directories(cli.mkdir);
    match cli.command {
        Command::Plan(a) => cmd::plan::run(a),
        Command::Metrics(a) => cmd::metrics::run(a),
        Command::Evaluate(a) => cmd::evaluate::run(a),
        Command::Check(a) => cmd::check::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Cases => cmd::list::cases(),
        Command::Printers => cmd::list::printers(),
        Command::Serve(a) => pipeline::serve::run(a),
        Command::Publish(a) => pipeline::publish::run(a),
        Command::Stream(a) => pipeline::stream::run(a),
        Command::Status(a) => pipeline::status::run(a),
        #[cfg(feature = "bridge")]
        Command::Bridge(a) => pipeline::bridge::run(a),
        Command::Send(a) => cmd::send::run(a),
        Command::VirtualPrinter(a) => cmd::virtual_printer::run(a),
        Command::ExportStl(a) => cmd::export_stl::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Optimize(a) => cmd::optimize::run(a),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {:#}", e.error);
            ExitCode::from(e.code)
        }
    }
}
