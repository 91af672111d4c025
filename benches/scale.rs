//! How planning cost grows with the field (issue 6, parts 4 and 5): the
//! 3-D benchmark field at 1×, 8× and 64× its elements, each planned in its
//! own process so its peak memory (VmHWM) is its own, and on the 8× field
//! (about 1.15 M elements) incremental replans against the changed
//! fraction, with a full plan of the same field as the baseline.
//!
//! Not criterion: one 64× plan takes minutes, so each figure is one run
//! (replans of small changes: the median of 3). Run:
//! `cargo bench --bench scale` (scales 1 and 8, then the replan table on 8),
//! `VDPG_SCALES=1,8,64` for the 64× point, `VDPG_REPLAN_SCALE=0` to skip
//! the replan table, `VDPG_SEQUENCE_SCALE=0` to skip the sequence of ten
//! 1 % changes (at scale 1 by default) whose final plan is compared with a
//! full plan (quality of cutting over generations). Figures:
//! docs/scale.md and docs/incremental.md.

use std::process::Command;
use std::time::Instant;
use vdpg::replan::{ChangeTolerances, PlanState, ReplanOptions};
mod common;

use common::{perturbed, perturbed_at};
use vdpg::{cases, plan, OrientationField, Real, Vec3};

/// The bench3d field at `scale` (1, 8, 64: the sides doubled per factor 8).
fn field(scale: usize) -> OrientationField {
    let k = (scale as Real).cbrt().round() as usize;
    cases::bench3d(120 * k, 60 * k, 20 * k, 0.5).expect("bench3d")
}

/// Peak resident memory of this process so far, in bytes (Linux).
fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn mib(b: u64) -> f64 {
    b as f64 / (1024.0 * 1024.0)
}

fn polyline_length(p: &[Vec3]) -> Real {
    p.windows(2).map(|w| (w[1] - w[0]).length()).sum()
}

/// One full plan at `scale`, in this process.
fn child_plan(scale: usize) {
    let f = field(scale);
    let elements = f.grid().element_count();
    let before = peak_rss().unwrap_or(0);
    let params = vdpg::PlanParams::default();
    let t = Instant::now();
    let p = plan::plan(&f, &params);
    let secs = t.elapsed().as_secs_f64();
    let peak = peak_rss().unwrap_or(0);
    let stream_points: usize = p.streamlines.iter().map(Vec::len).sum();
    let path_points = p.path_points();
    let length: Real = p.paths.iter().map(|q| polyline_length(q)).sum();
    let steps = p.stats.integration_steps;
    println!(
        "scale {scale:>2}: {elements} elements, {} paths, {stream_points} streamline points, \
         {path_points} path points, {length:.0} mm; plan {secs:.2} s, {:.0} steps/s, {:.0} mm/s; \
         peak RSS {:.1} MiB (field alone {:.1} MiB); {:.0} B/element, {:.0} B/streamline point \
         over the field",
        p.paths.len(),
        steps as f64 / secs,
        length / secs,
        mib(peak),
        mib(before),
        peak as f64 / elements as f64,
        peak.saturating_sub(before) as f64 / stream_points.max(1) as f64,
    );
}

/// Incremental replans against the changed fraction at `scale`.
fn child_replan(scale: usize) {
    let f = field(scale);
    let params = vdpg::PlanParams::default();
    let t = Instant::now();
    let base = PlanState::new(f.clone(), params.clone());
    println!(
        "replan scale {scale}: {} elements, base plan {} paths in {:.2} s",
        f.grid().element_count(),
        base.len(),
        t.elapsed().as_secs_f64()
    );
    let tol = ChangeTolerances::default();
    let options = ReplanOptions::always_incremental();
    for fraction in [0.001, 0.01, 0.1, 0.5, 1.0] {
        let next = perturbed(&f, fraction).0;
        let reps = if fraction <= 0.01 { 3 } else { 1 };
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..reps {
            let mut s = base.clone();
            let t = Instant::now();
            let d = s.replan(&next, &tol, &options).expect("replan");
            times.push(t.elapsed().as_secs_f64());
            last = Some((d, s.len()));
        }
        times.sort_by(f64::total_cmp);
        let t = Instant::now();
        let full = plan::plan(&next, &params);
        let full_secs = t.elapsed().as_secs_f64();
        let (d, paths) = last.expect("one replan");
        let s = &d.stats;
        println!(
            "  {:>5.1} %: changed {} (solid), removed {} (+{} blocked), gap {} elements, \
             {} added, {} paths after{}; replan {:.3} s (median of {reps}), full plan {:.2} s \
             ({} paths): {:.1}x",
            fraction * 100.0,
            s.changed_elements,
            s.removed_dirty,
            s.removed_blocked,
            s.gap_elements,
            s.added,
            paths,
            if s.trimmed { ", cut" } else { ", whole" },
            times[times.len() / 2],
            full_secs,
            full.paths.len(),
            full_secs / times[times.len() / 2],
        );
    }
}

/// A sequence of 10 generations at `scale`, each turning another 1 % box
/// (the turns add up), replanned incrementally from the first plan; then
/// the figures of the final plan against a full plan of the final field.
fn child_sequence(scale: usize) {
    use vdpg::metrics::{compute, MetricsConfig};
    let mut f = field(scale);
    let params = vdpg::PlanParams::default();
    let mut state = PlanState::new(f.clone(), params.clone());
    let (tol, options) = (ChangeTolerances::default(), ReplanOptions::default());
    let mut total = 0.0;
    for k in 0..10 {
        let centre = [
            0.15 + 0.07 * ((k * 37) % 11) as Real,
            0.2 + 0.1 * ((k * 13) % 7) as Real,
            0.5,
        ];
        f = perturbed_at(&f, 0.01, centre).0;
        let t = Instant::now();
        let d = state.replan(&f, &tol, &options).expect("replan");
        let secs = t.elapsed().as_secs_f64();
        total += secs;
        println!(
            "  generation {:2}: {:.3} s, {} removed, {} added, {} paths{}",
            k + 1,
            secs,
            d.removed.len(),
            d.added.len(),
            state.len(),
            if d.full {
                ", full"
            } else if d.stats.trimmed {
                ", cut"
            } else {
                ", whole"
            }
        );
    }
    let t = Instant::now();
    let full = plan::plan(&f, &params);
    let full_secs = t.elapsed().as_secs_f64();
    let cfg = MetricsConfig::default();
    for (name, paths, secs) in [
        ("incremental", state.plan().paths, total / 10.0),
        ("full", full.paths, full_secs),
    ] {
        let m = compute(&f, &paths, &cfg).expect("metrics");
        println!(
            "  {name:>11}: {} paths, coverage {:.4}, overlap {:.4}, over-deposition {:.4}, \
             min spacing {:.4}, alignment {:.3}°; {secs:.3} s per plan",
            m.path_count,
            m.ratios.coverage,
            m.ratios.overlap,
            m.ratios.over_deposition,
            m.spacing.min.unwrap_or(f64::NAN),
            m.alignment_error_deg.unwrap_or(f64::NAN),
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--child-plan") {
        child_plan(args[i + 1].parse().expect("scale"));
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--child-sequence") {
        child_sequence(args[i + 1].parse().expect("scale"));
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--child-replan") {
        child_replan(args[i + 1].parse().expect("scale"));
        return;
    }
    // `cargo bench` passes --bench; `cargo test --benches` does not run us.
    if !args.iter().any(|a| a == "--bench") {
        return;
    }
    let exe = std::env::current_exe().expect("own path");
    let scales = std::env::var("VDPG_SCALES").unwrap_or_else(|_| "1,8".into());
    for s in scales.split(',') {
        let status = Command::new(&exe)
            .args(["--child-plan", s.trim()])
            .status()
            .expect("spawn a plan");
        assert!(status.success(), "plan at scale {s} failed");
    }
    let sequence_scale = std::env::var("VDPG_SEQUENCE_SCALE").unwrap_or_else(|_| "1".into());
    if sequence_scale != "0" {
        println!("sequence of 1 % changes at scale {sequence_scale}:");
        let status = Command::new(&exe)
            .args(["--child-sequence", sequence_scale.trim()])
            .status()
            .expect("spawn the sequence");
        assert!(status.success(), "sequence failed");
    }
    let replan_scale = std::env::var("VDPG_REPLAN_SCALE").unwrap_or_else(|_| "8".into());
    if replan_scale != "0" {
        let status = Command::new(&exe)
            .args(["--child-replan", replan_scale.trim()])
            .status()
            .expect("spawn the replans");
        assert!(status.success(), "replans failed");
    }
}
