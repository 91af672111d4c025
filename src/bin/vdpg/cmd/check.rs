//! `vdpg check`: replays a G-code file, or a plan's paths in an order,
//! with the printer profile's head (`[head]`) through the independent
//! checker (`vdpg::print::check`), and reports where the head meets
//! printed material or the bed and how much of the road is supported.

use crate::exit::{Code, Failure, EXIT_INPUT};
use crate::files::{check_writable, read_input_text, write_atomic, Printer};
use anyhow::{anyhow, Context};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use vdpg::print::check::{check, Bead, CheckSettings};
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

#[derive(Args)]
pub(crate) struct CheckArgs {
    /// A G-code file: its extruding moves, in file order.
    #[arg(long, conflicts_with = "paths")]
    gcode: Option<PathBuf>,
    /// Paths JSON written by `vdpg plan --paths`.
    #[arg(long)]
    paths: Option<PathBuf>,
    /// The order `--paths` are printed in.
    #[arg(long, value_enum, default_value_t = Order::File)]
    order: Order,
    /// Printer profile (built-in name or a .toml file): its `[head]`.
    #[arg(long)]
    printer: Option<String>,
    /// Bead width (mm); default the plan's `d_sep` (0.7).
    #[arg(long, value_name = "MM")]
    bead_width: Option<f64>,
    /// Bead height (mm); default the spacing of the two lowest Z levels
    /// of a G-code file, or `d_sep · sin 60°` for paths.
    #[arg(long, value_name = "MM")]
    bead_height: Option<f64>,
    /// Sampling step along the roads (mm).
    #[arg(long, default_value_t = 0.25, value_name = "MM")]
    step: f64,
    /// Collisions listed (the report counts them all).
    #[arg(long, default_value_t = 10, value_name = "N")]
    list: usize,
    /// Write the report as JSON.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
}

pub(crate) fn run(args: CheckArgs) -> Result<(), Failure> {
    let printer = Printer::of(args.printer.as_deref()).code(EXIT_INPUT)?;
    if let Some(s) = &args.summary {
        check_writable(s).code(crate::exit::EXIT_OUTPUT)?;
    }
    let (roads, source) = if let Some(g) = &args.gcode {
        let text = read_input_text(g)
            .with_context(|| format!("cannot read {}", g.display()))
            .code(EXIT_INPUT)?;
        let tp = vdpg::gcode::read_toolpath(&text)
            .with_context(|| format!("invalid G-code {}", g.display()))
            .code(EXIT_INPUT)?;
        (tp.paths, g.display().to_string())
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
        (paths, p.display().to_string())
    } else {
        return Err(anyhow!("give --gcode FILE or --paths FILE")).code(EXIT_INPUT);
    };
    let d_sep = vdpg::PlanParams::default().d_sep();
    let width = args.bead_width.unwrap_or(d_sep);
    let height = args.bead_height.unwrap_or_else(|| {
        if args.gcode.is_some() {
            let mut z: Vec<f64> = roads.iter().flatten().map(|p| p.z).collect();
            z.sort_by(f64::total_cmp);
            z.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
            match z.as_slice() {
                [a, b, ..] => b - a,
                [a] => *a,
                [] => d_sep,
            }
        } else {
            d_sep * 60f64.to_radians().sin()
        }
    });
    for (flag, v) in [
        ("--bead-width", width),
        ("--bead-height", height),
        ("--step", args.step),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(anyhow!("{flag} must be a positive length, got {v}")).code(EXIT_INPUT);
        }
    }
    let head = printer.profile.head;
    let settings = CheckSettings {
        step: args.step,
        ..CheckSettings::default()
    };
    let r = check(&roads, &head, Bead { width, height }, &settings);
    println!(
        "{source}: {} roads, {:.1} mm; head: {}° cone {} mm tall from a {} mm tip, body {} mm \
         radius; bead {width:.3} × {height:.3} mm",
        roads.len(),
        r.length,
        head.cone_half_angle,
        head.cone_height,
        head.tip_radius,
        head.body_radius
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
    for c in r.collisions.iter().take(args.list) {
        let with = c
            .with_road
            .map_or("the bed".to_owned(), |k| format!("road {k}"));
        println!(
            "  road {} at ({:.3}, {:.3}, {:.3}): {:?} meets {with}",
            c.road, c.at[0], c.at[1], c.at[2], c.part
        );
    }
    if let Some(s) = &args.summary {
        let json = serde_json::json!({
            "source": source,
            "roads": roads.len(),
            "length": r.length,
            "clear_length": r.clear_length,
            "supported_length": r.supported_length,
            "supported_share": r.supported_share(),
            "colliding_roads": r.colliding_roads,
            "colliding_samples": r.colliding_samples,
            "collisions": r.collisions,
            "head": head,
            "bead": { "width": width, "height": height },
        });
        let text = serde_json::to_string_pretty(&json)
            .map_err(anyhow::Error::from)
            .code(EXIT_INPUT)?;
        write_atomic(s, text.as_bytes()).code(crate::exit::EXIT_OUTPUT)?;
    }
    Ok(())
}
