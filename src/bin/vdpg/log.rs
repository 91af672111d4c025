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

/// Where iceoryx2's own log lines arrive (its `tracing` logger).
const ICEORYX2_TARGET: &str = "iceoryx2_bb_loggers";

/// The filter without `RUST_LOG`: vdpg at `info` (`warn` when `quiet`);
/// iceoryx2's internals one step quieter (`warn`, and only errors when
/// `quiet`): their information lines ("Using config file at …") are
/// noise to a user, and vdpg reports what their warnings lead to itself.
fn default_filter(quiet: bool) -> String {
    if quiet {
        format!("warn,{ICEORYX2_TARGET}=error")
    } else {
        format!("info,{ICEORYX2_TARGET}=warn")
    }
}

/// Installs the process's subscriber ([`default_filter`] unless
/// `RUST_LOG` says otherwise). A second call is a no-op.
pub(crate) fn init(quiet: bool, format: LogFormat) {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter(quiet)));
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A writer the test reads back.
    #[derive(Clone, Default)]
    struct Captured(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Captured {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// What iceoryx2 logs while `setup_global_config_from_file` refuses a
    /// malformed file (a `debug` line of its own), under `filter`.
    fn iceoryx2_lines_under(filter: &str) -> String {
        use iceoryx2::prelude::{set_log_level, LogLevel, SemanticString};
        let out = Captured::default();
        let sink = out.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(EnvFilter::new(filter))
            .with_writer(move || sink.clone())
            .with_ansi(false)
            .finish();
        let dir = std::env::temp_dir().join(format!("vdpg-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("bad.toml");
        std::fs::write(&file, "this is = = not toml").unwrap();
        let path = iceoryx2::prelude::FilePath::new(file.to_str().unwrap().as_bytes()).unwrap();
        set_log_level(LogLevel::Trace);
        tracing::subscriber::with_default(subscriber, || {
            let _ = iceoryx2::config::Config::setup_global_config_from_file(&path);
        });
        set_log_level(LogLevel::Info);
        let _ = std::fs::remove_dir_all(&dir);
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        text
    }

    /// iceoryx2 logs through `tracing`, so the process's filter decides:
    /// `--quiet` (and the default) hide its lines, `RUST_LOG` shows them.
    #[test]
    fn iceoryx2_lines_obey_the_filter() {
        let shown = iceoryx2_lines_under(&format!("{ICEORYX2_TARGET}=trace"));
        assert!(
            shown.contains(ICEORYX2_TARGET),
            "not routed through tracing: {shown:?}"
        );
        assert_eq!(iceoryx2_lines_under(&default_filter(true)), "");
        assert_eq!(iceoryx2_lines_under(&default_filter(false)), "");
    }
}
