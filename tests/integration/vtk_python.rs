//! Fields written by VTK's own Python writers and by pyvista
//! (`tests/fixtures/vtk/`, made by `make_fields.py` from `mbb.json`) read as the same field and plan
//! to the same figures as the JSON. CI regenerates the files with a freshly
//! installed `vtk` into `$VDPG_PY_VTK_DIR`; there a missing file fails the
//! test instead of skipping it.

use crate::harness::proc::{assert_bad_input, text, vdpg};
use std::path::{Path, PathBuf};
use vdpg::fieldio::{read_field, Format, ReadOptions};
use vdpg::OrientationField;

/// The files `make_fields.py` writes that hold the MBB field exactly, as
/// cell data.
const FILES: [&str; 9] = [
    "vtk_default.vti",
    "vtk_raw.vti",
    "vtk_binary32.vti",
    "vtk_bigendian.vti",
    "vtk_ascii.vti",
    "vtk_binary.vtk",
    "vtk_rectilinear.vtk",
    "pyvista.vti",
    "pyvista.vtk",
];

/// VTK's legacy ASCII writer prints 11 significant digits, so this file is
/// the field to about 1e-11, not bit for bit.
const ROUNDED: &str = "vtk_ascii.vtk";

/// Asserts `got` is `want` up to VTK's 11-digit ASCII rounding.
fn assert_close(got: &OrientationField, want: &OrientationField, name: &str) {
    assert_eq!(got.grid(), want.grid(), "{name}");
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-10 * b.abs().max(1e-3);
    for (i, (a, b)) in got.densities().iter().zip(want.densities()).enumerate() {
        assert!(close(*a, *b), "{name}: density {i}: {a} vs {b}");
    }
    for (i, (a, b)) in got
        .orientations()
        .iter()
        .zip(want.orientations())
        .enumerate()
    {
        assert!(
            (*a - *b).length() <= 1e-10,
            "{name}: orientation {i}: {a} vs {b}"
        );
    }
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vtk")
}

fn read(path: &Path) -> OrientationField {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let format = Format::from_path(path).unwrap();
    read_field(&bytes, format, &ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn json_field() -> OrientationField {
    read(&fixtures().join("mbb.json"))
}

/// The directory of freshly written Python files: `$VDPG_PY_VTK_DIR`, which
/// must exist under CI; `None` (skip) on a developer machine without it.
fn fresh_dir() -> Option<PathBuf> {
    match std::env::var_os("VDPG_PY_VTK_DIR") {
        Some(d) => Some(PathBuf::from(d)),
        None if std::env::var("CI").is_ok_and(|v| v == "true") => panic!(
            "CI=true but VDPG_PY_VTK_DIR is not set: .ci/run must install vtk and run \
             tests/fixtures/vtk/make_fields.py"
        ),
        None => {
            eprintln!("VDPG_PY_VTK_DIR not set: fresh Python VTK files not checked");
            None
        }
    }
}

#[test]
fn committed_python_vtk_files_read_as_the_json_field() {
    let want = json_field();
    assert_eq!(want.grid().dims(), [60, 8, 1]);
    assert!(
        want == vdpg::cases::mbb(0.5).unwrap(),
        "mbb.json is the built-in case"
    );
    for name in FILES {
        assert!(read(&fixtures().join(name)) == want, "{name} differs");
    }
    assert_close(&read(&fixtures().join(ROUNDED)), &want, ROUNDED);
}

#[test]
fn freshly_written_python_vtk_files_read_as_the_json_field() {
    let Some(dir) = fresh_dir() else { return };
    let want = json_field();
    for name in FILES {
        let path = dir.join(name);
        assert!(path.is_file(), "{} missing", path.display());
        assert!(read(&path) == want, "{} differs", path.display());
    }
    assert_close(&read(&dir.join(ROUNDED)), &want, ROUNDED);
}

/// Plans `field` through the binary and returns the summary's `stats` and
/// `metrics` (everything but timings and the source name).
fn plan_figures(dir: &Path, field: &Path, tag: &str) -> serde_json::Value {
    let summary = format!("{tag}.summary.json");
    let out = vdpg(
        dir,
        &[
            "plan",
            "--field",
            field.to_str().unwrap(),
            "--summary",
            &summary,
            "-q",
        ],
    );
    assert!(out.status.success(), "{tag}: {}", text(&out));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(&summary)).unwrap()).unwrap();
    serde_json::json!({ "stats": s["stats"], "metrics": s["metrics"], "gcode": s["gcode"] })
}

#[test]
fn a_python_written_vti_plans_to_the_same_figures_as_the_json() {
    let dir = scratch!();
    let vti = match fresh_dir() {
        Some(d) => d.join("vtk_default.vti"),
        None => fixtures().join("vtk_default.vti"),
    };
    let json = plan_figures(&dir, &fixtures().join("mbb.json"), "json");
    let vtk = plan_figures(&dir, &vti, "vti");
    assert!(json["metrics"]["path_count"].as_u64().unwrap() > 50);
    assert_eq!(json, vtk);
}

#[test]
fn point_data_is_refused_with_a_hint() {
    let dir = scratch!();
    let file = match fresh_dir() {
        Some(d) => d.join("vtk_points.vti"),
        None => fixtures().join("vtk_points.vti"),
    };
    let out = vdpg(&dir, &["plan", "--field", file.to_str().unwrap(), "-q"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("point data") && err.contains("Point Data to Cell Data"),
        "{err}"
    );
}

#[test]
fn convert_round_trips_through_every_format() {
    let dir = scratch!();
    let mut from = fixtures().join("mbb.json");
    for (i, ext) in ["vti", "vdpg", "vtk", "json"].iter().enumerate() {
        let to = dir.join(format!("step{i}.{ext}"));
        let out = vdpg(
            &dir,
            &[
                "convert",
                "--field",
                from.to_str().unwrap(),
                "-o",
                to.to_str().unwrap(),
            ],
        );
        assert!(out.status.success(), "{ext}: {}", text(&out));
        from = to;
    }
    assert_eq!(
        std::fs::read(&from).unwrap(),
        std::fs::read(fixtures().join("mbb.json")).unwrap(),
        "JSON → vti → vdpg → vtk → JSON is byte-identical"
    );
    let out = vdpg(&dir, &["convert", "--case", "mbb", "-o", "x.vtu"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains(".vti"));
    std::fs::write(dir.join("bad.vdpg"), b"{\"nx\": 1}").unwrap();
    let out = vdpg(&dir, &["plan", "--field", "bad.vdpg", "-q"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("looks like JSON"));
}

#[test]
fn vtk_reads_the_files_vdpg_writes_exactly() {
    // Where the Python files are fresh, VTK is installed: let it read ours.
    if fresh_dir().is_none() {
        return;
    }
    use vdpg::fieldio::{write_field_opt, WriteOptions};
    use vdpg::vtk::{legacy::LegacyEncoding, xml::VtiEncoding};
    let dir = scratch!();
    let field = json_field();
    let mut files = Vec::new();
    for (i, vti) in [
        VtiEncoding::Ascii,
        VtiEncoding::Base64,
        VtiEncoding::Base64Zlib,
    ]
    .into_iter()
    .enumerate()
    {
        let o = WriteOptions {
            vti,
            ..Default::default()
        };
        files.push((
            format!("ours{i}.vti"),
            write_field_opt(&field, Format::Vti, &o),
        ));
    }
    for (i, vtk) in [LegacyEncoding::Ascii, LegacyEncoding::Binary]
        .into_iter()
        .enumerate()
    {
        let o = WriteOptions {
            vtk,
            ..Default::default()
        };
        files.push((
            format!("ours{i}.vtk"),
            write_field_opt(&field, Format::Vtk, &o),
        ));
    }
    let mut args = vec![
        fixtures().join("check_vdpg_files.py").display().to_string(),
        fixtures().join("mbb.json").display().to_string(),
    ];
    for (name, bytes) in &files {
        std::fs::write(dir.join(name), bytes).unwrap();
        args.push(dir.join(name).display().to_string());
    }
    let out = std::process::Command::new("python3")
        .args(&args)
        .output()
        .expect("spawn python3");
    assert!(out.status.success(), "{}", text(&out));
}

/// `vti` (ASCII) with its first density value replaced by `nan`.
fn first_density_nan(vti: &str) -> String {
    let array = vti.find("Name=\"density\"").expect("a density array");
    let start = array + vti[array..].find('>').expect("the array's tag ends") + 1;
    let from = start + vti[start..].find(|c: char| !c.is_whitespace()).unwrap();
    let to = from
        + vti[from..]
            .find(char::is_whitespace)
            .unwrap_or(vti.len() - from);
    format!("{}nan{}", &vti[..from], &vti[to..])
}

#[test]
fn bad_field_files_fail_with_code_3_and_say_what_is_wrong() {
    let dir = scratch!();
    let field = json_field();
    let snap = vdpg::fieldio::write_field(&field, Format::Snapshot);
    let mut newer = snap.clone();
    newer[8..12].copy_from_slice(&7u32.to_le_bytes());
    let mut corrupt = snap.clone();
    corrupt[100] ^= 0x40;
    let vtk = String::from_utf8(vdpg::fieldio::write_field_opt(
        &field,
        Format::Vtk,
        &vdpg::fieldio::WriteOptions {
            vtk: vdpg::vtk::legacy::LegacyEncoding::Ascii,
            ..Default::default()
        },
    ))
    .unwrap();
    let vti = String::from_utf8(vdpg::fieldio::write_field_opt(
        &field,
        Format::Vti,
        &vdpg::fieldio::WriteOptions {
            vti: vdpg::vtk::xml::VtiEncoding::Ascii,
            ..Default::default()
        },
    ))
    .unwrap();
    let cases: Vec<(&str, Vec<u8>, &[&str], &str)> = vec![
        ("newer.vdpg", newer, &[], "version 7 is newer"),
        ("corrupt.vdpg", corrupt, &[], "checksum mismatch"),
        (
            "short.vdpg",
            snap[..snap.len() / 2].to_vec(),
            &[],
            "truncated",
        ),
        (
            "aniso.vtk",
            vtk.replace("SPACING 4 4 4", "SPACING 4 4 2").into_bytes(),
            &[],
            "not equal on all axes",
        ),
        (
            "nan.vti",
            first_density_nan(&vti).into_bytes(),
            &[],
            "is not finite",
        ),
        (
            "dims.vtk",
            vtk.replace("DIMENSIONS 61 9 2", "DIMENSIONS 61 9 3")
                .into_bytes(),
            &[],
            "CELL_DATA 480, but DIMENSIONS 61 9 3 give 960 cells",
        ),
        (
            "named.vti",
            vti.clone().into_bytes(),
            &["--density-array", "xPhys"],
            "looked for \"xPhys\"; the file has \"density\" (1 components)",
        ),
    ];
    for (name, bytes, extra, needle) in cases {
        std::fs::write(dir.join(name), bytes).unwrap();
        let mut args = vec!["plan", "--field", name, "-q"];
        args.extend_from_slice(extra);
        assert_bad_input(&vdpg(&dir, &args), name, needle);
    }
    // An explicit name picks a non-default array.
    let renamed = vti.replace("Name=\"density\"", "Name=\"TopOpt density\"");
    std::fs::write(dir.join("renamed.vti"), renamed).unwrap();
    let out = vdpg(
        &dir,
        &[
            "convert",
            "--field",
            "renamed.vti",
            "--density-array",
            "TopOpt density",
            "-o",
            "renamed.json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        std::fs::read(dir.join("renamed.json")).unwrap(),
        std::fs::read(fixtures().join("mbb.json")).unwrap()
    );
}
