//! The G-code safety checker (`harness::gcode`) can fail on each of its
//! rules, and passes every file the emitter writes for the built-in
//! printers and cases.

use crate::harness::gcode::{assert_safe, check, volume_of_profile, Volume};
use vdpg::gcode::emit::{emit, EmitError, EmitOptions, DEFAULT_MAX_MERGE_DEVIATION};
use vdpg::printer::{PrinterProfile, BUILTIN_PRINTERS};
use vdpg::{cases, plan, PlanParams};

const V: Volume = Volume {
    x: 200.0,
    y: 200.0,
    z: 100.0,
};
const HEAD: &str = "M104 S210\nM109 S210\nG28\nG21\nG90\nM82\nG92 E0\n";

fn errs(body: &str) -> Vec<String> {
    check(&format!("{HEAD}{body}"), V).err().unwrap_or_default()
}

#[test]
fn a_good_file_passes_and_is_counted() {
    let seen = assert_safe(
        &format!("{HEAD}G0 Z0.3 F600\nG1 X10 Y10 E1 F1200\nG1 E0.2\nG0 X20\nG1 E1\nG1 X30 E2\n"),
        V,
    );
    assert_eq!((seen.extrusions, seen.retractions), (2, 1));
}

#[test]
fn each_rule_can_fail() {
    let cases: [(&str, &str); 13] = [
        ("G1 X1.2.3", "not a finite number"),
        ("G1 X250 Y10 F1200", "outside the build volume"),
        ("G1 X10 Y10 Z-0.1", "outside the build volume"),
        ("G1 X10 Y10 Z120", "outside the build volume"),
        ("G1 X1000000000", "absurd"),
        ("G1 XNaN Y1", "no finite number"),
        ("G1 X1 Yinf", "no finite number"),
        ("G1 X1 F0", "feed"),
        ("G1 X1 F1000000", "feed"),
        (
            "G1 X10 E1\nG1 X20 E0.5",
            "E decreases by 0.50000 during a move",
        ),
        ("M104 S0\nG1 X10 E1", "before the hot end"),
        ("M104 S230\nG1 X10 E1", "before the hot end"),
        ("G2 X1 Y1 I1 J0", "arc"),
    ];
    for (body, want) in cases {
        let e = errs(body);
        assert!(e.iter().any(|m| m.contains(want)), "{body:?}: {e:?}");
    }
    // Cold from the start, and too cold a wait.
    let e = check("G28\nG1 X10 Y10 E1\n", V).unwrap_err();
    assert!(e[0].contains("before the hot end"), "{e:?}");
    let e = check("M109 S150\nG28\nG1 X10 Y10 E1\n", V).unwrap_err();
    assert!(e[0].contains("before the hot end"), "{e:?}");
    // M104 then M116 is a wait; relative E may retract on E-only moves.
    assert!(check(
        "M104 S200\nM116\nG28\nM83\nG1 X5 E1\nG1 E-1\nG1 E1\nG1 X6 E0.1\n",
        V
    )
    .is_ok());
    // Before homing, positions are unknown and not range-checked.
    assert!(check("M109 S200\nG1 Z5\nG1 X10 Y10 E1\n", V).is_ok());
}

/// Every built-in printer profile × the built-in cases a test can plan
/// in seconds (`block`, `mbb`; `bench3d` is non-planar and `mbb-opt`
/// runs the optimiser first): every file the emitter writes is safe,
/// and every refusal is a road that does not suit the nozzle.
#[test]
fn every_builtin_printer_and_case_is_safe() {
    let params = PlanParams::default();
    let mut written = 0;
    for case in ["block", "mbb"] {
        let field = cases::by_name(case, params.solid_threshold()).unwrap();
        let paths = plan::plan(&field, &params).paths;
        for (name, text) in BUILTIN_PRINTERS {
            let printer = PrinterProfile::from_toml(text).unwrap();
            let opts = EmitOptions {
                printer: &printer,
                road_width: params.d_sep(),
                layer_height: params.d_sep() * (std::f64::consts::PI / 3.0).sin(),
                order: Default::default(),
                max_merge_deviation: DEFAULT_MAX_MERGE_DEVIATION,
            };
            match emit(&paths, &opts) {
                Ok(out) => {
                    assert_safe(&out.text, volume_of_profile(text));
                    written += 1;
                }
                Err(e @ EmitError::Road { .. }) => {
                    assert!(
                        printer.machine.nozzle_diameter < params.d_sep(),
                        "{name}: {e}"
                    )
                }
                Err(e) => panic!("{case} on {name}: {e}"),
            }
        }
    }
    assert!(written >= 4, "only {written} files written");
}
