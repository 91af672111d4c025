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
use vdpg::replan::{BlockedEnds, ChangeTolerances, PlanState, ReplanOptions};
mod common;

use common::perturbed;
use vdpg::{cases, plan, PlanParams, Real};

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
    // VDPG_REPLAN_RETRACE=0 leaves blocked ends alone (BlockedEnds::Keep).
    let options = ReplanOptions {
        blocked_ends: if std::env::var("VDPG_REPLAN_RETRACE").is_ok_and(|v| v == "0") {
            BlockedEnds::Keep
        } else {
            BlockedEnds::Extend
        },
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
