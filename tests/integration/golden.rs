//! Golden figures of the built-in MBB cases — the optimiser's beam (`mbb`,
//! the default case) and the beam-theory one (`mbb-beam`) — with the
//! paper's Table 1 parameters and the shipped defaults (docs/results.md). A change in the
//! planner that moves these is a change in behaviour: update the figures
//! (and docs/results.md) deliberately, in the same commit, saying why.

use vdpg::field::OrientationField;
use vdpg::metrics::{self, MetricsConfig};
use vdpg::{cases, plan, PlanParams};

/// What a golden test pins: path count, integration steps, total length,
/// coverage, overlap, over-deposition and alignment error (degrees).
struct Golden {
    paths: usize,
    steps: usize,
    length: f64,
    coverage: f64,
    overlap: f64,
    over_deposition: f64,
    alignment_deg: f64,
}

fn check(field: &OrientationField, want: Golden) {
    let params = PlanParams::default();
    let result = plan::plan(field, &params);
    let m = metrics::compute(field, &result.paths, &MetricsConfig::default()).unwrap();
    let raw = metrics::spacing(&result.streamlines, 0.7).unwrap();

    // The guarantee, exactly.
    assert!(
        raw.summary.min.unwrap() >= 0.4 - 1e-9,
        "raw spacing {:?}",
        raw.summary.min
    );
    assert!(
        m.spacing.min.unwrap() >= 0.4 - 1e-9,
        "linearised spacing {:?}",
        m.spacing.min
    );

    // The golden figures (deterministic planner; the estimator's own error
    // is far below these tolerances, see docs/metrics.md).
    assert_eq!(m.path_count, want.paths, "path count");
    assert_eq!(
        result.stats.integration_steps, want.steps,
        "integration steps"
    );
    let close = |name: &str, got: f64, want: f64, tol: f64| {
        assert!(
            (got - want).abs() <= tol,
            "{name}: {got} vs golden {want} (±{tol})"
        );
    };
    close("total length", m.total_length, want.length, 0.5);
    close("coverage", m.ratios.coverage, want.coverage, 0.0005);
    close("overlap", m.ratios.overlap, want.overlap, 0.0005);
    close(
        "over-deposition",
        m.ratios.over_deposition,
        want.over_deposition,
        0.0005,
    );
    close(
        "alignment error",
        m.alignment_error_deg.unwrap(),
        want.alignment_deg,
        0.01,
    );
}

/// The default case: the MBB beam designed by `vdpg optimize --case mbb`.
#[test]
fn mbb_table_1_figures() {
    check(
        &cases::mbb(0.5).unwrap(),
        Golden {
            paths: 2697,
            steps: 45019,
            length: 37394.0,
            coverage: 0.8568,
            overlap: 0.0949,
            over_deposition: 0.0315,
            alignment_deg: 5.44,
        },
    );
}

/// The beam-theory MBB beam (the default case of the planner-core issue).
#[test]
fn mbb_beam_table_1_figures() {
    check(
        &cases::mbb_beam(0.5).unwrap(),
        Golden {
            paths: 1536,
            steps: 36157,
            length: 32753.8,
            coverage: 0.8270,
            overlap: 0.0542,
            over_deposition: -0.0531,
            alignment_deg: 1.72,
        },
    );
}
