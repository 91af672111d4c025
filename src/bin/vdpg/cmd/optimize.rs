//! `vdpg optimize`: run the built-in topology optimiser and write its field,
//! or with `--publish` send its iterations to the daemon (`vdpg serve`) as
//! successive generations of one field id.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure};
use crate::exit::{EXIT_FAILURE, EXIT_INPUT, EXIT_OUTPUT};
use crate::files::wire_exact_json;
use crate::files::{load_config, producer_options, wire_field, write_atomic, write_field_file};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use vdpg::fieldio::{self, Format, ReadOptions};
use vdpg::io::RawField;
use vdpg::topopt::{self, LinearSolver, Options, Problem, Smoother};
use vdpg::OrientationField;
use vdpg_ipc::producer::{ProducerConfig, Until, Verdict};
use vdpg_ipc::FieldProducer;

/// Flags of `vdpg optimize`.
#[derive(Args)]
pub(crate) struct OptimizeArgs {
    /// Load case: mbb, cantilever, lbracket or 3d.
    #[arg(long, default_value = "mbb")]
    case: String,
    /// Output field file (.json, .vtk, .vti or .vdpg by extension,
    /// docs/field-format.md); required without
    /// `--publish`. With `--publish` the final field as the daemon received
    /// it (every value rounded to f32), so `vdpg plan --field FILE` plans
    /// what the pipeline planned.
    #[arg(
        long,
        short = 'o',
        value_name = "FILE",
        required_unless_present = "publish"
    )]
    output: Option<PathBuf>,
    /// Without `--publish`: also write every N-th iteration's field beside
    /// the output, as `STEM-0005.EXT` and so on. With `--publish`: publish
    /// every N-th iteration (default 1) instead; the final field is always
    /// published.
    #[arg(long, value_name = "N")]
    every: Option<usize>,
    /// Publish the iterations to the daemon (`vdpg serve` under `--prefix`)
    /// as successive generations of one field id, the final field last
    /// with the final flag; exits once the daemon accepted it. Before each
    /// further generation the optimiser waits until the daemon planned the
    /// previous one, so a planner slower than the optimiser slows it down
    /// (no generation is skipped).
    #[arg(long)]
    publish: bool,
    /// With `--publish`: field id of the generations.
    #[arg(long, default_value_t = 1, requires = "publish")]
    field_id: u64,
    /// With `--publish`: largest block, in elements.
    #[arg(long, default_value_t = 4096, requires = "publish")]
    block_elements: u32,
    /// With `--publish`: seconds to wait for the daemon (per generation).
    #[arg(long, default_value_t = 30.0, requires = "publish")]
    timeout: f64,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Elements along x (default: the case's).
    #[arg(long)]
    nelx: Option<usize>,
    /// Elements along y (default: the case's).
    #[arg(long)]
    nely: Option<usize>,
    /// Elements along z: layers of the extruded field for the plane stress
    /// cases, the mesh depth for 3d (default: the case's).
    #[arg(long)]
    nelz: Option<usize>,
    /// Edge length of the output field's elements (default 4 for mbb, the
    /// paper's, else 1).
    #[arg(long)]
    element_size: Option<f64>,
    /// Volume fraction of the design domain (default: the case's).
    #[arg(long)]
    volfrac: Option<f64>,
    /// SIMP penalty.
    #[arg(long, default_value_t = Options::default().penalty)]
    penal: f64,
    /// Density filter radius, in elements.
    #[arg(long, default_value_t = Options::default().filter_radius)]
    rmin: f64,
    /// OC move limit.
    #[arg(long = "move", default_value_t = Options::default().move_limit)]
    move_limit: f64,
    /// Poisson's ratio.
    #[arg(long, default_value_t = Options::default().poisson)]
    nu: f64,
    /// Iterations at most.
    #[arg(long, default_value_t = Options::default().max_iterations)]
    max_iter: usize,
    /// Stop when the largest density change falls below this.
    #[arg(long, default_value_t = Options::default().tolerance)]
    tol: f64,
    /// Linear solver: auto (see docs/topopt.md), cholesky, pcg (Jacobi
    /// preconditioner) or mg (multigrid preconditioner).
    #[arg(long, default_value = "auto", value_parser = ["auto", "cholesky", "pcg", "mg"])]
    solver: String,
    /// Multigrid smoother (with --solver mg): jacobi or chebyshev.
    #[arg(long, default_value = "jacobi", value_parser = ["jacobi", "chebyshev"])]
    smoother: String,
    /// Multigrid pre- and post-smoothing steps (with --solver mg).
    #[arg(long, default_value_t = topopt::fem::DEFAULT_MG_SWEEPS)]
    mg_sweeps: usize,
    /// Relative residual at which PCG (or multigrid CG) stops.
    #[arg(long, default_value_t = topopt::fem::DEFAULT_PCG_TOLERANCE)]
    cg_tol: f64,
    /// PCG iterations at most per solve (multigrid CG: default 500).
    #[arg(long)]
    cg_max_iter: Option<usize>,
    /// Density at or above which an element of the field is solid
    /// (default: the configuration's, `--config` / `--set`).
    #[arg(long)]
    threshold: Option<f64>,
}

/// Writes a field in the format its extension names (`.json`, `.vtk`,
/// `.vti`, `.vdpg`; docs/field-format.md). `wire_exact`: every value
/// rounded to `f32` first, as the daemon receives it, so that `vdpg plan`
/// of the file plans what the daemon planned.
fn write_field(path: &Path, field: &OrientationField, wire_exact: bool) -> Result<()> {
    let format = Format::from_path(path)?;
    if !wire_exact {
        return write_field_file(path, field);
    }
    let text = wire_exact_json(field);
    if format == Format::Json {
        return write_atomic(path, text.as_bytes());
    }
    let options = ReadOptions {
        solid_threshold: field.solid_threshold(),
        ..Default::default()
    };
    let rounded = fieldio::read_field(text.as_bytes(), Format::Json, &options)
        .context("rounding the field to f32")?;
    write_field_file(path, &rounded)
}

/// `dir/stem-0005.ext` for `dir/stem.ext`.
fn iteration_path(path: &Path, index: usize) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(|| "field".into(), |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}-{index:04}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{index:04}"),
    };
    path.with_file_name(name)
}

/// A field as a producer sends it: the values exactly as they are.
fn raw_of(field: &OrientationField) -> RawField {
    RawField {
        grid: *field.grid(),
        densities: field.densities().to_vec(),
        orientations: field.orientations().to_vec(),
    }
}

/// The producer of `--publish` and what it printed.
struct Publishing {
    producer: FieldProducer,
    field_id: u64,
    quiet: bool,
}

impl Publishing {
    /// Publishes one generation; a rejection is an error.
    fn send(&mut self, field: &OrientationField, what: &str, final_flag: bool) -> Result<()> {
        // A further generation follows a non-final one: wait for its plan
        // first (the daemon is busy meanwhile), as `vdpg publish` does.
        let until = if final_flag {
            Until::Accepted
        } else {
            Until::Planned
        };
        let sent = self
            .producer
            .send(wire_field(&raw_of(field))?, final_flag, until)?;
        if let Verdict::Rejected(reason) = sent.verdict {
            bail!(
                "field {} generation {} ({what}) rejected by the daemon: {reason}",
                self.field_id,
                sent.generation
            );
        }
        if !self.quiet {
            println!(
                "  field {} generation {}{}: accepted by the daemon ({what}; {} of {} blocks sent)",
                self.field_id,
                sent.generation,
                if final_flag { " (final)" } else { "" },
                sent.blocks_sent,
                sent.blocks_total
            );
        }
        Ok(())
    }
}

pub(crate) fn run(a: OptimizeArgs) -> std::result::Result<(), Failure> {
    a.pipeline.init_log();
    let (_, params) =
        load_config(a.pipeline.config.as_deref(), &a.pipeline.set).code(EXIT_INPUT)?;
    let threshold = a.threshold.unwrap_or_else(|| params.solid_threshold());
    // An unknown extension is refused before hours of optimisation.
    if let Some(o) = &a.output {
        Format::from_path(o)
            .with_context(|| format!("-o {}", o.display()))
            .code(EXIT_INPUT)?;
    }
    let defaults = topopt::default_dims(&a.case)
        .ok_or_else(|| {
            anyhow!(
                "unknown load case {:?}; known cases: {}",
                a.case,
                topopt::PROBLEM_NAMES.join(", ")
            )
        })
        .code(EXIT_INPUT)?;
    let dims = [
        a.nelx.unwrap_or(defaults[0]),
        a.nely.unwrap_or(defaults[1]),
        a.nelz.unwrap_or(defaults[2]),
    ];
    let problem = Problem::by_name(&a.case, dims)
        .with_context(|| format!("load case {}", a.case))
        .code(EXIT_INPUT)?;
    let element_size = a.element_size.unwrap_or(if a.case == "mbb" {
        vdpg::cases::MBB_ELEMENT_SIZE
    } else {
        1.0
    });
    if !(element_size.is_finite() && element_size > 0.0) {
        return Err(anyhow!(
            "--element-size must be positive, got {element_size}"
        ))
        .code(EXIT_INPUT);
    }
    if a.every == Some(0) {
        return Err(anyhow!("--every must be at least 1")).code(EXIT_INPUT);
    }
    if !(threshold > 0.0 && threshold <= 1.0) {
        return Err(anyhow!("--threshold must be in (0, 1], got {threshold}")).code(EXIT_INPUT);
    }
    let options = Options {
        volume_fraction: a.volfrac,
        penalty: a.penal,
        filter_radius: a.rmin,
        move_limit: a.move_limit,
        poisson: a.nu,
        max_iterations: a.max_iter,
        tolerance: a.tol,
        solver: match a.solver.as_str() {
            "cholesky" => LinearSolver::Cholesky,
            "pcg" => LinearSolver::Pcg {
                rel_tol: a.cg_tol,
                max_iterations: a.cg_max_iter.unwrap_or(topopt::fem::DEFAULT_PCG_ITERATIONS),
            },
            "mg" => LinearSolver::Multigrid {
                rel_tol: a.cg_tol,
                max_iterations: a.cg_max_iter.unwrap_or(topopt::fem::DEFAULT_MG_ITERATIONS),
                smoother: if a.smoother == "chebyshev" {
                    Smoother::Chebyshev
                } else {
                    Smoother::Jacobi
                },
                sweeps: a.mg_sweeps,
            },
            _ if a.cg_tol != topopt::fem::DEFAULT_PCG_TOLERANCE || a.cg_max_iter.is_some() => {
                return Err(anyhow!(
                    "--cg-tol and --cg-max-iter need --solver pcg or mg"
                ))
                .code(EXIT_INPUT)
            }
            _ if a.smoother != "jacobi" || a.mg_sweeps != topopt::fem::DEFAULT_MG_SWEEPS => {
                return Err(anyhow!("--smoother and --mg-sweeps need --solver mg")).code(EXIT_INPUT)
            }
            _ => LinearSolver::Auto,
        },
        ..Options::default()
    };
    // The daemon must answer before the optimiser starts.
    let mut publishing = if a.publish {
        let config = ProducerConfig {
            field_id: a.field_id,
            block_elements: a.block_elements,
            all_blocks: false,
            first_generation: None,
        };
        let options = producer_options(config, a.timeout);
        let producer = FieldProducer::connect(&a.pipeline.prefix, options)
            .and_then(|p| p.ready().map(|_| p))
            .with_context(|| format!("no daemon under prefix {:?}", a.pipeline.prefix))
            .code(EXIT_FAILURE)?;
        Some(Publishing {
            producer,
            field_id: a.field_id,
            quiet: a.pipeline.quiet,
        })
    } else {
        None
    };
    let every = a.every.unwrap_or(1);
    if !a.pipeline.quiet {
        println!(
            "{}: {} x {} x {} elements ({}), {} degrees of freedom",
            a.case,
            dims[0],
            dims[1],
            dims[2],
            match problem.analysis {
                topopt::Analysis::PlaneStress { .. } => "plane stress, extruded",
                topopt::Analysis::Solid => "3-D hexahedra",
            },
            problem.dof_count()
        );
    }
    // Intermediate fields are written from inside the callback; its first
    // failure is kept and reported after the run stops.
    let mut write_error: Option<Failure> = None;
    let outcome = topopt::optimize(&problem, &options, &mut |it| {
        if !a.pipeline.quiet {
            let cg = if it.solve.iterations > 0 {
                format!(", {} CG iterations", it.solve.iterations)
            } else {
                String::new()
            };
            println!(
                "  it {:4}  compliance {:14.6}  volume {:.4}  change {:.4}  ({:.3} s, solve {:.3} s{cg})",
                it.index, it.compliance, it.volume_fraction, it.change, it.seconds, it.solve_seconds
            );
        }
        if write_error.is_some() {
            return;
        }
        if let Some(p) = &mut publishing {
            // The last iteration's field is followed by the final one at
            // once: only that is published.
            let last = it.index == a.max_iter || it.change < a.tol;
            if it.index % every == 0 && !last {
                write_error = it
                    .field(element_size, threshold)
                    .with_context(|| format!("iteration {} has no valid field", it.index))
                    .and_then(|f| p.send(&f, &format!("iteration {}", it.index), false))
                    .code(EXIT_FAILURE)
                    .err();
            }
            return;
        }
        if let (Some(n), Some(output)) = (a.every, &a.output) {
            if it.index % n == 0 {
                let path = iteration_path(output, it.index);
                let result = it
                    .field(element_size, threshold)
                    .with_context(|| format!("iteration {} has no valid field", it.index))
                    .code(EXIT_FAILURE)
                    .and_then(|f| write_field(&path, &f, false).code(EXIT_OUTPUT));
                write_error = result.err();
            }
        }
    });
    if let Some(e) = write_error {
        return Err(e);
    }
    let outcome = outcome.context("optimisation failed").code(EXIT_INPUT)?;
    let field = outcome
        .field(element_size, threshold)
        .context("the optimised design is not a valid field")
        .code(EXIT_FAILURE)?;
    if let Some(output) = &a.output {
        write_field(output, &field, a.publish).code(EXIT_OUTPUT)?;
    }
    if let Some(p) = &mut publishing {
        p.send(
            &field,
            &format!("final field after {} iterations", outcome.iterations),
            true,
        )
        .code(EXIT_FAILURE)?;
    }
    if !a.pipeline.quiet {
        println!(
            "{} after {} iterations: compliance {:.6}, {} of {} elements solid; \
             {:.2} s ({:.2} s in solves, {:?}, {} free dofs, {} matrix entries, {} in the factor, \
             {} CG iterations){}",
            if outcome.converged {
                "converged"
            } else {
                "stopped at the iteration limit"
            },
            outcome.iterations,
            outcome.compliance,
            field.solid_count(),
            field.grid().element_count(),
            outcome.seconds,
            outcome.solve_seconds,
            outcome.solver,
            outcome.free_dofs,
            outcome.matrix_entries,
            outcome.factor_entries,
            outcome.cg_iterations,
            match &a.output {
                Some(o) => format!("; wrote {}", o.display()),
                None => String::new(),
            }
        );
    }
    Ok(())
}
