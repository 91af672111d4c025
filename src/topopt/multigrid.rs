//! Geometric multigrid–preconditioned conjugate gradients on the structured
//! grid, after Amir, Aage & Lazarov (2014), "On multigrid-CG for efficient
//! topology optimization", and TopOpt_in_PETSc (Aage et al., 2015).
//!
//! * **Hierarchy**: the element grid is coarsened 2:1 in every direction; a
//!   direction with an odd count ends in a coarse cell covering one fine
//!   element (a direction of one element stays one). Coarsening stops when
//!   a level has at most [`COARSE_MAX_DOFS`] degrees of freedom or cannot
//!   shrink; that level is factorised by faer's sparse Cholesky with the
//!   nested-dissection ordering of [`super::fem`].
//! * **Prolongation** `P`: trilinear (bilinear in plane stress)
//!   interpolation of the coarse nodal values inside each coarse cell,
//!   component by component; rows of inactive fine degrees of freedom (fixed
//!   ones, and on coarse levels those with an empty row) are zero.
//! * **Galerkin operators**, element-wise and exact: the fine element `e`
//!   inside coarse cell `c` sees `P` as a local `P_e`, so
//!   `Pᵀ·K·P = Σ_c Σ_{e ∈ c} P_eᵀ·K_e·P_e` and every level keeps dense
//!   element matrices (24 × 24 or 8 × 8), assembled like the fine one.
//!   A degree of freedom whose row is empty gets an identity row.
//! * **Storage**: every level stores each row as the full node-neighbour
//!   stencil (27 nodes in 3-D, 9 in 2-D, times the components), so no
//!   column indices are kept; products run over rows in parallel (rayon).
//! * **Smoother**: damped Jacobi (`λ_max(D⁻¹·A)` estimated by a few power
//!   iterations) or Chebyshev (on Gershgorin's bound of the spectrum of
//!   `D⁻¹·A`); pre- and post-smoothing are the
//!   same self-adjoint polynomial, so the V-cycle is a symmetric positive
//!   definite preconditioner, as CG needs.
//!
//! Degrees of freedom are numbered as in [`Problem`](super::Problem):
//! `dim·node + component`, node `x + sx·(y + sy·z)`. Vectors here run over
//! **all** of them; fixed ones carry identity rows and zero values.

use super::fem::{self, Smoother, SolveError, SolveStats};
use crate::Real;
use faer::sparse::linalg::cholesky::SymbolicCholesky;
use rayon::prelude::*;

/// Coarsening stops at a level with at most this many degrees of freedom
/// (its Cholesky factor is then a few MB and factorises in milliseconds).
pub const COARSE_MAX_DOFS: usize = 6_000;

/// Damping of the Jacobi smoother, per level: `ω = JACOBI_SCALE / λ_max`
/// of `D⁻¹·A`, so `|1 − ω·λ| ≤ 1/3` on the upper half of the spectrum
/// (the part smoothing must remove) and the smoother converges (`ω·λ < 2`)
/// everywhere. A fixed ω would not do: λ_max grows from about 2.7 on a
/// fine 3-D grid to above 4 on Galerkin coarse levels (measured), where a
/// fixed 0.6 makes the V-cycle indefinite.
pub const JACOBI_SCALE: Real = 4.0 / 3.0;

/// The Chebyshev smoother targets `[b / CHEBYSHEV_RATIO, b]` of `D⁻¹·A`,
/// `b` Gershgorin's bound on its spectrum: the upper part a coarse grid
/// cannot represent (30 as in ML / MueLu's default eigenvalue ratio).
pub const CHEBYSHEV_RATIO: Real = 30.0;

/// Power iterations estimating `λ_max(D⁻¹·A)` per level for Chebyshev.
const POWER_ITERATIONS: usize = 12;

/// The element corners' offsets, in element node order (see
/// [`element`](super::element)): the square counter-clockwise, the cube by
/// the bits of the corner number.
fn corners(dim: usize) -> &'static [[usize; 3]] {
    const SQUARE: [[usize; 3]; 4] = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]];
    const CUBE: [[usize; 3]; 8] = [
        [0, 0, 0],
        [1, 0, 0],
        [0, 1, 0],
        [1, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [0, 1, 1],
        [1, 1, 1],
    ];
    if dim == 2 {
        &SQUARE
    } else {
        &CUBE
    }
}

/// A structured grid of one level: element counts and node counts per
/// direction (both 1 along z in 2-D).
#[derive(Debug, Clone, Copy)]
struct Mesh {
    dim: usize,
    elems: [usize; 3],
    nodes: [usize; 3],
}

impl Mesh {
    fn new(dim: usize, elems: [usize; 3]) -> Self {
        let nodes = if dim == 2 {
            [elems[0] + 1, elems[1] + 1, 1]
        } else {
            [elems[0] + 1, elems[1] + 1, elems[2] + 1]
        };
        Self { dim, elems, nodes }
    }
    fn node_count(&self) -> usize {
        self.nodes[0] * self.nodes[1] * self.nodes[2]
    }
    fn dofs(&self) -> usize {
        self.dim * self.node_count()
    }
    fn elem_count(&self) -> usize {
        self.elems[0] * self.elems[1] * self.elems[2]
    }
    /// Neighbour nodes per stencil: 9 or 27.
    fn stencil(&self) -> usize {
        if self.dim == 2 {
            9
        } else {
            27
        }
    }
    /// Stored values per row.
    fn row_len(&self) -> usize {
        self.stencil() * self.dim
    }
    /// Element matrix side.
    fn nd(&self) -> usize {
        corners(self.dim).len() * self.dim
    }
    fn node_xyz(&self, n: usize) -> [usize; 3] {
        let [sx, sy, _] = self.nodes;
        [n % sx, (n / sx) % sy, n / (sx * sy)]
    }
    fn node(&self, [x, y, z]: [usize; 3]) -> usize {
        x + self.nodes[0] * (y + self.nodes[1] * z)
    }
    /// The coarse mesh, `ceil(n / 2)` elements per direction (z kept at 1
    /// in 2-D).
    fn coarsened(&self) -> Self {
        let mut e = self.elems.map(|n| n.div_ceil(2));
        if self.dim == 2 {
            e[2] = 1;
        }
        Self::new(self.dim, e)
    }
    /// Stencil index of a neighbour offset `d ∈ {-1, 0, 1}³` (given +1).
    fn stencil_index(&self, d: [usize; 3]) -> usize {
        if self.dim == 2 {
            d[0] + 3 * d[1]
        } else {
            d[0] + 3 * d[1] + 9 * d[2]
        }
    }
}

/// The coarse nodes and weights that interpolate fine node `x` along one
/// direction with `n` fine elements: coarse node `i` sits at fine node
/// `min(2i, n)`, so even nodes and the last coincide with one, odd ones lie
/// midway between two.
fn axis_weights(x: usize, n: usize) -> ([usize; 2], [Real; 2], usize) {
    if x == n {
        ([n.div_ceil(2), 0], [1.0, 0.0], 1)
    } else if x.is_multiple_of(2) {
        ([x / 2, 0], [1.0, 0.0], 1)
    } else {
        ([x / 2, x / 2 + 1], [0.5, 0.5], 2)
    }
}

/// One level of the hierarchy.
struct Level {
    mesh: Mesh,
    /// Per row, the stencil's values (`row_len` of them; zero for
    /// neighbours outside the grid).
    values: Vec<Real>,
    /// `1 / diagonal`.
    inv_diag: Vec<Real>,
    /// Degrees of freedom whose row is the identity (fixed, or empty on a
    /// coarse level): interpolation and restriction skip them.
    inactive: Vec<bool>,
    /// `1.1 ×` the power-iteration estimate of `λ_max(D⁻¹·A)` (Jacobi's).
    eig: Real,
    /// Gershgorin's bound `max_i Σ_j |a_ij| / a_ii ≥ λ_max(D⁻¹·A)`
    /// (Chebyshev's: a guaranteed bound, since a Chebyshev polynomial grows
    /// fast beyond its interval and the power estimate made the V-cycle
    /// indefinite on the 80 × 36 × 36 mesh).
    gershgorin: Real,
}

/// The coarsest level's sparse Cholesky.
struct Coarse {
    col_ptr: Vec<u32>,
    row_idx: Vec<u32>,
    /// For every upper-triangle entry, its index in the level's `values`.
    source: Vec<u32>,
    symbolic: SymbolicCholesky<u32>,
}

/// The multigrid hierarchy of a problem: its structure is built once, the
/// operators on every [`solve`](Self::solve).
pub(crate) struct Hierarchy {
    meshes: Vec<Mesh>,
    /// Fixed fine degrees of freedom.
    fixed: Vec<bool>,
    coarse: Coarse,
    smoother: Smoother,
    sweeps: usize,
}

/// The numeric hierarchy of one stiffness matrix.
pub(crate) struct Operators<'a> {
    hierarchy: &'a Hierarchy,
    levels: Vec<Level>,
    factor: Vec<Real>,
}

impl Hierarchy {
    /// The hierarchy of the fine grid of `elems` elements (`elems[2] = 1`
    /// in 2-D) with `fixed` fine degrees of freedom, coarsened down to at
    /// most `coarse_max_dofs` degrees of freedom (or as far as it goes).
    pub fn new(
        dim: usize,
        elems: [usize; 3],
        fixed: Vec<bool>,
        smoother: Smoother,
        sweeps: usize,
        coarse_max_dofs: usize,
    ) -> Result<Self, SolveError> {
        let mut meshes = vec![Mesh::new(dim, elems)];
        loop {
            let m = *meshes.last().expect("at least the fine level");
            let c = m.coarsened();
            if m.dofs() <= coarse_max_dofs || c.elem_count() == m.elem_count() {
                break;
            }
            meshes.push(c);
        }
        let m = *meshes.last().expect("at least the fine level");
        // Upper-triangle pattern of the coarsest level: column j's rows are
        // its stencil neighbours with index ≤ j, in increasing order (the
        // stencil runs z, y, x, component in increasing index).
        let n = m.dofs();
        let (mut col_ptr, mut row_idx, mut source) = (vec![0u32], Vec::new(), Vec::new());
        for j in 0..n {
            let (node, _) = (j / m.dim, j % m.dim);
            let p = m.node_xyz(node);
            for_neighbours(&m, p, |k, q| {
                for c in 0..m.dim {
                    let i = m.dim * q + c;
                    if i <= j {
                        row_idx.push(i as u32);
                        source.push((j * m.row_len() + k * m.dim + c) as u32);
                    }
                }
            });
            col_ptr.push(row_idx.len() as u32);
        }
        let identity: Vec<u32> = (0..n as u32).collect();
        let symbolic = fem::symbolic_cholesky(&identity, n, m.dim, m.nodes, &col_ptr, &row_idx)?;
        Ok(Self {
            meshes,
            fixed,
            coarse: Coarse {
                col_ptr,
                row_idx,
                source,
                symbolic,
            },
            smoother,
            sweeps,
        })
    }

    /// Number of levels, the fine one included.
    #[cfg(test)]
    pub fn levels(&self) -> usize {
        self.meshes.len()
    }

    /// Builds every level's operator for the fine element moduli and
    /// element matrix `ke` (`nd × nd`, row-major, for modulus 1), and
    /// factorises the coarsest.
    pub fn operators(&self, ke: &[Real], moduli: &[Real]) -> Result<Operators<'_>, SolveError> {
        let fine = self.meshes[0];
        let nd = fine.nd();
        let fixed = &self.fixed;
        // Fine element matrices are m_e·KE with fixed rows and columns
        // masked out; coarse ones are stored.
        let mut levels = Vec::with_capacity(self.meshes.len());
        let fine_elem = |e: usize| (moduli[e], ke);
        levels.push(assemble_level(fine, &fine_elem, Some(fixed)));
        let mut mats: Vec<Real> = Vec::new();
        for l in 1..self.meshes.len() {
            let (fm, cm) = (self.meshes[l - 1], self.meshes[l]);
            let next = if l == 1 {
                galerkin(fm, cm, &fine_elem, Some(fixed))
            } else {
                let prev = &mats;
                galerkin(
                    fm,
                    cm,
                    &|e: usize| (1.0, &prev[e * nd * nd..(e + 1) * nd * nd]),
                    None,
                )
            };
            mats = next;
            let m = &mats;
            let level = assemble_level(
                cm,
                &|e: usize| (1.0, &m[e * nd * nd..(e + 1) * nd * nd]),
                None,
            );
            levels.push(level);
        }
        drop(mats);
        // The coarsest level is solved directly and needs no smoother.
        let smoothed = levels.len() - 1;
        for level in levels.iter_mut().take(smoothed) {
            if self.smoother == Smoother::Jacobi {
                level.eig = 1.1 * level.max_eigenvalue();
            }
        }
        let last = levels.last().expect("at least the fine level");
        let c = &self.coarse;
        let values: Vec<Real> = c.source.iter().map(|&s| last.values[s as usize]).collect();
        let factor = fem::llt_factor(&c.symbolic, &c.col_ptr, &c.row_idx, &values)?;
        Ok(Operators {
            hierarchy: self,
            levels,
            factor,
        })
    }
}

/// Calls `f(stencil index, neighbour node)` for the grid neighbours of the
/// node at `p`, in increasing node index.
fn for_neighbours(m: &Mesh, p: [usize; 3], mut f: impl FnMut(usize, usize)) {
    let zs = if m.dim == 2 { 1..=1 } else { 0..=2 };
    for dz in zs {
        let z = p[2] + dz;
        if z == 0 || z > m.nodes[2] {
            continue;
        }
        for dy in 0..=2 {
            let y = p[1] + dy;
            if y == 0 || y > m.nodes[1] {
                continue;
            }
            for dx in 0..=2 {
                let x = p[0] + dx;
                if x == 0 || x > m.nodes[0] {
                    continue;
                }
                f(m.stencil_index([dx, dy, dz]), m.node([x - 1, y - 1, z - 1]));
            }
        }
    }
}

/// Assembles a level from its element matrices `elem(e) = (scale, matrix)`,
/// masking the `fixed` degrees of freedom, and puts identity rows on empty
/// ones. Rows are gathered node by node (each node from its up to 8
/// elements), in parallel.
fn assemble_level<'m>(
    m: Mesh,
    elem: &(dyn Fn(usize) -> (Real, &'m [Real]) + Sync),
    fixed: Option<&Vec<bool>>,
) -> Level {
    let dim = m.dim;
    let rl = m.row_len();
    let nd = m.nd();
    let cs = corners(dim);
    let centre = m.stencil_index(if dim == 2 { [1, 1, 0] } else { [1, 1, 1] });
    let mut values = vec![0.0; m.dofs() * rl];
    values
        .par_chunks_mut(dim * rl)
        .enumerate()
        .for_each(|(n, rows)| {
            let p = m.node_xyz(n);
            for (a, ca) in cs.iter().enumerate() {
                // The element whose corner `a` is this node.
                if (0..3).any(|k| p[k] < ca[k] || p[k] - ca[k] >= m.elems[k]) {
                    continue;
                }
                let ep = [p[0] - ca[0], p[1] - ca[1], p[2] - ca[2]];
                let e = ep[0] + m.elems[0] * (ep[1] + m.elems[1] * ep[2]);
                let (s, k) = elem(e);
                for (b, cb) in cs.iter().enumerate() {
                    let st =
                        m.stencil_index([1 + cb[0] - ca[0], 1 + cb[1] - ca[1], 1 + cb[2] - ca[2]]);
                    let nb = m.node([ep[0] + cb[0], ep[1] + cb[1], ep[2] + cb[2]]);
                    for ci in 0..dim {
                        if fixed.is_some_and(|f| f[dim * n + ci]) {
                            continue;
                        }
                        let krow = &k[(a * dim + ci) * nd..];
                        for cj in 0..dim {
                            if fixed.is_some_and(|f| f[dim * nb + cj]) {
                                continue;
                            }
                            rows[ci * rl + st * dim + cj] += s * krow[b * dim + cj];
                        }
                    }
                }
            }
        });
    let mut inactive = vec![false; m.dofs()];
    let mut inv_diag = vec![0.0; m.dofs()];
    let mut gershgorin: Real = 0.0;
    for (i, (row, inact)) in values.chunks_mut(rl).zip(&mut inactive).enumerate() {
        let d = centre * dim + i % dim;
        if row[d] == 0.0 {
            row.iter_mut().for_each(|v| *v = 0.0);
            row[d] = 1.0;
            *inact = true;
        }
        inv_diag[i] = 1.0 / row[d];
        gershgorin = gershgorin.max(row.iter().map(|v| v.abs()).sum::<Real>() * inv_diag[i]);
    }
    Level {
        mesh: m,
        values,
        inv_diag,
        inactive,
        eig: 0.0,
        gershgorin,
    }
}

/// The local prolongation of fine element `fe` of `fm` into its coarse cell
/// of `cm`: nonzero entries `(fine local dof, coarse local dof, weight)`,
/// skipping `fixed` fine degrees of freedom.
fn local_prolongation(
    fm: &Mesh,
    fe: [usize; 3],
    fixed: Option<&Vec<bool>>,
    out: &mut Vec<(usize, usize, Real)>,
) {
    out.clear();
    let dim = fm.dim;
    let cs = corners(dim);
    let cell = fe.map(|v| v / 2);
    for (a, ca) in cs.iter().enumerate() {
        let p = [fe[0] + ca[0], fe[1] + ca[1], fe[2] + ca[2]];
        let fnode = fm.node(p);
        let w: Vec<_> = (0..3)
            .map(|k| {
                if k == 2 && dim == 2 {
                    ([0, 0], [1.0, 0.0], 1)
                } else {
                    axis_weights(p[k], fm.elems[k])
                }
            })
            .collect();
        for (b, cb) in cs.iter().enumerate() {
            let mut weight = 1.0;
            for k in 0..3 {
                let (idx, ws, len) = w[k];
                let want = cell[k] + cb[k];
                let found = (0..len).find(|&t| idx[t] == want);
                weight *= found.map_or(0.0, |t| ws[t]);
            }
            if weight != 0.0 {
                for c in 0..dim {
                    if fixed.is_some_and(|f| f[dim * fnode + c]) {
                        continue;
                    }
                    out.push((a * dim + c, b * dim + c, weight));
                }
            }
        }
    }
}

/// The coarse element matrices `Σ_{e ∈ c} P_eᵀ·(s_e·K_e)·P_e`, coarse cells
/// in parallel.
fn galerkin<'m>(
    fm: Mesh,
    cm: Mesh,
    elem: &(dyn Fn(usize) -> (Real, &'m [Real]) + Sync),
    fixed: Option<&Vec<bool>>,
) -> Vec<Real> {
    let nd = fm.nd();
    let mut out = vec![0.0; cm.elem_count() * nd * nd];
    out.par_chunks_mut(nd * nd).enumerate().for_each_init(
        || (Vec::new(), vec![0.0; nd * nd]),
        |(p, t), (c, cmat)| {
            let cc = [
                c % cm.elems[0],
                (c / cm.elems[0]) % cm.elems[1],
                c / (cm.elems[0] * cm.elems[1]),
            ];
            for dz in 0..2 {
                for dy in 0..2 {
                    for dx in 0..2 {
                        let fe = [2 * cc[0] + dx, 2 * cc[1] + dy, 2 * cc[2] + dz];
                        if (0..3).any(|k| fe[k] >= fm.elems[k]) {
                            continue;
                        }
                        let e = fe[0] + fm.elems[0] * (fe[1] + fm.elems[1] * fe[2]);
                        let (s, k) = elem(e);
                        if s == 0.0 {
                            continue;
                        }
                        local_prolongation(&fm, fe, fixed, p);
                        // t = K·P (nd × nd), then cmat += s·Pᵀ·t.
                        t.iter_mut().for_each(|v| *v = 0.0);
                        for &(l, j, w) in p.iter() {
                            for r in 0..nd {
                                t[r * nd + j] += k[r * nd + l] * w;
                            }
                        }
                        for &(l, i, w) in p.iter() {
                            let sw = s * w;
                            let trow = &t[l * nd..(l + 1) * nd];
                            let crow = &mut cmat[i * nd..(i + 1) * nd];
                            for (cv, tv) in crow.iter_mut().zip(trow) {
                                *cv += sw * tv;
                            }
                        }
                    }
                }
            }
        },
    );
    out
}

const CHUNK_NODES: usize = 256;

impl Level {
    /// `y = A·x`, node blocks in parallel.
    fn apply(&self, x: &[Real], y: &mut [Real]) {
        let m = &self.mesh;
        let (dim, rl) = (m.dim, m.row_len());
        y.par_chunks_mut(dim * CHUNK_NODES)
            .enumerate()
            .for_each(|(chunk, ys)| {
                // The neighbours' values gathered once per node (zero
                // outside the grid, where the stored values are zero too),
                // then one contiguous dot product per component.
                let mut xg = [0.0; 81];
                for (o, yn) in ys.chunks_mut(dim).enumerate() {
                    let n = chunk * CHUNK_NODES + o;
                    let p = m.node_xyz(n);
                    xg[..rl].iter_mut().for_each(|v| *v = 0.0);
                    for_neighbours(m, p, |k, q| {
                        xg[k * dim..k * dim + dim].copy_from_slice(&x[dim * q..dim * q + dim]);
                    });
                    let base = n * dim * rl;
                    for (c, yv) in yn.iter_mut().enumerate() {
                        let row = &self.values[base + c * rl..base + (c + 1) * rl];
                        *yv = row.iter().zip(&xg[..rl]).map(|(a, b)| a * b).sum();
                    }
                }
            });
    }

    /// `r = b − A·x`.
    fn residual(&self, b: &[Real], x: &[Real], r: &mut [Real]) {
        self.apply(x, r);
        r.par_iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    }

    /// `λ_max(D⁻¹·A)` by power iteration from a fixed pseudo-random start
    /// (an estimate from below).
    fn max_eigenvalue(&self) -> Real {
        let n = self.inv_diag.len();
        let mut v: Vec<Real> = (0..n)
            .map(|i| {
                if self.inactive[i] {
                    0.0
                } else {
                    // A multiplicative hash: every frequency present.
                    let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
                    h as Real / (1u64 << 24) as Real - 0.5
                }
            })
            .collect();
        let mut w = vec![0.0; n];
        let mut lambda = 1.0;
        for _ in 0..POWER_ITERATIONS {
            let norm = dot(&v, &v).sqrt();
            if norm == 0.0 {
                return 1.0;
            }
            v.par_iter_mut().for_each(|a| *a /= norm);
            self.apply(&v, &mut w);
            w.par_iter_mut()
                .zip(&self.inv_diag)
                .for_each(|(a, d)| *a *= d);
            lambda = dot(&v, &w);
            std::mem::swap(&mut v, &mut w);
        }
        lambda
    }

    /// `steps` smoothing steps on `A·x = b` from `x`.
    fn smooth(&self, smoother: Smoother, steps: usize, b: &[Real], x: &mut [Real]) {
        let n = b.len();
        let mut r = vec![0.0; n];
        match smoother {
            Smoother::Jacobi => {
                let omega = JACOBI_SCALE / self.eig;
                for _ in 0..steps {
                    self.residual(b, x, &mut r);
                    x.par_iter_mut()
                        .zip(&r)
                        .zip(&self.inv_diag)
                        .for_each(|((xi, ri), di)| *xi += omega * ri * di);
                }
            }
            Smoother::Chebyshev => {
                // Saad, Iterative Methods, Alg. 12.1 with the diagonal
                // preconditioner.
                let hi = self.gershgorin;
                let lo = hi / CHEBYSHEV_RATIO;
                let theta = 0.5 * (hi + lo);
                let delta = 0.5 * (hi - lo);
                let sigma = theta / delta;
                let mut rho = 1.0 / sigma;
                self.residual(b, x, &mut r);
                let mut d: Vec<Real> = r
                    .par_iter()
                    .zip(&self.inv_diag)
                    .map(|(ri, di)| ri * di / theta)
                    .collect();
                x.par_iter_mut().zip(&d).for_each(|(xi, di)| *xi += di);
                for _ in 1..steps {
                    let rho_new = 1.0 / (2.0 * sigma - rho);
                    self.residual(b, x, &mut r);
                    let (c1, c2) = (rho_new * rho, 2.0 * rho_new / delta);
                    d.par_iter_mut()
                        .zip(&r)
                        .zip(&self.inv_diag)
                        .for_each(|((di, ri), dg)| *di = c1 * *di + c2 * ri * dg);
                    x.par_iter_mut().zip(&d).for_each(|(xi, di)| *xi += di);
                    rho = rho_new;
                }
            }
        }
    }
}

/// `rc = Pᵀ·r` with inactive fine entries skipped (coarse nodes gathered in
/// parallel).
fn restrict(fine: &Level, cm: &Mesh, r: &[Real], rc: &mut [Real]) {
    let fm = &fine.mesh;
    let dim = fm.dim;
    rc.par_chunks_mut(dim).enumerate().for_each(|(cn, out)| {
        let cp = cm.node_xyz(cn);
        out.iter_mut().for_each(|v| *v = 0.0);
        // Fine nodes within one step of the coarse node's position.
        let centre: Vec<usize> = (0..3).map(|k| (2 * cp[k]).min(fm.elems[k])).collect();
        let kmax = if dim == 2 { 2 } else { 3 };
        let range = |k: usize| {
            if k >= kmax {
                0..=0
            } else {
                centre[k].saturating_sub(1)..=(centre[k] + 1).min(fm.elems[k])
            }
        };
        for z in range(2) {
            for y in range(1) {
                for x in range(0) {
                    let p = [x, y, z];
                    let mut w = 1.0;
                    for k in 0..kmax {
                        let (idx, ws, len) = axis_weights(p[k], fm.elems[k]);
                        w *= (0..len).find(|&t| idx[t] == cp[k]).map_or(0.0, |t| ws[t]);
                    }
                    if w == 0.0 {
                        continue;
                    }
                    let f = fm.node(p);
                    for c in 0..dim {
                        if !fine.inactive[dim * f + c] {
                            out[c] += w * r[dim * f + c];
                        }
                    }
                }
            }
        }
    });
}

/// `x += P·xc` on active fine entries (fine nodes in parallel).
fn prolong_add(fine: &Level, cm: &Mesh, xc: &[Real], x: &mut [Real]) {
    let fm = &fine.mesh;
    let dim = fm.dim;
    let kmax = if dim == 2 { 2 } else { 3 };
    x.par_chunks_mut(dim).enumerate().for_each(|(f, out)| {
        let p = fm.node_xyz(f);
        let w: Vec<_> = (0..3)
            .map(|k| {
                if k >= kmax {
                    ([0, 0], [1.0, 0.0], 1)
                } else {
                    axis_weights(p[k], fm.elems[k])
                }
            })
            .collect();
        let mut acc = [0.0; 3];
        for tz in 0..w[2].2 {
            for ty in 0..w[1].2 {
                for tx in 0..w[0].2 {
                    let wt = w[0].1[tx] * w[1].1[ty] * w[2].1[tz];
                    let cn = cm.node([w[0].0[tx], w[1].0[ty], w[2].0[tz]]);
                    for c in 0..dim {
                        acc[c] += wt * xc[dim * cn + c];
                    }
                }
            }
        }
        for c in 0..dim {
            if !fine.inactive[dim * f + c] {
                out[c] += acc[c];
            }
        }
    });
}

fn dot(a: &[Real], b: &[Real]) -> Real {
    a.par_iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Operators<'_> {
    /// One V-cycle from zero on level `l`: `x ≈ A_l⁻¹·b`.
    fn vcycle(&self, l: usize, b: &[Real]) -> Vec<Real> {
        let level = &self.levels[l];
        let h = self.hierarchy;
        if l + 1 == self.levels.len() {
            let c = &h.coarse;
            let mut x = b.to_vec();
            fem::llt_solve(&c.symbolic, &self.factor, &mut x);
            return x;
        }
        let mut x = vec![0.0; b.len()];
        level.smooth(h.smoother, h.sweeps, b, &mut x);
        let mut r = vec![0.0; b.len()];
        level.residual(b, &x, &mut r);
        let cm = self.levels[l + 1].mesh;
        let mut rc = vec![0.0; cm.dofs()];
        restrict(level, &cm, &r, &mut rc);
        let xc = self.vcycle(l + 1, &rc);
        prolong_add(level, &cm, &xc, &mut x);
        level.smooth(h.smoother, h.sweeps, b, &mut x);
        x
    }

    /// The preconditioner `M⁻¹·r` (one V-cycle).
    pub fn precondition(&self, r: &[Real]) -> Vec<Real> {
        self.vcycle(0, r)
    }

    /// `y = K·x` on the fine level (identity on fixed degrees of freedom).
    pub fn apply(&self, x: &[Real], y: &mut [Real]) {
        self.levels[0].apply(x, y);
    }

    /// Preconditioned CG on the fine level from `x` (zero on fixed degrees
    /// of freedom, as `b` must be).
    pub fn cg(
        &self,
        b: &[Real],
        mut x: Vec<Real>,
        rel_tol: Real,
        max_iterations: usize,
    ) -> Result<(Vec<Real>, SolveStats), SolveError> {
        let n = b.len();
        let b_norm = dot(b, b).sqrt();
        if b_norm == 0.0 {
            return Ok((
                vec![0.0; n],
                SolveStats {
                    iterations: 0,
                    relative_residual: 0.0,
                },
            ));
        }
        let mut r = vec![0.0; n];
        self.levels[0].residual(b, &x, &mut r);
        let mut z = self.precondition(&r);
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let mut q = vec![0.0; n];
        let mut iterations = 0;
        let mut residual = dot(&r, &r).sqrt() / b_norm;
        while residual > rel_tol && iterations < max_iterations {
            self.apply(&p, &mut q);
            let pq = dot(&p, &q);
            if pq.is_nan() || pq <= 0.0 || rz.is_nan() || rz <= 0.0 {
                return Err(SolveError::CgBreakdown { iterations });
            }
            let alpha = rz / pq;
            x.par_iter_mut()
                .zip(&p)
                .for_each(|(xi, pi)| *xi += alpha * pi);
            r.par_iter_mut()
                .zip(&q)
                .for_each(|(ri, qi)| *ri -= alpha * qi);
            z = self.precondition(&r);
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            p.par_iter_mut()
                .zip(&z)
                .for_each(|(pi, zi)| *pi = zi + beta * *pi);
            iterations += 1;
            residual = dot(&r, &r).sqrt() / b_norm;
        }
        if !residual.is_finite() {
            return Err(SolveError::CgBreakdown { iterations });
        }
        Ok((
            x,
            SolveStats {
                iterations,
                relative_residual: residual,
            },
        ))
    }
}

#[cfg(test)]
mod tests;
