use super::*;
use crate::topopt::fem::{LinearSolver, System};
use crate::topopt::Problem;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Seeded; `VDPG_TEST_SEED` reseeds.
fn rng() -> ChaCha8Rng {
    let seed = std::env::var("VDPG_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    ChaCha8Rng::seed_from_u64(seed)
}

/// SIMP moduli of random densities: a third void (`Emin = 1e-9`), a third
/// solid, the rest grey, so neighbouring elements differ by up to 1e9.
fn contrast_moduli(n: usize, rng: &mut ChaCha8Rng) -> Vec<Real> {
    (0..n)
        .map(|_| {
            let d: Real = match rng.random_range(0..3) {
                0 => 0.0,
                1 => 1.0,
                _ => rng.random_range(0.0..1.0),
            };
            1e-9 + d.powi(3) * (1.0 - 1e-9)
        })
        .collect()
}

fn fixed_mask(problem: &Problem) -> Vec<bool> {
    let mut f = vec![false; problem.dof_count()];
    for &d in &problem.fixed {
        f[d] = true;
    }
    f
}

fn mesh_of(problem: &Problem) -> (usize, [usize; 3]) {
    let [nx, ny, nz] = problem.dims;
    if problem.dim() == 2 {
        (2, [nx, ny, 1])
    } else {
        (3, [nx, ny, nz])
    }
}

fn hierarchy(problem: &Problem, smoother: Smoother, coarse_max_dofs: usize) -> (Hierarchy, System) {
    let (dim, elems) = mesh_of(problem);
    let h = Hierarchy::new(
        dim,
        elems,
        fixed_mask(problem),
        smoother,
        2,
        coarse_max_dofs,
    )
    .unwrap();
    let sys = System::new(problem, 0.3, LinearSolver::Cholesky).unwrap();
    (h, sys)
}

/// Small meshes with odd and even sizes, point supports (MBB), clamped
/// edges and faces, the L-bracket's passive corner left to the densities.
fn cases() -> Vec<Problem> {
    vec![
        Problem::mbb(9, 5, 1).unwrap(),
        Problem::mbb(12, 6, 1).unwrap(),
        Problem::cantilever(11, 8, 1).unwrap(),
        Problem::lbracket(10, 10, 1).unwrap(),
        Problem::cantilever_3d(7, 3, 5).unwrap(),
        Problem::cantilever_3d(8, 4, 4).unwrap(),
    ]
}

#[test]
fn coarse_operators_are_the_galerkin_product() {
    // A_c·e_j = Pᵀ·A·P·e_j for every coarse unit vector: the element-wise
    // construction equals the global triple product, odd sizes included.
    for problem in [
        Problem::mbb(9, 5, 1).unwrap(),
        Problem::cantilever_3d(5, 3, 4).unwrap(),
    ] {
        let (h, sys) = hierarchy(&problem, Smoother::Jacobi, 1);
        assert!(h.levels() >= 3, "{}", h.levels());
        let moduli = contrast_moduli(problem.element_count(), &mut rng());
        let ops = h.operators(&sys.element.ke, &moduli).unwrap();
        for l in 0..2 {
            let (fine, coarse) = (&ops.levels[l], &ops.levels[l + 1]);
            let nc = coarse.mesh.dofs();
            let nf = fine.mesh.dofs();
            let mut worst: Real = 0.0;
            let mut scale: Real = 0.0;
            for j in 0..nc {
                let mut ej = vec![0.0; nc];
                ej[j] = 1.0;
                let mut v = vec![0.0; nf];
                prolong_add(fine, &coarse.mesh, &ej, &mut v);
                let mut w = vec![0.0; nf];
                fine.apply(&v, &mut w);
                let mut want = vec![0.0; nc];
                restrict(fine, &coarse.mesh, &w, &mut want);
                if coarse.inactive[j] {
                    want[j] = 1.0;
                }
                let mut got = vec![0.0; nc];
                coarse.apply(&ej, &mut got);
                for (a, b) in got.iter().zip(&want) {
                    worst = worst.max((a - b).abs());
                    scale = scale.max(b.abs());
                }
            }
            assert!(worst < 1e-12 * scale, "level {l}: {worst} of {scale}");
        }
    }
}

/// `|b − A·x| / |b|` computed afresh (not CG's recurrence).
fn true_residual(ops: &Operators<'_>, b: &[Real], x: &[Real]) -> Real {
    let mut r = vec![0.0; b.len()];
    ops.levels[0].residual(b, x, &mut r);
    (dot(&r, &r) / dot(b, b)).sqrt()
}

#[test]
fn multigrid_cg_matches_cholesky_with_high_contrast() {
    let mut rng = rng();
    for problem in cases() {
        for smoother in [Smoother::Jacobi, Smoother::Chebyshev] {
            let (h, sys) = hierarchy(&problem, smoother, 20);
            assert!(h.levels() >= 2, "{:?}: {} levels", problem.dims, h.levels());
            // Moderate contrast (moduli 0.03–1): both solvers agree to the
            // tolerance.
            let mild: Vec<Real> = (0..problem.element_count())
                .map(|_| rng.random_range(0.3 as Real..1.0).powi(3))
                .collect();
            // Full SIMP contrast (Emin = 1e-9, random void and solid
            // elements): displacements reach 1e9, so |b − K·u| cannot be
            // evaluated below about 1e-16·|K|·|u| / |b| — no solver's answer
            // is known better than that floor, Cholesky's included. Here
            // MG-CG must reach that floor too: its true residual no more
            // than 10 times Cholesky's, and compliance agreeing to the
            // floor.
            let harsh = contrast_moduli(problem.element_count(), &mut rng);
            for (moduli, harsh) in [(mild, false), (harsh, true)] {
                let want = sys.refined_cholesky(&moduli, 2);
                let ops = h.operators(&sys.element.ke, &moduli).unwrap();
                let b = sys.load_vector();
                let (got, stats) = ops.cg(&b, vec![0.0; b.len()], 1e-12, 1000).unwrap();
                assert!(stats.relative_residual <= 1e-12, "{stats:?}");
                let (r_want, r_got) = (
                    true_residual(&ops, &b, &want),
                    true_residual(&ops, &b, &got),
                );
                let c_want: Real = b.iter().zip(&want).map(|(a, b)| a * b).sum();
                let c_got: Real = b.iter().zip(&got).map(|(a, b)| a * b).sum();
                let rel = (c_got - c_want).abs() / c_want;
                let tol = if harsh {
                    10.0 * r_want.max(1e-12)
                } else {
                    1e-10
                };
                assert!(
                    rel < tol,
                    "{:?} {smoother:?} harsh {harsh}: {c_got} vs {c_want}",
                    problem.dims
                );
                assert!(r_got <= 10.0 * r_want.max(1e-12), "{r_got} vs {r_want}");
                for &d in &problem.fixed {
                    assert_eq!(got[d], 0.0);
                }
            }
        }
    }
}

#[test]
fn v_cycle_is_symmetric_and_positive() {
    let mut rng = rng();
    for problem in [
        Problem::mbb(9, 5, 1).unwrap(),
        Problem::cantilever_3d(7, 3, 5).unwrap(),
    ] {
        for smoother in [Smoother::Jacobi, Smoother::Chebyshev] {
            let (h, sys) = hierarchy(&problem, smoother, 20);
            let moduli = contrast_moduli(problem.element_count(), &mut rng);
            let ops = h.operators(&sys.element.ke, &moduli).unwrap();
            let n = problem.dof_count();
            for _ in 0..5 {
                let x: Vec<Real> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let y: Vec<Real> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let (mx, my) = (ops.precondition(&x), ops.precondition(&y));
                let (ymx, xmy) = (dot(&y, &mx), dot(&x, &my));
                let scale = dot(&x, &mx).abs().max(dot(&y, &my).abs());
                assert!(
                    (ymx - xmy).abs() < 1e-10 * scale,
                    "{smoother:?}: yᵀMx {ymx} xᵀMy {xmy}"
                );
                assert!(dot(&x, &mx) > 0.0 && dot(&y, &my) > 0.0);
            }
        }
    }
}

#[test]
fn iterations_stay_nearly_flat_under_refinement() {
    // Multigrid's convergence factor is bounded independently of the mesh
    // size, so CG iterations to a fixed tolerance stay nearly constant as
    // the mesh is refined; Jacobi-PCG's grow like 1/h (they double per
    // refinement), which the second half checks so the bound is not empty.
    // Uniform density: with a fine-scale random contrast the coarse grids
    // could not represent the material, and no method is mesh-independent.
    let mut mg_its = Vec::new();
    let mut pcg_its = Vec::new();
    for k in [1, 2, 4] {
        let problem = Problem::cantilever_3d(8 * k, 2 * k, 2 * k).unwrap();
        let (h, _) = hierarchy(&problem, Smoother::Jacobi, 200);
        let sys = System::new(
            &problem,
            0.3,
            LinearSolver::Pcg {
                rel_tol: 1e-8,
                max_iterations: 100_000,
            },
        )
        .unwrap();
        let moduli = vec![1.0; problem.element_count()];
        let ops = h.operators(&sys.element.ke, &moduli).unwrap();
        let b = sys.load_vector();
        let (_, stats) = ops.cg(&b, vec![0.0; b.len()], 1e-8, 500).unwrap();
        mg_its.push(stats.iterations);
        pcg_its.push(sys.solve(&moduli, None).unwrap().1.iterations);
    }
    // Refined 4× in each direction: at most half again as many.
    assert!(
        mg_its[2] as Real <= 1.5 * mg_its[0] as Real + 2.0,
        "multigrid {mg_its:?} (Jacobi-PCG {pcg_its:?})"
    );
    assert!(
        pcg_its[2] as Real >= 2.5 * pcg_its[0] as Real,
        "Jacobi-PCG {pcg_its:?}"
    );
}
