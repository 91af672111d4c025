//! Built-in orientation fields: the paper's MBB beam designed by the built-in
//! topology optimiser (the default case), the same beam built from beam
//! theory, a uniform block and a genuinely 3-D benchmark field.
//!
//! Every field here is *computed* (by the optimiser or from formulas), never
//! drawn by hand, so it is reproducible bit for bit and its shape can be
//! reasoned about.
//!
//! # The MBB beam ([`mbb`], case `mbb`)
//!
//! The paper's grid (section 4.2): 60 × 8 × 1 elements of edge `e = 4`, so
//! the beam is 240 long, 32 deep and 4 thick, minimum corner at the origin,
//! designed by the built-in topology optimiser ([`crate::topopt`],
//! `vdpg optimize --case mbb` with default options: SIMP, volume fraction
//! 208/480, the paper's solid volume): its physical densities and, per
//! element, the principal stress direction of largest magnitude. Computed
//! once per process (about 0.2 s) and cached; deterministic (the same bits
//! whatever the thread count).
//!
//! # The beam-theory MBB beam ([`mbb_beam`], case `mbb-beam`)
//!
//! The built-in case before the optimiser existed, kept because its
//! orientations are known in closed form (tests and benchmarks compare
//! against it). Same grid, `L = 240`, `h = 32`; the geometry and
//! orientations come from elementary beam theory for a simply
//! supported beam with supports at the bottom corners (`x = 0` and `x = L`,
//! `y = 0`) and a point load `P` at mid-span on the top (`x = L/2`, `y = h`).
//!
//! 1. **Stress** at every element centre `(x, y)`, with `P = 1`, thickness
//!    `b = e` and `I = b·h³/12` (the scale of `P` and `I` changes no
//!    decision below, as every stress is proportional to `P/I`):
//!
//!    ```text
//!    M(x)  = P·x/2            for x ≤ L/2,   P·(L − x)/2 beyond (symmetric)
//!    V(x)  = +P/2             for x < L/2,   −P/2 beyond
//!    σx    = −M(x)·(y − h/2)/I                (compression on top)
//!    τxy   =  V(x)·(h²/4 − (y − h/2)²)/(2I)
//!    σy    =  0
//!    ```
//!
//! 2. **Mild smoothing.** Beam theory is only an approximation near the
//!    supports and the load, where the real stress is concentrated, and its
//!    principal directions swing quickly there. Each stress component
//!    (σx, σy, τxy, not the directions, so that no sign ambiguity arises) is
//!    replaced by a cone-filtered average over the neighbouring elements,
//!    the filter topology optimisers use for densities: weight
//!    `w = max(0, r − d)` for an element at centre distance `d` (in elements)
//!    with `r = 1.5`, i.e. 1.5 for the element itself, 0.5 for its four edge
//!    neighbours and `1.5 − √2 ≈ 0.086` for its four diagonal ones,
//!    normalised by the sum of the weights present in the grid.
//!
//! 3. **Orientation** of each element: the in-plane (`z = 0`) unit direction
//!    of the principal stress of largest magnitude of the smoothed tensor,
//!    `σ₁,₂ = (σx + σy)/2 ± √(((σx − σy)/2)² + τxy²)`, whose direction is at
//!    `θ = ½·atan2(2τxy, σx − σy)` for σ₁ and `θ + 90°` for σ₂.
//!
//! 4. **Geometry.** The beam keeps [`MBB_SOLID_ELEMENTS`] = 208 solid
//!    elements, the paper's solid volume 13312 = 208 · 4³. The brief rule is:
//!    force solid the support elements (`(0, 0)` and `(59, 0)`) and the
//!    elements under the load (`(29, 7)` and `(30, 7)`, as `x = L/2` is their
//!    common face), then add the elements of highest von Mises stress
//!    `σvm = √(σx² − σx·σy + σy² + 3τxy²)`. That plain rule fails: bending
//!    stress dominates, so it keeps two flanges (top and bottom, thickening
//!    towards mid-span) with nothing between them, and the supports are not
//!    connected to the load (a test checks this). The construction therefore
//!    forces the classic **strut-and-tie** load path of a simply supported
//!    beam under a central point load as well: two straight compression struts
//!    from the load point `(L/2, h)` to the support points `(0, 0)` and
//!    `(L, 0)` and a tension tie along the bottom row between the supports.
//!    A strut occupies, in each column of elements it crosses, every element
//!    whose `y` range meets the segment over that column (its column-wise
//!    cover, which is 4-connected); the right strut is the mirror image of the
//!    left one. The remaining solid elements are chosen by descending smoothed
//!    von Mises stress in mirror pairs `(ix, iy)` / `(nx − 1 − ix, iy)`, so the
//!    beam is exactly symmetric about mid-span; ties are broken by ascending
//!    `iy`, then `ix`. The result is a tied arch whose flanges thicken towards
//!    mid-span, with holes between the arch, the flanges and the tie, all in
//!    one 6-connected piece (tests check connectivity).
//!
//! 5. **Densities** increase with the smoothed von Mises stress: solid
//!    elements get `0.5 + 0.5·t` and void ones `0.001 + 0.449·t`, where `t` in
//!    `[0, 1]` is the stress normalised linearly between the smallest and the
//!    largest stress of the solid (respectively void) elements. So at the
//!    default threshold 0.5 exactly the 208 chosen elements are solid, and the
//!    "densest neighbour" rule of node mapping sees real variety. A higher
//!    threshold passed to [`mbb_beam`] keeps fewer elements (the least stressed
//!    solid ones go first); a lower one turns the most stressed void elements
//!    solid.
//!
//! # The benchmark field ([`bench3d`])
//!
//! A box of `nx × ny × nz` elements of edge `e` (extent `Lx × Ly × Lz`), with
//! local element centres `c = (ix + ½, iy + ½, iz + ½)·e`:
//!
//! * **voids** (when `nx ≥ 4` and `ny ≥ 4`; smaller grids stay full): a
//!   cylindrical hole through the whole height, axis parallel to z through
//!   `(0.3·Lx, 0.5·Ly)`, radius `0.25·min(Lx, Ly)`; and two spherical voids of
//!   radius `0.35·min(Ly, Lz)` centred at `(0.62·Lx, 0.3·Ly, 0.5·Lz)` and
//!   `(0.82·Lx, 0.7·Ly, 0.5·Lz)`. An element is void when its centre lies
//!   inside any of them;
//! * **densities**: void elements 0; solid elements
//!   `1 − 0.4·exp(−s/(2e))`, where `s` is the distance from the centre to the
//!   nearest void surface (so density varies from about 0.6 next to a hole to
//!   1 far from it);
//! * **orientations** (every element, void ones too): the twisting field
//!   `normalize(cos(a·z), sin(a·z), b·sin(c·x))` with `a = π/(2·Lz)` (the
//!   in-plane part turns by 90° from bottom to top; a half turn would bring a
//!   bi-directional field back to where it started), `b = 0.5` and
//!   `c = 2π/Lx`, evaluated at the centre. Its directions leave the XY plane
//!   by up to `atan(0.5) ≈ 27°`.
//!
//! The benches use [`BENCH3D_DIMS`] with element size 1.
//!
//! # The block ([`block`])
//!
//! A fully solid box (density 1 everywhere) with one uniform orientation,
//! for tests.

use crate::field::{FieldError, OrientationField, DEFAULT_SOLID_THRESHOLD};
use crate::grid::Grid;
use crate::{Real, Vec3};
use thiserror::Error;

/// Names accepted by [`by_name`].
pub const CASE_NAMES: &[&str] = &[
    "mbb",
    "mbb-beam",
    "mbb-thick",
    "mbb-plate",
    "block",
    "bench3d",
    "ramp",
];

/// Elements of the MBB beam along x, y and z (the paper's mesh).
pub const MBB_DIMS: [usize; 3] = [60, 8, 1];

/// Element edge length of the MBB beam.
pub const MBB_ELEMENT_SIZE: Real = 4.0;

/// Solid elements of the beam-theory MBB beam ([`mbb_beam`]) at the default
/// threshold; times `e³` this is the paper's solid volume, 13312. The
/// optimiser's beam ([`mbb`]) has this volume fraction on average.
pub const MBB_SOLID_ELEMENTS: usize = 208;

/// Default size of [`bench3d`] used by the benches and by [`by_name`].
pub const BENCH3D_DIMS: [usize; 3] = [120, 60, 20];

/// Default size of [`block`] used by [`by_name`] (element size 1,
/// orientation +x).
pub const BLOCK_DIMS: [usize; 3] = [20, 10, 2];

/// Size of the `ramp` case of [`by_name`]: a solid block (element size 1)
/// whose every orientation climbs along +x at [`RAMP_SLOPE_DEGREES`], a
/// volumetric case with steep roads throughout.
pub const RAMP_DIMS: [usize; 3] = [16, 8, 6];

/// Slope of the `ramp` case's orientations from the XY plane (degrees).
pub const RAMP_SLOPE_DEGREES: Real = 35.0;

/// Why [`by_name`] could not produce a case.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CaseError {
    /// The name is not one of [`CASE_NAMES`].
    #[error("unknown case {name:?}; known cases: {}", CASE_NAMES.join(", "))]
    Unknown {
        /// The name asked for.
        name: String,
    },
    /// The case was built but its field was refused (for instance a solid
    /// threshold outside `(0, 1]`).
    #[error("case {name} could not be built")]
    Field {
        /// The case's name.
        name: &'static str,
        /// What the field validation said.
        #[source]
        source: FieldError,
    },
}

/// A built-in case by name, for the command line: `mbb` ([`mbb`], the
/// optimiser's beam), `mbb-beam` ([`mbb_beam`]), `block` ([`block`] of
/// [`BLOCK_DIMS`], element size 1, orientation +x), `bench3d`
/// ([`bench3d`] of [`BENCH3D_DIMS`], element size 1) or `ramp` (a block of
/// [`RAMP_DIMS`] oriented at [`RAMP_SLOPE_DEGREES`] up along +x). Names are matched
/// exactly. Every case is built with `solid_threshold`.
pub fn by_name(name: &str, solid_threshold: Real) -> Result<OrientationField, CaseError> {
    let (case, result): (&'static str, _) = match name {
        "mbb" => ("mbb", mbb(solid_threshold)),
        "mbb-beam" => ("mbb-beam", mbb_beam(solid_threshold)),
        "mbb-thick" => ("mbb-thick", mbb_thick(solid_threshold)),
        "mbb-plate" => ("mbb-plate", mbb_plate(solid_threshold)),
        "block" => {
            let [nx, ny, nz] = BLOCK_DIMS;
            (
                "block",
                block_with(nx, ny, nz, 1.0, Vec3::X, solid_threshold),
            )
        }
        "ramp" => {
            let [nx, ny, nz] = RAMP_DIMS;
            let a = RAMP_SLOPE_DEGREES.to_radians();
            (
                "ramp",
                block_with(
                    nx,
                    ny,
                    nz,
                    1.0,
                    Vec3::new(a.cos(), 0.0, a.sin()),
                    solid_threshold,
                ),
            )
        }
        "bench3d" => {
            let [nx, ny, nz] = BENCH3D_DIMS;
            ("bench3d", bench3d_with(nx, ny, nz, 1.0, solid_threshold))
        }
        _ => {
            return Err(CaseError::Unknown {
                name: name.to_owned(),
            })
        }
    };
    result.map_err(|source| CaseError::Field { name: case, source })
}

/// A fully solid box (density 1) of `nx × ny × nz` elements of edge
/// `element_size` at the origin, every element oriented along `direction`
/// (normalised; it must be finite and non-zero). Uses the default solid
/// threshold.
pub fn block(
    nx: usize,
    ny: usize,
    nz: usize,
    element_size: Real,
    direction: Vec3,
) -> Result<OrientationField, FieldError> {
    block_with(nx, ny, nz, element_size, direction, DEFAULT_SOLID_THRESHOLD)
}

fn block_with(
    nx: usize,
    ny: usize,
    nz: usize,
    element_size: Real,
    direction: Vec3,
    solid_threshold: Real,
) -> Result<OrientationField, FieldError> {
    let grid = Grid::new(nx, ny, nz, element_size, Vec3::ZERO)?;
    let n = grid.element_count();
    OrientationField::new(grid, vec![1.0; n], vec![direction; n], solid_threshold)
}

/// The 3-D benchmark field described in the [module documentation](self): a
/// box with a cylindrical hole and two spherical voids and a twisting
/// orientation field that leaves the XY plane. Uses the default solid
/// threshold.
pub fn bench3d(
    nx: usize,
    ny: usize,
    nz: usize,
    element_size: Real,
) -> Result<OrientationField, FieldError> {
    bench3d_with(nx, ny, nz, element_size, DEFAULT_SOLID_THRESHOLD)
}

fn bench3d_with(
    nx: usize,
    ny: usize,
    nz: usize,
    element_size: Real,
    solid_threshold: Real,
) -> Result<OrientationField, FieldError> {
    use std::f64::consts::PI;
    let grid = Grid::new(nx, ny, nz, element_size, Vec3::ZERO)?;
    let ext = grid.extent();
    let e = element_size;
    let holes = nx >= 4 && ny >= 4;
    let cyl_axis = (0.3 * ext.x, 0.5 * ext.y);
    let cyl_r = 0.25 * ext.x.min(ext.y);
    let sph_r = 0.35 * ext.y.min(ext.z);
    let spheres = [
        Vec3::new(0.62 * ext.x, 0.3 * ext.y, 0.5 * ext.z),
        Vec3::new(0.82 * ext.x, 0.7 * ext.y, 0.5 * ext.z),
    ];
    let (a, b, c) = (PI / (2.0 * ext.z), 0.5, 2.0 * PI / ext.x);
    let n = grid.element_count();
    let mut densities = Vec::with_capacity(n);
    let mut orientations = Vec::with_capacity(n);
    for i in 0..n {
        let p = grid.element_center_local(grid.element_coords(i));
        // Signed distance to the void surfaces: positive in the solid.
        let s = if holes {
            let cyl = (p.x - cyl_axis.0).hypot(p.y - cyl_axis.1) - cyl_r;
            spheres
                .iter()
                .map(|&q| p.distance(q) - sph_r)
                .fold(cyl, Real::min)
        } else {
            Real::INFINITY
        };
        densities.push(if s > 0.0 {
            1.0 - 0.4 * (-s / (2.0 * e)).exp()
        } else {
            0.0
        });
        orientations.push(Vec3::new(
            (a * p.z).cos(),
            (a * p.z).sin(),
            b * (c * p.x).sin(),
        ));
    }
    OrientationField::new(grid, densities, orientations, solid_threshold)
}

/// The paper's MBB beam (60 × 8 × 1 elements of edge 4), built from beam
/// theory as described in the [module documentation](self). At the default
/// threshold 0.5 exactly [`MBB_SOLID_ELEMENTS`] elements are solid.
pub fn mbb_beam(solid_threshold: Real) -> Result<OrientationField, FieldError> {
    let [nx, ny, nz] = MBB_DIMS;
    let grid = Grid::new(nx, ny, nz, MBB_ELEMENT_SIZE, Vec3::ZERO)?;
    let model = MbbModel::new(nx, ny, MBB_ELEMENT_SIZE);
    let forced = model.load_path();
    let solid = model.select_solid(&forced, MBB_SOLID_ELEMENTS);
    let vm: Vec<Real> = model.stress.iter().map(von_mises).collect();
    let range = |want: bool| {
        vm.iter()
            .zip(&solid)
            .filter(|&(_, &s)| s == want)
            .fold((Real::INFINITY, Real::NEG_INFINITY), |(lo, hi), (&v, _)| {
                (lo.min(v), hi.max(v))
            })
    };
    let (solid_range, void_range) = (range(true), range(false));
    let unit = |v: Real, (lo, hi): (Real, Real)| {
        if hi > lo {
            ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let densities = vm
        .iter()
        .zip(&solid)
        .map(|(&v, &s)| {
            if s {
                0.5 + 0.5 * unit(v, solid_range)
            } else {
                0.001 + 0.449 * unit(v, void_range)
            }
        })
        .collect();
    let orientations = model.stress.iter().map(principal_direction).collect();
    OrientationField::new(grid, densities, orientations, solid_threshold)
}

/// [`mbb`]'s design on 1 mm elements, four through its 4 mm thickness
/// (240 × 32 × 4): every element of the optimiser's 60 × 8 × 1 grid of
/// 4 mm elements becomes 4 × 4 × 4 elements with its density and
/// orientation. The same part as [`mbb`], meshed the way a part several
/// elements thick is (the layer lattice must not depend on the mesh).
pub fn mbb_thick(solid_threshold: Real) -> Result<OrientationField, FieldError> {
    refine(&mbb(solid_threshold)?, [4, 4, 4])
}

/// A thin plate: [`mbb`]'s outline 1 mm thick on 1 mm elements
/// (240 × 32 × 1), each 4 mm element of the design split 4 × 4 in plane.
/// A slicer prints it as two layers of 0.5 mm.
pub fn mbb_plate(solid_threshold: Real) -> Result<OrientationField, FieldError> {
    refine(&mbb(solid_threshold)?, [4, 4, 1])
}

/// `field` with every element split into `k[0] × k[1] × k[2]` elements of
/// edge `e / k[0]` (`k[0] == k[1]`), each with its parent's density and
/// orientation; a `k[2]` below `k[0]` makes the part thinner by `k[2] / k[0]`.
fn refine(field: &OrientationField, k: [usize; 3]) -> Result<OrientationField, FieldError> {
    let g = field.grid();
    let [nx, ny, nz] = g.dims();
    let grid = Grid::new(
        nx * k[0],
        ny * k[1],
        nz * k[2],
        g.element_size() / k[0] as Real,
        g.origin(),
    )?;
    let n = grid.element_count();
    let (mut dens, mut orients) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n {
        let [x, y, z] = grid.element_coords(i);
        let parent = g.element_index(x / k[0], y / k[1], z / k[2]);
        dens.push(field.densities()[parent]);
        orients.push(field.orientations()[parent]);
    }
    OrientationField::new(grid, dens, orients, field.solid_threshold())
}

/// The paper's MBB beam (60 × 8 × 1 elements of edge 4) designed by the
/// built-in topology optimiser, as described in the
/// [module documentation](self): `vdpg optimize --case mbb` run in place
/// (once per process, then cached), its field built with `solid_threshold`.
///
/// # Panics
///
/// Only if the optimiser refuses its own fixed, valid problem (a bug).
pub fn mbb(solid_threshold: Real) -> Result<OrientationField, FieldError> {
    use crate::topopt::{optimize, Options, Problem};
    use std::sync::OnceLock;
    // The densities and orientations do not depend on the threshold.
    static DESIGN: OnceLock<OrientationField> = OnceLock::new();
    let design = DESIGN.get_or_init(|| {
        let [nx, ny, nz] = MBB_DIMS;
        let problem = Problem::mbb(nx, ny, nz).expect("the MBB mesh is valid");
        let outcome = optimize(&problem, &Options::default(), &mut |_| {})
            .expect("the built-in MBB problem is valid and supported");
        outcome
            .field(MBB_ELEMENT_SIZE, DEFAULT_SOLID_THRESHOLD)
            .expect("the optimiser's MBB field is valid")
    });
    OrientationField::new(
        *design.grid(),
        design.densities().to_vec(),
        design.orientations().to_vec(),
        solid_threshold,
    )
}

/// Plane stress `[σx, σy, τxy]`.
type Stress = [Real; 3];

/// The beam-theory model behind [`mbb_beam`], on an `nx × ny` layer of elements.
struct MbbModel {
    nx: usize,
    ny: usize,
    e: Real,
    /// Smoothed stress at each element centre, flat index `ix + nx·iy`.
    stress: Vec<Stress>,
}

impl MbbModel {
    fn new(nx: usize, ny: usize, e: Real) -> Self {
        let (l, h) = (nx as Real * e, ny as Real * e);
        let p = 1.0;
        let inertia = e * h.powi(3) / 12.0;
        let raw: Vec<Stress> = (0..nx * ny)
            .map(|i| {
                let x = ((i % nx) as Real + 0.5) * e;
                let y = ((i / nx) as Real + 0.5) * e;
                let m = if x <= l / 2.0 {
                    p * x / 2.0
                } else {
                    p * (l - x) / 2.0
                };
                let v = if x < l / 2.0 { p / 2.0 } else { -p / 2.0 };
                let yc = y - h / 2.0;
                [
                    -m * yc / inertia,
                    0.0,
                    v * (h * h / 4.0 - yc * yc) / (2.0 * inertia),
                ]
            })
            .collect();
        let stress = cone_filter(&raw, nx, ny, 1.5);
        Self { nx, ny, e, stress }
    }

    fn index(&self, ix: usize, iy: usize) -> usize {
        ix + self.nx * iy
    }

    /// Support elements: the bottom corners.
    fn supports(&self) -> [usize; 2] {
        [self.index(0, 0), self.index(self.nx - 1, 0)]
    }

    /// Elements under the load: the top elements whose x range contains
    /// `L/2` (two when `nx` is even).
    fn load(&self) -> [usize; 2] {
        let top = self.ny - 1;
        [
            self.index((self.nx - 1) / 2, top),
            self.index(self.nx / 2, top),
        ]
    }

    /// Supports and load only: the brief's plain rule.
    fn anchors(&self) -> Vec<bool> {
        let mut forced = vec![false; self.nx * self.ny];
        for i in self.supports().into_iter().chain(self.load()) {
            forced[i] = true;
        }
        forced
    }

    /// Anchors plus the strut-and-tie load path: both struts (the left one
    /// rasterised column by column, the right one its mirror image) and the
    /// bottom tie.
    fn load_path(&self) -> Vec<bool> {
        let mut forced = self.anchors();
        let (half_l, h) = (self.nx as Real * self.e / 2.0, self.ny as Real * self.e);
        let row_of = |y: Real| ((y / self.e).floor().max(0.0) as usize).min(self.ny - 1);
        let strut_y = |x: Real| h * x.min(half_l) / half_l;
        for ix in 0..self.nx.div_ceil(2) {
            let x0 = ix as Real * self.e;
            let (lo, hi) = (row_of(strut_y(x0)), row_of(strut_y(x0 + self.e)));
            for iy in lo..=hi {
                forced[self.index(ix, iy)] = true;
                forced[self.index(self.nx - 1 - ix, iy)] = true;
            }
        }
        for ix in 0..self.nx {
            forced[self.index(ix, 0)] = true;
        }
        forced
    }

    /// `forced` plus the most stressed other elements, in mirror pairs, up to
    /// `count` solid elements (or all of them).
    fn select_solid(&self, forced: &[bool], count: usize) -> Vec<bool> {
        let mut solid = forced.to_vec();
        let mut have = solid.iter().filter(|&&s| s).count();
        let vm: Vec<Real> = self.stress.iter().map(von_mises).collect();
        let mut candidates: Vec<(usize, usize)> = (0..self.ny)
            .flat_map(|iy| (0..self.nx.div_ceil(2)).map(move |ix| (ix, iy)))
            .filter(|&(ix, iy)| !solid[self.index(ix, iy)])
            .collect();
        candidates.sort_by(|&(ax, ay), &(bx, by)| {
            vm[self.index(bx, by)]
                .total_cmp(&vm[self.index(ax, ay)])
                .then(ay.cmp(&by))
                .then(ax.cmp(&bx))
        });
        for (ix, iy) in candidates {
            if have >= count {
                break;
            }
            let mirror = self.index(self.nx - 1 - ix, iy);
            let own = self.index(ix, iy);
            let pair = if mirror == own || solid[mirror] { 1 } else { 2 };
            if have + pair > count {
                // One slot left: take the element itself, breaking symmetry
                // (never happens for the MBB beam, whose forced set and count
                // are both even).
                solid[own] = true;
                have += 1;
                continue;
            }
            solid[own] = true;
            solid[mirror] = true;
            have += pair;
        }
        solid
    }

    /// Whether a 4-neighbour flood fill (6-neighbour in 3-D, the layer being
    /// one element thick) through `solid` from the first load element reaches
    /// both supports.
    #[cfg(test)]
    fn connected(&self, solid: &[bool]) -> bool {
        let reached = flood_fill(solid, self.nx, self.ny, self.load()[0]);
        self.supports().iter().all(|&s| reached[s])
    }
}

/// Elements reachable from `start` through edge-adjacent solid elements.
#[cfg(test)]
fn flood_fill(solid: &[bool], nx: usize, ny: usize, start: usize) -> Vec<bool> {
    let mut seen = vec![false; solid.len()];
    if !solid[start] {
        return seen;
    }
    let mut stack = vec![start];
    seen[start] = true;
    while let Some(i) = stack.pop() {
        let (x, y) = (i % nx, i / nx);
        let mut visit = |j: usize| {
            if solid[j] && !seen[j] {
                seen[j] = true;
                stack.push(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < nx {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - nx);
        }
        if y + 1 < ny {
            visit(i + nx);
        }
    }
    seen
}

/// Cone filter of radius `r` elements over an `nx × ny` layer.
fn cone_filter(raw: &[Stress], nx: usize, ny: usize, r: Real) -> Vec<Stress> {
    let reach = r.floor() as isize;
    (0..nx * ny)
        .map(|i| {
            let (x, y) = ((i % nx) as isize, (i / nx) as isize);
            let mut acc = [0.0; 3];
            let mut total = 0.0;
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (qx, qy) = (x + dx, y + dy);
                    if qx < 0 || qy < 0 || qx >= nx as isize || qy >= ny as isize {
                        continue;
                    }
                    let w = r - ((dx * dx + dy * dy) as Real).sqrt();
                    if w <= 0.0 {
                        continue;
                    }
                    let s = raw[qx as usize + nx * qy as usize];
                    for (a, v) in acc.iter_mut().zip(s) {
                        *a += w * v;
                    }
                    total += w;
                }
            }
            acc.map(|a| a / total)
        })
        .collect()
}

/// Von Mises stress of a plane stress state.
fn von_mises([sx, sy, t]: &Stress) -> Real {
    (sx * sx - sx * sy + sy * sy + 3.0 * t * t).sqrt()
}

/// Unit in-plane direction of the principal stress of largest magnitude
/// (+x for a zero tensor).
fn principal_direction(&[sx, sy, t]: &Stress) -> Vec3 {
    let centre = (sx + sy) / 2.0;
    let radius = ((sx - sy) / 2.0).hypot(t);
    if radius == 0.0 {
        return Vec3::X;
    }
    let theta1 = 0.5 * (2.0 * t).atan2(sx - sy);
    let s1 = centre + radius;
    let s2 = centre - radius;
    let theta = if s1.abs() >= s2.abs() {
        theta1
    } else {
        theta1 + std::f64::consts::FRAC_PI_2
    };
    Vec3::new(theta.cos(), theta.sin(), 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solid_mask(f: &OrientationField) -> Vec<bool> {
        (0..f.grid().element_count())
            .map(|i| f.is_solid(i))
            .collect()
    }

    #[test]
    fn mbb_beam_matches_the_paper() {
        let f = mbb_beam(DEFAULT_SOLID_THRESHOLD).unwrap();
        assert_eq!(f.grid().dims(), MBB_DIMS);
        assert_eq!(f.grid().element_count(), 480);
        assert_eq!(f.grid().element_size(), 4.0);
        assert_eq!(f.grid().origin(), Vec3::ZERO);
        assert_eq!(f.solid_count(), 208);
        assert_eq!(f.solid_volume(), 13312.0);
        for &o in f.orientations() {
            assert!((o.length() - 1.0).abs() < 1e-12, "{o}");
            assert_eq!(o.z, 0.0);
        }
        for (i, &d) in f.densities().iter().enumerate() {
            if f.is_solid(i) {
                assert!((0.5..=1.0).contains(&d), "{i}: {d}");
            } else {
                assert!((0.001..0.5).contains(&d), "{i}: {d}");
            }
        }
        // Real variety among the solid densities.
        let mut distinct: Vec<u64> = (0..480)
            .filter(|&i| f.is_solid(i))
            .map(|i| f.densities()[i].to_bits())
            .collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert!(distinct.len() > 50, "{}", distinct.len());
    }

    #[test]
    fn mbb_beam_load_path_is_connected_and_in_one_piece() {
        let f = mbb_beam(DEFAULT_SOLID_THRESHOLD).unwrap();
        let solid = solid_mask(&f);
        let model = MbbModel::new(60, 8, 4.0);
        for i in model.supports().into_iter().chain(model.load()) {
            assert!(solid[i], "anchor {i} is not solid");
        }
        assert!(model.connected(&solid));
        let reached = flood_fill(&solid, 60, 8, model.load()[0]);
        assert_eq!(reached.iter().filter(|&&r| r).count(), 208, "islands");
    }

    #[test]
    fn plain_rule_is_disconnected_so_the_load_path_is_needed() {
        // Documents why the construction forces a strut-and-tie load path.
        let model = MbbModel::new(60, 8, 4.0);
        let plain = model.select_solid(&model.anchors(), MBB_SOLID_ELEMENTS);
        assert_eq!(plain.iter().filter(|&&s| s).count(), 208);
        assert!(!model.connected(&plain));
    }

    #[test]
    fn mbb_beam_is_symmetric_and_has_holes() {
        let f = mbb_beam(DEFAULT_SOLID_THRESHOLD).unwrap();
        let g = *f.grid();
        for iy in 0..8 {
            for ix in 0..60 {
                let (a, b) = (g.element_index(ix, iy, 0), g.element_index(59 - ix, iy, 0));
                assert_eq!(f.is_solid(a), f.is_solid(b), "({ix}, {iy})");
            }
        }
        // Holes: void regions not reachable from the grid boundary.
        let void: Vec<bool> = (0..480).map(|i| !f.is_solid(i)).collect();
        let mut outside = vec![false; 480];
        for i in 0..480 {
            let (x, y) = (i % 60, i / 60);
            if void[i] && !outside[i] && (x == 0 || x == 59 || y == 0 || y == 7) {
                for (j, r) in flood_fill(&void, 60, 8, i).into_iter().enumerate() {
                    outside[j] |= r;
                }
            }
        }
        let holes = (0..480).filter(|&i| void[i] && !outside[i]).count();
        assert!(holes > 20, "{holes} hole elements");
    }

    #[test]
    fn mbb_beam_orientations_follow_beam_theory() {
        let f = mbb_beam(DEFAULT_SOLID_THRESHOLD).unwrap();
        let g = *f.grid();
        // Outer fibres at mid-span: bending dominates, direction along x.
        let o = f.orientations()[g.element_index(29, 7, 0)];
        assert!(o.x.abs() > 0.99, "{o}");
        // Neutral axis near a support: shear dominates, direction near 45°.
        let o = f.orientations()[g.element_index(1, 3, 0)];
        assert!((o.x.abs() - o.y.abs()).abs() < 0.3, "{o}");
    }

    #[test]
    fn mbb_beam_is_deterministic_and_threshold_matters() {
        assert_eq!(mbb_beam(0.5).unwrap(), mbb_beam(0.5).unwrap());
        assert!(mbb_beam(0.8).unwrap().solid_count() < 208);
        assert!(mbb_beam(0.2).unwrap().solid_count() > 208);
        assert!(matches!(mbb_beam(0.0), Err(FieldError::BadThreshold(_))));
    }

    #[test]
    fn principal_direction_picks_the_largest_magnitude() {
        let d = principal_direction(&[-5.0, 1.0, 0.0]);
        assert!((d - Vec3::X).length() < 1e-12 || (d + Vec3::X).length() < 1e-12);
        let d = principal_direction(&[1.0, -5.0, 0.0]);
        assert!(d.x.abs() < 1e-12 && (d.y.abs() - 1.0).abs() < 1e-12, "{d}");
        let d = principal_direction(&[0.0, 0.0, 2.0]);
        assert!((d.x - d.y).abs() < 1e-12, "{d}");
        assert_eq!(principal_direction(&[0.0; 3]), Vec3::X);
    }

    #[test]
    fn mbb_is_the_papers_grid_with_a_symmetric_optimised_design() {
        let f = mbb(0.5).unwrap();
        assert_eq!(f.grid().dims(), MBB_DIMS);
        assert_eq!(f.grid().element_size(), MBB_ELEMENT_SIZE);
        // Close to the paper's 208 solid elements (the volume constraint is
        // on densities, not on the thresholded count).
        let solid = f.solid_count();
        assert!((180..=240).contains(&solid), "{solid}");
        for iy in 0..8 {
            for ix in 0..60 {
                let (a, b) = (ix + 60 * iy, 59 - ix + 60 * iy);
                assert!((f.densities()[a] - f.densities()[b]).abs() < 1e-6);
            }
        }
        // The supports and the load point are solid.
        for i in [0, 59, 29 + 60 * 7, 30 + 60 * 7] {
            assert!(f.is_solid(i), "{i}");
        }
    }

    #[test]
    fn block_is_uniform_and_solid() {
        let f = block(3, 2, 2, 0.5, Vec3::new(0.0, 2.0, 0.0)).unwrap();
        assert_eq!(f.solid_count(), 12);
        assert!(f.orientations().iter().all(|&o| o == Vec3::Y));
        assert!(matches!(
            block(3, 2, 2, 0.5, Vec3::ZERO),
            Err(FieldError::ZeroOrientation { .. })
        ));
        assert!(matches!(
            block(0, 2, 2, 0.5, Vec3::X),
            Err(FieldError::Grid(_))
        ));
    }

    #[test]
    fn bench3d_is_three_dimensional_with_voids() {
        let [nx, ny, nz] = BENCH3D_DIMS;
        let f = bench3d(nx, ny, nz, 1.0).unwrap();
        let n = f.grid().element_count();
        assert_eq!(n, 144_000);
        let solid = f.solid_count();
        assert!(solid < n * 9 / 10 && solid > n / 2, "{solid} of {n}");
        let max_z = f
            .orientations()
            .iter()
            .map(|o| o.z.abs())
            .fold(0.0, Real::max);
        assert!(max_z > 0.4, "{max_z}");
        // The direction twists with height.
        let g = *f.grid();
        let low = f.orientations()[g.element_index(0, 0, 0)];
        let high = f.orientations()[g.element_index(0, 0, nz - 1)];
        assert!(low.dot(high).abs() < 0.5, "{low} {high}");
        // Tiny grids stay whole rather than failing.
        assert_eq!(bench3d(1, 1, 1, 1.0).unwrap().solid_count(), 1);
        assert_eq!(
            bench3d(5, 5, 5, 2.0).unwrap(),
            bench3d(5, 5, 5, 2.0).unwrap()
        );
    }

    #[test]
    fn by_name_knows_the_cases() {
        for &name in CASE_NAMES {
            let f = by_name(name, 0.5).unwrap();
            assert!(f.solid_count() > 0, "{name}");
        }
        assert_eq!(by_name("mbb", 0.5).unwrap(), mbb(0.5).unwrap());
        assert_eq!(by_name("mbb-beam", 0.5).unwrap(), mbb_beam(0.5).unwrap());
        // The cached design is rebuilt with the threshold asked for.
        assert!(mbb(0.9).unwrap().solid_count() < mbb(0.5).unwrap().solid_count());
        assert!(matches!(mbb(0.0), Err(FieldError::BadThreshold(_))));
        let e = by_name("mmb", 0.5).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("mmb")
                && msg.contains("mbb, mbb-beam, mbb-thick, mbb-plate, block, bench3d"),
            "{msg}"
        );
        let e = by_name("block", 1.5).unwrap_err();
        assert!(matches!(
            e,
            CaseError::Field {
                name: "block",
                source: FieldError::BadThreshold(_)
            }
        ));
    }
}
