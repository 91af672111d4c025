//! Invariance: the plan must not depend on the stored signs of the
//! orientations, on where the grid sits, or on the order seeds are listed.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use vdpg::{cases, plan, PlanParams, Vec3};

fn mbb() -> vdpg::OrientationField {
    cases::mbb(0.5).expect("built-in MBB")
}

#[test]
fn flipping_every_orientation_changes_nothing() {
    let field = mbb();
    let params = PlanParams::default();
    let a = plan::plan(&field, &params);
    let b = plan::plan(&field.flipped(), &params);
    assert!(!a.paths.is_empty());
    assert_eq!(a.paths, b.paths, "bit-identical paths");
    assert_eq!(a.stats, b.stats);
}

#[test]
fn flipping_a_random_subset_of_orientations_changes_nothing() {
    // Bi-directional: any element may be stored with either sign.
    let field = mbb();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let flipped: Vec<Vec3> = field
        .orientations()
        .iter()
        .map(|&o| {
            if rand::Rng::random_bool(&mut rng, 0.5) {
                -o
            } else {
                o
            }
        })
        .collect();
    let other = vdpg::OrientationField::new(
        *field.grid(),
        field.densities().to_vec(),
        flipped,
        field.solid_threshold(),
    )
    .unwrap();
    let params = PlanParams::default();
    assert_eq!(
        plan::plan(&field, &params).paths,
        plan::plan(&other, &params).paths
    );
}

#[test]
fn translating_the_grid_translates_the_plan() {
    let field = mbb();
    let offset = Vec3::new(13.7, -5.3, 2.1);
    let moved = field.translated_to(field.grid().origin() + offset).unwrap();
    let params = PlanParams::default();
    let a = plan::plan(&field, &params);
    let b = plan::plan(&moved, &params);
    assert_eq!(a.paths.len(), b.paths.len());
    for (p, q) in a.paths.iter().zip(&b.paths) {
        assert_eq!(p.len(), q.len());
        for (x, y) in p.iter().zip(q) {
            assert!((*x + offset - *y).length() < 1e-9, "{x} + offset != {y}");
        }
    }
    let cfg = vdpg::metrics::MetricsConfig::default();
    let ma = vdpg::metrics::compute(&field, &a.paths, &cfg).unwrap();
    let mb = vdpg::metrics::compute(&moved, &b.paths, &cfg).unwrap();
    assert!(
        (ma.ratios.coverage - mb.ratios.coverage).abs() < 1e-3,
        "{} vs {}",
        ma.ratios.coverage,
        mb.ratios.coverage
    );
    assert_eq!(ma.path_count, mb.path_count);
    let (sa, sb) = (ma.spacing.min.unwrap(), mb.spacing.min.unwrap());
    assert!((sa - sb).abs() < 1e-9);
}

#[test]
fn the_order_seeds_are_given_in_does_not_matter() {
    let field = mbb();
    let params = PlanParams::default();
    let grid = *field.grid();
    // The seeds the planner takes itself: the layer lattice's.
    let (layout, _) = vdpg::layers::layout(&field, &params);
    let mut seeds: Vec<Vec3> = layout
        .lattice()
        .expect("the MBB is planned in layers")
        .seeds(&field)
        .into_iter()
        .map(|p| grid.to_world(p))
        .collect();
    let reference = plan::plan_with(&field, &params, Some(&seeds), &mut |_| {});
    assert_eq!(reference.paths, plan::plan(&field, &params).paths);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    seeds.shuffle(&mut rng);
    let shuffled = plan::plan_with(&field, &params, Some(&seeds), &mut |_| {});
    assert_eq!(reference.paths, shuffled.paths);
}
