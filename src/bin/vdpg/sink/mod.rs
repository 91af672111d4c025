//! Where G-code goes: a file, a printer's serial port, or a print host
//! (OctoPrint, Moonraker). Shared by `vdpg send` and `vdpg stream --to`
//! (docs/streaming.md).

mod http;
mod serial;

use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;
use vdpg::printer::PrinterProfile;

/// A parsed `--to` value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Sink {
    /// `file:PATH` (`-` for standard output).
    File(PathBuf),
    /// `serial:PATH[@BAUD]`.
    Serial { path: String, baud: u32 },
    /// `octoprint:URL`.
    OctoPrint(String),
    /// `moonraker:URL`.
    Moonraker(String),
}

/// Baud rate when `@BAUD` is left out: Marlin's `Configuration.h` default.
pub(crate) const DEFAULT_BAUD: u32 = 250_000;

impl Sink {
    /// Parses `file:PATH`, `serial:PATH[@BAUD]`, `octoprint:URL`,
    /// `moonraker:URL`.
    pub(crate) fn parse(spec: &str) -> Result<Self> {
        let Some((kind, rest)) = spec.split_once(':') else {
            bail!("--to {spec:?}: expected file:PATH, serial:PATH[@BAUD], octoprint:URL or moonraker:URL");
        };
        if rest.is_empty() {
            bail!("--to {spec:?}: nothing after {kind:?}");
        }
        Ok(match kind {
            "file" => Sink::File(PathBuf::from(rest)),
            "serial" => {
                let (path, baud) = match rest.rsplit_once('@') {
                    Some((p, b)) => {
                        let baud: u32 = b.parse().ok().filter(|&b| b > 0).with_context(|| {
                            format!("--to {spec:?}: baud rate {b:?} is not a positive integer")
                        })?;
                        (p, baud)
                    }
                    None => (rest, DEFAULT_BAUD),
                };
                Sink::Serial {
                    path: path.to_owned(),
                    baud,
                }
            }
            "octoprint" | "moonraker" => {
                let url = rest.trim_end_matches('/');
                if !url.starts_with("http://") {
                    bail!("--to {spec:?}: the URL must start with http:// (no TLS support; put the host on the local network or behind a local proxy)");
                }
                if kind == "octoprint" {
                    Sink::OctoPrint(url.to_owned())
                } else {
                    Sink::Moonraker(url.to_owned())
                }
            }
            _ => bail!("--to {spec:?}: unknown sink {kind:?} (file, serial, octoprint, moonraker)"),
        })
    }

    /// Whether this sink prints (so a pipeline prints one generation).
    pub(crate) fn is_printer(&self) -> bool {
        !matches!(self, Sink::File(_))
    }
}

/// Flags of the sinks, shared by `vdpg send` and `vdpg stream`.
#[derive(Args, Debug, Clone)]
pub(crate) struct SinkArgs {
    /// Serial sink: commands sent ahead of their `ok` (1 is safe on every
    /// firmware; more needs a receive buffer that holds them).
    #[arg(long, default_value_t = 1, value_name = "LINES")]
    pub window: usize,
    /// Serial sink: after this many seconds without a word from the
    /// printer while an answer is due, take one `ok` as lost and go on (a
    /// lost line is then asked for again by the firmware).
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    pub poll_after: f64,
    /// Serial sink: give up after this many seconds without a word from the
    /// printer while an answer is due.
    #[arg(long, default_value_t = 120.0, value_name = "SECONDS")]
    pub give_up_after: f64,
    /// Serial sink: G-code sent on cancel (SIGINT/SIGTERM) instead of the
    /// default: heaters and fan off, then the printer profile's `end`
    /// template.
    #[arg(long, value_name = "FILE")]
    pub cancel_gcode: Option<PathBuf>,
    /// Upload sinks: the file name on the host (default: the input's file
    /// name, or `vdpg.gcode`).
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// OctoPrint: select the uploaded file.
    #[arg(long)]
    pub select: bool,
    /// OctoPrint, Moonraker: start printing the uploaded file.
    #[arg(long)]
    pub print: bool,
    /// Upload sinks: read the API key from this file (else from
    /// `OCTOPRINT_API_KEY` / `MOONRAKER_API_KEY`).
    #[arg(long, value_name = "FILE")]
    pub api_key_file: Option<PathBuf>,
}

/// Checked sink settings.
pub(crate) struct SinkOptions {
    pub window: usize,
    pub poll_after: Duration,
    pub give_up_after: Duration,
}

impl SinkArgs {
    fn options(&self) -> Result<SinkOptions> {
        let secs = |v: f64, flag: &str| {
            if v.is_finite() && v > 0.0 && v < 1e6 {
                Ok(Duration::from_secs_f64(v))
            } else {
                bail!("--{flag} must be a positive number of seconds, got {v}")
            }
        };
        if self.window == 0 {
            bail!("--window must be at least 1");
        }
        let poll_after = secs(self.poll_after, "poll-after")?;
        let give_up_after = secs(self.give_up_after, "give-up-after")?;
        if give_up_after < poll_after {
            bail!(
                "--give-up-after ({}) must not be shorter than --poll-after ({})",
                self.give_up_after,
                self.poll_after
            );
        }
        Ok(SinkOptions {
            window: self.window,
            poll_after,
            give_up_after,
        })
    }
}

/// The documented default cancel sequence: heaters off, fan off, then the
/// profile's `end` template (lift, present the part, motors off).
pub(crate) fn stop_sequence(args: &SinkArgs, printer: &PrinterProfile) -> Result<Vec<String>> {
    let text = match &args.cancel_gcode {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("reading the cancel G-code {}", p.display()))?,
        None => {
            let end = printer.fill(&printer.gcode.end).map_err(|name| {
                anyhow::anyhow!(
                    "printer profile {}: unknown placeholder {{{name}}} in gcode.end",
                    printer.name
                )
            })?;
            format!("M104 S0\nM140 S0\nM107\n{end}")
        }
    };
    vdpg::host::prepare(&text).context("the cancel G-code")
}

/// Sends `text` (G-code) to `sink`; `default_name` names an upload when
/// `--name` is not given.
pub(crate) fn deliver(
    sink: &Sink,
    text: &str,
    args: &SinkArgs,
    printer: &PrinterProfile,
    default_name: &str,
    quiet: bool,
) -> Result<()> {
    let log = |t: &str| {
        if !quiet {
            tracing::info!(target: "vdpg send", "{t}");
        }
    };
    match sink {
        Sink::File(p) => {
            if p.as_os_str() == "-" {
                use std::io::Write;
                let mut out = std::io::stdout().lock();
                out.write_all(text.as_bytes())
                    .and_then(|()| out.flush())
                    .context("writing G-code to standard output")
            } else {
                crate::files::write_atomic(p, text.as_bytes())
            }
        }
        Sink::Serial { path, baud } => {
            let opts = args.options()?;
            let lines = vdpg::host::prepare(text).context("the G-code to print")?;
            let stop = stop_sequence(args, printer)?;
            let summary = serial::print(path, *baud, lines, stop, &opts, &log)?;
            log(&summary);
            Ok(())
        }
        Sink::OctoPrint(url) | Sink::Moonraker(url) => {
            let name = args.name.as_deref().unwrap_or(default_name);
            let kind = if matches!(sink, Sink::OctoPrint(_)) {
                http::Host::OctoPrint
            } else {
                http::Host::Moonraker
            };
            let key = http::api_key(kind, args.api_key_file.as_deref())?;
            let said = http::upload(
                kind,
                url,
                name,
                text.as_bytes(),
                args.select,
                args.print,
                key.as_deref(),
            )?;
            log(&said);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sink_specs_parse() {
        assert_eq!(
            Sink::parse("serial:/dev/ttyACM0@115200").unwrap(),
            Sink::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 115_200
            }
        );
        assert_eq!(
            Sink::parse("serial:/dev/pts/3").unwrap(),
            Sink::Serial {
                path: "/dev/pts/3".into(),
                baud: DEFAULT_BAUD
            }
        );
        assert_eq!(
            Sink::parse("file:a.gcode").unwrap(),
            Sink::File("a.gcode".into())
        );
        assert_eq!(
            Sink::parse("octoprint:http://127.0.0.1:5000/").unwrap(),
            Sink::OctoPrint("http://127.0.0.1:5000".into())
        );
        for bad in [
            "serial",
            "serial:",
            "serial:/dev/x@0",
            "serial:/dev/x@fast",
            "octoprint:https://h",
            "ftp:x",
        ] {
            assert!(Sink::parse(bad).is_err(), "{bad}");
        }
    }
}
