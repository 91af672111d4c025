//! examples/systemd/vdpg-serve.service: systemd accepts it as written
//! (`systemd-analyze verify`, warnings included) and its `ExecStart` asks
//! `vdpg serve` only for flags it has. Skipped where systemd-analyze is
//! not installed.

use crate::harness::proc::vdpg_command;
use std::path::Path;
use std::process::Command;

const UNIT: &str = include_str!("../../examples/systemd/vdpg-serve.service");
const INSTALLED: &str = "/usr/local/bin/vdpg";

fn exec_start() -> &'static str {
    UNIT.lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .expect("the unit has an ExecStart line")
}

#[test]
fn the_serve_unit_passes_systemd_analyze_verify() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("systemd-analyze not installed: skipping the unit check");
        return;
    }
    // verify checks that ExecStart's binary exists: point it at the one
    // under test.
    let dir = scratch!();
    let unit = dir.join("vdpg-serve.service");
    std::fs::write(&unit, UNIT.replace(INSTALLED, env!("CARGO_BIN_EXE_vdpg"))).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .current_dir(&dir)
        .output()
        .expect("run systemd-analyze");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{stderr}"
    );
    // Unknown keys and unparsable values are warnings with exit code 0.
    assert!(
        stderr.trim().is_empty(),
        "systemd-analyze verify warned:\n{stderr}"
    );
}

#[test]
fn the_serve_units_flags_are_flags_of_vdpg_serve() {
    let cmd = exec_start();
    let mut words = cmd.split_whitespace();
    assert_eq!(words.next(), Some(INSTALLED));
    assert_eq!(words.next(), Some("serve"));
    let help = vdpg_command()
        .args(["serve", "--help"])
        .output()
        .expect("run vdpg serve --help");
    let help = String::from_utf8_lossy(&help.stdout);
    let flags: Vec<&str> = cmd
        .split_whitespace()
        .filter(|w| w.starts_with("--"))
        .collect();
    assert!(flags.len() >= 4, "{cmd}");
    for flag in flags {
        assert!(
            help.contains(&format!("{flag} ")),
            "vdpg serve has no {flag}:\n{help}"
        );
    }
    // The checkpoint lives in the unit's StateDirectory.
    assert!(UNIT.contains("StateDirectory=vdpg"));
    assert!(Path::new(
        cmd.split("--checkpoint ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
    )
    .starts_with("/var/lib/vdpg"));
}
