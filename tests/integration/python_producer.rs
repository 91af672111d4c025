//! A producer written in Python from `docs/ipc.md` alone
//! (`examples/python/vdpg_producer.py`, PyPI `iceoryx2` 0.10.0) feeds the
//! real daemon: the streamer's G-code equals `vdpg plan --gcode` of the
//! same field byte for byte, and a bad field is rejected with the reason.
//!
//! Needs `python3` with `iceoryx2==0.10.0` and numpy (`.ci/run` installs
//! them). Without them the test is skipped on a developer machine and
//! fails under `CI=true`.

use crate::pipeline::{ipc_files, signal, write_wire_exact_mbb, Pipeline};
use crate::util::{text, vdpg};
use std::path::PathBuf;
use std::process::Command;

fn producer_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/python/vdpg_producer.py")
}

/// Whether `python3` can import the producer's dependencies; under
/// `CI=true` a missing one fails the test.
fn python_ready() -> bool {
    let out = Command::new("python3")
        .args([
            "-c",
            "import numpy, iceoryx2, importlib.metadata as m; print(m.version('iceoryx2'))",
        ])
        .output();
    let ok = out.as_ref().is_ok_and(|o| o.status.success());
    let why = match &out {
        Ok(o) => text(o),
        Err(e) => format!("python3: {e}"),
    };
    if !ok && std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!(
            "CI=true but python3 cannot import numpy and iceoryx2 (.ci/run installs them):\n{why}"
        );
    }
    if !ok {
        eprintln!("python3 with numpy and iceoryx2 not available: skipped\n{why}");
    }
    ok
}

/// `python3 vdpg_producer.py replay FILE --prefix P ARGS` under the
/// pipeline's watchdog.
fn replay(p: &mut Pipeline, name: &str, file: &str, args: &[&str]) -> std::process::ExitStatus {
    let mut cmd = Command::new("python3");
    cmd.env("PYTHONDONTWRITEBYTECODE", "1")
        .arg(producer_script())
        .args(["replay", file, "--prefix", &p.prefix])
        .args(args);
    p.spawn_command(name, cmd);
    p.wait(name)
}

#[test]
fn a_python_producer_feeds_the_daemon_and_the_gcode_equals_plan() {
    if !python_ready() {
        return;
    }
    let mut p = Pipeline::new("py");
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
    // 64-element blocks: the 60 × 8 grid goes as 8 blocks of one row each.
    let published = replay(&mut p, "python", "field.json", &["--block-elements", "64"]);
    assert!(published.success(), "{}", p.logs());
    let said = std::fs::read_to_string(p.dir.join("python.out")).unwrap();
    assert!(
        said.contains("generation 1: accepted by the daemon") && said.contains("8 blocks sent"),
        "{}",
        p.logs()
    );
    let streamed = p.wait("stream");
    assert!(streamed.success(), "{}", p.logs());
    let want = std::fs::read_to_string(p.dir.join("ref.gcode")).unwrap();
    let got = std::fs::read_to_string(p.dir.join("out.gcode")).unwrap();
    assert!(want.lines().count() > 100, "reference G-code is too short");
    assert!(
        got == want,
        "streamed G-code differs from plan's\n{}",
        p.logs()
    );

    // The daemon saw exactly the Python producer's 8 blocks, no rejection.
    let status = p.run("status", &["status", "--json"]);
    assert!(status.success(), "{}", p.logs());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.dir.join("status.out")).unwrap())
            .expect("status JSON");
    assert_eq!(s["accepted_generation"], 1, "{s}");
    assert_eq!(s["blocks_received"], 8, "{s}");
    assert_eq!(s["rejected_count"], 0, "{s}");

    // A density outside [0, 1] (element 5): the daemon rejects the
    // generation and the producer exits 3 with the daemon's reason.
    let mut bad: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&field).unwrap()).unwrap();
    bad["densities"][5] = 2.0.into();
    std::fs::write(p.dir.join("bad.json"), bad.to_string()).unwrap();
    let rejected = replay(&mut p, "python-bad", "bad.json", &[]);
    assert_eq!(rejected.code(), Some(3), "{}", p.logs());
    let err = std::fs::read_to_string(p.dir.join("python-bad.err")).unwrap();
    assert!(
        err.contains("rejected by the daemon") && err.contains("density 2"),
        "{}",
        p.logs()
    );

    signal(p.pid("serve"), "TERM");
    let served = p.wait("serve");
    assert!(served.success(), "daemon exit after SIGTERM\n{}", p.logs());
    let left: Vec<_> = ipc_files(&p.prefix)
        .into_iter()
        .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
}
