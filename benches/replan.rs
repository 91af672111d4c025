//! Incremental replan time against the changed fraction of the field, with
//! a full replan of the same perturbed field in the same run as the
//! baseline (issue 6, part 4).
//!
//! Fixture: `bench3d-120x60x20` (144 000 elements of 0.5 mm, the planner
//! bench's 3-D field). A compact box of elements (a near-cube around the
//! point at 40 % / 50 % / 50 % of the grid) holding about 0.1 %, 1 %, 10 %,
//! 50 % or 100 % of the elements has its orientations turned by 20° about
//! z; the replan starts from the plan of the unperturbed field (the state
//! clone is set-up, not timed). Default tolerances and options.
//!
//! Run: `cargo bench --bench replan` (`VDPG_REPLAN_FRACTIONS=0.01,0.1` picks
//! fractions, `VDPG_REPLAN_RETRACE=0` turns retracing blocked paths off). Figures: docs/incremental.md.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use std::time::Duration;
use vdpg::replan::{ChangeTolerances, PlanState, ReplanOptions};
use vdpg::{cases, plan, OrientationField, PlanParams, Real, Vec3};

/// The field with the orientations of a compact box of about
/// `fraction · elements` elements turned by 20° about z; returns it and
/// the number of elements turned.
fn perturbed(field: &OrientationField, fraction: Real) -> (OrientationField, usize) {
    let g = *field.grid();
    let dims = g.dims();
    let n = g.element_count() as Real;
    let want = (fraction * n).max(1.0);
    // Scale all three sides alike, then grow the shortest side until the box
    // holds enough elements.
    let s = (want / n).cbrt();
    let mut side = dims.map(|d| ((d as Real * s).round() as usize).clamp(1, d));
    while ((side[0] * side[1] * side[2]) as Real) < want {
        let a = (0..3)
            .filter(|&a| side[a] < dims[a])
            .min_by_key(|&a| side[a] * 1000 / dims[a])
            .expect("the whole grid holds every fraction <= 1");
        side[a] += 1;
    }
    let centre = [0.4, 0.5, 0.5];
    let lo: [usize; 3] = std::array::from_fn(|a| {
        let c = (centre[a] * dims[a] as Real) as usize;
        c.saturating_sub(side[a] / 2).min(dims[a] - side[a])
    });
    let (sn, cs) = 20f64.to_radians().sin_cos();
    let mut turned = 0;
    let o = (0..g.element_count())
        .map(|i| {
            let c = g.element_coords(i);
            let v = field.orientations()[i];
            if (0..3).all(|a| c[a] >= lo[a] && c[a] < lo[a] + side[a]) {
                turned += 1;
                Vec3::new(cs * v.x - sn * v.y, sn * v.x + cs * v.y, v.z)
            } else {
                v
            }
        })
        .collect();
    let f = OrientationField::new(g, field.densities().to_vec(), o, field.solid_threshold())
        .expect("a rotated valid field is valid");
    (f, turned)
}

fn bench_replan(c: &mut Criterion) {
    let params = PlanParams::default();
    let field = cases::bench3d(120, 60, 20, 0.5).expect("bench3d");
    let base = PlanState::new(field.clone(), params.clone());
    let fractions: Vec<Real> = match std::env::var("VDPG_REPLAN_FRACTIONS") {
        Ok(s) => s
            .split(',')
            .map(|x| x.trim().parse().expect("VDPG_REPLAN_FRACTIONS: numbers"))
            .collect(),
        Err(_) => vec![0.001, 0.01, 0.1, 0.5, 1.0],
    };
    let tol = ChangeTolerances::default();
    // VDPG_REPLAN_RETRACE=0 turns ReplanOptions::retrace_blocked off.
    let options = ReplanOptions {
        retrace_blocked: std::env::var("VDPG_REPLAN_RETRACE").map_or(true, |v| v != "0"),
        ..ReplanOptions::always_incremental()
    };
    eprintln!("{options:?}");
    let mut group = c.benchmark_group("replan-bench3d-120x60x20");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(5));
    eprintln!("base plan: {} paths", base.len());
    for &fraction in &fractions {
        let (next, turned) = perturbed(&field, fraction);
        // One untimed run for the work counters.
        let mut probe = base.clone();
        let d = probe.replan(&next, &tol, &options).expect("replan");
        eprintln!(
            "fraction {fraction}: {turned} elements turned; {:?}; {} paths after (full plan: see below)",
            d.stats,
            probe.len()
        );
        group.bench_function(format!("incremental-{fraction}"), |b| {
            b.iter_batched(
                || base.clone(),
                |mut s| s.replan(&next, &tol, &options).expect("replan"),
                BatchSize::LargeInput,
            )
        });
        if fraction == fractions[0] {
            eprintln!(
                "full plan: {} paths",
                plan::plan(&next, &params).paths.len()
            );
            group.bench_function("full", |b| b.iter(|| plan::plan(&next, &params)));
        }
    }
    group.finish();
}

criterion_group!(benches, bench_replan);
criterion_main!(benches);
