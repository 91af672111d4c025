use super::*;

fn run(problem: &Problem, options: &Options) -> (Outcome, Vec<(Real, Real, Real)>) {
    let mut seen = Vec::new();
    let out = optimize(problem, options, &mut |it| {
        seen.push((it.compliance, it.volume_fraction, it.change));
    })
    .unwrap();
    (out, seen)
}

#[test]
fn tiny_mbb_converges_with_falling_compliance_and_the_volume_kept() {
    let problem = Problem::mbb(24, 6, 1).unwrap();
    let options = Options {
        volume_fraction: Some(0.45),
        ..Options::default()
    };
    let (out, seen) = run(&problem, &options);
    assert!(out.converged, "{} iterations", out.iterations);
    assert_eq!(seen.len(), out.iterations);
    assert_eq!(out.history.len(), out.iterations);
    // The last change is below the tolerance, earlier ones are not.
    assert!(seen.last().unwrap().2 < 0.01);
    assert!(seen[..seen.len() - 1].iter().all(|s| s.2 >= 0.01));
    // Compliance falls well below the uniform design's.
    let first = out.history[0];
    assert!(
        out.compliance < 0.8 * first,
        "{first} -> {}",
        out.compliance
    );
    // And mostly monotonically: over the first ten iterations each one is
    // no worse than the one before (SIMP with OC is not strictly monotone
    // near convergence, so later ones get a small allowance).
    for w in out.history.windows(2).take(10) {
        assert!(w[1] <= w[0] * (1.0 + 1e-9), "{:?}", out.history);
    }
    for w in out.history.windows(2) {
        assert!(w[1] <= w[0] * 1.02, "{:?}", out.history);
    }
    // The volume constraint is active and met after every update.
    let volume = out.densities.iter().sum::<Real>() / out.densities.len() as Real;
    assert!((volume - 0.45).abs() < 2e-3, "{volume}");
    for s in &seen[1..] {
        assert!((s.1 - 0.45).abs() < 2e-3, "{}", s.1);
    }
    // Densities have been pushed towards 0 and 1.
    // Densities have moved towards 0 and 1: the mean of d·(1 − d) is well
    // below the uniform start's (a thin mesh with a radius-1.5 filter keeps
    // grey edges, so not far below).
    let n = out.densities.len() as Real;
    let greyness = out.densities.iter().map(|d| d * (1.0 - d)).sum::<Real>() / n;
    assert!(greyness < 0.75 * 0.45 * 0.55, "{greyness}");
    // Final compliance equals f·u.
    let f = out.system.load_vector();
    let fu: Real = f.iter().zip(&out.displacements).map(|(a, b)| a * b).sum();
    assert!(
        (fu - out.compliance).abs() < 1e-9 * fu,
        "{fu} {}",
        out.compliance
    );
}

#[test]
fn mbb_result_is_mirror_symmetric() {
    let (nx, ny) = (30, 6);
    let problem = Problem::mbb(nx, ny, 1).unwrap();
    let options = Options {
        max_iterations: 40,
        ..Options::default()
    };
    let (out, _) = run(&problem, &options);
    let d = &out.densities;
    let mut worst: Real = 0.0;
    for iy in 0..ny {
        for ix in 0..nx {
            worst = worst.max((d[ix + nx * iy] - d[nx - 1 - ix + nx * iy]).abs());
        }
    }
    assert!(worst < 1e-6, "asymmetry {worst}");
    // Orientations mirror too: (x, y) at (ix, iy) is (−x, y) up to sign at
    // the mirror element.
    let field = out.field(1.0, 0.5).unwrap();
    let o = field.orientations();
    for iy in 0..ny {
        for ix in 0..nx {
            let (a, b) = (o[ix + nx * iy], o[nx - 1 - ix + nx * iy]);
            let mirrored = Vec3::new(-b.x, b.y, b.z);
            assert!(a.dot(mirrored).abs() > 1.0 - 1e-6, "({ix}, {iy}): {a} {b}");
        }
    }
}

#[test]
fn lbracket_keeps_its_passive_region_void() {
    let problem = Problem::lbracket(15, 15, 2).unwrap();
    let options = Options {
        max_iterations: 15,
        ..Options::default()
    };
    let (out, _) = run(&problem, &options);
    let passive = problem.passive_void.iter().filter(|&&p| p).count();
    assert!(passive > 50, "{passive}");
    for (e, &p) in problem.passive_void.iter().enumerate() {
        if p {
            assert_eq!(out.densities[e], 0.0);
        }
    }
    let active = problem.element_count() - passive;
    let volume: Real = out.densities.iter().sum::<Real>() / active as Real;
    assert!((volume - 0.4).abs() < 2e-3, "{volume}");
    // Two layers, each the plane stress result.
    let field = out.field(2.0, 0.5).unwrap();
    assert_eq!(field.grid().dims(), [15, 15, 2]);
    let n = 15 * 15;
    assert_eq!(&field.densities()[..n], &field.densities()[n..]);
    assert_eq!(&field.orientations()[..n], &field.orientations()[n..]);
    assert!(field
        .orientations()
        .iter()
        .all(|o| o.z == 0.0 && (o.length() - 1.0).abs() < 1e-12));
}

#[test]
fn three_d_case_has_directions_out_of_the_xy_plane() {
    let problem = Problem::cantilever_3d(12, 4, 6).unwrap();
    let options = Options {
        max_iterations: 8,
        ..Options::default()
    };
    let mut field_at_3 = None;
    let out = optimize(&problem, &options, &mut |it| {
        if it.index == 3 {
            field_at_3 = Some(it.field(1.0, 0.2).unwrap());
        }
    })
    .unwrap();
    assert!(out.compliance < out.history[0]);
    let field = out.field(1.0, 0.5).unwrap();
    assert_eq!(field.grid().dims(), [12, 4, 6]);
    // Torsion: a good share of the solid has directions well out of plane.
    let solid: Vec<usize> = (0..field.grid().element_count())
        .filter(|&i| field.is_solid(i))
        .collect();
    let out_of_plane = solid
        .iter()
        .filter(|&&i| field.orientations()[i].z.abs() > 0.3)
        .count();
    assert!(
        out_of_plane * 10 > solid.len(),
        "{out_of_plane} of {}",
        solid.len()
    );
    let early = field_at_3.unwrap();
    assert_ne!(early.densities(), field.densities());
}

#[test]
fn impossible_options_are_refused() {
    let problem = Problem::mbb(6, 2, 1).unwrap();
    let bad = [
        Options {
            volume_fraction: Some(0.0),
            ..Options::default()
        },
        Options {
            volume_fraction: Some(Real::NAN),
            ..Options::default()
        },
        Options {
            penalty: 0.5,
            ..Options::default()
        },
        Options {
            filter_radius: -1.0,
            ..Options::default()
        },
        Options {
            move_limit: 0.0,
            ..Options::default()
        },
        Options {
            e_min: 2.0,
            ..Options::default()
        },
        Options {
            poisson: 0.5,
            ..Options::default()
        },
        Options {
            max_iterations: 0,
            ..Options::default()
        },
        Options {
            tolerance: Real::INFINITY,
            ..Options::default()
        },
    ];
    for o in &bad {
        let e = optimize(&problem, o, &mut |_| {}).err();
        assert!(
            matches!(e, Some(OptimizeError::BadOption { .. })),
            "{o:?}: {e:?}"
        );
    }
    let mut p = problem.clone();
    p.passive_void = vec![true; 12];
    assert!(matches!(
        optimize(&p, &Options::default(), &mut |_| {}),
        Err(OptimizeError::NoDesignElements)
    ));
    let mut p = problem.clone();
    p.loads.push((10_000, 1.0));
    assert!(matches!(
        optimize(&p, &Options::default(), &mut |_| {}),
        Err(OptimizeError::BadProblem(_))
    ));
    assert!(matches!(
        Problem::by_name("mbb", [1, 4, 1]),
        Err(ProblemError::TooSmall { .. })
    ));
    assert!(matches!(
        Problem::by_name("nope", [4, 4, 1]),
        Err(ProblemError::Unknown { .. })
    ));
    assert!(matches!(
        Problem::by_name("3d", [1 << 20, 1 << 20, 1 << 20]),
        Err(ProblemError::TooLarge(..))
    ));
}

#[test]
fn filter_preserves_constants_and_its_transpose_is_adjoint() {
    let problem = Problem::cantilever_3d(5, 4, 3).unwrap();
    let f = Filter::new(&problem, 1.5);
    let n = problem.element_count();
    let none = vec![false; n];
    assert!(f
        .apply(&vec![0.7; n], &none)
        .iter()
        .all(|v| (v - 0.7).abs() < 1e-15));
    // ⟨H·x, y⟩ = ⟨x, Hᵀ·y⟩.
    let x: Vec<Real> = (0..n).map(|i| (i as Real * 0.31).sin()).collect();
    let y: Vec<Real> = (0..n).map(|i| (i as Real * 0.17).cos()).collect();
    let hx = f.apply(&x, &none);
    let hty = f.apply_transpose(&y);
    let a: Real = hx.iter().zip(&y).map(|(a, b)| a * b).sum();
    let b: Real = x.iter().zip(&hty).map(|(a, b)| a * b).sum();
    assert!((a - b).abs() < 1e-12, "{a} {b}");
    // 3-D radius 1.5 reaches the 18 face and edge neighbours, not corners.
    let centre = 2 + 5 * (1 + 4);
    assert_eq!(f.ptr[centre + 1] - f.ptr[centre], 19);
}
