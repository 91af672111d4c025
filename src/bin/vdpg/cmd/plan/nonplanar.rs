//! `vdpg plan -o` of a volumetric plan: the planar emitter refuses roads
//! that climb, so the plan is ordered and written for the printer's
//! machine by `vdpg::print::nonplanar` (3-axis with non-planar Z, or
//! 5-axis with a profile's `[kinematics]`), printing what that machine can
//! print and saying what it cannot. Also `--toolpath`, the neutral
//! per-point format, for planar plans too.

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::fmt::Write as _;
use std::time::Duration;
use vdpg::gcode::emit::Emitted;
use vdpg::print::nonplanar::{self, NonPlanarEmitted, NonPlanarError, NonPlanarOptions};
use vdpg::print::sequence::Refusal;
use vdpg::printer::PrinterProfile;
use vdpg::{DepositionPath, Vec3};

/// Refused stretches listed on standard output (all of the first 100 are
/// in the summary).
const LISTED: usize = 5;

/// The machine `printer` prints on, as the non-planar report names it:
/// `3-axis`, or `5-axis A/C` / `5-axis B/C` with a `[kinematics]` table.
pub(crate) fn machine(printer: &PrinterProfile) -> String {
    match &printer.kinematics {
        None => "3-axis".to_owned(),
        Some(k) => {
            let [a, c] = k.rotary_names();
            format!("5-axis {a}/{c}")
        }
    }
}

/// Orders and writes `paths` for `printer`'s machine with beads
/// `width × height` (the planar emitter's), the tool tilting at most
/// `max_tilt` degrees on 5-axis, at most `fill_layers` beads of filler
/// under a hole, lowest `ranks` first (a curved plan's layers), with a spinner on stderr unless `quiet`
/// (ordering a large part takes a while).
pub(crate) fn emit(
    paths: &[DepositionPath],
    printer: &PrinterProfile,
    (width, height): (f64, f64),
    max_tilt: Option<f64>,
    fill_layers: Option<usize>,
    ranks: Option<&[u32]>,
    quiet: bool,
) -> Result<NonPlanarEmitted, NonPlanarError> {
    let mut opts = NonPlanarOptions::new(printer, width, height);
    opts.ranks = ranks;
    if let Some(n) = fill_layers {
        opts.fill_layers = n;
    }
    if let Some(t) = max_tilt {
        opts.max_tilt = t;
    }
    let spinner = if quiet {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::new_spinner().with_message(format!(
            "ordering the volumetric plan for a {} machine",
            machine(printer)
        ));
        if let Ok(style) = ProgressStyle::with_template("{spinner} {msg} ({elapsed})") {
            bar.set_style(style);
        }
        bar.enable_steady_tick(Duration::from_millis(200));
        bar
    };
    let emitted = nonplanar::emit(paths, &opts);
    spinner.finish_and_clear();
    emitted
}

/// What a refused stretch's reason means, in words.
fn why(r: Refusal) -> &'static str {
    match r {
        Refusal::Unsupported => "nothing under it (an overhang or bridge, or its support refused)",
        Refusal::Unordered => "no order reaches it (every way to it waits on another road)",
    }
}

/// `seconds` as `42 s`, `3 min 05 s` or `2 h 07 min`.
fn duration(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {:02} s", s / 60, s % 60),
        _ => {
            let m = (s + 30) / 60;
            format!("{} h {:02} min", m / 60, m % 60)
        }
    }
}

/// A filament length given in mm: in mm below a metre, else in m.
fn filament(mm: f64) -> String {
    if mm < 1000.0 {
        format!("{mm:.2} mm")
    } else {
        format!("{:.2} m", mm / 1000.0)
    }
}

/// `part` as a percentage of `whole` (0 for an empty whole).
fn percent(part: f64, whole: f64) -> f64 {
    if whole > 0.0 {
        100.0 * part / whole
    } else {
        0.0
    }
}

/// The report on standard output of non-planar G-code written for
/// `printer`; `planar` says why the plan is not planar.
pub(crate) fn print_report(e: &NonPlanarEmitted, printer: &str, planar: &str) {
    let r = &e.report;
    println!(
        "  {planar}: writing non-planar G-code for a {} machine instead (--planar-only \
         refuses it)",
        r.machine
    );
    println!(
        "  non-planar G-code ({printer}, {}): road printed {:.1} mm of {:.1} mm ({:.2} %), \
         refused {:.1} mm ({:.2} %) in {} stretches, not laid {:.1} mm ({:.2} %): beside the \
         refused stretches, and in {} gaps between pieces of a road the head could not come \
         back to join",
        r.machine,
        r.printed_length,
        r.length,
        percent(r.printed_length, r.length),
        r.refused_length,
        percent(r.refused_length, r.length),
        r.refused_stretches,
        r.unjoined_length,
        percent(r.unjoined_length, r.length),
        r.unjoined_gaps
    );
    println!(
        "  {} pieces from {} roads ({:.1} starts per metre printed); travel {:.1} mm; \
         beads {:.3}-{:.3} mm high",
        r.pieces,
        r.roads,
        r.starts_per_metre,
        r.travel_length,
        r.bead_heights[0],
        r.bead_heights[1]
    );
    if r.fills > 0 {
        println!(
            "  filler: {:.1} mm laid in {} stretches under holes in the layer below a road \
             (not counted as road){}",
            r.filler_length,
            r.fills,
            if r.filler_refused_length > 0.0 {
                format!(", {:.1} mm of it refused", r.filler_refused_length)
            } else {
                String::new()
            }
        );
    }
    let offset = Vec3::from(r.offset);
    for (i, s) in r.refused.iter().take(LISTED).enumerate() {
        let at = Vec3::from(s.at) - offset;
        println!(
            "  {} road {} at ({:.2}, {:.2}, {:.2}) mm in the field, {:.1} mm: {}",
            if i == 0 { "refused:" } else { "        " },
            s.road,
            at.x,
            at.y,
            at.z,
            s.length,
            why(s.why)
        );
    }
    if r.refused_stretches > LISTED {
        println!(
            "           ... and {} more (the first {} in --summary's \"nonplanar\")",
            r.refused_stretches - LISTED,
            r.refused.len()
        );
    }
    let mut last = format!(
        "  print time {} (acceleration-free estimate, a lower bound)  filament {}; \
         largest tool tilt {:.1}°",
        duration(r.print_time),
        filament(r.filament),
        r.max_tilt
    );
    if r.machine != "3-axis" {
        let _ = write!(
            last,
            ", largest rotary step {:.1}°, {} samples set upright",
            r.max_rotary_step, r.untilted
        );
    }
    println!("{last}");
    if r.max_rotary_step > vdpg::print::replay::DEFAULT_JUMP_LIMIT_DEG {
        // Known: near a vertical tool the turn axis swings, and G-code
        // interpolates it linearly, so the table sweeps the part under
        // the nozzle within that move (docs/3d.md).
        println!(
            "  warning: a rotary axis turns {:.1}° between two samples of a road (more than \
             {}°): the part sweeps under the nozzle there; replay the G-code with `vdpg \
             check --gcode` before printing it",
            r.max_rotary_step,
            vdpg::print::replay::DEFAULT_JUMP_LIMIT_DEG
        );
    }
}

/// The summary's `nonplanar`: the report with `"written": true`, or
/// `"written": false` and the reason.
pub(crate) fn summary_json(
    e: &Result<NonPlanarEmitted, NonPlanarError>,
) -> Result<serde_json::Value> {
    Ok(match e {
        Ok(e) => {
            let mut v =
                serde_json::to_value(&e.report).context("serialising the non-planar report")?;
            v["written"] = json!(true);
            v
        }
        Err(e) => json!({ "written": false, "reason": e.to_string() }),
    })
}

/// The neutral toolpath of a planar plan: its G-code's extruding roads as
/// written (placed on the bed), each point with the vertical tool axis and
/// the bead `width × height`.
pub(crate) fn planar_toolpath(
    e: &Emitted,
    printer: &str,
    (width, height): (f64, f64),
) -> Result<String> {
    let roads = vdpg::gcode::read_toolpath(&e.text)
        .context("reading back the planar G-code for the toolpath")?
        .paths;
    let mut out = String::from(
        "# vdpg toolpath 1: x y z i j k width height (mm; i j k the unit tool axis from \
         the tip into the nozzle), part coordinates as placed on the bed\n",
    );
    let _ = writeln!(out, "# printer: {printer}; planar layers");
    for (k, road) in roads.iter().enumerate() {
        let _ = writeln!(out, "# piece {k}");
        for q in road {
            let _ = writeln!(
                out,
                "{:.4} {:.4} {:.4} 0.000000 0.000000 1.000000 {width:.4} {height:.4}",
                q.x, q.y, q.z
            );
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_in_the_largest_useful_units() {
        assert_eq!(duration(0.4), "0 s");
        assert_eq!(duration(59.4), "59 s");
        assert_eq!(duration(185.0), "3 min 05 s");
        assert_eq!(duration(2.0 * 3600.0 + 7.0 * 60.0 + 10.0), "2 h 07 min");
        assert_eq!(duration(4.0 * 3600.0 - 10.0), "4 h 00 min");
        assert_eq!(duration(f64::NAN), "0 s");
    }

    #[test]
    fn machines_are_named_as_the_report_names_them() {
        let p = PrinterProfile::builtin("generic-175-04").unwrap();
        assert_eq!(machine(&p), "3-axis");
        let p = PrinterProfile::builtin("generic-5axis-ac").unwrap();
        assert_eq!(machine(&p), "5-axis A/C");
    }
}
