//! The Marlin/RepRap host protocol, as pure state: what to send to a
//! printer's serial port and what its answers mean. No I/O here — the
//! `vdpg` binary owns the port, the clock and the signals
//! (`vdpg send --to serial:…`, docs/streaming.md).
//!
//! - [`prepare`] strips comments and blank lines and refuses what the
//!   framing cannot carry;
//! - [`frame`] numbers a command and appends its XOR checksum,
//!   `N<n> <cmd>*<cs>`;
//! - [`parse_response`] classifies one line the printer wrote;
//! - [`Session`] is the sender: `M110 N0` handshake, `ok`-paced flow with a
//!   window of lines in flight, `Resend:`/`rs` rewinds, draining around
//!   temperature waits, pause, cancel, and the bookkeeping after silence;
//! - [`virtual_printer`] is a Marlin-like firmware model with fault
//!   injection, for tests and benchmarks.
//!
//! ```
//! use vdpg::host::{prepare, Session, SessionOptions};
//! let lines = prepare("G28 ; home\n\nG1 X10 F600\n").unwrap();
//! let mut s = Session::new(lines, SessionOptions::default()).unwrap();
//! assert_eq!(s.poll().as_deref(), Some("N0 M110 N0*125"));
//! s.on_line("ok").unwrap();
//! assert_eq!(s.poll().as_deref(), Some("N1 G28*18"));
//! assert_eq!(s.poll(), None); // one line in flight
//! s.on_line("ok").unwrap();
//! assert_eq!(s.poll().as_deref(), Some("N2 G1 X10 F600*3"));
//! s.on_line("ok").unwrap();
//! // A numbered M105 closes the job: taken, it proves every line before it
//! // was.
//! assert_eq!(s.poll().as_deref(), Some("N3 M105*36"));
//! s.on_line("ok T:20.0 /0.0 B:20.0 /0.0").unwrap();
//! assert!(s.is_done());
//! ```

pub mod virtual_printer;

use thiserror::Error;

/// The XOR of every byte of `text`: the checksum of the RepRap host
/// protocol, computed over `N<n> <cmd>`.
pub fn checksum(text: &str) -> u8 {
    text.bytes().fold(0, |a, b| a ^ b)
}

/// `cmd` as line `n`: `N<n> <cmd>*<checksum>` (no line end).
pub fn frame(n: u64, cmd: &str) -> String {
    let body = format!("N{n} {cmd}");
    let cs = checksum(&body);
    format!("{body}*{cs}")
}

/// Why a G-code text cannot be sent.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum PrepareError {
    /// A line holds a character the framing reserves or a printer's parser
    /// would not take.
    #[error("G-code line {line}: {what}: {text:?}")]
    BadLine {
        /// 1-based line number in the input text.
        line: usize,
        /// What is wrong.
        what: &'static str,
        /// The line (without its comment), cut to 60 characters.
        text: String,
    },
}

/// The commands of a G-code text, in order: comments (`;` to the end of
/// the line) and surrounding blanks removed, blank lines dropped.
///
/// Refused, naming the line: a `*` (the checksum separator), a character
/// outside printable ASCII, and a line that already carries a line number
/// (`N123 …`), since the sender numbers lines itself.
pub fn prepare(text: &str) -> Result<Vec<String>, PrepareError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let cmd = raw.split(';').next().unwrap_or("").trim();
        if cmd.is_empty() {
            continue;
        }
        let bad = |what| PrepareError::BadLine {
            line: i + 1,
            what,
            text: cmd.chars().take(60).collect(),
        };
        if cmd.contains('*') {
            return Err(bad("'*' is the checksum separator"));
        }
        if !cmd.bytes().all(|b| (0x20..0x7f).contains(&b)) {
            return Err(bad("not printable ASCII"));
        }
        let b = cmd.as_bytes();
        if (b[0] == b'N' || b[0] == b'n') && b.get(1).is_some_and(u8::is_ascii_digit) {
            return Err(bad("already carries a line number"));
        }
        out.push(cmd.to_owned());
    }
    Ok(out)
}

/// One line from the printer, classified.
#[derive(Debug, Clone, PartialEq)]
pub enum Response<'a> {
    /// `ok` (with anything after it, e.g. `ok T:20.0 /0.0`): one command
    /// taken.
    Ok,
    /// `Resend: <n>` / `rs <n>` (also `N<n>`): send again from line `n`.
    Resend(u64),
    /// `echo:busy: processing` / `busy: …`: still working, keep waiting.
    Busy,
    /// `wait`: the printer is idle with an empty queue (Repetier, Sprinter).
    Wait,
    /// `start`: the firmware (re)booted.
    Start,
    /// A temperature report (`T:210.0 /210.0 B:60.0 /60.0 …`) without `ok`,
    /// as during `M109`/`M190`.
    Temperature(&'a str),
    /// `Error:…` or `!! …`; [`Response::is_fatal`] tells the halts apart.
    Error(&'a str),
    /// A `Resend`/`rs` whose line number does not parse.
    Malformed(&'a str),
    /// Anything else (`echo:…`, `//action:…`, firmware chatter).
    Other(&'a str),
}

impl Response<'_> {
    /// Whether this is an error after which the firmware stops (a halt,
    /// `kill()`, thermal protection): nothing more will be executed.
    pub fn is_fatal(&self) -> bool {
        let Response::Error(msg) = self else {
            return false;
        };
        let m = msg.to_ascii_lowercase();
        [
            "halted",
            "kill",
            "thermal runaway",
            "heating failed",
            "mintemp",
            "maxtemp",
            "emergency",
        ]
        .iter()
        .any(|w| m.contains(w))
    }
}

/// Classifies one line the printer wrote (line end already removed).
pub fn parse_response(line: &str) -> Response<'_> {
    let t = line.trim();
    let lower = t.to_ascii_lowercase();
    if lower == "ok" || lower.starts_with("ok ") {
        return Response::Ok;
    }
    let resend = if lower.starts_with("resend:") {
        Some(&t[7..])
    } else if lower.starts_with("rs ") || lower.starts_with("rs:") {
        Some(&t[3..])
    } else {
        None
    };
    if let Some(rest) = resend {
        let rest = rest.trim();
        let rest = rest
            .strip_prefix('N')
            .or_else(|| rest.strip_prefix('n'))
            .unwrap_or(rest);
        let digits: &str = rest
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .unwrap_or("");
        return match digits.parse() {
            Ok(n) => Response::Resend(n),
            Err(_) => Response::Malformed(t),
        };
    }
    if lower.starts_with("echo:busy") || lower.starts_with("busy:") {
        return Response::Busy;
    }
    if lower == "wait" {
        return Response::Wait;
    }
    if lower == "start" {
        return Response::Start;
    }
    if lower.starts_with("error:") {
        return Response::Error(t[6..].trim());
    }
    if let Some(rest) = t.strip_prefix("!!") {
        return Response::Error(rest.trim());
    }
    if lower.starts_with("t:") || lower.starts_with("t0:") || lower.starts_with("b:") {
        return Response::Temperature(t);
    }
    Response::Other(t)
}

/// Whether `cmd` makes the firmware block until it is done while it keeps
/// reporting (temperature waits): the sender sends nothing after it until
/// its `ok`.
pub fn is_blocking_wait(cmd: &str) -> bool {
    let word = cmd.split_ascii_whitespace().next().unwrap_or("");
    ["M109", "M190", "M191", "M116"]
        .iter()
        .any(|w| word.eq_ignore_ascii_case(w))
}

/// Settings of a [`Session`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionOptions {
    /// Commands sent and not yet acknowledged with `ok`, at most. 1 is
    /// what every firmware takes; more needs a receive buffer that holds
    /// them (Marlin's `BUFSIZE`/`RX_BUFFER_SIZE`).
    pub window: usize,
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self { window: 1 }
    }
}

/// Why a session cannot go on.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum SessionError {
    /// The window must hold at least one line.
    #[error("window must be at least 1 line in flight, got 0")]
    ZeroWindow,
    /// The printer asked for a line that was never sent.
    #[error("printer asked to resend line {asked}, but only lines up to {sent} were sent")]
    ResendBeyondSent {
        /// The line asked for.
        asked: u64,
        /// The last line number sent.
        sent: u64,
    },
    /// A `Resend`/`rs` line without a readable line number.
    #[error("unreadable resend request {0:?}")]
    MalformedResend(String),
    /// The firmware rebooted in the middle of the job (lines already
    /// executed are lost to it).
    #[error("printer restarted (`start`) after line {line} of {total} was sent")]
    PrinterReset {
        /// Program lines sent before the restart.
        line: usize,
        /// Program lines in all.
        total: usize,
    },
    /// A fatal firmware error.
    #[error("printer halted: {0}")]
    PrinterHalted(String),
}

/// What one printer line meant, for logs and progress.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Nothing to report.
    None,
    /// The handshake was answered: printing starts.
    Connected,
    /// A resend from this line number (a rewind, not a repeated request).
    Resend(u64),
    /// A temperature report.
    Temperature(String),
    /// A recoverable firmware error (a `Resend` usually follows).
    Error(String),
    /// Other firmware text worth showing.
    Message(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Handshake,
    Printing,
    Cancelling,
}

/// Counters of a [`Session`], for the summary and the benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Numbered lines written (first sends, resends and probes).
    pub transmissions: u64,
    /// Rewinds on a `Resend`/`rs` request.
    pub resends: u64,
    /// Repeated resend requests for a rewind already made (one per line
    /// that was in flight behind the bad one).
    pub ignored_resends: u64,
    /// `ok`s taken.
    pub oks: u64,
    /// `ok`s that arrived with nothing in flight (after a write-off).
    pub extra_oks: u64,
    /// `ok`s written off after silence (see [`Session::on_silence`]).
    pub write_offs: u64,
    /// Numbered `M105` probes sent to confirm the end of the job.
    pub probes: u64,
    /// `busy` reports.
    pub busy: u64,
    /// Recoverable firmware errors.
    pub errors: u64,
}

/// The sending side of the host protocol for one job.
///
/// Line `0` is the handshake `M110 N0`; program line `i` (0-based) goes out
/// first as line `i + 1`. Every command sent is answered by exactly one
/// `ok` — also one the firmware rejects (`Error:…`, `Resend: n`, `ok`) —
/// so the number in flight is *sent − ok*, and the window bounds it. A
/// `Resend: n` rewinds to line `n`; the lines that were behind it in flight
/// are rejected by the firmware in turn, each with the same request, and
/// those repeats are ignored. Because the firmware executes a numbered
/// line only if it is the one after its last, no line runs twice and none
/// is skipped, whatever is lost or repeated on the wire.
#[derive(Debug, Clone)]
pub struct Session {
    opts: SessionOptions,
    phase: Phase,
    /// Program lines not yet given a number.
    queue: std::collections::VecDeque<String>,
    total: usize,
    /// Commands by line number (index 0 is `M110 N0`).
    sent: Vec<String>,
    /// Program lines among `sent` (excludes the handshake and probes).
    program_sent: usize,
    /// Next line number to write; `< sent.len()` while resending.
    next: u64,
    in_flight: usize,
    last_resend: u64,
    /// A temperature wait is in flight: send nothing until it is answered.
    draining: bool,
    /// Oks still due to lines sent before the last rewind (the rejected
    /// line and those behind it): a repeat of that resend request among
    /// them is ignored.
    stale_oks: usize,
    /// The numbered `M105` that closes the job, once sent.
    probe: Option<u64>,
    /// The probe was executed: every line before it was.
    confirmed: bool,
    paused: bool,
    /// An unnumbered command to write before anything else (`M108`).
    urgent: Option<String>,
    stats: Stats,
}

impl Session {
    /// A session that will send `lines` (from [`prepare`]).
    pub fn new(lines: Vec<String>, opts: SessionOptions) -> Result<Self, SessionError> {
        if opts.window == 0 {
            return Err(SessionError::ZeroWindow);
        }
        Ok(Self {
            opts,
            phase: Phase::Handshake,
            total: lines.len(),
            queue: lines.into(),
            sent: vec!["M110 N0".to_owned()],
            program_sent: 0,
            next: 0,
            in_flight: 0,
            last_resend: 0,
            draining: false,
            stale_oks: 0,
            probe: None,
            confirmed: false,
            paused: false,
            urgent: None,
            stats: Stats::default(),
        })
    }

    /// The next line to write to the port (without line end), or `None`
    /// when the window is full, a temperature wait is in flight, the job is
    /// paused, or nothing is left. Call until `None` after every change.
    pub fn poll(&mut self) -> Option<String> {
        if let Some(u) = self.urgent.take() {
            return Some(u);
        }
        if self.phase == Phase::Handshake {
            if self.next == 0 {
                return Some(self.transmit());
            }
            return None;
        }
        if self.in_flight >= self.opts.window || self.draining {
            return None;
        }
        if (self.next as usize) < self.sent.len() {
            // Resending: lines that already carry their numbers.
            return Some(self.transmit());
        }
        if self.paused && self.phase == Phase::Printing {
            return None;
        }
        if let Some(cmd) = self.queue.pop_front() {
            self.sent.push(cmd);
            if self.phase == Phase::Printing {
                self.program_sent += 1;
            }
            return Some(self.transmit());
        }
        if self.in_flight == 0 && !self.confirmed && self.probe.is_none() {
            // Everything answered: a numbered `M105` closes the job. The
            // firmware executes it only if it took every line before it
            // (numbers are strictly sequential); otherwise it asks for the
            // missing line.
            self.stats.probes += 1;
            self.probe = Some(self.sent.len() as u64);
            self.sent.push("M105".to_owned());
            return Some(self.transmit());
        }
        None
    }

    fn transmit(&mut self) -> String {
        let n = self.next;
        let cmd = &self.sent[n as usize];
        if is_blocking_wait(cmd) {
            self.draining = true;
        }
        let line = frame(n, cmd);
        self.next += 1;
        self.in_flight += 1;
        self.stats.transmissions += 1;
        line
    }

    /// Takes one line the printer wrote.
    pub fn on_line(&mut self, line: &str) -> Result<Event, SessionError> {
        let r = parse_response(line);
        if r.is_fatal() {
            let Response::Error(m) = r else {
                unreachable!("only errors are fatal")
            };
            return Err(SessionError::PrinterHalted(m.to_owned()));
        }
        Ok(match r {
            Response::Ok => {
                self.stats.oks += 1;
                if self.in_flight == 0 {
                    self.stats.extra_oks += 1;
                } else {
                    self.in_flight -= 1;
                }
                self.stale_oks = self.stale_oks.saturating_sub(1);
                if self.in_flight == 0 {
                    self.draining = false;
                    // Nothing was in flight when the probe went out, so no
                    // resend request was being ignored: an `ok` with no
                    // rewind since means the firmware took it.
                    if self.probe.is_some_and(|p| p + 1 == self.next)
                        && self.next as usize == self.sent.len()
                    {
                        self.confirmed = true;
                    }
                }
                if self.phase == Phase::Handshake {
                    // Any stale `ok` of an earlier handshake is harmless:
                    // the window is reset here.
                    self.phase = Phase::Printing;
                    self.in_flight = 0;
                    self.draining = false;
                    return Ok(Event::Connected);
                }
                Event::None
            }
            Response::Resend(n) => self.on_resend(n)?,
            Response::Malformed(t) => return Err(SessionError::MalformedResend(t.to_owned())),
            Response::Busy => {
                self.stats.busy += 1;
                Event::None
            }
            Response::Wait => {
                // Idle with an empty queue: whatever is counted in flight
                // had its `ok` lost. Confirm with a probe at the end.
                if self.in_flight > 0 && self.phase != Phase::Handshake {
                    self.stats.write_offs += self.in_flight as u64;
                    self.in_flight = 0;
                    self.stale_oks = 0;
                    self.draining = false;
                    self.reprobe();
                }
                Event::None
            }
            Response::Start => {
                if self.phase == Phase::Handshake {
                    // Rebooted on connect (DTR reset): say hello again.
                    self.next = 0;
                    self.in_flight = 0;
                    Event::Message("start (firmware booted)".into())
                } else {
                    return Err(SessionError::PrinterReset {
                        line: self.program_sent,
                        total: self.total,
                    });
                }
            }
            Response::Temperature(t) => Event::Temperature(t.to_owned()),
            Response::Error(m) => {
                self.stats.errors += 1;
                Event::Error(m.to_owned())
            }
            Response::Other("") => Event::None,
            Response::Other(t) => Event::Message(t.to_owned()),
        })
    }

    fn on_resend(&mut self, n: u64) -> Result<Event, SessionError> {
        if n > self.sent.len() as u64 {
            return Err(SessionError::ResendBeyondSent {
                asked: n,
                sent: self.sent.len() as u64 - 1,
            });
        }
        // The firmware answers every line in order, a rejected one with
        // `Resend: n` then `ok`. The lines that were in flight behind the
        // one that caused the rewind are rejected in turn, each with the
        // same request, before any answer to a line sent after the rewind:
        // while their oks are due, a repeat is not a new request.
        if self.stale_oks > 0 && n == self.last_resend {
            self.stats.ignored_resends += 1;
            return Ok(Event::None);
        }
        self.stale_oks = self.in_flight;
        self.last_resend = n;
        self.next = n;
        self.draining = false;
        self.stats.resends += 1;
        Ok(Event::Resend(n))
    }

    /// No printer output for the silence interval while lines are in
    /// flight: the `ok` of one of them is taken as lost, which frees its
    /// place in the window. If the line itself was lost, the next numbered
    /// line (or the probe sent at the end) makes the firmware ask for it
    /// again, so no line is skipped. During the handshake the `M110` is
    /// sent again.
    pub fn on_silence(&mut self) {
        if self.phase == Phase::Handshake {
            self.next = 0;
            self.in_flight = 0;
            return;
        }
        if self.in_flight > 0 {
            self.in_flight -= 1;
            self.stale_oks = self.stale_oks.min(self.in_flight);
            self.stats.write_offs += 1;
            self.draining = false;
            self.reprobe();
        }
    }

    /// A probe whose answer may have been lost is replaced by a new one.
    fn reprobe(&mut self) {
        if self.in_flight == 0 && self.probe.is_some() && !self.confirmed {
            self.probe = None;
        }
    }

    /// Whether an answer is awaited (lines in flight or the handshake): the
    /// caller's silence clock only runs then.
    pub fn awaiting(&self) -> bool {
        self.phase == Phase::Handshake || self.in_flight > 0
    }

    /// Stops taking new program lines (lines in flight and resends still
    /// complete).
    pub fn pause(&mut self) {
        self.paused = true;
    }

    /// Takes new program lines again.
    pub fn resume(&mut self) {
        self.paused = false;
    }

    /// Whether [`Session::pause`] is in force.
    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// Drops the rest of the program and sends `stop` (a cooldown/stop
    /// sequence, from [`prepare`]) instead, numbered after the last line
    /// the firmware will have taken. A temperature wait in flight is
    /// interrupted with `M108` first. Lines rejected and not yet resent are
    /// not resent. Returns the number of program lines that will not be
    /// sent.
    pub fn cancel(&mut self, stop: Vec<String>) -> usize {
        if self.phase == Phase::Cancelling {
            return 0;
        }
        let dropped = self.queue.len() + (self.sent.len() - self.next as usize);
        if self.draining {
            self.urgent = Some("M108".to_owned());
            self.draining = false;
        }
        self.sent.truncate(self.next.max(1) as usize);
        self.queue = stop.into();
        self.probe = None;
        self.paused = false;
        if self.phase == Phase::Printing {
            self.phase = Phase::Cancelling;
        }
        dropped
    }

    /// Whether the cancel sequence is being sent.
    pub fn is_cancelling(&self) -> bool {
        self.phase == Phase::Cancelling
    }

    /// Every line sent and acknowledged (the last one confirmed).
    pub fn is_done(&self) -> bool {
        self.phase != Phase::Handshake
            && self.queue.is_empty()
            && self.next as usize == self.sent.len()
            && self.in_flight == 0
            && self.confirmed
            && self.urgent.is_none()
    }

    /// Program lines given a number so far, and in all.
    pub fn progress(&self) -> (usize, usize) {
        (self.program_sent, self.total)
    }

    /// The counters.
    pub fn stats(&self) -> Stats {
        self.stats
    }
}

#[cfg(test)]
mod tests;
