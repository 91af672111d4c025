//! A Marlin-like firmware model for tests and benchmarks: it checks line
//! numbers and checksums as Marlin does, answers `ok`, `start`,
//! temperature reports and `busy: processing`, and injects faults —
//! checksum and line-number errors, spontaneous resend requests, a dropped
//! `ok`, busy spells — at chosen lines or at a seeded random rate.
//!
//! Pure: [`VirtualPrinter::receive`] takes one line and returns what to
//! write back, with pauses; `vdpg virtual-printer` runs it on a
//! pseudo-terminal. [`VirtualPrinter::executed`] is the log the tests check
//! (every program line exactly once, in order).

use std::collections::BTreeMap;
use std::time::Duration;

use super::checksum;

/// A fault the printer injects when it receives a numbered line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// As if the line arrived corrupted: `Error:checksum mismatch, Last
    /// Line: k`, `Resend: k+1`, `ok`; not executed.
    Checksum,
    /// As if a line number was garbled: `Error:Line Number is not Last Line
    /// Number+1, Last Line: k`, `Resend: k+1`, `ok`; not executed.
    LineNumber,
    /// A resend request without an error line, in the `rs N<n>` form
    /// (Repetier, Teacup), then `ok`; not executed.
    Resend,
    /// Executed, but its `ok` is lost.
    DropOk,
    /// Executed after three `echo:busy: processing` reports.
    Busy,
}

impl Fault {
    /// Every fault, for random injection.
    pub const ALL: [Fault; 5] = [
        Fault::Checksum,
        Fault::LineNumber,
        Fault::Resend,
        Fault::DropOk,
        Fault::Busy,
    ];

    /// The fault named `name`: `checksum`, `line-number`, `resend`,
    /// `drop-ok`, `busy`.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "checksum" => Fault::Checksum,
            "line-number" => Fault::LineNumber,
            "resend" => Fault::Resend,
            "drop-ok" => Fault::DropOk,
            "busy" => Fault::Busy,
            _ => return None,
        })
    }
}

/// Settings of a [`VirtualPrinter`].
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualPrinterOptions {
    /// Faults at line numbers, each injected on the first arrival of that
    /// line only (so the resend goes through).
    pub faults_at: BTreeMap<u64, Fault>,
    /// Probability of a random fault on each numbered line's arrival
    /// (resends included), 0 to 1.
    pub random_rate: f64,
    /// Seed of the random faults.
    pub seed: u64,
    /// The kinds random faults are drawn from (all if empty).
    pub random_kinds: Vec<Fault>,
    /// Answer the first line after connecting with `start` and drop it, as
    /// a board that resets when the port opens.
    pub reset_on_connect: bool,
    /// Temperature reports sent while an `M109`/`M190` heats.
    pub heat_reports: u32,
    /// Pause between two reports (heating and busy).
    pub report_interval: Duration,
}

impl Default for VirtualPrinterOptions {
    fn default() -> Self {
        Self {
            faults_at: BTreeMap::new(),
            random_rate: 0.0,
            seed: 1,
            random_kinds: Vec::new(),
            reset_on_connect: true,
            heat_reports: 3,
            report_interval: Duration::from_millis(20),
        }
    }
}

/// Something to do in answer to a line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// Write this line (the driver adds the line end).
    Say(String),
    /// Wait this long first (heating, a busy spell, `G4`).
    Pause(Duration),
}

/// The firmware model.
#[derive(Debug, Clone)]
pub struct VirtualPrinter {
    opts: VirtualPrinterOptions,
    last_n: u64,
    booted: bool,
    rng: u64,
    executed: Vec<String>,
    injected: BTreeMap<&'static str, u64>,
    nozzle: f64,
    bed: f64,
}

impl VirtualPrinter {
    /// A printer that has just been switched on.
    pub fn new(opts: VirtualPrinterOptions) -> Self {
        let rng = opts.seed ^ 0x9e37_79b9_7f4a_7c15;
        Self {
            booted: !opts.reset_on_connect,
            opts,
            last_n: 0,
            rng,
            executed: Vec::new(),
            injected: BTreeMap::new(),
            nozzle: 20.0,
            bed: 20.0,
        }
    }

    /// The commands executed so far, in order (without line numbers and
    /// checksums).
    pub fn executed(&self) -> &[String] {
        &self.executed
    }

    /// How many faults of each kind were injected.
    pub fn injected(&self) -> &BTreeMap<&'static str, u64> {
        &self.injected
    }

    /// SplitMix64: a fixed sequence per seed, no dependency.
    fn next_random(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn count(&mut self, what: &'static str) {
        *self.injected.entry(what).or_default() += 1;
    }

    fn reject(&mut self, error: Option<&str>, rs_form: bool) -> Vec<Reply> {
        let want = self.last_n + 1;
        let mut out = Vec::new();
        if let Some(e) = error {
            out.push(Reply::Say(format!("Error:{e}, Last Line: {}", self.last_n)));
        }
        out.push(Reply::Say(if rs_form {
            format!("rs N{want}")
        } else {
            format!("Resend: {want}")
        }));
        out.push(Reply::Say("ok".into()));
        out
    }

    /// Takes one line from the host (line end removed) and returns the
    /// answer.
    pub fn receive(&mut self, raw: &str) -> Vec<Reply> {
        let raw = raw.trim();
        if raw.is_empty() {
            return Vec::new();
        }
        if !self.booted {
            self.booted = true;
            return vec![Reply::Say("start".into())];
        }
        let (cmd, number) = match parse_numbered(raw) {
            Parsed::Plain(cmd) => (cmd.to_owned(), None),
            Parsed::Numbered { n, cmd, ok: true } => (cmd.to_owned(), Some(n)),
            Parsed::Numbered { ok: false, .. } => {
                return self.reject(Some("checksum mismatch"), false);
            }
            Parsed::NoChecksum => {
                return self.reject(Some("No Checksum with line number"), false);
            }
        };
        let is_m110 = cmd
            .split_ascii_whitespace()
            .next()
            .is_some_and(|w| w.eq_ignore_ascii_case("M110"));
        let mut fault = None;
        if let Some(n) = number {
            if !is_m110 && n != self.last_n + 1 {
                return self.reject(Some("Line Number is not Last Line Number+1"), false);
            }
            if !is_m110 {
                fault = self.opts.faults_at.remove(&n);
                if fault.is_none() && self.opts.random_rate > 0.0 {
                    let u = (self.next_random() >> 11) as f64 / (1u64 << 53) as f64;
                    if u < self.opts.random_rate {
                        let r = self.next_random();
                        let kinds: &[Fault] = if self.opts.random_kinds.is_empty() {
                            &Fault::ALL
                        } else {
                            &self.opts.random_kinds
                        };
                        fault = Some(kinds[(r % kinds.len() as u64) as usize]);
                    }
                }
            }
        }
        match fault {
            Some(Fault::Checksum) => {
                self.count("checksum");
                return self.reject(Some("checksum mismatch"), false);
            }
            Some(Fault::LineNumber) => {
                self.count("line-number");
                return self.reject(Some("Line Number is not Last Line Number+1"), false);
            }
            Some(Fault::Resend) => {
                self.count("resend");
                return self.reject(None, true);
            }
            _ => {}
        }
        // Accepted.
        if let Some(n) = number {
            self.last_n = n;
        }
        if is_m110 {
            if let Some(v) = word_value(&cmd, 'N') {
                self.last_n = v as u64;
            }
        }
        self.executed.push(cmd.clone());
        let mut out = self.execute(&cmd);
        match fault {
            Some(Fault::DropOk) => {
                self.count("drop-ok");
                out.retain(|r| !matches!(r, Reply::Say(t) if t.starts_with("ok")));
            }
            Some(Fault::Busy) => {
                self.count("busy");
                let mut busy = Vec::new();
                for _ in 0..3 {
                    busy.push(Reply::Say("echo:busy: processing".into()));
                    busy.push(Reply::Pause(self.opts.report_interval));
                }
                busy.extend(out);
                out = busy;
            }
            _ => {}
        }
        out
    }

    fn temps(&self) -> String {
        format!(
            "T:{:.1} /{:.1} B:{:.1} /{:.1} @:0 B@:0",
            self.nozzle, self.nozzle, self.bed, self.bed
        )
    }

    fn execute(&mut self, cmd: &str) -> Vec<Reply> {
        let word = cmd
            .split_ascii_whitespace()
            .next()
            .unwrap_or("")
            .to_ascii_uppercase();
        match word.as_str() {
            "M105" => vec![Reply::Say(format!("ok {}", self.temps()))],
            "M104" | "M140" => {
                let t = word_value(cmd, 'S').unwrap_or(0.0);
                if word == "M104" {
                    self.nozzle = t;
                } else {
                    self.bed = t;
                }
                vec![Reply::Say("ok".into())]
            }
            "M109" | "M190" => {
                let target = word_value(cmd, 'S')
                    .or_else(|| word_value(cmd, 'R'))
                    .unwrap_or(0.0);
                let start = if word == "M109" {
                    self.nozzle
                } else {
                    self.bed
                };
                let mut out = Vec::new();
                let n = self.opts.heat_reports.max(1);
                for i in 1..=n {
                    let t = start + (target - start) * f64::from(i) / f64::from(n);
                    if word == "M109" {
                        self.nozzle = t;
                    } else {
                        self.bed = t;
                    }
                    out.push(Reply::Pause(self.opts.report_interval));
                    out.push(Reply::Say(format!("{} W:?", self.temps())));
                }
                out.push(Reply::Say("ok".into()));
                out
            }
            "G4" => {
                let ms = word_value(cmd, 'P')
                    .or_else(|| word_value(cmd, 'S').map(|s| s * 1000.0))
                    .unwrap_or(0.0);
                vec![
                    Reply::Pause(Duration::from_secs_f64((ms / 1000.0).clamp(0.0, 60.0))),
                    Reply::Say("ok".into()),
                ]
            }
            _ => vec![Reply::Say("ok".into())],
        }
    }
}

enum Parsed<'a> {
    Plain(&'a str),
    Numbered { n: u64, cmd: &'a str, ok: bool },
    NoChecksum,
}

/// Splits `N<n> <cmd>*<cs>` as Marlin does.
fn parse_numbered(raw: &str) -> Parsed<'_> {
    let Some(rest) = raw.strip_prefix('N') else {
        return Parsed::Plain(raw);
    };
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    let Ok(n) = rest[..digits].parse::<u64>() else {
        return Parsed::Plain(raw);
    };
    let Some(star) = raw.rfind('*') else {
        return Parsed::NoChecksum;
    };
    let body = &raw[..star];
    let ok = raw[star + 1..].trim().parse::<u8>() == Ok(checksum(body));
    let cmd = body[1 + digits..].trim();
    Parsed::Numbered { n, cmd, ok }
}

/// The number after letter `w` in a command (`S210` → 210).
fn word_value(cmd: &str, w: char) -> Option<f64> {
    cmd.split_ascii_whitespace()
        .skip(1)
        .find_map(|t| t.strip_prefix(w).and_then(|v| v.parse().ok()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::frame;

    fn says(r: &[Reply]) -> Vec<&str> {
        r.iter()
            .filter_map(|r| match r {
                Reply::Say(s) => Some(s.as_str()),
                Reply::Pause(_) => None,
            })
            .collect()
    }

    #[test]
    fn checks_numbers_and_checksums_like_marlin() {
        let mut p = VirtualPrinter::new(VirtualPrinterOptions::default());
        assert_eq!(says(&p.receive(&frame(0, "M110 N0"))), ["start"]);
        assert_eq!(says(&p.receive(&frame(0, "M110 N0"))), ["ok"]);
        assert_eq!(says(&p.receive(&frame(1, "G28"))), ["ok"]);
        // Skipped number, bad checksum, no checksum: rejected, not executed.
        assert_eq!(
            says(&p.receive(&frame(3, "G1 X1"))),
            [
                "Error:Line Number is not Last Line Number+1, Last Line: 1",
                "Resend: 2",
                "ok"
            ]
        );
        assert_eq!(
            says(&p.receive("N2 G1 X1*0")),
            ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok"]
        );
        assert_eq!(says(&p.receive("N2 G1 X1")).len(), 3);
        assert_eq!(says(&p.receive(&frame(2, "G1 X1"))), ["ok"]);
        // A repeat of an executed line is refused.
        assert_eq!(says(&p.receive(&frame(2, "G1 X1")))[1], "Resend: 3");
        assert_eq!(p.executed(), ["M110 N0", "G28", "G1 X1"]);
    }

    #[test]
    fn faults_fire_once_at_their_line() {
        let mut faults = BTreeMap::new();
        faults.insert(1, Fault::Resend);
        faults.insert(2, Fault::DropOk);
        faults.insert(3, Fault::Busy);
        let mut p = VirtualPrinter::new(VirtualPrinterOptions {
            faults_at: faults,
            reset_on_connect: false,
            ..Default::default()
        });
        p.receive(&frame(0, "M110 N0"));
        assert_eq!(says(&p.receive(&frame(1, "G28"))), ["rs N1", "ok"]);
        assert_eq!(says(&p.receive(&frame(1, "G28"))), ["ok"]);
        assert!(says(&p.receive(&frame(2, "G1 X1"))).is_empty());
        let r = p.receive(&frame(3, "G1 X2"));
        let busy = says(&r);
        assert_eq!(busy.len(), 4);
        assert_eq!(busy[0], "echo:busy: processing");
        assert_eq!(p.executed(), ["M110 N0", "G28", "G1 X1", "G1 X2"]);
    }

    #[test]
    fn heating_reports_then_ok() {
        let mut p = VirtualPrinter::new(VirtualPrinterOptions {
            reset_on_connect: false,
            ..Default::default()
        });
        let r = p.receive("M109 S200");
        let s = says(&r);
        // Three reports, each after a pause, then `ok`.
        assert_eq!(s.len(), 4);
        assert!(s[2].starts_with("T:200.0 /200.0"), "{s:?}");
        assert_eq!(s[3], "ok");
        assert!(r.contains(&Reply::Pause(Duration::from_millis(20))));
    }

    #[test]
    fn random_faults_follow_the_seed() {
        let run = |seed| {
            let mut p = VirtualPrinter::new(VirtualPrinterOptions {
                random_rate: 0.3,
                seed,
                reset_on_connect: false,
                ..Default::default()
            });
            p.receive(&frame(0, "M110 N0"));
            let mut n = 1;
            let mut log = Vec::new();
            while n <= 50 {
                let r = says(&p.receive(&frame(n, "G1 X1")))
                    .iter()
                    .map(|s| s.to_string())
                    .collect::<Vec<_>>();
                if !r
                    .iter()
                    .any(|s| s.starts_with("Resend") || s.starts_with("rs"))
                {
                    n += 1;
                }
                log.push(r);
            }
            (log, p.injected().clone())
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7).0, run(8).0);
        assert!(run(7).1.values().sum::<u64>() > 5);
    }
}
