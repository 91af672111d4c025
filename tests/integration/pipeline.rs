//! Multi-process tests of the shared-memory pipeline: the real `vdpg serve`,
//! `vdpg publish`, `vdpg stream` and `vdpg status` as separate processes.
//!
//! Every test has its own service prefix (so tests in parallel never see
//! each other), a watchdog that SIGKILLs its children after
//! [`WATCHDOG`] (a deadlock fails the test instead of hanging CI; no test
//! asserts a run time), and a guard that kills the children and removes
//! the prefix's shared-memory files however the test ends.

use crate::util::{scratch_dir, text, vdpg};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Children still running after this are killed.
pub(crate) const WATCHDOG: Duration = Duration::from_secs(60);

/// The children of one test, killed (and the prefix's files removed) on
/// drop, and by the watchdog if the test hangs.
pub(crate) struct Pipeline {
    pub(crate) prefix: String,
    pub(crate) dir: PathBuf,
    children: Vec<(String, Child)>,
    pids: Arc<Mutex<Vec<u32>>>,
    done: Arc<AtomicBool>,
}

impl Pipeline {
    pub(crate) fn new(test: &str) -> Self {
        let prefix = format!("t{}{}", std::process::id() % 100_000, test);
        let dir = scratch_dir(&format!("pipeline_{test}"));
        remove_ipc_files(&prefix);
        let pids: Arc<Mutex<Vec<u32>>> = Arc::default();
        let done: Arc<AtomicBool> = Arc::default();
        crate::util::watchdog(pids.clone(), done.clone(), WATCHDOG, "the pipeline");
        Self {
            prefix,
            dir,
            children: Vec::new(),
            pids,
            done,
        }
    }

    /// Starts `vdpg ARGS --prefix P`, output to `NAME.out` / `NAME.err`.
    pub(crate) fn spawn(&mut self, name: &str, args: &[&str]) {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_vdpg"));
        cmd.args(args).args(["--prefix", &self.prefix]);
        self.spawn_command(name, cmd);
    }

    /// Starts `cmd` in the test's folder under the watchdog, output to
    /// `NAME.out` / `NAME.err`.
    pub(crate) fn spawn_command(&mut self, name: &str, mut cmd: Command) {
        let out = std::fs::File::create(self.dir.join(format!("{name}.out"))).unwrap();
        let err = std::fs::File::create(self.dir.join(format!("{name}.err"))).unwrap();
        let child = cmd
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        self.pids.lock().unwrap().push(child.id());
        self.children.push((name.to_owned(), child));
    }

    /// Runs `vdpg ARGS --prefix P` to completion (under the watchdog).
    pub(crate) fn run(&mut self, name: &str, args: &[&str]) -> ExitStatus {
        self.spawn(name, args);
        self.wait(name)
    }

    /// Waits for the child `name` to exit.
    pub(crate) fn wait(&mut self, name: &str) -> ExitStatus {
        let (_, child) = self
            .children
            .iter_mut()
            .find(|(n, _)| n == name)
            .expect("no such child");
        child.wait().expect("wait")
    }

    /// The exit status of the child `name` if it has exited.
    pub(crate) fn try_wait(&mut self, name: &str) -> Option<ExitStatus> {
        let (_, child) = self
            .children
            .iter_mut()
            .find(|(n, _)| n == name)
            .expect("no such child");
        child.try_wait().expect("try_wait")
    }

    /// Asserts that `out.gcode` (the streamer's) is byte-identical to
    /// `ref.gcode` (written by `vdpg plan`), which must be a real file.
    pub(crate) fn assert_streamed_equals_reference(&self) {
        let want = std::fs::read_to_string(self.dir.join("ref.gcode")).unwrap();
        let got = std::fs::read_to_string(self.dir.join("out.gcode")).unwrap();
        assert!(want.lines().count() > 100, "reference G-code is too short");
        assert!(
            got == want,
            "streamed G-code differs from plan's\n{}",
            self.logs()
        );
    }

    pub(crate) fn pid(&self, name: &str) -> u32 {
        self.children
            .iter()
            .find(|(n, _)| n == name)
            .unwrap()
            .1
            .id()
    }

    /// A child's stderr, for assertion messages.
    pub(crate) fn log(&self, name: &str) -> String {
        let read = |ext| std::fs::read_to_string(self.dir.join(format!("{name}.{ext}")));
        format!(
            "--- {name} stdout\n{}\n--- {name} stderr\n{}",
            read("out").unwrap_or_default(),
            read("err").unwrap_or_default()
        )
    }

    pub(crate) fn logs(&self) -> String {
        self.children
            .iter()
            .map(|(n, _)| self.log(n))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        remove_ipc_files(&self.prefix);
    }
}

pub(crate) fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .args([&format!("-{sig}"), &pid.to_string()])
        .status();
}

/// The prefix's shared-memory files (the transport's own listing).
pub(crate) fn ipc_files(prefix: &str) -> Vec<PathBuf> {
    vdpg_ipc::transport::files_of_prefix(prefix)
}

fn remove_ipc_files(prefix: &str) {
    for f in ipc_files(prefix) {
        let _ = std::fs::remove_file(f);
    }
}

/// The MBB field with every value rounded to `f32` (what the wire carries),
/// written with exact decimal forms, so that `vdpg plan --field` and the
/// daemon plan bit-identical fields.
pub(crate) fn write_wire_exact_mbb(path: &Path) {
    let f = vdpg::cases::mbb(0.5).expect("mbb");
    let g = f.grid();
    let [nx, ny, nz] = g.dims();
    let q = |v: f64| f64::from(v as f32);
    let dens: Vec<String> = f
        .densities()
        .iter()
        .map(|&d| format!("{:?}", q(d)))
        .collect();
    let ors: Vec<String> = f
        .orientations()
        .iter()
        .map(|o| format!("[{:?},{:?},{:?}]", q(o.x), q(o.y), q(o.z)))
        .collect();
    let o = g.origin();
    let text = format!(
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":{:?},"origin":[{:?},{:?},{:?}],"densities":[{}],"orientations":[{}]}}"#,
        g.element_size(),
        o.x,
        o.y,
        o.z,
        dens.join(","),
        ors.join(",")
    );
    std::fs::write(path, text).expect("write field");
}

/// The whole loop: a daemon, a streamer that waits for the first commit,
/// a producer that exits once the daemon acknowledged. The streamer's
/// G-code equals `vdpg plan --gcode` of the same field byte for byte; then
/// SIGTERM stops the daemon cleanly and leaves none of the prefix's files.
#[test]
fn streamed_gcode_equals_plan_gcode_and_sigterm_cleans_up() {
    let mut p = Pipeline::new("gc");
    let field = p.dir.join("field.json");
    write_wire_exact_mbb(&field);
    let reference = vdpg(
        &p.dir,
        &[
            "plan",
            "--field",
            "field.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));

    p.spawn("serve", &["serve"]);
    p.spawn("stream", &["stream", "-o", "out.gcode", "--once"]);
    let published = p.run(
        "publish",
        &["publish", "--field", "field.json", "--block-elements", "64"],
    );
    assert!(published.success(), "{}", p.logs());
    let streamed = p.wait("stream");
    assert!(streamed.success(), "{}", p.logs());
    crate::gcode_safety::assert_safe_default(&p.dir.join("out.gcode"));
    p.assert_streamed_equals_reference();

    // A status query sees the plan.
    let s = status_json(&mut p, "status");
    assert_eq!(s["accepted_generation"], 1, "{s}");
    assert_eq!(s["plan_generation"], 1, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");

    signal(p.pid("serve"), "TERM");
    let served = p.wait("serve");
    assert!(served.success(), "daemon exit after SIGTERM\n{}", p.logs());
    // iceoryx2 keeps one persistent node counter per prefix
    // (`…node.<version>.global_mgmt`, never owned by a node); everything
    // else must be gone.
    let left: Vec<_> = ipc_files(&p.prefix)
        .into_iter()
        .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// A producer inside the test process, speaking the wire protocol directly
/// so it can send malformed blocks.
pub(crate) struct RawProducer {
    // Kept alive with the ports.
    _ep: vdpg_ipc::transport::Endpoint,
    listener: vdpg_ipc::transport::Listener,
    status: vdpg_ipc::transport::StatusSubscriber,
    _control: vdpg_ipc::transport::ControlPublisher,
    daemon: vdpg_ipc::transport::Notifier,
    blocks: vdpg_ipc::transport::BlockPublisher,
}

impl RawProducer {
    pub(crate) fn connect(prefix: &str) -> (Self, vdpg_ipc::wire::StatusMessage) {
        use vdpg_ipc::transport::*;
        let ep = Endpoint::open(prefix, "test-producer").expect("endpoint");
        let listener = ep.client_listener().unwrap();
        let status = ep.status_subscriber().unwrap();
        let control = ep.control_publisher().unwrap();
        let daemon = ep.daemon_notifier().unwrap();
        let blocks = ep.block_publisher(64).unwrap();
        let ready = {
            let ports = ClientPorts {
                endpoint: &ep,
                control: &control,
                daemon: &daemon,
                status: &status,
                listener: &listener,
            };
            request_ready(
                &ports,
                vdpg_ipc::wire::CONTROL_HELLO,
                fresh_nonce(),
                Duration::from_secs(30),
                &mut |_| {},
            )
            .expect("daemon ready")
        };
        let _ = blocks.update_connections();
        let me = Self {
            _ep: ep,
            listener,
            status,
            _control: control,
            daemon,
            blocks,
        };
        (me, ready)
    }

    /// Sends one block; `Err` when the daemon's buffer stayed full for the
    /// backpressure timeout (the block was not delivered).
    pub(crate) fn try_send(
        &self,
        h: vdpg_ipc::wire::FieldBlockHeader,
        cells: &[vdpg_ipc::wire::Cell],
    ) -> Result<usize, vdpg_ipc::transport::TransportError> {
        let n = vdpg_ipc::transport::send_slice(&self.blocks, "field", h, cells)?;
        vdpg_ipc::transport::notify(&self.daemon);
        Ok(n)
    }

    pub(crate) fn send(&self, h: vdpg_ipc::wire::FieldBlockHeader, cells: &[vdpg_ipc::wire::Cell]) {
        let n = vdpg_ipc::transport::send_slice(&self.blocks, "field", h, cells).expect("send");
        assert_eq!(n, 1, "block not delivered to the daemon");
        vdpg_ipc::transport::notify(&self.daemon);
    }

    /// The next status message satisfying `want` (panics after 30 s: the
    /// watchdog of an in-process wait).
    pub(crate) fn status_until(
        &self,
        want: impl Fn(&vdpg_ipc::wire::StatusMessage) -> bool,
    ) -> vdpg_ipc::wire::StatusMessage {
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(30) {
            vdpg_ipc::transport::wait(&self.listener, Duration::from_millis(100));
            while let Ok(Some(s)) = self.status.receive() {
                if want(s.payload()) {
                    return *s.payload();
                }
            }
        }
        panic!("no matching status message");
    }
}

/// Malformed blocks (wrong length, outside the grid, NaN, wrong version,
/// zero orientation in a solid element) are each rejected with a reason
/// while the daemon keeps running; the following good generation is
/// planned; a streamer started after the plan still gets all of it, equal
/// to `vdpg plan --gcode`.
#[test]
fn malformed_blocks_are_rejected_and_a_late_streamer_gets_the_whole_plan() {
    use vdpg_ipc::wire::*;
    let mut p = Pipeline::new("bad");
    let (nx, ny, nz) = (10u32, 4u32, 2u32);
    std::fs::write(
        p.dir.join("field.json"),
        crate::util::block_json(nx as usize, ny as usize, nz as usize, 4.0, None),
    )
    .unwrap();
    let reference = vdpg(
        &p.dir,
        &[
            "plan",
            "--field",
            "field.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));

    p.spawn("serve", &["serve"]);
    let (producer, ready) = RawProducer::connect(&p.prefix);
    assert_eq!(ready.rejected_count, 0);

    // Two blocks: z = 0 and z = 1 planes.
    let good = |index: u32| FieldBlockHeader {
        protocol_version: PROTOCOL_VERSION,
        flags: if index == 1 {
            FLAG_END_OF_GENERATION
        } else {
            0
        },
        field_id: 7,
        generation: 1,
        grid_dims: [nx, ny, nz],
        block_index: index,
        element_size: 4.0,
        origin: [0.0; 3],
        block_origin: [0, 0, index],
        block_dims: [nx, ny, 1],
        block_count: 2,
        reserved: 0,
    };
    let plane = (nx * ny) as usize;
    let cell = Cell {
        density: 1.0,
        orientation: [1.0, 0.0, 0.0],
    };
    let cells = vec![cell; plane];

    let mut nan = cells.clone();
    nan[3].orientation[1] = f32::NAN;
    let mut zero = cells.clone();
    zero[5].orientation = [0.0; 3];
    let cases: Vec<(&str, FieldBlockHeader, Vec<Cell>, &str)> = vec![
        ("wrong length", good(0), cells[1..].to_vec(), "payload has"),
        (
            "outside the grid",
            FieldBlockHeader {
                block_origin: [1, 0, 0],
                ..good(0)
            },
            cells.clone(),
            "leaves the grid",
        ),
        ("NaN", good(0), nan, "cell 3"),
        (
            "wrong version",
            FieldBlockHeader {
                protocol_version: 1,
                ..good(0)
            },
            cells.clone(),
            "protocol version 1",
        ),
    ];
    for (k, (what, h, c, reason)) in cases.iter().enumerate() {
        producer.send(*h, c);
        let s = producer.status_until(|s| s.rejected_count == k as u64 + 1);
        assert_eq!(s.kind, STATUS_REJECTED, "{what}");
        assert!(
            s.message_text().contains(reason),
            "{what}: {:?}",
            s.message_text()
        );
        assert_eq!(s.plan_generation, 0, "{what}");
    }
    // A generation that is valid block by block but has a solid element
    // without a direction is rejected as a whole.
    producer.send(good(0), &zero);
    producer.send(good(1), &cells);
    let s = producer.status_until(|s| s.rejected_count == 5);
    assert!(s.message_text().contains("zero"), "{:?}", s.message_text());
    assert_eq!(s.accepted_generation, 0);

    // The good generation (2) is planned.
    let good2 = |i| FieldBlockHeader {
        generation: 2,
        ..good(i)
    };
    producer.send(good2(1), &cells);
    producer.send(good2(0), &cells);
    let s = producer.status_until(|s| s.kind == STATUS_PLANNED);
    assert_eq!((s.accepted_field_id, s.accepted_generation), (7, 2));
    assert_eq!(s.plan_generation, 1);
    assert!(s.path_count > 0);

    // A streamer started now (after the plan) mirrors the whole of it.
    assert!(
        p.run("stream", &["stream", "-o", "late.gcode", "--once"])
            .success(),
        "{}",
        p.logs()
    );
    let want = std::fs::read_to_string(p.dir.join("ref.gcode")).unwrap();
    let got = std::fs::read_to_string(p.dir.join("late.gcode")).unwrap();
    crate::gcode_safety::assert_safe_default(&p.dir.join("late.gcode"));
    assert!(got == want, "late streamer's G-code differs\n{}", p.logs());

    let j = status_json(&mut p, "status");
    assert_eq!(j["rejected_count"], 5, "{j}");
    assert_eq!(j["accepted_generation"], 2, "{j}");
    let log = p.log("serve");
    assert!(log.contains("block rejected"), "{log}");
    drop(producer);
}

/// Polls `ready` every 100 ms until it holds; panics (with the logs) after
/// `limit`, so a wait that never ends fails instead of hanging.
pub(crate) fn wait_until(
    p: &Pipeline,
    what: &str,
    limit: Duration,
    mut ready: impl FnMut() -> bool,
) {
    let start = Instant::now();
    while !ready() {
        assert!(
            start.elapsed() < limit,
            "gave up after {limit:?} waiting for {what}\n{}",
            p.logs()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `vdpg status --json` run as the child `name`.
/// Waits (30 s at most) until a streamer is attached: its first resync
/// answer is a reset, after which `vdpg status` shows a sequence number.
pub(crate) fn wait_until_streamer_attached(p: &mut Pipeline) {
    let start = Instant::now();
    let mut k = 0;
    while status_json(p, &format!("attach{k}"))["last_sequence"] == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "streamer never attached\n{}",
            p.logs()
        );
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
}

pub(crate) fn status_json(p: &mut Pipeline, name: &str) -> serde_json::Value {
    // The daemon may stall up to the backpressure timeout (5 s) on a
    // stopped streamer, on top of planning: wait longer than that.
    assert!(
        p.run(name, &["status", "--json", "--timeout", "30"])
            .success(),
        "{}",
        p.logs()
    );
    let out = std::fs::read_to_string(p.dir.join(format!("{name}.out"))).unwrap();
    serde_json::from_str(&out).expect("status JSON")
}

/// Fault cases of streamers (the regression of issue 5's stuck streamer).
/// A streamer stopped (SIGSTOP) while the plan is published fills its
/// buffer: the daemon waits for it once (the backpressure timeout), then
/// skips it and finishes the plan. Resumed, the streamer has a contiguous
/// prefix of the burst and nothing later; the daemon's heartbeat tells it
/// the stream went further, so it resyncs and writes the complete G-code.
/// A streamer killed with SIGKILL and restarted also writes the complete
/// G-code, and the daemon keeps serving.
#[test]
fn stuck_and_killed_streamers_recover_the_complete_gcode() {
    let mut p = Pipeline::new("kill");
    write_wire_exact_mbb(&p.dir.join("field.json"));
    let reference = vdpg(
        &p.dir,
        &[
            "plan",
            "--field",
            "field.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));
    let want = std::fs::read_to_string(p.dir.join("ref.gcode")).unwrap();
    p.spawn("serve", &["serve"]);
    p.spawn("stuck", &["stream", "-o", "stuck.gcode"]);
    wait_until_streamer_attached(&mut p);
    signal(p.pid("stuck"), "STOP");
    let mut k = 0;
    assert!(
        p.run("publish", &["publish", "--field", "field.json"])
            .success(),
        "{}",
        p.logs()
    );
    // The daemon finishes the plan despite the stopped streamer.
    let start = Instant::now();
    loop {
        k += 1;
        if status_json(&mut p, &format!("s{k}"))["plan_generation"] == 1 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no plan\n{}",
            p.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    signal(p.pid("stuck"), "CONT");
    let stuck = p.dir.join("stuck.gcode");
    wait_until(
        &p,
        "the resumed streamer's complete G-code",
        Duration::from_secs(30),
        || std::fs::read_to_string(&stuck).ok().as_deref() == Some(want.as_str()),
    );
    // The heartbeat is what revealed the gap: nothing after the prefix
    // arrived on the segment service itself.
    assert!(
        p.log("stuck").contains("sequence gap at the tail"),
        "{}",
        p.logs()
    );
    assert!(p.log("serve").contains("not delivered"), "{}", p.logs());

    // Killed and restarted.
    signal(p.pid("stuck"), "KILL");
    p.wait("stuck");
    let streamed = p.run(
        "again",
        &["stream", "-o", "again.gcode", "--once", "--timeout", "30"],
    );
    assert!(streamed.success(), "{}", p.logs());
    let got = std::fs::read_to_string(p.dir.join("again.gcode")).unwrap();
    crate::gcode_safety::assert_safe_default(&p.dir.join("again.gcode"));
    assert!(
        got == want,
        "restarted streamer's G-code differs\n{}",
        p.logs()
    );
    assert!(p.run("last", &["status"]).success(), "{}", p.logs());
}

/// A daemon killed with SIGKILL after planning leaves its shared memory
/// behind; restarted with the same checkpoint file it cleans the dead
/// node's files, plans the saved generation again, and a streamer started
/// then writes the complete G-code, equal to `vdpg plan`'s; so does a
/// streamer that ran through the restart (it sees the new daemon id and
/// resyncs). A producer continues with the next generation; SIGTERM leaves
/// no files.
#[test]
fn killed_daemon_restarts_from_its_checkpoint() {
    let mut p = Pipeline::new("restart");
    // A small part (plans in milliseconds; every value exact in f32).
    std::fs::write(
        p.dir.join("field.json"),
        crate::util::block_json(24, 8, 4, 2.0, None),
    )
    .unwrap();
    let reference = vdpg(
        &p.dir,
        &[
            "plan",
            "--field",
            "field.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));
    let want = std::fs::read_to_string(p.dir.join("ref.gcode")).unwrap();
    p.spawn("serve", &["serve", "--checkpoint", "state/daemon.ckpt"]);
    // A streamer that lives through the restart.
    p.spawn("live", &["stream", "-o", "live.gcode"]);
    assert!(
        p.run(
            "publish",
            &["publish", "--field", "field.json", "--timeout", "30"]
        )
        .success(),
        "{}",
        p.logs()
    );
    let live = p.dir.join("live.gcode");
    wait_until(
        &p,
        "the live streamer's G-code",
        Duration::from_secs(30),
        || std::fs::read_to_string(&live).ok().as_deref() == Some(want.as_str()),
    );
    let mut k = 0;
    let start = Instant::now();
    while status_json(&mut p, &format!("s{k}"))["plan_generation"] != 1 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no plan\n{}",
            p.logs()
        );
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(p.dir.join("state/daemon.ckpt").is_file());

    signal(p.pid("serve"), "KILL");
    p.wait("serve");
    let stale: Vec<PathBuf> = ipc_files(&p.prefix)
        .into_iter()
        .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert!(!stale.is_empty(), "SIGKILL left no files to clean up");

    std::fs::remove_file(&live).unwrap();
    p.spawn("serve2", &["serve", "--checkpoint", "state/daemon.ckpt"]);
    let streamed = p.run(
        "stream",
        &[
            "stream",
            "-o",
            "restarted.gcode",
            "--once",
            "--timeout",
            "30",
        ],
    );
    assert!(streamed.success(), "{}", p.logs());
    let got = std::fs::read_to_string(p.dir.join("restarted.gcode")).unwrap();
    crate::gcode_safety::assert_safe_default(&p.dir.join("restarted.gcode"));
    assert!(
        got == want,
        "G-code after the restart differs\n{}",
        p.logs()
    );
    assert!(
        p.log("serve2").contains("restored field 1 generation 1"),
        "{}",
        p.logs()
    );
    // The streamer that lived through it noticed the new daemon, resynced
    // and wrote the restored plan again.
    wait_until(
        &p,
        "the live streamer's G-code after the restart",
        Duration::from_secs(30),
        || std::fs::read_to_string(&live).ok().as_deref() == Some(want.as_str()),
    );
    assert!(p.log("live").contains("another daemon"), "{}", p.logs());
    // The files the dead daemon's node owned go (its services' files may
    // be reused by the new daemon under the same names) while the new
    // daemon runs.
    let dead_node: Vec<&PathBuf> = stale
        .iter()
        .filter(|f| f.to_string_lossy().contains("/nodes/"))
        .collect();
    assert!(!dead_node.is_empty(), "{stale:?}");
    let s = status_json(&mut p, "after");
    assert_eq!(s["accepted_generation"], 1, "{s}");
    assert_eq!(s["plan_generation"], 1, "{s}");
    // The producer continues where the dead daemon stopped.
    assert!(
        p.run(
            "publish2",
            &["publish", "--field", "field.json", "--timeout", "30"]
        )
        .success(),
        "{}",
        p.logs()
    );
    assert!(
        p.log("publish2").contains("generation 2: accepted"),
        "{}",
        p.logs()
    );

    signal(p.pid("live"), "TERM");
    assert!(p.wait("live").success(), "{}", p.logs());
    // Gone while the new daemon still runs. (Seen here: removed by the
    // time the second producer ran; in one run where only the new daemon
    // and the live streamer ran, they were still there 15 s after the
    // restart, so the check waits for the later point.)
    wait_until(&p, "dead-node cleanup", Duration::from_secs(15), || {
        dead_node.iter().all(|f| !f.exists())
    });
    signal(p.pid("serve2"), "TERM");
    assert!(p.wait("serve2").success(), "{}", p.logs());
    let left: Vec<_> = ipc_files(&p.prefix)
        .into_iter()
        .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// `vdpg publish` of a numbered series: three files are three successive
/// generations; the third is on the second's grid and differs in one
/// element, so only the block holding it is sent (a delta on top of the
/// daemon's field). The command exits after the last acknowledgement, and
/// the streamer's last G-code equals `vdpg plan` of the last file.
#[test]
fn a_numbered_series_is_published_as_generations_with_deltas() {
    use crate::util::block_json;
    let mut p = Pipeline::new("series");
    let series = p.dir.join("series");
    std::fs::create_dir_all(&series).unwrap();
    let files = [
        block_json(12, 4, 2, 4.0, None),
        block_json(10, 4, 2, 4.0, None),
        block_json(10, 4, 2, 4.0, Some((13, "[0.0,1.0,0.0]"))),
    ];
    for (k, f) in files.iter().enumerate() {
        std::fs::write(series.join(format!("field-{:04}.json", k + 1)), f).unwrap();
    }
    let reference = vdpg(
        &p.dir,
        &[
            "plan",
            "--field",
            "series/field-0003.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));
    let want = std::fs::read_to_string(p.dir.join("ref.gcode")).unwrap();

    p.spawn("serve", &["serve"]);
    p.spawn("stream", &["stream", "-o", "out.gcode"]);
    let published = p.run(
        "publish",
        &[
            "publish",
            "--field",
            "series/field-{:04}.json",
            "--block-elements",
            "16",
            "--final",
        ],
    );
    assert!(published.success(), "{}", p.logs());
    let said = std::fs::read_to_string(p.dir.join("publish.out")).unwrap();
    let lines: Vec<&str> = said.lines().collect();
    assert_eq!(lines.len(), 3, "{said}");
    assert!(
        lines[0].contains("generation 1: accepted") && lines[0].contains("8 of 8 blocks"),
        "{said}"
    );
    assert!(
        lines[1].contains("generation 2: accepted") && lines[1].contains("8 of 8 blocks"),
        "{said}"
    );
    assert!(
        lines[2].contains("generation 3: accepted") && lines[2].contains("1 of 8 blocks"),
        "{said}"
    );
    let out = p.dir.join("out.gcode");
    wait_until(
        &p,
        "the last generation's G-code",
        Duration::from_secs(30),
        || std::fs::read_to_string(&out).ok().as_deref() == Some(want.as_str()),
    );
    let s = status_json(&mut p, "status");
    assert_eq!(s["accepted_generation"], 3, "{s}");
    assert_eq!(s["plan_generation"], 3, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");
}

/// `vdpg optimize --publish`: the built-in optimiser as the producer. Every
/// 20th iteration and the final field go to the daemon as generations of
/// one field id; the streamer's G-code of the final generation equals
/// `vdpg plan` of the final field the optimiser wrote (`-o`, rounded to
/// what the wire carries).
#[test]
fn the_optimiser_publishes_its_iterations_and_the_final_field() {
    let mut p = Pipeline::new("opt");
    p.spawn("serve", &["serve"]);
    p.spawn("stream", &["stream", "-o", "out.gcode"]);
    let optimized = p.run(
        "optimize",
        &[
            "optimize",
            "--case",
            "mbb",
            "--max-iter",
            "60",
            "--publish",
            "--every",
            "20",
            "--block-elements",
            "64",
            "-o",
            "final.json",
        ],
    );
    assert!(optimized.success(), "{}", p.logs());
    let said = std::fs::read_to_string(p.dir.join("optimize.out")).unwrap();
    let published: Vec<&str> = said
        .lines()
        .filter(|l| l.contains("accepted by the daemon"))
        .collect();
    // Iterations 20 and 40, then the final field (iteration 60 is the last:
    // only the final field after it is sent).
    assert_eq!(published.len(), 3, "{said}");
    assert!(
        published[0].contains("generation 1: accepted") && published[0].contains("iteration 20"),
        "{said}"
    );
    assert!(
        published[1].contains("generation 2: accepted") && published[1].contains("iteration 40"),
        "{said}"
    );
    assert!(
        published[2].contains("generation 3 (final): accepted"),
        "{said}"
    );

    let reference = vdpg(
        &p.dir,
        &[
            "plan",
            "--field",
            "final.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));
    let want = std::fs::read_to_string(p.dir.join("ref.gcode")).unwrap();
    assert!(want.lines().count() > 100, "reference G-code is too short");
    let out = p.dir.join("out.gcode");
    wait_until(
        &p,
        "the final generation's G-code",
        Duration::from_secs(30),
        || std::fs::read_to_string(&out).ok().as_deref() == Some(want.as_str()),
    );
    let s = status_json(&mut p, "status");
    assert_eq!(s["accepted_generation"], 3, "{s}");
    assert_eq!(s["plan_generation"], 3, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");
}

/// Without a daemon `vdpg optimize --publish` fails after its timeout,
/// before optimising.
#[test]
fn the_optimiser_without_a_daemon_fails_clearly() {
    let mut p = Pipeline::new("optnod");
    let status = p.run(
        "optimize",
        &["optimize", "--publish", "--timeout", "1", "-q"],
    );
    assert!(!status.success(), "{}", p.logs());
    let err = std::fs::read_to_string(p.dir.join("optimize.err")).unwrap();
    assert!(err.contains("no daemon"), "{err}");
}

/// `vdpg demo`: producer, daemon and streamer as separate processes; it
/// writes the field, the G-code (equal to `vdpg plan` of that field) and a
/// preview SVG, stops the daemon with SIGTERM and leaves no shared memory.
#[test]
fn demo_runs_the_whole_pipeline_and_cleans_up() {
    let p = Pipeline::new("demo");
    let out = Command::new(env!("CARGO_BIN_EXE_vdpg"))
        .args(["demo", "--out", "demo-out", "--prefix", &p.prefix])
        .args(["--timeout", "50"])
        .current_dir(&p.dir)
        .output()
        .expect("spawn vdpg demo");
    assert!(out.status.success(), "{}", text(&out));
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("no shared-memory files left"), "{said}");
    let d = p.dir.join("demo-out");
    let svg = std::fs::read_to_string(d.join("preview.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") || svg.starts_with("<?xml"),
        "not an SVG"
    );
    assert!(svg.contains("paths"), "no title in the preview");
    let reference = vdpg(
        &d,
        &[
            "plan",
            "--field",
            "field.json",
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(reference.status.success(), "{}", text(&reference));
    let want = std::fs::read_to_string(d.join("ref.gcode")).unwrap();
    let got = std::fs::read_to_string(d.join("mbb.gcode")).unwrap();
    assert!(got == want, "the demo's G-code differs from vdpg plan's");
    assert!(
        ipc_files(&p.prefix).is_empty(),
        "{:?}",
        ipc_files(&p.prefix)
    );
}

/// `vdpg demo` stopped with SIGTERM while its pipeline runs: it stops its
/// processes cleanly (SIGTERM to each), fails with "interrupted", and no
/// shared memory of its prefix is left.
#[test]
fn demo_stopped_by_sigterm_stops_its_processes_and_cleans_up() {
    let mut p = Pipeline::new("demoterm");
    // The MBB plan takes seconds: time enough to stop the demo mid-way.
    p.spawn("demo", &["demo", "--out", "demo-out", "--timeout", "50"]);
    let out = p.dir.join("demo.out");
    wait_until(
        &p,
        "the demo's producer step",
        Duration::from_secs(30),
        || std::fs::read_to_string(&out).is_ok_and(|t| t.contains("[3/6")),
    );
    signal(p.pid("demo"), "TERM");
    let status = p.wait("demo");
    let log = p.log("demo");
    if status.success() && log.contains("[6/6") {
        // The demo finished before the signal arrived: nothing to check.
        return;
    }
    assert!(!status.success(), "{log}");
    assert!(log.contains("interrupted"), "{log}");
    let left = ipc_files(&p.prefix);
    assert!(left.is_empty(), "files left behind: {left:?}\n{log}");
    let serve = std::fs::read_to_string(p.dir.join("demo-out/logs/serve.err")).unwrap_or_default();
    assert!(!serve.contains("panicked"), "{serve}");
}

/// A corrupt checkpoint file does not stop the daemon: it reports the
/// reason (stderr and status), starts without a field, and then plans what
/// a producer sends — and checkpoints it, so the file is good again.
#[test]
fn a_corrupt_checkpoint_is_reported_and_the_daemon_serves_on() {
    let mut p = Pipeline::new("badckpt");
    std::fs::write(
        p.dir.join("field.json"),
        crate::util::block_json(10, 4, 2, 4.0, None),
    )
    .unwrap();
    std::fs::write(p.dir.join("daemon.ckpt"), b"VDPGCKPT but not really").unwrap();
    p.spawn("serve", &["serve", "--checkpoint", "daemon.ckpt"]);
    let s = status_json(&mut p, "s0");
    assert_eq!(s["plan_generation"], 0, "{s}");
    let e = s["last_error"].as_str().unwrap_or_default().to_owned();
    assert!(e.contains("checkpoint") && e.contains("ignored"), "{s}");
    assert!(
        p.run(
            "publish",
            &["publish", "--field", "field.json", "--timeout", "30"]
        )
        .success(),
        "{}",
        p.logs()
    );
    let bytes = std::fs::read(p.dir.join("daemon.ckpt")).unwrap();
    assert!(bytes.len() > 88 + 16 * 80, "checkpoint not rewritten");
    assert!(p.log("serve").contains("ignored"), "{}", p.logs());
}
