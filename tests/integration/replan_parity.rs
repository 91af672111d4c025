//! Quality parity of incremental replanning (issue 6, part 3): replan
//! along a real topology-optimisation history of the MBB beam, generation
//! by generation, and compare the final plan's figures with a full plan of
//! the final field. docs/incremental.md reports the figures this prints
//! (`cargo test --release --test integration replan_parity -- --nocapture`).

use vdpg::cases::{MBB_DIMS, MBB_ELEMENT_SIZE};
use vdpg::metrics::{compute, MetricsConfig, PlanMetrics};
use vdpg::replan::{ChangeTolerances, PlanState, ReplanOptions};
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
        m.coverage,
        m.overlap,
        m.over_deposition,
        m.min_spacing.unwrap_or(f64::NAN),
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
) -> (PlanMetrics, usize) {
    let mut state = PlanState::new(fields[0].clone(), params.clone());
    let mut added = 0;
    for f in &fields[1..] {
        let d = state.replan(f, tol, options).expect("replan");
        added += d.added.len();
    }
    let last = fields.last().expect("a final field");
    let m = compute(last, &state.plan().paths, &MetricsConfig::default()).expect("metrics");
    (m, added)
}

#[test]
fn incremental_replans_over_an_mbb_history_match_a_full_replan() {
    let fields = history();
    assert!(fields.len() >= 5, "{} generations", fields.len());
    let params = PlanParams::default();
    let last = fields.last().expect("a final field");
    let full = plan::plan(last, &params);
    let full_m = compute(last, &full.paths, &MetricsConfig::default()).expect("metrics");
    eprintln!(
        "{} generations (every 5th iteration and the final field)",
        fields.len()
    );
    figures("full replan", &full_m);

    let variants = [
        (
            "default",
            ChangeTolerances::default(),
            ReplanOptions::default(),
        ),
        (
            "no retrace",
            ChangeTolerances::default(),
            ReplanOptions {
                retrace_blocked: false,
            },
        ),
        ("exact", ChangeTolerances::exact(), ReplanOptions::default()),
    ];
    let d_term = params.d_term();
    for (name, tol, options) in &variants {
        let (m, added) = incremental(&fields, &params, tol, options);
        figures(name, &m);
        eprintln!("{:>22}  ({added} paths added over the replans)", "");
        // The guarantee holds whatever the variant.
        let s = m.min_spacing.expect("neighbours");
        assert!(s >= d_term - 1e-9, "{name}: min spacing {s}");
        if *name != "default" {
            continue;
        }
        // Parity of the default: within 1 percentage point, and 1° of
        // alignment error, of the full replan.
        let pp = |a: f64, b: f64| (a - b).abs() * 100.0;
        assert!(
            pp(m.coverage, full_m.coverage) <= 1.0,
            "coverage {} vs {}",
            m.coverage,
            full_m.coverage
        );
        assert!(
            pp(m.overlap, full_m.overlap) <= 1.0,
            "overlap {} vs {}",
            m.overlap,
            full_m.overlap
        );
        let (a, b) = (
            m.alignment_error_deg.expect("inside"),
            full_m.alignment_error_deg.expect("inside"),
        );
        assert!((a - b).abs() <= 1.0, "alignment {a}° vs {b}°");
    }
}
