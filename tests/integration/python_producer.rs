//! A producer written in Python from `docs/ipc.md` alone
//! (`examples/python/vdpg_producer.py`, PyPI `iceoryx2` 0.10.0) feeds the
//! real daemon: the streamer's G-code equals `vdpg plan --gcode` of the
//! same field byte for byte, and a bad field is rejected with the reason.
//!
//! Needs `python3` with `iceoryx2==0.10.0` and numpy (`.ci/run` installs
//! them). Without them the test is skipped on a developer machine and
//! fails under `CI=true`.

use crate::harness::proc::{signal, text, vdpg, Signal};
use crate::harness::rig::Pipeline;
use std::path::PathBuf;
use std::process::Command;

pub(crate) fn producer_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/python/vdpg_producer.py")
}

/// Whether `python3` can import the producer's dependencies; under
/// `CI=true` a missing one fails the test.
pub(crate) fn python_ready() -> bool {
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
        .args(["replay", file, "--prefix", p.prefix()])
        .args(args);
    p.spawn_command(name, cmd);
    p.wait(name)
}

#[test]
fn a_python_producer_feeds_the_daemon_and_the_gcode_equals_plan() {
    if !python_ready() {
        return;
    }
    let mut p = Pipeline::new(test_name!());
    let field = p.start_wire_exact_mbb_loop();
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
    p.assert_streamed_equals_reference();

    // The daemon saw exactly the Python producer's 8 blocks, no rejection.
    let s = p.status_json("status");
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

    signal(p.pid("serve"), Signal::Term);
    let served = p.wait("serve");
    assert!(served.success(), "daemon exit after SIGTERM\n{}", p.logs());
    let left = p.files_left();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// `(iteration, compliance)` of every `it N compliance C …` line.
fn iterations(out: &str) -> Vec<(u32, f64)> {
    out.lines()
        .filter_map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            match t[..] {
                ["it", n, "compliance", c, ..] => Some((n.parse().ok()?, c.parse().ok()?)),
                _ => None,
            }
        })
        .collect()
}

/// The numpy SIMP (`examples/python/simp_mbb.py`) is an oracle of the Rust
/// optimiser on the MBB: the first iterations' compliances agree to 1e-9
/// (relative) and the fields after them to `f32` rounding.
#[test]
fn the_numpy_simp_reproduces_vdpg_optimize_on_the_mbb() {
    let ok = Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            !std::env::var("CI").is_ok_and(|v| v == "true"),
            "CI=true but python3 cannot import numpy"
        );
        eprintln!("python3 with numpy not available: skipped");
        return;
    }
    let dir = scratch!();
    let rust = vdpg(
        &dir,
        &[
            "optimize",
            "--case",
            "mbb",
            "--max-iter",
            "4",
            "-o",
            "rust.json",
        ],
    );
    assert!(rust.status.success(), "{}", text(&rust));
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/python/simp_mbb.py");
    let py = Command::new("python3")
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .arg(script)
        .args(["--max-iter", "4", "-o", "py.json", "--compare", "rust.json"])
        .current_dir(&dir)
        .output()
        .expect("run python3");
    assert!(py.status.success(), "{}", text(&py));
    let (r, p) = (
        iterations(&String::from_utf8_lossy(&rust.stdout)),
        iterations(&String::from_utf8_lossy(&py.stdout)),
    );
    assert_eq!(r.len(), 4, "{}", text(&rust));
    assert_eq!(p.len(), 4, "{}", text(&py));
    for ((ri, rc), (pi, pc)) in r.iter().zip(&p) {
        assert_eq!(ri, pi);
        assert!(
            (rc - pc).abs() <= 1e-9 * rc.abs(),
            "iteration {ri}: Rust compliance {rc}, numpy {pc}"
        );
    }
    // Both fields as the wire carries them (f32).
    let read = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
    };
    let (a, b) = (read("rust.json"), read("py.json"));
    for key in ["nx", "ny", "nz", "element_size"] {
        assert_eq!(a[key], b[key], "{key}");
    }
    let f32s = |v: &serde_json::Value| -> Vec<f32> {
        let mut out = Vec::new();
        let mut push = |x: &serde_json::Value| out.push(x.as_f64().unwrap() as f32);
        for d in v["densities"].as_array().unwrap() {
            push(d);
        }
        for o in v["orientations"].as_array().unwrap() {
            o.as_array().unwrap().iter().for_each(&mut push);
        }
        out
    };
    let (fa, fb) = (f32s(&a), f32s(&b));
    assert_eq!(fa.len(), 480 * 4);
    let worst = fa
        .iter()
        .zip(&fb)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(worst <= 1e-6, "fields differ by up to {worst}");
}
