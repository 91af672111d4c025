//! Diagnostics of the long-running processes (`serve`, `stream`,
//! `publish`, `optimize --publish`, `send`) through `tracing`: timestamps
//! and levels on standard error, `RUST_LOG` filters (e.g.
//! `RUST_LOG=vdpg=debug`), and one JSON object a line with
//! `--log-format json` for log collectors (journald, Loki, …). Results a
//! user asked for still go to standard output.

use clap::ValueEnum;
use tracing_subscriber::EnvFilter;

/// How log lines are written.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
pub(crate) enum LogFormat {
    /// `2026-12-21T18:00:00.000000Z  INFO vdpg serve: …`, one event a line.
    #[default]
    Text,
    /// One JSON object a line (`timestamp`, `level`, `fields.message`, …).
    Json,
}

/// Installs the process's subscriber: level `info` (`warn` when `quiet`)
/// unless `RUST_LOG` says otherwise. A second call is a no-op.
pub(crate) fn init(quiet: bool, format: LogFormat) {
    let default = if quiet { "warn" } else { "info" };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false);
    // try_init: a subscriber already installed (tests, a second command
    // in one process) is kept.
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}
