//! The MBB case's G-code end to end: printable (Z, build volume, E),
//! readable back into the plan's paths and figures, and parsed by an
//! independent reader (Printrun's `gcoder`) when one is installed.

use crate::harness::fixtures::tilted_json;
use crate::harness::gcode::{assert_safe, volume_of_profile};
use crate::harness::proc::{text, vdpg};
use std::path::Path;
use std::process::Command;

/// The default profile with absolute E, written into `dir`.
fn absolute_e_profile(dir: &Path) -> String {
    let text = vdpg::printer::BUILTIN_PRINTERS
        .iter()
        .find(|(n, _)| *n == vdpg::printer::DEFAULT_PRINTER)
        .unwrap()
        .1;
    let changed = text.replace("absolute_e = false", "absolute_e = true");
    assert_ne!(changed, text);
    std::fs::write(dir.join("abs.toml"), changed).unwrap();
    "abs.toml".to_owned()
}

/// Machine position (X, Y, Z, E) after every line, with the line's code,
/// following G90/G91, M82/M83 and G92 (this file's own small reader).
fn trace(gcode: &str) -> Vec<(String, [f64; 4])> {
    let (mut pos, mut rel_xyz, mut rel_e) = ([0.0f64; 4], false, false);
    let mut out = Vec::new();
    for line in gcode.lines() {
        let code = line.split(';').next().unwrap().trim().to_owned();
        let mut words = code.split_whitespace();
        match words.next().unwrap_or("") {
            "G90" => (rel_xyz, rel_e) = (false, false),
            "G91" => (rel_xyz, rel_e) = (true, true),
            "M82" => rel_e = false,
            "M83" => rel_e = true,
            "G92" => {
                for w in words {
                    if let Some(e) = w.strip_prefix('E') {
                        pos[3] = e.parse().unwrap();
                    }
                }
            }
            "G0" | "G1" => {
                for w in words {
                    let (a, n) = w.split_at(1);
                    let n: f64 = n.parse().unwrap();
                    let i = match a {
                        "X" => 0,
                        "Y" => 1,
                        "Z" => 2,
                        "E" => 3,
                        _ => continue,
                    };
                    let rel = if i == 3 { rel_e } else { rel_xyz };
                    pos[i] = if rel { pos[i] + n } else { n };
                }
            }
            _ => {}
        }
        out.push((code, pos));
    }
    out
}

#[test]
fn mbb_gcode_is_printable_and_reads_back_as_the_plan() {
    let dir = scratch!();
    std::fs::create_dir(dir.join("out")).unwrap();
    let profile = absolute_e_profile(&dir);
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb",
            "--printer",
            &profile,
            "-o",
            "out/mbb.gcode",
            "--paths",
            "out/paths.json",
            "--summary",
            "out/summary.json",
            "--vtk",
            "out/mbb.vtk",
            "--no-metrics",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    vtk_has_layers_and_ids(&std::fs::read_to_string(dir.join("out/mbb.vtk")).unwrap());
    let gcode = std::fs::read_to_string(dir.join("out/mbb.gcode")).unwrap();
    assert_safe(
        &gcode,
        volume_of_profile(&std::fs::read_to_string(dir.join(&profile)).unwrap()),
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap())
            .unwrap();
    let report = &summary["gcode"];
    assert!(gcode.contains("M82"));

    // Build volume of the profile: 300 × 300 × 400 mm.
    let (bx, by, bz) = (300.0, 300.0, 400.0);
    let mut layer_z = 0.0f64;
    let mut last_e = 0.0f64;
    let mut retracts = 0;
    let mut layer_changes = 0;
    let mut extrusions = 0;
    for (code, [x, y, z, e]) in trace(&gcode) {
        let moves = code.starts_with("G0") || code.starts_with("G1");
        if moves {
            // Z is monotone: no move, travel or extrusion, goes below the
            // layer being printed.
            assert!(
                z >= layer_z - 1e-9,
                "{code} goes below the layer at {layer_z}"
            );
            assert!(
                (0.0..=bx).contains(&x) && (0.0..=by).contains(&y) && (0.0..=bz).contains(&z),
                "{code} leaves the build volume: {x} {y} {z}"
            );
        }
        let extrudes = code.starts_with("G1 X") && code.contains(" E");
        if extrudes {
            assert!(z >= layer_z - 1e-9, "Z decreased to {z} on {code}");
            layer_z = z;
            extrusions += 1;
        }
        if code.starts_with("G92") {
            layer_changes += 1;
        } else if e < last_e - 1e-12 {
            // Within an absolute-E layer, only a retraction lowers E.
            assert!(
                code.starts_with("G1 E") && !code.contains('X'),
                "E decreased on {code}"
            );
            retracts += 1;
        }
        last_e = e;
    }
    assert_eq!(retracts as u64, report["retractions"].as_u64().unwrap());
    // One G92 E0 after the mode is set, then one per layer.
    assert_eq!(
        layer_changes as u64,
        1 + report["layers"].as_u64().unwrap(),
        "G92 count"
    );
    assert!(extrusions > 1000);

    // Read back: the same number of paths as the plan.
    let back = vdpg::gcode::read_toolpath(&gcode).unwrap();
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/paths.json")).unwrap())
            .unwrap();
    let n_plan = plan["paths"].as_array().unwrap().len();
    assert_eq!(back.paths.len(), n_plan);
    assert_eq!(report["paths"].as_u64().unwrap() as usize, n_plan);
    let fil = report["filament_length"].as_f64().unwrap();
    assert!(
        (back.filament_length - fil).abs() < 1e-3 * fil,
        "{} vs {fil}",
        back.filament_length
    );
    // The ordered travel is shorter than the input order's.
    let t = report["travel"]["length"].as_f64().unwrap();
    assert!(t <= report["travel_input_order"]["length"].as_f64().unwrap());
    assert!(t <= report["travel_greedy"]["length"].as_f64().unwrap());

    // Our metrics on the G-code agree with the plan's.
    let metrics = |flag: &str, file: &str| -> serde_json::Value {
        let out = vdpg(&dir, &["metrics", "--case", "mbb", flag, file, "--json"]);
        assert!(out.status.success(), "{}", text(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let from_plan = metrics("--paths", "out/paths.json");
    let from_gcode = metrics("--gcode", "out/mbb.gcode");
    assert_eq!(from_gcode["path_count"], from_plan["path_count"]);
    for (key, tol) in [
        ("coverage", 0.002),
        ("overlap", 0.002),
        ("total_length", 1.0),
        ("min_spacing", 0.003),
    ] {
        let (a, b) = (
            from_plan[key].as_f64().unwrap(),
            from_gcode[key].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= tol, "{key}: plan {a} vs G-code {b}");
    }
    // The written roads keep d_term (0.4), linked roads against their own
    // far parts included.
    let written = from_gcode["min_spacing"].as_f64().unwrap();
    assert!(written >= 0.4, "G-code spacing {written}");

    printrun_agrees(&dir.join("out/mbb.gcode"), report);
}

/// The VTK file: point and cell counts agree, `layer` takes the values
/// 0..7 (the MBB case's 7 layers), `path_id` 0..1134 (its linked roads).
fn vtk_has_layers_and_ids(vtk: &str) {
    let lines: Vec<&str> = vtk.lines().collect();
    let header = |key: &str| -> (usize, Vec<usize>) {
        let i = lines.iter().position(|l| l.starts_with(key)).unwrap();
        let nums = lines[i]
            .split_whitespace()
            .skip(1)
            .filter_map(|w| w.parse().ok())
            .collect();
        (i, nums)
    };
    let (_, pts) = header("POINTS ");
    let (li, cells) = header("LINES ");
    assert_eq!(cells[0], 1134);
    let mut total = 0;
    for l in &lines[li + 1..li + 1 + cells[0]] {
        let n: usize = l.split_whitespace().next().unwrap().parse().unwrap();
        assert_eq!(l.split_whitespace().count(), n + 1);
        total += n;
    }
    assert_eq!(total, pts[0]);
    assert_eq!(cells[1], total + cells[0]);
    let scalars = |name: &str| -> Vec<i64> {
        let i = lines
            .iter()
            .position(|l| *l == format!("SCALARS {name} int 1"))
            .unwrap();
        lines[i + 2..i + 2 + total]
            .iter()
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let mut layers = scalars("layer");
    layers.dedup();
    let mut distinct = layers.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct, (0..7).collect::<Vec<i64>>());
    let ids = scalars("path_id");
    assert_eq!((ids[0], ids[total - 1]), (0, 1133));
}

/// Printrun's `gcoder` (PyPI `printrun`, `pip install --no-deps printrun`)
/// parses the file; its layer heights, bounds and filament agree with ours.
/// Skips, saying so, when python3 or printrun is missing, except under
/// `CI=true` (`.ci/run` installs printrun 2.2.0), where that fails.
fn printrun_agrees(file: &Path, report: &serde_json::Value) {
    let in_ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let skip = |why: String| {
        assert!(!in_ci, "CI=true but the Printrun check cannot run: {why}");
        eprintln!("SKIPPED the Printrun check: {why}");
    };
    let script = r#"
import json, sys
from printrun import gcoder
g = gcoder.GCode(open(sys.argv[1]).read().splitlines())
print(json.dumps({"zs": sorted(g.all_zs), "filament": g.filament_length,
  "x": [g.xmin, g.xmax], "y": [g.ymin, g.ymax], "z": [g.zmin, g.zmax],
  "lines": len(g.lines)}))
"#;
    let out = match Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(file)
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            skip(format!("cannot run python3 ({e})"));
            return;
        }
    };
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        if err.contains("No module named 'printrun'") {
            skip("python3 has no printrun (pip install --no-deps printrun==2.2.0)".to_owned());
            return;
        }
        panic!("Printrun's gcoder failed on our G-code:\n{err}");
    }
    let g: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let zs = g["zs"].as_array().unwrap();
    assert_eq!(zs.len() as u64, report["layers"].as_u64().unwrap(), "{g}");
    let fil = report["filament_length"].as_f64().unwrap();
    let pf = g["filament"].as_f64().unwrap();
    assert!(
        (pf - fil).abs() < 1e-3 * fil,
        "printrun filament {pf} vs {fil}"
    );
    for (axis, max) in [("x", 300.0), ("y", 300.0), ("z", 400.0)] {
        let r = g[axis].as_array().unwrap();
        let (lo, hi) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
        assert!(lo >= 0.0 && hi <= max, "printrun {axis} range {lo}..{hi}");
    }
}

/// `--planar-only`: a volumetric plan's G-code (and toolpath) is refused
/// as before non-planar G-code was written (`nonplanar_gcode.rs`), with
/// the reason; the other outputs are written.
#[test]
fn planar_only_refuses_non_planar_plans_but_writes_other_outputs() {
    let dir = scratch!();
    std::fs::create_dir(dir.join("out")).unwrap();
    // A solid block whose orientation climbs at 45° in XZ: paths change Z.
    std::fs::write(dir.join("tilted.json"), tilted_json()).unwrap();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "tilted.json",
            "--planar-only",
            "-o",
            "out/t.gcode",
            "--toolpath",
            "out/t.txt",
            "--paths",
            "out/t.json",
            "--svg",
            "out/t.svg",
            "--no-metrics",
            "--quiet",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not planar") && err.contains("planar plans only"),
        "{err}"
    );
    assert!(dir.join("out/t.json").exists() && dir.join("out/t.svg").exists());
    assert!(!dir.join("out/t.gcode").exists() && !dir.join("out/t.txt").exists());
}

#[test]
fn printer_profiles_by_name_and_refusals() {
    let dir = scratch!();
    let out = vdpg(&dir, &["printers"]);
    assert!(out.status.success(), "{}", text(&out));
    let list = String::from_utf8_lossy(&out.stdout);
    for name in [
        "generic-175-04",
        "generic-175-08 (default)",
        "generic-175-12",
    ] {
        assert!(list.contains(name), "{list}");
    }
    // Table 1's 0.61 mm layers are too tall for a 0.4 mm nozzle (set
    // explicitly: a chosen printer otherwise derives a road that suits it).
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
            "x.gcode",
            "--no-metrics",
            "--quiet",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("taller than the nozzle"), "{err}");
    // An unknown name lists the built-in ones.
    let out = vdpg(
        &dir,
        &["plan", "--case", "mbb", "--printer", "nope", "--quiet"],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("generic-175-08"));
}

/// The independent checker (`vdpg::print::check`) replays the G-code of
/// the planar multi-layer cases with the default head (a 40° cone 5 mm
/// tall, a 25 mm body): printed layer by layer, the head meets nothing
/// printed, and at least 99 % of the road has material or the bed under
/// it.
#[test]
fn planar_gcode_passes_the_independent_checker() {
    use vdpg::print::check::{check, Bead, CheckSettings, Head};
    let dir = scratch!();
    for case in ["mbb", "mbb-thick"] {
        let out = vdpg(
            &dir,
            &[
                "plan",
                "--case",
                case,
                "-o",
                &format!("{case}.gcode"),
                "--no-metrics",
                "-q",
            ],
        );
        assert!(out.status.success(), "{}", text(&out));
        let gcode = std::fs::read_to_string(dir.join(format!("{case}.gcode"))).unwrap();
        let toolpath = vdpg::gcode::read_toolpath(&gcode).unwrap();
        let mut levels: Vec<f64> = toolpath.paths.iter().flatten().map(|p| p.z).collect();
        levels.sort_by(f64::total_cmp);
        levels.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        let height = if levels.len() > 1 {
            levels[1] - levels[0]
        } else {
            levels[0]
        };
        let bead = Bead {
            width: vdpg::PlanParams::default().d_sep(),
            height,
        };
        let r = check(
            &toolpath.paths,
            &Head::default(),
            bead,
            &CheckSettings::default(),
        );
        eprintln!(
            "{case}: {} layers, {:.1} mm of road, {} collisions, supported {:.4}",
            levels.len(),
            r.length,
            r.collisions.len(),
            r.supported_share()
        );
        assert!(
            r.collisions.is_empty(),
            "{case}: {:?}",
            &r.collisions[..r.collisions.len().min(5)]
        );
        assert_eq!(r.clear_length, r.length);
        // Measured 2026-12-24: 99.09 % (mbb), 99.73 % (mbb-thick); the
        // rest are road ends over the layer below's edge.
        assert!(
            r.supported_share() >= 0.99,
            "{case}: {}",
            r.supported_share()
        );
    }
}
