//! Plans the built-in MBB beam with the paper's Table 1 parameters and
//! checks the guarantees with the independent metrics: spacing never below
//! `d_term` (before and after linearisation), every point in the solid.
//! Exits non-zero if a check fails.
//!
//! Run: `cargo run --release --example plan_mbb`

use std::process::ExitCode;
use vdpg::metrics::{self, MetricsConfig};
use vdpg::{cases, plan, PlanParams};

fn main() -> ExitCode {
    let field = match cases::mbb(0.5) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("cannot build the MBB case: {e}");
            return ExitCode::FAILURE;
        }
    };
    let params = PlanParams::default();
    let t = std::time::Instant::now();
    let result = plan::plan(&field, &params);
    let secs = t.elapsed().as_secs_f64();
    let m = match metrics::compute(&field, &result.paths, &MetricsConfig::default()) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("metrics failed: {e}");
            return ExitCode::FAILURE;
        }
    };
    let before = match metrics::spacing(&result.streamlines, params.d_sep()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("spacing failed: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "MBB 60x8x1, Table 1 parameters: {} paths in {secs:.2} s",
        m.path_count
    );
    println!(
        "coverage {:.2} %  overlap {:.2} %  over-deposition {:+.2} %  alignment {:.2} deg",
        m.ratios.coverage * 100.0,
        m.ratios.overlap * 100.0,
        m.ratios.over_deposition * 100.0,
        m.alignment_error_deg.unwrap_or(f64::NAN)
    );
    let mut ok = true;
    for (what, min) in [("before", before.summary.min), ("after", m.spacing.min)] {
        let min = min.unwrap_or(f64::INFINITY);
        println!("min spacing {what} linearisation: {min:.4}");
        if min < params.d_term() - 1e-9 {
            eprintln!(
                "FAIL: spacing {what} linearisation {min} < d_term {}",
                params.d_term()
            );
            ok = false;
        }
    }
    let grid = field.grid();
    let outside = result
        .streamlines
        .iter()
        .flatten()
        .filter(|&&p| field.solid_element_at_local(grid.to_local(p)).is_none())
        .count();
    if outside > 0 {
        eprintln!("FAIL: {outside} path points outside the solid");
        ok = false;
    }
    if ok {
        println!("all checks passed");
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
