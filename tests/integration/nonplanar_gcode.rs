//! `vdpg plan -o` of volumetric plans (issue 18 item 3): what the planar
//! emitter refuses is written as non-planar G-code for the printer's
//! machine, 3-axis or 5-axis, with the neutral toolpath (`--toolpath`) and
//! the figures on stdout and in `--summary`; what the machine cannot do is
//! refused as the planar refusal is (exit 3, the other outputs written).
//! `--planar-only` keeps the old refusal (`gcode_output.rs`).

use crate::harness::gcode::{assert_safe, volume_of_builtin};
use crate::harness::proc::{text, vdpg};
use std::path::Path;

/// The `G1` moves that extrude (an `E` word besides the axes), piece by
/// piece (`;vdpg:piece` comments), as their words.
fn pieces(gcode: &str) -> Vec<Vec<Vec<(char, f64)>>> {
    let mut out: Vec<Vec<Vec<(char, f64)>>> = Vec::new();
    for line in gcode.lines() {
        if line.starts_with(";vdpg:piece") {
            out.push(Vec::new());
            continue;
        }
        let code = line.split(';').next().unwrap().trim();
        let mut words = code.split_whitespace();
        if words.next() != Some("G1") {
            continue;
        }
        let words: Vec<(char, f64)> = words
            .map(|w| {
                let (a, n) = w.split_at(1);
                (a.chars().next().unwrap(), n.parse().unwrap())
            })
            .collect();
        let moves = words.iter().any(|(a, _)| "XYZ".contains(*a));
        if let (true, Some(piece)) = (
            moves && words.iter().any(|(a, _)| *a == 'E'),
            out.last_mut(),
        ) {
            piece.push(words);
        }
    }
    out
}

/// The toolpath's point lines as numbers, checking there are 8 of each
/// (`x y z i j k width height`) and the axis is a unit vector.
fn toolpath_points(path: &Path) -> Vec<[f64; 8]> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.starts_with("# vdpg toolpath 1: x y z i j k width height"),
        "{text}"
    );
    let points: Vec<[f64; 8]> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|w| w.parse().unwrap()).collect();
            v.try_into()
                .unwrap_or_else(|v: Vec<f64>| panic!("{} numbers in {l:?}", v.len()))
        })
        .collect();
    assert!(!points.is_empty(), "{text}");
    for p in &points {
        let n = (p[3] * p[3] + p[4] * p[4] + p[5] * p[5]).sqrt();
        assert!((n - 1.0).abs() < 1e-5, "axis not unit: {p:?}");
        assert!(p[6] > 0.0 && p[7] > 0.0, "{p:?}");
    }
    points
}

/// A small volumetric block, 5 × 3 × 2 elements of 1 mm whose roads climb
/// 20° along +x, as a JSON field file. (Measured 2026-12-24 on the 2-core
/// machine, `--printer generic-5axis-ac`: 0.2 s, 3.0 mm of 211 mm printed
/// in 8 pieces. Larger blocks take seconds to minutes while the 5-axis
/// ordering is being sped up; the `ramp` case takes about 24 s and prints
/// nothing, every road refused with nothing under it.)
fn write_climbing_block(path: &Path) {
    let a = 20f64.to_radians();
    let field = vdpg::cases::block(5, 3, 2, 1.0, vdpg::Vec3::new(a.cos(), 0.0, a.sin())).unwrap();
    std::fs::write(
        path,
        vdpg::fieldio::write_field(&field, vdpg::fieldio::Format::Json),
    )
    .unwrap();
}

fn summary(dir: &Path, name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
}

/// The `ramp` case (35° throughout) on a 3-axis printer: G-code is
/// written (exit 0) with roads whose Z climbs within a piece, and the
/// report says how much was printed and what was refused, and why.
#[test]
fn a_volumetric_plan_is_written_as_non_planar_gcode_on_a_3_axis_printer() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "ramp",
            "--printer",
            "generic-175-04",
            "--no-metrics",
            "-o",
            "ramp.gcode",
            "--toolpath",
            "ramp.txt",
            "--summary",
            "s.json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for said in [
        "is not planar",
        "writing non-planar G-code for a 3-axis machine",
        "road printed",
        "starts per metre",
        "refused: road",
        "print time",
    ] {
        assert!(stdout.contains(said), "{said:?} in\n{stdout}");
    }
    let gcode = std::fs::read_to_string(dir.join("ramp.gcode")).unwrap();
    assert!(gcode.contains("(non-planar, 3-axis)"), "{gcode}");
    assert_safe(&gcode, volume_of_builtin("generic-175-04"));
    let pieces = pieces(&gcode);
    assert!(!pieces.is_empty(), "{gcode}");
    for m in pieces.iter().flatten() {
        assert!(!m.iter().any(|(a, _)| "ABC".contains(*a)), "{m:?}");
    }
    // Z changes along a road: the roads climb, and so does the nozzle.
    let climbs = pieces.iter().any(|p| {
        let zs: Vec<f64> = p
            .iter()
            .filter_map(|m| m.iter().find(|(a, _)| *a == 'Z').map(|w| w.1))
            .collect();
        zs.windows(2).any(|w| (w[1] - w[0]).abs() > 0.05)
    });
    assert!(climbs, "no piece climbs:\n{gcode}");
    // 3-axis: the tool is always vertical.
    for p in toolpath_points(&dir.join("ramp.txt")) {
        assert_eq!(&p[3..6], &[0.0, 0.0, 1.0], "{p:?}");
        assert!((p[6] - 0.35).abs() < 1e-9, "road width is d_sep: {p:?}");
    }
    let s = summary(&dir, "s.json");
    let n = &s["nonplanar"];
    assert_eq!(n["written"], true, "{n}");
    assert_eq!(n["machine"], "3-axis", "{n}");
    let f = |k: &str| n[k].as_f64().unwrap_or_else(|| panic!("{k} in {n}"));
    let (length, printed, refused) = (f("length"), f("printed_length"), f("refused_length"));
    assert!(printed > 0.0 && refused > 0.0, "{n}");
    assert!(printed + refused <= length * (1.0 + 1e-9), "{n}");
    assert_eq!(f("max_tilt"), 0.0, "{n}");
    let first = &n["refused"][0];
    assert!(first["road"].is_u64() && first["at"].is_array(), "{first}");
    assert!(
        ["Unsupported", "Unordered"].contains(&first["why"].as_str().unwrap()),
        "{first}"
    );
    assert!(
        n["refused_stretches"].as_u64().unwrap() >= n["refused"].as_array().unwrap().len() as u64
    );
    // The planar emitter's refusal stays under "gcode".
    let planar = s["gcode"]["refused"].as_str().unwrap();
    assert!(planar.contains("not planar"), "{planar}");
}

/// A small volumetric block ([`write_climbing_block`]) on the 5-axis A/C
/// printer: `G1` moves carry A and C words, the tool tilts (by the roads'
/// slope, within the default 45°), and the toolpath has 8 numbers a point
/// with tilted axes.
#[test]
fn five_axis_gcode_has_rotary_words_and_the_toolpath_tilted_axes() {
    let dir = scratch!();
    write_climbing_block(&dir.join("f.json"));
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "f.json",
            "--printer",
            "generic-5axis-ac",
            "--no-metrics",
            "-o",
            "f.gcode",
            "--toolpath",
            "f.txt",
            "--summary",
            "s.json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("writing non-planar G-code for a 5-axis A/C machine"),
        "{stdout}"
    );
    let gcode = std::fs::read_to_string(dir.join("f.gcode")).unwrap();
    assert!(gcode.contains("(non-planar, 5-axis A/C)"), "{gcode}");
    let moves: Vec<_> = pieces(&gcode).into_iter().flatten().collect();
    assert!(!moves.is_empty(), "{gcode}");
    for m in &moves {
        for axis in ['X', 'Y', 'Z', 'A', 'C', 'E', 'F'] {
            assert!(m.iter().any(|(a, _)| *a == axis), "{axis} missing: {m:?}");
        }
    }
    assert!(
        moves
            .iter()
            .any(|m| m.iter().any(|&(a, v)| a == 'A' && v.abs() > 1.0)),
        "the table never tilts"
    );
    let points = toolpath_points(&dir.join("f.txt"));
    assert!(points.iter().any(|p| p[5] < 0.99), "no tilted tool axis");
    let n = &summary(&dir, "s.json")["nonplanar"];
    assert_eq!(n["written"], true, "{n}");
    assert_eq!(n["machine"], "5-axis A/C", "{n}");
    let tilt = n["max_tilt"].as_f64().unwrap();
    assert!(tilt > 1.0 && tilt <= 45.0 + 1e-6, "{n}");
}

/// A 5-axis profile whose table tilts only ±5° cannot hold the tool
/// normal to roads climbing 20°: the non-planar G-code is refused as the
/// planar one is (exit 3, the reason named, the other outputs written).
#[test]
fn a_machine_that_cannot_reach_a_pose_refuses_the_gcode_and_writes_the_rest() {
    let dir = scratch!();
    let text_of = vdpg::printer::BUILTIN_PRINTERS
        .iter()
        .find(|(n, _)| *n == "generic-5axis-ac")
        .unwrap()
        .1;
    let limited = text_of
        .replace("a_min = -90.0", "a_min = -5.0")
        .replace("a_max = 90.0", "a_max = 5.0");
    assert_ne!(limited, text_of);
    std::fs::write(dir.join("limited.toml"), limited).unwrap();
    write_climbing_block(&dir.join("f.json"));
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "f.json",
            "--printer",
            "limited.toml",
            "--no-metrics",
            "-o",
            "f.gcode",
            "--toolpath",
            "f.txt",
            "--paths",
            "f-paths.json",
            "--summary",
            "s.json",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not writing f.txt and f.gcode")
            && err.contains("no non-planar G-code could be written")
            && err.contains("outside [-5, 5]"),
        "{err}"
    );
    assert_eq!(
        err.matches("no pose reaches").count(),
        1,
        "said once: {err}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("no G-code:"));
    assert!(!dir.join("f.gcode").exists() && !dir.join("f.txt").exists());
    assert!(dir.join("f-paths.json").exists());
    let n = &summary(&dir, "s.json")["nonplanar"];
    assert_eq!(n["written"], false, "{n}");
    assert!(
        n["reason"].as_str().unwrap().contains("outside [-5, 5]"),
        "{n}"
    );
}

/// `--toolpath` of a planar plan: its G-code's roads, point for point,
/// with the vertical tool axis, the plan's road width and layer height.
#[test]
fn a_planar_plans_toolpath_is_its_gcodes_roads() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--no-metrics",
            "-q",
            "-o",
            "b.gcode",
            "--toolpath",
            "b.txt",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let gcode = std::fs::read_to_string(dir.join("b.gcode")).unwrap();
    let roads = vdpg::gcode::read_toolpath(&gcode).unwrap().paths;
    let points = toolpath_points(&dir.join("b.txt"));
    let expected: Vec<vdpg::Vec3> = roads.into_iter().flatten().collect();
    assert_eq!(points.len(), expected.len());
    for (p, q) in points.iter().zip(&expected) {
        assert!(
            (vdpg::Vec3::new(p[0], p[1], p[2]) - *q).length() < 1e-3,
            "{p:?} {q}"
        );
        assert_eq!(&p[3..6], &[0.0, 0.0, 1.0]);
        // The block's 2 mm in 4 layers of 0.5 mm, roads d_sep = 0.7 wide.
        assert_eq!((p[6], p[7]), (0.7, 0.5), "{p:?}");
    }
}

/// `vdpg plan --case ramp -o r.gcode` with `extra` flags, refused with
/// exit `code` before planning (nothing on stdout, no G-code): its stderr.
fn ramp_refused(dir: &Path, extra: &[&str], code: i32) -> String {
    let mut args = vec!["plan", "--case", "ramp", "-o", "r.gcode"];
    args.extend_from_slice(extra);
    let out = vdpg(dir, &args);
    assert_eq!(out.status.code(), Some(code), "{}", text(&out));
    assert!(
        out.stdout.is_empty(),
        "refused before planning: {}",
        text(&out)
    );
    assert!(!dir.join("r.gcode").exists());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `--max-tilt` is for 5-axis printers: refused, before planning, for a
/// 3-axis one; out of its range, refused by the parser.
#[test]
fn max_tilt_is_refused_on_a_3_axis_printer_and_out_of_range() {
    let dir = scratch!();
    let err = ramp_refused(&dir, &["--max-tilt", "30"], 3);
    assert!(
        err.contains("--max-tilt is for a 5-axis printer") && err.contains("generic-175-08"),
        "{err}"
    );
    let err = ramp_refused(
        &dir,
        &["--printer", "generic-5axis-ac", "--max-tilt", "95"],
        2,
    );
    assert!(err.contains("from 0 to 89"), "{err}");
}

/// `vdpg plan --case ramp --curved-layers` for `printer`, G-code to
/// `c.gcode` and the summary to `s.json`, with `extra` flags; it succeeds.
fn plan_curved_ramp(dir: &Path, printer: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "plan",
        "--case",
        "ramp",
        "--printer",
        printer,
        "--curved-layers",
        "--no-metrics",
        "-o",
        "c.gcode",
        "--summary",
        "s.json",
    ];
    args.extend_from_slice(extra);
    let out = vdpg(dir, &args);
    assert!(out.status.success(), "{}", text(&out));
    out
}

/// A `nonplanar` summary of a plan printed whole: all of the road, none
/// refused, one piece per road, and the road accounted for (printed +
/// refused + not laid).
fn assert_printed_whole(n: &serde_json::Value) {
    let f = |k: &str| n[k].as_f64().unwrap_or_else(|| panic!("{k} in {n}"));
    assert!(f("printed_length") > 0.999 * f("length"), "{n}");
    assert_eq!(f("refused_length"), 0.0, "{n}");
    assert_eq!(n["pieces"], n["roads"], "one piece per road: {n}");
    let accounted = f("printed_length") + f("refused_length") + f("unjoined_length");
    assert!((accounted - f("length")).abs() < 1e-6 * f("length"), "{n}");
}

/// `vdpg check --gcode c.gcode` for `printer` with 0.35 mm beads: its
/// summary.
fn check_gcode(dir: &Path, printer: &str) -> serde_json::Value {
    let out = vdpg(
        dir,
        &[
            "check",
            "--gcode",
            "c.gcode",
            "--printer",
            printer,
            "--bead-width",
            "0.35",
            "--summary",
            "check.json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    summary(dir, "check.json")
}

/// `--curved-layers` on the `ramp` case (35° throughout) and a 3-axis
/// printer: the layers tilt as far as the flat tip allows beside a road
/// laid before (7.3° less half a sample step: 5.7°), giving up 29.3° of the
/// field instead of 35°; every road is printed, one piece each, and the
/// independent checker, replaying the G-code, finds no collision and the
/// road supported all the way; `--colour-by order` draws the pieces in print order.
/// (Measured 2026-12-24: 148 roads, 7265.0 mm, 100 % printed in 148
/// pieces; the checker 0 collisions, 100 % supported.)
#[test]
fn curved_layers_print_the_ramp_whole_on_a_3_axis_printer() {
    let dir = scratch!();
    let out = plan_curved_ramp(
        &dir,
        "generic-175-04",
        &["--svg", "order.svg", "--colour-by", "order"],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("curved layers:"), "{stdout}");
    let s = summary(&dir, "s.json");
    assert_eq!(s["layout"]["kind"], "curved", "{s}");
    let slope = s["curved"]["max_slope_deg"].as_f64().unwrap();
    assert!((slope - 5.7).abs() < 0.05, "{s}");
    let given_up = s["curved"]["tilt_mean_deg"].as_f64().unwrap();
    assert!((given_up - (35.0 - slope)).abs() < 0.05, "{s}");
    let n = &s["nonplanar"];
    let f = |k: &str| n[k].as_f64().unwrap_or_else(|| panic!("{k} in {n}"));
    assert_eq!(n["machine"], "3-axis", "{n}");
    assert_printed_whole(n);
    let gcode = std::fs::read_to_string(dir.join("c.gcode")).unwrap();
    assert_safe(&gcode, volume_of_builtin("generic-175-04"));
    // The preview by print order: one polyline per printed piece, the
    // legend's ends the first and the last.
    let svg = std::fs::read_to_string(dir.join("order.svg")).unwrap();
    assert_eq!(
        svg.matches("<polyline").count() as u64,
        n["pieces"].as_u64().unwrap(),
        "{n}"
    );
    assert!(svg.contains(">order</text>") && svg.contains(">148</text>"));
    let c = check_gcode(&dir, "generic-175-04");
    assert_eq!(c["collisions"].as_array().map(Vec::len), Some(0), "{c}");
    assert_eq!(c["travel_collisions"], 0, "{c}");
    assert_fully_supported(&c);
    assert!(
        (c["length"].as_f64().unwrap() - f("printed_length")).abs() < 1e-3 * f("length"),
        "{c}"
    );
}

/// The same curved ramp on the 5-axis A/C machine: the tool axis normal to
/// each road (tilts up to the layers' 5.8°), its heading turning at most
/// 3° per sample, so where a road turns at a layer's edge the table does
/// not swing the part under the nozzle; every road printed in one piece,
/// and the checker, replaying the G-code through the kinematics, finds no
/// collision on roads or travels, every rotary value within its limits
/// and no reversal. (Measured 2026-12-24: 148 pieces, 7266.8 mm, 100 %;
/// largest rotary step 3.0°; the checker 0 collisions, 100 % supported.
/// Before the heading limit: 59 % printed in 10056 pieces, 1573
/// collisions.)
#[test]
fn curved_layers_print_the_ramp_whole_on_the_5_axis_machine() {
    let dir = scratch!();
    plan_curved_ramp(&dir, "generic-5axis-ac", &["--vtk-order", "order.vtk"]);
    let s = summary(&dir, "s.json");
    let n = &s["nonplanar"];
    // The pieces in print order for ParaView: one polyline each, the
    // order and bead height per point, the tilted tool axes.
    let vtk = std::fs::read_to_string(dir.join("order.vtk")).unwrap();
    let pieces = n["pieces"].as_u64().unwrap();
    assert!(
        vtk.contains(&format!("\nLINES {pieces} ")),
        "{}",
        &vtk[..200]
    );
    let after = |key: &str| vtk.split(key).nth(1).unwrap().lines().skip(1);
    let orders: Vec<u64> = after("SCALARS order int 1")
        .skip(1)
        .take_while(|l| !l.starts_with("SCALARS"))
        .map(|l| l.parse().unwrap())
        .collect();
    assert_eq!(orders.first(), Some(&0));
    assert_eq!(orders.last(), Some(&(pieces - 1)));
    assert!(orders.windows(2).all(|w| w[0] <= w[1]));
    let tilted = after("VECTORS tool_axis double")
        .map(|l| l.split(' ').nth(2).unwrap().parse::<f64>().unwrap())
        .filter(|&z| z < (5f64).to_radians().cos())
        .count();
    assert!(tilted > 0, "no axis tilted more than 5°");
    let f = |k: &str| n[k].as_f64().unwrap_or_else(|| panic!("{k} in {n}"));
    assert_eq!(n["machine"], "5-axis A/C", "{n}");
    assert_printed_whole(n);
    assert!(f("max_tilt") > 5.0, "the tool tilts with the layers: {n}");
    assert!(f("max_rotary_step") < 5.0, "{n}");
    let c = check_gcode(&dir, "generic-5axis-ac");
    assert_eq!(c["collisions"].as_array().map(Vec::len), Some(0), "{c}");
    assert_eq!(c["travel_collisions"], 0, "{c}");
    assert_eq!(
        (&c["axis_limit_violation_count"], &c["reversal_count"]),
        (&0.into(), &0.into()),
        "{c}"
    );
    assert_fully_supported(&c);
}

/// The checker found material or the bed under every point of the road.
fn assert_fully_supported(c: &serde_json::Value) {
    assert_eq!(c["unsupported_count"], 0, "{}", c["unsupported"]);
    assert_eq!(c["supported_share"].as_f64(), Some(1.0), "{c}");
}

/// An L standing in the x-z plane (a column two elements wide, an arm
/// along its top; 2 mm elements, two deep in y), its roads along x.
/// Upright (+z) the arm's 8 elements overhang; `--build-direction auto`
/// lays it flat (+y: nothing overhangs, nothing climbs, 4 mm tall) and
/// plans it turned, every road within the turned part's 4 mm; `+z` is the
/// field as given, byte for byte the same G-code as without the flag; a
/// direction that is not one is refused by name.
#[test]
fn build_direction_auto_lays_an_overhanging_l_flat() {
    let dir = scratch!();
    let (nx, ny, nz) = (6, 2, 4);
    let mut dens = Vec::new();
    for z in 0..nz {
        for _y in 0..ny {
            for x in 0..nx {
                dens.push(if x < 2 || z == nz - 1 { "1" } else { "0" });
            }
        }
    }
    let ori = vec!["[1,0,0]"; nx * ny * nz];
    std::fs::write(
        dir.join("l.json"),
        format!(
            r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":2.0,"origin":[0,0,0],"densities":[{}],"orientations":[{}]}}"#,
            dens.join(","),
            ori.join(",")
        ),
    )
    .unwrap();
    let plan = |extra: &[&str], name: &str| {
        let summary = format!("{name}.json");
        let gcode = format!("{name}.gcode");
        let paths = format!("{name}-paths.json");
        let mut args = vec![
            "plan",
            "--field",
            "l.json",
            "--no-metrics",
            "-o",
            &gcode,
            "--summary",
            &summary,
            "--paths",
            &paths,
        ];
        args.extend_from_slice(extra);
        let out = vdpg(&dir, &args);
        assert!(out.status.success(), "{}", text(&out));
        (out, summary)
    };
    let (out, s) = plan(&["--build-direction", "auto"], "auto");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("build direction: +y up (chosen of six"),
        "{stdout}"
    );
    let s = summary(&dir, &s);
    let b = &s["build_direction"];
    assert_eq!((&b["up"], &b["auto"]), (&"+y".into(), &true.into()), "{b}");
    let score = |up: &str| {
        b["scores"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["up"] == up)
            .cloned()
            .unwrap()
    };
    assert_eq!(score("+z")["overhanging_elements"], 8, "{b}");
    assert_eq!(score("+y")["overhanging_elements"], 0, "{b}");
    assert_eq!(score("+y")["height"], 4.0, "{b}");
    assert!(
        score("+x")["climb_mean_deg"].as_f64().unwrap() > 89.9,
        "{b}"
    );
    let paths: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("auto-paths.json")).unwrap())
            .unwrap();
    let top = paths["paths"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|p| p.as_array().unwrap())
        .map(|q| q[2].as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    assert!(top > 0.0 && top <= 4.0 + 1e-9, "roads up to {top} mm");
    plan(&["--build-direction", "+z"], "z");
    plan(&[], "given");
    assert_eq!(
        std::fs::read(dir.join("z.gcode")).unwrap(),
        std::fs::read(dir.join("given.gcode")).unwrap()
    );
    let out = vdpg(
        &dir,
        &["plan", "--field", "l.json", "--build-direction", "up"],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not a build direction"));
}

/// `--fill-layers` takes 0 to 10 (how many beads of filler may stack in a
/// hole under a road) and says so when given more; it has no meaning with
/// `--planar-only`, which is refused with it by name. Both before any
/// planning.
#[test]
fn fill_layers_out_of_range_or_with_planar_only_is_refused_by_name() {
    let dir = scratch!();
    let err = ramp_refused(&dir, &["--fill-layers", "11"], 2);
    assert!(
        err.contains("'--fill-layers <N>'") && err.contains("0..=10"),
        "{err}"
    );
    let err = ramp_refused(&dir, &["--fill-layers", "2", "--planar-only"], 2);
    assert!(err.contains("'--planar-only'"), "{err}");
}
