//! Golden figures of the built-in MBB case with the paper's Table 1
//! parameters and the shipped defaults (docs/results.md). A change in the
//! planner that moves these is a change in behaviour: update the figures
//! (and docs/results.md) deliberately, in the same commit, saying why.

use vdpg::metrics::{self, MetricsConfig};
use vdpg::{cases, plan, PlanParams};

#[test]
fn mbb_table_1_figures() {
    let field = cases::mbb(0.5).unwrap();
    let params = PlanParams::default();
    let result = plan::plan(&field, &params);
    let m = metrics::compute(&field, &result.paths, &MetricsConfig::default()).unwrap();
    let raw = metrics::spacing(&result.streamlines, 0.7).unwrap();

    // The guarantee, exactly.
    assert!(raw.min.unwrap() >= 0.4 - 1e-9, "raw spacing {:?}", raw.min);
    assert!(
        m.min_spacing.unwrap() >= 0.4 - 1e-9,
        "linearised spacing {:?}",
        m.min_spacing
    );

    // The golden figures (deterministic planner; the estimator's own error
    // is far below these tolerances, see docs/metrics.md).
    assert_eq!(m.path_count, 1536, "path count");
    assert_eq!(result.stats.integration_steps, 36157, "integration steps");
    let close = |name: &str, got: f64, want: f64, tol: f64| {
        assert!(
            (got - want).abs() <= tol,
            "{name}: {got} vs golden {want} (±{tol})"
        );
    };
    close("total length", m.total_length, 32753.8, 0.5);
    close("coverage", m.coverage, 0.8270, 0.0005);
    close("overlap", m.overlap, 0.0542, 0.0005);
    close("over-deposition", m.over_deposition, -0.0531, 0.0005);
    close(
        "alignment error",
        m.alignment_error_deg.unwrap(),
        1.72,
        0.01,
    );
}
