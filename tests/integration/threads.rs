//! The planner on one thread and on several gives the same plan, bit for
//! bit (issue 6, item 4): streamlines, linearised paths and counters.

use crate::harness::proc::{text, vdpg};
use vdpg::field::OrientationField;
use vdpg::grid::Grid;
use vdpg::plan::{self, Plan};
use vdpg::{cases, PlanConfig, PlanParams, Vec3};

fn plan_on(threads: usize, field: &OrientationField, params: &PlanParams) -> Plan {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(|| plan::plan(field, params))
}

/// Plans on 1, 2 and 3 threads and checks the three plans are equal.
fn same_on_any_thread_count(field: &OrientationField, params: &PlanParams) -> Plan {
    let one = plan_on(1, field, params);
    assert!(!one.paths.is_empty());
    for k in [2, 3] {
        let many = plan_on(k, field, params);
        assert_eq!(one.stats, many.stats, "counters on {k} threads");
        assert_eq!(
            one.streamlines, many.streamlines,
            "streamlines on {k} threads"
        );
        assert_eq!(one.paths, many.paths, "paths on {k} threads");
    }
    one
}

/// Circles around the vertical axis through the middle of a 10 × 10 × 1
/// block: closed orbits, whose halves end near each other.
fn vortex() -> OrientationField {
    let g = Grid::new(10, 10, 1, 1.0, Vec3::ZERO).unwrap();
    let c = Vec3::new(5.0, 5.0, 0.0);
    let o = (0..g.element_count())
        .map(|i| {
            let r = g.element_center_local(g.element_coords(i)) - c;
            Vec3::new(-r.y, r.x, 0.0)
        })
        .collect();
    OrientationField::new(g, vec![1.0; 100], o, 0.5).unwrap()
}

#[test]
fn closed_orbits_plan_the_same_on_any_thread_count() {
    let p = same_on_any_thread_count(&vortex(), &PlanParams::default());
    assert!(p.stats.ends.near_self > 0, "{:?}", p.stats);
}

#[test]
fn a_biting_length_budget_plans_the_same_on_any_thread_count() {
    let field = cases::block(12, 3, 1, 2.0, Vec3::X).unwrap();
    let params = PlanParams::new(PlanConfig {
        max_path_length: 7.0,
        l_min: 1.0,
        ..PlanConfig::default()
    })
    .unwrap();
    let p = same_on_any_thread_count(&field, &params);
    assert!(p.stats.ends.max_length > 0, "{:?}", p.stats);
}

#[test]
fn the_mbb_beam_plans_the_same_on_any_thread_count() {
    same_on_any_thread_count(&cases::mbb_beam(0.5).unwrap(), &PlanParams::default());
}

#[test]
fn a_bench3d_field_plans_the_same_on_any_thread_count() {
    let field = cases::bench3d(30, 15, 8, 0.5).unwrap();
    let p = same_on_any_thread_count(&field, &PlanParams::default());
    // More paths than one batch (256) of the parallel linearisation.
    assert!(p.paths.len() > 300, "{} paths", p.paths.len());
}

#[test]
fn plan_threads_flag_gives_the_same_paths() {
    let dir = scratch!();
    let mut files = Vec::new();
    for t in ["1", "2"] {
        let (paths, summary) = (format!("paths{t}.json"), format!("summary{t}.json"));
        let out = vdpg(
            &dir,
            &[
                "plan",
                "--case",
                "mbb-beam",
                "--no-metrics",
                "-q",
                "--threads",
                t,
                "--paths",
                &paths,
                "--summary",
                &summary,
            ],
        );
        assert!(out.status.success(), "{}", text(&out));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(&summary)).unwrap()).unwrap();
        assert_eq!(s["threads"].to_string(), t);
        files.push((std::fs::read(dir.join(&paths)).unwrap(), s["stats"].clone()));
    }
    assert!(files[0] == files[1], "--threads 1 and 2 differ");
}
