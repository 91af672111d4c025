//! `vdpg virtual-printer` (hidden): the firmware model of
//! `vdpg::host::virtual_printer` on a pseudo-terminal, for tests and the
//! serial benchmark. Prints the terminal's path on standard output, serves
//! one connection, and exits when the host closes the port. The executed
//! commands go to `--log`, one per line, flushed before every pause (a
//! dwell, heating, a busy spell) and whenever the host is quiet for a
//! moment, so a test can watch a slow or paused print.

use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use serialport::{SerialPort, TTYPort};
use std::collections::BTreeMap;
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vdpg::host::virtual_printer::{Fault, Reply, VirtualPrinter, VirtualPrinterOptions};

/// Flags of `vdpg virtual-printer`.
#[derive(Args)]
pub(crate) struct VirtualPrinterArgs {
    /// Faults at line numbers, e.g. `checksum@5,resend@9,drop-ok@12`
    /// (kinds: checksum, line-number, resend, drop-ok, busy).
    #[arg(long, default_value = "")]
    faults: String,
    /// Probability of a random fault per numbered line, 0 to 1.
    #[arg(long, default_value_t = 0.0)]
    random_rate: f64,
    /// Seed of the random faults.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Kinds of random faults, comma-separated (default: all).
    #[arg(long, default_value = "")]
    random_kinds: String,
    /// Do not answer the first line with `start` (no reset on connect).
    #[arg(long)]
    no_reset: bool,
    /// Milliseconds between temperature and busy reports.
    #[arg(long, default_value_t = 20)]
    report_ms: u64,
    /// Where to write the executed commands.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Give up if no host connects and finishes within this many seconds.
    #[arg(long, default_value_t = 120.0)]
    timeout: f64,
}

fn parse_faults(spec: &str) -> Result<BTreeMap<u64, Fault>> {
    let mut out = BTreeMap::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (kind, line) = item
            .split_once('@')
            .with_context(|| format!("fault {item:?}: expected KIND@LINE"))?;
        let fault = Fault::from_name(kind)
            .with_context(|| format!("fault {item:?}: unknown kind {kind:?}"))?;
        let n: u64 =
            line.parse().ok().filter(|&n| n > 0).with_context(|| {
                format!("fault {item:?}: line {line:?} is not a positive integer")
            })?;
        out.insert(n, fault);
    }
    Ok(out)
}

pub(crate) fn run(args: VirtualPrinterArgs) -> std::result::Result<(), Failure> {
    let faults = parse_faults(&args.faults).code(EXIT_INPUT)?;
    if !(0.0..=1.0).contains(&args.random_rate) {
        return Err(anyhow!(
            "--random-rate must be within 0..=1, got {}",
            args.random_rate
        ))
        .code(EXIT_INPUT);
    }
    let kinds = args
        .random_kinds
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|k| Fault::from_name(k).with_context(|| format!("--random-kinds: unknown kind {k:?}")))
        .collect::<Result<Vec<_>>>()
        .code(EXIT_INPUT)?;
    let opts = VirtualPrinterOptions {
        faults_at: faults,
        random_kinds: kinds,
        random_rate: args.random_rate,
        seed: args.seed,
        reset_on_connect: !args.no_reset,
        report_interval: Duration::from_millis(args.report_ms),
        ..Default::default()
    };
    serve(&args, opts).code(EXIT_FAILURE)
}

fn serve(args: &VirtualPrinterArgs, opts: VirtualPrinterOptions) -> Result<()> {
    let (mut master, slave) = TTYPort::pair().context("opening a pseudo-terminal")?;
    let path = slave.name().context("the pseudo-terminal has no path")?;
    // The host opens the path itself; with the slave closed here, the
    // master reads EIO until it does and again once it has closed it.
    drop(slave);
    master
        .set_timeout(Duration::from_millis(5))
        .context("setting the read timeout")?;
    println!("{path}");
    std::io::stdout().flush().context("writing the path")?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout.clamp(0.0, 1e6));
    let mut printer = VirtualPrinter::new(opts);
    let mut log = match &args.log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut logged = 0;
    let mut connected = false;
    let mut pending = Vec::<u8>::new();
    let mut buf = [0u8; 4096];
    loop {
        if Instant::now() > deadline {
            bail!("no host finished within {} s", args.timeout);
        }
        match master.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => {
                connected = true;
                pending.extend_from_slice(&buf[..n]);
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => {
                if let Some(l) = &mut log {
                    l.flush().context("writing the log")?;
                }
            }
            // EIO: no host has the terminal open.
            Err(_) if !connected => std::thread::sleep(Duration::from_millis(5)),
            Err(_) => break,
        }
        while let Some(end) = pending.iter().position(|&b| b == b'\n') {
            let raw: Vec<u8> = pending.drain(..=end).collect();
            let line = String::from_utf8_lossy(&raw);
            let mut out = Vec::new();
            for r in printer.receive(&line) {
                match r {
                    Reply::Say(t) => {
                        out.extend_from_slice(t.as_bytes());
                        out.push(b'\n');
                    }
                    Reply::Pause(d) => {
                        if !out.is_empty() {
                            let _ = master.write_all(&out);
                            out.clear();
                        }
                        // A slow command: the log is up to date meanwhile.
                        if let Some(l) = &mut log {
                            for c in &printer.executed()[logged..] {
                                writeln!(l, "{c}").context("writing the log")?;
                            }
                            logged = printer.executed().len();
                            l.flush().context("writing the log")?;
                        }
                        std::thread::sleep(d);
                    }
                }
            }
            if let Some(l) = &mut log {
                for c in &printer.executed()[logged..] {
                    writeln!(l, "{c}").context("writing the log")?;
                }
                logged = printer.executed().len();
            }
            if !out.is_empty() && master.write_all(&out).is_err() {
                break;
            }
        }
    }
    if let Some(l) = &mut log {
        l.flush().context("writing the log")?;
    }
    let injected: Vec<String> = printer
        .injected()
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    eprintln!(
        "vdpg virtual-printer: {} commands executed; faults injected: {}",
        printer.executed().len(),
        if injected.is_empty() {
            "none".to_owned()
        } else {
            injected.join(", ")
        }
    );
    Ok(())
}
