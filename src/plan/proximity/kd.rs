//! Proximity through kiddo's k-d tree over segment midpoints; the design
//! (why immutable trees, the layout, the candidate radius) is documented on
//! [`KdIndex`].

use super::{SegmentIndex, SegmentRecord};
use crate::{Real, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// When pending segments are folded into k-d trees (see [`KdIndex`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum KdRebuild {
    /// Bentley–Saxe logarithmic method: once `buffer` segments are pending
    /// they become a new tree, and the newest trees are merged while the
    /// older one is not larger than twice the newer one.
    Logarithmic { buffer: usize },
    /// One tree over everything built so far, rebuilt from scratch once more
    /// than `max(min_pending, fraction × tree size)` segments are pending.
    Single { fraction: Real, min_pending: usize },
}

/// Default pending-buffer size of the logarithmic layout.
const DEFAULT_BUFFER: usize = 256;

type Tree = ImmutableKdTree<Real, 3>;

/// A contiguous range of stored segments with a tree over their midpoints.
struct Run {
    start: usize,
    len: usize,
    /// Longest half-length in the run.
    max_half: Real,
    /// Bounding box of the run's midpoints, to skip a run without descending
    /// its tree.
    lo: Vec3,
    hi: Vec3,
    tree: Tree,
}

impl Run {
    fn build(start: usize, mids: &[[Real; 3]], halves: &[Real]) -> Self {
        debug_assert!(!mids.is_empty() && mids.len() == halves.len());
        let tree = Tree::new_from_slice(mids)
            .expect("soft-bucket construction accepts any input of < 2^32 points");
        let (lo, hi) = mids
            .iter()
            .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &m| {
                (lo.min(Vec3::from_array(m)), hi.max(Vec3::from_array(m)))
            });
        Run {
            start,
            len: mids.len(),
            max_half: halves.iter().copied().fold(0.0, Real::max),
            lo,
            hi,
            tree,
        }
    }
}

/// Segment index on kiddo's [`ImmutableKdTree`] over segment midpoints,
/// with a bounded, linearly scanned buffer for recent inserts.
///
/// # Why immutable trees
///
/// kiddo 6.3's mutable tree (`MutableKdTree`, leaf strategy `VecOfArrays`)
/// has *hard* buckets: a full bucket is split on the dimension its depth
/// selects, and when every point in it shares that coordinate the split is
/// impossible and `add` returns `ConstructionError::UnsplittableBucket`.
/// Planar layers (every midpoint at `z = const`), straight paths along an
/// axis and duplicated segments all produce such buckets, and a larger
/// bucket only postpones the failure (the test
/// `mutable_kdtree_fails_on_planar_and_collinear_data` shows both). The
/// immutable tree (leaf strategy `VecOfArenas`) has *soft* buckets — a leaf
/// that cannot be split simply grows — so bulk construction accepts any
/// finite input, duplicates included.
///
/// # Layout
///
/// Segments are kept in insertion order. The first ones are covered by
/// *runs*: contiguous ranges, each with its own immutable tree over the
/// segment midpoints and the bounding box of those midpoints (a query skips
/// a run whose box is out of reach; runs hold consecutive inserts, which the
/// planner makes along paths, so most runs are skipped). The rest are
/// *pending* and are scanned linearly. The layout decides when pending
/// segments are folded into trees:
///
/// * [`KdIndex::logarithmic`] (the default, [`KdIndex::new`]) is the
///   Bentley–Saxe logarithmic method: a full pending buffer becomes a new
///   run, and runs of similar size are merged like the digits of a binary
///   counter. Each segment is rebuilt `O(log n)` times, a query visits at
///   most `O(log n)` trees plus a buffer of bounded size, so the planner's
///   interleaved query-then-insert pattern never pays an `O(n)` scan.
/// * [`KdIndex::single_tree`] keeps one tree and rebuilds it from scratch
///   when the pending list outgrows a fraction of it (geometric growth).
///   Building is as cheap, but between rebuilds every query scans a pending
///   list that grows with `n`: quadratic when queries and inserts alternate.
///
/// [`KdIndex::compact`] folds everything into one tree for a query-only
/// phase.
///
/// # Candidate radius
///
/// Let a stored segment have midpoint `m` and half-length `h`, and the query
/// midpoint `mq` and half-length `hq`. Every point of a segment lies within
/// its half-length of its midpoint, so if the segments come closer than `r`
/// then `|m - mq| < r + h + hq`. A run therefore asks its tree for the
/// midpoints within `r + h_max + hq` (`h_max` the longest half-length in the
/// run, plus a margin of `1e-9 × (1 + r + hq + |mq|∞)` for rounding — the
/// oracle tests fail without it, on touching collinear segments) and tests
/// each candidate with the exact [`SegmentRecord::distance_sq_to`], the
/// very test [`BruteForce`](super::BruteForce) applies, so the answers agree
/// exactly. The bound only needs the computed closest points to lie on the
/// two segments, which the clamped parameters of the exact distance routine
/// guarantee. One very long stored segment widens the reach of its whole
/// run.
///
/// `docs/benchmarks.md` compares it with [`GridIndex`](super::GridIndex).
pub struct KdIndex {
    policy: KdRebuild,
    segs: Vec<SegmentRecord>,
    mids: Vec<[Real; 3]>,
    halves: Vec<Real>,
    /// Runs in insertion order, covering `segs[..built]` without gaps.
    runs: Vec<Run>,
    built: usize,
    /// Longest half-length among the pending `segs[built..]`.
    pending_max_half: Real,
}

impl KdIndex {
    /// An empty index with the default layout: logarithmic, with a
    /// 256-segment pending buffer.
    pub fn new() -> Self {
        Self::logarithmic(DEFAULT_BUFFER)
    }

    /// An empty index with the logarithmic (Bentley–Saxe) layout: once
    /// `buffer` segments are pending they get their own tree, and the newest
    /// trees merge while the older is at most twice the size of the newer.
    ///
    /// # Panics
    /// If `buffer` is zero (a broken caller invariant).
    pub fn logarithmic(buffer: usize) -> Self {
        Self::with_policy(KdRebuild::Logarithmic { buffer })
    }

    /// An empty index with the single-tree layout: one tree over everything
    /// built so far, rebuilt from scratch once more than
    /// `max(min_pending, fraction × tree size)` segments are pending.
    ///
    /// # Panics
    /// If `fraction` is not positive and finite or `min_pending` is zero (a
    /// broken caller invariant).
    pub fn single_tree(fraction: Real, min_pending: usize) -> Self {
        Self::with_policy(KdRebuild::Single {
            fraction,
            min_pending,
        })
    }

    fn with_policy(policy: KdRebuild) -> Self {
        match policy {
            KdRebuild::Logarithmic { buffer } => assert!(buffer >= 1, "buffer must be ≥ 1"),
            KdRebuild::Single {
                fraction,
                min_pending,
            } => {
                assert!(
                    fraction.is_finite() && fraction > 0.0,
                    "fraction must be positive"
                );
                assert!(min_pending >= 1, "min_pending must be ≥ 1");
            }
        }
        Self {
            policy,
            segs: Vec::new(),
            mids: Vec::new(),
            halves: Vec::new(),
            runs: Vec::new(),
            built: 0,
            pending_max_half: 0.0,
        }
    }

    /// Number of k-d trees currently held.
    pub fn tree_count(&self) -> usize {
        self.runs.len()
    }

    /// Number of segments not yet in a tree (scanned linearly by queries).
    pub fn pending_len(&self) -> usize {
        self.segs.len() - self.built
    }

    /// Folds every pending segment into the trees now, leaving one tree over
    /// everything (the best layout for a query-only phase).
    pub fn compact(&mut self) {
        if self.runs.len() == 1 && self.built == self.segs.len() {
            return;
        }
        self.runs.clear();
        self.built = 0;
        if !self.segs.is_empty() {
            self.runs.push(Run::build(0, &self.mids, &self.halves));
            self.built = self.segs.len();
            self.pending_max_half = 0.0;
        }
    }

    fn maybe_rebuild(&mut self) {
        let pending = self.pending_len();
        match self.policy {
            KdRebuild::Logarithmic { buffer } => {
                if pending < buffer {
                    return;
                }
                let start = self.built;
                let end = self.segs.len();
                self.runs.push(Run::build(
                    start,
                    &self.mids[start..end],
                    &self.halves[start..end],
                ));
                self.built = end;
                self.pending_max_half = 0.0;
                // Binary-counter merges: fold the newest run into the one
                // before it while that one is at most twice its size, so run
                // sizes at least double towards the oldest.
                while self.runs.len() >= 2 {
                    let n = self.runs.len();
                    if self.runs[n - 2].len > 2 * self.runs[n - 1].len {
                        break;
                    }
                    let newer = self.runs.pop().expect("two runs");
                    let older = self.runs.pop().expect("two runs");
                    let start = older.start;
                    let end = newer.start + newer.len;
                    self.runs.push(Run::build(
                        start,
                        &self.mids[start..end],
                        &self.halves[start..end],
                    ));
                }
            }
            KdRebuild::Single {
                fraction,
                min_pending,
            } => {
                let limit = (min_pending as Real).max(fraction * self.built as Real);
                if (pending as Real) > limit {
                    self.compact();
                }
            }
        }
    }

    /// Calls `f` with every stored segment that may lie within `radius` of
    /// `[a, b]` (a superset of the true answers, each at most once) until `f`
    /// returns `true`; returns whether it did.
    #[inline]
    fn for_each_candidate(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        mut f: impl FnMut(&SegmentRecord) -> bool,
    ) -> bool {
        let mq = (a + b) * 0.5;
        let hq = (b - a).length() * 0.5;
        // Rounding slack: far above the error of any of the computed
        // distances, far below any distance that matters.
        let slack = 1e-9 * (1.0 + radius + hq + mq.abs().max_element());
        let q = mq.to_array();
        for run in &self.runs {
            let reach = radius + run.max_half + hq + slack;
            // Distance from the query midpoint to the run's box.
            let gap = (run.lo - mq).max(mq - run.hi).max(Vec3::ZERO);
            if gap.length_squared() > reach * reach {
                continue;
            }
            let found = run
                .tree
                .query(&q)
                .within::<SquaredEuclidean<Real>>(reach * reach)
                .unsorted()
                .iter()
                .any(|hit| f(&self.segs[run.start + hit.item as usize]));
            if found {
                return true;
            }
        }
        // Pending segments: the same midpoint bound, then the caller's test.
        let reach = radius + self.pending_max_half + hq + slack;
        let reach_sq = reach * reach;
        let pending = &self.mids[self.built..];
        pending.iter().enumerate().any(|(i, m)| {
            (Vec3::from_array(*m) - mq).length_squared() <= reach_sq
                && f(&self.segs[self.built + i])
        })
    }
}

impl Default for KdIndex {
    fn default() -> Self {
        Self::new()
    }
}

impl Clone for KdIndex {
    /// Rebuilds the same runs (kiddo's trees are not `Clone`).
    fn clone(&self) -> Self {
        let runs = self
            .runs
            .iter()
            .map(|r| {
                let range = r.start..r.start + r.len;
                Run::build(r.start, &self.mids[range.clone()], &self.halves[range])
            })
            .collect();
        Self {
            policy: self.policy,
            segs: self.segs.clone(),
            mids: self.mids.clone(),
            halves: self.halves.clone(),
            runs,
            built: self.built,
            pending_max_half: self.pending_max_half,
        }
    }
}

impl std::fmt::Debug for KdIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdIndex")
            .field("policy", &self.policy)
            .field("len", &self.segs.len())
            .field("runs", &self.runs.iter().map(|r| r.len).collect::<Vec<_>>())
            .field("pending", &self.pending_len())
            .finish()
    }
}

impl SegmentIndex for KdIndex {
    fn insert(&mut self, seg: SegmentRecord) {
        assert!(
            self.segs.len() < u32::MAX as usize,
            "fewer than 2^32 segments"
        );
        self.mids.push(((seg.a + seg.b) * 0.5).to_array());
        let half = (seg.b - seg.a).length() * 0.5;
        self.halves.push(half);
        self.pending_max_half = self.pending_max_half.max(half);
        self.segs.push(seg);
        self.maybe_rebuild();
    }

    fn any_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
    ) -> bool {
        let r_sq = radius * radius;
        // Distances are ≥ 0: nothing is strictly closer than 0 (or NaN).
        if r_sq.is_nan() || r_sq <= 0.0 {
            return false;
        }
        self.for_each_candidate(a, b, radius.abs(), |s| {
            s.distance_sq_to(a, b) < r_sq && keep(s)
        })
    }

    fn all_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
        out: &mut Vec<(SegmentRecord, Real)>,
    ) {
        let r_sq = radius * radius;
        if r_sq.is_nan() || r_sq <= 0.0 {
            return;
        }
        self.for_each_candidate(a, b, radius.abs(), |s| {
            let d = s.distance_sq_to(a, b);
            if d < r_sq && keep(s) {
                out.push((*s, d));
            }
            false
        });
    }

    fn len(&self) -> usize {
        self.segs.len()
    }

    fn clear(&mut self) {
        self.segs.clear();
        self.mids.clear();
        self.halves.clear();
        self.runs.clear();
        self.built = 0;
        self.pending_max_half = 0.0;
    }
}
