//! `vdpg plan`: plan a field, then write each output the flags ask for.
//!
//! [`run`] computes once (plan, metrics, G-code, baseline, summary) and
//! hands the result to one small writer per output. The G-code is written
//! last: when the emitter refuses the plan, every other output is written
//! first. A volumetric plan, which the planar emitter refuses, is written
//! as non-planar G-code for the printer's machine ([`nonplanar`]) unless
//! `--planar-only` is given.

mod baseline;
mod nonplanar;
pub(crate) mod png;

use crate::args::FieldArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT, EXIT_OUTPUT};
use crate::files::{check_road, check_writable, load_for, write_atomic, Loaded, Printer};
use crate::report::{print_gcode_report, print_metrics};
use anyhow::{anyhow, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;
use vdpg::gcode::emit::{self, EmitError, EmitOptions, Emitted};
use vdpg::metrics::{self, PlanMetrics, Spacing};
use vdpg::order::OrderError;
use vdpg::plan::Plan as PlanResult;
use vdpg::print::nonplanar::{NonPlanarEmitted, NonPlanarError, DEFAULT_MAX_TILT};
use vdpg::print::orient::{self, BuildDirection, BuildScore};
use vdpg::printer::PrinterProfile;
use vdpg::{io, plan, preview};

/// Flags of `vdpg plan`.
#[derive(Args)]
pub(crate) struct PlanArgs {
    #[command(flatten)]
    input: FieldArgs,
    /// Write the linearised paths as JSON.
    #[arg(long, value_name = "FILE")]
    paths: Option<PathBuf>,
    /// Write an SVG preview (XY projection, paths coloured by layer).
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
    /// The same preview as PNG (rendered from the SVG with resvg).
    #[arg(long, value_name = "FILE")]
    png: Option<PathBuf>,
    /// Draw only the layer around this Z in the preview (paths whose mean
    /// Z lies within half a layer of it).
    #[arg(long, value_name = "Z")]
    layer: Option<f64>,
    /// Colour the preview's paths by layer (mean Z), per segment by the
    /// alignment error against the field (0-90°), or by print order: the
    /// G-code's pieces first to last (a volumetric plan's non-planar
    /// pieces when -o or --toolpath is given), later ones drawn on top.
    #[arg(long, value_name = "BY", default_value = "layer",
          value_parser = ["layer", "alignment", "order"])]
    colour_by: String,
    /// Write the G-code (Marlin/RepRap flavour, Klipper-compatible): paths
    /// ordered by layer with short travels, placed on the printer's bed.
    /// A volumetric plan (roads that climb) is written as non-planar G-code
    /// for the printer's machine instead: 3-axis (Z varies along a road)
    /// or, with a `[kinematics]` profile such as generic-5axis-ac, 5-axis
    /// (A/C words); what that machine can print is printed, in an order
    /// where the head meets nothing printed, and what it cannot (nothing
    /// under it, or no order reaches it) is left out and reported, on
    /// stdout and in --summary under "nonplanar" (docs/3d.md). Ordering a
    /// volumetric plan takes from a second to minutes, by part and printer.
    #[arg(long, short = 'o', visible_alias = "gcode", value_name = "FILE")]
    output: Option<PathBuf>,
    /// Refuse G-code for a volumetric plan (flat layers only) instead of
    /// writing non-planar G-code: the plan's other outputs are written,
    /// and the command exits 3.
    #[arg(long)]
    planar_only: bool,
    /// Write the toolpath in the neutral per-point format robot toolchains
    /// read: a line `x y z i j k width height` per point (mm; `i j k` the
    /// unit tool axis from the tip into the nozzle), `#` comments before
    /// each piece, part coordinates as placed on the bed. The same moves
    /// as the G-code: a planar plan's are its G-code's roads with the
    /// vertical axis and the layer height.
    #[arg(long, value_name = "FILE")]
    toolpath: Option<PathBuf>,
    #[arg(long, value_name = "DEG", value_parser = parse_tilt, conflicts_with = "planar_only",
          help = max_tilt_help())]
    max_tilt: Option<f64>,
    /// Non-planar G-code: how many beads of filler may be stacked under a
    /// hole in the layer below a road (where no road of the plan passes),
    /// so the road above rests on it; 0 refuses such roads instead
    /// (vdpg::print::sequence, "Filler"). Default: 5.
    #[arg(long, value_name = "N", conflicts_with = "planar_only",
          value_parser = clap::value_parser!(u64).range(0..=10))]
    fill_layers: Option<u64>,
    /// Plan on curved layers (vdpg::plan::curved): one height map fitted
    /// so the layers follow the field's climb, the field planned layered
    /// on it and the roads lifted onto it. Each road is one layer height
    /// above the layer below, so a 3-axis printer can print it as
    /// non-planar G-code; what is given up is the field's angle to the
    /// surface (printed as "given up").
    #[arg(long)]
    curved_layers: bool,
    /// Which of the field's axes points up on the bed: `auto` picks, of
    /// the six, the one with the fewest overhanging elements (solid over
    /// void), then the least climb of the field out of the layers, then
    /// the lowest part (vdpg::print::orient); or one of +x, -x, +y, -y,
    /// +z, -z. The part is turned by a proper rotation before planning,
    /// and every output is in the turned frame, as printed. Default: +z,
    /// the field as given.
    #[arg(long, value_name = "DIR", value_parser = parse_build_direction)]
    build_direction: Option<BuildChoice>,
    /// Steepest slope of the curved layers (degrees, 0-60). Default: what
    /// the printer's flat tip allows beside a road laid before
    /// (Head::max_layer_slope; 5.7° for generic-175-04), at most 35°.
    #[arg(long, value_name = "DEG", requires = "curved_layers")]
    max_slope: Option<f64>,
    /// Printer profile: a built-in name (see `vdpg printers`) or a TOML
    /// file (docs/gcode.md). Given, it also sets the road: d_sep, d_term,
    /// seed_clearance and d_lin are Table 1's scaled by nozzle / 0.8,
    /// unless the config file or --set names them. Default:
    /// generic-175-08 with Table 1's road.
    #[arg(long, value_name = "PROFILE")]
    printer: Option<String>,
    /// Write the paths as VTK PolyData (legacy ASCII `.vtk`, for ParaView)
    /// with per-point `layer` and `path_id`.
    #[arg(long, value_name = "FILE")]
    vtk: Option<PathBuf>,
    /// Write the roads as the G-code prints them as VTK PolyData (for
    /// ParaView): one polyline per piece in print order, per point its
    /// `order`, `bead_height` and the `tool_axis` vector (a Glyph filter
    /// draws the axes). Needs -o or --toolpath; a planar plan's roads are
    /// its G-code read back, the axis +Z.
    #[arg(long, value_name = "FILE")]
    vtk_order: Option<PathBuf>,
    /// Write the summary (parameters, counters, metrics) as JSON.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Skip the quality figures (coverage and spacing take a moment).
    #[arg(long)]
    no_metrics: bool,
    /// Also plan the standard-slicer baseline (rectilinear ±45° roads on
    /// the same layers, ignoring the field) and print "field-aligned vs
    /// standard" (about doubles the metrics time).
    #[arg(long, conflicts_with = "no_metrics")]
    compare: bool,
    /// Write the standard-slicer baseline's G-code (same printer, layers
    /// and road) to FILE.
    #[arg(long, value_name = "FILE")]
    baseline_gcode: Option<PathBuf>,
    /// Distance between the baseline's road centrelines (mm); default
    /// `d_sep`. A slicer's solid infill uses `w − h·(1 − π/4)` (0.57 mm
    /// at Table 1).
    #[arg(long, value_name = "MM")]
    baseline_spacing: Option<f64>,
    /// Threads for planning and metrics: 0 for one per core (or
    /// RAYON_NUM_THREADS), 1 for the sequential planner. The plan is the
    /// same bit for bit whatever the count (docs/benchmarks.md, "Both
    /// cores").
    #[arg(long, value_name = "N", default_value_t = 0)]
    threads: usize,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

/// Quality figures of a plan: spacing before linearisation, the metrics
/// after, and the seconds they took.
struct Figures {
    before: Spacing,
    after: PlanMetrics,
    seconds: f64,
}

/// Everything `vdpg plan` computed, for the writers.
struct Planned {
    loaded: Loaded,
    result: PlanResult,
    plan_seconds: f64,
    figures: Option<Figures>,
    printer: PrinterProfile,
    emitted: Result<Emitted, EmitError>,
    /// The beads the G-code is written with: width and height (mm).
    bead: (f64, f64),
    /// The non-planar G-code, when the planar emitter refused a volumetric
    /// plan and G-code or a toolpath was asked for.
    nonplanar: Option<Result<NonPlanarEmitted, NonPlanarError>>,
    compared: Option<anyhow::Result<baseline::Compared>>,
    /// Why an empty plan is empty, when the part is smaller than a road.
    empty_hint: Option<String>,
    /// The layer surface of a curved-layer plan.
    curved: Option<plan::curved::CurvedInfo>,
    /// `--build-direction`'s choice.
    build: Option<Build>,
}

/// `vdpg plan`.
pub(crate) fn run(args: PlanArgs) -> Result<(), Failure> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build_global()
        .context("starting the worker threads")
        .code(EXIT_FAILURE)?;
    let mut p = compute(&args)?;
    if let Some(path) = &args.paths {
        write_paths(&p, path)?;
    }
    if args.svg.is_some() || args.png.is_some() {
        write_previews(&p, &args)?;
    }
    if let Some(path) = &args.vtk {
        write_vtk(&p, path)?;
    }
    if let Some(path) = &args.vtk_order {
        write_vtk_order(&p, path, args.quiet)?;
    }
    if let Some(path) = &args.summary {
        write_summary(&p, path)?;
    }
    if !args.quiet {
        print_report(&p, args.planar_only);
    }
    if let Some(path) = &args.baseline_gcode {
        write_baseline_gcode(p.compared.take(), path)?;
    }
    // The G-code last: when it is refused, every other output is written.
    if args.output.is_some() || args.toolpath.is_some() {
        write_gcode(&p, &args)?;
    }
    Ok(())
}

/// `--build-direction`: `auto` or one axis direction.
#[derive(Debug, Clone, Copy)]
enum BuildChoice {
    Auto,
    Up(BuildDirection),
}

fn parse_build_direction(s: &str) -> Result<BuildChoice, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(BuildChoice::Auto);
    }
    s.parse()
        .map(BuildChoice::Up)
        .map_err(|e: vdpg::print::orient::ParseBuildDirectionError| format!("{e}, or auto"))
}

/// The build direction in force and the six scored.
struct Build {
    up: BuildDirection,
    auto: bool,
    scores: Vec<BuildScore>,
}

/// Turns the loaded field to `--build-direction`.
fn turn_field(loaded: &mut Loaded, choice: BuildChoice) -> Result<Build, Failure> {
    let (up, auto) = match choice {
        BuildChoice::Auto => (orient::choose(&loaded.field).0, true),
        BuildChoice::Up(d) => (d, false),
    };
    let scores = BuildDirection::ALL
        .iter()
        .map(|&d| orient::score(&loaded.field, d))
        .collect();
    loaded.field = orient::reorient(&loaded.field, up)
        .map_err(anyhow::Error::new)
        .with_context(|| format!("turning {} to {up} up", loaded.source))
        .code(EXIT_INPUT)?;
    Ok(Build { up, auto, scores })
}

/// `--max-tilt`: degrees in 0–89.
fn parse_tilt(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(t) if (0.0..=89.0).contains(&t) => Ok(t),
        _ => Err(format!("{s:?} is not a tilt in degrees from 0 to 89")),
    }
}

/// `--max-tilt`'s help, with the library's default.
fn max_tilt_help() -> String {
    format!(
        "Largest tilt of the tool from vertical (degrees, 0-89) in non-planar G-code for a \
         5-axis printer (a profile with [kinematics]); refused for a 3-axis one. Default \
         {DEFAULT_MAX_TILT}°"
    )
}

/// `-o` / `--toolpath`: the G-code and the neutral toolpath, planar or
/// non-planar, or the refusal (exit 3) when neither emitter wrote any.
fn write_gcode(p: &Planned, args: &PlanArgs) -> Result<(), Failure> {
    let targets = [&args.toolpath, &args.output]
        .into_iter()
        .flatten()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(" and ");
    let not_writing = || format!("not writing {targets}");
    let (gcode, toolpath) = match (&p.emitted, &p.nonplanar) {
        (_, Some(Ok(n))) => (n.gcode.clone(), n.toolpath.clone()),
        (_, Some(Err(e))) => {
            // Its message names its source already (a pose the kinematics
            // refused): as a chain, the source would be printed twice.
            return Err(anyhow::Error::msg(e.to_string()))
                .with_context(|| nonplanar_refusal(p))
                .with_context(not_writing)
                .code(EXIT_INPUT);
        }
        (Ok(e), None) => {
            let toolpath = match args.toolpath {
                Some(_) => {
                    nonplanar::planar_toolpath(e, &p.printer.name, p.bead).code(EXIT_FAILURE)?
                }
                None => String::new(),
            };
            (e.text.clone(), toolpath)
        }
        (Err(e), None) => {
            let e = anyhow::Error::new(e.clone());
            let e = match &p.empty_hint {
                Some(h) => e.context(h.clone()),
                None => e,
            };
            return Err(e).with_context(not_writing).code(EXIT_INPUT);
        }
    };
    if let Some(path) = &args.toolpath {
        write_atomic(path, toolpath.as_bytes()).code(EXIT_OUTPUT)?;
    }
    if let Some(path) = &args.output {
        write_atomic(path, gcode.as_bytes()).code(EXIT_OUTPUT)?;
    }
    Ok(())
}

/// What the refusal of non-planar G-code is about: the plan, the printer
/// and its machine.
fn nonplanar_refusal(p: &Planned) -> String {
    format!(
        "the plan is volumetric and no non-planar G-code could be written for printer {:?} \
         ({})",
        p.printer.name,
        nonplanar::machine(&p.printer)
    )
}

/// Loads the field, plans it (with a progress bar), measures, emits the
/// G-code and, when asked, the baseline.
fn compute(args: &PlanArgs) -> Result<Planned, Failure> {
    let printer = Printer::of(args.printer.as_deref()).code(EXIT_INPUT)?;
    let mut loaded = load_for(&args.input, &printer).code(EXIT_INPUT)?;
    let build = args
        .build_direction
        .map(|c| turn_field(&mut loaded, c))
        .transpose()?;
    let Loaded { params, field, .. } = &loaded;
    if let (Some(line), false) = (loaded.road.describe(params), args.quiet) {
        eprintln!("{line}");
    }
    // Every output is checked before the plan is made for it.
    for path in [
        &args.output,
        &args.toolpath,
        &args.paths,
        &args.svg,
        &args.png,
        &args.vtk,
        &args.vtk_order,
        &args.summary,
        &args.baseline_gcode,
    ]
    .into_iter()
    .flatten()
    {
        check_writable(path).code(EXIT_OUTPUT)?;
    }
    // A plan far beyond the limit (a part in the wrong unit, say) is
    // refused in milliseconds, not planned for minutes.
    vdpg::plan::size::check(field, params)
        .map_err(anyhow::Error::new)
        .with_context(|| format!("not planning {}", loaded.source))
        .code(EXIT_INPUT)?;
    if let (Some(_), None) = (args.max_tilt, &printer.profile.kinematics) {
        return Err(anyhow!(
            "--max-tilt is for a 5-axis printer (a profile with [kinematics], such as \
             generic-5axis-ac); printer {} is 3-axis, its tool always vertical",
            printer
                .chosen
                .as_deref()
                .unwrap_or(vdpg::printer::DEFAULT_PRINTER)
        ))
        .code(EXIT_INPUT);
    }
    // A G-code the emitter would refuse is refused before planning.
    if args.output.is_some() || args.toolpath.is_some() || args.baseline_gcode.is_some() {
        // The height the plan will have: its layer lattice's.
        let h = vdpg::layers::lattice(field, params).map_or(params.layer_height(), |l| l.height);
        check_road(params, h, &printer.profile).code(EXIT_INPUT)?;
        // A part far larger than the bed is refused now, not after its plan.
        vdpg::gcode::emit::check_fits_before_planning(field, &printer.profile)
            .map_err(anyhow::Error::new)
            .with_context(|| format!("not planning {}", loaded.source))
            .code(EXIT_INPUT)?;
    }
    let printer = printer.profile;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0).with_style(
            ProgressStyle::with_template(
                "{spinner} planning [{bar:30}] {pos}/{len} element seeds, {msg} ({elapsed})",
            )
            .map_err(|e| anyhow!(e))
            .code(EXIT_FAILURE)?
            .progress_chars("=> "),
        )
    };
    let started = Instant::now();
    let mut progress = |p: vdpg::place::Progress| {
        bar.set_length(p.initial_total as u64);
        bar.set_position(p.initial_done as u64);
        bar.set_message(format!("{} paths", p.paths));
    };
    let (result, curved) = if args.curved_layers {
        // By default no steeper than the printer's flat tip lays roads side
        // by side (the order's cone is half a sample step wider). On
        // 5-axis too: where a sloped layer meets the flat bed the head
        // cannot tilt with it (docs/3d.md).
        let settings = plan::curved::CurvedSettings {
            max_slope_deg: args.max_slope.unwrap_or_else(|| {
                printer
                    .head
                    .max_layer_slope(params.d_sep(), 0.5 * vdpg::print::sequence::DEFAULT_STEP)
                    .min(plan::curved::DEFAULT_MAX_SLOPE)
            }),
            ..plan::curved::CurvedSettings::default()
        };
        let (plan, info) = plan::curved::plan_curved(field, params, &settings, &mut progress)
            .map_err(anyhow::Error::new)
            .with_context(|| format!("not planning {} on curved layers", loaded.source))
            .code(EXIT_INPUT)?;
        (plan, Some(info))
    } else {
        (plan::plan_with(field, params, None, &mut progress), None)
    };
    bar.finish_and_clear();
    let plan_seconds = started.elapsed().as_secs_f64();

    let figures = if args.no_metrics {
        None
    } else {
        let t = Instant::now();
        let before = metrics::spacing(&result.streamlines, loaded.metrics.spacing_radius)
            .context("computing spacing")
            .code(EXIT_FAILURE)?;
        let after = metrics::compute(field, &result.paths, &loaded.metrics)
            .context("computing metrics")
            .code(EXIT_FAILURE)?;
        Some(Figures {
            before,
            after,
            seconds: t.elapsed().as_secs_f64(),
        })
    };

    let emit_options =
        EmitOptions::for_plan(params, &printer).with_layer_height(result.layer_height(params));
    let emitted = emit::emit(&result.paths, &emit_options);
    let bead = (emit_options.road_width, emit_options.layer_height);
    // A plan whose roads climb: written for the printer's machine as it is.
    let nonplanar = match &emitted {
        Err(EmitError::NonPlanar(OrderError::NonPlanar { .. }))
            if !args.planar_only && (args.output.is_some() || args.toolpath.is_some()) =>
        {
            let ranks = curved.as_ref().map(|c| c.ranks(&result.paths));
            Some(nonplanar::emit(
                &result.paths,
                &printer,
                bead,
                args.max_tilt,
                args.fill_layers.map(|n| n as usize),
                ranks.as_deref(),
                args.quiet,
            ))
        }
        _ => None,
    };
    let compared = (args.compare || args.baseline_gcode.is_some()).then(|| {
        baseline::build(
            field,
            &result.paths,
            params,
            &loaded.metrics,
            &emit_options,
            args.compare,
            args.baseline_spacing,
        )
    });
    let empty_hint = result
        .paths
        .is_empty()
        .then(|| small_part_hint(&loaded.field, loaded.params.d_sep()))
        .flatten();
    Ok(Planned {
        loaded,
        result,
        plan_seconds,
        figures,
        printer,
        emitted,
        bead,
        nonplanar,
        compared,
        empty_hint,
        curved,
        build,
    })
}

/// For an empty plan: if the solid is narrower than one road in the layer
/// plane, what it measures and how to give its unit (a field written in
/// metres, as FE codes in SI units do, is a thousandth of its size here).
fn small_part_hint(field: &vdpg::OrientationField, d_sep: f64) -> Option<String> {
    let g = field.grid();
    let (mut lo, mut hi) = (
        vdpg::Vec3::splat(f64::INFINITY),
        vdpg::Vec3::splat(f64::NEG_INFINITY),
    );
    for i in (0..g.element_count()).filter(|&i| field.is_solid(i)) {
        let c = g.element_coords(i);
        let a =
            g.to_world(vdpg::Vec3::new(c[0] as f64, c[1] as f64, c[2] as f64) * g.element_size());
        lo = lo.min(a);
        hi = hi.max(a + g.element_size());
    }
    let d = hi - lo;
    (d.x.min(d.y) < d_sep).then(|| {
        format!(
            "the part ({} × {} × {} mm) is smaller than one road ({d_sep} mm) across: if the \
             field's lengths are in metres or inches, give --units m or --units in (or a \
             \"units\" key in a JSON field)",
            short(d.x),
            short(d.y),
            short(d.z)
        )
    })
}

/// `v` with three significant digits.
fn short(v: f64) -> String {
    format!(
        "{}",
        vdpg::model::Num(format!("{v:.3e}").parse().unwrap_or(v))
    )
}

/// `--paths`: the linearised paths as JSON.
fn write_paths(p: &Planned, path: &std::path::Path) -> Result<(), Failure> {
    let text = io::paths_to_json(
        &p.result.paths,
        json!({ "source": p.loaded.source, "plan": p.loaded.config.plan }),
    );
    write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)
}

/// `--svg` / `--png`: the preview.
fn write_previews(p: &Planned, args: &PlanArgs) -> Result<(), Failure> {
    let loaded = &p.loaded;
    let ordered = if args.colour_by == "order" {
        printed_order(p, args.quiet)?
    } else {
        None
    };
    let paths = ordered.as_ref().unwrap_or(&p.result.paths);
    let title = match &p.figures {
        Some(f) => format!(
            "{} - {} paths, coverage {:.2} %, over-deposition {:.2} %",
            loaded.source,
            paths.len(),
            f.after.ratios.coverage * 100.0,
            f.after.ratios.over_deposition * 100.0
        ),
        None => format!("{} - {} paths", loaded.source, paths.len()),
    };
    let opts = preview::PreviewOptions {
        title: Some(title),
        road_width: loaded.params.d_sep(),
        layer: args.layer,
        layer_height: p.result.layer_height(&loaded.params),
        colour: match args.colour_by.as_str() {
            "alignment" => preview::PathColour::Alignment,
            "order" => preview::PathColour::Order,
            _ => preview::PathColour::Layer,
        },
        ..Default::default()
    };
    let picture = preview::svg(&loaded.field, paths, &opts);
    if let Some(path) = &args.svg {
        write_atomic(path, picture.as_bytes()).code(EXIT_OUTPUT)?;
    }
    if let Some(path) = &args.png {
        let png = png::render(&picture)
            .context("rendering the PNG preview")
            .code(EXIT_FAILURE)?;
        write_atomic(path, &png).code(EXIT_OUTPUT)?;
    }
    Ok(())
}

/// The roads as the G-code prints them, in plan coordinates: the
/// non-planar writer's pieces, else the planar G-code's paths read back and
/// unplaced; `None` (plan order) when no G-code was made.
fn printed_order(p: &Planned, quiet: bool) -> Result<Option<Vec<vdpg::DepositionPath>>, Failure> {
    if let Some(Ok(e)) = &p.nonplanar {
        let offset = vdpg::Vec3::from(e.report.offset);
        return Ok(Some(
            e.moves
                .iter()
                .filter(|m| m.extruding)
                .map(|m| m.points.iter().map(|&q| q - offset).collect())
                .collect(),
        ));
    }
    let Ok(e) = &p.emitted else {
        if !quiet {
            eprintln!(
                "note: no G-code to take the order from (pass -o): the preview is in plan order"
            );
        }
        return Ok(None);
    };
    let placement = emit::Placement {
        offset: e.report.offset,
        rotation_deg: e.report.rotation_deg,
    };
    let roads = vdpg::gcode::read_toolpath(&e.text)
        .context("reading back the G-code for the preview's order")
        .code(EXIT_FAILURE)?
        .paths;
    Ok(Some(
        roads
            .iter()
            .map(|r| r.iter().map(|&q| placement.undo(q)).collect())
            .collect(),
    ))
}

/// `--vtk-order`: the printed roads in print order, with bead heights and
/// tool axes, in the plan's frame.
fn write_vtk_order(p: &Planned, path: &std::path::Path, quiet: bool) -> Result<(), Failure> {
    let text = match &p.nonplanar {
        Some(Ok(e)) => vdpg::vtk::toolpath(&e.moves, -vdpg::Vec3::from(e.report.offset), p.bead.1),
        _ => {
            let Some(roads) = printed_order(p, quiet)? else {
                return Err(anyhow!(
                    "--vtk-order needs the G-code's order: pass -o (or --toolpath)"
                ))
                .code(EXIT_INPUT);
            };
            let moves: Vec<vdpg::print::check::Move> = roads
                .into_iter()
                .map(vdpg::print::check::Move::road)
                .collect();
            vdpg::vtk::toolpath(&moves, vdpg::Vec3::ZERO, p.bead.1)
        }
    }
    .context("writing the toolpath as VTK")
    .code(EXIT_FAILURE)?;
    write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)
}

/// `--vtk`: the paths as VTK PolyData with their layers.
fn write_vtk(p: &Planned, path: &std::path::Path) -> Result<(), Failure> {
    let paths = &p.result.paths;
    // Layers from the Z grouping alone (no tour needed); −1 everywhere for
    // a non-planar plan.
    let layers = vdpg::order::order(
        paths,
        &vdpg::order::OrderOptions {
            improve: false,
            ..Default::default()
        },
    )
    .map_or_else(|_| vec![-1; paths.len()], |o| o.layer_indices(paths.len()));
    let text = vdpg::vtk::polydata(paths, &layers)
        .context("writing VTK")
        .code(EXIT_FAILURE)?;
    write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)
}

/// `--summary`: parameters, counters, metrics and G-code figures as JSON.
fn write_summary(p: &Planned, path: &std::path::Path) -> Result<(), Failure> {
    let figures = p.figures.as_ref();
    let mut summary = json!({
        "source": p.loaded.source,
        "plan": p.loaded.config.plan,
        "metrics_settings": p.loaded.config.metrics,
        "plan_seconds": p.plan_seconds,
        "threads": rayon::current_num_threads(),
        "stats": p.result.stats,
        "layout": layout_json(&p.result, &p.loaded.params),
        "link": link_json(&p.result),
        "metrics": figures.map(|f| &f.after),
        "spacing_before_linearization": figures.map(|f| json!({
            "min_spacing": f.before.summary.min, "p1_spacing": f.before.summary.p1, "measured_segments": f.before.summary.measured,
        })),
        "metrics_seconds": figures.map(|f| f.seconds),
        "printer": p.printer.name,
        "road": p.loaded.road.summary_json(&p.loaded.params),
        "gcode": match &p.emitted {
            Ok(e) => serde_json::to_value(&e.report)
                .context("serialising the G-code report")
                .code(EXIT_FAILURE)?,
            Err(e) => json!({ "refused": format!("{e:#}") }),
        },
    });
    if let Some(n) = &p.nonplanar {
        summary["nonplanar"] = nonplanar::summary_json(n).code(EXIT_FAILURE)?;
    }
    if let Some(b) = &p.build {
        summary["build_direction"] = json!({
            "up": b.up.name(),
            "auto": b.auto,
            "scores": b.scores.iter().map(|s| json!({
                "up": s.direction.name(),
                "overhanging_elements": s.overhangs,
                "overhang_share": s.overhang_share,
                "climb_mean_deg": s.climb_mean_deg,
                "height": s.height,
            })).collect::<Vec<_>>(),
        });
    }
    if let Some(c) = &p.curved {
        summary["curved"] = json!({
            "max_slope_deg": c.max_slope_deg,
            "scale": c.scale,
            "tilt_mean_deg": c.tilt.mean_deg,
            "tilt_max_deg": c.tilt.max_deg,
            "flat_tilt_mean_deg": c.flat_tilt.mean_deg,
            "flat_tilt_max_deg": c.flat_tilt.max_deg,
            "vertical_elements": c.vertical,
            "spacing_factor": c.spacing_factor,
        });
    }
    if let Some(Ok(c)) = &p.compared {
        summary["baseline"] = baseline::summary_json(c);
    }
    let text = serde_json::to_string_pretty(&summary)
        .context("serialising the summary")
        .code(EXIT_FAILURE)?;
    write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)
}

/// The summary's `layout`: layered (the lattice in world z) or volumetric,
/// and the field's tilt.
fn layout_json(plan: &plan::Plan, params: &vdpg::PlanParams) -> serde_json::Value {
    let tilt = plan.layout.tilt();
    if let vdpg::layers::Layout::Curved {
        lattice,
        max_slope_deg,
        ..
    } = &plan.layout
    {
        return json!({
            "kind": "curved",
            "layers": lattice.count,
            "layer_height": lattice.height,
            "max_slope_deg": max_slope_deg,
            "tilt_mean_deg": tilt.mean_deg,
            "tilt_max_deg": tilt.max_deg,
        });
    }
    match plan.layout.lattice() {
        Some(l) => json!({
            "kind": "layered",
            "layers": l.count,
            "layer_height": l.height,
            "tilt_mean_deg": tilt.mean_deg,
            "tilt_max_deg": tilt.max_deg,
            "max_layer_tilt_deg": params.max_layer_tilt(),
        }),
        None => json!({
            "kind": "volumetric",
            "tilt_mean_deg": tilt.mean_deg,
            "tilt_max_deg": tilt.max_deg,
            "max_layer_tilt_deg": params.max_layer_tilt(),
            "layered_enabled": params.layered(),
        }),
    }
}

/// The summary's `link`: what linking joined.
fn link_json(plan: &plan::Plan) -> serde_json::Value {
    json!({
        "pieces": plan.pieces.len(),
        "contour_pieces": plan.contour_pieces,
        "contour_length": contour_length(plan),
        "roads": plan.paths.len(),
        "stats": plan.link,
    })
}

/// Total length (mm) of the plan's contour roads.
fn contour_length(plan: &plan::Plan) -> f64 {
    plan.pieces[..plan.contour_pieces]
        .iter()
        .flat_map(|p| p.windows(2))
        .map(|w| (w[1] - w[0]).length())
        .sum()
}

/// One line on what linking joined.
fn link_line(plan: &plan::Plan) -> String {
    let l = &plan.link;
    format!(
        "  linked: {} pieces ({} of them contour roads, {:.0} mm) into {} roads with {} \
         connectors ({:.0} mm); {} pairs of ends refused (left the solid {}, too close to a road {})",
        plan.pieces.len(),
        plan.contour_pieces,
        contour_length(plan),
        plan.paths.len(),
        l.joins,
        l.connector_length,
        l.outside_solid + l.too_close,
        l.outside_solid,
        l.too_close
    )
}

/// One line on how the plan was laid out.
fn layout_line(plan: &plan::Plan, params: &vdpg::PlanParams) -> String {
    let tilt = plan.layout.tilt();
    if let vdpg::layers::Layout::Curved {
        lattice,
        max_slope_deg,
        ..
    } = &plan.layout
    {
        return format!(
            "  curved layers: {} layers of {:.3} mm, steepest slope {:.1}°; the field's \
             angle to the layers given up: mean {:.2}°, max {:.2}°",
            lattice.count, lattice.height, max_slope_deg, tilt.mean_deg, tilt.max_deg
        );
    }
    match plan.layout.lattice() {
        Some(l) if tilt.max_deg > 0.0 => format!(
            "  layered: {} layers of {:.3} mm; orientations projected onto the layers \
             (out-of-plane angle given up: mean {:.2}°, max {:.2}°)",
            l.count, l.height, tilt.mean_deg, tilt.max_deg
        ),
        Some(l) => format!("  layered: {} layers of {:.3} mm", l.count, l.height),
        None if !params.layered() => "  volumetric (layered = false)".to_owned(),
        None => format!(
            "  volumetric: orientations leave the layer plane by up to {:.1}° \
             (mean {:.1}°), more than max_layer_tilt {}°: no flat layers",
            tilt.max_deg,
            tilt.mean_deg,
            params.max_layer_tilt()
        ),
    }
}

/// The report on standard output.
/// "build direction: +y up (…)" with the figures of the chosen direction
/// and of the field as given.
fn build_line(b: &Build, solid: usize) -> String {
    let of = |d: BuildDirection| b.scores.iter().find(|s| s.direction == d);
    let fig = |s: &BuildScore| {
        format!(
            "{} of {solid} elements overhang, the field climbs {:.2}° out of the layers \
             (mean), {:.1} mm tall",
            s.overhangs, s.climb_mean_deg, s.height
        )
    };
    let how = if b.auto {
        "chosen of six by --build-direction auto"
    } else {
        "--build-direction"
    };
    let mut line = format!("  build direction: {} up ({how})", b.up);
    if let Some(s) = of(b.up) {
        line += &format!(": {}", fig(s));
    }
    if let (Some(s), false) = (of(BuildDirection::PosZ), b.up == BuildDirection::PosZ) {
        line += &format!("; as given (+z up): {}", fig(s));
    }
    line
}

fn print_report(p: &Planned, planar_only: bool) {
    let paths = &p.result.paths;
    println!(
        "{}: {} paths planned in {:.2} s",
        p.loaded.source,
        paths.len(),
        p.plan_seconds
    );
    if let Some(b) = &p.build {
        println!("{}", build_line(b, p.loaded.field.solid_count()));
    }
    println!("{}", layout_line(&p.result, &p.loaded.params));
    if let Some(c) = &p.curved {
        println!(
            "  (flat layers would give up mean {:.2}°, max {:.2}°; surface scaled by {:.3} \
             to the slope limit; {} vertical elements; spacing across layers holds to \
             {:.3} of d_term)",
            c.flat_tilt.mean_deg, c.flat_tilt.max_deg, c.scale, c.vertical, c.spacing_factor
        );
    }
    if p.result.layout.lattice().is_some() {
        println!("{}", link_line(&p.result));
    }
    let s = &p.result.stats;
    println!(
        "  {} integration steps ({:.0}/s), {} seeds considered, {} short paths dropped",
        s.integration_steps,
        s.integration_steps as f64 / p.plan_seconds.max(1e-9),
        s.seeds_considered,
        s.paths_too_short
    );
    if let Some(f) = &p.figures {
        print_metrics(&f.after, Some(&f.before), f.seconds);
    }
    match (&p.emitted, &p.nonplanar) {
        (Err(EmitError::NonPlanar(why)), Some(Ok(n))) => {
            nonplanar::print_report(n, &p.printer.name, &why.to_string())
        }
        (_, Some(Err(e))) => println!("  no G-code: {}: {e}", nonplanar_refusal(p)),
        (Ok(e), _) => print_gcode_report(&e.report, &p.printer.name),
        (Err(e), _) => {
            println!("  no G-code: {e}");
            if let Some(h) = &p.empty_hint {
                println!("  {h}");
            }
            if matches!(e, EmitError::NonPlanar(OrderError::NonPlanar { .. })) && !planar_only {
                println!("  (-o writes it as non-planar G-code for the printer's machine)");
            }
        }
    }
    match (&p.compared, &p.figures) {
        (Some(Ok(c)), Some(f)) => baseline::print_table(
            &f.after,
            p.emitted.as_ref().ok().map(|e| &e.report),
            c,
            c.baseline.layers.len(),
        ),
        (Some(Err(e)), _) => println!("  no baseline: {e:#}"),
        _ => {}
    }
}

/// `--baseline-gcode`: the standard-slicer baseline's G-code.
fn write_baseline_gcode(
    compared: Option<anyhow::Result<baseline::Compared>>,
    path: &std::path::Path,
) -> Result<(), Failure> {
    let c = compared
        .ok_or_else(|| anyhow!("no baseline was built"))
        .code(EXIT_FAILURE)?
        .with_context(|| format!("not writing {}", path.display()))
        .code(EXIT_INPUT)?;
    let e = c
        .emitted
        .map_err(anyhow::Error::new)
        .with_context(|| format!("not writing {}", path.display()))
        .code(EXIT_INPUT)?;
    write_atomic(path, e.text.as_bytes()).code(EXIT_OUTPUT)
}
