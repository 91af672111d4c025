//! Alignment: the length-weighted angle between the segments and the
//! orientations of the solid elements they cross (module docs of
//! [`super`], "Alignment").

use super::{MetricsError, Seg, MAX_ALIGNMENT_SAMPLES};
use crate::field::OrientationField;
use crate::Real;
use rayon::prelude::*;

/// Alignment figures; see the module docs of [`super`].
pub(super) struct Alignment {
    /// Length-weighted mean angle (degrees), `None` without solid length.
    pub(super) mean_deg: Option<Real>,
    /// Path length inside solid elements.
    pub(super) inside: Real,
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
    // Per segment: (Σ angle·length, inside length, outside length); summed
    // in order afterwards so the result does not depend on thread timing.
    let per: Vec<(Real, Real, Real)> = segs
        .par_iter()
        .map(|s| {
            let k = (s.len / piece).ceil().max(1.0);
            let w = s.len / k;
            let u = s.ab / s.len;
            let (mut sum, mut inside, mut outside) = (0.0, 0.0, 0.0);
            for j in 0..k as usize {
                let p = s.a + s.ab * ((j as Real + 0.5) / k);
                match field.solid_element_at_local(p) {
                    Some(i) => {
                        let o = orientations[i];
                        let angle = u.cross(o).length().atan2(u.dot(o).abs()).to_degrees();
                        sum += angle * w;
                        inside += w;
                    }
                    None => outside += w,
                }
            }
            (sum, inside, outside)
        })
        .collect();
    let (sum, inside, outside) = per.iter().fold((0.0, 0.0, 0.0), |(a, b, c), &(x, y, z)| {
        (a + x, b + y, c + z)
    });
    Alignment {
        mean_deg: (inside > 0.0).then(|| sum / inside),
        inside,
        outside,
    }
}
