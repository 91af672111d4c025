//! The daemon's incremental replanning (issue 6, items 2 and 6): a series
//! of generations that differ in small regions goes to the real
//! `vdpg serve`; a mirror in the test process, fed by the segment stream,
//! must equal after every generation what the library's `PlanState`
//! gives offline with the same fields and options, with the delta's
//! removed/added messages counted; a real `vdpg stream` writes the final
//! generation (final flag: planned in full), which must equal
//! `vdpg plan --field FINAL` byte for byte. The same series with
//! `--replan full` must send whole plans, each equal to `plan::plan`.

use crate::harness::fixtures::{solid_cells, whole_block, write_field_exact};
use crate::harness::rig::{Commit, Pipeline, RawProducer, SegmentWatcher};
use std::time::Duration;
use vdpg::replan::{ChangeTolerances, PlanState, ReplanOptions};
use vdpg::{Grid, OrientationField, PlanParams, Vec3};
use vdpg_ipc::wire::{FieldBlockHeader, FLAG_END_OF_GENERATION, FLAG_FINAL};

const DIMS: [usize; 3] = [24, 8, 2];
const ELEMENT: f64 = 2.0;

/// The part: a solid 48 × 16 × 4 mm block, orientations along +y (short
/// paths across the part, so a local change reaches few of them), the
/// elements of the 2 × 2 × 2 boxes starting at `boxes` (x, y) turned by
/// 30° about z. Built from `f32` cells as the daemon builds it from the
/// wire, so the test's field and the daemon's are the same bits.
fn field(boxes: &[(usize, usize)]) -> OrientationField {
    let [nx, ny, nz] = DIMS;
    let (s, c) = (30f32.to_radians().sin(), 30f32.to_radians().cos());
    let mut cells = solid_cells(nx * ny * nz, [0.0, 1.0, 0.0]);
    for &(bx, by) in boxes {
        for z in 0..2 {
            for y in by..by + 2 {
                for x in bx..bx + 2 {
                    cells[x + nx * (y + ny * z)].orientation = [-s, c, 0.0];
                }
            }
        }
    }
    let g = Grid::new(nx, ny, nz, ELEMENT, Vec3::ZERO).expect("grid");
    OrientationField::new(
        g,
        cells.iter().map(|c| f64::from(c.density)).collect(),
        cells
            .iter()
            .map(|c| Vec3::from_array(c.orientation.map(f64::from)))
            .collect(),
        0.5,
    )
    .expect("field")
}

/// The boxes turned in each generation; the last is sent as final.
const SERIES: [&[(usize, usize)]; 5] = [&[], &[(4, 2)], &[(4, 2), (16, 4)], &[(16, 4)], &[(10, 3)]];

/// Runs the series through a daemon started with `serve_args` for the
/// test `test`; calls `check(k, commit, previous path count)` for every
/// generation.
fn run_series(test: &str, serve_args: &[&str], mut check: impl FnMut(usize, &Commit, usize)) {
    let mut p = Pipeline::new(test);
    let fields: Vec<OrientationField> = SERIES.iter().map(|b| field(b)).collect();
    let last = fields.last().expect("a final field");
    write_field_exact(last, &p.dir.join("final.json"));
    let want = p.reference_gcode("final.json");
    let mut args = vec!["serve"];
    args.extend(serve_args);
    p.spawn("serve", &args);
    p.spawn("stream", &["stream", "-o", "out.gcode"]);
    // The streamer attached (its resync was answered) before the watcher
    // asks for its own: fewer snapshots in the middle of the counts.
    p.wait_until_streamer_attached();
    let mut watcher = SegmentWatcher::connect(p.prefix());
    let (producer, _) = RawProducer::connect(p.prefix());
    let mut before = 0;
    for (k, f) in fields.iter().enumerate() {
        let (h, cells) = whole_block(f, 5);
        let final_flag = if k + 1 == fields.len() { FLAG_FINAL } else { 0 };
        let h = FieldBlockHeader {
            generation: k as u64 + 1,
            flags: FLAG_END_OF_GENERATION | final_flag,
            ..h
        };
        producer.send(h, &cells);
        let commit = watcher.until_commit(k as u64 + 1);
        check(k, &commit, before);
        before = commit.paths.len();
    }
    p.wait_for_text(
        "the final generation's G-code",
        "out.gcode",
        &want,
        Duration::from_secs(30),
    );
    println!("{test}: {}", p.log("serve"));
    drop(producer);
}

/// Incremental (the default): after every generation the mirror equals
/// the library's `PlanState` driven offline; the removed / added messages
/// are the library delta's, fewer than a full replan sends; the final
/// generation is planned in full, so its G-code equals `vdpg plan`'s.
#[test]
fn the_daemon_publishes_the_incremental_delta_and_the_final_plan_in_full() {
    let fields: Vec<OrientationField> = SERIES.iter().map(|b| field(b)).collect();
    let params = PlanParams::default();
    let mut oracle: Option<PlanState> = None;
    run_series(test_name!(), &[], |k, commit, before| {
        let final_generation = k + 1 == fields.len();
        let (removed, added) = match oracle.as_mut() {
            None => {
                let s = PlanState::new(fields[k].clone(), params.clone());
                let n = s.road_ids().len();
                oracle = Some(s);
                (0, n)
            }
            Some(s) if final_generation => {
                let d = s.replace(fields[k].clone());
                (d.roads_removed.len(), d.roads_added.len())
            }
            Some(s) => {
                let d = s
                    .replan(
                        &fields[k],
                        &ChangeTolerances::default(),
                        &ReplanOptions::default(),
                    )
                    .expect("replan");
                assert!(!d.full, "generation {}: fell back to a full plan", k + 1);
                (d.roads_removed.len(), d.roads_added.len())
            }
        };
        let s = oracle.as_ref().expect("state");
        assert!(
            commit.paths == s.plan().paths,
            "generation {}: the mirror differs from the library's plan",
            k + 1
        );
        assert_eq!((commit.removed, commit.added), (removed, added), "gen {k}");
        println!(
            "generation {}: {} paths, {} removed, {} added (a full replan sends {} + {})",
            k + 1,
            commit.paths.len(),
            commit.removed,
            commit.added,
            before,
            commit.paths.len()
        );
        if k > 0 && !final_generation {
            assert!(
                commit.removed + commit.added < before + commit.paths.len(),
                "generation {}: the delta is as large as a full replan",
                k + 1
            );
        }
    });
}

/// `--replan full`: every generation removes every path and adds a plan
/// equal to `plan::plan` of its field (the behaviour before incremental
/// replanning).
#[test]
fn replan_full_sends_whole_plans() {
    let fields: Vec<OrientationField> = SERIES.iter().map(|b| field(b)).collect();
    let params = PlanParams::default();
    run_series(test_name!(), &["--replan", "full"], |k, commit, before| {
        let want = vdpg::plan::plan(&fields[k], &params);
        assert!(
            commit.paths == want.paths,
            "generation {}: differs from plan::plan",
            k + 1
        );
        assert_eq!((commit.removed, commit.added), (before, want.paths.len()));
    });
}
