//! The serial sink against the virtual printer on a pseudo-terminal: the
//! real `vdpg send` and `vdpg virtual-printer` as processes. Every test
//! checks that the printer executed every program line exactly once, in
//! order (after the `M110 N0` handshake, before the closing `M105` probe),
//! and that both processes end. A watchdog kills them after [`WATCHDOG`];
//! no test asserts a run time.

use crate::harness::fixtures::write_block;
use crate::harness::gcode::plan_reference;
use crate::harness::proc::{signal, vdpg_command, Procs, Signal, WATCHDOG};
use crate::harness::rig::IpcPrefix;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;

/// One virtual printer (the child `printer`) and the processes that talk
/// to it ([`Procs`], which this derefs to).
struct Rig {
    dir: PathBuf,
    tty: String,
    procs: Procs,
}

impl Rig {
    /// Starts `vdpg virtual-printer --log exec.log PRINTER_ARGS` in the
    /// scratch folder of the test (or part of a test) `name` and reads the
    /// terminal's path.
    fn new(name: &str, printer_args: &[&str]) -> Self {
        let dir = crate::harness::scratch_dir(name);
        let mut procs = Procs::new(dir.clone(), "the processes");
        let err = std::fs::File::create(dir.join("printer.err")).unwrap();
        let mut printer = vdpg_command()
            .args(["virtual-printer", "--log", "exec.log", "--timeout", "50"])
            .args(printer_args)
            .current_dir(&dir)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(err)
            .spawn()
            .expect("spawn vdpg virtual-printer");
        let stdout = printer.stdout.take().unwrap();
        procs.adopt("printer", printer);
        let mut tty = String::new();
        BufReader::new(stdout)
            .read_line(&mut tty)
            .expect("read the terminal path");
        let tty = tty.trim().to_owned();
        assert!(tty.starts_with("/dev/"), "virtual printer said {tty:?}");
        Self { dir, tty, procs }
    }

    /// Starts `vdpg send prog.gcode --to serial:TTY --poll-after 0.3 ARGS`.
    fn send(&mut self, args: &[&str]) {
        let to = format!("serial:{}@115200", self.tty);
        let mut all = vec!["send", "prog.gcode", "--to", &to, "--poll-after", "0.3"];
        all.extend_from_slice(args);
        self.spawn_vdpg("send", &all);
    }

    /// Waits for the printer (it exits when the host closes the port).
    fn wait_printer(&mut self) -> ExitStatus {
        self.wait("printer")
    }

    fn executed(&self) -> Vec<String> {
        self.read("exec.log").lines().map(str::to_owned).collect()
    }

    /// Waits until `file` contains `needle`; fails after [`WATCHDOG`].
    fn wait_for(&self, file: &str, needle: &str) {
        self.wait_until(&format!("{needle:?} in {file}"), WATCHDOG, POLL, || {
            self.read(file).contains(needle)
        });
    }

    /// Waits until the printer executed at least `n` commands; fails after
    /// [`WATCHDOG`].
    fn wait_executed(&self, n: usize) {
        self.wait_until(&format!("{n} executed"), WATCHDOG, POLL, || {
            self.executed().len() >= n
        });
    }
}

/// How often the rig looks at the printer's log (often: a test signals the
/// sender a number of lines into the print).
const POLL: Duration = Duration::from_millis(10);

crate::harness::proc::deref_to_procs!(Rig);

/// A program of `n` moves with comments and blank lines, a heat-up with a
/// temperature wait, and (if `dwell_ms`) a dwell after every move, so the
/// print takes long enough to be interrupted. Written to `dir/prog.gcode`;
/// returns the commands the printer must execute.
fn write_program(dir: &Path, n: usize, dwell_ms: u32) -> Vec<String> {
    let mut text = String::from("; test program\nM104 S200 ; heat\nM109 S200\n\nG28\n");
    for i in 0..n {
        text += &format!("G1 X{}.{} Y{} F3000 ; move {i}\n", i % 100, i % 10, i % 37);
        if i % 50 == 0 {
            text += "\n   ; a comment line\n";
        }
        if dwell_ms > 0 {
            text += &format!("G4 P{dwell_ms}\n");
        }
    }
    text += "M104 S0\n";
    std::fs::write(dir.join("prog.gcode"), &text).unwrap();
    vdpg::host::prepare(&text).unwrap()
}

/// The executed log is the handshake, `prog` exactly, then the probe.
fn assert_executed_exactly(exec: &[String], prog: &[String], logs: &str) {
    assert_eq!(exec.first().map(String::as_str), Some("M110 N0"), "{logs}");
    assert_eq!(exec.last().map(String::as_str), Some("M105"), "{logs}");
    let body = &exec[1..exec.len() - 1];
    if let Some(i) = (0..body.len().max(prog.len())).find(|&i| body.get(i) != prog.get(i)) {
        panic!(
            "executed command {i} is {:?}, the program's is {:?} ({} executed, {} in the program)\n{logs}",
            body.get(i),
            prog.get(i),
            body.len(),
            prog.len()
        );
    }
}

/// The `done:` summary of `vdpg send`.
fn summary(rig: &Rig) -> String {
    rig.read("send.err")
        .lines()
        .find(|l| l.contains("done:"))
        .unwrap_or_default()
        .to_owned()
}

#[test]
fn clean_run_executes_every_line_once_in_order() {
    for window in ["1", "4"] {
        let mut rig = Rig::new(&format!("{}/window{window}", test_name!()), &[]);
        let prog = write_program(&rig.dir, 300, 0);
        rig.send(&["--window", window]);
        assert!(rig.wait("send").success(), "{}", rig.logs());
        assert!(rig.wait_printer().success(), "{}", rig.logs());
        assert_executed_exactly(&rig.executed(), &prog, &rig.logs());
        let s = summary(&rig);
        assert!(
            s.contains(" 0 resends") && s.contains(" 0 oks taken as lost"),
            "{s}"
        );
        // The board reset on connect (`start`) was answered with a new
        // handshake.
        assert!(
            rig.read("send.err").contains("start (firmware booted)"),
            "{}",
            rig.logs()
        );
    }
}

#[test]
fn each_fault_type_is_recovered() {
    // Faults early, in the middle and on the last program line (304: three
    // header lines, 300 moves, M104 S0; the probe is line 305).
    for kind in ["checksum", "line-number", "resend", "drop-ok", "busy"] {
        for window in ["1", "3"] {
            // (Not on line 2, the M109: its reports would add their own
            // pauses to the busy spell.)
            let faults = format!("{kind}@4,{kind}@150,{kind}@304");
            // Busy spells of 3 × 150 ms outlast --poll-after 0.3: the busy
            // reports must keep the sink from taking an ok as lost.
            let mut rig = Rig::new(
                &format!("{}/{kind}-window{window}", test_name!()),
                &["--faults", &faults, "--report-ms", "150"],
            );
            let prog = write_program(&rig.dir, 300, 0);
            rig.send(&["--window", window]);
            assert!(rig.wait("send").success(), "{kind}\n{}", rig.logs());
            assert!(rig.wait_printer().success(), "{kind}\n{}", rig.logs());
            assert_executed_exactly(&rig.executed(), &prog, &rig.logs());
            assert!(
                rig.read("printer.err").contains(&format!("{kind} 3")),
                "three {kind} faults injected\n{}",
                rig.logs()
            );
            let s = summary(&rig);
            let count = |what: &str| -> u64 {
                let i = s.find(what).unwrap_or_else(|| panic!("{what} in {s}"));
                s[..i].rsplit(' ').next().unwrap().parse().unwrap()
            };
            match kind {
                "checksum" | "line-number" | "resend" => {
                    assert_eq!(count(" resends"), 3, "{s}")
                }
                "drop-ok" => assert!(count(" oks taken as lost") >= 3, "{s}"),
                _ => {
                    assert_eq!(count(" busy"), 9, "{s}");
                    assert_eq!(count(" oks taken as lost"), 0, "{s}");
                }
            }
        }
    }
}

#[test]
fn random_fault_mixture_with_a_fixed_seed() {
    let mut rig = Rig::new(
        test_name!(),
        &["--random-rate", "0.03", "--seed", "42", "--report-ms", "5"],
    );
    let prog = write_program(&rig.dir, 1500, 0);
    rig.send(&["--window", "4"]);
    assert!(rig.wait("send").success(), "{}", rig.logs());
    assert!(rig.wait_printer().success(), "{}", rig.logs());
    assert_executed_exactly(&rig.executed(), &prog, &rig.logs());
    let injected = rig.read("printer.err");
    for kind in ["checksum", "line-number", "resend", "drop-ok", "busy"] {
        assert!(
            injected.contains(kind),
            "no {kind} fault injected: {injected}"
        );
    }
}

#[test]
fn sigterm_cancels_and_sends_the_stop_sequence() {
    let mut rig = Rig::new(test_name!(), &[]);
    let prog = write_program(&rig.dir, 400, 10);
    rig.send(&[]);
    rig.wait_for("send.err", "handshake");
    // Some lines in.
    rig.wait_executed(30);
    signal(rig.pid("send"), Signal::Term);
    let status = rig.wait("send");
    assert_eq!(status.code(), Some(1), "{}", rig.logs());
    assert!(
        rig.read("send.err").contains("print cancelled"),
        "{}",
        rig.logs()
    );
    assert!(rig.wait_printer().success(), "{}", rig.logs());
    // A prefix of the program, once each, then the stop sequence: heaters
    // and fan off, then the default profile's end template.
    let exec = rig.executed();
    let stop = [
        "M104 S0",
        "M140 S0",
        "M107",
        "G91",
        "G1 Z10 F600",
        "G90",
        "G1 X0 Y300 F6000",
        "M84",
    ];
    let body = &exec[1..exec.len() - 1];
    let k = body.len() - stop.len();
    assert!(
        k > 20 && k < prog.len() / 2,
        "cancelled after {k} lines\n{}",
        rig.logs()
    );
    assert_eq!(&body[..k], &prog[..k], "{}", rig.logs());
    assert_eq!(&body[k..], &stop, "{}", rig.logs());
}

#[test]
fn sigusr1_pauses_and_sigusr2_resumes() {
    let mut rig = Rig::new(test_name!(), &[]);
    let prog = write_program(&rig.dir, 200, 10);
    rig.send(&[]);
    rig.wait_for("send.err", "handshake");
    rig.wait_executed(20);
    signal(rig.pid("send"), Signal::Usr1);
    rig.wait_for("send.err", "paused after line");
    // The line in flight finishes; after that nothing runs while paused.
    std::thread::sleep(Duration::from_millis(200));
    let held = rig.executed().len();
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(
        rig.executed().len(),
        held,
        "lines executed while paused\n{}",
        rig.logs()
    );
    assert!(held < prog.len(), "{}", rig.logs());
    signal(rig.pid("send"), Signal::Usr2);
    assert!(rig.wait("send").success(), "{}", rig.logs());
    assert!(rig.wait_printer().success(), "{}", rig.logs());
    assert!(rig.read("send.err").contains("resumed"), "{}", rig.logs());
    assert_executed_exactly(&rig.executed(), &prog, &rig.logs());
}

#[test]
fn a_silent_printer_is_an_error_after_the_give_up_time() {
    // Every line's ok dropped and nothing else said: the sink takes oks as
    // lost every 0.3 s; with --give-up-after 0.6 it stops on the first
    // spell of silence longer than that.
    let mut rig = Rig::new(test_name!(), &["--no-reset", "--random-rate", "0"]);
    std::fs::write(rig.dir.join("prog.gcode"), "G28\n").unwrap();
    // Nothing answers: send to a terminal nobody serves.
    let (_master, slave) = serialport::TTYPort::pair().expect("pty");
    let tty = serialport::SerialPort::name(&slave).unwrap();
    drop(slave);
    let to = format!("serial:{tty}");
    rig.spawn_vdpg(
        "send",
        &[
            "send",
            "prog.gcode",
            "--to",
            &to,
            "--poll-after",
            "0.2",
            "--give-up-after",
            "0.6",
        ],
    );
    let status = rig.wait("send");
    assert_eq!(status.code(), Some(1), "{}", rig.logs());
    assert!(
        rig.read("send.err").contains("no answer from the printer"),
        "{}",
        rig.logs()
    );
}

/// The pipeline to a printer: daemon, producer and `vdpg stream --to
/// serial:` as processes. The printer executes the G-code of the first
/// committed generation — `vdpg plan`'s G-code of the same field — every
/// line once, in order, and the streamer exits by itself.
#[test]
fn stream_prints_the_first_generation_on_the_printer() {
    let mut rig = Rig::new(test_name!(), &[]);
    let ipc = IpcPrefix::for_test(test_name!());
    let prefix = ipc.as_str();
    write_block(&rig.dir, "field.json", [12, 4, 2], 2.0);
    let want = vdpg::host::prepare(&plan_reference(&rig.dir, "field.json")).unwrap();
    assert!(want.len() > 20, "reference G-code is too short");
    let to = format!("serial:{}", rig.tty);
    rig.spawn_vdpg("serve", &["serve", "--prefix", prefix]);
    rig.spawn_vdpg("stream", &["stream", "--prefix", prefix, "--to", &to]);
    rig.spawn_vdpg(
        "publish",
        &["publish", "--prefix", prefix, "--field", "field.json"],
    );
    let streamed = rig.wait("stream");
    let published = rig.wait("publish");
    signal(rig.pid("serve"), Signal::Term);
    let served = rig.wait("serve");
    drop(ipc);
    assert!(published.success(), "{}", rig.logs());
    assert!(streamed.success(), "{}", rig.logs());
    assert!(served.success(), "{}", rig.logs());
    assert!(rig.wait_printer().success(), "{}", rig.logs());
    assert_executed_exactly(&rig.executed(), &want, &rig.logs());
}
