//! One finite element solve of the topology optimiser at a moderate 3-D
//! size, Jacobi-preconditioned CG (the baseline) against multigrid CG
//! (both smoothers) and, for reference, the sparse Cholesky, in the same
//! run. Figures and the command are in `docs/topopt.md` ("Multigrid").
//!
//! Fixture `cantilever-3d-24x12x12`: the `3d` case (clamped face, edge
//! load) on 24 × 12 × 12 hexahedra (3 456 elements, 12 168 free degrees of
//! freedom) with SIMP moduli (`p = 3`, `Emin = 1e-9`) of a smooth density
//! pattern spanning 0 to 1, as mid-optimisation designs have; each
//! measurement includes the setup (pattern, hierarchy or symbolic
//! factorisation) and a solve to a relative residual of 1e-8 from zero.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::time::Duration;
use vdpg::topopt::fem::{analyse, LinearSolver, Smoother};
use vdpg::topopt::Problem;
use vdpg::Real;

fn moduli(problem: &Problem) -> Vec<Real> {
    let [nx, ny, nz] = problem.dims;
    (0..nx * ny * nz)
        .map(|e| {
            let (x, y, z) = (
                (e % nx) as Real,
                ((e / nx) % ny) as Real,
                (e / (nx * ny)) as Real,
            );
            let d: Real = (0.5 + 0.6 * (0.5 * x).sin() * (0.7 * y).cos() * (0.4 * z + 1.0).sin())
                .clamp(0.0, 1.0);
            1e-9 + d.powi(3) * (1.0 - 1e-9)
        })
        .collect()
}

fn solve(c: &mut Criterion) {
    let problem = Problem::cantilever_3d(24, 12, 12).expect("valid mesh");
    let m = moduli(&problem);
    let mut group = c.benchmark_group("topopt-solve/cantilever-3d-24x12x12");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    let mg = |smoother| LinearSolver::Multigrid {
        rel_tol: 1e-8,
        max_iterations: 500,
        smoother,
        sweeps: 2,
    };
    for (name, solver) in [
        (
            "jacobi-pcg",
            LinearSolver::Pcg {
                rel_tol: 1e-8,
                max_iterations: 20_000,
            },
        ),
        ("mg-jacobi", mg(Smoother::Jacobi)),
        ("mg-chebyshev", mg(Smoother::Chebyshev)),
        ("cholesky", LinearSolver::Cholesky),
    ] {
        let (_, stats) = analyse(&problem, 0.3, solver, &m).expect("solvable");
        eprintln!("{name}: {} CG iterations", stats.iterations);
        group.bench_function(name, |b| {
            b.iter(|| black_box(analyse(&problem, 0.3, solver, black_box(&m)).expect("solvable")))
        });
    }
    group.finish();
}

criterion_group!(benches, solve);
criterion_main!(benches);
