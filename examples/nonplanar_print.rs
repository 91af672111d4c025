//! Orders and writes a volumetric plan for a 3-axis or 5-axis printer
//! (`vdpg::print::nonplanar`), replays what it wrote through the
//! independent checker (`vdpg::print::check`) and prints the figures;
//! fails when the checker finds a collision.
//!
//! ```sh
//! cargo run --release -- plan --case ramp --paths ramp.json --no-metrics
//! cargo run --release --example nonplanar_print -- ramp.json generic-175-04 0.4
//! ```
//!
//! Arguments: the paths JSON (`vdpg plan --paths`), a built-in printer and
//! the plan's `d_sep` (the bead width; the nominal bead height is
//! `d_sep·sin 60°`). Writes `nonplanar.gcode` and `nonplanar.txt` (the
//! neutral toolpath) in the current directory.

use std::process::ExitCode;
use vdpg::print::check::{check_moves, Bead, CheckSettings};
use vdpg::print::nonplanar::{emit, NonPlanarOptions};
use vdpg::printer::PrinterProfile;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let [_, paths, printer, width] = &args[..] else {
        eprintln!("usage: nonplanar_print PATHS.json PRINTER D_SEP");
        return ExitCode::FAILURE;
    };
    let run = || -> Result<bool, String> {
        let text = std::fs::read_to_string(paths).map_err(|e| format!("{paths}: {e}"))?;
        let paths = vdpg::io::paths_from_json(&text).map_err(|e| e.to_string())?;
        let printer = PrinterProfile::builtin(printer).map_err(|e| e.to_string())?;
        let w: f64 = width.parse().map_err(|e| format!("d_sep {width}: {e}"))?;
        let h = w * (std::f64::consts::PI / 3.0).sin();
        let t = std::time::Instant::now();
        let e = emit(&paths, &NonPlanarOptions::new(&printer, w, h)).map_err(|e| e.to_string())?;
        let secs = t.elapsed().as_secs_f64();
        let r = &e.report;
        println!(
            "{}: road {:.1} mm; printed {:.1} mm ({:.2} %) in {} pieces ({:.1} starts/m); refused {:.1} mm in {} stretches; print time {:.0} s; travel {:.0} mm; tilt up to {:.1}°; ordered in {secs:.2} s",
            r.machine,
            r.length,
            r.printed_length,
            100.0 * r.printed_length / r.length.max(1e-12),
            r.pieces,
            r.starts_per_metre,
            r.refused_length,
            r.refused_stretches,
            r.print_time,
            r.travel_length,
            r.max_tilt
        );
        let c = check_moves(
            &e.moves,
            &printer.head,
            Bead {
                width: w,
                height: h,
            },
            &CheckSettings::default(),
        );
        println!(
            "checker: {} collisions ({} on travels), {:.2} % supported, {:.2} % clear",
            c.collisions.len(),
            c.travel_collisions,
            100.0 * c.supported_share(),
            100.0 * c.clear_length / c.length.max(1e-12)
        );
        for k in c.collisions.iter().take(5) {
            println!("  {k:?}");
        }
        std::fs::write("nonplanar.gcode", &e.gcode).map_err(|e| e.to_string())?;
        std::fs::write("nonplanar.txt", &e.toolpath).map_err(|e| e.to_string())?;
        Ok(c.collisions.is_empty())
    };
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
