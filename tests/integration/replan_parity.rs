//! Quality parity of incremental replanning (issue 6, part 3): replan
//! along a real topology-optimisation history of the MBB beam, generation
//! by generation, and compare the final plan's figures with a full plan of
//! the final field. docs/incremental.md reports the figures this prints
//! (`cargo test --release --test integration replan_parity -- --nocapture`).

use vdpg::cases::{MBB_DIMS, MBB_ELEMENT_SIZE};
use vdpg::metrics::{compute, MetricsConfig, PlanMetrics};
use vdpg::replan::{BlockedEnds, ChangeTolerances, PlanState, ReplanOptions};
use vdpg::topopt::{optimize, Options, Problem};
use vdpg::{plan, OrientationField, PlanParams};

/// Every 5th iteration's field and the final one.
fn history() -> Vec<OrientationField> {
    let [nx, ny, nz] = MBB_DIMS;
    let problem = Problem::mbb(nx, ny, nz).expect("MBB problem");
    let mut fields = Vec::new();
    let outcome = optimize(&problem, &Options::default(), &mut |it| {
        if it.index % 5 == 0 {
            fields.push(it.field(MBB_ELEMENT_SIZE, 0.5).expect("iteration field"));
        }
    })
    .expect("optimisation");
    fields.push(outcome.field(MBB_ELEMENT_SIZE, 0.5).expect("final field"));
    fields
}

fn figures(name: &str, m: &PlanMetrics) {
    eprintln!(
        "{name:>22}: paths {:4}  coverage {:.4}  overlap {:.4}  over-deposition {:.4}  \
         min spacing {:.4}  alignment {:.3}°",
        m.path_count,
        m.ratios.coverage,
        m.ratios.overlap,
        m.ratios.over_deposition,
        m.spacing.min.unwrap_or(f64::NAN),
        m.alignment_error_deg.unwrap_or(f64::NAN),
    );
}

/// Replans along `fields`; returns the final metrics and the number of
/// paths added over all replans.
fn incremental(
    fields: &[OrientationField],
    params: &PlanParams,
    tol: &ChangeTolerances,
    options: &ReplanOptions,
    verbose: bool,
) -> (PlanMetrics, usize) {
    let mut state = PlanState::new(fields[0].clone(), params.clone());
    let mut added = 0;
    for (k, f) in fields[1..].iter().enumerate() {
        let d = state.replan(f, tol, options).expect("replan");
        if verbose {
            let s = &d.stats;
            eprintln!(
                "  generation {:2}: changed {:3} elements, dirty {:3}, removed {:4} (+{:3} blocked), \
                 added {:4}, paths {:4}{}",
                k + 1,
                s.changed_elements,
                s.dirty_elements,
                s.removed_dirty,
                s.removed_blocked,
                s.added,
                state.len(),
                if s.trimmed { ", cut" } else { "" }
            );
        }
        added += d.added.len();
    }
    let last = fields.last().expect("a final field");
    let m = compute(last, &state.plan().paths, &MetricsConfig::default()).expect("metrics");
    (m, added)
}

fn full_plan(fields: &[OrientationField], params: &PlanParams) -> PlanMetrics {
    let last = fields.last().expect("a final field");
    let full = plan::plan(last, params);
    let m = compute(last, &full.paths, &MetricsConfig::default()).expect("metrics");
    figures("full replan", &m);
    m
}

/// Parity of the defaults: coverage and overlap within 1 percentage point,
/// alignment error within 1°, spacing never below d_term.
#[test]
fn incremental_replans_over_an_mbb_history_match_a_full_replan() {
    let fields = history();
    assert!(fields.len() >= 5, "{} generations", fields.len());
    eprintln!(
        "{} generations (every 5th iteration and the final field)",
        fields.len()
    );
    let params = PlanParams::default();
    let full_m = full_plan(&fields, &params);
    let (m, added) = incremental(
        &fields,
        &params,
        &ChangeTolerances::default(),
        &ReplanOptions::always_incremental(),
        true,
    );
    figures("incremental", &m);
    eprintln!("{:>22}  ({added} paths added over the replans)", "");
    let d_term = params.d_term();
    let s = m.spacing.min.expect("neighbours");
    assert!(s >= d_term - 1e-9, "min spacing {s}");
    let pp = |a: f64, b: f64| (a - b).abs() * 100.0;
    assert!(
        pp(m.ratios.coverage, full_m.ratios.coverage) <= 1.0,
        "coverage {} vs {}",
        m.ratios.coverage,
        full_m.ratios.coverage
    );
    assert!(
        pp(m.ratios.overlap, full_m.ratios.overlap) <= 1.0,
        "overlap {} vs {}",
        m.ratios.overlap,
        full_m.ratios.overlap
    );
    let (a, b) = (
        m.alignment_error_deg.expect("inside"),
        full_m.alignment_error_deg.expect("inside"),
    );
    assert!((a - b).abs() <= 1.0, "alignment {a}° vs {b}°");
}

/// The other choices, for docs/incremental.md (slow: run with
/// `-- --ignored`): without retracing blocked paths, and with exact
/// tolerances. Only the spacing guarantee is asserted.
#[test]
#[ignore = "measurement for docs/incremental.md; about three times the parity test"]
fn incremental_variants_over_an_mbb_history() {
    let fields = history();
    let params = PlanParams::default();
    full_plan(&fields, &params);
    let variants = [
        (
            "no retrace",
            ChangeTolerances::default(),
            ReplanOptions {
                blocked_ends: BlockedEnds::Keep,
                ..ReplanOptions::always_incremental()
            },
        ),
        (
            "exact",
            ChangeTolerances::exact(),
            ReplanOptions::always_incremental(),
        ),
        (
            "tolerances 0.1, 3°",
            ChangeTolerances::new(0.1, 3.0).expect("valid"),
            ReplanOptions::always_incremental(),
        ),
    ];
    for (name, tol, options) in &variants {
        let (m, added) = incremental(&fields, &params, tol, options, false);
        figures(name, &m);
        eprintln!("{:>22}  ({added} paths added over the replans)", "");
        let s = m.spacing.min.expect("neighbours");
        assert!(s >= params.d_term() - 1e-9, "{name}: min spacing {s}");
    }
}
