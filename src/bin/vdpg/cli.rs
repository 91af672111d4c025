//! Flags, validation and the subcommands.

use anyhow::{anyhow, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vdpg::config::Config;
use vdpg::metrics::{self, MetricsConfig, PlanMetrics};
use vdpg::{cases, io, plan, preview, OrientationField, PlanParams, Vec3};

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
    /// List the built-in cases.
    Cases,
    /// Run the planner daemon: receive field blocks, plan, publish paths.
    Serve(crate::serve::ServeArgs),
    /// Publish a field file to the daemon in blocks.
    Publish(crate::publish::PublishArgs),
    /// Mirror the daemon's plan and write G-code per committed generation.
    Stream(crate::stream::StreamArgs),
    /// Print the daemon's status.
    Status(crate::status::StatusArgs),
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
struct FieldArgs {
    /// A built-in case (see `vdpg cases`).
    #[arg(long, conflicts_with = "field")]
    case: Option<String>,
    /// A field file (JSON interchange format, docs/field-format.md).
    #[arg(long)]
    field: Option<PathBuf>,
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
    /// Draw only the layer around this Z in the SVG preview (paths whose
    /// mean Z lies within half a layer of it).
    #[arg(long, value_name = "Z", requires = "svg")]
    layer: Option<f64>,
    /// Write a basic G-code file (Marlin flavour, paths in ascending Z).
    #[arg(long, value_name = "FILE")]
    gcode: Option<PathBuf>,
    /// Write the summary (parameters, counters, metrics) as JSON.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Skip the quality figures (coverage and spacing take a moment).
    #[arg(long)]
    no_metrics: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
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
    /// Print the figures as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run() -> std::result::Result<(), Failure> {
    let cli = Cli::parse();
    match cli.command {
        Command::Plan(a) => cmd_plan(a),
        Command::Metrics(a) => cmd_metrics(a),
        Command::Serve(a) => crate::serve::run(a),
        Command::Publish(a) => crate::publish::run(a),
        Command::Stream(a) => crate::stream::run(a),
        Command::Status(a) => crate::status::run(a),
        Command::Cases => {
            for name in cases::CASE_NAMES {
                println!("{name}");
            }
            Ok(())
        }
    }
}

/// The configuration, the validated parameters and the field.
struct Loaded {
    config: Config,
    params: PlanParams,
    metrics: MetricsConfig,
    field: OrientationField,
    source: String,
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

fn load(args: &FieldArgs) -> Result<Loaded> {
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
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read field file {}", path.display()))?;
            let field = io::field_from_json(&text, threshold)
                .with_context(|| format!("invalid field file {}", path.display()))?;
            (field, path.display().to_string())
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

    let summary = json!({
        "source": loaded.source,
        "plan": loaded.config.plan,
        "metrics_settings": loaded.config.metrics,
        "plan_seconds": plan_seconds,
        "stats": result.stats,
        "metrics": figures.as_ref().map(|f| &f.1),
        "spacing_before_linearization": figures.as_ref().map(|f| json!({
            "min_spacing": f.0.min, "p1_spacing": f.0.p1, "measured_segments": f.0.measured,
        })),
        "metrics_seconds": figures.as_ref().map(|f| f.2),
    });
    if let Some(path) = &args.paths {
        let text = io::paths_to_json(
            &result.paths,
            json!({ "source": loaded.source, "plan": loaded.config.plan }),
        );
        write_atomic(path, text.as_bytes()).code(EXIT_OUTPUT)?;
    }
    if let Some(path) = &args.svg {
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
            layer_height: params.d_sep() * (std::f64::consts::PI / 3.0).sin(),
            ..Default::default()
        };
        write_atomic(path, preview::svg(field, &result.paths, &opts).as_bytes())
            .code(EXIT_OUTPUT)?;
    }
    if let Some(path) = &args.gcode {
        write_atomic(path, gcode_text(&result.paths, params).as_bytes()).code(EXIT_OUTPUT)?;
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
    }
    Ok(())
}

/// The G-code of a plan, as `vdpg plan --gcode` and `vdpg stream` write it:
/// paths ordered by ascending mean Z, beads `d_sep` wide and
/// `d_sep·sin 60°` high (the layer spacing of planar plans).
pub(crate) fn gcode_text(paths: &[Vec<Vec3>], params: &PlanParams) -> String {
    let mut ordered = paths.to_vec();
    order_by_z(&mut ordered);
    let opts = vdpg::gcode::BasicGcodeOptions {
        road_width: params.d_sep(),
        layer_height: layer_height(params),
        ..Default::default()
    };
    vdpg::gcode::write_basic(&ordered, &opts)
}

/// Layer spacing of planar plans, `d_sep·sin 60°`.
pub(crate) fn layer_height(params: &PlanParams) -> f64 {
    params.d_sep() * (std::f64::consts::PI / 3.0).sin()
}

/// Orders paths by ascending mean Z (the paper's layer order for planar
/// plans); ties keep their order.
fn order_by_z(paths: &mut [Vec<Vec3>]) {
    let mean_z = |p: &Vec<Vec3>| p.iter().map(|q| q.z).sum::<f64>() / p.len().max(1) as f64;
    paths.sort_by(|a, b| mean_z(a).total_cmp(&mean_z(b)));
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
        "  coverage {:.2} % (±{:.2})  overlap {:.2} %  over-deposition {:+.2} %  outside solid {:.1} mm³",
        m.coverage * 100.0,
        m.coverage_error_bound * 100.0,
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
        vdpg::gcode::read_toolpath(&text)
            .with_context(|| format!("invalid G-code file {}", g.display()))
            .code(EXIT_INPUT)?
            .paths
    } else {
        unreachable!("clap requires --paths or --gcode")
    };
    let t = Instant::now();
    let m = metrics::compute(&loaded.field, &paths, &loaded.metrics)
        .context("computing metrics")
        .code(EXIT_INPUT)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&m)
                .context("serialising")
                .code(EXIT_FAILURE)?
        );
    } else {
        println!("{}: {} paths", loaded.source, paths.len());
        print_metrics(&m, None, t.elapsed().as_secs_f64());
    }
    Ok(())
}
