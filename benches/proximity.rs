//! Proximity-index benchmarks: insert throughput, query throughput and the
//! planner's interleaved query-then-insert pattern, for the uniform grid at
//! several cell sizes, the k-d index layouts and (on small fixtures only)
//! brute force. Figures and the command that reproduces them are in
//! `docs/benchmarks.md` ("Proximity index").
//!
//! Fixtures, generated here from fixed seeds:
//!
//! * `planar-parallel`: 200 straight parallel paths in the plane `z = 2`,
//!   0.7 mm apart, of 0.25 mm segments over 240 mm (192 000 segments);
//!   queries are 0.25 mm segments at random positions and directions in the
//!   same plane, radius 0.4, rejecting the path nearest to them (as the
//!   planner rejects the path being grown).
//! * `random-3d`: 100 000 segments of 0.25 mm, random position and direction
//!   in a 60 × 30 × 10 mm box, 100 to a path; queries likewise, radius 0.4,
//!   rejecting a random path.
//! * `…-small`: the same shapes with 2 000 segments (20 paths of 25 mm; a
//!   box shrunk to keep the density), where brute force is affordable.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;
use vdpg::proximity::{BruteForce, GridIndex, KdIndex, SegmentIndex, SegmentRecord};
use vdpg::{Real, Vec3};

const RADIUS: Real = 0.4;
const QUERIES: usize = 1000;

/// A named data set: stored segments in planner order and queries, each
/// with the path it must ignore.
struct Fixture {
    name: &'static str,
    segs: Vec<SegmentRecord>,
    queries: Vec<(Vec3, Vec3, u32)>,
}

fn record(a: Vec3, b: Vec3, path: u32, arc: Real) -> SegmentRecord {
    SegmentRecord {
        a,
        b,
        path,
        arc_a: arc,
        arc_b: arc + (b - a).length(),
    }
}

fn planar_parallel(name: &'static str, paths: u32, length: Real) -> Fixture {
    let (spacing, step, z) = (0.7, 0.25, 2.0);
    let per_path = (length / step).round() as u32;
    let mut segs = Vec::with_capacity((paths * per_path) as usize);
    for p in 0..paths {
        let y = spacing * p as Real;
        for k in 0..per_path {
            let x = step * k as Real;
            segs.push(record(Vec3::new(x, y, z), Vec3::new(x + step, y, z), p, x));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let width = spacing * (paths - 1) as Real;
    let queries = (0..QUERIES)
        .map(|_| {
            let a = Vec3::new(
                rng.random_range(0.0..length),
                rng.random_range(0.0..width),
                z,
            );
            let t: Real = rng.random_range(0.0..std::f64::consts::TAU);
            let b = a + Vec3::new(t.cos(), t.sin(), 0.0) * step;
            let own = ((a.y / spacing).round() as u32).min(paths - 1);
            (a, b, own)
        })
        .collect();
    Fixture {
        name,
        segs,
        queries,
    }
}

fn random_dir(rng: &mut ChaCha8Rng) -> Vec3 {
    loop {
        let v = Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    }
}

fn random_3d(name: &'static str, n: usize) -> Fixture {
    // The 60 × 30 × 10 box holds 100 000 segments; smaller sets get a box
    // scaled to the same density.
    let scale = (n as Real / 100_000.0).cbrt();
    let size = Vec3::new(60.0, 30.0, 10.0) * scale;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let point = |rng: &mut ChaCha8Rng| {
        Vec3::new(
            rng.random_range(0.0..size.x),
            rng.random_range(0.0..size.y),
            rng.random_range(0.0..size.z),
        )
    };
    let segs = (0..n)
        .map(|i| {
            let a = point(&mut rng);
            let b = a + random_dir(&mut rng) * 0.25;
            record(a, b, (i / 100) as u32, 0.25 * (i % 100) as Real)
        })
        .collect();
    let paths = n.div_ceil(100) as u32;
    let queries = (0..QUERIES)
        .map(|_| {
            let a = point(&mut rng);
            let b = a + random_dir(&mut rng) * 0.25;
            (a, b, rng.random_range(0..paths))
        })
        .collect();
    Fixture {
        name,
        segs,
        queries,
    }
}

/// An index variant: its name and how to make an empty one.
type Variant = (&'static str, fn() -> Box<dyn SegmentIndex>);

/// The variants timed on the large fixtures.
fn variants() -> Vec<Variant> {
    vec![
        ("grid-0.4", || Box::new(GridIndex::new(0.4))),
        ("grid-0.8", || Box::new(GridIndex::new(0.8))),
        ("grid-1.2", || Box::new(GridIndex::new(1.2))),
        ("grid-1.6", || Box::new(GridIndex::new(1.6))),
        ("kd", || Box::new(KdIndex::new())),
        ("kd-log-64", || Box::new(KdIndex::logarithmic(64))),
        ("kd-log-1024", || Box::new(KdIndex::logarithmic(1024))),
        ("kd-single", || Box::new(KdIndex::single_tree(0.25, 256))),
    ]
}

/// The variants timed on the small fixtures: brute force against the
/// defaults.
fn small_variants() -> Vec<Variant> {
    vec![
        ("grid-0.8", || Box::new(GridIndex::new(0.8))),
        ("kd", || Box::new(KdIndex::new())),
        ("brute-force", || Box::new(BruteForce::default())),
    ]
}

fn build(make: fn() -> Box<dyn SegmentIndex>, segs: &[SegmentRecord]) -> Box<dyn SegmentIndex> {
    let mut index = make();
    for s in segs {
        index.insert(*s);
    }
    index
}

/// Runs every query once (`any_within`, ignoring the query's own path);
/// returns the number of hits.
fn run_queries(index: &dyn SegmentIndex, queries: &[(Vec3, Vec3, u32)]) -> usize {
    queries
        .iter()
        .filter(|&&(a, b, own)| index.any_within(a, b, RADIUS, &|s| s.path != own))
        .count()
}

/// The planner's pattern: each new segment is checked against everything
/// stored (ignoring its own path), then stored.
fn interleaved(make: fn() -> Box<dyn SegmentIndex>, segs: &[SegmentRecord]) -> usize {
    let mut index = make();
    let mut hits = 0;
    for s in segs {
        let own = s.path;
        hits += usize::from(index.any_within(s.a, s.b, RADIUS, &|t| t.path != own));
        index.insert(*s);
    }
    hits
}

fn fixtures() -> (Vec<Fixture>, Vec<Fixture>) {
    let large = vec![
        planar_parallel("planar-parallel", 200, 240.0),
        random_3d("random-3d", 100_000),
    ];
    let small = vec![
        planar_parallel("planar-parallel-small", 20, 25.0),
        random_3d("random-3d-small", 2_000),
    ];
    (large, small)
}

fn proximity(c: &mut Criterion) {
    let (large, small) = fixtures();
    let sets: Vec<(&Fixture, Vec<Variant>)> = large
        .iter()
        .map(|f| (f, variants()))
        .chain(small.iter().map(|f| (f, small_variants())))
        .collect();

    let mut g = c.benchmark_group("insert");
    for (f, vs) in &sets {
        g.throughput(Throughput::Elements(f.segs.len() as u64));
        for &(name, make) in vs {
            g.bench_with_input(BenchmarkId::new(name, f.name), &f.segs, |b, segs| {
                b.iter(|| black_box(build(make, segs)).len())
            });
        }
    }
    g.finish();

    let mut g = c.benchmark_group("query");
    g.throughput(Throughput::Elements(QUERIES as u64));
    for (f, vs) in &sets {
        for &(name, make) in vs {
            let index = build(make, &f.segs);
            g.bench_with_input(BenchmarkId::new(name, f.name), &f.queries, |b, q| {
                b.iter(|| run_queries(index.as_ref(), black_box(q)))
            });
        }
        // The k-d index compacted into one tree after building.
        let mut kd = KdIndex::new();
        for s in &f.segs {
            kd.insert(*s);
        }
        kd.compact();
        g.bench_with_input(
            BenchmarkId::new("kd-compact", f.name),
            &f.queries,
            |b, q| b.iter(|| run_queries(&kd, black_box(q))),
        );
    }
    g.finish();

    let mut g = c.benchmark_group("interleaved");
    for (f, vs) in &sets {
        g.throughput(Throughput::Elements(f.segs.len() as u64));
        for &(name, make) in vs {
            // Quadratic on large sets: each query scans a pending list of
            // up to a quarter of the tree (seconds per run).
            if name == "kd-single" && f.segs.len() > 10_000 {
                continue;
            }
            g.bench_with_input(BenchmarkId::new(name, f.name), &f.segs, |b, segs| {
                b.iter(|| interleaved(make, black_box(segs)))
            });
        }
    }
    g.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .without_plots()
}

criterion_group! {
    name = benches;
    config = config();
    targets = proximity
}
criterion_main!(benches);
