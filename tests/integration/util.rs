//! Small harness shared by the integration tests.

use std::path::PathBuf;
use std::process::{Command, Output};

/// A fresh, empty directory under the target dir, unique per test name.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Runs the real `vdpg` binary with `args` in `dir`.
pub fn vdpg(dir: &std::path::Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vdpg"))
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

/// Minimal field JSON: an `nx × ny × nz` solid block along +x, with element
/// `bad` (if any) given `bad_json` as its orientation text.
pub fn block_json(nx: usize, ny: usize, nz: usize, e: f64, bad: Option<(usize, &str)>) -> String {
    let n = nx * ny * nz;
    let dens = vec!["1.0"; n].join(",");
    let orients: Vec<String> = (0..n)
        .map(|i| match bad {
            Some((j, t)) if j == i => t.to_owned(),
            _ => "[1.0,0.0,0.0]".to_owned(),
        })
        .collect();
    format!(
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":{e},"origin":[0,0,0],"densities":[{dens}],"orientations":[{}],"note":"unknown keys are ignored"}}"#,
        orients.join(",")
    )
}

/// Starts a watchdog thread: unless `done` is set first, it SIGKILLs every
/// process in `pids` after `limit` (a hang fails the test instead of
/// hanging CI; no test asserts a run time).
pub fn watchdog(
    pids: std::sync::Arc<std::sync::Mutex<Vec<u32>>>,
    done: std::sync::Arc<std::sync::atomic::AtomicBool>,
    limit: std::time::Duration,
    what: &'static str,
) {
    std::thread::spawn(move || {
        let start = std::time::Instant::now();
        while start.elapsed() < limit {
            if done.load(std::sync::atomic::Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        eprintln!("watchdog: killing {what} after {limit:?}");
        for pid in pids.lock().map(|v| v.clone()).unwrap_or_default() {
            let _ = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
        }
    });
}
