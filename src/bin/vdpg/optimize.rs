//! `vdpg optimize`: run the built-in topology optimiser and write its field.

use crate::cli::{write_atomic, Code, Failure, EXIT_FAILURE, EXIT_INPUT, EXIT_OUTPUT};
use anyhow::{anyhow, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use vdpg::topopt::{self, LinearSolver, Options, Problem};
use vdpg::OrientationField;

/// Flags of `vdpg optimize`.
#[derive(Args)]
pub(crate) struct OptimizeArgs {
    /// Load case: mbb, cantilever, lbracket or 3d.
    #[arg(long, default_value = "mbb")]
    case: String,
    /// Output field file (JSON, docs/field-format.md).
    #[arg(long, short = 'o', value_name = "FILE")]
    output: PathBuf,
    /// Also write every N-th iteration's field beside the output, as
    /// `STEM-0005.EXT` and so on.
    #[arg(long, value_name = "N")]
    every: Option<usize>,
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
    /// Linear solver: auto (Cholesky up to 60000 free dofs, else pcg),
    /// cholesky or pcg.
    #[arg(long, default_value = "auto", value_parser = ["auto", "cholesky", "pcg"])]
    solver: String,
    /// Relative residual at which PCG stops.
    #[arg(long, default_value_t = topopt::fem::DEFAULT_PCG_TOLERANCE)]
    cg_tol: f64,
    /// PCG iterations at most per solve.
    #[arg(long, default_value_t = topopt::fem::DEFAULT_PCG_ITERATIONS)]
    cg_max_iter: usize,
    /// Density at or above which an element of the field is solid.
    #[arg(long, default_value_t = vdpg::field::DEFAULT_SOLID_THRESHOLD)]
    threshold: f64,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

/// Writes a field in the format its extension names. The one place to add
/// formats: only JSON exists so far.
fn write_field(path: &Path, field: &OrientationField) -> Result<()> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") | None => write_atomic(path, vdpg::io::field_to_json(field).as_bytes()),
        Some(other) => Err(anyhow!(
            "cannot write {}: unknown field format .{other} (supported: .json)",
            path.display()
        )),
    }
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

pub(crate) fn run(a: OptimizeArgs) -> std::result::Result<(), Failure> {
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
    if !(a.threshold > 0.0 && a.threshold <= 1.0) {
        return Err(anyhow!(
            "--threshold must be in (0, 1], got {}",
            a.threshold
        ))
        .code(EXIT_INPUT);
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
                max_iterations: a.cg_max_iter,
            },
            _ if a.cg_tol != topopt::fem::DEFAULT_PCG_TOLERANCE
                || a.cg_max_iter != topopt::fem::DEFAULT_PCG_ITERATIONS =>
            {
                return Err(anyhow!("--cg-tol and --cg-max-iter need --solver pcg"))
                    .code(EXIT_INPUT)
            }
            _ => LinearSolver::Auto,
        },
        ..Options::default()
    };
    if !a.quiet {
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
        if !a.quiet {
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
        if let Some(n) = a.every {
            if it.index % n == 0 {
                let path = iteration_path(&a.output, it.index);
                let result = it
                    .field(element_size, a.threshold)
                    .with_context(|| format!("iteration {} has no valid field", it.index))
                    .code(EXIT_FAILURE)
                    .and_then(|f| write_field(&path, &f).code(EXIT_OUTPUT));
                write_error = result.err();
            }
        }
    });
    if let Some(e) = write_error {
        return Err(e);
    }
    let outcome = outcome.context("optimisation failed").code(EXIT_INPUT)?;
    let field = outcome
        .field(element_size, a.threshold)
        .context("the optimised design is not a valid field")
        .code(EXIT_FAILURE)?;
    write_field(&a.output, &field).code(EXIT_OUTPUT)?;
    if !a.quiet {
        println!(
            "{} after {} iterations: compliance {:.6}, {} of {} elements solid; \
             {:.2} s ({:.2} s in solves, {:?}, {} free dofs, {} matrix entries, {} in the factor, \
             {} CG iterations); wrote {}",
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
            a.output.display()
        );
    }
    Ok(())
}
