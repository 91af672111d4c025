//! The daemon's incremental replanning (issue 6, items 2 and 6): a series
//! of generations that differ in small regions goes to the real
//! `vdpg serve`; a mirror in the test process, fed by the segment stream,
//! must equal after every generation what the library's `PlanState`
//! gives offline with the same fields and options, with the delta's
//! removed/added messages counted; a real `vdpg stream` writes the final
//! generation (final flag: planned in full), which must equal
//! `vdpg plan --field FINAL` byte for byte. The same series with
//! `--replan full` must send whole plans, each equal to `plan::plan`.

use crate::overload::{reference_gcode, whole_block};
use crate::pipeline::{wait_until, wait_until_streamer_attached, Pipeline, RawProducer};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use vdpg::replan::{ChangeTolerances, PlanState, ReplanOptions};
use vdpg::{Grid, OrientationField, PlanParams, Vec3};
use vdpg_ipc::transport::{self, Endpoint, Listener, SegmentSubscriber};
use vdpg_ipc::wire::{
    Cell, ControlMessage, FieldBlockHeader, CONTROL_RESYNC, FLAG_END_OF_GENERATION, FLAG_FINAL,
    OP_GENERATION_COMPLETE, OP_PATH_ADDED, OP_PATH_REMOVED, OP_RESET, PROTOCOL_VERSION,
};

const DIMS: [usize; 3] = [24, 8, 2];
const ELEMENT: f64 = 2.0;

/// The part: a solid 48 × 16 × 4 mm block, orientations along +y (short
/// paths across the part, so a local change reaches few of them), the
/// elements of the 2 × 2 × 2 boxes starting at `boxes` (x, y) turned by
/// 30° about z. Built from `f32` cells as the daemon builds it from the
/// wire, so the test's field and the daemon's are the same bits.
fn field(boxes: &[(usize, usize)]) -> OrientationField {
    let [nx, ny, nz] = DIMS;
    let (s, c) = (30f32.to_radians().sin(), 30f32.to_radians().cos());
    let mut cells = vec![
        Cell {
            density: 1.0,
            orientation: [0.0, 1.0, 0.0],
        };
        nx * ny * nz
    ];
    for &(bx, by) in boxes {
        for z in 0..2 {
            for y in by..by + 2 {
                for x in bx..bx + 2 {
                    cells[x + nx * (y + ny * z)].orientation = [-s, c, 0.0];
                }
            }
        }
    }
    let g = Grid::new(nx, ny, nz, ELEMENT, Vec3::ZERO).expect("grid");
    OrientationField::new(
        g,
        cells.iter().map(|c| f64::from(c.density)).collect(),
        cells
            .iter()
            .map(|c| Vec3::from_array(c.orientation.map(f64::from)))
            .collect(),
        0.5,
    )
    .expect("field")
}

/// `f` as a field file whose decimals are exact (`vdpg plan` reads the
/// same bits the daemon received).
fn write_field(f: &OrientationField, path: &std::path::Path) {
    let [nx, ny, nz] = f.grid().dims();
    let dens: Vec<String> = f.densities().iter().map(|d| format!("{d:?}")).collect();
    let ors: Vec<String> = f
        .orientations()
        .iter()
        .map(|o| format!("[{:?},{:?},{:?}]", o.x, o.y, o.z))
        .collect();
    let text = format!(
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":{:?},"origin":[0.0,0.0,0.0],"densities":[{}],"orientations":[{}]}}"#,
        f.grid().element_size(),
        dens.join(","),
        ors.join(",")
    );
    std::fs::write(path, text).expect("write field");
}

/// A streamer's mirror inside the test: the segment stream applied to a
/// map by wire id, with the messages of each plan generation counted.
struct Watcher {
    // Kept alive with the ports.
    _ep: Endpoint,
    listener: Listener,
    segments: SegmentSubscriber,
    last_sequence: u64,
    paths: BTreeMap<u64, Vec<Vec3>>,
}

/// One committed plan generation as the watcher saw it.
struct Commit {
    paths: Vec<Vec<Vec3>>,
    removed: usize,
    added: usize,
}

impl Watcher {
    /// Subscribes and resyncs: returns once the daemon's reset arrived.
    fn connect(prefix: &str) -> Self {
        let ep = Endpoint::open(prefix, "test-watcher").expect("endpoint");
        let listener = ep.client_listener().unwrap();
        let segments = ep.segment_subscriber().unwrap();
        let control = ep.control_publisher().unwrap();
        let daemon = ep.daemon_notifier().unwrap();
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "no reset from the daemon"
            );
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
    fn until_commit(&mut self, generation: u64) -> Commit {
        let (mut removed, mut added) = (0, 0);
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(30) {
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

/// The boxes turned in each generation; the last is sent as final.
const SERIES: [&[(usize, usize)]; 5] = [&[], &[(4, 2)], &[(4, 2), (16, 4)], &[(16, 4)], &[(10, 3)]];

/// Runs the series through a daemon started with `serve_args`; calls
/// `check(k, commit, previous path count)` for every generation.
fn run_series(test: &str, serve_args: &[&str], mut check: impl FnMut(usize, &Commit, usize)) {
    let mut p = Pipeline::new(test);
    let fields: Vec<OrientationField> = SERIES.iter().map(|b| field(b)).collect();
    let last = fields.last().expect("a final field");
    write_field(last, &p.dir.join("final.json"));
    let want = reference_gcode(&p, "final.json");
    let mut args = vec!["serve"];
    args.extend(serve_args);
    p.spawn("serve", &args);
    p.spawn("stream", &["stream", "-o", "out.gcode"]);
    // The streamer attached (its resync was answered) before the watcher
    // asks for its own: fewer snapshots in the middle of the counts.
    wait_until_streamer_attached(&mut p);
    let mut watcher = Watcher::connect(&p.prefix);
    let (producer, _) = RawProducer::connect(&p.prefix);
    let mut before = 0;
    for (k, f) in fields.iter().enumerate() {
        let (h, cells) = whole_block(f, 5);
        let final_flag = if k + 1 == fields.len() { FLAG_FINAL } else { 0 };
        let h = FieldBlockHeader {
            generation: k as u64 + 1,
            flags: FLAG_END_OF_GENERATION | final_flag,
            ..h
        };
        producer.send(h, &cells);
        let commit = watcher.until_commit(k as u64 + 1);
        check(k, &commit, before);
        before = commit.paths.len();
    }
    let out = p.dir.join("out.gcode");
    wait_until(
        &p,
        "the final generation's G-code",
        Duration::from_secs(30),
        || std::fs::read_to_string(&out).ok().as_deref() == Some(want.as_str()),
    );
    println!("{test}: {}", p.log("serve"));
    drop(producer);
}

/// Incremental (the default): after every generation the mirror equals
/// the library's `PlanState` driven offline; the removed / added messages
/// are the library delta's, fewer than a full replan sends; the final
/// generation is planned in full, so its G-code equals `vdpg plan`'s.
#[test]
fn the_daemon_publishes_the_incremental_delta_and_the_final_plan_in_full() {
    let fields: Vec<OrientationField> = SERIES.iter().map(|b| field(b)).collect();
    let params = PlanParams::default();
    let mut oracle: Option<PlanState> = None;
    run_series("increm", &[], |k, commit, before| {
        let final_generation = k + 1 == fields.len();
        let (removed, added) = match oracle.as_mut() {
            None => {
                let s = PlanState::new(fields[k].clone(), params.clone());
                let n = s.len();
                oracle = Some(s);
                (0, n)
            }
            Some(s) if final_generation => {
                let d = s.replace(fields[k].clone());
                (d.removed.len(), d.added.len())
            }
            Some(s) => {
                let d = s
                    .replan(
                        &fields[k],
                        &ChangeTolerances::default(),
                        &ReplanOptions::default(),
                    )
                    .expect("replan");
                assert!(!d.full, "generation {}: fell back to a full plan", k + 1);
                (d.removed.len(), d.added.len())
            }
        };
        let s = oracle.as_ref().expect("state");
        assert!(
            commit.paths == s.plan().paths,
            "generation {}: the mirror differs from the library's plan",
            k + 1
        );
        assert_eq!((commit.removed, commit.added), (removed, added), "gen {k}");
        println!(
            "generation {}: {} paths, {} removed, {} added (a full replan sends {} + {})",
            k + 1,
            commit.paths.len(),
            commit.removed,
            commit.added,
            before,
            commit.paths.len()
        );
        if k > 0 && !final_generation {
            assert!(
                commit.removed + commit.added < before + commit.paths.len(),
                "generation {}: the delta is as large as a full replan",
                k + 1
            );
        }
    });
}

/// `--replan full`: every generation removes every path and adds a plan
/// equal to `plan::plan` of its field (the behaviour before incremental
/// replanning).
#[test]
fn replan_full_sends_whole_plans() {
    let fields: Vec<OrientationField> = SERIES.iter().map(|b| field(b)).collect();
    let params = PlanParams::default();
    run_series("replfull", &["--replan", "full"], |k, commit, before| {
        let want = vdpg::plan::plan(&fields[k], &params);
        assert!(
            commit.paths == want.paths,
            "generation {}: differs from plan::plan",
            k + 1
        );
        assert_eq!((commit.removed, commit.added), (before, want.paths.len()));
    });
}
