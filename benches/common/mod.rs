//! Shared by the replanning benches (`replan.rs`, `scale.rs`): the
//! perturbation they apply to a field.

use vdpg::{OrientationField, Real, Vec3};

/// The field with the orientations of a compact box of about
/// `fraction · elements` elements, centred at `centre` (fractions of the
/// grid's sides), turned by 20° about z; returns it and the number of
/// elements turned.
pub fn perturbed_at(
    field: &OrientationField,
    fraction: Real,
    centre: [Real; 3],
) -> (OrientationField, usize) {
    let g = *field.grid();
    let dims = g.dims();
    let n = g.element_count() as Real;
    let want = (fraction * n).max(1.0);
    // Scale all three sides alike, then grow the shortest side until the box
    // holds enough elements.
    let s = (want / n).cbrt();
    let mut side = dims.map(|d| ((d as Real * s).round() as usize).clamp(1, d));
    while ((side[0] * side[1] * side[2]) as Real) < want {
        let a = (0..3)
            .filter(|&a| side[a] < dims[a])
            .min_by_key(|&a| side[a] * 1000 / dims[a])
            .expect("the whole grid holds every fraction <= 1");
        side[a] += 1;
    }
    let lo: [usize; 3] = std::array::from_fn(|a| {
        let c = (centre[a] * dims[a] as Real) as usize;
        c.saturating_sub(side[a] / 2).min(dims[a] - side[a])
    });
    let (sn, cs) = 20f64.to_radians().sin_cos();
    let mut turned = 0;
    let o = (0..g.element_count())
        .map(|i| {
            let c = g.element_coords(i);
            let v = field.orientations()[i];
            if (0..3).all(|a| c[a] >= lo[a] && c[a] < lo[a] + side[a]) {
                turned += 1;
                Vec3::new(cs * v.x - sn * v.y, sn * v.x + cs * v.y, v.z)
            } else {
                v
            }
        })
        .collect();
    let f = OrientationField::new(g, field.densities().to_vec(), o, field.solid_threshold())
        .expect("a rotated valid field is valid");
    (f, turned)
}

/// [`perturbed_at`] around the point at 40 % / 50 % / 50 % of the grid.
pub fn perturbed(field: &OrientationField, fraction: Real) -> (OrientationField, usize) {
    perturbed_at(field, fraction, [0.4, 0.5, 0.5])
}
