//! Property tests on random smooth fields: the spacing guarantee and the
//! containment guarantee hold for every plan, checked by the independent
//! metrics code, not by the planner's own index.

use proptest::prelude::*;
use vdpg::solid::SolidModel;
use vdpg::{plan, Grid, OrientationField, PlanConfig, PlanParams, Real, Vec3};

/// A smooth random field on a small grid: the orientation angle is a sum of
/// low-frequency terms, some elements are void, and with `lift` the
/// directions leave the XY plane.
fn field(
    nx: usize,
    ny: usize,
    nz: usize,
    e: Real,
    k: [Real; 6],
    holes: u64,
    lift: Real,
) -> OrientationField {
    let g = Grid::new(nx, ny, nz, e, Vec3::new(-3.0, 1.5, 0.25)).unwrap();
    let mut dens = Vec::new();
    let mut orients = Vec::new();
    for i in 0..g.element_count() {
        let [ix, iy, iz] = g.element_coords(i);
        let c = g.element_center_local([ix, iy, iz]) / (e * nx as Real);
        let a = k[0] + k[1] * c.x + k[2] * c.y + k[3] * (3.0 * c.x + k[4]).sin() + k[5] * c.y * c.x;
        orients.push(Vec3::new(a.cos(), a.sin(), lift * (2.0 * c.x + c.z).sin()));
        // A sparse pseudo-random pattern of void elements, never the first.
        let bit = (holes >> ((ix * 7 + iy * 3 + iz) % 61)) & 1;
        let void = i != 0 && bit == 1 && (ix + iy) % 3 == 0;
        dens.push(if void { 0.1 } else { 1.0 });
    }
    OrientationField::new(g, dens, orients, 0.5).unwrap()
}

fn check(field: &OrientationField, params: &PlanParams) -> Result<(), TestCaseError> {
    let result = plan::plan(field, params);
    let d_term = params.d_term();
    for (name, lines) in [
        ("streamlines", &result.streamlines),
        ("linearised", &result.paths),
    ] {
        let s = vdpg::metrics::spacing(lines, d_term * 2.0).expect("spacing");
        if let Some(min) = s.summary.min {
            prop_assert!(
                min >= d_term - 1e-9,
                "{name}: spacing {min} < d_term {d_term}"
            );
        }
    }
    let grid = field.grid();
    let inset = params.boundary_inset();
    let smooth = params.solid_model() == SolidModel::Smooth;
    // A layered plan keeps the inset in the layer plane (its lattice keeps
    // roads half a layer from the top and bottom faces).
    let layered = result.layout.lattice().is_some();
    let depth = |local: Vec3| {
        if smooth {
            smooth_depth(field, local, inset)
        } else if layered {
            field.depth_in_plane_local(local, inset.max(1e-9))
        } else {
            field.depth_local(local, inset.max(1e-9))
        }
    };
    for line in &result.streamlines {
        for &p in line {
            let d = depth(grid.to_local(p));
            prop_assert!(d.is_some(), "point {p} outside the solid");
            prop_assert!(d.unwrap() >= inset - 1e-9, "point {p} within the inset");
        }
        prop_assert!(vdpg::geometry::polyline_length(line) >= params.l_min() - 1e-9);
    }
    // Every connector of a linked road, along its length.
    prop_assert_eq!(result.parts.len(), result.paths.len());
    for parts in &result.parts {
        for w in parts.windows(2) {
            let end = |k: usize, last: bool| {
                let piece = &result.pieces[w[k].path];
                if w[k].reversed == last {
                    piece[0]
                } else {
                    piece[piece.len() - 1]
                }
            };
            let (a, b) = (end(0, true), end(1, false));
            let n = ((b - a).length() / 0.02).ceil().max(1.0) as usize;
            for j in 0..=n {
                let q = a.lerp(b, j as Real / n as Real);
                let d = depth(grid.to_local(q));
                prop_assert!(d.is_some(), "connector point {q} outside the solid");
                prop_assert!(
                    d.unwrap() >= inset - 1e-9,
                    "connector point {q} within the inset"
                );
            }
        }
    }
    Ok(())
}

/// The density interpolated bilinearly between element centres in the
/// layer plane at local `p` (centres outside the grid at 0): the smooth
/// solid's definition, written apart from the planner's raster.
fn smooth_density(field: &OrientationField, p: Vec3) -> Real {
    let g = field.grid();
    let [nx, ny, nz] = g.dims();
    let e = g.element_size();
    let iz = ((p.z / e).floor() as isize).clamp(0, nz as isize - 1) as usize;
    let (u, v) = (p.x / e - 0.5, p.y / e - 0.5);
    let (i, j) = (u.floor(), v.floor());
    let (fx, fy) = (u - i, v - j);
    let at = |a: Real, b: Real| {
        if a < 0.0 || b < 0.0 || a >= nx as Real || b >= ny as Real {
            0.0
        } else {
            field.densities()[g.element_index(a as usize, b as usize, iz)]
        }
    };
    (at(i, j) * (1.0 - fx) + at(i + 1.0, j) * fx) * (1.0 - fy)
        + (at(i, j + 1.0) * (1.0 - fx) + at(i + 1.0, j + 1.0) * fx) * fy
}

/// For the smooth solid: `None` when `p` lies outside the iso-line, else a
/// depth that is at least the inset when every point of a ring `inset`
/// away (in the plane, 64 samples, and `p` itself) is inside — a
/// necessary condition of the planner's guarantee.
fn smooth_depth(field: &OrientationField, p: Vec3, inset: Real) -> Option<Real> {
    let t = field.solid_threshold();
    if smooth_density(field, p) < t - 1e-12 {
        return None;
    }
    let r = (inset - 1e-9).max(0.0);
    let ring_in = (0..64).all(|k| {
        let a = k as Real * std::f64::consts::TAU / 64.0;
        smooth_density(field, p + Vec3::new(a.cos(), a.sin(), 0.0) * r) >= t - 1e-12
    });
    Some(if ring_in { inset } else { 0.0 })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn planar_fields_keep_spacing_and_stay_inside(
        k in prop::array::uniform6(-2.0..2.0f64),
        holes in any::<u64>(),
        inset in prop_oneof![Just(0.0), 0.1..0.4f64],
        d_term in 0.3..0.5f64,
        perimeters in 0u32..3,
        contour_max_angle in prop_oneof![Just(20.0), Just(90.0)],
        solid in prop_oneof![Just(SolidModel::Voxel), Just(SolidModel::Smooth)],
    ) {
        let f = field(8, 5, 1, 1.5, k, holes, 0.0);
        let cfg = PlanConfig {
            boundary_inset: inset,
            d_term,
            seed_clearance: d_term,
            perimeters,
            contour_max_angle,
            solid,
            ..PlanConfig::default()
        };
        check(&f, &PlanParams::new(cfg).unwrap())?;
    }

    #[test]
    fn three_d_fields_keep_spacing_and_stay_inside(
        k in prop::array::uniform6(-2.0..2.0f64),
        holes in any::<u64>(),
        lift in 0.2..1.0f64,
    ) {
        let f = field(4, 3, 3, 1.5, k, holes, lift);
        check(&f, &PlanParams::default())?;
    }
}
