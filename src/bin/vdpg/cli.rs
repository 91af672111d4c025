//! Flags, validation and the subcommands.

use anyhow::{anyhow, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vdpg::config::Config;
use vdpg::fieldio::{self, Format, ReadOptions};
use vdpg::gcode::emit::{self, EmitError, EmitOptions, EmitReport};
use vdpg::metrics::{self, MetricsConfig, PlanMetrics};
use vdpg::printer::PrinterProfile;
use vdpg::{cases, io, plan, preview, OrientationField, PlanParams};

/// An error with the exit code it maps to.
pub(crate) struct Failure {
    pub error: anyhow::Error,
    pub code: u8,
}

pub(crate) const EXIT_FAILURE: u8 = 1;
pub(crate) const EXIT_INPUT: u8 = 3;
pub(crate) const EXIT_OUTPUT: u8 = 4;

pub(crate) trait Code<T> {
    fn code(self, code: u8) -> std::result::Result<T, Failure>;
}

impl<T> Code<T> for Result<T> {
    fn code(self, code: u8) -> std::result::Result<T, Failure> {
        self.map_err(|error| Failure { error, code })
    }
}

#[derive(Parser)]
#[command(
    name = "vdpg",
    version,
    about = "Field-aligned deposition paths for material-extrusion 3D printing (VDPG)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan deposition paths through an orientation field.
    Plan(PlanArgs),
    /// Quality figures of a plan (paths JSON) or of a G-code file.
    Metrics(MetricsArgs),
    /// Convert a field file (or a built-in case) to another format, chosen
    /// by the output's extension: .json, .vtk, .vti or .vdpg.
    Convert(ConvertArgs),
    /// List the built-in cases.
    Cases,
    /// List the built-in printer profiles.
    Printers,
    /// Run the planner daemon: receive field blocks, plan, publish paths.
    Serve(crate::serve::ServeArgs),
    /// Publish a field file to the daemon in blocks.
    Publish(crate::publish::PublishArgs),
    /// Mirror the daemon's plan and write G-code per committed generation.
    Stream(crate::stream::StreamArgs),
    /// Send a G-code file to a printer (serial port) or print host
    /// (OctoPrint, Moonraker).
    Send(crate::send::SendArgs),
    /// A Marlin-like virtual printer on a pseudo-terminal (tests, benches).
    #[command(hide = true)]
    VirtualPrinter(crate::virtual_printer::VirtualPrinterArgs),
    /// Print the daemon's status.
    Status(crate::status::StatusArgs),
    /// Write the field's solid as a closed STL mesh (for slicers).
    ExportStl(crate::export_stl::ExportStlArgs),
    /// Run the whole pipeline on the MBB beam: producer, daemon and
    /// streamer as separate processes; writes G-code and a preview.
    Demo(crate::demo::DemoArgs),
    /// Topology-optimise a load case and write its orientation field.
    Optimize(crate::optimize::OptimizeArgs),
}

/// Flags every pipeline process takes.
#[derive(Args)]
pub(crate) struct PipelineArgs {
    /// Service prefix: processes with the same prefix form one pipeline
    /// (1-24 characters of [A-Za-z0-9_-]).
    #[arg(long, default_value = "vdpg")]
    pub prefix: String,
    /// A configuration file (TOML, see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a setting, e.g. `--set plan.d_term=0.35` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Args)]
pub(crate) struct FieldArgs {
    /// A built-in case (see `vdpg cases`).
    #[arg(long, conflicts_with = "field")]
    case: Option<String>,
    /// A field file: .json, .vtk (legacy VTK), .vti (VTK ImageData) or
    /// .vdpg (snapshot), by extension (docs/field-format.md).
    #[arg(long)]
    field: Option<PathBuf>,
    /// Name of the density cell array in a VTK field (default: density,
    /// rho, xPhys, … or the only scalar array).
    #[arg(long, value_name = "NAME")]
    density_array: Option<String>,
    /// Name of the orientation cell array in a VTK field (default:
    /// orientation, direction, … or the only 3-component array).
    #[arg(long, value_name = "NAME")]
    orientation_array: Option<String>,
    /// A configuration file (TOML, see config/default.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a setting, e.g. `--set plan.d_term=0.35` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

#[derive(Args)]
struct PlanArgs {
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
    /// Colour the preview's paths by layer (mean Z) or, per segment, by the
    /// alignment error against the field (0-90°).
    #[arg(long, value_name = "BY", default_value = "layer", value_parser = ["layer", "alignment"])]
    colour_by: String,
    /// Write the G-code (Marlin/RepRap flavour, Klipper-compatible): paths
    /// ordered by layer with short travels, placed on the printer's bed.
    #[arg(long, short = 'o', visible_alias = "gcode", value_name = "FILE")]
    output: Option<PathBuf>,
    /// Printer profile: a built-in name (see `vdpg printers`) or a TOML
    /// file (docs/gcode.md).
    #[arg(long, value_name = "PROFILE", default_value = vdpg::printer::DEFAULT_PRINTER)]
    printer: String,
    /// Write the paths as VTK PolyData (legacy ASCII `.vtk`, for ParaView)
    /// with per-point `layer` and `path_id`.
    #[arg(long, value_name = "FILE")]
    vtk: Option<PathBuf>,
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

#[derive(Args)]
struct ConvertArgs {
    #[command(flatten)]
    input: FieldArgs,
    /// The field file to write; its extension picks the format.
    #[arg(long, short = 'o', value_name = "FILE")]
    output: PathBuf,
}

#[derive(Args)]
struct MetricsArgs {
    #[command(flatten)]
    input: FieldArgs,
    /// Paths JSON written by `vdpg plan --paths`.
    #[arg(long, conflicts_with = "gcode", required_unless_present = "gcode")]
    paths: Option<PathBuf>,
    /// A G-code file: its extruding moves are the paths.
    #[arg(long)]
    gcode: Option<PathBuf>,
    /// Where the G-code put the part (machine = part + offset): `X,Y,Z` in
    /// mm, or `fit` to centre the extrusions on the solid and put the first
    /// layer on its bottom (a slicer's file). Default: the offset vdpg
    /// writes into its own files, else none.
    #[arg(long, requires = "gcode", value_name = "X,Y,Z|fit")]
    offset: Option<String>,
    /// Print the figures as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run() -> std::result::Result<(), Failure> {
    let cli = Cli::parse();
    match cli.command {
        Command::Plan(a) => cmd_plan(a),
        Command::Metrics(a) => cmd_metrics(a),
        Command::Convert(a) => cmd_convert(a),
        Command::Serve(a) => crate::serve::run(a),
        Command::Publish(a) => crate::publish::run(a),
        Command::Stream(a) => crate::stream::run(a),
        Command::Send(a) => crate::send::run(a),
        Command::VirtualPrinter(a) => crate::virtual_printer::run(a),
        Command::Status(a) => crate::status::run(a),
        Command::ExportStl(a) => crate::export_stl::run(a),
        Command::Demo(a) => crate::demo::run(a),
        Command::Optimize(a) => crate::optimize::run(a),
        Command::Cases => {
            for name in cases::CASE_NAMES {
                println!("{name}");
            }
            Ok(())
        }
        Command::Printers => {
            for (name, _) in vdpg::printer::BUILTIN_PRINTERS {
                let p = PrinterProfile::builtin(name)
                    .with_context(|| format!("built-in profile {name}"))
                    .code(EXIT_FAILURE)?;
                let default = if name == vdpg::printer::DEFAULT_PRINTER {
                    " (default)"
                } else {
                    ""
                };
                println!("{name}{default}: {}", p.name);
            }
            Ok(())
        }
    }
}

/// The configuration, the validated parameters and the field.
pub(crate) struct Loaded {
    pub config: Config,
    pub params: PlanParams,
    pub metrics: MetricsConfig,
    pub field: OrientationField,
    pub source: String,
}

/// Reads the configuration (file and `--set` overrides) and validates the
/// planner parameters.
pub(crate) fn load_config(path: Option<&Path>, set: &[String]) -> Result<(Config, PlanParams)> {
    let text = match path {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("cannot read config file {}", p.display()))?,
        None => String::new(),
    };
    let config = Config::from_toml(&text, set).with_context(|| match path {
        Some(p) => format!("in config file {}", p.display()),
        None => "in --set".to_owned(),
    })?;
    let params = PlanParams::new(config.plan.clone()).context("invalid [plan] parameters")?;
    Ok((config, params))
}

pub(crate) fn load(args: &FieldArgs) -> Result<Loaded> {
    let (config, params) = load_config(args.config.as_deref(), &args.set)?;
    let metrics = config
        .metrics
        .resolve(params.d_sep())
        .context("invalid [metrics] settings")?;
    let threshold = params.solid_threshold();
    let (field, source) = match (&args.case, &args.field) {
        (Some(name), _) => (
            cases::by_name(name, threshold).with_context(|| format!("built-in case {name:?}"))?,
            format!("case {name}"),
        ),
        (None, Some(path)) => {
            let options = ReadOptions {
                solid_threshold: threshold,
                arrays: vdpg::vtk::image::ArrayNames {
                    density: args.density_array.clone(),
                    orientation: args.orientation_array.clone(),
                },
            };
            (read_field_file(path, &options)?, path.display().to_string())
        }
        (None, None) => {
            return Err(anyhow!(
                "no field given: use --case NAME (see `vdpg cases`) or --field FILE"
            ))
        }
    };
    Ok(Loaded {
        config,
        params,
        metrics,
        field,
        source,
    })
}

/// Reads a field file in the format its extension names.
pub(crate) fn read_field_file(path: &Path, options: &ReadOptions) -> Result<OrientationField> {
    let format = Format::from_path(path)?;
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read field file {}", path.display()))?;
    fieldio::read_field(&bytes, format, options)
        .with_context(|| format!("invalid field file {}", path.display()))
}

/// Reads a field file's values as written (for `vdpg publish`, which
/// forwards them unchanged); VTK arrays by their default names.
pub(crate) fn read_raw_field_file(path: &Path) -> Result<io::RawField> {
    let format = Format::from_path(path)?;
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read field file {}", path.display()))?;
    fieldio::read_raw_field(&bytes, format, &ReadOptions::default())
        .with_context(|| format!("invalid field file {}", path.display()))
}

/// Writes a field file (atomically) in the format its extension names.
pub(crate) fn write_field_file(path: &Path, field: &OrientationField) -> Result<()> {
    let format = Format::from_path(path)?;
    write_atomic(path, &fieldio::write_field(field, format))
}

fn cmd_convert(args: ConvertArgs) -> std::result::Result<(), Failure> {
    // Refuse an unknown output extension before reading anything.
    Format::from_path(&args.output)
        .context("-o")
        .code(EXIT_INPUT)?;
    let loaded = load(&args.input).code(EXIT_INPUT)?;
    write_field_file(&args.output, &loaded.field).code(EXIT_OUTPUT)?;
    let [nx, ny, nz] = loaded.field.grid().dims();
    println!(
        "{}: {nx} x {ny} x {nz} elements written to {}",
        loaded.source,
        args.output.display()
    );
    Ok(())
}

/// A built-in printer profile by name, or a profile file by path (a value
/// ending in `.toml` or naming an existing file).
pub(crate) fn load_printer(spec: &str) -> Result<PrinterProfile> {
    let path = Path::new(spec);
    if spec.ends_with(".toml") || path.is_file() {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read printer profile {}", path.display()))?;
        PrinterProfile::from_toml(&text)
            .with_context(|| format!("in printer profile {}", path.display()))
    } else {
        PrinterProfile::builtin(spec).context("--printer")
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, flushed
/// and synced, then renamed over the target.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let name = path
        .file_name()
        .ok_or_else(|| anyhow!("{} is not a file path", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

fn cmd_plan(args: PlanArgs) -> std::result::Result<(), Failure> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build_global()
        .context("starting the worker threads")
        .code(EXIT_FAILURE)?;
    let loaded = load(&args.input).code(EXIT_INPUT)?;
    let Loaded { params, field, .. } = &loaded;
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
    let result = plan::plan_with(field, params, None, &mut |p| {
        bar.set_length(p.initial_total as u64);
        bar.set_position(p.initial_done as u64);
        bar.set_message(format!("{} paths", p.paths));
    });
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
        Some((before, after, t.elapsed().as_secs_f64()))
    };

    let printer = load_printer(&args.printer).code(EXIT_INPUT)?;
    let emitted = gcode_text(&result.paths, params, &printer);
    let compared = (args.compare || args.baseline_gcode.is_some()).then(|| {
        crate::baseline::build(
            field,
            &result.paths,
            params,
            &loaded.metrics,
            &printer,
            args.compare,
            args.baseline_spacing,
        )
    });
    let mut summary = json!({
        "source": loaded.source,
        "plan": loaded.config.plan,
        "metrics_settings": loaded.config.metrics,
        "plan_seconds": plan_seconds,
        "threads": rayon::current_num_threads(),
        "stats": result.stats,
        "metrics": figures.as_ref().map(|f| &f.1),
        "spacing_before_linearization": figures.as_ref().map(|f| json!({
            "min_spacing": f.0.min, "p1_spacing": f.0.p1, "measured_segments": f.0.measured,
        })),
        "metrics_seconds": figures.as_ref().map(|f| f.2),
        "printer": printer.name,
        "gcode": match &emitted {
            Ok(e) => report_json(&e.report),
            Err(e) => json!({ "refused": format!("{e:#}") }),
        },
    });
    if let Some(Ok(c)) = &compared {
        summary["baseline"] = crate::baseline::summary_json(c);
    }
    if let Some(path) = &args.paths {
        let text = io::paths_to_json(
            &result.paths,
            json!({ "source": loaded.source, "plan": loaded.config.plan }),
        );
        write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    if args.svg.is_some() || args.png.is_some() {
        let title = match &figures {
            Some((_, m, _)) => format!(
                "{} - {} paths, coverage {:.2} %, over-deposition {:.2} %",
                loaded.source,
                result.paths.len(),
                m.coverage * 100.0,
                m.over_deposition * 100.0
            ),
            None => format!("{} - {} paths", loaded.source, result.paths.len()),
        };
        let opts = preview::PreviewOptions {
            title: Some(title),
            road_width: params.d_sep(),
            layer: args.layer,
            layer_height: layer_height(params),
            colour: if args.colour_by == "alignment" {
                preview::PathColour::Alignment
            } else {
                preview::PathColour::Layer
            },
            ..Default::default()
        };
        let picture = preview::svg(field, &result.paths, &opts);
        if let Some(path) = &args.svg {
            write_atomic(path, picture.as_bytes()).code(EXIT_OUTPUT)?;
        }
        if let Some(path) = &args.png {
            let png = crate::png::render(&picture)
                .context("rendering the PNG preview")
                .code(EXIT_FAILURE)?;
            write_atomic(path, &png).code(EXIT_OUTPUT)?;
        }
    }
    if let Some(path) = &args.vtk {
        // Layers from the Z grouping alone (no tour needed); −1 everywhere
        // for a non-planar plan.
        let layers = vdpg::order::order(
            &result.paths,
            &vdpg::order::OrderOptions {
                improve: false,
                ..Default::default()
            },
        )
        .map_or_else(
            |_| vec![-1; result.paths.len()],
            |o| o.layer_indices(result.paths.len()),
        );
        let text = vdpg::vtk::polydata(&result.paths, &layers)
            .context("writing VTK")
            .code(EXIT_FAILURE)?;
        write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    if let Some(path) = &args.summary {
        let text = serde_json::to_string_pretty(&summary)
            .context("serialising the summary")
            .code(EXIT_FAILURE)?;
        write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    if !args.quiet {
        println!(
            "{}: {} paths planned in {:.2} s",
            loaded.source,
            result.paths.len(),
            plan_seconds
        );
        let s = &result.stats;
        println!(
            "  {} integration steps ({:.0}/s), {} seeds considered, {} short paths dropped",
            s.integration_steps,
            s.integration_steps as f64 / plan_seconds.max(1e-9),
            s.seeds_considered,
            s.paths_too_short
        );
        if let Some((before, after, secs)) = &figures {
            print_metrics(after, Some(before), *secs);
        }
        match &emitted {
            Ok(e) => print_gcode_report(&e.report, &printer.name),
            Err(e) => println!("  no G-code: {e}"),
        }
        match (&compared, &figures) {
            (Some(Ok(c)), Some((_, m, _))) => crate::baseline::print_table(
                m,
                emitted.as_ref().ok().map(|e| &e.report),
                c,
                c.baseline.layers.len(),
            ),
            (Some(Err(e)), _) => println!("  no baseline: {e:#}"),
            _ => {}
        }
    }
    if let Some(path) = &args.baseline_gcode {
        let c = compared
            .expect("built when --baseline-gcode is given")
            .with_context(|| format!("not writing {}", path.display()))
            .code(EXIT_INPUT)?;
        let e = c
            .emitted
            .map_err(anyhow::Error::new)
            .with_context(|| format!("not writing {}", path.display()))
            .code(EXIT_INPUT)?;
        write_atomic(path, e.text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    // The G-code last: when it is refused, every other output is written.
    if let Some(path) = &args.output {
        let e = emitted
            .map_err(|e: EmitError| anyhow::Error::new(e))
            .with_context(|| format!("not writing {}", path.display()))
            .code(EXIT_INPUT)?;
        write_atomic(path, e.text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    Ok(())
}

/// The G-code of a plan, as `vdpg plan -o` and `vdpg stream` write it: the
/// emitter with beads `d_sep` wide and `d_sep·sin 60°` high (the layer
/// spacing of planar plans).
pub(crate) fn gcode_text(
    paths: &[Vec<vdpg::Vec3>],
    params: &PlanParams,
    printer: &PrinterProfile,
) -> std::result::Result<emit::Emitted, EmitError> {
    emit::emit(
        paths,
        &EmitOptions {
            printer,
            road_width: params.d_sep(),
            layer_height: layer_height(params),
            order: Default::default(),
            max_merge_deviation: emit::DEFAULT_MAX_MERGE_DEVIATION,
        },
    )
}

/// Layer spacing of planar plans, `d_sep·sin 60°`.
pub(crate) fn layer_height(params: &PlanParams) -> f64 {
    params.d_sep() * (std::f64::consts::PI / 3.0).sin()
}

fn report_json(r: &EmitReport) -> serde_json::Value {
    let travel = |t: &vdpg::order::Travel| json!({ "length": t.length, "count": t.count });
    json!({
        "layers": r.layers,
        "paths": r.paths,
        "offset": r.offset.to_array(),
        "travel": travel(&r.travel),
        "travel_input_order": travel(&r.input_travel),
        "travel_greedy": travel(&r.greedy_travel),
        "order_budget_exhausted": r.order_budget_exhausted,
        "retractions": r.retractions,
        "print_length": r.print_length,
        "print_feed": r.print_feed,
        "first_layer_feed": r.first_layer_feed,
        "filament_length": r.filament_length,
        "filament_volume": r.filament_volume,
        "filament_mass": r.filament_mass,
        "print_time_seconds": r.print_time,
        "bead_area": r.bead_area,
        "e_per_mm": r.e_per_mm,
        "merged": {
            "min_segment_first_layer": r.merged.min_segment_first_layer,
            "min_segment": r.merged.min_segment,
            "points_removed": r.merged.points_removed,
            "paths_changed": r.merged.paths_changed,
            "short_paths": r.merged.short_paths,
            "max_deviation": r.merged.max_deviation,
            "short_segments_kept": r.merged.short_segments_kept,
        },
    })
}

fn print_gcode_report(r: &EmitReport, printer: &str) {
    println!(
        "  G-code ({printer}): {} layers, {} paths; travel {:.1} mm in {} moves \
         (input order {:.1} mm, greedy {:.1} mm), {} retractions",
        r.layers,
        r.paths,
        r.travel.length,
        r.travel.count,
        r.input_travel.length,
        r.greedy_travel.length,
        r.retractions
    );
    let t = r.print_time;
    println!(
        "  print time {}h{:02}m (acceleration-free estimate, a lower bound)  filament {:.2} m, {:.1} g",
        (t / 3600.0).floor(),
        ((t % 3600.0) / 60.0).round(),
        r.filament_length / 1000.0,
        r.filament_mass
    );
    let m = &r.merged;
    println!(
        "  segment floor {:.3} mm ({:.3} first layer): {} points merged in {} paths \
         (max deviation {:.4} mm), {} short segments kept in place, {} paths shorter than the floor",
        m.min_segment,
        m.min_segment_first_layer,
        m.points_removed,
        m.paths_changed,
        m.max_deviation,
        m.short_segments_kept,
        m.short_paths
    );
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.4}"))
}

fn print_metrics(m: &PlanMetrics, before: Option<&metrics::Spacing>, secs: f64) {
    println!(
        "  paths: {}  total length {:.1} mm  (mean {:.2}, min {:.2}, max {:.2})",
        m.path_count, m.total_length, m.mean_path_length, m.min_path_length, m.max_path_length
    );
    if let Some(b) = before {
        println!(
            "  min spacing before linearisation: {}  (1st percentile {})",
            fmt_opt(b.min),
            fmt_opt(b.p1)
        );
    }
    println!(
        "  min spacing after linearisation:  {}  (1st percentile {})",
        fmt_opt(m.min_spacing),
        fmt_opt(m.p1_spacing)
    );
    println!(
        "  coverage {:.2} % (±{:.2} bound, ±{:.4} s.e.)  overlap {:.2} %  over-deposition {:+.2} %  outside solid {:.1} mm³",
        m.coverage * 100.0,
        m.coverage_error_bound * 100.0,
        m.coverage_std_error * 100.0,
        m.overlap * 100.0,
        m.over_deposition * 100.0,
        m.outside_solid_volume
    );
    println!(
        "  volumes: solid {:.0}  union in solid {:.0}  tubes {:.0} mm³",
        m.solid_volume, m.union_volume_in_solid, m.tube_volume
    );
    println!(
        "  alignment error {}°  (metrics took {:.2} s)",
        fmt_opt(m.alignment_error_deg),
        secs
    );
}

fn cmd_metrics(args: MetricsArgs) -> std::result::Result<(), Failure> {
    let loaded = load(&args.input).code(EXIT_INPUT)?;
    let mut toolpath = None;
    let paths = if let Some(p) = &args.paths {
        let text = std::fs::read_to_string(p)
            .with_context(|| format!("cannot read {}", p.display()))
            .code(EXIT_INPUT)?;
        io::paths_from_json(&text)
            .with_context(|| format!("invalid paths file {}", p.display()))
            .code(EXIT_INPUT)?
    } else if let Some(g) = &args.gcode {
        let text = std::fs::read_to_string(g)
            .with_context(|| format!("cannot read {}", g.display()))
            .code(EXIT_INPUT)?;
        let mut tp = vdpg::gcode::read_toolpath(&text)
            .with_context(|| format!("invalid G-code file {}", g.display()))
            .code(EXIT_INPUT)?;
        let paths = std::mem::take(&mut tp.paths);
        toolpath = Some(tp);
        // Files vdpg wrote say where they placed the plan: undo it, so the
        // paths meet the field again.
        let offset = match args.offset.as_deref() {
            None => emit::read_offset(&text),
            Some("fit") => Some(
                vdpg::gcode::fit_offset(&loaded.field, &paths)
                    .ok_or_else(|| anyhow!("--offset fit: the G-code extrudes nothing"))
                    .code(EXIT_INPUT)?,
            ),
            Some(xyz) => Some(parse_offset(xyz).code(EXIT_INPUT)?),
        };
        match offset {
            Some(off) => {
                if !args.json {
                    println!(
                        "(undoing the bed placement: offset {:.3} {:.3} {:.3} mm)",
                        off.x, off.y, off.z
                    );
                }
                paths
                    .into_iter()
                    .map(|p| p.into_iter().map(|q| q - off).collect())
                    .collect()
            }
            None => paths,
        }
    } else {
        unreachable!("clap requires --paths or --gcode")
    };
    let t = Instant::now();
    let m = metrics::compute(&loaded.field, &paths, &loaded.metrics)
        .context("computing metrics")
        .code(EXIT_INPUT)?;
    if args.json {
        let mut v = serde_json::to_value(&m)
            .context("serialising")
            .code(EXIT_FAILURE)?;
        if let Some(tp) = &toolpath {
            v["gcode"] = json!({
                "extrusion_moves": tp.extrusion_moves,
                "travel_moves": tp.travel_moves,
                "travel_length": tp.travel_length,
                "filament_length": tp.filament_length,
                "motion_time_seconds": tp.motion_time,
                "untimed_moves": tp.untimed_moves,
            });
        }
        println!(
            "{}",
            serde_json::to_string_pretty(&v)
                .context("serialising")
                .code(EXIT_FAILURE)?
        );
    } else {
        println!("{}: {} paths", loaded.source, paths.len());
        print_metrics(&m, None, t.elapsed().as_secs_f64());
        if let Some(tp) = &toolpath {
            println!(
                "  G-code: {} extruding moves, travel {:.1} mm in {} moves, filament {:.1} mm, \
                 motion time {:.1} min (acceleration-free, every move at its F)",
                tp.extrusion_moves,
                tp.travel_length,
                tp.travel_moves,
                tp.filament_length,
                tp.motion_time / 60.0
            );
        }
    }
    Ok(())
}

/// `--offset X,Y,Z`.
fn parse_offset(text: &str) -> Result<vdpg::Vec3> {
    let v: Vec<f64> = text
        .split(',')
        .map(|w| w.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .filter(|v: &Vec<f64>| v.len() == 3)
        .ok_or_else(|| anyhow!("--offset must be `fit` or three numbers X,Y,Z, got {text:?}"))?;
    Ok(vdpg::Vec3::new(v[0], v[1], v[2]))
}
