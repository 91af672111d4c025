//! The solid a plan fills and the metrics measure against: the **voxel**
//! staircase of the solid elements, or the **smooth** solid, the 0.5
//! iso-line of the density interpolated in each layer plane — what a
//! topology-optimisation result means (issue 15, item 3).
//!
//! **The smooth solid.** In each element row (one `z` slab of elements),
//! the density is interpolated bilinearly between element centres (the
//! dual grid; centres outside the grid count as density 0), and the solid
//! is where it reaches the field's solid threshold. Interpolating between
//! centres, not from node averages, keeps a one-element-wide member: the
//! iso-line runs through the face between a solid and a void element
//! (`(1 + 0)/2 = 0.5`) and cuts the corners of the staircase, so a
//! diagonal member becomes a straight band. Between rows it stays a
//! staircase, which the layer lattice keeps roads away from.
//!
//! **Exact containment on a raster.** The solid is held as a raster of
//! [`SMOOTH_SUBDIVISION`]² cells per element in the plane (one element
//! high). A cell belongs to the solid only if the interpolated density is
//! at or above the threshold at all four of its corners. The raster's
//! cells align with the dual grid (the subdivision is even), so the
//! density is bilinear on each cell and takes its minimum at a corner: a
//! raster cell lies wholly inside the iso-line, and the raster is the
//! largest union of such cells. Everything the planner guarantees against
//! it (inside, `boundary_inset` away from its surface) holds for the smooth
//! solid itself, which reaches at most one cell diagonal
//! (`e·√2 / 8`) beyond it.
//!
//! Per element the raster is *empty*, *full* or *mixed* (a 64-bit mask),
//! so the voxel solid is the special case with no mixed elements, and the
//! distance queries of [`crate::field::OrientationField`] run the same
//! code on both.

use crate::{Real, Vec3};
use serde::{Deserialize, Serialize};

/// Raster cells per element edge in the layer plane (even, so the cells
/// align with the dual grid; 8² = 64 cells fit one `u64` mask).
pub const SMOOTH_SUBDIVISION: usize = 8;

/// Which solid a plan fills (`plan.solid`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolidModel {
    /// The solid elements, as the optimiser's voxels.
    #[default]
    Voxel,
    /// The density's threshold iso-line, interpolated between element
    /// centres in the layer plane (see the module docs).
    Smooth,
}

impl SolidModel {
    /// The name in config files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Voxel => "voxel",
            Self::Smooth => "smooth",
        }
    }
}

/// How much of an element the solid fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fill {
    /// None of it.
    Empty,
    /// All of it.
    Full,
    /// The raster cells whose bit is set in the mask: cell `(a, b)` (its
    /// `x` and `y` index inside the element, `0..8`) is bit `a + 8·b`.
    Mixed(u64),
}

impl Fill {
    /// Whether raster cell `(a, b)` of the element is solid.
    #[inline]
    pub fn cell(self, a: usize, b: usize) -> bool {
        match self {
            Self::Empty => false,
            Self::Full => true,
            Self::Mixed(m) => m >> (a + SMOOTH_SUBDIVISION * b) & 1 == 1,
        }
    }
}

const EMPTY: u32 = u32::MAX;
const FULL: u32 = u32::MAX - 1;

/// The smooth solid's raster (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothSolid {
    /// Per element: [`EMPTY`], [`FULL`] or an index into `masks`.
    state: Vec<u32>,
    masks: Vec<u64>,
    /// Solid raster cells.
    cells: u64,
}

impl SmoothSolid {
    /// The raster of the densities `dens` (flat element order of a grid of
    /// `dims`) at `threshold`.
    pub fn new(dims: [usize; 3], dens: &[Real], threshold: Real) -> Self {
        let [nx, ny, nz] = dims;
        let k = SMOOTH_SUBDIVISION;
        let at = |x: isize, y: isize, z: usize| -> Real {
            if x < 0 || y < 0 || x >= nx as isize || y >= ny as isize {
                0.0
            } else {
                dens[x as usize + nx * (y as usize + ny * z)]
            }
        };
        let mut state = vec![EMPTY; nx * ny * nz];
        let mut masks = Vec::new();
        let mut cells = 0u64;
        // Density at raster node `(i, j)` of row `z` (node `i` at
        // `x = i·e/k`): bilinear between the centres around it, exact in
        // binary (weights are multiples of 1/k).
        let half = (k / 2) as isize;
        let node = |i: isize, j: isize, z: usize| -> Real {
            let (ci, cj) = (
                (i - half).div_euclid(k as isize),
                (j - half).div_euclid(k as isize),
            );
            let tx = (i - half).rem_euclid(k as isize) as Real / k as Real;
            let ty = (j - half).rem_euclid(k as isize) as Real / k as Real;
            let lo = at(ci, cj, z) * (1.0 - tx) + at(ci + 1, cj, z) * tx;
            let hi = at(ci, cj + 1, z) * (1.0 - tx) + at(ci + 1, cj + 1, z) * tx;
            lo * (1.0 - ty) + hi * ty
        };
        let mut corners = vec![0.0; (k + 1) * (k + 1)];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let e = x + nx * (y + ny * z);
                    // The density on the element is a convex combination of
                    // its 3×3 neighbourhood's: decide most elements at once.
                    let (mut lo, mut hi) = (Real::INFINITY, Real::NEG_INFINITY);
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let d = at(x as isize + dx, y as isize + dy, z);
                            lo = lo.min(d);
                            hi = hi.max(d);
                        }
                    }
                    if hi < threshold {
                        continue;
                    }
                    if lo >= threshold {
                        state[e] = FULL;
                        cells += (k * k) as u64;
                        continue;
                    }
                    let (bx, by) = ((x * k) as isize, (y * k) as isize);
                    for j in 0..=k {
                        for i in 0..=k {
                            corners[i + (k + 1) * j] = node(bx + i as isize, by + j as isize, z);
                        }
                    }
                    let mut mask = 0u64;
                    for b in 0..k {
                        for a in 0..k {
                            let c = |i: usize, j: usize| corners[i + (k + 1) * j] >= threshold;
                            if c(a, b) && c(a + 1, b) && c(a, b + 1) && c(a + 1, b + 1) {
                                mask |= 1 << (a + k * b);
                            }
                        }
                    }
                    cells += u64::from(mask.count_ones());
                    state[e] = match mask {
                        0 => EMPTY,
                        u64::MAX => FULL,
                        m => {
                            masks.push(m);
                            (masks.len() - 1) as u32
                        }
                    };
                }
            }
        }
        Self {
            state,
            masks,
            cells,
        }
    }

    /// How much of element `index` (flat) the solid fills.
    #[inline]
    pub fn fill(&self, index: usize) -> Fill {
        match self.state[index] {
            EMPTY => Fill::Empty,
            FULL => Fill::Full,
            m => Fill::Mixed(self.masks[m as usize]),
        }
    }

    /// Solid raster cells (each `(e/8)² · e`).
    pub fn cell_count(&self) -> u64 {
        self.cells
    }
}

/// The raster cell `(a, b)` of an element that the in-element position
/// `frac` (in `[0, 1]²`, as [`crate::grid::Grid::locate_local`] gives it)
/// falls in.
#[inline]
pub fn raster_cell(frac: Vec3) -> (usize, usize) {
    let k = SMOOTH_SUBDIVISION;
    let c = |v: Real| ((v * k as Real).floor() as usize).min(k - 1);
    (c(frac.x), c(frac.y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lone_element_becomes_a_diamond_inside_its_faces() {
        // One solid element (density 1) in a 3×3 void: 0.5 is reached at
        // the face midpoints and the element centre region between them.
        let mut d = vec![0.0; 9];
        d[4] = 1.0;
        let s = SmoothSolid::new([3, 3, 1], &d, 0.5);
        let Fill::Mixed(m) = s.fill(4) else {
            panic!("{:?}", s.fill(4))
        };
        // The centre cells are in, the corner cells out.
        assert!(Fill::Mixed(m).cell(3, 3) && Fill::Mixed(m).cell(4, 4));
        assert!(!Fill::Mixed(m).cell(0, 0) && !Fill::Mixed(m).cell(7, 7));
        for i in [0, 1, 2, 3, 5, 6, 7, 8] {
            assert_eq!(s.fill(i), Fill::Empty, "element {i}");
        }
        // (1 − |x|)(1 − |y|) ≥ 0.5 (x, y from the centre, in elements) has
        // area 2·(1 − ln 2) ≈ 0.614; the raster holds the cells wholly
        // inside it, losing up to a cell along its curved boundary
        // (perimeter ≈ 2.9 elements, cell 1/8).
        let area = s.cell_count() as Real / 64.0;
        assert!(area > 0.614 - 2.9 / 8.0 && area < 0.614, "{area}");
    }

    #[test]
    fn a_solid_block_keeps_its_faces_and_cuts_its_corners() {
        // A 4×4 solid block inside a 6×6 void: faces stay at the element
        // faces (0.5 between a 1 and a 0), convex corners are cut.
        let mut d = vec![0.0; 36];
        for y in 1..5 {
            for x in 1..5 {
                d[x + 6 * y] = 1.0;
            }
        }
        let s = SmoothSolid::new([6, 6, 1], &d, 0.5);
        // Interior elements are full, the void ring empty.
        assert_eq!(s.fill(2 + 6 * 2), Fill::Full);
        assert_eq!(s.fill(0), Fill::Empty);
        // An edge element (not a corner) is full: the iso-line is its face.
        assert_eq!(s.fill(2 + 6), Fill::Full);
        // A corner element is mixed, its outer corner cell cut.
        let f = s.fill(1 + 6);
        assert!(matches!(f, Fill::Mixed(_)) && !f.cell(0, 0) && f.cell(7, 7));
        let area = s.cell_count() as Real / 64.0;
        assert!(area < 16.0 && area > 15.0, "{area}");
    }

    #[test]
    fn a_diagonal_staircase_becomes_a_band() {
        // Elements on the diagonal and the one right of it, 2 wide: the
        // concave corners of the staircase fill in, so an element on the
        // band's side that is void holds solid cells.
        let n = 8;
        let mut d = vec![0.0; n * n];
        for i in 0..n {
            d[i + n * i] = 1.0;
            if i + 1 < n {
                d[i + 1 + n * i] = 1.0;
            }
        }
        let s = SmoothSolid::new([n, n, 1], &d, 0.5);
        // Element (2, 3), void, touches (2, 2)…(3, 3) along the band.
        assert!(matches!(s.fill(2 + n * 3), Fill::Mixed(_)));
        assert!(s.fill(2 + n * 3).cell(7, 0));
    }

    #[test]
    fn the_raster_lies_inside_the_iso_line() {
        // Random densities: every solid cell's corners have density ≥ t.
        let (nx, ny) = (7, 5);
        let d: Vec<Real> = (0..nx * ny)
            .map(|i| ((i as Real * 0.7).sin() * 0.5 + 0.5).clamp(0.0, 1.0))
            .collect();
        let t = 0.5;
        let s = SmoothSolid::new([nx, ny, 1], &d, t);
        let at = |x: Real, y: Real| {
            // Independent bilinear interpolation between centres.
            let (u, v) = (x - 0.5, y - 0.5);
            let (i, j) = (u.floor(), v.floor());
            let (fx, fy) = (u - i, v - j);
            let g = |a: Real, b: Real| {
                if a < 0.0 || b < 0.0 || a >= nx as Real || b >= ny as Real {
                    0.0
                } else {
                    d[a as usize + nx * b as usize]
                }
            };
            (g(i, j) * (1.0 - fx) + g(i + 1.0, j) * fx) * (1.0 - fy)
                + (g(i, j + 1.0) * (1.0 - fx) + g(i + 1.0, j + 1.0) * fx) * fy
        };
        let mut solid_cells = 0;
        for e in 0..nx * ny {
            let (ex, ey) = ((e % nx) as Real, (e / nx) as Real);
            for b in 0..8 {
                for a in 0..8 {
                    let x0 = ex + a as Real / 8.0;
                    let y0 = ey + b as Real / 8.0;
                    let inside = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
                        .iter()
                        .all(|&(i, j)| at(x0 + i / 8.0, y0 + j / 8.0) >= t - 1e-12);
                    let strictly = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
                        .iter()
                        .all(|&(i, j)| at(x0 + i / 8.0, y0 + j / 8.0) >= t + 1e-12);
                    let got = s.fill(e).cell(a, b);
                    if got {
                        solid_cells += 1;
                        assert!(inside, "cell ({a}, {b}) of element {e} pokes out");
                    } else {
                        assert!(!strictly, "cell ({a}, {b}) of element {e} left out");
                    }
                }
            }
        }
        assert_eq!(solid_cells, s.cell_count());
        assert!(solid_cells > 0);
    }
}
