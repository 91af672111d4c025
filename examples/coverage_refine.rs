//! Measures the coverage estimator on the planned beam-theory MBB beam
//! (`mbb-beam`, as in docs/metrics.md) at several
//! lattice spacings and refinement depths: coverage, rigorous bound,
//! statistical standard error and time of `metrics::compute` (which also
//! computes spacing and alignment). Self-checking: every estimate must lie
//! within its bound (plus the reference's) of the reference estimate (the
//! finest spacing at the deepest level), every bound must shrink by at least
//! a quarter per level, and the standard error must not exceed the bound.
//! Exits non-zero if a check fails.
//!
//! Run: `cargo run --release --example coverage_refine -- [max_depth] [cell ...]`
//! (defaults: 4, and cells 0.2 0.1 0.05); `RAYON_NUM_THREADS` sets the
//! thread count.

#![forbid(unsafe_code)]

use std::process::ExitCode;
use vdpg::metrics::{self, MetricsConfig, PlanMetrics};
use vdpg::{cases, plan, PlanParams};

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let max_depth: u32 = match args.next().map(|a| a.parse()) {
        None => 4,
        Some(Ok(d)) => d,
        Some(Err(e)) => {
            eprintln!("max_depth: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut cells: Vec<f64> = Vec::new();
    for a in args {
        match a.parse() {
            Ok(c) => cells.push(c),
            Err(e) => {
                eprintln!("cell {a:?}: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    if cells.is_empty() {
        cells = vec![0.2, 0.1, 0.05];
    }
    let field = match cases::mbb_beam(0.5) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("cannot build the MBB case: {e}");
            return ExitCode::FAILURE;
        }
    };
    let params = PlanParams::default();
    let result = plan::plan(&field, &params);
    println!(
        "MBB plan: {} paths, threads {}",
        result.paths.len(),
        rayon::current_num_threads()
    );
    println!("| `coverage_cell` | `coverage_refine` | coverage | bound | s.e. | time |");
    println!("|---|---|---|---|---|---|");
    let mut rows: Vec<(f64, u32, PlanMetrics)> = Vec::new();
    for &cell in &cells {
        for depth in 0..=max_depth {
            let cfg = match MetricsConfig::new(params.d_sep(), cell, params.d_sep())
                .and_then(|c| c.with_coverage_refine(depth))
            {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("settings: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let t = std::time::Instant::now();
            let m = match metrics::compute(&field, &result.paths, &cfg) {
                Ok(m) => m,
                Err(e) => {
                    eprintln!("metrics failed: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let secs = t.elapsed().as_secs_f64();
            println!(
                "| {cell} | {depth} | {:.3} % | ± {:.3} | ± {:.4} | {secs:.2} s |",
                100.0 * m.ratios.coverage,
                100.0 * m.coverage_error_bound,
                100.0 * m.coverage_std_error
            );
            rows.push((cell, depth, m));
        }
    }
    let mut ok = true;
    // The reference: the finest spacing at the deepest level.
    let Some((rc, rd, reference)) = rows
        .iter()
        .min_by(|a, b| {
            let leaf = |r: &(f64, u32, PlanMetrics)| r.2.lattice_cell / (1u64 << r.1) as f64;
            leaf(a).total_cmp(&leaf(b))
        })
        .cloned()
    else {
        return ExitCode::FAILURE;
    };
    for (cell, depth, m) in &rows {
        // Both are within their bounds of the true coverage.
        let gap = (m.ratios.coverage - reference.ratios.coverage).abs();
        if gap > m.coverage_error_bound + reference.coverage_error_bound {
            eprintln!(
                "FAIL: cell {cell} depth {depth}: {} is {gap} from the reference \
                 (cell {rc} depth {rd}) {}, beyond the bounds",
                m.ratios.coverage, reference.ratios.coverage
            );
            ok = false;
        }
        if m.coverage_std_error > m.coverage_error_bound {
            eprintln!("FAIL: cell {cell} depth {depth}: standard error above the bound");
            ok = false;
        }
    }
    for w in rows.windows(2) {
        let ((c0, d0, m0), (c1, d1, m1)) = (&w[0], &w[1]);
        if c0 == c1 && d1 == &(d0 + 1) && m1.coverage_error_bound > 0.75 * m0.coverage_error_bound {
            eprintln!(
                "FAIL: cell {c0}: bound {} at depth {d1} not a quarter below {} at depth {d0}",
                m1.coverage_error_bound, m0.coverage_error_bound
            );
            ok = false;
        }
    }
    if ok {
        println!("checks passed (reference: cell {rc}, depth {rd})");
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
