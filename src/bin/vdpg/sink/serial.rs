//! The serial sink: drives a [`vdpg::host::Session`] over a serial port.
//!
//! `serialport` (no default features: no libudev, the port is named, not
//! enumerated) opens the device, puts it in raw mode and sets any baud
//! rate, including Marlin's 250000 that the fixed termios speed list lacks.
//!
//! Signals: SIGUSR1 pauses (no new lines; those in flight finish, heaters
//! stay as they are), SIGUSR2 resumes; SIGINT/SIGTERM cancel: no more
//! program lines, the stop sequence is sent, the command fails. A second
//! SIGINT/SIGTERM during the stop sequence gives up at once.

use super::SinkOptions;
use anyhow::{anyhow, bail, Context, Result};
use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vdpg::host::{Event, Session, SessionOptions};
use vdpg_ipc::transport;

/// Prints `lines` on the printer at `path`; returns the summary line.
pub(super) fn print(
    path: &str,
    baud: u32,
    lines: Vec<String>,
    stop: Vec<String>,
    opts: &SinkOptions,
    log: &dyn Fn(&str),
) -> Result<String> {
    // Installs the SIGINT/SIGTERM handlers (they no longer end the
    // process), then SIGUSR1/SIGUSR2 flags.
    let _ = transport::termination_requested();
    let pause = Arc::new(AtomicBool::new(false));
    let resume = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&pause))
        .context("installing the SIGUSR1 (pause) handler")?;
    signal_hook::flag::register(signal_hook::consts::SIGUSR2, Arc::clone(&resume))
        .context("installing the SIGUSR2 (resume) handler")?;

    let mut port = serialport::new(path, baud)
        .timeout(Duration::from_millis(5))
        .open_native()
        .with_context(|| format!("opening serial port {path} at {baud} baud"))?;
    let total = lines.len();
    let mut session = Session::new(
        lines,
        SessionOptions {
            window: opts.window,
        },
    )
    .map_err(|e| anyhow!("{e}"))?;
    log(&format!(
        "{path}: {total} lines to send, {} in flight at most",
        opts.window
    ));

    let started = Instant::now();
    let mut printing_since = None;
    let mut last_heard = Instant::now();
    let mut last_nudge = Instant::now();
    let mut last_progress = Instant::now();
    let mut last_temp = Instant::now() - Duration::from_secs(10);
    let mut cancelled: Option<usize> = None;
    let mut pending = Vec::<u8>::new();
    let mut buf = [0u8; 4096];
    let mut out = Vec::<u8>::new();
    loop {
        if transport::termination_requested() {
            if cancelled.is_some() {
                bail!("interrupted again while sending the stop sequence: stopped");
            }
            let dropped = session.cancel(stop.clone());
            log(&format!(
                "cancel: {dropped} program lines not sent; sending the stop sequence ({} lines)",
                stop.len()
            ));
            cancelled = Some(dropped);
        }
        if pause.swap(false, Ordering::Relaxed) && !session.is_paused() && cancelled.is_none() {
            session.pause();
            let (sent, _) = session.progress();
            log(&format!(
                "paused after line {sent} of {total} (SIGUSR2 resumes)"
            ));
        }
        if resume.swap(false, Ordering::Relaxed) && session.is_paused() {
            session.resume();
            log("resumed");
        }
        out.clear();
        while let Some(line) = session.poll() {
            out.extend_from_slice(line.as_bytes());
            out.push(b'\n');
        }
        if !out.is_empty() {
            port.write_all(&out)
                .and_then(|()| port.flush())
                .with_context(|| format!("writing to {path}"))?;
        }
        if session.is_done() {
            break;
        }
        match port.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => {
                last_heard = Instant::now();
                last_nudge = last_heard;
                pending.extend_from_slice(&buf[..n]);
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e).with_context(|| format!("reading from {path}")),
        }
        while let Some(end) = pending.iter().position(|&b| b == b'\n') {
            let raw: Vec<u8> = pending.drain(..=end).collect();
            let text = String::from_utf8_lossy(&raw);
            let text = text.trim();
            let event = session.on_line(text).map_err(|e| {
                let (sent, _) = session.progress();
                anyhow!("{e} (after line {sent} of {total})")
            })?;
            match event {
                Event::Connected => {
                    printing_since = Some(Instant::now());
                    log("printer answered the handshake");
                }
                Event::Resend(n) => log(&format!("printer asked to resend from line {n}")),
                Event::Temperature(t) => {
                    if last_temp.elapsed() > Duration::from_secs(2) {
                        log(&format!("waiting for temperature: {t}"));
                        last_temp = Instant::now();
                    }
                }
                Event::Error(m) => log(&format!("printer: Error:{m}")),
                Event::Message(m) => log(&format!("printer: {m}")),
                Event::None => {}
            }
        }
        if session.awaiting() {
            if last_heard.elapsed() > opts.give_up_after {
                bail!(
                    "no answer from the printer on {path} for {:?} (after line {} of {total})",
                    opts.give_up_after,
                    session.progress().0
                );
            }
            if last_nudge.elapsed() > opts.poll_after {
                log(&format!(
                    "no answer for {:?}: taking an ok as lost",
                    last_nudge.elapsed()
                ));
                session.on_silence();
                last_nudge = Instant::now();
            }
        } else {
            // Nothing due (paused, idle): silence is expected.
            last_heard = Instant::now();
            last_nudge = last_heard;
        }
        if last_progress.elapsed() > Duration::from_secs(2) {
            let (sent, _) = session.progress();
            log(&format!(
                "line {sent} of {total} ({:.0} %)",
                100.0 * sent as f64 / total.max(1) as f64
            ));
            last_progress = Instant::now();
        }
    }
    let st = session.stats();
    if let Some(dropped) = cancelled {
        bail!(
            "print cancelled: {} of {total} program lines sent, {dropped} not; the stop sequence was executed",
            total - dropped
        );
    }
    let secs = printing_since.unwrap_or(started).elapsed().as_secs_f64();
    Ok(format!(
        "done: {total} lines in {secs:.3} s ({:.0} lines/s); {} transmissions, {} resends ({} repeated requests ignored), {} oks taken as lost, {} busy, {} firmware errors",
        total as f64 / secs.max(1e-9),
        st.transmissions,
        st.resends,
        st.ignored_resends,
        st.write_offs,
        st.busy,
        st.errors
    ))
}
