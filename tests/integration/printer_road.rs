//! Issue 14, item 3: the road follows the printer. A chosen `--printer`
//! derives d_sep, d_term, seed_clearance and d_lin from its nozzle
//! (`PlanConfig::for_nozzle`); explicit settings win; a road the nozzle
//! cannot lay is refused before planning. Without `--printer` nothing
//! changes (the golden tests pin that).

use crate::harness::proc::{assert_bad_input, text, vdpg};

/// The values of `;WIDTH:` and `;HEIGHT:` comments, each distinct once.
fn widths_and_heights(gcode: &str) -> (Vec<String>, Vec<String>) {
    let distinct = |tag: &str| {
        let mut v: Vec<String> = gcode
            .lines()
            .filter_map(|l| l.strip_prefix(tag))
            .map(str::to_owned)
            .collect();
        v.sort();
        v.dedup();
        v
    };
    (distinct(";WIDTH:"), distinct(";HEIGHT:"))
}

#[test]
fn a_04_nozzle_prints_the_mbb_with_a_035_road() {
    let dir = scratch!();
    // The stock 220 × 220 bed: the 240 mm beam goes on turned.
    let profile = "generic-175-04".to_owned();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb",
            "--printer",
            &profile,
            "-o",
            "f.gcode",
            "--summary",
            "s.json",
            "--no-metrics",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "road from printer generic-175-04 (nozzle 0.4 mm): d_sep 0.35, d_term 0.2, \
             seed_clearance 0.2, d_lin 0.1 mm"
        ),
        "{err}"
    );
    let gcode = std::fs::read_to_string(dir.join("f.gcode")).unwrap();
    let placement = vdpg::gcode::emit::read_placement(&gcode).unwrap();
    assert_eq!(
        placement.rotation_deg, 45.0,
        "turned diagonally onto the bed"
    );
    let (w, h) = widths_and_heights(&gcode);
    assert_eq!(w, ["0.350"]);
    // Target 0.35·sin 60° = 0.3031 (0.758 of the bore), fitted to the
    // 4 mm part: 14 layers of 0.286, none taller than the target.
    assert_eq!(h, ["0.286"]);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(s["road"]["from"], "printer");
    assert_eq!(s["road"]["nozzle_diameter"], 0.4);
    assert_eq!(s["road"]["explicit"], serde_json::json!([]));
    assert_eq!(s["plan"]["d_sep"], 0.35);
    assert_eq!(s["plan"]["d_step"], 1.0, "d_step keeps its default");

    // `vdpg metrics --printer` judges the file with the same road: the
    // turn undone, spacing at or above the 0.2 mm d_term in the G-code.
    let out = vdpg(
        &dir,
        &[
            "metrics",
            "--case",
            "mbb",
            "--gcode",
            "f.gcode",
            "--printer",
            &profile,
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let spacing = m["min_spacing"].as_f64().unwrap();
    assert!((0.2..0.25).contains(&spacing), "{spacing}");
    let align = m["alignment_error_deg"].as_f64().unwrap();
    assert!(
        align < 10.0,
        "the field and the turned-back roads agree: {align}"
    );
}

#[test]
fn a_12_nozzle_prints_the_mbb_with_a_105_road() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb",
            "--printer",
            "generic-175-12",
            "-o",
            "f.gcode",
            "--no-metrics",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(out.stderr.is_empty(), "--quiet: {}", text(&out));
    let gcode = std::fs::read_to_string(dir.join("f.gcode")).unwrap();
    assert_eq!(widths_and_heights(&gcode).0, ["1.050"]);
}

/// The default printer chosen by name derives Table 1's road: the same
/// bytes as no `--printer` at all.
#[test]
fn choosing_the_default_printer_changes_no_byte() {
    let dir = scratch!();
    let run = |extra: &[&str], out: &str| {
        let mut args = vec![
            "plan",
            "--case",
            "mbb",
            "-o",
            out,
            "--no-metrics",
            "--quiet",
        ];
        args.extend(extra);
        let o = vdpg(&dir, &args);
        assert!(o.status.success(), "{}", text(&o));
        std::fs::read(dir.join(out)).unwrap()
    };
    let chosen = run(&["--printer", "generic-175-08"], "chosen.gcode");
    assert!(chosen == run(&[], "default.gcode"));
}

#[test]
fn explicit_settings_win_over_the_printer() {
    let dir = scratch!();
    std::fs::write(dir.join("c.toml"), "[plan]\nd_lin = 0.15\n").unwrap();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--printer",
            "generic-175-04",
            "--config",
            "c.toml",
            "--set",
            "d_sep=0.4",
            "-o",
            "f.gcode",
            "--summary",
            "s.json",
            "--no-metrics",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "road from printer generic-175-04 (nozzle 0.4 mm): d_term 0.2, seed_clearance 0.2 \
             mm; set explicitly: d_sep 0.4, d_lin 0.15 mm"
        ),
        "{err}"
    );
    let gcode = std::fs::read_to_string(dir.join("f.gcode")).unwrap();
    assert_eq!(widths_and_heights(&gcode).0, ["0.400"]);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(s["road"]["explicit"], serde_json::json!(["d_lin", "d_sep"]));
    assert_eq!(
        s["road"]["derived"],
        serde_json::json!(["d_term", "seed_clearance"])
    );
    assert_eq!(
        (&s["plan"]["d_term"], &s["plan"]["d_lin"]),
        (&serde_json::json!(0.2), &serde_json::json!(0.15))
    );
}

/// Table 1's 0.7 mm road set explicitly on a 0.4 mm nozzle: refused before
/// planning (nothing planned, nothing written), naming the layer height
/// and the bore.
#[test]
fn an_explicit_road_the_nozzle_cannot_lay_is_refused_before_planning() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb",
            "--printer",
            "generic-175-04",
            "--set",
            "plan.d_sep=0.7",
            "-o",
            "f.gcode",
            "--svg",
            "f.svg",
        ],
    );
    assert_bad_input(&out, "d_sep 0.7 on a 0.4 mm nozzle", "not planning");
    let err = String::from_utf8_lossy(&out.stderr);
    // 0.7·sin 60° = 0.606, fitted to the 4 mm part: 7 layers of 0.571.
    for part in ["0.571", "0.4 mm nozzle", "taller than the nozzle bore"] {
        assert!(err.contains(part), "{part}: {err}");
    }
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("planned"),
        "{}",
        text(&out)
    );
    assert!(!dir.join("f.gcode").exists() && !dir.join("f.svg").exists());
}

/// Derived keys that clash with an explicit one name both.
#[test]
fn a_clash_with_the_derived_road_names_what_was_derived() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--printer",
            "generic-175-12",
            "--set",
            "d_sep=0.5",
            "--no-metrics",
        ],
    );
    assert_bad_input(
        &out,
        "d_sep 0.5 on a 1.2 mm nozzle",
        "derived from printer generic-175-12",
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("d_term (0.6)"));
}

/// `vdpg demo --printer`: the daemon and the streamer get the printer, so
/// the pipeline's G-code equals `vdpg plan --printer` of the same field.
#[test]
fn the_demo_passes_the_printer_to_daemon_and_streamer() {
    let p = crate::harness::rig::Pipeline::new(test_name!());
    let out = crate::harness::proc::vdpg_command()
        .args(["demo", "--out", "demo-out", "--prefix", p.prefix()])
        .args(["--timeout", "50", "--printer", "generic-175-12"])
        .current_dir(&p.dir)
        .output()
        .expect("spawn vdpg demo");
    assert!(out.status.success(), "{}", text(&out));
    let d = p.dir.join("demo-out");
    let out = vdpg(
        &d,
        &[
            "plan",
            "--field",
            "field.json",
            "--printer",
            "generic-175-12",
            "-o",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let want = std::fs::read_to_string(d.join("ref.gcode")).unwrap();
    let got = std::fs::read_to_string(d.join("mbb.gcode")).unwrap();
    assert_eq!(widths_and_heights(&got).0, ["1.050"]);
    assert!(got == want, "the demo's G-code differs from vdpg plan's");
    assert!(p.ipc_files().is_empty(), "{:?}", p.ipc_files());
}

/// The pipeline refuses the same road at start, before it opens anything.
#[test]
fn serve_and_stream_refuse_a_road_the_nozzle_cannot_lay_at_start() {
    let dir = scratch!();
    let prefix = format!("road{}", std::process::id());
    for cmd in [
        vec!["serve", "--prefix", &prefix],
        vec!["stream", "--prefix", &prefix, "-o", "x.gcode", "--once"],
    ] {
        let mut args = cmd.clone();
        args.extend(["--printer", "generic-175-04", "--set", "d_sep=0.7"]);
        let out = vdpg(&dir, &args);
        assert_bad_input(&out, cmd[0], "taller than the nozzle bore");
    }
    assert!(vdpg_ipc::transport::files_of_prefix(&prefix).is_empty());
}
