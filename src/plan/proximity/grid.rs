//! A uniform hash grid over segment bounding boxes.

use super::{SegmentIndex, SegmentRecord};
use crate::{Real, Vec3};
use rustc_hash::FxHashMap;

/// Uniform grid: each segment is listed in every cell its bounding box
/// touches; a query visits the cells of its own box grown by the radius.
/// With cells about the query radius wide, a query touches a handful of
/// cells and never more candidates than lie in that neighbourhood.
///
/// Cells live in a hash map, or, for an index made with
/// [`GridIndex::with_bounds`], in a dense table over that box (no hashing
/// on the hot path; cells outside the box still go to the map). Which
/// cells hold which segments, and so every answer, is the same either way.
#[derive(Debug, Clone)]
pub struct GridIndex {
    cell: Real,
    inv_cell: Real,
    cells: FxHashMap<[i32; 3], Vec<u32>>,
    dense: Option<Dense>,
    segs: Vec<SegmentRecord>,
}

/// The dense table of [`GridIndex::with_bounds`]: per cell of the box a
/// slot into `lists` ([`EMPTY`]: none yet).
#[derive(Debug, Clone)]
struct Dense {
    lo: [i32; 3],
    dims: [usize; 3],
    slots: Vec<u32>,
    lists: Vec<Vec<u32>>,
}

const EMPTY: u32 = u32::MAX;

/// Largest dense table (cells) [`GridIndex::with_bounds`] allocates, 64 MiB
/// of slots; a larger box keeps the hash map.
const MAX_DENSE_CELLS: usize = 1 << 24;

impl Dense {
    #[inline]
    fn slot(&self, key: [i32; 3]) -> Option<usize> {
        let mut at = 0usize;
        let mut stride = 1usize;
        for ((&k, &lo), &n) in key.iter().zip(&self.lo).zip(&self.dims) {
            let d = k.wrapping_sub(lo);
            if d < 0 || d as usize >= n {
                return None;
            }
            at += d as usize * stride;
            stride *= n;
        }
        Some(at)
    }
}

impl GridIndex {
    /// An empty index with cubic cells of edge `cell` (> 0; about the usual
    /// query radius is best).
    ///
    /// # Panics
    /// If `cell` is not positive and finite (a broken caller invariant).
    pub fn new(cell: Real) -> Self {
        assert!(cell.is_finite() && cell > 0.0, "cell size must be positive");
        Self {
            cell,
            inv_cell: 1.0 / cell,
            cells: FxHashMap::default(),
            dense: None,
            segs: Vec::new(),
        }
    }

    /// An empty index like [`GridIndex::new`] whose cells over the box
    /// `[lo, hi]` (where the segments are expected) sit in a dense table;
    /// without one when the box is not finite or would need more than
    /// 2²⁴ cells (64 MiB of slots).
    pub fn with_bounds(cell: Real, lo: Vec3, hi: Vec3) -> Self {
        let mut index = Self::new(cell);
        let (klo, khi) = (index.key(lo), index.key(hi));
        let dims: Option<Vec<usize>> = (0..3)
            .map(|a| {
                let n = i64::from(khi[a]) - i64::from(klo[a]) + 1;
                (lo.is_finite() && hi.is_finite() && n > 0).then_some(n as usize)
            })
            .collect();
        if let Some(d) = dims {
            let total = d.iter().try_fold(1usize, |acc, &n| acc.checked_mul(n));
            if let Some(total) = total.filter(|&t| t <= MAX_DENSE_CELLS) {
                index.dense = Some(Dense {
                    lo: klo,
                    dims: [d[0], d[1], d[2]],
                    slots: vec![EMPTY; total],
                    lists: Vec::new(),
                });
            }
        }
        index
    }

    /// The segments listed in cell `key`.
    #[inline]
    fn list(&self, key: [i32; 3]) -> Option<&Vec<u32>> {
        if let Some(d) = &self.dense {
            if let Some(at) = d.slot(key) {
                let slot = d.slots[at];
                return (slot != EMPTY).then(|| &d.lists[slot as usize]);
            }
        }
        self.cells.get(&key)
    }

    /// The list of cell `key`, created empty if need be.
    #[inline]
    fn list_mut(&mut self, key: [i32; 3]) -> &mut Vec<u32> {
        if let Some(d) = &mut self.dense {
            if let Some(at) = d.slot(key) {
                if d.slots[at] == EMPTY {
                    d.slots[at] = d.lists.len() as u32;
                    d.lists.push(Vec::new());
                }
                return &mut d.lists[d.slots[at] as usize];
            }
        }
        self.cells.entry(key).or_default()
    }

    /// Edge length of a cell.
    pub fn cell_size(&self) -> Real {
        self.cell
    }

    #[inline]
    fn key(&self, p: Vec3) -> [i32; 3] {
        let q = (p * self.inv_cell).floor();
        // Saturating float-to-int casts keep absurd coordinates in range;
        // such points only share a far-away cell.
        [q.x as i32, q.y as i32, q.z as i32]
    }

    /// Calls `f` with every cell within `grow` of segment `[a, b]`. Long
    /// segments are covered piece by piece (pieces no longer than a cell), so
    /// a long diagonal chord touches O(length / cell) cells, not its whole
    /// bounding box. A cell may be visited more than once.
    #[inline]
    fn for_each_cell(
        &self,
        a: Vec3,
        b: Vec3,
        grow: Real,
        mut f: impl FnMut([i32; 3]) -> bool,
    ) -> bool {
        let len = (b - a).length();
        let pieces = if len.is_finite() {
            ((len * self.inv_cell).ceil() as usize).clamp(1, 1 << 20)
        } else {
            1
        };
        for k in 0..pieces {
            let p = a.lerp(b, k as Real / pieces as Real);
            let q = a.lerp(b, (k + 1) as Real / pieces as Real);
            let lo = self.key(p.min(q) - grow);
            let hi = self.key(p.max(q) + grow);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        if f([x, y, z]) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }

    /// Like [`SegmentIndex::all_within`], but gives the segments' insertion
    /// indices (each once), for callers that deduplicate across queries.
    pub fn all_within_ids(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
        out: &mut Vec<u32>,
    ) {
        let r_sq = radius * radius;
        let start = out.len();
        // The filter first: it is cheaper than the exact distance.
        self.for_each_candidate(a, b, radius, |i, s| {
            if keep(s) && s.distance_sq_to(a, b) < r_sq {
                out.push(i);
            }
            false
        });
        out[start..].sort_unstable();
        let mut w = start;
        for r in start..out.len() {
            if w == start || out[w - 1] != out[r] {
                out[w] = out[r];
                w += 1;
            }
        }
        out.truncate(w);
    }

    /// The segment inserted `index`-th (see [`GridIndex::all_within_ids`]).
    pub fn segment(&self, index: u32) -> &SegmentRecord {
        &self.segs[index as usize]
    }

    #[inline]
    fn for_each_candidate(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        mut f: impl FnMut(u32, &SegmentRecord) -> bool,
    ) -> bool {
        // A segment whose box is `radius` or more from the query's box is
        // that far from the query: skip it before the exact distance (most
        // of a cell's segments are, and a segment is met once per cell).
        let (lo, hi) = (a.min(b), a.max(b));
        let r_sq = radius * radius;
        self.for_each_cell(a, b, radius, |key| {
            self.list(key).is_some_and(|list| {
                list.iter().any(|&i| {
                    let s = &self.segs[i as usize];
                    let gap = (lo - s.a.max(s.b)).max(s.a.min(s.b) - hi).max(Vec3::ZERO);
                    gap.length_squared() < r_sq && f(i, s)
                })
            })
        })
    }
}

impl SegmentIndex for GridIndex {
    fn insert(&mut self, seg: SegmentRecord) {
        let id = u32::try_from(self.segs.len()).expect("fewer than 2^32 segments");
        let mut keys = Vec::new();
        self.for_each_cell(seg.a, seg.b, 0.0, |key| {
            keys.push(key);
            false
        });
        for key in keys {
            let list = self.list_mut(key);
            if list.last() != Some(&id) {
                list.push(id);
            }
        }
        self.segs.push(seg);
    }

    fn any_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
    ) -> bool {
        let r_sq = radius * radius;
        // The filter first: it is cheaper than the exact distance.
        self.for_each_candidate(a, b, radius, |_, s| {
            keep(s) && s.distance_sq_to(a, b) < r_sq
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
        // A segment spanning several cells is met once per cell: keep ids.
        let mut hits: Vec<(u32, Real)> = Vec::new();
        self.for_each_candidate(a, b, radius, |i, s| {
            if keep(s) {
                let d = s.distance_sq_to(a, b);
                if d < r_sq {
                    hits.push((i, d));
                }
            }
            false
        });
        hits.sort_unstable_by_key(|h| h.0);
        hits.dedup_by_key(|h| h.0);
        out.extend(hits.into_iter().map(|(i, d)| (self.segs[i as usize], d)));
    }

    fn len(&self) -> usize {
        self.segs.len()
    }

    fn clear(&mut self) {
        self.cells.clear();
        if let Some(d) = &mut self.dense {
            d.slots.fill(EMPTY);
            d.lists.clear();
        }
        self.segs.clear();
    }
}
