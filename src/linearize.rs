//! Chord-length linearisation (paper, section 3, "Linearize streamlines";
//! Horst & Beichl's chord-length method) that keeps the spacing guarantee.
//!
//! Each streamline is spanned greedily by chords from its first point: a
//! chord from point `i` is extended to point `j` while every point between
//! them lies within `d_lin` of the chord (the chord height) **and** the
//! chord keeps at least `d_term` from every other path. Without the second
//! condition a chord can cut up to `d_lin` towards a neighbour, so distinct
//! paths that were `d_term` apart could end `d_term − d_lin` apart.
//!
//! Paths are processed in order. Path `k`'s chords are checked against the
//! *linearised* geometry of paths `< k` and the *original* geometry of paths
//! `> k`. The single-piece chord `[p_i, p_{i+1}]` is a piece of the original
//! streamline, which is at least `d_term` from every original path (placement
//! guarantees it) and from every earlier linearised chord (those were checked
//! against it), so a valid chord always exists and the final spacing of
//! distinct paths is never below `d_term`.

use crate::geometry::point_segment_distance_sq;
use crate::proximity::{GridIndex, SegmentIndex, SegmentRecord};
use crate::{Real, Vec3};

/// Linearises `lines` (each a polyline of ≥ 2 points) with maximum chord
/// height `d_lin`, keeping distinct paths at least `clearance` apart.
pub fn linearize(lines: &[Vec<Vec3>], d_lin: Real, clearance: Real) -> Vec<Vec<Vec3>> {
    linearize_among(&[], lines, d_lin, clearance)
}

/// [`linearize`] beside `fixed`, paths linearised before (the kept paths
/// of an incremental replan): every chord of `lines` also keeps
/// `clearance` from every segment of `fixed`, which are treated like
/// earlier linearised paths. A valid chord always exists when the
/// streamlines `lines` keep `clearance` from `fixed`'s segments (the
/// replanner places them with `fixed` as obstacles), so the guarantee of
/// the module docs holds for `fixed` and `lines` together.
pub fn linearize_among(
    fixed: &[&[Vec3]],
    lines: &[Vec<Vec3>],
    d_lin: Real,
    clearance: Real,
) -> Vec<Vec<Vec3>> {
    if rayon::current_num_threads() > 1 {
        linearize_parallel(fixed, lines, d_lin, clearance)
    } else {
        linearize_sequential(fixed, lines, d_lin, clearance)
    }
}

/// Cells of twice the query radius measured fastest (docs/benchmarks.md).
fn cell_size(clearance: Real) -> Real {
    (2.0 * clearance).max(1e-6)
}

/// The original geometry of every path, one record per piece.
fn original_index(lines: &[Vec<Vec3>], clearance: Real) -> GridIndex {
    let mut original = GridIndex::new(cell_size(clearance));
    for (k, line) in lines.iter().enumerate() {
        for w in line.windows(2) {
            original.insert(record(w[0], w[1], k));
        }
    }
    original
}

fn fixed_index(fixed: &[&[Vec3]], clearance: Real) -> GridIndex {
    let mut done = GridIndex::new(cell_size(clearance));
    for path in fixed {
        for w in path.windows(2) {
            done.insert(record(w[0], w[1], u32::MAX as usize));
        }
    }
    done
}

/// Pieces of other paths within this reach of a piece of the polyline
/// can come within `clearance` of a chord spanning it (see
/// [`linearize_one`]).
fn reach(d_lin: Real, clearance: Real) -> Real {
    clearance + d_lin + 1e-9
}

/// Per piece of path `k` (`line`), the pieces of later paths within
/// `reach` of it in their original geometry: what path `k` needs of the
/// paths after it, known before any chord is chosen.
fn near_later(
    k: usize,
    line: &[Vec3],
    original: &GridIndex,
    reach: Real,
    near: &mut Vec<Vec<(SegmentRecord, Real)>>,
) {
    let k32 = k as u32;
    let later = |r: &SegmentRecord| r.path > k32;
    near.resize_with(line.len().saturating_sub(1), Vec::new);
    for (s, w) in line.windows(2).enumerate() {
        near[s].clear();
        original.all_within(w[0], w[1], reach, &later, &mut near[s]);
    }
}

/// The module's algorithm, one path after the other.
fn linearize_sequential(
    fixed: &[&[Vec3]],
    lines: &[Vec<Vec3>],
    d_lin: Real,
    clearance: Real,
) -> Vec<Vec<Vec3>> {
    let original = original_index(lines, clearance);
    let mut done = fixed_index(fixed, clearance);
    let reach = reach(d_lin, clearance);
    let mut scratch = Scratch::default();
    let mut near = Vec::new();
    let mut out = Vec::with_capacity(lines.len());
    for (k, line) in lines.iter().enumerate() {
        near_later(k, line, &original, reach, &mut near);
        let kept = linearize_one(line, &mut near, &done, d_lin, clearance, &mut scratch);
        for w in kept.windows(2) {
            done.insert(record(w[0], w[1], k));
        }
        out.push(kept);
    }
    out
}

/// Paths whose [`near_later`] lists are gathered at once, ahead of the
/// sequential part: a few hundred kilobytes to a few megabytes of lists.
const BATCH: usize = 256;

/// The same chords as [`linearize_sequential`], bit for bit, with the
/// order-free part spread over rayon's current pool.
///
/// A path's chords depend on the chords of the paths before it, so the
/// chord choice stays in path order; but what a path needs of the paths
/// after it ([`near_later`], measured at two thirds of the sequential
/// time on `bench3d`) reads only the original geometry. Those lists are
/// gathered in parallel, one batch of paths ahead of the sequential part,
/// which meanwhile chooses the chords of the batch before. Each path gets
/// the very lists [`linearize_sequential`] builds for it, so every chord
/// is the same.
fn linearize_parallel(
    fixed: &[&[Vec3]],
    lines: &[Vec<Vec3>],
    d_lin: Real,
    clearance: Real,
) -> Vec<Vec<Vec3>> {
    use rayon::prelude::*;

    type Near = Vec<Vec<(SegmentRecord, Real)>>;
    let original = original_index(lines, clearance);
    let mut done = fixed_index(fixed, clearance);
    let reach = reach(d_lin, clearance);
    let gather = |range: std::ops::Range<usize>| -> Vec<Near> {
        lines[range.clone()]
            .par_iter()
            .zip(range)
            .map(|(line, k)| {
                let mut near = Vec::new();
                near_later(k, line, &original, reach, &mut near);
                near
            })
            .collect()
    };
    let n = lines.len();
    let mut scratch = Scratch::default();
    let mut out = Vec::with_capacity(n);
    let mut next = gather(0..BATCH.min(n));
    let mut start = 0;
    while start < n {
        let end = (start + BATCH).min(n);
        let batch = std::mem::take(&mut next);
        let (_, ahead) = rayon::join(
            || {
                for (k, mut near) in (start..end).zip(batch) {
                    let line = &lines[k];
                    let kept =
                        linearize_one(line, &mut near, &done, d_lin, clearance, &mut scratch);
                    for w in kept.windows(2) {
                        done.insert(record(w[0], w[1], k));
                    }
                    out.push(kept);
                }
            },
            || gather(end..(end + BATCH).min(n)),
        );
        next = ahead;
        start = end;
    }
    out
}

/// Buffers reused from path to path.
#[derive(Default)]
struct Scratch {
    candidates: Vec<SegmentRecord>,
    seen: rustc_hash::FxHashSet<(u32, [u64; 3], [u64; 3])>,
}

/// The chords of one path (`line`), given per piece the nearby pieces of
/// later paths in `near` ([`near_later`]): chords keep `clearance` from
/// those and from every segment of `done` (fixed paths and earlier
/// linearised paths), which this adds to `near`.
fn linearize_one(
    line: &[Vec3],
    near: &mut [Vec<(SegmentRecord, Real)>],
    done: &GridIndex,
    d_lin: Real,
    clearance: Real,
    scratch: &mut Scratch,
) -> Vec<Vec3> {
    let Scratch { candidates, seen } = scratch;
    let d_lin_sq = d_lin * d_lin;
    // Neighbouring pieces share most of their neighbours: keep each once.
    let key = |r: &SegmentRecord| {
        (
            r.path,
            r.a.to_array().map(Real::to_bits),
            r.b.to_array().map(Real::to_bits),
        )
    };
    // Every point of a chord whose vertices lie within d_lin of it is
    // within d_lin of the original polyline between them (the polyline
    // crosses the chord's normal plane there, at a distance from the
    // chord no larger than its vertices'). So the only pieces of other
    // paths that can come within `clearance` of the chord lie within
    // `clearance + d_lin` of a piece of the polyline it spans: collect
    // those once per piece, and test chords against them alone.
    let reach = reach(d_lin, clearance);
    for (s, w) in line.windows(2).enumerate() {
        done.all_within(w[0], w[1], reach, &|_| true, &mut near[s]);
    }
    let clearance_sq = clearance * clearance;
    let mut kept = vec![line[0]];
    let mut i = 0;
    while i + 1 < line.len() {
        // The next point is always reachable (see the module docs).
        let mut best = i + 1;
        candidates.clear();
        seen.clear();
        for c in &near[i] {
            if seen.insert(key(&c.0)) {
                candidates.push(c.0);
            }
        }
        for j in i + 2..line.len() {
            let (a, b) = (line[i], line[j]);
            let height_ok = line[i + 1..j]
                .iter()
                .all(|&p| point_segment_distance_sq(p, a, b) <= d_lin_sq);
            if !height_ok {
                break;
            }
            for c in &near[j - 1] {
                if seen.insert(key(&c.0)) {
                    candidates.push(c.0);
                }
            }
            if candidates
                .iter()
                .any(|c| c.distance_sq_to(a, b) < clearance_sq)
            {
                break;
            }
            best = j;
        }
        kept.push(line[best]);
        i = best;
    }
    kept
}

fn record(a: Vec3, b: Vec3, path: usize) -> SegmentRecord {
    SegmentRecord {
        a,
        b,
        path: path as u32,
        arc_a: 0.0,
        arc_b: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::segment_segment_distance_sq;

    fn arc(r: Real, y0: Real, n: usize) -> Vec<Vec3> {
        (0..=n)
            .map(|i| {
                let t = i as Real / n as Real * std::f64::consts::PI;
                Vec3::new(r * t.cos(), y0 + r * t.sin(), 0.0)
            })
            .collect()
    }

    /// `linearize_parallel` on a two-thread pool against
    /// `linearize_sequential`, bit for bit.
    fn same_both_ways(fixed: &[&[Vec3]], lines: &[Vec<Vec3>]) -> Vec<Vec<Vec3>> {
        let seq = linearize_sequential(fixed, lines, 0.2, 0.4);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let par = pool.install(|| linearize_parallel(fixed, lines, 0.2, 0.4));
        assert_eq!(seq, par);
        seq
    }

    #[test]
    fn parallel_chords_equal_sequential_ones_across_batches() {
        // More than two batches of concentric arcs just over 0.4 apart,
        // where every chord is limited by its neighbours on both sides
        // (earlier linearised and later original), beside a fixed path.
        let lines: Vec<Vec<Vec3>> = (0..2 * BATCH + 37)
            .map(|k| arc(10.0 + 0.401 * k as Real, 0.0, 400))
            .collect();
        let fixed = arc(9.599, 0.0, 300);
        let out = same_both_ways(&[&fixed], &lines);
        let free = linearize_sequential(&[], &lines[..1], 0.2, 0.4);
        assert!(
            out[0].len() > free[0].len(),
            "the neighbours must limit the chords"
        );
        assert!(out.iter().all(|l| l.len() < 400));
    }

    #[test]
    fn parallel_chords_equal_sequential_ones_on_a_plan() {
        let field = crate::cases::bench3d(24, 12, 8, 0.5).unwrap();
        let df = crate::interpolate::DirectionField::new(&field);
        let params = crate::PlanParams::default();
        let (lines, _) = crate::place::place(
            &df,
            &params,
            crate::seed::element_centres(&field),
            &mut |_| {},
        );
        let local: Vec<Vec<Vec3>> = lines.into_iter().map(|l| l.points).collect();
        assert!(local.len() > BATCH, "{} paths", local.len());
        same_both_ways(&[], &local);
    }

    #[test]
    fn straight_line_becomes_one_chord() {
        let line: Vec<Vec3> = (0..50).map(|i| Vec3::X * i as Real * 0.25).collect();
        let out = linearize(std::slice::from_ref(&line), 0.2, 0.4);
        assert_eq!(out[0], vec![line[0], line[49]]);
    }

    #[test]
    fn chord_height_is_bounded() {
        let line = arc(10.0, 0.0, 400);
        let out = linearize(std::slice::from_ref(&line), 0.2, 0.4);
        assert!(
            out[0].len() < 40 && out[0].len() > 5,
            "{} points",
            out[0].len()
        );
        for p in &line {
            let d = out[0]
                .windows(2)
                .map(|w| point_segment_distance_sq(*p, w[0], w[1]))
                .fold(Real::INFINITY, Real::min)
                .sqrt();
            assert!(d <= 0.2 + 1e-9, "point {p} is {d} from the chords");
        }
        // Endpoints are kept.
        assert_eq!(out[0][0], line[0]);
        assert_eq!(*out[0].last().unwrap(), *line.last().unwrap());
    }

    #[test]
    fn chords_do_not_cut_towards_a_neighbour() {
        // Concentric half circles just over 0.4 apart: an unconstrained chord
        // of the outer arc would cut to 0.4 − 0.2 from the inner one.
        let inner = arc(10.0, 0.0, 600);
        let outer = arc(10.401, 0.0, 600); // polylines ≥ 0.4 apart
        let free = linearize(std::slice::from_ref(&outer), 0.2, 0.4);
        let dist = |a: &[Vec3], b: &[Vec3]| {
            let mut m = Real::INFINITY;
            for s in a.windows(2) {
                for t in b.windows(2) {
                    m = m.min(segment_segment_distance_sq(s[0], s[1], t[0], t[1]));
                }
            }
            m.sqrt()
        };
        assert!(
            dist(&free[0], &inner) < 0.35,
            "the test must exercise the cut"
        );
        let out = linearize(&[inner.clone(), outer.clone()], 0.2, 0.4);
        let d = dist(&out[0], &out[1]);
        assert!(d >= 0.4 - 1e-12, "spacing after linearisation {d}");
        assert!(
            out[1].len() < outer.len(),
            "the outer arc is still simplified"
        );
    }
}
