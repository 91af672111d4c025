//! `vdpg plan --compare --baseline-gcode`: the standard-slicer baseline is
//! laid on the planned layers, printed beside the plan, and written as
//! G-code with the same layer heights.

use crate::harness::fixtures::tilted_json;
use crate::harness::gcode::assert_safe_default;
use crate::harness::proc::{text, vdpg};

/// Z values of the layer changes (`;Z:` comments) of a vdpg G-code file.
fn layer_zs(gcode: &str) -> Vec<String> {
    gcode
        .lines()
        .filter_map(|l| l.strip_prefix(";Z:"))
        .map(str::to_owned)
        .collect()
}

#[test]
fn baseline_shares_the_plans_layers_and_prints_the_comparison() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--compare",
            "-o",
            "plan.gcode",
            "--baseline-gcode",
            "base.gcode",
            "--paths",
            "paths.json",
            "--summary",
            "summary.json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("field-aligned vs standard"), "{stdout}");
    for row in [
        "coverage",
        "overlap",
        "alignment error",
        "road within 10° of the field",
        "travel",
        "print time",
    ] {
        assert!(
            stdout.lines().any(|l| l.trim_start().starts_with(row)),
            "{row}: {stdout}"
        );
    }

    // The same layer Zs in both files, so the comparison is fair.
    let plan = std::fs::read_to_string(dir.join("plan.gcode")).unwrap();
    let base = std::fs::read_to_string(dir.join("base.gcode")).unwrap();
    assert_safe_default(&dir.join("plan.gcode"));
    assert_safe_default(&dir.join("base.gcode"));
    let zs = layer_zs(&plan);
    assert!(zs.len() >= 2, "{zs:?}");
    assert_eq!(layer_zs(&base), zs);

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let b = &summary["baseline"];
    let layers = b["layers"].as_array().unwrap();
    assert_eq!(layers.len(), zs.len());
    // Summary layer Zs are those of the planned paths.
    let paths: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("paths.json")).unwrap()).unwrap();
    let mut plan_zs: Vec<f64> = paths["paths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[0][2].as_f64().unwrap())
        .collect();
    plan_zs.sort_by(f64::total_cmp);
    plan_zs.dedup_by(|a, b| (*a - *b).abs() < 1e-3);
    for (l, z) in layers.iter().zip(&plan_zs) {
        assert!((l["z"].as_f64().unwrap() - z).abs() < 1e-3, "{l} vs {z}");
    }
    // The block's field is along +X: ±45° roads are 45° off on average,
    // the plan's roads follow it.
    let m = &b["metrics"];
    let base_err = m["alignment_error_deg"].as_f64().unwrap();
    assert!((base_err - 45.0).abs() < 0.5, "{base_err}");
    // The roads follow it; the linking connectors (at most 90° off) add
    // their share of the length.
    let plan_err = summary["metrics"]["alignment_error_deg"].as_f64().unwrap();
    let connectors = summary["link"]["stats"]["connector_length"]
        .as_f64()
        .unwrap();
    let total = summary["metrics"]["total_length"].as_f64().unwrap();
    assert!(connectors > 0.0, "nothing linked");
    let bound = 1.0 + 90.0 * connectors / total;
    assert!(plan_err < bound, "{plan_err} vs {bound}");
    // Roads in a layer are one road width (0.7) apart, layers 0.5 (the
    // 2 mm block's lattice: four layers, none taller than 0.606).
    let spacing = m["min_spacing"].as_f64().unwrap();
    assert!((spacing - 0.5).abs() < 1e-3, "{spacing}");

    // The baseline G-code reads back into its roads, one path each.
    let back = vdpg::gcode::read_toolpath(&base).unwrap();
    let roads: u64 = layers.iter().map(|l| l["roads"].as_u64().unwrap()).sum();
    assert_eq!(back.paths.len() as u64, roads);
    assert!(back.paths.iter().all(|p| p.len() == 2));
}

#[test]
fn baseline_gcode_without_compare_skips_its_metrics() {
    let dir = scratch!();
    std::fs::create_dir(dir.join("out")).unwrap();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--no-metrics",
            "--baseline-gcode",
            "out/base.gcode",
            "--summary",
            "summary.json",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(dir.join("out/base.gcode").exists());
    assert_safe_default(&dir.join("out/base.gcode"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["baseline"]["metrics"].is_null());
    assert!(summary["baseline"]["gcode"]["layers"].as_u64().unwrap() >= 2);
    let roads = |s: &serde_json::Value| -> u64 {
        s["baseline"]["layers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l["roads"].as_u64().unwrap())
            .sum()
    };
    let wide = roads(&summary);

    // Half the spacing: about twice the roads.
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--no-metrics",
            "--baseline-gcode",
            "out/base.gcode",
            "--baseline-spacing",
            "0.35",
            "--summary",
            "half.json",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let half: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("half.json")).unwrap()).unwrap();
    assert_eq!(half["baseline"]["spacing"].as_f64(), Some(0.35));
    let narrow = roads(&half);
    assert!(
        narrow > 2 * wide - wide / 5 && narrow < 2 * wide + wide / 5,
        "{wide} → {narrow}"
    );

    // A spacing of 0 is refused, naming the option.
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--no-metrics",
            "--baseline-gcode",
            "out/zero.gcode",
            "--baseline-spacing",
            "0",
            "--quiet",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("spacing must be"));
}

#[test]
fn export_stl_writes_the_closed_solid() {
    let dir = scratch!();
    std::fs::create_dir(dir.join("out")).unwrap();
    let out = vdpg(&dir, &["export-stl", "--case", "mbb", "-o", "out/mbb.stl"]);
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The optimiser's MBB: 218 solid elements of edge 4.
    assert!(stdout.contains("enclosed volume 13952.0 mm³"), "{stdout}");
    let bytes = std::fs::read(dir.join("out/mbb.stl")).unwrap();
    let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
    assert_eq!(bytes.len(), 84 + 50 * n);
    assert_eq!(n, 1544);
}

#[test]
fn metrics_offset_flag_explicit_fit_and_bad() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "-o",
            "b.gcode",
            "--no-metrics",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let gcode = std::fs::read_to_string(dir.join("b.gcode")).unwrap();
    assert_safe_default(&dir.join("b.gcode"));
    let off = vdpg::gcode::emit::read_offset(&gcode).unwrap();
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["metrics", "--case", "block", "--gcode", "b.gcode", "--json"];
        args.extend_from_slice(extra);
        let out = vdpg(&dir, &args);
        assert!(out.status.success(), "{}", text(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let recorded = run(&[]);
    let xyz = format!("{},{},{}", off.x, off.y, off.z);
    let explicit = run(&["--offset", &xyz]);
    assert_eq!(recorded, explicit);
    // The G-code's own figures: travel, filament, motion time.
    assert!(recorded["gcode"]["motion_time_seconds"].as_f64().unwrap() > 0.0);
    assert!(recorded["gcode"]["filament_length"].as_f64().unwrap() > 0.0);
    // The fit centres the roads on the block: XY as recorded, so the
    // alignment and coverage barely move.
    let fit = run(&["--offset", "fit"]);
    let (a, b) = (
        recorded["coverage"].as_f64().unwrap(),
        fit["coverage"].as_f64().unwrap(),
    );
    assert!((a - b).abs() < 0.05, "{a} vs {b}");
    let (a, b) = (
        recorded["alignment_error_deg"].as_f64().unwrap(),
        fit["alignment_error_deg"].as_f64().unwrap(),
    );
    assert!((a - b).abs() < 0.5, "{a} vs {b}");
    let out = vdpg(
        &dir,
        &[
            "metrics", "--case", "block", "--gcode", "b.gcode", "--offset", "1,2",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("three numbers"));
}

#[test]
fn a_non_planar_plan_has_no_baseline_but_its_other_outputs() {
    let dir = scratch!();
    // A solid block whose orientation climbs at 45° in XZ: paths change Z.
    std::fs::write(dir.join("tilted.json"), tilted_json()).unwrap();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "tilted.json",
            "--baseline-gcode",
            "base.gcode",
            "--summary",
            "summary.json",
            "--no-metrics",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("no baseline"), "{stdout}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not writing base.gcode") && err.contains("not planar"),
        "{err}"
    );
    assert!(dir.join("summary.json").exists() && !dir.join("base.gcode").exists());
}

#[test]
fn png_preview_is_a_png_of_the_svgs_size() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "block",
            "--svg",
            "p.svg",
            "--png",
            "p.png",
            "--colour-by",
            "alignment",
            "--no-metrics",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let png = std::fs::read(dir.join("p.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&png[12..16], b"IHDR");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    let svg = std::fs::read_to_string(dir.join("p.svg")).unwrap();
    let attr = |name: &str| -> f64 {
        let start = svg.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        svg[start..].split('"').next().unwrap().parse().unwrap()
    };
    assert_eq!(width as f64, attr("width").round());
    assert_eq!(height as f64, attr("height").round());
}
