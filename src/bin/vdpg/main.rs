//! `vdpg` — plan field-aligned deposition paths from the command line.
//!
//! Exit codes: 0 success; 1 an unexpected failure; 2 a usage error (bad
//! flags); 3 invalid input (field file, configuration, parameters); 4 an
//! output file could not be written.

mod baseline;
mod checkpoint;
mod cli;
mod demo;
mod export_stl;
mod optimize;
mod png;
mod publish;
mod replanning;
mod send;
mod serve;
mod sink;
mod status;
mod stream;
mod virtual_printer;

use std::process::ExitCode;

fn main() -> ExitCode {
    match cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {:#}", e.error);
            ExitCode::from(e.code)
        }
    }
}
