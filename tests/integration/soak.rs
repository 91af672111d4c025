//! Fault-injection soak of the three-process pipeline (issue 8, part 2).
//!
//! Each run starts a daemon (`vdpg serve --checkpoint`), a streamer and a
//! producer on a small field, SIGKILLs one of the three — chosen at random,
//! at a random moment — restarts it, and then checks that
//! - the streamer's final G-code is byte-identical to `vdpg plan --gcode`
//!   of the same field,
//! - no path is missing or duplicated (the extruded paths of both G-code
//!   files, read back with `vdpg::gcode::read_toolpath`, as multisets),
//! - after SIGTERM of the daemon and the streamer, no shared-memory file of
//!   the run's prefix is left (but iceoryx2's node counter).
//!
//! The victims and moments come from a seeded generator, so a failing run
//! is reproduced by its seed: `VDPG_SOAK_SEED` (default 8) and
//! `VDPG_SOAK_RUNS` (default 5) choose them; `scripts/soak.sh RUNS SEED`
//! runs the long version (the `#[ignore]`d test below).

use crate::harness::fixtures::block_json;
use crate::harness::gcode::plan_reference;
use crate::harness::proc::{signal, Signal};
use crate::harness::rig::Pipeline;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// SplitMix64: a seeded, reproducible sequence (no state beyond a u64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// The processes a run may kill.
const VICTIMS: [&str; 3] = ["serve", "stream", "publish"];

/// Latest moment of a kill after the three processes started (ms): a run
/// of this field takes about this long, so kills land in every phase
/// (start-up, handshake, block transfer, planning, publishing, idle).
const KILL_WINDOW_MS: u64 = 1500;

/// What one run did.
#[derive(Debug, Default)]
struct RunReport {
    victim: &'static str,
    delay_ms: u64,
    /// The victim was still running when SIGKILL arrived.
    landed: bool,
    /// Extra producer runs needed (a producer whose daemon died while it
    /// waited for the verdict times out and is run again).
    producer_reruns: u32,
    seconds: f64,
}

/// Extruded paths of G-code as a multiset: each path's points at 1 µm.
fn path_multiset(gcode: &str) -> BTreeMap<Vec<[i64; 3]>, usize> {
    let tp = vdpg::gcode::read_toolpath(gcode).expect("G-code reads back");
    let mut set = BTreeMap::new();
    for path in tp.paths {
        let key = path
            .iter()
            .map(|p| [p.x, p.y, p.z].map(|v| (v * 1000.0).round() as i64))
            .collect();
        *set.entry(key).or_insert(0) += 1;
    }
    set
}

/// Missing and duplicated paths of `got` against `want`, described.
fn path_set_difference(want: &str, got: &str) -> Option<String> {
    let (w, g) = (path_multiset(want), path_multiset(got));
    let missing: usize = w
        .iter()
        .map(|(k, n)| n.saturating_sub(g.get(k).copied().unwrap_or(0)))
        .sum();
    let extra: usize = g
        .iter()
        .map(|(k, n)| n.saturating_sub(w.get(k).copied().unwrap_or(0)))
        .sum();
    (missing + extra > 0).then(|| {
        format!(
            "{missing} path(s) missing, {extra} extra or duplicated ({} expected)",
            w.values().sum::<usize>()
        )
    })
}

/// The soak field: a solid 24 × 8 × 4 block (planned in milliseconds).
static FIELD: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| block_json(24, 8, 4, 2.0, None));

/// The reference G-code of the soak field, planned in one process.
fn reference(dir: &Path) -> String {
    std::fs::write(dir.join("field.json"), FIELD.as_bytes()).unwrap();
    let want = plan_reference(dir, "field.json");
    assert!(
        path_multiset(&want).len() > 10,
        "reference plan too small to test"
    );
    want
}

const SERVE: &[&str] = &["serve", "--checkpoint", "daemon.ckpt"];
const STREAM: &[&str] = &["stream", "-o", "out.gcode"];
const PUBLISH: &[&str] = &[
    "publish",
    "--field",
    "field.json",
    "--block-elements",
    "64",
    "--timeout",
    "5",
];

/// One run of the test `test`: start, kill one process, restart it, check.
fn soak_run(test: &str, run: u32, rng: &mut Rng, want: &str) -> RunReport {
    let started = Instant::now();
    let victim = VICTIMS[rng.below(3) as usize];
    let delay_ms = rng.below(KILL_WINDOW_MS);
    let mut p = Pipeline::new(&format!("{test}/run{run}"));
    std::fs::write(p.dir.join("field.json"), FIELD.as_bytes()).unwrap();
    p.spawn("serve", SERVE);
    p.spawn("stream", STREAM);
    p.spawn("publish", PUBLISH);
    std::thread::sleep(Duration::from_millis(delay_ms));
    let landed = p.try_wait(victim).is_none();
    signal(p.pid(victim), Signal::Kill);
    let killed = p.wait(victim);
    // The name of the live process of each role.
    let mut current: BTreeMap<&str, String> =
        VICTIMS.iter().map(|v| (*v, (*v).to_owned())).collect();
    // A producer that finished before the kill needs no restart.
    if !(victim == "publish" && killed.success()) {
        let again = format!("{victim}-restarted");
        let args = match victim {
            "serve" => SERVE,
            "stream" => STREAM,
            _ => PUBLISH,
        };
        p.spawn(&again, args);
        current.insert(victim, again);
    }
    // Until the producer succeeded and the streamer wrote the plan.
    let mut producer_reruns = 0;
    let out = p.dir.join("out.gcode");
    let limit = Duration::from_secs(45);
    let waited = Instant::now();
    loop {
        let publisher = current["publish"].clone();
        let published = match p.try_wait(&publisher) {
            Some(s) if s.success() => true,
            Some(_) => {
                producer_reruns += 1;
                assert!(
                    producer_reruns <= 3,
                    "run {run}: the producer failed {producer_reruns} times\n{}",
                    p.logs()
                );
                let again = format!("publish-rerun{producer_reruns}");
                p.spawn(&again, PUBLISH);
                current.insert("publish", again);
                false
            }
            None => false,
        };
        let got = std::fs::read_to_string(&out).unwrap_or_default();
        // Written by the streamer running now (a restarted one too).
        let wrote = p.log(&current["stream"]).contains("paths written to");
        if published && wrote && got == want {
            break;
        }
        assert!(
            waited.elapsed() < limit,
            "run {run} ({victim} killed after {delay_ms} ms): no identical G-code after {limit:?}{}\n{}",
            if got.is_empty() {
                String::new()
            } else {
                format!("; {}", path_set_difference(want, &got).unwrap_or_default())
            },
            p.logs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let got = std::fs::read_to_string(&out).unwrap();
    assert_eq!(path_set_difference(want, &got), None, "run {run}");
    // The daemon now running (a restarted one: restored from its
    // checkpoint, or given the generation again by the producer) serves
    // the plan; the streamer's copy may be older than that daemon.
    let s = p.status_json("status");
    assert!(
        s["plan_generation"].as_u64() >= Some(1) && s["path_count"].as_u64() >= Some(1),
        "run {run}: the daemon serves no plan: {s}\n{}",
        p.logs()
    );

    // Clean stop: nothing of the prefix is left but the node counter.
    for role in ["stream", "serve"] {
        let name = current[role].clone();
        signal(p.pid(&name), Signal::Term);
        let s = p.wait(&name);
        assert!(s.success(), "run {run}: {name} after SIGTERM\n{}", p.logs());
    }
    let left: Vec<String> = p
        .files_left()
        .into_iter()
        .map(|f| {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&f).map_or(0, |m| m.permissions().mode());
            format!("{} (mode {mode:o})", f.display())
        })
        .collect();
    assert!(
        left.is_empty(),
        "run {run} ({victim} killed after {delay_ms} ms): files left behind: {left:?}\n{}",
        p.logs()
    );
    RunReport {
        victim,
        delay_ms,
        landed,
        producer_reruns,
        seconds: started.elapsed().as_secs_f64(),
    }
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Runs `runs` soak runs of the test `test` from `seed` and prints one
/// line per run and a summary (kills per process, kills that landed,
/// producer reruns).
fn soak(test: &str, runs: u32, seed: u64) {
    let dir = crate::harness::scratch_dir(&format!("{test}/reference"));
    let want = reference(&dir);
    let mut rng = Rng(seed);
    let mut kills: BTreeMap<&str, (u32, u32)> = BTreeMap::new();
    let mut reruns = 0;
    let started = Instant::now();
    for run in 0..runs {
        let r = soak_run(test, run, &mut rng, &want);
        println!(
            "soak run {run}: SIGKILL {} after {} ms ({}), {} producer rerun(s), {:.1} s",
            r.victim,
            r.delay_ms,
            if r.landed {
                "was running"
            } else {
                "had already exited"
            },
            r.producer_reruns,
            r.seconds
        );
        let k = kills.entry(r.victim).or_default();
        k.0 += 1;
        k.1 += u32::from(r.landed);
        reruns += r.producer_reruns;
    }
    println!(
        "soak: seed {seed}, {runs} runs, 0 failures, {:.1} s; kills (chosen, landed on a running process): {}; producer reruns: {reruns}",
        started.elapsed().as_secs_f64(),
        kills
            .iter()
            .map(|(v, (n, l))| format!("{v} {n}/{l}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// The CI soak: a few seeded runs (`VDPG_SOAK_RUNS`, `VDPG_SOAK_SEED`).
#[test]
fn soak_random_sigkill_runs_end_with_identical_gcode_and_no_files() {
    let runs = env_u64("VDPG_SOAK_RUNS", 5) as u32;
    soak(test_name!(), runs, env_u64("VDPG_SOAK_SEED", 8));
}

/// The long soak (`scripts/soak.sh RUNS SEED`).
#[test]
#[ignore = "long: run by scripts/soak.sh"]
fn soak_long() {
    let runs = env_u64("VDPG_SOAK_RUNS", 50) as u32;
    soak(test_name!(), runs, env_u64("VDPG_SOAK_SEED", 1));
}

#[test]
fn path_sets_see_missing_and_duplicated_paths() {
    let a = "G1 X0 Y0 F600\nG1 X1 Y0 E1\nG0 X0 Y1\nG1 X1 Y1 E2\n";
    let dup = "G1 X0 Y0 F600\nG1 X1 Y0 E1\nG0 X0 Y0\nG1 X1 Y0 E2\n";
    assert_eq!(path_set_difference(a, a), None);
    let d = path_set_difference(a, dup).expect("a duplicate differs");
    assert!(d.contains("1 path(s) missing, 1 extra"), "{d}");
}
