//! Parameter sweep on the beam-theory MBB case (`mbb-beam`, the default
//! case when the sweep chose the defaults): seed order × boundary inset ×
//! end refinements × seed clearance, with the paper's Table 1 distances.
//! Prints a Markdown table (the one in docs/results.md) and checks, for
//! every run, the guarantees: spacing of distinct paths never below
//! `d_term` before and after linearisation. Exits non-zero if one fails.
//!
//! Run: `cargo run --release --example sweep`

use std::process::ExitCode;
use vdpg::metrics::{self, MetricsConfig};
use vdpg::{cases, plan, PlanConfig, PlanParams, SeedOrder};

fn main() -> ExitCode {
    let field = cases::mbb_beam(0.5).expect("built-in beam-theory MBB");
    let mcfg = MetricsConfig::default();
    let mut failures = 0;
    println!("| seed order | inset | end ref. | seed clear. | paths | coverage % | overlap % | over-dep. % | outside mm³ | min spacing raw / lin | alignment ° | plan s |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for order in [
        SeedOrder::OpenList,
        SeedOrder::NewestFirst,
        SeedOrder::PathQueue,
    ] {
        for inset in [0.0, 0.175, 0.35] {
            for end_refinements in [0, 3] {
                for seed_clearance in [0.4, 0.7] {
                    let cfg = PlanConfig {
                        seed_order: order,
                        boundary_inset: inset,
                        end_refinements,
                        seed_clearance,
                        ..PlanConfig::default()
                    };
                    let params = PlanParams::new(cfg).expect("valid parameters");
                    let t = std::time::Instant::now();
                    let result = plan::plan(&field, &params);
                    let secs = t.elapsed().as_secs_f64();
                    let m = metrics::compute(&field, &result.paths, &mcfg).expect("metrics");
                    let raw = metrics::spacing(&result.streamlines, mcfg.spacing_radius)
                        .expect("spacing");
                    let (r, l) = (
                        raw.summary.min.unwrap_or(f64::NAN),
                        m.spacing.min.unwrap_or(f64::NAN),
                    );
                    if r < params.d_term() - 1e-9 || l < params.d_term() - 1e-9 {
                        eprintln!("FAIL: {order:?} inset {inset}: spacing {r} / {l}");
                        failures += 1;
                    }
                    println!(
                        "| {order:?} | {inset} | {end_refinements} | {seed_clearance} | {} | {:.2} | {:.2} | {:+.2} | {:.0} | {:.4} / {:.4} | {:.2} | {:.2} |",
                        m.path_count,
                        m.ratios.coverage * 100.0,
                        m.ratios.overlap * 100.0,
                        m.ratios.over_deposition * 100.0,
                        m.outside_solid_volume,
                        r,
                        l,
                        m.alignment_error_deg.unwrap_or(f64::NAN),
                        secs
                    );
                }
            }
        }
    }
    if failures == 0 {
        println!("\nall runs keep spacing >= d_term");
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
