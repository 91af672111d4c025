//! The pipeline rig: the real `vdpg serve`, `vdpg stream`, `vdpg publish`
//! and `vdpg status` as processes of one test, on a service prefix of
//! their own, and the in-process peers ([`RawProducer`],
//! [`SegmentWatcher`]) that speak the wire protocol directly.
//!
//! Every rig has its own prefix derived from the test's name (so tests in
//! parallel never see each other), its children under the watchdog of
//! [`Procs`], and removes the prefix's shared-memory files however the
//! test ends.

use super::fixtures::write_wire_exact_mbb;
use super::gcode::plan_reference;
use super::proc::Procs;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, ExitStatus};
use std::time::{Duration, Instant};
use vdpg::Vec3;
use vdpg_ipc::transport::{self, Endpoint, Listener, SegmentSubscriber, UpdateConnections};
use vdpg_ipc::wire::{
    Cell, ControlMessage, FieldBlockHeader, StatusMessage, CONTROL_RESYNC, OP_GENERATION_COMPLETE,
    OP_PATH_ADDED, OP_PATH_REMOVED, OP_RESET, PROTOCOL_VERSION,
};

/// How long a rig waits for a daemon's answer before failing the test.
pub const ANSWER: Duration = Duration::from_secs(30);

/// The iceoryx2 service prefix of one test (`t`, this process's id, the
/// initials of the test's last name segment and a hash of the whole name:
/// unique per test and per run, at most 20 of the 24 characters a prefix
/// may have). Its files are removed on creation and on drop.
pub struct IpcPrefix(String);

impl IpcPrefix {
    /// The prefix of the test (or part of a test) `name`.
    pub fn for_test(name: &str) -> Self {
        let last = name.rsplit("::").next().unwrap_or(name);
        let initials: String = last
            .split(['_', '-', '/'])
            .filter_map(|w| w.chars().next())
            .filter(char::is_ascii_alphanumeric)
            .take(8)
            .collect();
        // FNV-1a: a stable hash (std's is randomly seeded per process).
        let hash = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        });
        let p = Self(format!(
            "t{}{initials}{:06x}",
            std::process::id() % 100_000,
            hash & 0xff_ffff
        ));
        p.remove_files();
        p
    }

    /// The prefix as `--prefix` takes it.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The prefix's shared-memory files (the transport's own listing).
    pub fn files(&self) -> Vec<PathBuf> {
        transport::files_of_prefix(&self.0)
    }

    /// The files a clean stop must not leave: all but iceoryx2's persistent
    /// node counter (`…node.<version>.global_mgmt`, never owned by a node).
    pub fn files_left(&self) -> Vec<PathBuf> {
        self.files()
            .into_iter()
            .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
            .collect()
    }

    fn remove_files(&self) {
        for f in self.files() {
            let _ = std::fs::remove_file(f);
        }
    }
}

impl Drop for IpcPrefix {
    fn drop(&mut self) {
        self.remove_files();
    }
}

/// The processes of one pipeline test in its scratch folder ([`Procs`],
/// which this derefs to), on its own [`IpcPrefix`].
pub struct Pipeline {
    /// The test's scratch folder, where the children run.
    pub dir: PathBuf,
    // Declared before the prefix: the children die before its files go.
    procs: Procs,
    prefix: IpcPrefix,
    /// Further prefixes of the test ([`Pipeline::add_prefix`]).
    // Only the bridge tests (feature `bridge`) use the further prefixes.
    #[cfg_attr(not(feature = "bridge"), allow(dead_code))]
    others: Vec<IpcPrefix>,
    /// The test's name, for the further prefixes.
    #[cfg_attr(not(feature = "bridge"), allow(dead_code))]
    name: String,
    /// Children spawned for status queries (their names must be unique).
    queries: usize,
}

impl Pipeline {
    /// A rig for the test (or part of a test) `name`, usually
    /// `test_name!()`: its scratch folder and prefix are named after it.
    pub fn new(name: &str) -> Self {
        let dir = super::scratch_dir(name);
        Self {
            procs: Procs::new(dir.clone(), "the pipeline"),
            dir,
            prefix: IpcPrefix::for_test(name),
            others: Vec::new(),
            name: name.to_owned(),
            queries: 0,
        }
    }

    #[cfg_attr(not(feature = "bridge"), allow(dead_code))]
    /// A further prefix of this test, standing in for another host (its
    /// files removed now and when the rig drops), as `--prefix` takes it.
    pub fn add_prefix(&mut self, tag: &str) -> String {
        let p = IpcPrefix::for_test(&format!("{}/{tag}", self.name));
        let s = p.as_str().to_owned();
        assert!(
            s != self.prefix() && self.others.iter().all(|o| o.as_str() != s),
            "prefix {s} taken"
        );
        self.others.push(p);
        s
    }

    #[cfg_attr(not(feature = "bridge"), allow(dead_code))]
    /// Starts `vdpg ARGS --prefix PREFIX` as the child `name`.
    pub fn spawn_on(&mut self, prefix: &str, name: &str, args: &[&str]) {
        let mut cmd = super::proc::vdpg_command();
        cmd.args(args).args(["--prefix", prefix]);
        self.procs.spawn(name, cmd);
    }

    #[cfg_attr(not(feature = "bridge"), allow(dead_code))]
    /// Runs `vdpg ARGS --prefix PREFIX` to completion as the child `name`.
    pub fn run_on(&mut self, prefix: &str, name: &str, args: &[&str]) -> ExitStatus {
        self.spawn_on(prefix, name, args);
        self.procs.wait(name)
    }

    /// The service prefix.
    pub fn prefix(&self) -> &str {
        self.prefix.as_str()
    }

    /// The prefix's shared-memory files.
    pub fn ipc_files(&self) -> Vec<PathBuf> {
        self.prefix.files()
    }

    /// The prefix's files a clean stop must not leave (see
    /// [`IpcPrefix::files_left`]).
    pub fn files_left(&self) -> Vec<PathBuf> {
        self.prefix.files_left()
    }

    /// Starts `vdpg ARGS --prefix P` as the child `name`.
    pub fn spawn(&mut self, name: &str, args: &[&str]) {
        let mut cmd = super::proc::vdpg_command();
        cmd.args(args).args(["--prefix", self.prefix.as_str()]);
        self.procs.spawn(name, cmd);
    }

    /// Starts `cmd` (another program) in the folder as the child `name`.
    pub fn spawn_command(&mut self, name: &str, cmd: Command) {
        self.procs.spawn(name, cmd);
    }

    /// Runs `vdpg ARGS --prefix P` to completion as the child `name`.
    pub fn run(&mut self, name: &str, args: &[&str]) -> ExitStatus {
        self.spawn(name, args);
        self.procs.wait(name)
    }

    /// `vdpg plan --gcode ref.gcode` of `field` (a file in the folder),
    /// planned in one process: the G-code the pipeline must stream.
    pub fn reference_gcode(&self, field: &str) -> String {
        plan_reference(&self.dir, field)
    }

    /// The loop most tests check, up to the producer: writes the MBB
    /// field as the wire carries it to `field.json` and `vdpg plan`'s
    /// G-code of it to `ref.gcode`, then starts the daemon (`serve`) and a
    /// streamer (`stream`) that writes `out.gcode` at the first commit and
    /// exits. Returns the field file's path.
    pub fn start_wire_exact_mbb_loop(&mut self) -> PathBuf {
        let field = self.dir.join("field.json");
        write_wire_exact_mbb(&field);
        self.reference_gcode("field.json");
        self.spawn("serve", &["serve"]);
        self.spawn("stream", &["stream", "-o", "out.gcode", "--once"]);
        field
    }

    /// Asserts that `out.gcode` (the streamer's) is byte-identical to
    /// `ref.gcode` (written by `vdpg plan`), which must be a real file.
    pub fn assert_streamed_equals_reference(&self) {
        let want = std::fs::read_to_string(self.dir.join("ref.gcode")).unwrap();
        let got = std::fs::read_to_string(self.dir.join("out.gcode")).unwrap();
        assert!(want.lines().count() > 100, "reference G-code is too short");
        assert!(
            got == want,
            "streamed G-code differs from plan's\n{}",
            self.logs()
        );
    }

    /// Polls `ready` every 100 ms until it holds; panics (with the logs)
    /// after `limit`.
    pub fn wait_until(&self, what: &str, limit: Duration, ready: impl FnMut() -> bool) {
        self.procs
            .wait_until(what, limit, Duration::from_millis(100), ready);
    }

    /// Waits (at most `limit`) until `file` in the folder holds exactly
    /// `want` (a streamer writes its G-code on its own time).
    pub fn wait_for_text(&self, what: &str, file: &str, want: &str, limit: Duration) {
        let path = self.dir.join(file);
        self.wait_until(what, limit, || {
            std::fs::read_to_string(&path).ok().as_deref() == Some(want)
        });
    }

    /// `vdpg status --json` run as the child `name`.
    pub fn status_json(&mut self, name: &str) -> serde_json::Value {
        // The daemon may stall up to the backpressure timeout (5 s) on a
        // stopped streamer, on top of planning: wait longer than that.
        assert!(
            self.run(name, &["status", "--json", "--timeout", "30"])
                .success(),
            "{}",
            self.logs()
        );
        let out = std::fs::read_to_string(self.dir.join(format!("{name}.out"))).unwrap();
        serde_json::from_str(&out).expect("status JSON")
    }

    /// Queries `vdpg status --json` (children `query0`, `query1`, …) every
    /// `every` until `want` holds; panics after [`ANSWER`].
    pub fn status_until(
        &mut self,
        what: &str,
        every: Duration,
        want: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let start = Instant::now();
        loop {
            let name = format!("query{}", self.queries);
            self.queries += 1;
            let s = self.status_json(&name);
            if want(&s) {
                return s;
            }
            assert!(
                start.elapsed() < ANSWER,
                "gave up waiting for {what}: {s}\n{}",
                self.logs()
            );
            std::thread::sleep(every);
        }
    }

    /// Waits until a streamer is attached: its first resync answer is a
    /// reset, after which `vdpg status` shows a sequence number.
    pub fn wait_until_streamer_attached(&mut self) {
        self.status_until("a streamer to attach", Duration::from_millis(100), |s| {
            s["last_sequence"] != 0
        });
    }
}

super::proc::deref_to_procs!(Pipeline);

/// A producer inside the test process, speaking the wire protocol directly
/// so it can send malformed blocks.
pub struct RawProducer {
    // Kept alive with the ports.
    _ep: Endpoint,
    listener: Listener,
    status: transport::StatusSubscriber,
    _control: transport::ControlPublisher,
    daemon: transport::Notifier,
    blocks: transport::BlockPublisher,
}

impl RawProducer {
    /// Opens the ports on `prefix` and does the handshake; returns the
    /// daemon's ready message.
    pub fn connect(prefix: &str) -> (Self, StatusMessage) {
        let ep = Endpoint::open(prefix, "test-producer").expect("endpoint");
        let listener = ep.client_listener().unwrap();
        let status = ep.status_subscriber().unwrap();
        let control = ep.control_publisher().unwrap();
        let daemon = ep.daemon_notifier().unwrap();
        let blocks = ep.block_publisher(64).unwrap();
        let ready = {
            let ports = transport::ClientPorts {
                endpoint: &ep,
                control: &control,
                daemon: &daemon,
                status: &status,
                listener: &listener,
            };
            transport::request_ready(
                &ports,
                vdpg_ipc::wire::CONTROL_HELLO,
                transport::fresh_nonce(),
                ANSWER,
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
    pub fn try_send(
        &self,
        h: FieldBlockHeader,
        cells: &[Cell],
    ) -> Result<usize, transport::TransportError> {
        let n = transport::send_slice(&self.blocks, "field", h, cells)?;
        transport::notify(&self.daemon);
        Ok(n)
    }

    /// Sends one block, which must reach the daemon.
    pub fn send(&self, h: FieldBlockHeader, cells: &[Cell]) {
        let n = self.try_send(h, cells).expect("send");
        assert_eq!(n, 1, "block not delivered to the daemon");
    }

    /// The next status message satisfying `want` (panics after
    /// [`ANSWER`]: the watchdog of an in-process wait).
    pub fn status_until(&self, want: impl Fn(&StatusMessage) -> bool) -> StatusMessage {
        let start = Instant::now();
        while start.elapsed() < ANSWER {
            transport::wait(&self.listener, Duration::from_millis(100));
            while let Ok(Some(s)) = self.status.receive() {
                if want(s.payload()) {
                    return *s.payload();
                }
            }
        }
        panic!("no matching status message");
    }
}

/// A streamer's mirror inside the test: the segment stream applied to a
/// map by wire id, with the messages of each plan generation counted.
pub struct SegmentWatcher {
    // Kept alive with the ports.
    _ep: Endpoint,
    listener: Listener,
    segments: SegmentSubscriber,
    last_sequence: u64,
    paths: BTreeMap<u64, Vec<Vec3>>,
}

/// One committed plan generation as the watcher saw it.
pub struct Commit {
    /// The mirror's paths in wire-id order.
    pub paths: Vec<Vec<Vec3>>,
    /// Paths removed since the previous commit.
    pub removed: usize,
    /// Paths added since the previous commit.
    pub added: usize,
}

impl SegmentWatcher {
    /// Subscribes and resyncs: returns once the daemon's reset arrived.
    pub fn connect(prefix: &str) -> Self {
        let ep = Endpoint::open(prefix, "test-watcher").expect("endpoint");
        let listener = ep.client_listener().unwrap();
        let segments = ep.segment_subscriber().unwrap();
        let control = ep.control_publisher().unwrap();
        let daemon = ep.daemon_notifier().unwrap();
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < ANSWER, "no reset from the daemon");
            let msg = ControlMessage {
                protocol_version: PROTOCOL_VERSION,
                kind: CONTROL_RESYNC,
                nonce: transport::fresh_nonce(),
            };
            let _ = transport::send_copy(&control, "control", msg);
            transport::notify(&daemon);
            transport::wait(&listener, Duration::from_millis(200));
            while let Ok(Some(s)) = segments.receive() {
                if s.user_header().op == OP_RESET {
                    let last_sequence = s.user_header().sequence;
                    return Self {
                        _ep: ep,
                        listener,
                        segments,
                        last_sequence,
                        paths: BTreeMap::new(),
                    };
                }
            }
        }
    }

    /// Applies segment messages until plan generation `generation` is
    /// committed; every message must follow the previous one (no gap). A
    /// snapshot (the answer to a resync, ours or the streamer's) before it
    /// replaces the mirror and restarts the counts.
    pub fn until_commit(&mut self, generation: u64) -> Commit {
        let (mut removed, mut added) = (0, 0);
        let start = Instant::now();
        while start.elapsed() < ANSWER {
            transport::wait(&self.listener, Duration::from_millis(100));
            while let Ok(Some(s)) = self.segments.receive() {
                let h = *s.user_header();
                assert_eq!(h.sequence, self.last_sequence + 1, "sequence gap");
                self.last_sequence = h.sequence;
                match h.op {
                    OP_RESET => {
                        self.paths.clear();
                        (removed, added) = (0, 0);
                    }
                    OP_GENERATION_COMPLETE if h.plan_generation < generation => {
                        // The end of a snapshot of the previous plan.
                        assert_eq!(h.path_id, self.paths.len() as u64, "snapshot count");
                        (removed, added) = (0, 0);
                    }
                    OP_PATH_ADDED => {
                        let pts = s.payload().iter().map(|p| Vec3::new(p.x, p.y, p.z));
                        let old = self.paths.insert(h.path_id, pts.collect());
                        assert!(old.is_none(), "wire id {} added twice", h.path_id);
                        added += 1;
                    }
                    OP_PATH_REMOVED => {
                        assert!(self.paths.remove(&h.path_id).is_some(), "unknown id");
                        removed += 1;
                    }
                    OP_GENERATION_COMPLETE => {
                        assert_eq!(h.plan_generation, generation);
                        assert_eq!(h.path_id, self.paths.len() as u64, "path count");
                        return Commit {
                            paths: self.paths.values().cloned().collect(),
                            removed,
                            added,
                        };
                    }
                    op => panic!("unexpected op {op}"),
                }
            }
        }
        panic!("plan generation {generation} never committed");
    }
}
