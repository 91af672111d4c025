//! Plan time of the whole pipeline (node mapping, placement,
//! linearisation) on named fixtures, with throughput in integration steps.
//!
//! Run: `cargo bench --bench plan`; the group "throughput" alone (the
//! `bench3d` plan on 1 and on 2 threads, same run) with `cargo bench
//! --bench plan -- throughput`. Figures: docs/benchmarks.md.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::time::Duration;
use vdpg::{cases, plan, PlanConfig, PlanParams, ProximityKind};

fn bench_plan(c: &mut Criterion) {
    let params = PlanParams::default();
    let fixtures = [
        ("mbb-beam-60x8x1", cases::mbb_beam(0.5).expect("mbb-beam")),
        (
            "bench3d-120x60x20",
            cases::bench3d(120, 60, 20, 0.5).expect("bench3d"),
        ),
    ];
    let mut group = c.benchmark_group("plan");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(20));
    for (name, field) in &fixtures {
        // Throughput in accepted RK4 steps; the count is deterministic.
        let steps = plan::plan(field, &params).stats.integration_steps;
        group.throughput(Throughput::Elements(steps as u64));
        group.bench_function(*name, |b| b.iter(|| plan::plan(field, &params)));
    }
    // The same MBB plan with the k-d tree index, as a same-run baseline.
    let kd = PlanParams::new(PlanConfig {
        proximity: ProximityKind::KdTree,
        ..PlanConfig::default()
    })
    .expect("valid parameters");
    let field = &fixtures[0].1;
    let steps = plan::plan(field, &kd).stats.integration_steps;
    group.throughput(Throughput::Elements(steps as u64));
    group.bench_function("mbb-beam-60x8x1-kd-tree", |b| {
        b.iter(|| plan::plan(field, &kd))
    });
    group.finish();
}

/// The 3-D benchmark plan on one thread (the sequential planner, the
/// baseline) and on two, in the same run. Criterion reports integration
/// steps per second; the printed path length per second is the length
/// printed here over the median time (the plans are identical, so both
/// counts are the same for every thread count, which this checks).
fn bench_throughput(c: &mut Criterion) {
    let params = PlanParams::default();
    let field = cases::bench3d(120, 60, 20, 0.5).expect("bench3d");
    let mut group = c.benchmark_group("throughput");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(30));
    let mut reference = None;
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let plan = pool.install(|| plan::plan(&field, &params));
        let steps = plan.stats.integration_steps;
        let printed_mm: f64 = plan
            .paths
            .iter()
            .map(|p| p.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f64>())
            .sum();
        match &reference {
            None => reference = Some(plan),
            Some(r) => assert!(*r == plan, "the plan on {threads} threads differs"),
        }
        eprintln!(
            "throughput/bench3d-120x60x20/{threads}-thread: {steps} integration steps, \
             {printed_mm:.1} mm printed path per plan"
        );
        group.throughput(Throughput::Elements(steps as u64));
        group.bench_function(format!("bench3d-120x60x20/{threads}-thread"), |b| {
            b.iter(|| pool.install(|| plan::plan(&field, &params)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_plan, bench_throughput);
criterion_main!(benches);
