//! Alignment: the length-weighted angle between the segments and the
//! orientations of the solid elements they cross (module docs of
//! [`super`], "Alignment").

use super::{MetricsError, Seg, ALIGNED_WITHIN_DEG, MAX_ALIGNMENT_SAMPLES};
use crate::field::OrientationField;
use crate::Real;
use rayon::prelude::*;

/// Alignment figures; see the module docs of [`super`].
pub(super) struct Alignment {
    /// Length-weighted mean angle (degrees), `None` without solid length.
    pub(super) mean_deg: Option<Real>,
    /// Path length inside solid elements.
    pub(super) inside: Real,
    /// The part of `inside` whose angle to the orientation is at most
    /// [`ALIGNED_WITHIN_DEG`].
    pub(super) within: Real,
    /// Path length in void elements or outside the grid.
    pub(super) outside: Real,
}

/// Refuses more than [`MAX_ALIGNMENT_SAMPLES`] pieces.
pub(super) fn check_alignment_samples(segs: &[Seg], piece: Real) -> Result<(), MetricsError> {
    let mut count: u64 = 0;
    for s in segs {
        count = count.saturating_add((s.len / piece).ceil().max(1.0) as u64);
        if count > MAX_ALIGNMENT_SAMPLES {
            return Err(MetricsError::TooManySamples {
                what: "alignment samples (pieces of element_size/4)",
                count,
                max: MAX_ALIGNMENT_SAMPLES,
            });
        }
    }
    Ok(())
}

/// Alignment with pieces of at most `piece` (see the module docs); the
/// sample count has been checked.
pub(super) fn alignment_of(field: &OrientationField, segs: &[Seg], piece: Real) -> Alignment {
    let orientations = field.orientations();
    // Per segment: (Σ angle·length, inside length, outside length, length
    // within ALIGNED_WITHIN_DEG); summed in order afterwards so the result
    // does not depend on thread timing.
    let per: Vec<(Real, Real, Real, Real)> = segs
        .par_iter()
        .map(|s| {
            let k = (s.len / piece).ceil().max(1.0);
            let w = s.len / k;
            let u = s.ab / s.len;
            let (mut sum, mut inside, mut outside, mut within) = (0.0, 0.0, 0.0, 0.0);
            for j in 0..k as usize {
                let p = s.a + s.ab * ((j as Real + 0.5) / k);
                match field.solid_element_at_local(p) {
                    Some(i) => {
                        let o = orientations[i];
                        let angle = u.cross(o).length().atan2(u.dot(o).abs()).to_degrees();
                        sum += angle * w;
                        inside += w;
                        if angle <= ALIGNED_WITHIN_DEG {
                            within += w;
                        }
                    }
                    None => outside += w,
                }
            }
            (sum, inside, outside, within)
        })
        .collect();
    let (sum, inside, outside, within) = per
        .iter()
        .fold((0.0, 0.0, 0.0, 0.0), |(a, b, c, d), &(x, y, z, v)| {
            (a + x, b + y, c + z, d + v)
        });
    Alignment {
        mean_deg: (inside > 0.0).then(|| sum / inside),
        inside,
        outside,
        within,
    }
}

#[cfg(test)]
mod tests {
    use super::super::Prepared;
    use super::*;
    use crate::grid::Grid;
    use crate::Vec3;

    /// A straight road of `len` mm from `a` at `deg` degrees to +x in the
    /// xy plane.
    fn road(a: Vec3, deg: Real, len: Real) -> Vec<Vec3> {
        let (s, c) = deg.to_radians().sin_cos();
        vec![a, a + Vec3::new(c, s, 0.0) * len]
    }

    /// One solid 8 mm element oriented `o`.
    fn element(o: Vec3) -> OrientationField {
        let grid = Grid::new(1, 1, 1, 8.0, Vec3::ZERO).unwrap();
        OrientationField::new(grid, vec![1.0], vec![o], 0.5).unwrap()
    }

    fn share(field: &OrientationField, paths: &[Vec<Vec3>]) -> Alignment {
        let prep = Prepared::new(paths);
        alignment_of(field, &prep.segs, 8.0 / 4.0)
    }

    #[test]
    fn roads_within_ten_degrees_count_by_length() {
        let c = Vec3::new(1.0, 1.0, 4.0);
        // 3 mm at 9° (counts), 1 mm at 11° (does not), 2 mm at 95° (85° off).
        let paths = [
            road(c, 9.0, 3.0),
            road(c + Vec3::Y * 2.0, 11.0, 1.0),
            road(c + Vec3::X * 5.0, 95.0, 2.0),
        ];
        // The field's sign does not matter.
        for o in [Vec3::X, -Vec3::X] {
            let a = share(&element(o), &paths);
            assert!((a.inside - 6.0).abs() < 1e-9, "inside {}", a.inside);
            assert!((a.within - 3.0).abs() < 1e-9, "within {}", a.within);
        }
        // Along y, only the 95° road is within 10° (5° off).
        let a = share(&element(Vec3::Y), &paths);
        assert!((a.within - 2.0).abs() < 1e-9, "within {}", a.within);
    }

    #[test]
    fn road_outside_the_solid_is_not_within() {
        // Half of a road at 0° leaves the element: only its inside half
        // counts, and it counts fully.
        let a = share(
            &element(Vec3::X),
            &[road(Vec3::new(6.0, 4.0, 4.0), 0.0, 4.0)],
        );
        assert!((a.inside - 2.0).abs() < 1e-9 && (a.outside - 2.0).abs() < 1e-9);
        assert!((a.within - 2.0).abs() < 1e-9, "within {}", a.within);
    }
}
