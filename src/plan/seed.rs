//! Seed points (paper, section 3, steps 2–3 and Fig. 6).
//!
//! *Initial seeds* sit at the centre of every solid element. *Hexagon seeds*
//! are created at every integration point: six points at distance `d_sep`
//! in the plane normal to the path, 60° apart.
//!
//! **In-plane rotation.** For a unit tangent `t`, the first hexagon vertex
//! lies along `u = normalize(ẑ × t)` (or `normalize(x̂ × t)` when `t` is
//! within 1e-6 of ±ẑ) and the others at 60° steps towards `w = t × u`. For a
//! path in the XY plane `u` is horizontal and `w = ẑ`: two vertices beside the
//! path in its own layer and four at `±d_sep·sin 60°` above and below, which
//! is what makes planar fields come out in layers `d_sep·sin 60°` apart.
//! The rule depends on `t` only up to sign in a way that maps the hexagon
//! onto itself, so reversing a path gives the same six points.

use crate::field::OrientationField;
use crate::{Real, Vec3};

/// The six hexagon seeds around `x` for a path with unit tangent `t`.
#[inline]
pub fn hexagon(x: Vec3, t: Vec3, d_sep: Real) -> [Vec3; 6] {
    let (u, w) = normal_frame(t);
    std::array::from_fn(|k| {
        let a = (k as Real) * std::f64::consts::FRAC_PI_3;
        x + (u * a.cos() + w * a.sin()) * d_sep
    })
}

/// The documented orthonormal frame `(u, w)` of the plane normal to `t`.
#[inline]
pub fn normal_frame(t: Vec3) -> (Vec3, Vec3) {
    let c = Vec3::Z.cross(t);
    let u = if c.length_squared() > 1e-12 {
        c.normalize()
    } else {
        Vec3::X.cross(t).normalize()
    };
    (u, t.cross(u))
}

/// Local centres of all solid elements, in flat element order.
pub fn element_centres(field: &OrientationField) -> Vec<Vec3> {
    let grid = field.grid();
    (0..grid.element_count())
        .filter(|&i| field.is_solid(i))
        .map(|i| grid.element_center_local(grid.element_coords(i)))
        .collect()
}

/// Sorts seeds into the canonical order (by z, then y, then x), so a plan
/// never depends on the order its caller listed the seeds in. Element
/// centres in flat element order are already sorted.
pub fn sort_canonical(seeds: &mut [Vec3]) {
    seeds.sort_by(|a, b| {
        a.z.total_cmp(&b.z)
            .then(a.y.total_cmp(&b.y))
            .then(a.x.total_cmp(&b.x))
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn planar_tangent_gives_layers() {
        let h = hexagon(Vec3::ZERO, Vec3::X, 0.7);
        // Two vertices in the path's own layer.
        assert_eq!(h.iter().filter(|p| p.z.abs() < 1e-12).count(), 2);
        let layer = 0.7 * (std::f64::consts::PI / 3.0).sin();
        assert_eq!(h.iter().filter(|p| (p.z - layer).abs() < 1e-12).count(), 2);
        assert_eq!(h.iter().filter(|p| (p.z + layer).abs() < 1e-12).count(), 2);
    }

    proptest! {
        #[test]
        fn hexagon_is_normal_to_the_path_and_d_sep_away(
            x in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64, d in 0.1..2.0f64
        ) {
            let t = Vec3::new(x, y, z);
            prop_assume!(t.length() > 1e-3);
            let t = t.normalize();
            let c = Vec3::new(3.0, -2.0, 1.0);
            let h = hexagon(c, t, d);
            for (k, p) in h.iter().enumerate() {
                prop_assert!(((*p - c).length() - d).abs() < 1e-9);
                prop_assert!((*p - c).dot(t).abs() < 1e-9);
                let next = h[(k + 1) % 6];
                prop_assert!(((next - *p).length() - d).abs() < 1e-9, "regular hexagon");
            }
            // Reversing the tangent gives the same set of points.
            let r = hexagon(c, -t, d);
            for p in &h {
                prop_assert!(r.iter().any(|q| (*q - *p).length() < 1e-9));
            }
        }
    }

    #[test]
    fn vertical_tangent_uses_the_fallback_axis() {
        let h = hexagon(Vec3::ZERO, Vec3::Z, 1.0);
        assert!(h
            .iter()
            .all(|p| p.z.abs() < 1e-12 && (p.length() - 1.0).abs() < 1e-12));
    }
}
