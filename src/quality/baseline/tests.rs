use super::*;
use crate::cases;
use crate::grid::Grid;

/// An L-shaped one-layer field with a hole: 6 × 4 elements of edge 2, the
/// top-right 2 × 2 void and element (1, 1) void.
fn notched() -> OrientationField {
    let (nx, ny) = (6, 4);
    let grid = Grid::new(nx, ny, 1, 2.0, Vec3::new(10.0, -5.0, 3.0)).unwrap();
    let mut dens = vec![1.0; nx * ny];
    for iy in 2..4 {
        for ix in 4..6 {
            dens[ix + nx * iy] = 0.0;
        }
    }
    dens[1 + nx] = 0.0;
    OrientationField::new(grid, dens, vec![Vec3::X; nx * ny], 0.5).unwrap()
}

/// Brute force: the XY distance from local point `q` to what is not solid
/// in its element layer (void squares and the outside of the grid); 0
/// outside the solid.
fn depth_2d(field: &OrientationField, q: Vec3) -> Real {
    let g = field.grid();
    let [nx, ny, nz] = g.dims();
    let e = g.element_size();
    let iz = (q.z / e).floor();
    assert!(iz >= 0.0 && iz < nz as Real);
    let iz = iz as usize;
    let (sx, sy) = (nx as Real * e, ny as Real * e);
    if !(0.0..=sx).contains(&q.x) || !(0.0..=sy).contains(&q.y) {
        return 0.0;
    }
    let mut best = q.x.min(sx - q.x).min(q.y).min(sy - q.y);
    for iy in 0..ny {
        for ix in 0..nx {
            if field.is_solid(g.element_index(ix, iy, iz)) {
                continue;
            }
            let (x0, y0) = (ix as Real * e, iy as Real * e);
            let dx = (x0 - q.x).max(q.x - x0 - e).max(0.0);
            let dy = (y0 - q.y).max(q.y - y0 - e).max(0.0);
            best = best.min(dx.hypot(dy));
        }
    }
    best
}

/// Every road point (sampled every 0.02 mm) is at least `inset` from the
/// non-solid region, and just beyond either end it is not: the roads are
/// exactly the allowed pieces of their lines (checked against a brute-force
/// distance, an independent oracle).
fn assert_exact_inset(field: &OrientationField, b: &Baseline, opts: &BaselineOptions) {
    let g = field.grid();
    assert!(!b.paths.is_empty());
    for p in &b.paths {
        assert_eq!(p.len(), 2);
        let (a, c) = (g.to_local(p[0]), g.to_local(p[1]));
        let len = (c - a).length();
        assert!(len >= opts.min_length - 1e-12);
        let u = (c - a) / len;
        let n = (len / 0.02).ceil() as usize;
        for i in 0..=n {
            let q = a + (c - a) * (i as Real / n as Real);
            let d = depth_2d(field, q);
            assert!(d >= opts.inset - 1e-9, "road point {q} only {d} deep");
        }
        for q in [a - u * 0.01, c + u * 0.01] {
            let d = depth_2d(field, q);
            assert!(d < opts.inset, "road could go on at {q} (depth {d})");
        }
    }
}

#[test]
fn roads_are_exactly_the_inset_section() {
    let field = notched();
    for infill in [Infill::Diagonal, Infill::Orthogonal] {
        let opts = BaselineOptions {
            infill,
            ..BaselineOptions::for_road(0.7)
        };
        let b = rectilinear(&field, &[3.3, 4.1, 4.7], &opts).unwrap();
        assert_exact_inset(&field, &b, &opts);
        assert_eq!(b.layers.len(), 3);
        assert_eq!(
            b.layers.iter().map(|l| l.roads).sum::<usize>(),
            b.paths.len()
        );
    }
}

#[test]
fn mbb_roads_are_exactly_the_inset_section() {
    let field = cases::mbb(0.5).unwrap();
    let opts = BaselineOptions::for_road(0.7);
    let b = rectilinear(&field, &[1.0, 1.6], &opts).unwrap();
    assert_exact_inset(&field, &b, &opts);
}

#[test]
fn a_full_block_gets_parallel_roads_one_width_apart() {
    // 12.5 × 5 mm, one layer: at 0° roads at y = 0.35 + 0.7 k up to 4.55,
    // each from x = 0.35 to 12.15.
    let field = cases::block(5, 2, 1, 2.5, Vec3::X).unwrap();
    let opts = BaselineOptions {
        infill: Infill::Orthogonal,
        ..BaselineOptions::for_road(0.7)
    };
    let b = rectilinear(&field, &[1.0], &opts).unwrap();
    assert_eq!(b.paths.len(), 7);
    for (k, p) in b.paths.iter().enumerate() {
        let y = 0.35 + 0.7 * k as Real;
        assert!((p[0] - Vec3::new(0.35, y, 1.0)).length() < 1e-12, "{p:?}");
        assert!((p[1] - Vec3::new(12.15, y, 1.0)).length() < 1e-12, "{p:?}");
    }
    // The second layer is at 90°: roads along Y, 0.35 .. 4.65.
    let b = rectilinear(&field, &[1.0, 1.6], &opts).unwrap();
    let second: Vec<_> = b.paths[7..].iter().collect();
    assert_eq!(second.len(), 17);
    for p in second {
        assert!((p[0].x - p[1].x).abs() < 1e-12 && (p[0].z - 1.6).abs() < 1e-12);
        assert!(((p[1].y - p[0].y).abs() - 4.3).abs() < 1e-12);
    }
    assert_eq!(b.layers[1].angle_deg, 90.0);
}

#[test]
fn roads_ignore_the_field_and_follow_the_layer_angles() {
    let field = cases::mbb(0.5).unwrap();
    let opts = BaselineOptions::for_road(0.7);
    let zs = [0.18, 0.79, 1.39];
    let b = rectilinear(&field, &zs, &opts).unwrap();
    let flipped = rectilinear(&field.flipped(), &zs, &opts).unwrap();
    assert_eq!(b, flipped);
    let mut i = 0;
    for (k, l) in b.layers.iter().enumerate() {
        assert_eq!(l.angle_deg, if k % 2 == 0 { 45.0 } else { -45.0 });
        assert!(l.roads > 100);
        for p in &b.paths[i..i + l.roads] {
            assert_eq!((p[0].z, p[1].z), (zs[k], zs[k]));
            let d = p[1] - p[0];
            let angle = d.y.atan2(d.x).to_degrees();
            assert!((angle - l.angle_deg).abs() < 1e-9, "{angle}");
        }
        i += l.roads;
    }
}

#[test]
fn translating_the_field_translates_the_roads() {
    let field = notched();
    let shift = Vec3::new(-37.25, 112.5, 8.0);
    let moved = field.translated_to(field.grid().origin() + shift).unwrap();
    let opts = BaselineOptions::for_road(0.6);
    let zs = [3.5, 4.5];
    let a = rectilinear(&field, &zs, &opts).unwrap();
    let b = rectilinear(&moved, &zs.map(|z| z + shift.z), &opts).unwrap();
    assert_eq!(a.paths.len(), b.paths.len());
    for (p, q) in a.paths.iter().zip(&b.paths) {
        for (x, y) in p.iter().zip(q) {
            assert!((*x + shift - *y).length() < 1e-9);
        }
    }
}

#[test]
fn layers_outside_the_grid_are_empty_and_bad_options_are_errors() {
    let field = notched();
    let opts = BaselineOptions::for_road(0.7);
    let b = rectilinear(&field, &[2.9, 5.1, 100.0], &opts).unwrap();
    assert!(b.paths.is_empty());
    assert_eq!(b.layers.iter().map(|l| l.roads).sum::<usize>(), 0);
    for (o, name) in [
        (
            BaselineOptions {
                spacing: 0.0,
                ..opts
            },
            "spacing",
        ),
        (
            BaselineOptions {
                inset: Real::NAN,
                ..opts
            },
            "inset",
        ),
        (
            BaselineOptions {
                min_length: -1.0,
                ..opts
            },
            "min_length",
        ),
    ] {
        match rectilinear(&field, &[4.0], &o) {
            Err(BaselineError::BadOption { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
    assert!(matches!(
        rectilinear(&field, &[4.0, Real::INFINITY], &opts),
        Err(BaselineError::NonFiniteZ { layer: 1, .. })
    ));
    let tiny = BaselineOptions {
        spacing: 1e-9,
        ..opts
    };
    assert!(matches!(
        rectilinear(&field, &[4.0], &tiny),
        Err(BaselineError::TooManyLines { .. })
    ));
    // An inset wider than the part leaves nothing, without error.
    let wide = BaselineOptions {
        inset: 50.0,
        ..opts
    };
    assert!(rectilinear(&field, &[4.0], &wide).unwrap().paths.is_empty());
}
