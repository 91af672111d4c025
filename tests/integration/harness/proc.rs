//! Processes of a test: the real `vdpg` binary, signals, a watchdog
//! against hangs, and guards that kill and reap their children however the
//! test ends (a panic included).
//!
//! No test asserts a run time: a limit here only turns a deadlock into a
//! failure instead of a hung CI job.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Children still running after this are killed by the watchdog.
pub const WATCHDOG: Duration = Duration::from_secs(60);

/// A command running the real `vdpg` binary.
pub fn vdpg_command() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vdpg"))
}

/// Runs the real `vdpg` binary with `args` in `dir` to completion.
pub fn vdpg(dir: &Path, args: &[&str]) -> Output {
    vdpg_command()
        .args(args)
        .current_dir(dir)
        .output()
        .expect("spawn vdpg")
}

/// Stdout and stderr of a run, for assertion messages.
pub fn text(out: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Asserts that the run `out` (of input `what`) failed as bad input does:
/// exit code 3, `needle` in stderr, and no panic.
pub fn assert_bad_input(out: &Output, what: &str, needle: &str) {
    assert_eq!(out.status.code(), Some(3), "{what}: {}", text(out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(needle),
        "{what}: stderr lacks {needle:?}: {err}"
    );
    assert!(!err.contains("panicked"), "{what}: {err}");
}

/// The signals the tests send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// SIGTERM: stop cleanly.
    Term,
    /// SIGKILL: die now, leaving whatever was open.
    Kill,
    /// SIGSTOP: freeze (a stuck peer).
    Stop,
    /// SIGCONT: resume after [`Signal::Stop`].
    Cont,
    /// SIGUSR1 (`vdpg send`: pause).
    Usr1,
    /// SIGUSR2 (`vdpg send`: resume).
    Usr2,
}

impl Signal {
    fn name(self) -> &'static str {
        match self {
            Self::Term => "TERM",
            Self::Kill => "KILL",
            Self::Stop => "STOP",
            Self::Cont => "CONT",
            Self::Usr1 => "USR1",
            Self::Usr2 => "USR2",
        }
    }
}

/// Sends `sig` to process `pid` (with `kill(1)`: the tests need no
/// `unsafe`). A process that is already gone is not an error.
pub fn signal(pid: u32, sig: Signal) {
    let _ = Command::new("kill")
        .args([&format!("-{}", sig.name()), &pid.to_string()])
        .status();
}

/// A thread that SIGKILLs every watched process after its limit unless the
/// watchdog was dropped first.
pub struct Watchdog {
    pids: Arc<Mutex<Vec<u32>>>,
    done: Arc<AtomicBool>,
}

impl Watchdog {
    /// Starts the thread; `what` names the processes in its message.
    pub fn start(limit: Duration, what: &'static str) -> Self {
        let pids: Arc<Mutex<Vec<u32>>> = Arc::default();
        let done: Arc<AtomicBool> = Arc::default();
        let (p, d) = (pids.clone(), done.clone());
        std::thread::spawn(move || {
            let start = Instant::now();
            while start.elapsed() < limit {
                if d.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            eprintln!("watchdog: killing {what} after {limit:?}");
            for pid in p.lock().map(|v| v.clone()).unwrap_or_default() {
                signal(pid, Signal::Kill);
            }
        });
        Self { pids, done }
    }

    /// Adds `pid` to the processes killed at the limit.
    pub fn watch(&self, pid: u32) {
        self.pids.lock().expect("watchdog pids").push(pid);
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
    }
}

/// A named child process, killed and reaped on drop.
pub struct Guard {
    name: String,
    child: Child,
}

impl Guard {
    /// Guards `child` under `name`.
    pub fn new(name: &str, child: Child) -> Self {
        Self {
            name: name.to_owned(),
            child,
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `impl Deref<Target = Procs>` (and `DerefMut`) for a rig struct with a
/// `procs: Procs` field: a rig is its processes plus what it adds.
macro_rules! deref_to_procs {
    ($rig:ty) => {
        impl ::std::ops::Deref for $rig {
            type Target = $crate::harness::proc::Procs;
            fn deref(&self) -> &Self::Target {
                &self.procs
            }
        }

        impl ::std::ops::DerefMut for $rig {
            fn deref_mut(&mut self) -> &mut Self::Target {
                &mut self.procs
            }
        }
    };
}
pub(crate) use deref_to_procs;

/// The processes of one test in one folder: each named child writes
/// `NAME.out` / `NAME.err` there, runs under a watchdog ([`WATCHDOG`]) and
/// is killed when this is dropped.
pub struct Procs {
    dir: PathBuf,
    // Dropped (killed) before the watchdog is called off.
    children: Vec<Guard>,
    watchdog: Watchdog,
}

impl Procs {
    /// No processes yet, in `dir`; `what` names them in the watchdog's
    /// message.
    pub fn new(dir: PathBuf, what: &'static str) -> Self {
        Self {
            dir,
            children: Vec::new(),
            watchdog: Watchdog::start(WATCHDOG, what),
        }
    }

    /// Starts `vdpg ARGS` as the child `name`.
    pub fn spawn_vdpg(&mut self, name: &str, args: &[&str]) {
        let mut cmd = vdpg_command();
        cmd.args(args);
        self.spawn(name, cmd);
    }

    /// Starts `cmd` in the folder as the child `name`: no stdin, output to
    /// `NAME.out` / `NAME.err`.
    pub fn spawn(&mut self, name: &str, mut cmd: Command) {
        let out = std::fs::File::create(self.dir.join(format!("{name}.out"))).unwrap();
        let err = std::fs::File::create(self.dir.join(format!("{name}.err"))).unwrap();
        let child = cmd
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        self.adopt(name, child);
    }

    /// Puts a child started elsewhere under the watchdog and the guard.
    pub fn adopt(&mut self, name: &str, child: Child) {
        self.watchdog.watch(child.id());
        self.children.push(Guard::new(name, child));
    }

    fn child(&mut self, name: &str) -> &mut Child {
        let g = self.children.iter_mut().find(|g| g.name == name);
        &mut g.unwrap_or_else(|| panic!("no child {name:?}")).child
    }

    /// Waits for the child `name` to exit.
    pub fn wait(&mut self, name: &str) -> ExitStatus {
        self.child(name).wait().expect("wait")
    }

    /// The exit status of the child `name` if it has exited.
    pub fn try_wait(&mut self, name: &str) -> Option<ExitStatus> {
        self.child(name).try_wait().expect("try_wait")
    }

    /// The process id of the child `name`.
    pub fn pid(&self, name: &str) -> u32 {
        let g = self.children.iter().find(|g| g.name == name);
        g.unwrap_or_else(|| panic!("no child {name:?}")).child.id()
    }

    /// The text of `file` in the folder; empty if it cannot be read.
    pub fn read(&self, file: &str) -> String {
        std::fs::read_to_string(self.dir.join(file)).unwrap_or_default()
    }

    /// A child's stdout and stderr, for assertion messages.
    pub fn log(&self, name: &str) -> String {
        format!(
            "--- {name} stdout\n{}\n--- {name} stderr\n{}",
            self.read(&format!("{name}.out")),
            self.read(&format!("{name}.err"))
        )
    }

    /// Every child's [`log`](Self::log).
    pub fn logs(&self) -> String {
        self.children
            .iter()
            .map(|g| self.log(&g.name))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Polls `ready` every `every` until it holds; panics with the logs
    /// after `limit`, so a wait that never ends fails instead of hanging.
    pub fn wait_until(
        &self,
        what: &str,
        limit: Duration,
        every: Duration,
        mut ready: impl FnMut() -> bool,
    ) {
        let start = Instant::now();
        while !ready() {
            assert!(
                start.elapsed() < limit,
                "gave up after {limit:?} waiting for {what}\n{}",
                self.logs()
            );
            std::thread::sleep(every);
        }
    }
}
