use super::*;
use crate::geometry::segment_segment_distance_sq;
use proptest::prelude::*;

fn field_of(nx: usize, ny: usize, f: impl Fn(Vec3) -> Vec3) -> OrientationField {
    let g = Grid::new(nx, ny, 1, 1.0, Vec3::new(3.0, -2.0, 1.0)).unwrap();
    let n = g.element_count();
    let o = (0..n)
        .map(|i| f(g.element_center_local(g.element_coords(i))))
        .collect();
    OrientationField::new(g, vec![1.0; n], o, 0.5).unwrap()
}

/// Circles around the centre of a 12 × 12 × 1 block.
fn vortex() -> OrientationField {
    field_of(12, 12, |p| Vec3::new(-(p.y - 6.0), p.x - 6.0, 0.0))
}

/// The same field with the elements `pick` selects rotated by `deg`
/// about z.
fn rotated(f: &OrientationField, deg: Real, pick: impl Fn([usize; 3]) -> bool) -> OrientationField {
    let g = *f.grid();
    let (s, c) = deg.to_radians().sin_cos();
    let o = (0..g.element_count())
        .map(|i| {
            let v = f.orientations()[i];
            if pick(g.element_coords(i)) {
                Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
            } else {
                v
            }
        })
        .collect();
    OrientationField::new(g, f.densities().to_vec(), o, 0.5).unwrap()
}

fn min_spacing(paths: &[Vec<Vec3>]) -> Real {
    let mut best = Real::INFINITY;
    for (i, a) in paths.iter().enumerate() {
        for b in &paths[i + 1..] {
            for s in a.windows(2) {
                for t in b.windows(2) {
                    best = best.min(segment_segment_distance_sq(s[0], s[1], t[0], t[1]));
                }
            }
        }
    }
    best.sqrt()
}

#[test]
fn a_fresh_state_is_the_plain_plan() {
    // A block with a hole and graded edges, so the smooth solid differs
    // from the voxels.
    let base = vortex();
    let g = *base.grid();
    let mut d = base.densities().to_vec();
    for (x, y, v) in [
        (5, 5, 0.0),
        (6, 5, 0.0),
        (5, 6, 0.3),
        (0, 3, 0.6),
        (11, 8, 0.55),
    ] {
        d[g.element_index(x, y, 0)] = v;
    }
    let holed = OrientationField::new(g, d, base.orientations().to_vec(), 0.5).unwrap();
    let mut plans = Vec::new();
    for (f, solid) in [
        (base.clone(), SolidModel::Voxel),
        (holed.clone(), SolidModel::Voxel),
        (holed, SolidModel::Smooth),
    ] {
        let p = PlanParams::new(crate::params::PlanConfig {
            solid,
            ..crate::params::PlanConfig::default()
        })
        .unwrap();
        let state = PlanState::new(f.clone(), p.clone());
        // The daemon's field carries no solid model; `vdpg plan`'s does.
        let plain = crate::plan::plan(&f.clone().with_solid_model(solid), &p);
        assert_eq!(plain, crate::plan::plan(&f, &p));
        let mine = state.plan();
        assert_eq!(mine.streamlines, plain.streamlines);
        assert_eq!(mine.pieces, plain.pieces);
        assert_eq!(mine.paths, plain.paths);
        assert_eq!(mine.parts, plain.parts);
        assert!(plain.paths.len() < plain.pieces.len(), "nothing linked");
        assert_eq!(state.ids().len(), plain.pieces.len());
        assert_eq!(state.road_ids().len(), plain.paths.len());
        plans.push(plain);
    }
    assert_ne!(
        plans[1].paths, plans[2].paths,
        "the smooth solid changed nothing"
    );
}

#[test]
fn an_identical_or_sign_flipped_field_gives_an_empty_delta() {
    let f = vortex();
    let mut state = PlanState::new(f.clone(), PlanParams::default());
    let before = state.plan();
    for g in [f.clone(), f.flipped()] {
        let d = state
            .replan(
                &g,
                &ChangeTolerances::exact(),
                &ReplanOptions::always_incremental(),
            )
            .unwrap();
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(d.stats.changed_elements, 0);
    }
    assert_eq!(state.plan().paths, before.paths);
}

#[test]
fn flipping_signs_of_unchanged_elements_is_not_a_change() {
    let f = vortex();
    let g = f.grid();
    // Flip every other element's sign and rotate one element by 10°.
    let mut o = f.orientations().to_vec();
    for (i, v) in o.iter_mut().enumerate() {
        if i % 2 == 0 {
            *v = -*v;
        }
    }
    let flipped = OrientationField::new(*g, f.densities().to_vec(), o, 0.5).unwrap();
    let exact = ChangeTolerances::exact();
    assert!(detect_changes(&f, &flipped, &exact).unwrap().is_empty());
    let one = rotated(&flipped, 10.0, |c| c == [3, 4, 0]);
    assert_eq!(
        detect_changes(&f, &one, &exact).unwrap(),
        vec![g.element_index(3, 4, 0)]
    );
}

#[test]
fn tolerances_decide_what_counts() {
    let f = vortex();
    let g = *f.grid();
    let tol = ChangeTolerances::new(0.1, 2.0).unwrap();
    let small = rotated(&f, 1.5, |_| true);
    assert!(detect_changes(&f, &small, &tol).unwrap().is_empty());
    let big = rotated(&f, 2.5, |c| c[0] == 0);
    assert_eq!(detect_changes(&f, &big, &tol).unwrap().len(), 12);
    // Lines, not vectors: 178° is 2° away.
    let turned = rotated(&f, 178.5, |_| true);
    assert!(detect_changes(&f, &turned, &tol).unwrap().is_empty());
    // Density: below, above, and a flip to void (always counts).
    let mut d = f.densities().to_vec();
    d[0] = 0.95;
    d[1] = 0.85;
    d[2] = 0.0;
    let h = OrientationField::new(g, d, f.orientations().to_vec(), 0.5).unwrap();
    assert_eq!(detect_changes(&f, &h, &tol).unwrap(), vec![1, 2]);
    // A void element's change is not read by the planner.
    let mut d2 = h.densities().to_vec();
    d2[2] = 0.3;
    let mut o2 = h.orientations().to_vec();
    o2[2] = Vec3::Y;
    let h2 = OrientationField::new(g, d2, o2, 0.5).unwrap();
    assert!(detect_changes(&h, &h2, &tol).unwrap().is_empty());
}

#[test]
fn bad_input_is_refused_with_a_reason() {
    let e = ChangeTolerances::new(-0.1, 1.0).unwrap_err();
    assert!(e.to_string().contains("density"), "{e}");
    let e = ChangeTolerances::new(0.1, 91.0).unwrap_err();
    assert!(e.to_string().contains("angle_deg"), "{e}");
    let mut state = PlanState::new(vortex(), PlanParams::default());
    let other = field_of(12, 11, |_| Vec3::X);
    let e = state
        .replan(
            &other,
            &ChangeTolerances::default(),
            &ReplanOptions::always_incremental(),
        )
        .unwrap_err();
    assert!(matches!(e, ReplanError::GridMismatch { .. }), "{e}");
}

#[test]
fn remapping_the_dirty_nodes_equals_a_full_mapping() {
    let f = vortex();
    let g = rotated(&f, 40.0, |c| (4..7).contains(&c[0]) && c[1] < 3);
    let changed = detect_changes(&f, &g, &ChangeTolerances::exact()).unwrap();
    assert_eq!(changed.len(), 9);
    let grid = f.grid();
    let mut nodes: Vec<usize> = changed
        .iter()
        .flat_map(|&i| {
            let [x, y, z] = grid.element_coords(i);
            grid.element_nodes(x, y, z)
        })
        .collect();
    nodes.sort_unstable();
    nodes.dedup();
    let mut n = map_to_nodes(&f);
    n.remap(&g, &nodes);
    assert_eq!(n, map_to_nodes(&g));
}

#[test]
fn a_change_in_one_corner_leaves_far_paths_untouched() {
    for layered in [false, true] {
        let params = PlanParams::new(crate::PlanConfig {
            layered,
            ..Default::default()
        })
        .unwrap();
        a_change_in_one_corner_with(params);
    }
}

fn a_change_in_one_corner_with(params: PlanParams) {
    // Paths along y, side by side along x: each stays near its own x.
    let f = field_of(30, 4, |_| Vec3::Y);
    let mut state = PlanState::new(f.clone(), params);
    // The 1 mm part is two layers of 0.5 mm when layered: the bounds below
    // are per layer.
    let layers = state.layout().lattice().map_or(1, |l| l.count);
    type Geometry = (Vec<Vec3>, Vec<Vec3>);
    let before: Vec<(PathId, Geometry)> = state
        .ids()
        .into_iter()
        .map(|id| (id, state.path(id).unwrap()))
        .collect();
    assert!(before.len() > 30 * layers, "{}", before.len());
    let g = rotated(&f, 35.0, |c| c[0] < 2 && c[1] < 2);
    let d = state
        .replan(
            &g,
            &ChangeTolerances::default(),
            &ReplanOptions::always_incremental(),
        )
        .unwrap();
    assert!(!d.removed.is_empty() && !d.added.is_empty(), "{d:?}");
    let origin_x = f.grid().origin().x;
    let mut far = 0;
    for (id, (s, l)) in &before {
        let min_x = s
            .iter()
            .map(|p| p.x - origin_x)
            .fold(Real::INFINITY, Real::min);
        if min_x > 8.0 {
            far += 1;
            assert!(!d.removed.contains(id), "far path {id:?} removed");
            assert_eq!(state.path(*id).as_ref(), Some(&(s.clone(), l.clone())));
        }
    }
    assert!(far > 20 * layers, "{far}");
    // Work stayed in the corner.
    assert!(d.stats.gap_elements < 40, "{:?}", d.stats);
    assert!(d.removed.len() < 12 * layers, "{:?}", d.removed);
    // New ids are fresh.
    let max_old = before.iter().map(|b| b.0).max().unwrap();
    assert!(d.added.iter().all(|&a| a > max_old));
}

fn check_spacing(state: &PlanState) -> Result<(), TestCaseError> {
    let plan = state.plan();
    let d = state.params().d_term();
    let s = min_spacing(&plan.streamlines);
    prop_assert!(s >= d - 1e-12, "streamline spacing {s}");
    let l = min_spacing(&plan.paths);
    prop_assert!(l >= d - 1e-12, "path spacing {l}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Whatever region turns, by whatever angle, and whether or not
    /// blocked paths are retraced: the result never violates d_term.
    #[test]
    fn replans_never_violate_d_term(
        x0 in 0usize..12, y0 in 0usize..12, w in 1usize..6, h in 1usize..6,
        deg in prop_oneof![-80.0..-1.0f64, 1.0..80.0f64], retrace in any::<bool>(), void in any::<bool>(),
        trim in any::<bool>(), extend in any::<bool>(), smooth in any::<bool>(),
    ) {
        let f = vortex();
        let model = if smooth { SolidModel::Smooth } else { SolidModel::Voxel };
        let params = PlanParams::new(crate::params::PlanConfig {
            solid: model,
            ..crate::params::PlanConfig::default()
        })
        .unwrap();
        let mut state = PlanState::new(f.clone(), params);
        let pick = |c: [usize; 3]| (x0..x0 + w).contains(&c[0]) && (y0..y0 + h).contains(&c[1]);
        let mut g = rotated(&f, deg, pick);
        if void {
            // Hollow out one element of the region too.
            let grid = *g.grid();
            let mut dens = g.densities().to_vec();
            dens[grid.element_index(x0, y0, 0)] = 0.0;
            g = OrientationField::new(grid, dens, g.orientations().to_vec(), 0.5).unwrap();
        }
        let options = ReplanOptions {
            blocked_ends: match (retrace, extend) {
                (false, _) => BlockedEnds::Keep,
                (true, true) => BlockedEnds::Extend,
                (true, false) => BlockedEnds::Retrace,
            },
            full_above: f64::INFINITY,
            trim_below: if trim { 1.0 } else { 0.0 },
        };
        let d = state.replan(&g, &ChangeTolerances::exact(), &options).unwrap();
        prop_assert_eq!(d.stats.trimmed, trim);
        prop_assert!(d.stats.changed_elements > 0);
        check_spacing(&state)?;
        // The reference is now the new field exactly.
        prop_assert_eq!(state.reference(), &g.clone().with_solid_model(model));
        // Back again: still spaced.
        state.replan(&f, &ChangeTolerances::exact(), &options).unwrap();
        check_spacing(&state)?;
    }
}

#[test]
fn replace_plans_afresh_with_new_ids_on_any_grid() {
    let f = vortex();
    let p = PlanParams::default();
    let mut state = PlanState::new(f.clone(), p.clone());
    let old = state.ids();
    let last_old = *old.last().unwrap();
    let other = field_of(10, 14, |_| Vec3::X);
    let d = state.replace(other.clone());
    assert!(d.full);
    assert_eq!(d.removed, old);
    assert_eq!(d.added, state.ids());
    assert!(d.added.iter().all(|&id| id > last_old), "{d:?}");
    let plain = crate::plan::plan(&other, &p);
    assert_eq!(state.plan().paths, plain.paths);
    assert_eq!(state.reference().grid(), other.grid());
}

#[test]
fn a_change_above_full_above_falls_back_to_a_full_plan() {
    let f = vortex();
    let p = PlanParams::default();
    // A quarter of the block turned by 30°: 36 of 144 elements.
    let g = rotated(&f, 30.0, |[x, y, _]| x < 6 && y < 6);
    let tol = ChangeTolerances::default();
    for (full_above, full) in [(0.2, true), (0.3, false)] {
        let mut state = PlanState::new(f.clone(), p.clone());
        let options = ReplanOptions {
            full_above,
            ..ReplanOptions::default()
        };
        let d = state.replan(&g, &tol, &options).unwrap();
        assert_eq!(d.full, full, "full_above {full_above}: {:?}", d.stats);
        assert_eq!(d.stats.changed_elements, 36);
        if full {
            assert_eq!(state.plan().paths, crate::plan::plan(&g, &p).paths);
        }
    }
}

/// `replan_or_cancel` with its flag set: the fallback to a full plan is
/// dropped with the state unchanged (the next replan is the one it would
/// have been), and the incremental path runs to its end regardless; with
/// the flag clear it is `replan`.
#[test]
fn a_cancelled_fallback_leaves_the_state_unchanged() {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    let f = vortex();
    let p = PlanParams::default();
    let tol = ChangeTolerances::default();
    let options = ReplanOptions {
        full_above: 0.2,
        ..ReplanOptions::default()
    };
    let big = rotated(&f, 30.0, |[x, y, _]| x < 6 && y < 6);
    let small = rotated(&f, 30.0, |[x, y, _]| x < 2 && y < 2);
    let set = Arc::new(AtomicBool::new(true));
    let mut state = PlanState::new(f.clone(), p.clone());
    let before = state.plan();
    let e = state.replan_or_cancel(&big, &tol, &options, &set);
    assert!(matches!(e, Err(ReplanError::Cancelled)), "{e:?}");
    assert_eq!(
        state.plan(),
        before,
        "a cancelled fallback changed the state"
    );
    assert_eq!(state.reference(), &f);
    let d = state
        .replan_or_cancel(&small, &tol, &options, &set)
        .unwrap();
    assert!(!d.full, "the small change is incremental");
    let mut plain = PlanState::new(f.clone(), p.clone());
    let want = plain.replan(&small, &tol, &options).unwrap();
    assert_eq!((d.removed, d.added), (want.removed, want.added));
    assert_eq!(state.plan(), plain.plan());
    // A clear flag: the fallback is planned, as by `replan`.
    let clear = Arc::new(AtomicBool::new(false));
    let d = state
        .replan_or_cancel(&big, &tol, &options, &clear)
        .unwrap();
    assert!(d.full);
    assert_eq!(state.plan().paths, crate::plan::plan(&big, &p).paths);
}

/// The vortex block with contour roads along its whole outline.
fn contoured() -> (OrientationField, PlanParams) {
    let p = PlanParams::new(crate::params::PlanConfig {
        perimeters: 1,
        contour_max_angle: 90.0,
        ..crate::params::PlanConfig::default()
    })
    .unwrap();
    (vortex(), p)
}

#[test]
fn contour_roads_stay_through_an_orientation_change() {
    let (f, p) = contoured();
    let mut state = PlanState::new(f.clone(), p.clone());
    let before = state.plan();
    assert!(before.contour_pieces > 0);
    let contour_ids: Vec<PathId> = state.ids()[..before.contour_pieces].to_vec();
    let g = rotated(&f, 20.0, |[x, y, _]| {
        (4..8).contains(&x) && (4..8).contains(&y)
    });
    let delta = state
        .replan(
            &g,
            &ChangeTolerances::exact(),
            &ReplanOptions::always_incremental(),
        )
        .unwrap();
    assert!(!delta.full, "an orientation change is replanned in place");
    assert!(
        contour_ids.iter().all(|id| !delta.removed.contains(id)),
        "the contour roads are kept"
    );
    let after = state.plan();
    assert_eq!(after.contour_pieces, before.contour_pieces);
    assert_eq!(
        after.pieces[..after.contour_pieces],
        before.pieces[..before.contour_pieces]
    );
    assert!(min_spacing(&after.pieces) >= p.d_term() - 1e-9);
}

#[test]
fn a_new_solid_replaces_the_contours_near_it_only() {
    let (f, p) = contoured();
    let mut state = PlanState::new(f.clone(), p.clone());
    let before = state.plan();
    let g = *f.grid();
    let mut d = f.densities().to_vec();
    d[g.element_index(0, 0, 0)] = 0.0;
    let holed = OrientationField::new(g, d, f.orientations().to_vec(), 0.5).unwrap();
    let delta = state
        .replan(
            &holed,
            &ChangeTolerances::exact(),
            &ReplanOptions::always_incremental(),
        )
        .unwrap();
    assert!(!delta.full);
    let after = state.plan();
    // The contours are those of the new solid, exactly.
    let fresh = crate::plan::plan(&holed, &p);
    assert_eq!(after.contour_pieces, fresh.contour_pieces);
    assert_eq!(
        after.pieces[..after.contour_pieces],
        fresh.pieces[..fresh.contour_pieces]
    );
    assert_ne!(
        after.pieces[..after.contour_pieces],
        before.pieces[..before.contour_pieces]
    );
    assert!(min_spacing(&after.pieces) >= p.d_term() - 1e-9);
    // Only the corner is dirty: the elements where the contour moved (a
    // whole changed ring made 81 of the 144 dirty).
    assert!(delta.stats.dirty_elements <= 16, "{:?}", delta.stats);
}

#[test]
fn the_smooth_solid_follows_a_void_elements_density() {
    // Paths along y on a 20 × 8 block with its 3 × 3 corner void; then
    // one void element of the corner rises to 0.45 (still void): the voxel
    // solid does not change, the smooth one grows towards it.
    let base = field_of(20, 8, |_| Vec3::Y);
    let g = *base.grid();
    let mut d = base.densities().to_vec();
    for y in 0..3 {
        for x in 0..3 {
            d[g.element_index(x, y, 0)] = 0.0;
        }
    }
    let f = OrientationField::new(g, d.clone(), base.orientations().to_vec(), 0.5).unwrap();
    d[g.element_index(2, 1, 0)] = 0.45;
    let raised = OrientationField::new(g, d, base.orientations().to_vec(), 0.5).unwrap();
    for model in [SolidModel::Voxel, SolidModel::Smooth] {
        let p = PlanParams::new(crate::params::PlanConfig {
            solid: model,
            ..crate::params::PlanConfig::default()
        })
        .unwrap();
        let mut state = PlanState::new(f.clone(), p.clone());
        let origin_x = f.grid().origin().x;
        let contours = state.plan().contour_pieces;
        let far: Vec<PathId> = state.ids()[contours..]
            .iter()
            .copied()
            .filter(|&id| {
                let (s, _) = state.path(id).unwrap();
                s.iter().all(|q| q.x - origin_x > 8.0)
            })
            .collect();
        let delta = state
            .replan(
                &raised,
                &ChangeTolerances::exact(),
                &ReplanOptions::always_incremental(),
            )
            .unwrap();
        if model == SolidModel::Voxel {
            assert_eq!(delta.stats.changed_elements, 0, "{:?}", delta.stats);
            continue;
        }
        assert!(!delta.full);
        assert_eq!(delta.stats.changed_elements, 1, "{:?}", delta.stats);
        // The reference contains by the new smooth solid, exactly.
        let expect = raised.clone().with_solid_model(SolidModel::Smooth);
        assert_eq!(state.reference(), &expect);
        assert_ne!(
            state.reference().smooth_solid(),
            f.clone()
                .with_solid_model(SolidModel::Smooth)
                .smooth_solid()
        );
        // Every point inside it, the inset in the plane, and spaced.
        let plan = state.plan();
        let grid = state.reference().grid();
        let inset = p.boundary_inset();
        for line in plan.streamlines.iter().chain(&plan.pieces) {
            for &q in line {
                let depth = expect.depth_in_plane_local(grid.to_local(q), inset);
                assert!(depth.is_some_and(|v| v >= inset - 1e-9), "{q} at {depth:?}");
            }
        }
        assert!(min_spacing(&plan.pieces) >= p.d_term() - 1e-9);
        // Only streamlines near the corner are replanned.
        assert!(far.len() > 20, "{}", far.len());
        for id in &far {
            assert!(!delta.removed.contains(id), "far path {id:?} removed");
        }
    }
}
