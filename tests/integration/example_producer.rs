//! examples/publish_field.rs, a Rust TO code that links only `vdpg-ipc`,
//! against the real daemon: both generations accepted (exit 0), a bad
//! density rejected (exit 1), no daemon reported (exit 2).

use crate::harness::rig::Pipeline;
use std::path::PathBuf;
use std::process::Command;

/// The example's executable, built beside this test binary by `cargo test`
/// without a target filter (the README's command builds the examples; a
/// `--test integration` run does not). `None` (the test skips) when it is
/// missing, except under `CI=true`, where that fails.
fn example() -> Option<Command> {
    let exe = std::env::current_exe().expect("the test binary's path");
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/PROFILE");
    let path: PathBuf = dir.join("examples").join("publish_field");
    if path.is_file() {
        return Some(Command::new(path));
    }
    let why = format!(
        "{} is missing: `cargo test --release --workspace` (or `cargo build --release --example publish_field`) builds it",
        path.display()
    );
    assert!(std::env::var("CI").as_deref() != Ok("true"), "{why}");
    eprintln!("skipping: {why}");
    None
}

#[test]
fn the_rust_producer_example_publishes_two_generations_the_daemon_accepts() {
    let Some(mut good) = example() else { return };
    let mut p = Pipeline::new(test_name!());
    p.spawn("serve", &["serve"]);
    good.args([p.prefix(), "--timeout", "30"]);
    p.spawn_command("good", good);
    let status = p.wait("good");
    assert_eq!(status.code(), Some(0), "{}", p.logs());
    let out = p.read("good.out");
    assert!(out.contains("generation 1: Planned"), "{out}");
    assert!(out.contains("generation 2: Accepted"), "{out}");
    let s = p.status_json("status");
    assert_eq!(s["accepted_generation"], 2, "{s}");

    // A density of 2 in the second generation: rejected, exit 1, and the
    // daemon keeps the plan it had.
    let mut bad = example().expect("found above");
    bad.args([p.prefix(), "--bad", "--timeout", "30"]);
    p.spawn_command("bad", bad);
    let status = p.wait("bad");
    assert_eq!(status.code(), Some(1), "{}", p.logs());
    assert!(p.read("bad.out").contains("Rejected"), "{}", p.logs());
}

#[test]
fn the_rust_producer_example_says_when_no_daemon_answers() {
    let Some(mut lonely) = example() else { return };
    let mut p = Pipeline::new(test_name!());
    lonely.args([p.prefix(), "--timeout", "1"]);
    p.spawn_command("lonely", lonely);
    let status = p.wait("lonely");
    assert_eq!(status.code(), Some(2), "{}", p.logs());
    assert!(p.log("lonely").contains("failed"), "{}", p.logs());
}
