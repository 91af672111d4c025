//! The `vdpg` binary end to end: outputs, exit codes, error messages.

use crate::harness::fixtures::{block_json, write_block};
use crate::harness::gcode::assert_safe_default;
use crate::harness::proc::{assert_bad_input, text, vdpg};

#[test]
fn plan_builtin_mbb_writes_every_output() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--mkdir",
            "--case",
            "mbb",
            "--paths",
            "out/paths.json",
            "--svg",
            "out/preview.svg",
            "--gcode",
            "out/plan.gcode",
            "--summary",
            "out/summary.json",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        out.stdout.is_empty(),
        "--quiet prints nothing: {}",
        text(&out)
    );
    let paths: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/paths.json")).unwrap())
            .unwrap();
    let list = paths["paths"].as_array().expect("paths array");
    assert!(list.len() > 50, "{} paths", list.len());
    for p in list {
        let pts = p.as_array().unwrap();
        assert!(pts.len() >= 2);
        for q in pts {
            assert_eq!(q.as_array().unwrap().len(), 3);
        }
    }
    let svg = std::fs::read_to_string(dir.join("out/preview.svg")).unwrap();
    assert!(
        svg.starts_with("<?xml") || svg.starts_with("<svg"),
        "{}",
        &svg[..80.min(svg.len())]
    );
    assert!(svg.contains("<polyline"));
    let gcode = std::fs::read_to_string(dir.join("out/plan.gcode")).unwrap();
    assert_safe_default(&dir.join("out/plan.gcode"));
    assert!(gcode.lines().filter(|l| l.starts_with("G1")).count() > 100);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap())
            .unwrap();
    let min = summary["metrics"]["min_spacing"]
        .as_f64()
        .expect("min spacing");
    assert!(min >= 0.4 - 1e-9, "min spacing {min}");

    // The metrics subcommand reads the plan back and agrees.
    let out = vdpg(
        &dir,
        &[
            "metrics",
            "--case",
            "mbb",
            "--paths",
            "out/paths.json",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["path_count"], summary["metrics"]["path_count"]);
    let c1 = m["coverage"].as_f64().unwrap();
    let c0 = summary["metrics"]["coverage"].as_f64().unwrap();
    assert!((c1 - c0).abs() < 1e-9, "{c1} vs {c0}");

    // And from the G-code: the same paths, so the same path count.
    let out = vdpg(
        &dir,
        &[
            "metrics",
            "--case",
            "mbb",
            "--gcode",
            "out/plan.gcode",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let g: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(g["path_count"], summary["metrics"]["path_count"]);
    let cg = g["coverage"].as_f64().unwrap();
    assert!(
        (cg - c0).abs() < 0.002,
        "coverage from G-code {cg} vs plan {c0}"
    );
}

#[test]
fn plan_reads_a_field_file() {
    let dir = scratch!();
    std::fs::write(dir.join("f.json"), block_json(4, 2, 1, 2.0, None)).unwrap();
    let out = vdpg(&dir, &["plan", "--field", "f.json", "--paths", "p.json"]);
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("paths planned"), "{stdout}");
    assert!(stdout.contains("coverage"), "{stdout}");
}

#[test]
fn bad_inputs_fail_with_code_3_and_say_what_is_wrong() {
    let dir = scratch!();
    let cases: Vec<(&str, String, &[&str], &str)> = vec![
        ("nan.json", block_json(2, 2, 1, 1.0, Some((3, "[1.0,null,0.0]"))), &[], "orientations[3]"),
        ("zero.json", block_json(2, 2, 1, 1.0, Some((1, "[0,0,0]"))), &[], "element 1"),
        (
            "short.json",
            r#"{"nx":2,"ny":2,"nz":1,"element_size":1,"origin":[0,0,0],"densities":[1,1,1],"orientations":[[1,0,0],[1,0,0],[1,0,0],[1,0,0]]}"#.to_owned(),
            &[],
            "densities",
        ),
        ("syntax.json", "{\"nx\": 2,".to_owned(), &[], "line"),
        ("ok.json", block_json(2, 2, 1, 1.0, None), &["--set", "plan.d_term=2.0"], "d_term"),
        ("ok2.json", block_json(2, 2, 1, 1.0, None), &["--set", "plan.d_sepp=1"], "d_sepp"),
        ("ok3.json", block_json(2, 2, 1, 1.0, None), &["--set", "plan.d_step=-1"], "d_step"),
    ];
    for (name, body, extra, needle) in cases {
        std::fs::write(dir.join(name), body).unwrap();
        let mut args = vec!["plan", "--field", name];
        args.extend_from_slice(extra);
        assert_bad_input(&vdpg(&dir, &args), name, needle);
    }
    let out = vdpg(&dir, &["plan", "--field", "missing.json"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.json"));
    let out = vdpg(&dir, &["plan", "--case", "nope"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("mbb"),
        "lists known cases"
    );
    let out = vdpg(&dir, &["plan"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let out = vdpg(&dir, &["plan", "--bogus"]);
    assert_eq!(out.status.code(), Some(2), "usage error: {}", text(&out));
}

#[test]
fn unwritable_output_fails_with_code_4() {
    let dir = scratch!();
    std::fs::write(dir.join("blocker"), "a file, not a folder").unwrap();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb",
            "--no-metrics",
            "--quiet",
            "--paths",
            "blocker/p.json",
        ],
    );
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
}

#[test]
fn optimize_writes_iterations_and_a_plannable_field() {
    let dir = scratch!();
    std::fs::create_dir(dir.join("out")).unwrap();
    let out = vdpg(
        &dir,
        &[
            "optimize",
            "--case",
            "mbb",
            "--nelx",
            "20",
            "--nely",
            "4",
            "--nelz",
            "2",
            "--max-iter",
            "12",
            "--every",
            "5",
            "-o",
            "out/f.json",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        out.stdout.is_empty(),
        "--quiet prints nothing: {}",
        text(&out)
    );
    for name in ["f-0005.json", "f-0010.json", "f.json"] {
        let t = std::fs::read_to_string(dir.join("out").join(name)).unwrap();
        let f = vdpg::io::field_from_json(&t, 0.5).unwrap();
        assert_eq!(f.grid().dims(), [20, 4, 2], "{name}");
        assert_eq!(f.grid().element_size(), 4.0);
    }
    assert!(!dir.join("out/f-0015.json").exists());
    let a = std::fs::read_to_string(dir.join("out/f-0005.json")).unwrap();
    let b = std::fs::read_to_string(dir.join("out/f-0010.json")).unwrap();
    assert_ne!(a, b, "iterations differ");
    let out = vdpg(
        &dir,
        &["plan", "--field", "out/f.json", "--no-metrics", "--quiet"],
    );
    assert!(out.status.success(), "{}", text(&out));
    // A compliance line per iteration without --quiet.
    let out = vdpg(
        &dir,
        &[
            "optimize",
            "--nelx",
            "12",
            "--nely",
            "3",
            "--max-iter",
            "3",
            "-o",
            "out/g.json",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let s = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        s.lines().filter(|l| l.contains("compliance")).count(),
        4,
        "{s}"
    );
    // Bad input: exit code 3, nothing written.
    let out = vdpg(
        &dir,
        &[
            "optimize",
            "--volfrac",
            "1.5",
            "-o",
            "out/h.json",
            "--quiet",
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("volume_fraction"), "{}", text(&out));
    assert!(!dir.join("out/h.json").exists());
    let out = vdpg(&dir, &["optimize", "--case", "nope", "-o", "out/h.json"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    // Other formats by extension: the same field as the JSON; an unknown
    // extension is refused before optimising.
    let small = ["optimize", "--nelx", "12", "--nely", "3", "--max-iter", "3"];
    for ext in ["vti", "vdpg"] {
        let name = format!("out/g.{ext}");
        let out = vdpg(&dir, &[&small[..], &["-o", &name, "-q"]].concat());
        assert!(out.status.success(), "{}", text(&out));
        let bytes = std::fs::read(dir.join(&name)).unwrap();
        let format = vdpg::fieldio::Format::from_path(std::path::Path::new(&name)).unwrap();
        let got = vdpg::fieldio::read_field(&bytes, format, &Default::default()).unwrap();
        let json = std::fs::read_to_string(dir.join("out/g.json")).unwrap();
        assert_eq!(got, vdpg::io::field_from_json(&json, 0.5).unwrap(), "{ext}");
    }
    let out = vdpg(&dir, &[&small[..], &["-o", "out/g.xyz", "-q"]].concat());
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("field format"), "{}", text(&out));
}

/// Runs `vdpg` with `args` in `dir`, killed (and the test failed) if it
/// has not finished in 30 s: a FIFO must not hang it.
fn vdpg_bounded(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    use std::time::{Duration, Instant};
    let mut child = crate::harness::proc::vdpg_command()
        .args(args)
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn vdpg");
    let start = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("vdpg {args:?} hung");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// `vdpg plan -o target` of a small case fails as an output error (exit 4)
/// saying `needle`; with `before_planning`, before the plan is made (issue
/// 20 item 9: the report of a plan, printed after planning, never comes).
fn assert_output_refused(dir: &std::path::Path, target: &str, needle: &str, before_planning: bool) {
    let out = vdpg_bounded(
        dir,
        &["plan", "--case", "mbb-plate", "--no-metrics", "-o", target],
    );
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "{}", text(&out));
    let report = String::from_utf8_lossy(&out.stdout);
    assert_eq!(!report.contains("planned in"), before_planning, "{report}");
}

fn mkfifo(path: &std::path::Path) {
    let ok = std::process::Command::new("mkfifo")
        .arg(path)
        .status()
        .expect("mkfifo")
        .success();
    assert!(ok, "mkfifo {}", path.display());
}

#[test]
fn a_fifo_is_refused_as_input_and_as_output_without_hanging() {
    let dir = scratch!();
    mkfifo(&dir.join("field.json"));
    let out = vdpg_bounded(
        &dir,
        &["plan", "--field", "field.json", "--no-metrics", "-q"],
    );
    assert_bad_input(&out, "a FIFO field", "FIFO");
    mkfifo(&dir.join("config.toml"));
    let out = vdpg_bounded(
        &dir,
        &[
            "plan",
            "--case",
            "mbb-plate",
            "--config",
            "config.toml",
            "-q",
        ],
    );
    assert_bad_input(&out, "a FIFO config", "FIFO");
    mkfifo(&dir.join("out.gcode"));
    assert_output_refused(&dir, "out.gcode", "FIFO", true);
    use std::os::unix::fs::FileTypeExt;
    let kind = std::fs::metadata(dir.join("out.gcode"))
        .unwrap()
        .file_type();
    assert!(kind.is_fifo(), "the FIFO is left as it was");
}

#[test]
fn a_character_device_is_written_as_a_stream_not_replaced() {
    use std::os::unix::fs::{FileTypeExt, MetadataExt};
    let dir = scratch!();
    let before = std::fs::metadata("/dev/full").expect("/dev/full");
    assert!(before.file_type().is_char_device());
    // A full disk is an output error (exit 4), and the device stays.
    // Only the write finds the disk full: after planning.
    assert_output_refused(&dir, "/dev/full", "No space left", false);
    let after = std::fs::metadata("/dev/full").unwrap();
    assert!(after.file_type().is_char_device(), "/dev/full was replaced");
    assert_eq!((after.ino(), after.rdev()), (before.ino(), before.rdev()));
}

#[test]
fn a_printer_path_that_cannot_be_read_is_named_as_a_file() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb-plate",
            "--no-metrics",
            "-q",
            "--printer",
            "/nonexistent/p",
        ],
    );
    assert_bad_input(
        &out,
        "a missing printer file",
        "cannot read printer profile file",
    );
}

#[test]
fn a_json_field_with_a_byte_order_mark_plans() {
    let dir = scratch!();
    let mut bytes = b"\xef\xbb\xbf".to_vec();
    bytes.extend(block_json(6, 3, 1, 1.0, None).into_bytes());
    std::fs::write(dir.join("bom.json"), bytes).unwrap();
    let out = vdpg(&dir, &["plan", "--field", "bom.json", "--no-metrics", "-q"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
}

/// A checksum-valid snapshot of a 2 × 2 × 1 grid with `n` cells, the
/// last with orientation `last`.
fn snapshot_of(n: usize, last: [f64; 3]) -> Vec<u8> {
    #[derive(serde::Serialize)]
    struct FieldV1 {
        dims: [u64; 3],
        element_size: f64,
        origin: [f64; 3],
        densities: Vec<f64>,
        orientations: Vec<[f64; 3]>,
    }
    let body = FieldV1 {
        dims: [2, 2, 1],
        element_size: 1.0,
        origin: [0.0; 3],
        densities: vec![1.0; n],
        orientations: (0..n)
            .map(|i| if i + 1 == n { last } else { [1.0, 0.0, 0.0] })
            .collect(),
    };
    let payload = bincode::serde::encode_to_vec(&body, bincode::config::standard()).unwrap();
    let mut out = vdpg::snapshot::MAGIC.to_vec();
    out.extend_from_slice(&vdpg::snapshot::VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

#[test]
fn publish_refuses_what_plan_refuses_before_sending() {
    let dir = scratch!();
    std::fs::write(dir.join("short.vdpg"), snapshot_of(3, [1.0, 0.0, 0.0])).unwrap();
    std::fs::write(dir.join("nan.vdpg"), snapshot_of(4, [f64::NAN, 0.0, 0.0])).unwrap();
    let plan = vdpg(
        &dir,
        &["plan", "--field", "short.vdpg", "--no-metrics", "-q"],
    );
    assert_bad_input(
        &plan,
        "plan of a short snapshot",
        "densities has 3 entries but the grid has 4 elements",
    );
    // No daemon runs on this prefix: the refusal comes before connecting.
    let publish = vdpg_bounded(
        &dir,
        &[
            "publish",
            "--field",
            "short.vdpg",
            "--prefix",
            "vdpg-test-short-snapshot",
        ],
    );
    assert_bad_input(
        &publish,
        "publish of a short snapshot",
        "densities has 3 entries but the grid has 4 elements",
    );
    let plan = vdpg(&dir, &["plan", "--field", "nan.vdpg", "--no-metrics", "-q"]);
    let publish = vdpg_bounded(
        &dir,
        &[
            "publish",
            "--field",
            "nan.vdpg",
            "--prefix",
            "vdpg-test-nan-snapshot",
        ],
    );
    assert_bad_input(&plan, "plan of a NaN orientation", "element 3");
    assert_bad_input(&publish, "publish of a NaN orientation", "element 3");
}

#[test]
fn a_field_beyond_the_element_limit_is_refused_before_it_is_decoded() {
    let dir = scratch!();
    // A few hundred bytes declaring 1024³ cells (4 GiB of densities).
    let vti = "<VTKFile type=\"ImageData\" header_type=\"UInt64\" \
        compressor=\"vtkZLibDataCompressor\"><ImageData WholeExtent=\"0 1024 0 1024 0 1024\" \
        Origin=\"0 0 0\" Spacing=\"1 1 1\"><Piece Extent=\"0 1024 0 1024 0 1024\"><CellData>\
        <DataArray type=\"Float32\" Name=\"density\" format=\"binary\">AAAA</DataArray>\
        </CellData></Piece></ImageData></VTKFile>";
    std::fs::write(dir.join("bomb.vti"), vti).unwrap();
    let out = vdpg_bounded(&dir, &["plan", "--field", "bomb.vti", "--no-metrics", "-q"]);
    assert_bad_input(&out, "a 1024³ .vti", "more than the limit of 67108864");
    // The limit is the user's: a small JSON field over a smaller one.
    std::fs::write(dir.join("f.json"), block_json(6, 3, 1, 1.0, None)).unwrap();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "f.json",
            "--no-metrics",
            "-q",
            "--max-elements",
            "10",
        ],
    );
    assert_bad_input(
        &out,
        "18 elements over 10",
        "18 elements, more than the limit of 10",
    );
}

#[test]
fn a_huge_value_is_shown_with_an_exponent() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb-plate",
            "--set",
            "plan.d_sep=-1e308",
            "-q",
        ],
    );
    assert_bad_input(&out, "d_sep -1e308", "got -1e308");
}

/// Issue 20, item 16: a field written in metres (a 12 × 3 × 1 block of
/// 0.002 m elements) plans nothing at its face value, and the error says
/// how big the part is and how to give the unit; `--units m`, or a
/// `"units": "m"` key, plans it as the same block in millimetres.
#[test]
fn a_field_in_metres_says_so_and_plans_with_units() {
    let dir = scratch!();
    write_block(&dir, "mm.json", [12, 3, 1], 2.0);
    write_block(&dir, "m.json", [12, 3, 1], 0.002);
    let keyed = block_json(12, 3, 1, 0.002, None).replacen('{', r#"{"units":"m","#, 1);
    std::fs::write(dir.join("keyed.json"), keyed).unwrap();

    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "m.json",
            "--no-metrics",
            "-q",
            "-o",
            "a.gcode",
        ],
    );
    assert_bad_input(
        &out,
        "a field in metres",
        "the part (0.024 × 0.006 × 0.002 mm) is smaller than one road",
    );
    assert!(text(&out).contains("--units m"), "{}", text(&out));

    let plan = |field: &str, extra: &[&str], gcode: &str| {
        let mut args = vec!["plan", "--field", field, "--no-metrics", "-q", "-o", gcode];
        args.extend_from_slice(extra);
        let out = vdpg(&dir, &args);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{field} {extra:?}: {}",
            text(&out)
        );
        std::fs::read_to_string(dir.join(gcode)).unwrap()
    };
    let want = plan("mm.json", &[], "mm.gcode");
    assert!(want.contains("G1"), "the millimetre block prints");
    assert_eq!(plan("m.json", &["--units", "m"], "m.gcode"), want);
    assert_eq!(plan("keyed.json", &[], "keyed.gcode"), want);
    assert_eq!(plan("keyed.json", &["--units", "m"], "keyed2.gcode"), want);

    // The file's unit and the flag disagree; an unknown unit.
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "keyed.json",
            "--units",
            "in",
            "-q",
            "--no-metrics",
        ],
    );
    assert_bad_input(&out, "units disagree", "lengths are in m");
    assert!(text(&out).contains("--units in"), "{}", text(&out));
    let out = vdpg(&dir, &["plan", "--field", "m.json", "--units", "cm", "-q"]);
    assert_ne!(out.status.code(), Some(0));
    assert!(text(&out).contains("mm, m or in"), "{}", text(&out));
}

/// Issue 20, item 8: a field whose road would be kilometres long (here
/// 10 m elements) is refused before planning, saying how much road and
/// which limit; the limit is a setting.
#[test]
fn a_plan_far_beyond_the_road_limit_is_refused_before_planning() {
    let dir = scratch!();
    write_block(&dir, "huge.json", [4, 2, 1], 1e4);
    let out = vdpg(
        &dir,
        &["plan", "--field", "huge.json", "-q", "-o", "a.gcode"],
    );
    assert_bad_input(
        &out,
        "10 m elements",
        "the plan would lay about 1.885e13 mm of road",
    );
    assert!(
        text(&out).contains("plan.max_road_length = 2000000 mm"),
        "{}",
        text(&out)
    );
    assert!(!dir.join("a.gcode").exists());
    // A small part under a limit set below it: refused too.
    write_block(&dir, "small.json", [4, 2, 1], 2.0);
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--field",
            "small.json",
            "-q",
            "--no-metrics",
            "--set",
            "plan.max_road_length=10",
        ],
    );
    assert_bad_input(
        &out,
        "limit below the part",
        "more than plan.max_road_length = 10 mm",
    );
}

/// Issue 20, item 9: every output of `vdpg plan` is checked before the
/// plan is made — one that cannot be written (here a directory that
/// cannot be made, under /proc) fails at once, whichever option names it.
#[test]
fn an_output_that_cannot_be_written_is_refused_before_planning() {
    let dir = scratch!();
    for flag in ["--svg", "--paths", "--summary", "-o"] {
        let out = vdpg_bounded(
            &dir,
            &[
                "plan",
                "--case",
                "mbb-plate",
                "--no-metrics",
                flag,
                "/proc/vdpg-nope/out",
            ],
        );
        assert_eq!(out.status.code(), Some(4), "{flag}: {}", text(&out));
        assert!(
            text(&out).contains("no such directory /proc/vdpg-nope"),
            "{flag}: {}",
            text(&out)
        );
        let report = String::from_utf8_lossy(&out.stdout);
        assert!(
            !report.contains("planned in"),
            "{flag}: planned before refusing: {report}"
        );
    }
}

/// An output in a directory that does not exist is refused (exit 4, the
/// directory named, nothing created, nothing planned) unless `--mkdir`
/// asks for it; so are the daemon's checkpoint and the streamer's output,
/// at start.
#[test]
fn a_missing_output_directory_is_refused_unless_mkdir() {
    let dir = scratch!();
    let plan = ["plan", "--case", "mbb-plate", "--no-metrics", "-o"];
    let out = vdpg_bounded(&dir, &[&plan[..], &["missing/dir/out.gcode"]].concat());
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    assert!(
        text(&out).contains("no such directory missing/dir (create it, or pass --mkdir)"),
        "{}",
        text(&out)
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("planned in"));
    assert!(!dir.join("missing").exists(), "a directory was created");

    let out = vdpg_bounded(
        &dir,
        &[&["--mkdir"][..], &plan[..], &["missing/dir/out.gcode"]].concat(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(dir.join("missing/dir/out.gcode").is_file());

    for args in [
        &[
            "serve",
            "--prefix",
            "mkdir-s",
            "--checkpoint",
            "gone/d.ckpt",
        ][..],
        &["stream", "--prefix", "mkdir-t", "-o", "gone/s.gcode"][..],
    ] {
        let out = vdpg_bounded(&dir, args);
        assert_eq!(out.status.code(), Some(4), "{args:?}: {}", text(&out));
        assert!(
            text(&out).contains("no such directory gone"),
            "{args:?}: {}",
            text(&out)
        );
    }
    assert!(!dir.join("gone").exists());
}

/// A part far larger than the bed is refused before it is planned (the
/// message says so), with the axis and the sizes.
#[test]
fn plan_refuses_a_part_larger_than_the_bed_before_planning() {
    let dir = scratch!();
    write_block(&dir, "long.json", [400, 10, 1], 2.0);
    let out = vdpg(&dir, &["plan", "--field", "long.json", "-o", "long.gcode"]);
    assert_bad_input(&out, "an 800 mm part", "does not fit printer");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not planning"),
        "refused after planning: {err}"
    );
    assert!(!dir.join("long.gcode").exists());
}

/// `vdpg check`: a planar G-code meets nothing; two roads printed high
/// then low beside it collide (the cone, named with both roads) in file
/// order and not in Z order; its JSON summary says the same; bad input is
/// refused (exit 3).
#[test]
fn check_reports_collisions_and_support_of_gcode_and_paths() {
    let dir = scratch!();
    let out = vdpg(
        &dir,
        &[
            "plan",
            "--case",
            "mbb-plate",
            "-o",
            "p.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let out = vdpg(&dir, &["check", "--gcode", "p.gcode"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("collisions: 0 on 0 roads"),
        "{}",
        text(&out)
    );

    // Road 0 at z 1.1, road 1 at z 0.5 beside it 1.3 mm away (the
    // checker's oracle test): the cone meets road 0 while road 1 prints.
    std::fs::write(
        dir.join("two.json"),
        r#"{"paths":[[[0,0,1.1],[10,0,1.1]],[[0,1.3,0.5],[10,1.3,0.5]]]}"#,
    )
    .unwrap();
    let two = ["check", "--paths", "two.json", "--bead-height", "0.5"];
    let out = vdpg(&dir, &[&two[..], &["--summary", "s.json"]].concat());
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("road 1 at (0.000, 1.300, 0.500): Cone meets road 0"),
        "{}",
        text(&out)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(s["colliding_roads"], 1, "{s}");
    assert_eq!(s["collisions"][0]["part"], "Cone", "{s}");
    let out = vdpg(&dir, &[&two[..], &["--order", "z"]].concat());
    assert!(
        text(&out).contains("collisions: 0 on 0 roads"),
        "{}",
        text(&out)
    );

    for args in [
        &["check"][..],
        &["check", "--gcode", "missing.gcode"][..],
        &["check", "--paths", "two.json", "--bead-width=-1"][..],
    ] {
        let out = vdpg(&dir, args);
        assert_eq!(out.status.code(), Some(3), "{args:?}: {}", text(&out));
    }
}

/// `vdpg check --gcode` on 5-axis G-code: the non-planar writer's, on
/// `generic-5axis-ac`, for five layers of six concentric arcs thickening
/// along the arc (the upper roads climb to 17° and turn, so A and C move
/// along them). Replayed through the A/C kinematics (machine coordinates
/// and rotary words back to part coordinates), it gives the writer's own
/// figures: roads, length, largest tilt and largest rotary step; the
/// checker finds no collision on roads or travels, every rotary value
/// within its limits and no reversal. An A beyond its limit and a half
/// turn of C within a road, written into the file, are reported with their
/// lines.
#[test]
fn check_replays_5axis_gcode_through_the_kinematics() {
    use vdpg::print::nonplanar::{emit, NonPlanarOptions};
    use vdpg::printer::PrinterProfile;
    use vdpg::Vec3;
    let dir = scratch!();
    let printer = PrinterProfile::builtin("generic-5axis-ac").unwrap();
    let mut paths = Vec::new();
    for layer in 0..5 {
        for k in 0..6 {
            let r = 10.0 + 0.35 * k as f64;
            paths.push(
                (0..=24)
                    .map(|i| {
                        let t = i as f64 / 24.0;
                        let z = 0.3 + layer as f64 * (0.15 + 0.25 * t * t);
                        Vec3::new(r * (0.6 * t).cos(), r * (0.6 * t).sin(), z)
                    })
                    .collect::<Vec<_>>(),
            );
        }
    }
    let e = emit(&paths, &NonPlanarOptions::new(&printer, 0.35, 0.3)).unwrap();
    let rep = &e.report;
    assert!(rep.refused_length < 1e-9, "{rep:?}");
    let check = |name: &str, gcode: &str| {
        std::fs::write(dir.join(name), gcode).unwrap();
        let summary = format!("{name}.json");
        let out = vdpg(
            &dir,
            &[
                "check",
                "--gcode",
                name,
                "--printer",
                "generic-5axis-ac",
                "--bead-width",
                "0.35",
                "--summary",
                &summary,
            ],
        );
        assert!(out.status.success(), "{}", text(&out));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(&summary)).unwrap()).unwrap();
        (text(&out), s)
    };
    let (out, s) = check("5x.gcode", &e.gcode);
    let f = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k}: {s}"));
    assert_eq!(s["machine"], "5-axis A/C", "{s}");
    assert_eq!(s["roads"], rep.pieces, "{s}");
    // Measured: 30 roads, 196.9 mm, 17.05° tilt, 0.40° largest step; the
    // G-code's 3 decimals move the figures in the last places only.
    assert!(
        (f("length") - rep.printed_length).abs() < 1e-3 * rep.printed_length,
        "{s}"
    );
    assert!((f("max_tilt") - rep.max_tilt).abs() < 1e-2, "{s}");
    assert!(rep.max_tilt > 15.0, "{rep:?}");
    assert!(
        (f("max_rotary_step") - rep.max_rotary_step).abs() < 2e-3,
        "{s}"
    );
    assert!(f("max_rotary_step") > 0.1, "{s}");
    assert_eq!(s["collisions"].as_array().map(Vec::len), Some(0), "{s}");
    assert_eq!(s["travel_collisions"], 0, "{s}");
    assert_eq!(
        s["travels"],
        rep.pieces + 1,
        "one before each road, one after: {s}"
    );
    assert!(f("supported_share") > 1.0 - 1e-9, "{s}");
    assert_eq!(
        (&s["axis_limit_violation_count"], &s["reversal_count"]),
        (&0.into(), &0.into()),
        "{s}"
    );
    let [lo, hi] = rep.bead_heights;
    let from_e = &s["bead_heights_from_e"];
    assert!(
        (from_e[0].as_f64().unwrap() - lo).abs() < 0.02 * lo
            && (from_e[1].as_f64().unwrap() - hi).abs() < 0.02 * hi,
        "{s} vs {lo}..{hi}"
    );
    assert!(out.contains("replayed (5-axis A/C)"), "{out}");

    // The 20th road move: its A beyond the ±90° limit; the 40th: C half
    // a turn on (each a flip there and back, within the road).
    let road_lines: Vec<usize> = e
        .gcode
        .lines()
        .enumerate()
        .filter(|(_, l)| l.starts_with("G1 X") && l.contains(" E"))
        .map(|(i, _)| i)
        .collect();
    let (la, lc) = (road_lines[20], road_lines[40]);
    assert_eq!(road_lines[41], lc + 1, "two road moves in a row");
    let edited: Vec<String> = e
        .gcode
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let words: Vec<String> = l
                .split(' ')
                .map(|w| match (i, w.chars().next()) {
                    (i, Some('A')) if i == la => "A95.000".to_owned(),
                    (i, Some('C')) if i == lc => {
                        let c: f64 = w[1..].parse().unwrap();
                        format!("C{:.3}", c + 180.0)
                    }
                    _ => w.to_owned(),
                })
                .collect();
            words.join(" ")
        })
        .collect();
    let (out, s) = check("edited.gcode", &(edited.join("\n") + "\n"));
    let v = &s["axis_limit_violations"];
    assert_eq!(s["axis_limit_violation_count"], 1, "{s}");
    assert_eq!(
        (&v[0]["line"], &v[0]["axis"], &v[0]["value"]),
        (&(la + 1).into(), &"A".into(), &95.0.into()),
        "{s}"
    );
    // A swings out and back (road 0 is flat, A 0 there), C flips and
    // back: four jumps within roads.
    let r = &s["reversals"];
    assert_eq!(s["reversal_count"], 4, "{s}");
    let flips = [(la + 1, "A", 95.0), (la + 2, "A", 95.0)]
        .into_iter()
        .chain([(lc + 1, "C", 180.0), (lc + 2, "C", 180.0)]);
    for (k, (line, axis, jump)) in flips.enumerate() {
        assert_eq!(
            (&r[k]["line"], &r[k]["axis"]),
            (&line.into(), &axis.into()),
            "{s}"
        );
        assert!((r[k]["jump"].as_f64().unwrap() - jump).abs() < 1.0, "{s}");
    }
    assert!(
        out.contains(&format!("line {}: A 95.000° outside [-90, 90]", la + 1)),
        "{out}"
    );
    assert!(
        out.contains(&format!("line {}: C turns 180", lc + 1)),
        "{out}"
    );
}
