//! Spacing: per segment, the exact distance to the nearest segment of
//! another path within the radius (module docs of [`super`], "Spacing").

use super::{CandidateIndex, Seg, Spacing, SpacingSummary};
use crate::geometry::segment_segment_distance_sq;
use crate::Real;
use rayon::prelude::*;

pub(super) fn spacing_of(segs: &[Seg], index: &CandidateIndex, radius: Real) -> Spacing {
    let radius_sq = radius * radius;
    let per_segment: Vec<Option<Real>> = segs
        .par_iter()
        .map(|s| {
            let mid = (s.a + s.b) * 0.5;
            let mut best = Real::INFINITY;
            index.candidates(mid, radius + s.len * 0.5, |j| {
                let o = &segs[j];
                if o.path != s.path {
                    let d = segment_segment_distance_sq(s.a, s.b, o.a, o.b);
                    if d <= radius_sq && d < best {
                        best = d;
                    }
                }
            });
            best.is_finite().then(|| best.sqrt())
        })
        .collect();
    let mut measured: Vec<Real> = per_segment.iter().flatten().copied().collect();
    measured.sort_unstable_by(Real::total_cmp);
    let n = measured.len();
    let p1 = (n > 0).then(|| {
        let rank = ((0.01 * n as Real).ceil() as usize).max(1);
        measured[rank - 1]
    });
    Spacing {
        per_segment,
        summary: SpacingSummary {
            min: measured.first().copied(),
            p1,
            measured: n,
        },
    }
}
