//! Volumetric coverage: the union of the road tubes estimated on a
//! certified, refined lattice (module docs of [`super`], "Tubes", "Volume
//! estimator and its error bound").

use super::{CandidateIndex, MetricsError, Seg, MAX_COVERAGE_CELLS, MAX_COVERAGE_REFINE};
use crate::field::OrientationField;
use crate::solid::{Fill, SmoothSolid, SMOOTH_SUBDIVISION};
use crate::{Real, Vec3};
use rayon::prelude::*;
use rustc_hash::FxHashSet;

/// Lattice cells per block edge.
const BLOCK: usize = 32;
/// Cells per block.
const BLOCK_CELLS: usize = BLOCK * BLOCK * BLOCK;

/// Volumes counted by the coverage estimator, in units of the deepest
/// sub-cells (`(c / 2^refine)³`).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub(super) struct CoverageCounts {
    /// Covered, in the solid.
    pub(super) union_solid: u64,
    /// Sampled (undecided by the certificates), in the solid.
    pub(super) uncertain_solid: u64,
    /// Covered, anywhere.
    pub(super) union_total: u64,
    /// Sampled, anywhere.
    pub(super) uncertain_total: u64,
    /// Covered, in the smooth solid, in units of a deepest sub-cell over
    /// `k²` (`k` raster cells per element edge):
    /// a lattice cell's volume is split by the exact share of its area that
    /// the raster fills ([`mixed_weight`]).
    pub(super) union_smooth: u64,
    /// Sampled, in the smooth solid, in the same units.
    pub(super) uncertain_smooth: u64,
}

impl std::ops::Add for CoverageCounts {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            union_solid: self.union_solid + o.union_solid,
            uncertain_solid: self.uncertain_solid + o.uncertain_solid,
            union_total: self.union_total + o.union_total,
            uncertain_total: self.uncertain_total + o.uncertain_total,
            union_smooth: self.union_smooth + o.union_smooth,
            uncertain_smooth: self.uncertain_smooth + o.uncertain_smooth,
        }
    }
}

/// The coverage estimator (see the module docs).
pub(super) struct Coverage<'a> {
    pub(super) field: &'a OrientationField,
    /// The smooth solid of `field`'s densities.
    pub(super) smooth: &'a SmoothSolid,
    pub(super) segs: &'a [Seg],
    pub(super) index: &'a CandidateIndex,
    /// Tube radius.
    pub(super) r: Real,
    /// Lattice spacing.
    pub(super) cell: Real,
    /// Cells per element edge.
    pub(super) n_per_element: i64,
    /// Refinement depth of uncertain cells.
    pub(super) refine: u32,
}

impl Coverage<'_> {
    /// Counts the covered and sampled cells of the whole lattice.
    pub(super) fn run(&self) -> Result<CoverageCounts, MetricsError> {
        let h = self.cell * 3f64.sqrt() / 2.0;
        let reach = self.r + h;
        let block_len = self.cell * BLOCK as Real;
        // Blocks near any segment: walk every segment in pieces no longer
        // than the index spacing and mark the blocks their padded boxes
        // touch.
        let mut blocks: FxHashSet<[i64; 3]> = FxHashSet::default();
        let part = 2.0 * self.r;
        for s in self.segs {
            let k = (s.len / part).ceil().max(1.0);
            for j in 0..k as usize {
                let p0 = s.a + s.ab * (j as Real / k);
                let p1 = s.a + s.ab * ((j + 1) as Real / k);
                let lo = ((p0.min(p1) - reach) / block_len).floor();
                let hi = ((p0.max(p1) + reach) / block_len).floor();
                for z in lo.z as i64..=hi.z as i64 {
                    for y in lo.y as i64..=hi.y as i64 {
                        for x in lo.x as i64..=hi.x as i64 {
                            blocks.insert([x, y, z]);
                        }
                    }
                }
                let cells = (blocks.len() as u64).saturating_mul(BLOCK_CELLS as u64);
                if cells > MAX_COVERAGE_CELLS {
                    return Err(MetricsError::TooManySamples {
                        what: "coverage lattice cells",
                        count: cells,
                        max: MAX_COVERAGE_CELLS,
                    });
                }
            }
        }
        let mut blocks: Vec<[i64; 3]> = blocks.into_iter().collect();
        blocks.sort_unstable();
        Ok(blocks
            .par_iter()
            .map_init(Scratch::new, |scratch, &key| self.block(key, h, scratch))
            .reduce(CoverageCounts::default, |a, b| a + b))
    }

    /// Samples one block of `BLOCK³` cells starting at lattice index
    /// `key · BLOCK`.
    fn block(&self, key: [i64; 3], h: Real, scratch: &mut Scratch) -> CoverageCounts {
        let c = self.cell;
        let r = self.r;
        let reach = r + h;
        let b = BLOCK as i64;
        let base = [key[0] * b, key[1] * b, key[2] * b];
        let centre = Vec3::new(
            (base[0] as Real + BLOCK as Real / 2.0) * c,
            (base[1] as Real + BLOCK as Real / 2.0) * c,
            (base[2] as Real + BLOCK as Real / 2.0) * c,
        );
        let half_diag = BLOCK as Real * c * 3f64.sqrt() / 2.0;
        let Scratch {
            cands,
            f,
            capsule,
            near_end,
            state,
            pairs,
            offsets,
            cursor,
            pieces,
            levels,
        } = scratch;
        cands.clear();
        self.index
            .candidates(centre, half_diag + reach, |j| cands.push(j));
        if cands.is_empty() {
            return CoverageCounts::default();
        }
        cands.sort_unstable();
        cands.dedup();
        f.fill(Real::INFINITY);
        capsule.fill(Real::INFINITY);
        near_end.fill(false);
        let mut any = false;
        // Pass 1, at cell centres: `F` for the certificates, the distance to
        // the nearest segment, and the cells near path ends.
        for &j in cands.iter() {
            let s = &self.segs[j];
            if let Some(range) = cell_range(s.a.min(s.b) - reach, s.a.max(s.b) + reach, base, c) {
                any = true;
                // Outside these rows, `o > h`: the piece cannot change a
                // certificate (and the skipped distances exceed `r + h`).
                scan(range, base, c, cylinder_rows(s, reach, h), |i, p| {
                    let (o, dist_sq) = cylinder(s, p, r);
                    f[i] = f[i].min(o);
                    capsule[i] = capsule[i].min(dist_sq);
                });
            }
            match s.next {
                Some(u2) => {
                    if let Some(range) = cell_range(s.b - reach, s.b + reach, base, c) {
                        let u1 = s.ab / s.len;
                        scan(range, base, c, joint_rows(s, u2, reach, h), |i, p| {
                            f[i] = f[i].min(joint(s, u1, u2, p, r));
                        });
                    }
                }
                None => mark_near(s.b, reach, base, c, near_end),
            }
            if s.start {
                mark_near(s.a, reach, base, c, near_end);
            }
        }
        if !any {
            return CoverageCounts::default();
        }
        // Classify: certainly out, certainly in (deep in one piece, or deep
        // in a capsule away from path ends; see the module docs), or
        // uncertain, to be sampled at a jittered point.
        let deep_sq = if r > h { (r - h) * (r - h) } else { -1.0 };
        let mut n_uncertain = 0usize;
        for z in 0..BLOCK {
            for y in 0..BLOCK {
                let row = (z * BLOCK + y) * BLOCK;
                for x in 0..BLOCK {
                    let i = row + x;
                    let v = f[i];
                    state[i] = if v > h {
                        CellState::Out
                    } else if v < -h || (capsule[i] < deep_sq && !near_end[i]) {
                        CellState::In
                    } else {
                        n_uncertain += 1;
                        CellState::Uncertain
                    };
                }
            }
        }
        // Pass 2: the pieces that matter for each uncertain cell (see
        // `Refiner`), gathered as (cell, piece) pairs and then bucketed by
        // cell. Sample points and sub-cells lie within `h` of their
        // centres, so the rows of pass 1 contain every piece that can
        // matter.
        pairs.clear();
        if n_uncertain > 0 {
            let refining = self.refine > 0;
            let r_sq = r * r;
            for &j in cands.iter() {
                let s = &self.segs[j];
                let id = (j as u32) << 2;
                if let Some(range) = cell_range(s.a.min(s.b) - reach, s.a.max(s.b) + reach, base, c)
                {
                    scan(range, base, c, cylinder_rows(s, reach, h), |i, p| {
                        if state[i] == CellState::Uncertain {
                            let (o, dist_sq) = cylinder(s, p, r);
                            if o <= h || (refining && dist_sq < r_sq) {
                                pairs.push((i as u32, id | PIECE_CYLINDER));
                            }
                        }
                    });
                }
                match s.next {
                    Some(u2) => {
                        if let Some(range) = cell_range(s.b - reach, s.b + reach, base, c) {
                            scan(range, base, c, joint_rows(s, u2, reach, h), |i, p| {
                                if state[i] == CellState::Uncertain && joint(s, s.u, u2, p, r) <= h
                                {
                                    pairs.push((i as u32, id | PIECE_JOINT));
                                }
                            });
                        }
                    }
                    None if refining => {
                        near_pairs(s.b, reach, base, c, state, id | PIECE_END_B, pairs);
                    }
                    None => {}
                }
                if s.start && refining {
                    near_pairs(s.a, reach, base, c, state, id | PIECE_END_A, pairs);
                }
            }
            // Bucket by cell (counting sort; the order within a cell does
            // not matter, every use is a minimum or an `any`).
            offsets.fill(0);
            for &(i, _) in pairs.iter() {
                offsets[i as usize + 1] += 1;
            }
            for i in 0..BLOCK_CELLS {
                offsets[i + 1] += offsets[i];
            }
            pieces.clear();
            pieces.resize(pairs.len(), 0);
            cursor.copy_from_slice(&offsets[..BLOCK_CELLS]);
            for &(i, piece) in pairs.iter() {
                let k = &mut cursor[i as usize];
                pieces[*k as usize] = piece;
                *k += 1;
            }
        }
        let refiner = Refiner {
            segs: self.segs,
            r,
            h,
            cell: c,
            depth: self.refine,
            smooth: SmoothLookup {
                field: self.field,
                smooth: self.smooth,
                n: self.n_per_element,
            },
        };
        let whole = 1u64 << (3 * self.refine);
        let n = self.n_per_element;
        let elem = |a: usize, i: usize| (base[a] + i as i64).div_euclid(n) as isize;
        let mut out = CoverageCounts::default();
        for z in 0..BLOCK {
            let ez = elem(2, z);
            for y in 0..BLOCK {
                let ey = elem(1, y);
                let row = (z * BLOCK + y) * BLOCK;
                for x in 0..BLOCK {
                    let i = row + x;
                    if state[i] == CellState::Out {
                        continue;
                    }
                    let g = [base[0] + x as i64, base[1] + y as i64, base[2] + z as i64];
                    let ex = elem(0, x);
                    // A lattice cell and its sub-cells lie in one element.
                    let fill = refiner.smooth.fill_at([ex, ey, ez]);
                    let tally = match state[i] {
                        CellState::In => Tally {
                            covered: whole,
                            uncertain: 0,
                            covered_smooth: whole * refiner.smooth.weight(fill, 0, g),
                            uncertain_smooth: 0,
                        },
                        _ => {
                            let list = &pieces[offsets[i] as usize..offsets[i + 1] as usize];
                            refiner.cell(g, fill, list, levels)
                        }
                    };
                    let solid = self.field.is_solid_at(ex, ey, ez);
                    out.union_total += tally.covered;
                    out.uncertain_total += tally.uncertain;
                    if solid {
                        out.union_solid += tally.covered;
                        out.uncertain_solid += tally.uncertain;
                    }
                    match fill {
                        Some(Fill::Mixed(_)) => {
                            out.union_smooth += tally.covered_smooth;
                            out.uncertain_smooth += tally.uncertain_smooth;
                        }
                        // A whole element: the cell's share is all or none.
                        Some(Fill::Full) => {
                            let k2 = (SMOOTH_SUBDIVISION * SMOOTH_SUBDIVISION) as u64;
                            out.union_smooth += tally.covered * k2;
                            out.uncertain_smooth += tally.uncertain * k2;
                        }
                        None | Some(Fill::Empty) => {}
                    }
                }
            }
        }
        out
    }
}

/// Where the smooth solid lies, for the coverage estimator's (sub-)cells.
#[derive(Clone, Copy)]
struct SmoothLookup<'a> {
    field: &'a OrientationField,
    smooth: &'a SmoothSolid,
    /// Lattice cells per element edge.
    n: i64,
}

impl SmoothLookup<'_> {
    /// The fill of element `e`, or `None` outside the grid.
    #[inline]
    fn fill_at(&self, e: [isize; 3]) -> Option<Fill> {
        self.field
            .grid()
            .element_index_checked(e[0], e[1], e[2])
            .map(|i| self.smooth.fill(i))
    }

    /// [`mixed_weight`] of the level-`level` sub-cell `g`, in an
    /// element of `fill` (its [`Self::fill_at`]).
    #[inline(always)]
    fn weight(&self, fill: Option<Fill>, level: u32, g: [i64; 3]) -> u64 {
        match fill {
            Some(Fill::Full) => (SMOOTH_SUBDIVISION * SMOOTH_SUBDIVISION) as u64,
            None | Some(Fill::Empty) => 0,
            Some(f) => mixed_weight(f, [g[0], g[1]], self.n << level),
        }
    }

    /// Whether local point `q`, in an element of `fill`, lies in the smooth
    /// solid.
    #[inline(always)]
    fn contains(&self, fill: Option<Fill>, q: Vec3) -> bool {
        match fill {
            None | Some(Fill::Empty) => false,
            Some(Fill::Full) => true,
            Some(fill) => {
                let e = self.field.grid().element_size();
                let k = SMOOTH_SUBDIVISION as Real;
                let cell = |v: Real| {
                    let u = v / e;
                    (((u - u.floor()) * k) as usize).min(SMOOTH_SUBDIVISION - 1)
                };
                fill.cell(cell(q.x), cell(q.y))
            }
        }
    }

    /// A sampled leaf's covered and uncertain volume in the smooth solid,
    /// in units of a leaf over k²: the sample counts when it lies in the
    /// solid (an unbiased estimate of the share), and the leaf is
    /// uncertain for the bound whenever the solid touches it at all.
    #[inline]
    fn sampled(
        &self,
        fill: Option<Fill>,
        level: u32,
        g: [i64; 3],
        q: Vec3,
        covered: bool,
    ) -> (u64, u64) {
        let k2 = (SMOOTH_SUBDIVISION * SMOOTH_SUBDIVISION) as u64;
        let inside = covered && self.contains(fill, q);
        let touched = self.weight(fill, level, g) > 0;
        (u64::from(inside) * k2, u64::from(touched) * k2)
    }
}

/// The share of the lattice cell of in-plane index `g` (`n` cells per
/// element edge) that the solid part `fill` of its element covers, exactly,
/// in units of `1/k²` of the cell (`k` raster cells per edge): the overlap
/// of the cell's square with each solid raster cell, measured in units of
/// `e/(n·k)` per axis, in which the lattice cell is `k` wide.
/// Called for mixed elements only (out of line: the boundary is a small
/// part of the lattice); full ones weigh `k²`, empty ones 0.
#[inline(never)]
fn mixed_weight(fill: Fill, g: [i64; 2], n: i64) -> u64 {
    let k = SMOOTH_SUBDIVISION as i64;
    // In units of 1/(n·k): the lattice cell spans [m·k, (m+1)·k], raster
    // cell a spans [a·n, (a+1)·n].
    let overlap = |m: i64, a: i64| ((m + 1) * k).min((a + 1) * n) - (m * k).max(a * n);
    let (mx, my) = (g[0].rem_euclid(n), g[1].rem_euclid(n));
    // Only the raster cells the lattice cell overlaps.
    let span = |m: i64| (m * k / n, ((m + 1) * k + n - 1) / n);
    let ((a0, a1), (b0, b1)) = (span(mx), span(my));
    let mut sum = 0i64;
    for b in b0..b1 {
        let oy = overlap(my, b);
        if oy <= 0 {
            continue;
        }
        for a in a0..a1 {
            let ox = overlap(mx, a);
            if ox > 0 && fill.cell(a as usize, b as usize) {
                sum += ox * oy;
            }
        }
    }
    sum as u64
}

/// Piece kinds, in the low two bits of a piece id (the segment index in
/// the others): the cylinder of a segment, the joint at its end `b`, and
/// its end points `a` and `b` when they are path ends.
const PIECE_CYLINDER: u32 = 0;
/// See [`PIECE_CYLINDER`].
const PIECE_JOINT: u32 = 1;
/// See [`PIECE_CYLINDER`].
const PIECE_END_A: u32 = 2;
/// See [`PIECE_CYLINDER`].
const PIECE_END_B: u32 = 3;

/// Covered and uncertain volume of one lattice cell, in units of the
/// deepest sub-cells.
#[derive(Debug, Default, Clone, Copy)]
struct Tally {
    covered: u64,
    uncertain: u64,
    /// Covered in the smooth solid, in units of a deepest sub-cell over k².
    covered_smooth: u64,
    /// Sampled and touching the smooth solid, in the same units.
    uncertain_smooth: u64,
}

impl Tally {
    /// `unit` deepest sub-cells certainly covered, in a (sub-)cell whose
    /// share in the smooth solid is `weight` (over k²; `None` outside a
    /// mixed element, whose share the caller applies to the whole tally).
    #[inline]
    fn add_covered(&mut self, unit: u64, weight: Option<u64>) {
        self.covered += unit;
        if let Some(w) = weight {
            self.covered_smooth += unit * w;
        }
    }
}

/// Decides an uncertain lattice cell by adaptive refinement.
///
/// A node (the cell, or a sub-cell at level `k`, edge `c/2ᵏ`, half-diagonal
/// `h_k = h/2ᵏ`) comes with the list of pieces that can matter for it:
/// every cylinder and joint with `o ≤ h_k` at its centre, every path end
/// within `r + h_k` of its centre, and the cylinders whose segment is
/// within `r` of its centre. Each `o` is 1-Lipschitz (a maximum of
/// distances to convex sets and of signed distances to planes), and a
/// child's centre is `h_{k+1} = h_k/2` from its parent's, so a piece that
/// fails these tests at a node fails them at every descendant: the lists
/// only shrink going down and every certificate below sees all the pieces
/// it needs (the capsule test may see fewer segments, which only weakens
/// it). A node still uncertain at the last level is sampled at a jittered
/// point, hashed from its index on the finest lattice.
struct Refiner<'a> {
    segs: &'a [Seg],
    r: Real,
    /// Half-diagonal of a lattice cell.
    h: Real,
    /// Lattice spacing.
    cell: Real,
    depth: u32,
    smooth: SmoothLookup<'a>,
}

impl Refiner<'_> {
    /// The tally of the uncertain lattice cell `g` whose pieces are `list`,
    /// using `levels` (one buffer per level) for the sub-cells' lists.
    fn cell(
        &self,
        g: [i64; 3],
        fill: Option<Fill>,
        list: &[u32],
        levels: &mut [Vec<u32>],
    ) -> Tally {
        let mut t = Tally::default();
        if self.depth == 0 {
            let q = jittered(g, self.cell);
            t.uncertain = 1;
            let covered = list.iter().any(|&piece| self.o(piece, q) <= 0.0);
            t.covered = covered as u64;
            (t.covered_smooth, t.uncertain_smooth) = self.smooth.sampled(fill, 0, g, q, covered);
        } else {
            self.children(g, fill, 0, list, levels, &mut t);
        }
        t
    }

    /// `o` of a cylinder or joint piece at `p` (+∞ for path ends).
    #[inline]
    fn o(&self, piece: u32, p: Vec3) -> Real {
        let s = &self.segs[(piece >> 2) as usize];
        match (piece & 3, s.next) {
            (PIECE_CYLINDER, _) => cylinder(s, p, self.r).0,
            (PIECE_JOINT, Some(u2)) => joint(s, s.u, u2, p, self.r),
            _ => Real::INFINITY,
        }
    }

    /// Certifies the 8 children of node `g` at level `k` (lattice index at
    /// that level), refining or sampling the uncertain ones, into `t`.
    fn children(
        &self,
        g: [i64; 3],
        fill: Option<Fill>,
        k: u32,
        list: &[u32],
        levels: &mut [Vec<u32>],
        t: &mut Tally,
    ) {
        let mixed = matches!(fill, Some(Fill::Mixed(_)));
        let level = k + 1;
        let scale = (1u64 << level) as Real;
        let ck = self.cell / scale;
        let hk = self.h / scale;
        let leaf = level == self.depth;
        let r = self.r;
        let r_sq = r * r;
        let deep_sq = if r > hk { (r - hk) * (r - hk) } else { -1.0 };
        let near_sq = (r + hk) * (r + hk);
        let unit = 1u64 << (3 * (self.depth - level));
        let Some((buf, rest)) = levels.split_first_mut() else {
            return;
        };
        'child: for child in 0..8i64 {
            let gc = [
                2 * g[0] + (child & 1),
                2 * g[1] + ((child >> 1) & 1),
                2 * g[2] + (child >> 2),
            ];
            let p = Vec3::new(
                (gc[0] as Real + 0.5) * ck,
                (gc[1] as Real + 0.5) * ck,
                (gc[2] as Real + 0.5) * ck,
            );
            buf.clear();
            let mut f = Real::INFINITY;
            let mut capsule = Real::INFINITY;
            let mut near_end = false;
            for &piece in list {
                let s = &self.segs[(piece >> 2) as usize];
                match (piece & 3, s.next) {
                    (PIECE_CYLINDER, _) => {
                        let (o, dist_sq) = cylinder(s, p, r);
                        if o < -hk {
                            // Deep in this piece: certainly in.
                            t.add_covered(unit, mixed.then(|| self.smooth.weight(fill, level, gc)));
                            continue 'child;
                        }
                        f = f.min(o);
                        capsule = capsule.min(dist_sq);
                        if o <= hk || (!leaf && dist_sq < r_sq) {
                            buf.push(piece);
                        }
                    }
                    (PIECE_JOINT, Some(u2)) => {
                        let o = joint(s, s.u, u2, p, r);
                        if o < -hk {
                            t.add_covered(unit, mixed.then(|| self.smooth.weight(fill, level, gc)));
                            continue 'child;
                        }
                        f = f.min(o);
                        if o <= hk {
                            buf.push(piece);
                        }
                    }
                    (kind, _) => {
                        let e = if kind == PIECE_END_A { s.a } else { s.b };
                        if (p - e).length_squared() <= near_sq {
                            near_end = true;
                            if !leaf {
                                buf.push(piece);
                            }
                        }
                    }
                }
            }
            if f > hk {
                continue;
            }
            if capsule < deep_sq && !near_end {
                t.add_covered(unit, mixed.then(|| self.smooth.weight(fill, level, gc)));
                continue;
            }
            if leaf {
                let q = jittered(gc, ck);
                t.uncertain += 1;
                let covered = buf.iter().any(|&piece| self.o(piece, q) <= 0.0);
                t.covered += covered as u64;
                if mixed {
                    let (c, u) = self.smooth.sampled(fill, level, gc, q, covered);
                    t.covered_smooth += c;
                    t.uncertain_smooth += u;
                }
            } else {
                self.children(gc, fill, level, buf, rest, t);
            }
        }
    }
}

/// Pushes `(cell, piece)` for every uncertain cell of the block at `base`
/// whose centre lies within `reach` of `v`.
fn near_pairs(
    v: Vec3,
    reach: Real,
    base: [i64; 3],
    c: Real,
    state: &[CellState],
    piece: u32,
    pairs: &mut Vec<(u32, u32)>,
) {
    if let Some(range) = cell_range(v - reach, v + reach, base, c) {
        scan(range, base, c, ball_rows(v, reach), |i, p| {
            if state[i] == CellState::Uncertain && (p - v).length_squared() <= reach * reach {
                pairs.push((i as u32, piece));
            }
        });
    }
}

/// `o` of the cylinder of `s` at `p`, and the squared distance from `p` to
/// the segment (both valid everywhere).
#[inline(always)]
fn cylinder(s: &Seg, p: Vec3, r: Real) -> (Real, Real) {
    let d = p - s.a;
    let t = d.dot(s.ab) * s.inv_len_sq;
    let beyond = (-t * s.len).max((t - 1.0) * s.len);
    let e = d - s.ab * t.clamp(0.0, 1.0);
    let dist_sq = e.length_squared();
    ((dist_sq.sqrt() - r).max(beyond), dist_sq)
}

/// `o` of the joint at the end `b` of `s` (incoming direction `u1`),
/// turning to direction `u2`, at `p`.
#[inline(always)]
fn joint(s: &Seg, u1: Vec3, u2: Vec3, p: Vec3, r: Real) -> Real {
    let d = p - s.b;
    (d.length() - r).max(-d.dot(u1)).max(d.dot(u2))
}

/// What the certificates say about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CellState {
    /// Wholly outside the tubes.
    Out,
    /// Wholly inside the tubes.
    In,
    /// Possibly cut by the tubes' surface.
    Uncertain,
}

/// The sample point of lattice cell `g`: a fixed pseudo-random position
/// inside the cell (a hash of its lattice index).
#[inline]
fn jittered(g: [i64; 3], c: Real) -> Vec3 {
    fn mix(mut z: u64) -> u64 {
        // splitmix64's finaliser.
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    let mut h = mix(g[0] as u64 ^ 0x9e37_79b9_7f4a_7c15);
    h = mix(h ^ g[1] as u64);
    h = mix(h ^ g[2] as u64);
    let unit = |k: u64| (mix(h.wrapping_add(k)) >> 11) as Real / (1u64 << 53) as Real;
    Vec3::new(
        (g[0] as Real + unit(1)) * c,
        (g[1] as Real + unit(2)) * c,
        (g[2] as Real + unit(3)) * c,
    )
}

/// Per-thread buffers of the coverage estimator.
struct Scratch {
    /// Candidate segments of the block.
    cands: Vec<usize>,
    /// `F` per cell.
    f: Vec<Real>,
    /// Squared distance to the nearest segment per cell (capsule test).
    capsule: Vec<Real>,
    /// Whether a cell centre is within `r + h` of a path's end point.
    near_end: Vec<bool>,
    /// Certificate per cell.
    state: Vec<CellState>,
    /// (cell, piece id) pairs of the uncertain cells.
    pairs: Vec<(u32, u32)>,
    /// Start of each cell's pieces in `pieces` (`BLOCK_CELLS + 1` entries).
    offsets: Vec<u32>,
    /// Fill positions while bucketing.
    cursor: Vec<u32>,
    /// Piece ids of the uncertain cells, bucketed by cell.
    pieces: Vec<u32>,
    /// Piece lists of the sub-cells, one per refinement level.
    levels: Vec<Vec<u32>>,
}

impl Scratch {
    fn new() -> Self {
        Self {
            cands: Vec::new(),
            f: vec![Real::INFINITY; BLOCK_CELLS],
            capsule: vec![Real::INFINITY; BLOCK_CELLS],
            near_end: vec![false; BLOCK_CELLS],
            state: vec![CellState::Out; BLOCK_CELLS],
            pairs: Vec::new(),
            offsets: vec![0; BLOCK_CELLS + 1],
            cursor: vec![0; BLOCK_CELLS],
            pieces: Vec::new(),
            levels: (0..MAX_COVERAGE_REFINE).map(|_| Vec::new()).collect(),
        }
    }
}

/// Block-relative cell index ranges (inclusive) of the lattice cells of the
/// block at lattice index `base` whose centres lie in `[lo, hi]`, or `None`.
#[inline]
fn cell_range(lo: Vec3, hi: Vec3, base: [i64; 3], c: Real) -> Option<[(usize, usize); 3]> {
    let b = BLOCK as i64;
    let mut range = [(0usize, 0usize); 3];
    for a in 0..3 {
        let first = ((lo[a] / c - 0.5).ceil() as i64).max(base[a]);
        let last = ((hi[a] / c - 0.5).floor() as i64).min(base[a] + b - 1);
        if first > last {
            return None;
        }
        range[a] = ((first - base[a]) as usize, (last - base[a]) as usize);
    }
    Some(range)
}

/// Calls `visit(cell index in block, cell centre)` for every cell in
/// `range` whose centre, on its row along x at `(y, z)`, lies in the
/// interval `rows(y, z)` (`None`: none of the row).
#[inline]
fn scan(
    range: [(usize, usize); 3],
    base: [i64; 3],
    c: Real,
    rows: impl Fn(Real, Real) -> Option<(Real, Real)>,
    mut visit: impl FnMut(usize, Vec3),
) {
    // Widening of the row intervals against rounding: the visitor checks
    // each cell exactly, so this costs time only.
    const PAD: Real = 1e-7;
    let centre = |a: usize, i: usize| (base[a] + i as i64) as Real * c + 0.5 * c;
    let (x0, x1) = (range[0].0 as Real, range[0].1 as Real);
    for z in range[2].0..=range[2].1 {
        let pz = centre(2, z);
        for y in range[1].0..=range[1].1 {
            let py = centre(1, y);
            let Some((lo, hi)) = rows(py, pz) else {
                continue;
            };
            // Block-relative indices of the first and last centre inside
            // (clamped before rounding, so the values stay small).
            let bx = base[0] as Real;
            let first = ceil_small(((lo - PAD) / c - 0.5 - bx).clamp(x0 - 1.0, x1 + 1.0)).max(x0);
            let last = floor_small(((hi + PAD) / c - 0.5 - bx).clamp(x0 - 1.0, x1 + 1.0)).min(x1);
            if first > last {
                continue;
            }
            let row = (z * BLOCK + y) * BLOCK;
            for x in first as usize..=last as usize {
                visit(row + x, Vec3::new(centre(0, x), py, pz));
            }
        }
    }
}

/// `x.floor()` for `|x|` well below 2⁶³, without a libm call.
#[inline(always)]
fn floor_small(x: Real) -> Real {
    let t = x as i64 as Real;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()` for `|x|` well below 2⁶³, without a libm call.
#[inline(always)]
fn ceil_small(x: Real) -> Real {
    -floor_small(-x)
}

/// Below this a direction component counts as zero for row clipping.
const TINY: Real = 1e-12;

/// Narrows `[lo, hi]` to the `x` with `alpha + beta·x ≤ bound`.
#[inline]
fn clip_linear(
    (lo, hi): (Real, Real),
    alpha: Real,
    beta: Real,
    bound: Real,
) -> Option<(Real, Real)> {
    if beta.abs() < TINY {
        return (alpha <= bound).then_some((lo, hi));
    }
    let x = (bound - alpha) / beta;
    let (lo, hi) = if beta > 0.0 {
        (lo, hi.min(x))
    } else {
        (lo.max(x), hi)
    };
    (lo <= hi).then_some((lo, hi))
}

/// Row intervals of the points within `reach` of the line of `s` and at
/// most `slack` beyond its flat ends: a superset of where
/// [`cylinder`] answers.
#[inline]
fn cylinder_rows(
    s: &Seg,
    reach: Real,
    slack: Real,
) -> impl Fn(Real, Real) -> Option<(Real, Real)> + '_ {
    let u = s.ab / s.len;
    move |py, pz| {
        // p(x) = (x, py, pz); w = p(0) − a.
        let w = Vec3::new(-s.a.x, py - s.a.y, pz - s.a.z);
        let wu = w.dot(u);
        // |P(w + x·ex)|² ≤ reach², P projecting out u.
        let qa = 1.0 - u.x * u.x;
        let qb = w.x - wu * u.x;
        let qc = w.length_squared() - wu * wu - reach * reach;
        let iv = if qa < TINY {
            if qc > 0.0 {
                return None;
            }
            (Real::NEG_INFINITY, Real::INFINITY)
        } else {
            let disc = qb * qb - qa * qc;
            if disc < 0.0 {
                return None;
            }
            let sq = disc.sqrt();
            ((-qb - sq) / qa, (-qb + sq) / qa)
        };
        // Axial position s(x) = wu + x·u.x within [−slack, len + slack].
        let iv = clip_linear(iv, -wu, -u.x, slack)?;
        clip_linear(iv, wu, u.x, s.len + slack)
    }
}

/// Row intervals of the points within `reach` of the end `b` of `s` and
/// at most `slack` outside the joint's two planes: a superset of where
/// [`joint`] answers.
#[inline]
fn joint_rows(
    s: &Seg,
    u2: Vec3,
    reach: Real,
    slack: Real,
) -> impl Fn(Real, Real) -> Option<(Real, Real)> + '_ {
    let u1 = s.ab / s.len;
    let ball = ball_rows(s.b, reach);
    move |py, pz| {
        let iv = ball(py, pz)?;
        // d(x) = p(x) − b = (x − b.x, py − b.y, pz − b.z).
        let (dy, dz) = (py - s.b.y, pz - s.b.z);
        let d1 = dy * u1.y + dz * u1.z - s.b.x * u1.x;
        let d2 = dy * u2.y + dz * u2.z - s.b.x * u2.x;
        // −d·u1 ≤ slack and d·u2 ≤ slack.
        let iv = clip_linear(iv, -d1, -u1.x, slack)?;
        clip_linear(iv, d2, u2.x, slack)
    }
}

/// Row intervals of the ball of radius `reach` around `v`.
#[inline]
fn ball_rows(v: Vec3, reach: Real) -> impl Fn(Real, Real) -> Option<(Real, Real)> {
    move |py, pz| {
        let rest = reach * reach - (py - v.y).powi(2) - (pz - v.z).powi(2);
        (rest >= 0.0).then(|| {
            let half = rest.sqrt();
            (v.x - half, v.x + half)
        })
    }
}

/// Marks the cells whose centres lie within `reach` of `v`.
fn mark_near(v: Vec3, reach: Real, base: [i64; 3], c: Real, near: &mut [bool]) {
    if let Some(range) = cell_range(v - reach, v + reach, base, c) {
        scan(range, base, c, ball_rows(v, reach), |i, p| {
            if (p - v).length_squared() <= reach * reach {
                near[i] = true;
            }
        });
    }
}
