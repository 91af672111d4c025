//! Load cases: supports, loads and passive regions on a structured grid.
//!
//! Coordinates follow the planner's grid: element `(ix, iy[, iz])` is the
//! unit square (cube) at `[ix, iy, iz]`, y up. Plane stress problems live in
//! the XY plane; their node `(ix, iy)` has degrees of freedom `2n, 2n + 1`
//! with `n = ix + (nx + 1)·iy`. 3-D problems number nodes as
//! [`Grid::node_index`](crate::grid::Grid::node_index), with degrees of
//! freedom `3n … 3n + 2`. Loads are unit point loads (or a unit total spread
//! evenly over a line of nodes), so compliances are in units of `P²/(E0·e)`
//! (3-D) or `P²/(E0·t)` (plane stress, thickness `t`).

use crate::Real;
use thiserror::Error;

/// Built-in load case names accepted by [`Problem::by_name`].
pub const PROBLEM_NAMES: &[&str] = &["mbb", "cantilever", "lbracket", "3d"];

/// The kind of analysis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Analysis {
    /// Plane stress on `nx × ny` squares; the field is extruded through
    /// `layers` identical element layers.
    PlaneStress {
        /// Element layers of the output field (its `nz`).
        layers: usize,
    },
    /// Full 3-D elasticity on `nx × ny × nz` hexahedra.
    Solid,
}

/// A topology optimisation problem: mesh size, supports, loads, passive
/// void elements and the default volume fraction of its case.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Plane stress or 3-D.
    pub analysis: Analysis,
    /// Elements along x, y and z (z is 1 for plane stress).
    pub dims: [usize; 3],
    /// Fixed degrees of freedom (zero displacement).
    pub fixed: Vec<usize>,
    /// Point loads `(dof, value)`.
    pub loads: Vec<(usize, Real)>,
    /// Elements forced void (density 0), flat index `ix + nx·(iy + ny·iz)`.
    pub passive_void: Vec<bool>,
    /// The case's customary volume fraction, used when none is given.
    pub default_volume_fraction: Real,
}

/// Why a load case could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProblemError {
    /// The name is not one of [`PROBLEM_NAMES`].
    #[error("unknown load case {name:?}; known cases: {}", PROBLEM_NAMES.join(", "))]
    Unknown {
        /// The name asked for.
        name: String,
    },
    /// A mesh dimension is below what the case needs.
    #[error("load case {case} needs {axis} >= {min}, got {got}")]
    TooSmall {
        /// The case.
        case: &'static str,
        /// `"nelx"`, `"nely"` or `"nelz"`.
        axis: &'static str,
        /// The smallest accepted value.
        min: usize,
        /// The value given.
        got: usize,
    },
    /// The mesh has more than [`crate::grid::MAX_ELEMENTS`] elements or its
    /// degrees of freedom overflow 32-bit indices.
    #[error("mesh {0} x {1} x {2} is too large")]
    TooLarge(usize, usize, usize),
}

/// Default mesh of each case (nx, ny, nz), before overrides.
pub fn default_dims(name: &str) -> Option<[usize; 3]> {
    Some(match name {
        // The paper's MBB mesh (section 4.2).
        "mbb" => [60, 8, 1],
        "cantilever" => [60, 30, 1],
        "lbracket" => [60, 60, 1],
        // About 100 k hexahedra is the documented large size; the default
        // stays quick.
        "3d" => [40, 10, 10],
        _ => return None,
    })
}

impl Problem {
    /// A built-in case: `mbb`, `cantilever`, `lbracket` or `3d`, on
    /// `dims` elements (see [`default_dims`]). For the plane stress cases
    /// `dims[2]` is the number of extruded layers of the output field.
    pub fn by_name(name: &str, dims: [usize; 3]) -> Result<Self, ProblemError> {
        let [nx, ny, nz] = dims;
        let big = nx
            .checked_mul(ny)
            .and_then(|c| c.checked_mul(nz))
            .is_none_or(|c| c > crate::grid::MAX_ELEMENTS)
            || (nx + 1) * (ny + 1) * (nz + 1) * 3 > u32::MAX as usize / 2;
        if big {
            return Err(ProblemError::TooLarge(nx, ny, nz));
        }
        match name {
            "mbb" => Self::mbb(nx, ny, nz),
            "cantilever" => Self::cantilever(nx, ny, nz),
            "lbracket" => Self::lbracket(nx, ny, nz),
            "3d" => Self::cantilever_3d(nx, ny, nz),
            _ => Err(ProblemError::Unknown {
                name: name.to_owned(),
            }),
        }
    }

    /// Elements of the finite element mesh (`nx·ny` for plane stress).
    pub fn element_count(&self) -> usize {
        let [nx, ny, nz] = self.dims;
        nx * ny * nz
    }

    /// Spatial dimension of the analysis (2 or 3).
    pub fn dim(&self) -> usize {
        match self.analysis {
            Analysis::PlaneStress { .. } => 2,
            Analysis::Solid => 3,
        }
    }

    /// Nodes of the mesh.
    pub fn node_count(&self) -> usize {
        let [nx, ny, nz] = self.dims;
        match self.analysis {
            Analysis::PlaneStress { .. } => (nx + 1) * (ny + 1),
            Analysis::Solid => (nx + 1) * (ny + 1) * (nz + 1),
        }
    }

    /// Degrees of freedom of the mesh.
    pub fn dof_count(&self) -> usize {
        self.dim() * self.node_count()
    }

    fn check(
        case: &'static str,
        axis: &'static str,
        got: usize,
        min: usize,
    ) -> Result<(), ProblemError> {
        if got < min {
            return Err(ProblemError::TooSmall {
                case,
                axis,
                min,
                got,
            });
        }
        Ok(())
    }

    fn plane(nx: usize, ny: usize, layers: usize) -> Self {
        Self {
            analysis: Analysis::PlaneStress { layers },
            dims: [nx, ny, 1],
            fixed: Vec::new(),
            loads: Vec::new(),
            passive_void: vec![false; nx * ny],
            default_volume_fraction: 0.5,
        }
    }

    /// The MBB beam as the planner's beam-theory case builds it (the full
    /// beam, [`crate::cases`]): simply supported at the bottom corners (pin
    /// at `x = 0`, roller at `x = L`) with a downward unit load at mid-span
    /// on the top. The default volume fraction 208/480 is the paper's solid
    /// volume on its 60 × 8 mesh. An odd `nx` puts the load on the node left
    /// of the middle.
    pub fn mbb(nx: usize, ny: usize, layers: usize) -> Result<Self, ProblemError> {
        Self::check("mbb", "nelx", nx, 2)?;
        Self::check("mbb", "nely", ny, 1)?;
        Self::check("mbb", "nelz", layers, 1)?;
        let mut p = Self::plane(nx, ny, layers);
        let node = |ix: usize, iy: usize| ix + (nx + 1) * iy;
        p.fixed = vec![2 * node(0, 0), 2 * node(0, 0) + 1, 2 * node(nx, 0) + 1];
        p.loads = vec![(2 * node(nx / 2, ny) + 1, -1.0)];
        p.default_volume_fraction = 208.0 / 480.0;
        Ok(p)
    }

    /// The classic cantilever: left edge clamped, downward unit load at the
    /// middle of the right edge (the node below the middle for odd `ny`).
    pub fn cantilever(nx: usize, ny: usize, layers: usize) -> Result<Self, ProblemError> {
        Self::check("cantilever", "nelx", nx, 1)?;
        Self::check("cantilever", "nely", ny, 1)?;
        Self::check("cantilever", "nelz", layers, 1)?;
        let mut p = Self::plane(nx, ny, layers);
        let node = |ix: usize, iy: usize| ix + (nx + 1) * iy;
        p.fixed = (0..=ny)
            .flat_map(|iy| [2 * node(0, iy), 2 * node(0, iy) + 1])
            .collect();
        p.loads = vec![(2 * node(nx, ny / 2) + 1, -1.0)];
        p.default_volume_fraction = 0.4;
        Ok(p)
    }

    /// The L-bracket: an `nx × ny` square with the top-right region
    /// `ix ≥ 0.4·nx, iy ≥ 0.4·ny` passive void, so a vertical arm on the left
    /// and a horizontal arm at the bottom remain. The top edge of the
    /// vertical arm is clamped; the unit load pulls the tip of the horizontal
    /// arm (the middle node of its right edge) downward. This is the standard
    /// TO benchmark; the paper's Fig. 1 draws a tensile load on each arm of
    /// the same shape without its supports.
    pub fn lbracket(nx: usize, ny: usize, layers: usize) -> Result<Self, ProblemError> {
        Self::check("lbracket", "nelx", nx, 5)?;
        Self::check("lbracket", "nely", ny, 5)?;
        Self::check("lbracket", "nelz", layers, 1)?;
        let mut p = Self::plane(nx, ny, layers);
        let (ax, ay) = (arm(nx), arm(ny));
        for iy in 0..ny {
            for ix in 0..nx {
                p.passive_void[ix + nx * iy] = ix >= ax && iy >= ay;
            }
        }
        let node = |ix: usize, iy: usize| ix + (nx + 1) * iy;
        p.fixed = (0..=ax)
            .flat_map(|ix| [2 * node(ix, ny), 2 * node(ix, ny) + 1])
            .collect();
        p.loads = vec![(2 * node(nx, ay / 2) + 1, -1.0)];
        p.default_volume_fraction = 0.4;
        Ok(p)
    }

    /// A 3-D cantilever under bending and torsion: the `x = 0` face clamped,
    /// a unit load in −z (out of the plane of the 2-D cases) spread over the
    /// nodes of the free end's front edge (`x = L`, `y = 0`), so it bends the
    /// beam in the XZ plane and, being eccentric about the beam's axis,
    /// twists it. Bending shear and torsion turn the principal directions out
    /// of the XY plane.
    pub fn cantilever_3d(nx: usize, ny: usize, nz: usize) -> Result<Self, ProblemError> {
        Self::check("3d", "nelx", nx, 1)?;
        Self::check("3d", "nely", ny, 1)?;
        Self::check("3d", "nelz", nz, 1)?;
        let node = |ix: usize, iy: usize, iz: usize| ix + (nx + 1) * (iy + (ny + 1) * iz);
        let mut fixed = Vec::new();
        for iz in 0..=nz {
            for iy in 0..=ny {
                let n = node(0, iy, iz);
                fixed.extend([3 * n, 3 * n + 1, 3 * n + 2]);
            }
        }
        let share = -1.0 / (nz + 1) as Real;
        let loads = (0..=nz)
            .map(|iz| (3 * node(nx, 0, iz) + 2, share))
            .collect();
        Ok(Self {
            analysis: Analysis::Solid,
            dims: [nx, ny, nz],
            fixed,
            loads,
            passive_void: vec![false; nx * ny * nz],
            default_volume_fraction: 0.3,
        })
    }
}

/// Width of an L-bracket arm: 40 % of the side, at least one element and
/// leaving at least one element of void.
fn arm(n: usize) -> usize {
    ((n as Real * 0.4).round() as usize).clamp(1, n - 1)
}
