//! Plan time of the whole pipeline (node mapping, placement,
//! linearisation) on named fixtures, with throughput in integration steps.
//!
//! Run: `cargo bench --bench plan`. Figures: docs/benchmarks.md.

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

criterion_group!(benches, bench_plan);
criterion_main!(benches);
