//! Multi-process tests of the shared-memory pipeline: the real `vdpg serve`,
//! `vdpg publish`, `vdpg stream` and `vdpg status` as separate processes.
//!
//! Every test runs in a `harness::rig::Pipeline`: its own service prefix
//! (so tests in parallel never see each other), a watchdog that SIGKILLs
//! its children (a deadlock fails the test instead of hanging CI; no test
//! asserts a run time), and a guard that kills the children and removes
//! the prefix's shared-memory files however the test ends.

use crate::harness::fixtures::{
    block_header, block_json, solid_cells, write_block, write_wire_exact_mbb,
};
use crate::harness::gcode::{assert_safe_default, plan_reference};
use crate::harness::proc::{signal, text, vdpg_command, Signal};
use crate::harness::rig::{Pipeline, RawProducer};
use std::path::PathBuf;
use std::time::Duration;

/// The whole loop: a daemon, a streamer that waits for the first commit,
/// a producer that exits once the daemon acknowledged. The streamer's
/// G-code equals `vdpg plan --gcode` of the same field byte for byte; then
/// SIGTERM stops the daemon cleanly and leaves none of the prefix's files.
#[test]
fn streamed_gcode_equals_plan_gcode_and_sigterm_cleans_up() {
    let mut p = Pipeline::new(test_name!());
    p.start_wire_exact_mbb_loop();
    let published = p.run(
        "publish",
        &["publish", "--field", "field.json", "--block-elements", "64"],
    );
    assert!(published.success(), "{}", p.logs());
    let streamed = p.wait("stream");
    assert!(streamed.success(), "{}", p.logs());
    assert_safe_default(&p.dir.join("out.gcode"));
    p.assert_streamed_equals_reference();

    // A status query sees the plan.
    let s = p.status_json("status");
    assert_eq!(s["accepted_generation"], 1, "{s}");
    assert_eq!(s["plan_generation"], 1, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");

    signal(p.pid("serve"), Signal::Term);
    let served = p.wait("serve");
    assert!(served.success(), "daemon exit after SIGTERM\n{}", p.logs());
    // iceoryx2 keeps one persistent node counter per prefix
    // (`…node.<version>.global_mgmt`, never owned by a node); everything
    // else must be gone.
    let left = p.files_left();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// Malformed blocks (wrong length, outside the grid, NaN, wrong version,
/// zero orientation in a solid element) are each rejected with a reason
/// while the daemon keeps running; the following good generation is
/// planned; a streamer started after the plan still gets all of it, equal
/// to `vdpg plan --gcode`.
#[test]
fn malformed_blocks_are_rejected_and_a_late_streamer_gets_the_whole_plan() {
    use vdpg_ipc::wire::*;
    let mut p = Pipeline::new(test_name!());
    let (nx, ny, nz) = (10u32, 4u32, 2u32);
    write_block(&p.dir, "field.json", [nx, ny, nz].map(|n| n as usize), 4.0);
    p.reference_gcode("field.json");

    p.spawn("serve", &["serve"]);
    let (producer, ready) = RawProducer::connect(p.prefix());
    assert_eq!(ready.rejected_count, 0);

    // Two blocks: z = 0 and z = 1 planes.
    let good = |index: u32| FieldBlockHeader {
        flags: if index == 1 {
            FLAG_END_OF_GENERATION
        } else {
            0
        },
        field_id: 7,
        block_index: index,
        block_origin: [0, 0, index],
        block_dims: [nx, ny, 1],
        block_count: 2,
        ..block_header([nx, ny, nz], 4.0)
    };
    let cells = solid_cells((nx * ny) as usize, [1.0, 0.0, 0.0]);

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
    assert_safe_default(&p.dir.join("late.gcode"));
    assert!(got == want, "late streamer's G-code differs\n{}", p.logs());

    let j = p.status_json("status");
    assert_eq!(j["rejected_count"], 5, "{j}");
    assert_eq!(j["accepted_generation"], 2, "{j}");
    let log = p.log("serve");
    assert!(log.contains("block rejected"), "{log}");
    drop(producer);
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
    let mut p = Pipeline::new(test_name!());
    write_wire_exact_mbb(&p.dir.join("field.json"));
    let want = p.reference_gcode("field.json");
    p.spawn("serve", &["serve"]);
    p.spawn("stuck", &["stream", "-o", "stuck.gcode"]);
    p.wait_until_streamer_attached();
    signal(p.pid("stuck"), Signal::Stop);
    assert!(
        p.run("publish", &["publish", "--field", "field.json"])
            .success(),
        "{}",
        p.logs()
    );
    // The daemon finishes the plan despite the stopped streamer.
    p.status_until("a plan", Duration::from_millis(200), |s| {
        s["plan_generation"] == 1
    });
    signal(p.pid("stuck"), Signal::Cont);
    p.wait_for_text(
        "the resumed streamer's complete G-code",
        "stuck.gcode",
        &want,
        Duration::from_secs(30),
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
    signal(p.pid("stuck"), Signal::Kill);
    p.wait("stuck");
    let streamed = p.run(
        "again",
        &["stream", "-o", "again.gcode", "--once", "--timeout", "30"],
    );
    assert!(streamed.success(), "{}", p.logs());
    let got = std::fs::read_to_string(p.dir.join("again.gcode")).unwrap();
    assert_safe_default(&p.dir.join("again.gcode"));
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
    let mut p = Pipeline::new(test_name!());
    // A small part (plans in milliseconds; every value exact in f32).
    write_block(&p.dir, "field.json", [24, 8, 4], 2.0);
    let want = p.reference_gcode("field.json");
    p.spawn(
        "serve",
        &["serve", "--mkdir", "--checkpoint", "state/daemon.ckpt"],
    );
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
    p.wait_for_text(
        "the live streamer's G-code",
        "live.gcode",
        &want,
        Duration::from_secs(30),
    );
    p.status_until("a plan", Duration::from_millis(100), |s| {
        s["plan_generation"] == 1
    });
    assert!(p.dir.join("state/daemon.ckpt").is_file());

    signal(p.pid("serve"), Signal::Kill);
    p.wait("serve");
    let stale = p.files_left();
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
    assert_safe_default(&p.dir.join("restarted.gcode"));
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
    p.wait_for_text(
        "the live streamer's G-code after the restart",
        "live.gcode",
        &want,
        Duration::from_secs(30),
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
    let s = p.status_json("after");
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

    signal(p.pid("live"), Signal::Term);
    assert!(p.wait("live").success(), "{}", p.logs());
    // Gone while the new daemon still runs. (Seen here: removed by the
    // time the second producer ran; in one run where only the new daemon
    // and the live streamer ran, they were still there 15 s after the
    // restart, so the check waits for the later point.)
    p.wait_until("dead-node cleanup", Duration::from_secs(15), || {
        dead_node.iter().all(|f| !f.exists())
    });
    signal(p.pid("serve2"), Signal::Term);
    assert!(p.wait("serve2").success(), "{}", p.logs());
    let left = p.files_left();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// `vdpg publish` of a numbered series: three files are three successive
/// generations; the third is on the second's grid and differs in one
/// element, so only the block holding it is sent (a delta on top of the
/// daemon's field). The command exits after the last acknowledgement, and
/// the streamer's last G-code equals `vdpg plan` of the last file.
#[test]
fn a_numbered_series_is_published_as_generations_with_deltas() {
    let mut p = Pipeline::new(test_name!());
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
    let want = p.reference_gcode("series/field-0003.json");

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
    p.wait_for_text(
        "the last generation's G-code",
        "out.gcode",
        &want,
        Duration::from_secs(30),
    );
    let s = p.status_json("status");
    assert_eq!(s["accepted_generation"], 3, "{s}");
    assert_eq!(s["plan_generation"], 3, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");
}

/// `vdpg optimize --publish`: the built-in optimiser as the producer. Every
/// 20th iteration and the final field go to the daemon as generations of
/// one field id; the streamer's G-code of the final generation equals
/// `vdpg plan` of the final field the optimiser wrote (`-o`, rounded to
/// what the wire carries). By default the optimiser does not wait for
/// plans: every generation is accepted, and planned or coalesced; with
/// `--wait-plans` every one is planned.
fn optimiser_publishes(name: &str, wait_plans: bool) {
    let mut p = Pipeline::new(name);
    p.spawn("serve", &["serve"]);
    p.spawn("stream", &["stream", "-o", "out.gcode"]);
    let mut args = vec![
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
    ];
    if wait_plans {
        args.push("--wait-plans");
    }
    let optimized = p.run("optimize", &args);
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

    let want = p.reference_gcode("final.json");
    assert!(want.lines().count() > 100, "reference G-code is too short");
    p.wait_for_text(
        "the final generation's G-code",
        "out.gcode",
        &want,
        Duration::from_secs(30),
    );
    let s = p.status_json("status");
    assert_eq!(s["accepted_generation"], 3, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");
    let (planned, coalesced) = (
        s["plan_generation"].as_u64().unwrap(),
        s["coalesced_count"].as_u64().unwrap(),
    );
    assert_eq!(planned + coalesced, 3, "{s}");
    if wait_plans {
        assert_eq!((planned, coalesced), (3, 0), "{s}");
    }
}

#[test]
fn the_optimiser_publishes_its_iterations_and_the_final_field() {
    optimiser_publishes(test_name!(), false);
}

#[test]
fn the_optimiser_waiting_for_plans_gets_every_generation_planned() {
    optimiser_publishes(test_name!(), true);
}

/// Without a daemon `vdpg optimize --publish` fails after its timeout,
/// before optimising.
#[test]
fn the_optimiser_without_a_daemon_fails_clearly() {
    let mut p = Pipeline::new(test_name!());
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
    let p = Pipeline::new(test_name!());
    let out = vdpg_command()
        .args(["demo", "--out", "demo-out", "--prefix", p.prefix()])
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
    let want = plan_reference(&d, "field.json");
    let got = std::fs::read_to_string(d.join("mbb.gcode")).unwrap();
    assert!(got == want, "the demo's G-code differs from vdpg plan's");
    assert!(p.ipc_files().is_empty(), "{:?}", p.ipc_files());
}

/// `vdpg demo` stopped with SIGTERM while its pipeline runs: it stops its
/// processes cleanly (SIGTERM to each), fails with "interrupted", and no
/// shared memory of its prefix is left.
#[test]
fn demo_stopped_by_sigterm_stops_its_processes_and_cleans_up() {
    let mut p = Pipeline::new(test_name!());
    // The MBB plan takes seconds: time enough to stop the demo mid-way.
    p.spawn("demo", &["demo", "--out", "demo-out", "--timeout", "50"]);
    let out = p.dir.join("demo.out");
    p.wait_until("the demo's producer step", Duration::from_secs(30), || {
        std::fs::read_to_string(&out).is_ok_and(|t| t.contains("[3/6"))
    });
    signal(p.pid("demo"), Signal::Term);
    let status = p.wait("demo");
    let log = p.log("demo");
    if status.success() && log.contains("[6/6") {
        // The demo finished before the signal arrived: nothing to check.
        return;
    }
    assert!(!status.success(), "{log}");
    assert!(log.contains("interrupted"), "{log}");
    let left = p.ipc_files();
    assert!(left.is_empty(), "files left behind: {left:?}\n{log}");
    let serve = std::fs::read_to_string(p.dir.join("demo-out/logs/serve.err")).unwrap_or_default();
    assert!(!serve.contains("panicked"), "{serve}");
}

/// A corrupt checkpoint file does not stop the daemon: it reports the
/// reason (stderr and status), starts without a field, and then plans what
/// a producer sends — and checkpoints it, so the file is good again.
#[test]
fn a_corrupt_checkpoint_is_reported_and_the_daemon_serves_on() {
    let mut p = Pipeline::new(test_name!());
    write_block(&p.dir, "field.json", [10, 4, 2], 4.0);
    std::fs::write(p.dir.join("daemon.ckpt"), b"VDPGCKPT but not really").unwrap();
    p.spawn("serve", &["serve", "--checkpoint", "daemon.ckpt"]);
    let s = p.status_json("s0");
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

/// `vdpg stream --once` of a plan the emitter refuses (non-planar) exits at
/// once, saying why, instead of waiting out its `--timeout`.
#[test]
fn stream_once_of_an_unprintable_plan_exits_with_the_reason() {
    let mut p = Pipeline::new(test_name!());
    std::fs::write(
        p.dir.join("tilted.json"),
        crate::harness::fixtures::tilted_json(),
    )
    .unwrap();
    p.spawn("serve", &["serve"]);
    p.spawn(
        "stream",
        &["stream", "-o", "out.gcode", "--once", "--timeout", "600"],
    );
    assert!(
        p.run("publish", &["publish", "--field", "tilted.json"])
            .success(),
        "{}",
        p.logs()
    );
    let status = p.wait("stream");
    assert_eq!(status.code(), Some(1), "{}", p.logs());
    let said = p.log("stream");
    assert!(
        said.contains("cannot be written as G-code") && said.contains("planar plans only"),
        "{said}"
    );
    assert!(!p.dir.join("out.gcode").exists());
    signal(p.pid("serve"), Signal::Term);
    assert!(p.wait("serve").success(), "{}", p.logs());
}

/// The daemon plans on a thread of its own: while a plan of several
/// seconds runs it answers a hello at once (the `ready` shows the
/// generation accepted and not yet planned) and obeys SIGTERM without
/// finishing the plan, leaving none of the prefix's files.
#[test]
fn the_daemon_answers_and_stops_while_it_plans() {
    let mut p = Pipeline::new(test_name!());
    // A 80 × 40 × 20 mm solid block: about 3 s of planning on this
    // machine, against well under a second for the checks below.
    write_block(&p.dir, "big.json", [40, 20, 10], 2.0);
    p.spawn("serve", &["serve"]);
    let published = p.run("publish", &["publish", "--field", "big.json"]);
    assert!(published.success(), "{}", p.logs());
    let (producer, ready) = RawProducer::connect(p.prefix());
    assert_eq!(
        (ready.accepted_generation, ready.plan_generation),
        (1, 0),
        "the hello was answered after the plan, not during it\n{}",
        p.logs()
    );
    drop(producer);
    signal(p.pid("serve"), Signal::Term);
    assert!(p.wait("serve").success(), "{}", p.logs());
    let log = p.log("serve");
    assert!(
        log.contains("shutting down") && !log.contains("paths planned"),
        "the daemon finished the plan before it stopped:\n{log}"
    );
    let left = p.files_left();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// `vdpg publish` says when a file's values do not fit the wire's `f32`
/// exactly (the daemon plans the rounded field), and is quiet when they
/// do; checked before any daemon is met.
#[test]
fn publish_says_when_it_rounds_the_field() {
    let mut p = Pipeline::new(test_name!());
    std::fs::write(p.dir.join("exact.json"), block_json(4, 2, 1, 2.0, None)).unwrap();
    let inexact = block_json(4, 2, 1, 2.0, None).replacen("1.0", "0.7", 1);
    assert_ne!(inexact, block_json(4, 2, 1, 2.0, None));
    std::fs::write(p.dir.join("inexact.json"), inexact).unwrap();
    for (name, rounds) in [("exact.json", false), ("inexact.json", true)] {
        let out = format!("publish-{name}");
        let _ = p.run(&out, &["publish", "--field", name, "--timeout", "1"]);
        let said = std::fs::read_to_string(p.dir.join(format!("{out}.out"))).unwrap();
        assert_eq!(said.contains("rounded to f32"), rounds, "{name}: {said}");
    }
}

/// A newer generation stops a full plan in flight: the big block's plan
/// of several seconds is dropped when a small generation arrives, which is
/// planned at once (the big one counted as coalesced).
#[test]
fn a_newer_generation_cancels_the_full_plan_in_flight() {
    let mut p = Pipeline::new(test_name!());
    write_block(&p.dir, "big.json", [40, 20, 10], 2.0);
    write_block(&p.dir, "small.json", [40, 20, 1], 2.0);
    p.spawn("serve", &["serve"]);
    let published = p.run("publish", &["publish", "--field", "big.json"]);
    assert!(published.success(), "{}", p.logs());
    let published = p.run("publish2", &["publish", "--field", "small.json"]);
    assert!(published.success(), "{}", p.logs());
    let want = p.reference_gcode("small.json");
    p.spawn("stream", &["stream", "-o", "out.gcode"]);
    p.wait_for_text(
        "the small field's G-code",
        "out.gcode",
        &want,
        Duration::from_secs(30),
    );
    let s = p.status_json("status");
    assert_eq!(s["accepted_generation"], 2, "{s}");
    assert_eq!(
        (s["plan_generation"].as_u64(), s["coalesced_count"].as_u64()),
        (Some(1), Some(1)),
        "{s}"
    );
    let log = p.log("serve");
    assert!(
        log.contains("generation 1 not planned: a newer generation arrived during its plan"),
        "{log}"
    );
    signal(p.pid("serve"), Signal::Term);
    assert!(p.wait("serve").success(), "{}", p.logs());
}
