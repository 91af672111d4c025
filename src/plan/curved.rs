//! Curved layers: a volumetric field planned as stacked surfaces a 3-axis
//! printer can print (the CurviSlicer line of work, driven by the
//! orientation field instead of the part's top surface).
//!
//! A volumetric plan's roads interleave in Z on a tilted hexagonal lattice:
//! most of them have nothing under them when printed bottom-up (docs/3d.md).
//! A curved-layer plan instead:
//!
//! 1. **Fits one height map** `f(x, y)` (bilinear on the grid's XY nodes)
//!    whose slope follows the field: the surface `z = c + f(x, y)` contains
//!    an element's direction `d` when `∇f·(d_x, d_y) = d_z`, so `f`
//!    minimises, over the solid elements, `Σ ρ (∇f·d_xy − d_z)²` plus
//!    [`CurvedSettings::smoothing`] times the squared change of slope from
//!    one element to the next (faer's sparse Cholesky). Its steepest slope
//!    is then scaled down to [`CurvedSettings::max_slope_deg`] if it
//!    exceeds it (uniformly, so the shape stays).
//! 2. **Flattens** the field: the map `(x, y, z) → (x, y, z − f(x, y))`
//!    turns the surfaces into planes. The flattened field is resampled on a
//!    grid of the same elements (each element takes the density of the
//!    original element its centre maps back into) with the orientations'
//!    XY projection, which is exactly the direction of `d`'s image
//!    projected onto the flat layers.
//! 3. **Plans it layered** ([`crate::layers`]): one lattice, contours and
//!    streamlines on flat layers in the flattened space, with every
//!    guarantee of a layered plan there.
//! 4. **Lifts** every polyline back, `z += f(x, y)`, resampled so no
//!    segment is longer than a quarter element (the surface is bilinear
//!    per element, so the lifted road follows it to well within 0.01 of an
//!    element).
//!
//! A road is then everywhere one layer height above the layer below, along
//! Z, and follows the field wherever the field lies in the fitted surface;
//! what it gives up is the angle between each element's direction and the
//! surface ([`CurvedInfo::tilt`]). Distances across layers shrink by up to
//! the cosine of the steepest slope, so the layered plan's `d_term` holds
//! across layers only to that factor ([`CurvedInfo::spacing_factor`]).

use crate::field::{FieldError, OrientationField};
use crate::grid::Grid;
use crate::layers::{Layout, Tilt};
use crate::params::PlanParams;
use crate::place::Progress;
use crate::plan::{plan_with, Plan};
use crate::{Real, Vec3};
use faer::sparse::{SparseColMat, Triplet};
use faer::Side;
use serde::Serialize;
use thiserror::Error;

/// Default steepest layer slope (degrees): with a 40° nozzle cone, a
/// road's neighbour uphill stays out of the cone a little beyond the tip
/// (a slope of `90° − α` would put all of it in).
pub const DEFAULT_MAX_SLOPE: Real = 35.0;

/// Default weight of the slope change between neighbouring elements.
pub const DEFAULT_SMOOTHING: Real = 1.0;

/// How the layer surface is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvedSettings {
    /// Steepest slope of the layers (degrees, in `(0, 60]`).
    pub max_slope_deg: Real,
    /// Weight of the squared change of slope between neighbouring elements
    /// against the squared misfit of one element's direction (`[0, 1000]`;
    /// 0 leaves the slope across the field's directions to a small
    /// gradient penalty alone).
    pub smoothing: Real,
}

impl Default for CurvedSettings {
    fn default() -> Self {
        Self {
            max_slope_deg: DEFAULT_MAX_SLOPE,
            smoothing: DEFAULT_SMOOTHING,
        }
    }
}

impl CurvedSettings {
    /// Checks the settings' ranges.
    pub fn validate(&self) -> Result<(), CurvedError> {
        if !(self.max_slope_deg > 0.0 && self.max_slope_deg <= 60.0) {
            return Err(CurvedError::Setting {
                key: "max_slope_deg",
                value: self.max_slope_deg,
                must: "in (0, 60] degrees",
            });
        }
        if !(0.0..=1000.0).contains(&self.smoothing) {
            return Err(CurvedError::Setting {
                key: "smoothing",
                value: self.smoothing,
                must: "in [0, 1000]",
            });
        }
        Ok(())
    }
}

/// Why a curved-layer plan was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CurvedError {
    /// A setting out of range.
    #[error("curved layers: {key} must be {must}, got {}", crate::model::Num(*value))]
    Setting {
        /// The setting.
        key: &'static str,
        /// Its value.
        value: Real,
        /// What it must be.
        must: &'static str,
    },
    /// The plan parameters turn layers off.
    #[error("curved layers need layered plans (layered = false in the parameters)")]
    NotLayered,
    /// The least-squares system could not be factorised.
    #[error("curved layers: the layer surface could not be solved ({0})")]
    Solve(String),
    /// The flattened field is not a valid field.
    #[error("curved layers: the flattened field: {0}")]
    Field(#[from] FieldError),
}

/// The layer surface `z = c + f(x, y)`: `f` bilinear between the grid's XY
/// nodes, in the grid's local coordinates (origin at 0).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeightMap {
    /// Node spacing (the element size).
    pub spacing: Real,
    /// Nodes along x and y (`nx + 1`, `ny + 1`).
    pub nodes: [usize; 2],
    /// `f` at node `(i, j)`, index `i + nodes[0]·j`; its least value is 0.
    pub values: Vec<Real>,
}

impl HeightMap {
    /// A flat map over `grid`.
    pub fn flat(grid: &Grid) -> Self {
        let [nx, ny, _] = grid.dims();
        Self {
            spacing: grid.element_size(),
            nodes: [nx + 1, ny + 1],
            values: vec![0.0; (nx + 1) * (ny + 1)],
        }
    }

    /// The cell holding local `(x, y)` (clamped to the map) and the point's
    /// coordinates within it, in `[0, 1]`.
    fn cell(&self, x: Real, y: Real) -> ([usize; 2], [Real; 2]) {
        let at = |v: Real, n: usize| {
            let cells = n - 1;
            let u = (v / self.spacing).clamp(0.0, cells as Real);
            let i = (u.floor() as usize).min(cells - 1);
            (i, u - i as Real)
        };
        let (i, u) = at(x, self.nodes[0]);
        let (j, v) = at(y, self.nodes[1]);
        ([i, j], [u, v])
    }

    fn node(&self, i: usize, j: usize) -> Real {
        self.values[i + self.nodes[0] * j]
    }

    /// `f` at cell `(i, j)`'s corners 00, 10, 01, 11.
    fn corners(&self, i: usize, j: usize) -> (Real, Real, Real, Real) {
        (
            self.node(i, j),
            self.node(i + 1, j),
            self.node(i, j + 1),
            self.node(i + 1, j + 1),
        )
    }

    /// `f` at local `(x, y)` (outside the map, at the nearest edge point).
    pub fn at(&self, x: Real, y: Real) -> Real {
        if !(x.is_finite() && y.is_finite()) {
            return 0.0;
        }
        let ([i, j], [u, v]) = self.cell(x, y);
        let (f00, f10, f01, f11) = self.corners(i, j);
        f00 * (1.0 - u) * (1.0 - v) + f10 * u * (1.0 - v) + f01 * (1.0 - u) * v + f11 * u * v
    }

    /// `∇f` at local `(x, y)`.
    pub fn gradient(&self, x: Real, y: Real) -> [Real; 2] {
        if !(x.is_finite() && y.is_finite()) {
            return [0.0; 2];
        }
        let ([i, j], [u, v]) = self.cell(x, y);
        let (f00, f10, f01, f11) = self.corners(i, j);
        let e = self.spacing;
        [
            ((f10 - f00) * (1.0 - v) + (f11 - f01) * v) / e,
            ((f01 - f00) * (1.0 - u) + (f11 - f10) * u) / e,
        ]
    }

    /// The steepest slope over the cells `columns` (cell `i + (nodes[0]−1)·j`
    /// true where it counts), in degrees: the bilinear gradient is largest at
    /// a cell's corners.
    fn max_slope_deg(&self, columns: &[bool]) -> Real {
        let cx = self.nodes[0] - 1;
        let e = self.spacing;
        let mut steepest: Real = 0.0;
        for (c, _) in columns.iter().enumerate().filter(|(_, &s)| s) {
            let (i, j) = (c % cx, c / cx);
            let (f00, f10, f01, f11) = self.corners(i, j);
            for (gx, gy) in [
                (f10 - f00, f01 - f00),
                (f10 - f00, f11 - f10),
                (f11 - f01, f01 - f00),
                (f11 - f01, f11 - f10),
            ] {
                steepest = steepest.max((gx * gx + gy * gy).sqrt() / e);
            }
        }
        steepest.atan().to_degrees()
    }
}

/// What a curved-layer plan did besides planning.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CurvedInfo {
    /// The layer surface.
    pub map: HeightMap,
    /// Steepest slope of the layers over the solid (degrees).
    pub max_slope_deg: Real,
    /// The factor the fitted surface was scaled by to keep within
    /// [`CurvedSettings::max_slope_deg`] (1 when it was not).
    pub scale: Real,
    /// The angle between the field's directions and the layer surface
    /// over the solid elements: what the curved layers give up.
    pub tilt: Tilt,
    /// The field's own out-of-plane angle against flat layers, for
    /// comparison.
    pub flat_tilt: Tilt,
    /// Solid elements whose direction is vertical (no XY projection): the
    /// flattened field takes the surface's uphill direction there.
    pub vertical: usize,
    /// `cos` of the steepest slope: across layers the plan's spacing holds
    /// to this factor.
    pub spacing_factor: Real,
    /// The lattice in the flattened space.
    pub lattice: crate::layers::LayerLattice,
    /// World position of the flattened grid's origin.
    pub flat_origin: Vec3,
}

impl CurvedInfo {
    /// The layer (lattice index) of world point `p` of the plan.
    pub fn layer_of(&self, p: Vec3) -> usize {
        let o = self.flat_origin;
        self.lattice
            .index(p.z - self.map.at(p.x - o.x, p.y - o.y) - o.z)
    }

    /// Per road, its layer (taken at its middle point), for
    /// [`crate::print::sequence::sequence_ranked`].
    pub fn ranks(&self, roads: &[Vec<Vec3>]) -> Vec<u32> {
        roads
            .iter()
            .map(|r| r.get(r.len() / 2).map_or(0, |&p| self.layer_of(p) as u32))
            .collect()
    }
}

/// Solid columns (`ix + nx·iy`) of `field` and, per column, the weighted
/// second moments `[Σρd_x², Σρd_xd_y, Σρd_y², Σρd_xd_z, Σρd_yd_z, Σρ]`.
fn column_moments(field: &OrientationField) -> Vec<[Real; 6]> {
    let [nx, ny, nz] = field.grid().dims();
    let mut m = vec![[0.0; 6]; nx * ny];
    for iz in 0..nz {
        for (c, s) in m.iter_mut().enumerate() {
            let e = c + nx * ny * iz;
            if !field.is_solid(e) {
                continue;
            }
            let rho = field.densities()[e];
            let d = field.orientations()[e];
            s[0] += rho * d.x * d.x;
            s[1] += rho * d.x * d.y;
            s[2] += rho * d.y * d.y;
            s[3] += rho * d.x * d.z;
            s[4] += rho * d.y * d.z;
            s[5] += rho;
        }
    }
    m
}

/// Fits the layer surface to `field` (module docs, step 1).
pub fn fit(field: &OrientationField, settings: &CurvedSettings) -> Result<HeightMap, CurvedError> {
    Ok(fit_scaled(field, settings)?.0)
}

/// The fitted map, the scale applied and the solid columns.
fn fit_scaled(
    field: &OrientationField,
    settings: &CurvedSettings,
) -> Result<(HeightMap, Real, Vec<bool>), CurvedError> {
    settings.validate()?;
    let grid = field.grid();
    let [nx, ny, _] = grid.dims();
    let e = grid.element_size();
    let moments = column_moments(field);
    let solid: Vec<bool> = moments.iter().map(|m| m[5] > 0.0).collect();
    let mean_weight = {
        let (sum, n) = moments
            .iter()
            .filter(|m| m[5] > 0.0)
            .fold((0.0, 0usize), |(s, n), m| (s + m[5], n + 1));
        sum / n.max(1) as Real
    };
    let (px, py) = (nx + 1, ny + 1);
    let node = |i: usize, j: usize| i + px * j;
    let mut triplets: Vec<Triplet<usize, usize, Real>> = Vec::new();
    let mut rhs = vec![0.0; px * py];
    // A term w·(a·f)² over the nodes `idx` with coefficients `a`.
    fn term(t: &mut Vec<Triplet<usize, usize, Real>>, idx: &[usize], a: &[Real], w: Real) {
        for (p, &ip) in idx.iter().enumerate() {
            for (q, &iq) in idx.iter().enumerate() {
                t.push(Triplet::new(ip, iq, w * a[p] * a[q]));
            }
        }
    }
    // ∂f/∂x and ∂f/∂y at a cell's centre over its nodes 00, 10, 01, 11.
    let gx = [-0.5 / e, 0.5 / e, -0.5 / e, 0.5 / e];
    let gy = [-0.5 / e, -0.5 / e, 0.5 / e, 0.5 / e];
    for j in 0..ny {
        for i in 0..nx {
            let idx = [
                node(i, j),
                node(i + 1, j),
                node(i, j + 1),
                node(i + 1, j + 1),
            ];
            let m = &moments[i + nx * j];
            // Σρ(d_x·gx + d_y·gy)·f − d_z)², expanded into the moments: the
            // xx, yy and the symmetric xy parts (the constant drops out).
            term(&mut triplets, &idx, &gx, m[0]);
            term(&mut triplets, &idx, &gy, m[2]);
            if m[1] != 0.0 {
                let plus: Vec<Real> = gx.iter().zip(&gy).map(|(a, b)| a + b).collect();
                let minus: Vec<Real> = gx.iter().zip(&gy).map(|(a, b)| a - b).collect();
                // 2·m1·(gx·f)(gy·f) = m1/2·((gx+gy)·f)² − m1/2·((gx−gy)·f)².
                term(&mut triplets, &idx, &plus, 0.5 * m[1]);
                term(&mut triplets, &idx, &minus, -0.5 * m[1]);
            }
            for (p, &ip) in idx.iter().enumerate() {
                rhs[ip] += m[3] * gx[p] + m[4] * gy[p];
            }
            // A small slope penalty everywhere: fixes the slope across the
            // field's directions and in empty columns.
            let tiny = 1e-4 * mean_weight;
            term(&mut triplets, &idx, &gx, tiny);
            term(&mut triplets, &idx, &gy, tiny);
        }
    }
    // Slope change between neighbouring cells: second differences along x
    // and y, and the twist, per element length.
    let w = settings.smoothing * mean_weight;
    if w > 0.0 {
        let k = 1.0 / (e * e);
        for j in 0..py {
            for i in 1..px.saturating_sub(1) {
                term(
                    &mut triplets,
                    &[node(i - 1, j), node(i, j), node(i + 1, j)],
                    &[k, -2.0 * k, k],
                    w * e * e,
                );
            }
        }
        for j in 1..py.saturating_sub(1) {
            for i in 0..px {
                term(
                    &mut triplets,
                    &[node(i, j - 1), node(i, j), node(i, j + 1)],
                    &[k, -2.0 * k, k],
                    w * e * e,
                );
            }
        }
        for j in 0..ny {
            for i in 0..nx {
                term(
                    &mut triplets,
                    &[
                        node(i, j),
                        node(i + 1, j),
                        node(i, j + 1),
                        node(i + 1, j + 1),
                    ],
                    &[k, -k, -k, k],
                    w * e * e,
                );
            }
        }
    }
    // Pins the constant (f is defined up to one).
    let n = px * py;
    for i in 0..n {
        triplets.push(Triplet::new(i, i, 1e-9 * mean_weight / (e * e)));
    }
    let a = SparseColMat::<usize, Real>::try_new_from_triplets(n, n, &triplets)
        .map_err(|e| CurvedError::Solve(format!("{e:?}")))?;
    let llt = a
        .sp_cholesky(Side::Lower)
        .map_err(|e| CurvedError::Solve(format!("{e:?}")))?;
    let mut b = faer::Mat::<Real>::from_fn(n, 1, |i, _| rhs[i]);
    use faer::linalg::solvers::SolveCore as _;
    llt.solve_in_place_with_conj(faer::Conj::No, b.as_mut());
    let mut values: Vec<Real> = (0..n).map(|i| b[(i, 0)]).collect();
    if values.iter().any(|v| !v.is_finite()) {
        return Err(CurvedError::Solve("a non-finite height".into()));
    }
    let mut map = HeightMap {
        spacing: e,
        nodes: [px, py],
        values: values.clone(),
    };
    let steepest = map.max_slope_deg(&solid);
    let limit = settings.max_slope_deg;
    let scale = if steepest > limit {
        limit.to_radians().tan() / steepest.to_radians().tan()
    } else {
        1.0
    };
    let low = values.iter().copied().fold(Real::INFINITY, Real::min);
    for v in &mut values {
        *v = (*v - low) * scale;
    }
    // A field with no climb solves to rounding noise: flat layers.
    if values.iter().all(|v| v.abs() < 1e-9 * e) {
        values.iter_mut().for_each(|v| *v = 0.0);
    }
    map.values = values;
    Ok((map, scale, solid))
}

/// The angle between each solid element's direction and the surface of
/// `map` at its column's centre (degrees), mean and max.
fn tilt_to(field: &OrientationField, map: &HeightMap) -> Tilt {
    let grid = field.grid();
    let e = grid.element_size();
    let (mut sum, mut max, mut n) = (0.0, 0.0 as Real, 0usize);
    for (i, &d) in field.orientations().iter().enumerate() {
        if !field.is_solid(i) {
            continue;
        }
        let [ix, iy, _] = grid.element_coords(i);
        let [fx, fy] = map.gradient((ix as Real + 0.5) * e, (iy as Real + 0.5) * e);
        let normal = Vec3::new(-fx, -fy, 1.0).normalize();
        let a = normal.dot(d).abs().min(1.0).asin().to_degrees();
        sum += a;
        max = max.max(a);
        n += 1;
    }
    Tilt {
        mean_deg: sum / n.max(1) as Real,
        max_deg: max,
    }
}

/// The field flattened by `map` (module docs, step 2) and how many solid
/// elements were vertical.
pub fn flatten(
    field: &OrientationField,
    map: &HeightMap,
) -> Result<(OrientationField, usize), CurvedError> {
    let grid = field.grid();
    let [nx, ny, nz] = grid.dims();
    let e = grid.element_size();
    // The flattened solid spans z − f over its elements' corners.
    let (mut lo, mut hi) = (Real::INFINITY, Real::NEG_INFINITY);
    for i in (0..field.densities().len()).filter(|&i| field.is_solid(i)) {
        let [ix, iy, iz] = grid.element_coords(i);
        let corners = [(ix, iy), (ix + 1, iy), (ix, iy + 1), (ix + 1, iy + 1)];
        let (fmin, fmax) = corners
            .iter()
            .map(|&(a, b)| map.node(a, b))
            .fold((Real::INFINITY, Real::NEG_INFINITY), |(l, h), f| {
                (l.min(f), h.max(f))
            });
        lo = lo.min(iz as Real * e - fmax);
        hi = hi.max((iz + 1) as Real * e - fmin);
    }
    // Room for the elements that overlap the part's sloped faces; a flat
    // map keeps the rows on the original ones, so nothing changes.
    if map.values.iter().any(|&v| v != 0.0) {
        lo -= 0.5 * e;
        hi += 0.5 * e;
    }
    let rows = ((hi - lo) / e - 1e-9).ceil().max(1.0) as usize;
    let origin = grid.origin() + Vec3::new(0.0, 0.0, lo);
    let flat_grid = Grid::new(nx, ny, rows, e, origin)
        .map_err(|g| CurvedError::Solve(format!("the flattened grid: {g}")))?;
    let count = nx * ny * rows;
    let mut densities = vec![0.0; count];
    let mut orientations = vec![Vec3::ZERO; count];
    let mut vertical = 0;
    for k in 0..rows {
        for iy in 0..ny {
            for ix in 0..nx {
                let (x, y) = ((ix as Real + 0.5) * e, (iy as Real + 0.5) * e);
                let z = lo + (k as Real + 0.5) * e + map.at(x, y);
                // The element at the centre, or, if that is not solid, the
                // one a little less than half an element above or below:
                // every flattened element that overlaps the part is solid
                // (none more on a flat map), and the lifted roads are cut
                // back to the part's own faces ([`clip`]).
                let at = |z: Real| {
                    let iz = (z / e).floor();
                    (iz >= 0.0 && iz < nz as Real).then(|| grid.element_index(ix, iy, iz as usize))
                };
                let Some(src) = [0.0, 0.49 * e, -0.49 * e]
                    .iter()
                    .filter_map(|&dz| at(z + dz))
                    .find(|&i| field.is_solid(i))
                    .or_else(|| at(z))
                else {
                    continue;
                };
                let out = ix + nx * (iy + ny * k);
                densities[out] = field.densities()[src];
                let d = field.orientations()[src];
                let xy = Vec3::new(d.x, d.y, 0.0);
                orientations[out] = if d.z == 0.0 {
                    // Already in the layer plane: kept bit for bit.
                    d
                } else if xy.length() > 1e-6 {
                    xy.normalize()
                } else if field.is_solid(src) {
                    vertical += 1;
                    let [fx, fy] = map.gradient(x, y);
                    let up = Vec3::new(fx, fy, 0.0);
                    if up.length() > 1e-9 {
                        up.normalize()
                    } else {
                        Vec3::X
                    }
                } else {
                    Vec3::ZERO
                };
            }
        }
    }
    let flat = OrientationField::new(flat_grid, densities, orientations, field.solid_threshold())?
        .with_solid_model(field.solid_model());
    Ok((flat, vertical))
}

/// `paths` (world coordinates of the flattened space of `grid`'s field)
/// lifted onto `map`'s surfaces, no segment longer than `step`.
pub fn lift(paths: &[Vec<Vec3>], grid: &Grid, map: &HeightMap, step: Real) -> Vec<Vec<Vec3>> {
    let origin = grid.origin();
    let up = |p: Vec3| p + Vec3::new(0.0, 0.0, map.at(p.x - origin.x, p.y - origin.y));
    paths
        .iter()
        .map(|path| {
            let mut out = Vec::with_capacity(path.len());
            for (k, &p) in path.iter().enumerate() {
                if k > 0 {
                    let a = path[k - 1];
                    let len = (p - a).length();
                    let n = (len / step).ceil().max(1.0) as usize;
                    for s in 1..n {
                        out.push(up(a.lerp(p, s as Real / n as Real)));
                    }
                }
                out.push(up(p));
            }
            out
        })
        .collect()
}

/// `paths` (world coordinates) cut to where `field` contains them: each
/// run of points inside is kept, ended at the boundary (found by bisection
/// on the segment that crosses it); runs shorter than `min_length` are
/// dropped. Returns the runs and, per run, the index of its path.
pub fn clip(
    paths: &[Vec<Vec3>],
    field: &OrientationField,
    min_length: Real,
) -> (Vec<Vec<Vec3>>, Vec<usize>) {
    let grid = field.grid();
    let inside = |p: Vec3| field.contains_local(grid.to_local(p));
    // The boundary point between `a` (inside) and `b` (outside).
    let edge = |a: Vec3, b: Vec3| {
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..20 {
            let mid = 0.5 * (lo + hi);
            if inside(a.lerp(b, mid)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        a.lerp(b, lo)
    };
    let length = |r: &[Vec3]| r.windows(2).map(|s| (s[1] - s[0]).length()).sum::<Real>();
    let (mut runs, mut from) = (Vec::new(), Vec::new());
    for (k, path) in paths.iter().enumerate() {
        let mut run: Vec<Vec3> = Vec::new();
        let mut was_in = false;
        for (i, &p) in path.iter().enumerate() {
            let is_in = inside(p);
            match (was_in, is_in) {
                (true, true) => run.push(p),
                (false, true) => {
                    if i > 0 {
                        run.push(edge(p, path[i - 1]));
                    }
                    run.push(p);
                }
                (true, false) => {
                    run.push(edge(path[i - 1], p));
                    let done = std::mem::take(&mut run);
                    if length(&done) >= min_length {
                        runs.push(done);
                        from.push(k);
                    }
                }
                (false, false) => {}
            }
            was_in = is_in;
        }
        if run.len() >= 2 && length(&run) >= min_length {
            runs.push(run);
            from.push(k);
        }
    }
    (runs, from)
}

/// Plans `field` on curved layers (module docs); `progress` hears after
/// every traced seed. The plan's [`Layout`] is [`Layout::Curved`].
pub fn plan_curved(
    field: &OrientationField,
    params: &PlanParams,
    settings: &CurvedSettings,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Plan, CurvedInfo), CurvedError> {
    if !params.layered() {
        return Err(CurvedError::NotLayered);
    }
    let (map, scale, solid) = fit_scaled(field, settings)?;
    let (flat, vertical) = flatten(field, &map)?;
    let mut plan = plan_with(&flat, params, None, progress);
    let lattice = match plan.layout {
        Layout::Layered { lattice, .. } => lattice,
        // A flattened field is planar, so it is always layered.
        _ => return Err(CurvedError::NotLayered),
    };
    // A flat map lifts nothing: the roads keep their points.
    let flat_map = map.values.iter().all(|&v| v == 0.0);
    let step = if flat_map {
        Real::INFINITY
    } else {
        0.25 * field.grid().element_size()
    };
    let grid = field.grid();
    plan.streamlines = lift(&plan.streamlines, grid, &map, step);
    plan.pieces = lift(&plan.pieces, grid, &map, step);
    // The flattened solid is resampled per element, so a lifted road can
    // end up to half an element outside the part: cut to the part.
    let part = field.clone().with_solid_model(params.solid_model());
    let (paths, from) = clip(&lift(&plan.paths, grid, &map, step), &part, params.l_min());
    plan.parts = from.iter().map(|&k| plan.parts[k].clone()).collect();
    plan.paths = paths;
    let max_slope_deg = map.max_slope_deg(&solid);
    let tilt = tilt_to(field, &map);
    plan.layout = Layout::Curved {
        lattice,
        tilt,
        max_slope_deg,
    };
    let info = CurvedInfo {
        max_slope_deg,
        scale,
        tilt,
        flat_tilt: crate::layers::tilt(field),
        vertical,
        spacing_factor: max_slope_deg.to_radians().cos(),
        map,
        lattice,
        flat_origin: flat.grid().origin(),
    };
    Ok((plan, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A block `nx × ny × nz` of unit elements, solid, all along `d`.
    fn block(nx: usize, ny: usize, nz: usize, d: Vec3) -> OrientationField {
        let grid = Grid::new(nx, ny, nz, 1.0, Vec3::new(3.0, -2.0, 5.0)).unwrap();
        let n = nx * ny * nz;
        OrientationField::new(grid, vec![1.0; n], vec![d; n], 0.5).unwrap()
    }

    fn ramp(deg: Real) -> Vec3 {
        let a = deg.to_radians();
        Vec3::new(a.cos(), 0.0, a.sin())
    }

    #[test]
    fn a_uniform_slope_is_fitted_exactly() {
        let f = block(12, 6, 4, ramp(20.0));
        let map = fit(&f, &CurvedSettings::default()).unwrap();
        for (x, y) in [(0.5, 0.5), (6.0, 3.0), (11.5, 5.5)] {
            let [gx, gy] = map.gradient(x, y);
            assert!(
                (gx.atan().to_degrees() - 20.0).abs() < 0.05,
                "{gx} at {x},{y}"
            );
            assert!(gy.abs() < 1e-3, "{gy}");
        }
        assert_eq!(map.values.iter().copied().fold(1.0, Real::min), 0.0);
    }

    #[test]
    fn signs_of_the_orientations_do_not_change_the_surface() {
        let a = block(10, 5, 3, ramp(15.0));
        let b = a.flipped();
        let s = CurvedSettings::default();
        let (ma, mb) = (fit(&a, &s).unwrap(), fit(&b, &s).unwrap());
        for (u, v) in ma.values.iter().zip(&mb.values) {
            assert!((u - v).abs() < 1e-9);
        }
    }

    #[test]
    fn flat_fields_give_flat_layers() {
        let f = block(8, 8, 3, Vec3::new(1.0, 1.0, 0.0));
        let map = fit(&f, &CurvedSettings::default()).unwrap();
        assert!(map.values.iter().all(|v| v.abs() < 1e-9));
    }

    #[test]
    fn a_planar_field_plans_as_the_layered_planner_plans_it() {
        let f = block(10, 6, 3, Vec3::new(1.0, 0.5, 0.0));
        let params = PlanParams::default();
        let (curved, info) =
            plan_curved(&f, &params, &CurvedSettings::default(), &mut |_| {}).unwrap();
        let flat = crate::plan::plan(&f, &params);
        assert!(info.map.values.iter().all(|&v| v == 0.0));
        assert_eq!(info.max_slope_deg, 0.0);
        assert_eq!(curved.paths, flat.paths);
        assert_eq!(Some(&info.lattice), flat.layout.lattice());
    }

    #[test]
    fn a_steep_slope_is_scaled_to_the_limit() {
        let f = block(12, 6, 4, ramp(50.0));
        let settings = CurvedSettings {
            max_slope_deg: 30.0,
            ..CurvedSettings::default()
        };
        let (map, scale, solid) = fit_scaled(&f, &settings).unwrap();
        assert!(scale < 1.0);
        assert!((map.max_slope_deg(&solid) - 30.0).abs() < 1e-6);
    }

    #[test]
    fn settings_out_of_range_are_refused() {
        let f = block(4, 4, 2, Vec3::X);
        for (max_slope_deg, smoothing) in [(0.0, 1.0), (61.0, 1.0), (Real::NAN, 1.0), (30.0, -1.0)]
        {
            let s = CurvedSettings {
                max_slope_deg,
                smoothing,
            };
            assert!(matches!(fit(&f, &s), Err(CurvedError::Setting { .. })));
        }
    }

    #[test]
    fn ramp_roads_lie_on_the_slope_one_layer_apart() {
        let deg = 25.0;
        let f = block(16, 8, 6, ramp(deg));
        let params = PlanParams::default();
        let (plan, info) =
            plan_curved(&f, &params, &CurvedSettings::default(), &mut |_| {}).unwrap();
        assert!(info.tilt.max_deg < 0.5, "{:?}", info.tilt);
        assert!((info.flat_tilt.max_deg - deg).abs() < 1e-6);
        let lattice = match plan.layout {
            Layout::Curved { lattice, .. } => lattice,
            _ => panic!("not curved"),
        };
        assert!(!plan.paths.is_empty());
        let origin = f.grid().origin();
        // Each road keeps one flattened height z − f(x, y), and those
        // heights are whole layers apart.
        let flat = |p: &Vec3| p.z - info.map.at(p.x - origin.x, p.y - origin.y);
        let first = flat(&plan.paths[0][0]);
        let (mut climbing, mut total) = (0.0, 0.0);
        for road in &plan.paths {
            let z0 = flat(&road[0]);
            for p in road {
                assert!((flat(p) - z0).abs() < 1e-6, "{p} leaves its layer");
            }
            let layers = (z0 - first) / lattice.height;
            assert!((layers - layers.round()).abs() < 1e-6, "{layers}");
            for s in road.windows(2) {
                let d = s[1] - s[0];
                total += d.length();
                if d.normalize().dot(ramp(deg)).abs() > (2.0 as Real).to_radians().cos() {
                    climbing += d.length();
                }
            }
        }
        // Contours run round the part; the streamlines climb the ramp.
        assert!(climbing / total > 0.5, "{climbing} of {total}");
    }
}
