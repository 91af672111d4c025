//! `vdpg check`: replays a G-code file through the printer profile's
//! kinematics (`vdpg::print::replay`), or a plan's paths in an order, with
//! the profile's head (`[head]`) through the independent checker
//! (`vdpg::print::check`), and reports where the head meets printed
//! material or the bed (on roads and, for G-code, on travels), how much of
//! the road is supported and, for G-code, the largest tilt, the rotary
//! axes' limit violations and their reversal jumps within a road.

use crate::exit::{Code, Failure, EXIT_INPUT, EXIT_OUTPUT};
use crate::files::{check_writable, read_input_text, write_atomic, Printer};
use anyhow::{anyhow, Context};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use vdpg::print::check::{check_moves, Bead, CheckReport, CheckSettings, Head, Move};
use vdpg::print::replay::{replay, Replay, DEFAULT_JUMP_LIMIT_DEG};
use vdpg::{io, Vec3};

/// The order a paths file is replayed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Order {
    /// As the file lists them (`vdpg plan --paths` writes the print order
    /// of a planar plan).
    File,
    /// By each path's lowest Z, then its mean Z (the order a 3-axis
    /// printer could try for a volumetric plan).
    Z,
}

/// Violations and reversals written to the `--summary` JSON (the counts
/// are of them all).
const SUMMARY_LIST: usize = 100;

#[derive(Args)]
pub(crate) struct CheckArgs {
    /// A G-code file: its roads and travels in file order, replayed
    /// through the printer's kinematics (5-axis: machine coordinates and
    /// rotary words to part coordinates and tool axes).
    #[arg(long, conflicts_with = "paths")]
    gcode: Option<PathBuf>,
    /// Paths JSON written by `vdpg plan --paths`.
    #[arg(long)]
    paths: Option<PathBuf>,
    /// The order `--paths` are printed in.
    #[arg(long, value_enum, default_value_t = Order::File)]
    order: Order,
    /// Printer profile (built-in name or a .toml file): its `[head]`, and
    /// for G-code its `[kinematics]`, filament diameter and extrusion
    /// multiplier.
    #[arg(long)]
    printer: Option<String>,
    /// Bead width (mm); default the plan's `d_sep` (0.7).
    #[arg(long, value_name = "MM")]
    bead_width: Option<f64>,
    /// Bead height (mm); default for G-code each move's own, from its E
    /// and the bead width, for paths `d_sep · sin 60°`. Given with
    /// `--gcode`, it replaces the heights E gives.
    #[arg(long, value_name = "MM")]
    bead_height: Option<f64>,
    /// Sampling step along the roads (mm).
    #[arg(long, default_value_t = 0.25, value_name = "MM")]
    step: f64,
    /// G-code: a rotary change of more than this within one extruding
    /// move is reported as a reversal jump (degrees).
    #[arg(long, default_value_t = DEFAULT_JUMP_LIMIT_DEG, value_name = "DEG")]
    jump_limit: f64,
    /// Collisions, violations and reversals listed (the report counts them
    /// all).
    #[arg(long, default_value_t = 10, value_name = "N")]
    list: usize,
    /// Write the report as JSON.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
}

pub(crate) fn run(args: CheckArgs) -> Result<(), Failure> {
    let printer = Printer::of(args.printer.as_deref()).code(EXIT_INPUT)?;
    if let Some(s) = &args.summary {
        check_writable(s).code(EXIT_OUTPUT)?;
    }
    let d_sep = vdpg::PlanParams::default().d_sep();
    let width = args.bead_width.unwrap_or(d_sep);
    for (flag, v) in [
        ("--bead-width", Some(width)),
        ("--bead-height", args.bead_height),
        ("--step", Some(args.step)),
        ("--jump-limit", Some(args.jump_limit)),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(anyhow!("{flag} must be positive, got {v}")).code(EXIT_INPUT);
            }
        }
    }
    // A paths file is a replay of roads alone.
    let (mut rp, gcode, source) = if let Some(g) = &args.gcode {
        let text = read_input_text(g)
            .with_context(|| format!("cannot read {}", g.display()))
            .code(EXIT_INPUT)?;
        let p = &printer.profile;
        let rp = replay(
            &text,
            p.kinematics.as_ref(),
            width,
            p.machine.filament_diameter,
            p.extrusion.multiplier,
            args.jump_limit,
        )
        .with_context(|| {
            format!(
                "invalid G-code {} (replayed for printer {:?} with beads {width} mm wide)",
                g.display(),
                p.name
            )
        })
        .code(EXIT_INPUT)?;
        (rp, true, g.display().to_string())
    } else if let Some(p) = &args.paths {
        let text = read_input_text(p)
            .with_context(|| format!("cannot read {}", p.display()))
            .code(EXIT_INPUT)?;
        let mut paths = io::paths_from_json(&text)
            .with_context(|| format!("invalid paths file {}", p.display()))
            .code(EXIT_INPUT)?;
        if args.order == Order::Z {
            let key = |p: &Vec<Vec3>| {
                let low = p.iter().map(|q| q.z).fold(f64::INFINITY, f64::min);
                let mean = p.iter().map(|q| q.z).sum::<f64>() / p.len().max(1) as f64;
                (low, mean)
            };
            paths.sort_by(|a, b| {
                key(a)
                    .partial_cmp(&key(b))
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
        }
        let rp = Replay {
            moves: paths.into_iter().map(Move::road).collect(),
            ..Replay::default()
        };
        (rp, false, p.display().to_string())
    } else {
        return Err(anyhow!("give --gcode FILE or --paths FILE")).code(EXIT_INPUT);
    };
    // The heights E gives, before `--bead-height` replaces them.
    let from_e = rp.bead_heights();
    let nominal = d_sep * 60f64.to_radians().sin();
    let height = match args.bead_height {
        Some(h) => {
            for m in &mut rp.moves {
                m.heights.clear();
            }
            h
        }
        None => rp.mean_bead_height().unwrap_or(nominal),
    };
    let head = printer.profile.head;
    let settings = CheckSettings {
        step: args.step,
        ..CheckSettings::default()
    };
    let bead = Bead { width, height };
    let r = check_moves(&rp.moves, &head, bead, &settings);
    let roads = rp.roads();
    print_report(&args, &source, roads, &r, &head, bead);
    if gcode {
        print_replay(&args, &printer, &rp, &r, from_e);
    }
    if let Some(s) = &args.summary {
        let mut json = serde_json::json!({
            "source": source,
            "roads": roads,
            "length": r.length,
            "clear_length": r.clear_length,
            "supported_length": r.supported_length,
            "supported_share": r.supported_share(),
            "colliding_roads": r.colliding_roads,
            "colliding_samples": r.colliding_samples,
            "travel_collisions": r.travel_collisions,
            "max_tilt": r.max_tilt,
            "collisions": r.collisions,
            "unsupported_count": r.unsupported.len(),
            "unsupported_longest": longest_unsupported(&r),
            "unsupported": &r.unsupported[..r.unsupported.len().min(SUMMARY_LIST)],
            "head": head,
            "bead": { "width": width, "height": height },
        });
        if gcode {
            let extra = serde_json::json!({
                "machine": machine(&printer),
                "travels": rp.travels(),
                "travel_length": rp.length(false),
                "extruding_moves": rp.extruding_moves,
                "travel_moves": rp.travel_moves,
                "ignored_commands": rp.ignored,
                "bead_heights_from_e": from_e,
                "max_rotary_step": rp.max_rotary_step,
                "jump_limit": args.jump_limit,
                "axis_limit_violation_count": rp.axis_limit_violations.len(),
                "axis_limit_violations":
                    &rp.axis_limit_violations[..rp.axis_limit_violations.len().min(SUMMARY_LIST)],
                "reversal_count": rp.reversals.len(),
                "reversals": &rp.reversals[..rp.reversals.len().min(SUMMARY_LIST)],
            });
            if let (Some(o), serde_json::Value::Object(e)) = (json.as_object_mut(), extra) {
                o.extend(e);
            }
        }
        let text = serde_json::to_string_pretty(&json)
            .map_err(anyhow::Error::from)
            .code(EXIT_INPUT)?;
        write_atomic(s, text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    Ok(())
}

fn machine(printer: &Printer) -> String {
    match printer.profile.kinematics {
        None => "3-axis".to_owned(),
        Some(k) => {
            let [a, c] = k.rotary_names();
            format!("5-axis {a}/{c}")
        }
    }
}

/// The figures every check prints (roads, clearance, support, collisions).
fn print_report(
    args: &CheckArgs,
    source: &str,
    roads: usize,
    r: &CheckReport,
    head: &Head,
    bead: Bead,
) {
    let Bead { width, height } = bead;
    println!(
        "{source}: {roads} roads, {:.1} mm; head: {}° cone {} mm tall from a {} mm tip, body {} mm \
         radius; bead {width:.3} × {height:.3} mm",
        r.length, head.cone_half_angle, head.cone_height, head.tip_radius, head.body_radius
    );
    let share = |v: f64| {
        if r.length > 0.0 {
            100.0 * v / r.length
        } else {
            100.0
        }
    };
    println!(
        "clear of printed material and the bed: {:.2} % ({:.1} mm); collisions: {} on {} roads \
         ({} samples)",
        share(r.clear_length),
        r.clear_length,
        r.collisions.len(),
        r.colliding_roads,
        r.colliding_samples
    );
    println!(
        "supported (bed or material under the bead): {:.2} % ({:.1} mm unsupported)",
        share(r.supported_length),
        r.length - r.supported_length
    );
    if !r.unsupported.is_empty() {
        println!(
            "  in {} stretches, the longest {:.2} mm:",
            r.unsupported.len(),
            longest_unsupported(r)
        );
    }
    for u in r.unsupported.iter().take(args.list) {
        println!(
            "    road {} at ({:.3}, {:.3}, {:.3}): {:.2} mm",
            u.road, u.at[0], u.at[1], u.at[2], u.length
        );
    }
    for c in r.collisions.iter().take(args.list) {
        let with = c
            .with_road
            .map_or("the bed".to_owned(), |k| format!("road {k}"));
        let what = match (c.travel, c.road < roads) {
            (false, _) => format!("road {}", c.road),
            (true, true) => format!("travel before road {}", c.road),
            (true, false) => "travel after the last road".to_owned(),
        };
        println!(
            "  {what} at ({:.3}, {:.3}, {:.3}): {:?} meets {with}",
            c.at[0], c.at[1], c.at[2], c.part
        );
    }
}

/// What only a G-code replay shows: the moves read, travels, the tilt,
/// the rotary axes' limits and reversals.
fn print_replay(
    args: &CheckArgs,
    printer: &Printer,
    rp: &Replay,
    r: &CheckReport,
    from_e: Option<[f64; 2]>,
) {
    let heights = match (args.bead_height, from_e) {
        (Some(h), _) => format!("bead height {h:.3} mm as given"),
        (None, Some([lo, hi])) => format!("bead heights from E {lo:.3}–{hi:.3} mm"),
        (None, None) => "no bead heights (no road)".to_owned(),
    };
    println!(
        "replayed ({}): {} extruding and {} travel moves, {} commands skipped; {} travels, \
         {:.1} mm; {heights}",
        machine(printer),
        rp.extruding_moves,
        rp.travel_moves,
        rp.ignored,
        rp.travels(),
        rp.length(false),
    );
    println!(
        "travels: {} samples meet printed material or the bed",
        r.travel_collisions
    );
    println!(
        "largest tilt {:.2}°; largest rotary step within a road {:.3}°; axis-limit \
         violations: {}; reversals (over {}° within a road): {}",
        r.max_tilt,
        rp.max_rotary_step,
        rp.axis_limit_violations.len(),
        args.jump_limit,
        rp.reversals.len()
    );
    for v in rp.axis_limit_violations.iter().take(args.list) {
        println!(
            "  line {}: {} {:.3}° outside [{}, {}]",
            v.line, v.axis, v.value, v.limits[0], v.limits[1]
        );
    }
    for v in rp.reversals.iter().take(args.list) {
        println!(
            "  line {}: {} turns {:.3}° within a road",
            v.line, v.axis, v.jump
        );
    }
}

/// The longest unsupported stretch (mm; 0 for none).
fn longest_unsupported(r: &CheckReport) -> f64 {
    r.unsupported.iter().map(|u| u.length).fold(0.0, f64::max)
}
