//! The structured hexahedral grid that topology optimisation works on.
//!
//! Element `(ix, iy, iz)` occupies the axis-aligned cube from
//! `origin + [ix, iy, iz]·e` to `origin + [ix + 1, iy + 1, iz + 1]·e`, where
//! `e` is the element edge length. Elements are stored flat at
//! `ix + nx·(iy + ny·iz)`; nodes (the cube corners) likewise at
//! `ix + (nx+1)·(iy + (ny+1)·iz)`.
//!
//! Computation happens in *local* coordinates (relative to `origin`), so that
//! translating a grid changes no decision the planner makes: see
//! [`Grid::to_local`] and [`Grid::to_world`].

use crate::{Real, Vec3};
use thiserror::Error;

/// Largest element count accepted: 2³⁰ elements is far beyond what fits in
/// memory with per-element data, so anything larger is a corrupt header.
pub const MAX_ELEMENTS: usize = 1 << 30;

/// A structured grid of cubic elements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    nx: usize,
    ny: usize,
    nz: usize,
    element_size: Real,
    origin: Vec3,
}

/// Why a grid description was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GridError {
    /// One of `nx`, `ny`, `nz` is zero.
    #[error("grid dimension {axis} is 0; every dimension must be at least 1")]
    ZeroDimension {
        /// `"nx"`, `"ny"` or `"nz"`.
        axis: &'static str,
    },
    /// `nx·ny·nz` overflows or exceeds [`MAX_ELEMENTS`].
    #[error("grid {nx} x {ny} x {nz} has more than {max} elements", max = MAX_ELEMENTS)]
    TooManyElements {
        /// Elements along x.
        nx: usize,
        /// Elements along y.
        ny: usize,
        /// Elements along z.
        nz: usize,
    },
    /// The element size is not a positive finite number.
    #[error("element_size must be a positive finite number, got {}", crate::model::Num(*.0))]
    BadElementSize(Real),
    /// The origin has a NaN or infinite coordinate.
    #[error("origin must be finite, got [{}, {}, {}]", .0[0], .0[1], .0[2])]
    BadOrigin([Real; 3]),
}

impl Grid {
    /// Builds a grid, checking that it is non-empty, of sane size, and finite.
    pub fn new(
        nx: usize,
        ny: usize,
        nz: usize,
        element_size: Real,
        origin: Vec3,
    ) -> Result<Self, GridError> {
        for (axis, n) in [("nx", nx), ("ny", ny), ("nz", nz)] {
            if n == 0 {
                return Err(GridError::ZeroDimension { axis });
            }
        }
        let count = nx
            .checked_mul(ny)
            .and_then(|c| c.checked_mul(nz))
            .filter(|&c| c <= MAX_ELEMENTS);
        if count.is_none() {
            return Err(GridError::TooManyElements { nx, ny, nz });
        }
        if !(element_size.is_finite() && element_size > 0.0) {
            return Err(GridError::BadElementSize(element_size));
        }
        if !origin.is_finite() {
            return Err(GridError::BadOrigin(origin.to_array()));
        }
        Ok(Self {
            nx,
            ny,
            nz,
            element_size,
            origin,
        })
    }

    /// Elements along x, y and z.
    pub fn dims(&self) -> [usize; 3] {
        [self.nx, self.ny, self.nz]
    }

    /// Element edge length.
    pub fn element_size(&self) -> Real {
        self.element_size
    }

    /// World position of the grid's minimum corner.
    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// Returns the same grid moved so that its minimum corner is `origin`.
    pub fn with_origin(mut self, origin: Vec3) -> Result<Self, GridError> {
        if !origin.is_finite() {
            return Err(GridError::BadOrigin(origin.to_array()));
        }
        self.origin = origin;
        Ok(self)
    }

    /// Number of elements, `nx·ny·nz`.
    pub fn element_count(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// Number of nodes, `(nx+1)·(ny+1)·(nz+1)`.
    pub fn node_count(&self) -> usize {
        (self.nx + 1) * (self.ny + 1) * (self.nz + 1)
    }

    /// Size of the whole grid in local units.
    pub fn extent(&self) -> Vec3 {
        Vec3::new(self.nx as Real, self.ny as Real, self.nz as Real) * self.element_size
    }

    /// Flat index of element `(ix, iy, iz)`; the caller guarantees bounds.
    #[inline]
    pub fn element_index(&self, ix: usize, iy: usize, iz: usize) -> usize {
        debug_assert!(ix < self.nx && iy < self.ny && iz < self.nz);
        ix + self.nx * (iy + self.ny * iz)
    }

    /// Flat index of element `(ix, iy, iz)`, or `None` outside the grid
    /// (negative coordinates included).
    #[inline]
    pub fn element_index_checked(&self, ix: isize, iy: isize, iz: isize) -> Option<usize> {
        let inside = |v: isize, n: usize| v >= 0 && (v as usize) < n;
        (inside(ix, self.nx) && inside(iy, self.ny) && inside(iz, self.nz))
            .then(|| self.element_index(ix as usize, iy as usize, iz as usize))
    }

    /// `(ix, iy, iz)` of a flat element index.
    #[inline]
    pub fn element_coords(&self, index: usize) -> [usize; 3] {
        [
            index % self.nx,
            (index / self.nx) % self.ny,
            index / (self.nx * self.ny),
        ]
    }

    /// Flat index of node `(ix, iy, iz)`, `0 ≤ ix ≤ nx` and so on.
    #[inline]
    pub fn node_index(&self, ix: usize, iy: usize, iz: usize) -> usize {
        debug_assert!(ix <= self.nx && iy <= self.ny && iz <= self.nz);
        ix + (self.nx + 1) * (iy + (self.ny + 1) * iz)
    }

    /// `(ix, iy, iz)` of a flat node index.
    #[inline]
    pub fn node_coords(&self, index: usize) -> [usize; 3] {
        let (sx, sy) = (self.nx + 1, self.ny + 1);
        [index % sx, (index / sx) % sy, index / (sx * sy)]
    }

    /// Flat node indices of the 8 corners of an element, in shape-function
    /// order: bit 0 of the corner number is +x, bit 1 is +y, bit 2 is +z.
    pub fn element_nodes(&self, ix: usize, iy: usize, iz: usize) -> [usize; 8] {
        std::array::from_fn(|c| self.node_index(ix + (c & 1), iy + ((c >> 1) & 1), iz + (c >> 2)))
    }

    /// Local centre of element `(ix, iy, iz)`.
    pub fn element_center_local(&self, [ix, iy, iz]: [usize; 3]) -> Vec3 {
        (Vec3::new(ix as Real, iy as Real, iz as Real) + 0.5) * self.element_size
    }

    /// World position to local coordinates.
    #[inline]
    pub fn to_local(&self, world: Vec3) -> Vec3 {
        world - self.origin
    }

    /// Local coordinates to world position.
    #[inline]
    pub fn to_world(&self, local: Vec3) -> Vec3 {
        local + self.origin
    }

    /// The element that contains a local point and the point's position
    /// inside it in `[0, 1]³`, or `None` outside the grid. Points on an
    /// interior face belong to the element on the positive side; points on
    /// the grid's maximum faces belong to the last element.
    #[inline]
    pub fn locate_local(&self, p: Vec3) -> Option<([usize; 3], Vec3)> {
        let q = p / self.element_size;
        if !q.is_finite() {
            return None;
        }
        let dims = [self.nx, self.ny, self.nz];
        let mut cell = [0usize; 3];
        let mut frac = Vec3::ZERO;
        for a in 0..3 {
            let v = q[a];
            if v < 0.0 || v > dims[a] as Real {
                return None;
            }
            let i = (v.floor() as usize).min(dims[a] - 1);
            cell[a] = i;
            frac[a] = v - i as Real;
        }
        Some((cell, frac))
    }

    /// Elements whose cube intersects the axis-aligned box `[lo, hi]` (local
    /// coordinates), clamped to the grid, as inclusive index ranges per axis.
    pub fn elements_overlapping(&self, lo: Vec3, hi: Vec3) -> Option<[(usize, usize); 3]> {
        let dims = [self.nx, self.ny, self.nz];
        let mut out = [(0, 0); 3];
        for a in 0..3 {
            let l = (lo[a] / self.element_size).floor();
            let h = (hi[a] / self.element_size).floor();
            if h < 0.0 || l >= dims[a] as Real {
                return None;
            }
            out[a] = (l.max(0.0) as usize, (h.max(0.0) as usize).min(dims[a] - 1));
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        Grid::new(3, 2, 4, 2.0, Vec3::new(1.0, -1.0, 0.5)).unwrap()
    }

    #[test]
    fn indices_round_trip() {
        let g = grid();
        for i in 0..g.element_count() {
            let [x, y, z] = g.element_coords(i);
            assert_eq!(g.element_index(x, y, z), i);
        }
        for i in 0..g.node_count() {
            let [x, y, z] = g.node_coords(i);
            assert_eq!(g.node_index(x, y, z), i);
        }
    }

    #[test]
    fn locate_follows_the_documented_layout() {
        let g = grid();
        let (cell, frac) = g.locate_local(Vec3::new(2.5, 3.0, 7.9)).unwrap();
        assert_eq!(cell, [1, 1, 3]);
        assert!((frac - Vec3::new(0.25, 0.5, 0.95)).length() < 1e-12);
        // The maximum face belongs to the last element.
        let (cell, frac) = g.locate_local(g.extent()).unwrap();
        assert_eq!(cell, [2, 1, 3]);
        assert_eq!(frac, Vec3::ONE);
        assert!(g.locate_local(Vec3::new(-1e-9, 0.0, 0.0)).is_none());
        assert!(g.locate_local(Vec3::splat(Real::NAN)).is_none());
    }

    #[test]
    fn rejects_bad_grids() {
        assert_eq!(
            Grid::new(0, 1, 1, 1.0, Vec3::ZERO),
            Err(GridError::ZeroDimension { axis: "nx" })
        );
        assert!(matches!(
            Grid::new(usize::MAX, 2, 1, 1.0, Vec3::ZERO),
            Err(GridError::TooManyElements { .. })
        ));
        assert!(matches!(
            Grid::new(1, 1, 1, -1.0, Vec3::ZERO),
            Err(GridError::BadElementSize(_))
        ));
        assert!(matches!(
            Grid::new(1, 1, 1, 1.0, Vec3::new(Real::NAN, 0.0, 0.0)),
            Err(GridError::BadOrigin(_))
        ));
    }

    #[test]
    fn element_nodes_are_the_cube_corners() {
        let g = grid();
        let nodes = g.element_nodes(1, 0, 2);
        for (c, &n) in nodes.iter().enumerate() {
            let [x, y, z] = g.node_coords(n);
            assert_eq!([x, y, z], [1 + (c & 1), (c >> 1) & 1, 2 + (c >> 2)]);
        }
    }
}
