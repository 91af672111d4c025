//! The orientation field: per element a density and a bi-directional
//! direction, on a [`Grid`].
//!
//! An orientation `v` and its negation `-v` mean the same deposition
//! direction. Orientations of any non-zero length are accepted and normalised
//! once, here; solid elements must have one, void elements may be zero.

use crate::grid::{Grid, GridError};
use crate::solid::{raster_cell, Fill, SmoothSolid, SolidModel, SMOOTH_SUBDIVISION};
use crate::{Real, Vec3};
use std::sync::Arc;
use thiserror::Error;

/// Default density at or above which an element is solid.
pub const DEFAULT_SOLID_THRESHOLD: Real = 0.5;

/// Orientations shorter than this are treated as zero (no direction).
const MIN_ORIENTATION_LENGTH: Real = 1e-12;

/// Orientations whose length is within this of 1 are already unit and kept
/// bit for bit, so normalisation is idempotent (a field written out and read
/// back is identical). A normalised vector's computed length is within a
/// few ulps of 1, well inside this.
const UNIT_LENGTH_TOLERANCE: Real = 8.0 * Real::EPSILON;

/// A validated orientation field.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationField {
    grid: Grid,
    densities: Vec<Real>,
    orientations: Vec<Vec3>,
    solid: Vec<bool>,
    solid_threshold: Real,
    /// The smooth solid when containment follows it
    /// ([`OrientationField::with_solid_model`]); `None`: the voxels.
    smooth: Option<Arc<SmoothSolid>>,
}

/// Why field data was refused. Every variant names the element (flat index
/// and `(ix, iy, iz)`) and the offending value.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FieldError {
    /// The grid itself is invalid.
    #[error(transparent)]
    Grid(#[from] GridError),
    /// An array does not have one entry per element.
    #[error("{what} has {got} entries but the grid has {expected} elements (nx·ny·nz)")]
    LengthMismatch {
        /// `"densities"` or `"orientations"`.
        what: &'static str,
        /// Entries supplied.
        got: usize,
        /// `nx·ny·nz`.
        expected: usize,
    },
    /// A density is NaN or infinite.
    #[error("density of element {index} {coords:?} is not finite ({value})")]
    NonFiniteDensity {
        /// Flat element index.
        index: usize,
        /// `(ix, iy, iz)`.
        coords: [usize; 3],
        /// The value read.
        value: Real,
    },
    /// A density is outside `[0, 1]`.
    #[error("density of element {index} {coords:?} is {value}, outside [0, 1]")]
    DensityOutOfRange {
        /// Flat element index.
        index: usize,
        /// `(ix, iy, iz)`.
        coords: [usize; 3],
        /// The value read.
        value: Real,
    },
    /// An orientation has a NaN or infinite component.
    #[error("orientation of element {index} {coords:?} is not finite ({value:?})")]
    NonFiniteOrientation {
        /// Flat element index.
        index: usize,
        /// `(ix, iy, iz)`.
        coords: [usize; 3],
        /// The value read.
        value: [Real; 3],
    },
    /// A solid element has a zero orientation, so no path direction exists.
    #[error(
        "orientation of solid element {index} {coords:?} (density {density}) is zero; \
         solid elements need a direction"
    )]
    ZeroOrientation {
        /// Flat element index.
        index: usize,
        /// `(ix, iy, iz)`.
        coords: [usize; 3],
        /// Its density.
        density: Real,
    },
    /// The solid threshold is not in `(0, 1]`.
    #[error("solid threshold must be in (0, 1], got {}", crate::model::Num(*.0))]
    BadThreshold(Real),
    /// No element reaches the solid threshold.
    #[error("no element has density >= {threshold}: the part is empty")]
    NoSolid {
        /// The threshold in force.
        threshold: Real,
    },
}

impl OrientationField {
    /// Validates and builds a field. `orientations` are normalised; an element
    /// is solid when its density is at least `solid_threshold`.
    pub fn new(
        grid: Grid,
        densities: Vec<Real>,
        orientations: Vec<Vec3>,
        solid_threshold: Real,
    ) -> Result<Self, FieldError> {
        if !(solid_threshold > 0.0 && solid_threshold <= 1.0) {
            return Err(FieldError::BadThreshold(solid_threshold));
        }
        let expected = grid.element_count();
        for (what, got) in [
            ("densities", densities.len()),
            ("orientations", orientations.len()),
        ] {
            if got != expected {
                return Err(FieldError::LengthMismatch {
                    what,
                    got,
                    expected,
                });
            }
        }
        let mut orientations = orientations;
        let mut solid = Vec::with_capacity(expected);
        for (index, (&density, o)) in densities.iter().zip(orientations.iter_mut()).enumerate() {
            let coords = grid.element_coords(index);
            if !density.is_finite() {
                return Err(FieldError::NonFiniteDensity {
                    index,
                    coords,
                    value: density,
                });
            }
            if !(0.0..=1.0).contains(&density) {
                return Err(FieldError::DensityOutOfRange {
                    index,
                    coords,
                    value: density,
                });
            }
            if !o.is_finite() {
                return Err(FieldError::NonFiniteOrientation {
                    index,
                    coords,
                    value: o.to_array(),
                });
            }
            let is_solid = density >= solid_threshold;
            let len = o.length();
            if len < MIN_ORIENTATION_LENGTH {
                if is_solid {
                    return Err(FieldError::ZeroOrientation {
                        index,
                        coords,
                        density,
                    });
                }
                *o = Vec3::ZERO;
            } else if (len - 1.0).abs() > UNIT_LENGTH_TOLERANCE {
                *o /= len;
            }
            solid.push(is_solid);
        }
        if !solid.iter().any(|&s| s) {
            return Err(FieldError::NoSolid {
                threshold: solid_threshold,
            });
        }
        Ok(Self {
            grid,
            densities,
            orientations,
            solid,
            solid_threshold,
            smooth: None,
        })
    }

    /// The same field with containment — [`Self::contains_local`], the
    /// depths, [`Self::fill`] — following `model` (see [`crate::solid`]).
    /// Densities, orientations and [`Self::is_solid`] (the elements that
    /// carry a direction) do not change.
    pub fn with_solid_model(mut self, model: SolidModel) -> Self {
        self.smooth = match model {
            SolidModel::Voxel => None,
            SolidModel::Smooth => Some(self.smooth_solid()),
        };
        self
    }

    /// Which solid containment follows.
    pub fn solid_model(&self) -> SolidModel {
        if self.smooth.is_some() {
            SolidModel::Smooth
        } else {
            SolidModel::Voxel
        }
    }

    /// The smooth solid of this field's densities (built anew unless
    /// containment already follows it, then shared).
    pub fn smooth_solid(&self) -> Arc<SmoothSolid> {
        match &self.smooth {
            Some(s) => Arc::clone(s),
            None => Arc::new(SmoothSolid::new(
                self.grid.dims(),
                &self.densities,
                self.solid_threshold,
            )),
        }
    }

    /// How much of element `index` the containing solid fills (the voxel
    /// solid: all of a solid element, none of a void one).
    #[inline]
    pub fn fill(&self, index: usize) -> Fill {
        match &self.smooth {
            Some(s) => s.fill(index),
            None if self.solid[index] => Fill::Full,
            None => Fill::Empty,
        }
    }

    /// [`Self::fill`] of element `(ix, iy, iz)`; outside the grid, empty.
    #[inline]
    pub fn fill_at(&self, ix: isize, iy: isize, iz: isize) -> Fill {
        self.grid
            .element_index_checked(ix, iy, iz)
            .map_or(Fill::Empty, |i| self.fill(i))
    }

    /// Volume of the containing solid (the voxel solid's is
    /// [`Self::solid_volume`]).
    pub fn contained_volume(&self) -> Real {
        match &self.smooth {
            Some(s) => {
                let e = self.grid.element_size();
                let k = SMOOTH_SUBDIVISION as Real;
                s.cell_count() as Real * e * e * e / (k * k)
            }
            None => self.solid_volume(),
        }
    }

    /// Whether local point `p` lies in the containing solid, with its
    /// element and position there as [`Grid::locate_local`] gives them.
    #[inline]
    pub fn locate_in_solid_local(&self, p: Vec3) -> Option<([usize; 3], Vec3)> {
        self.locate_fill_local(p).map(|(c, f, _)| (c, f))
    }

    /// [`Self::locate_in_solid_local`] with the [`Self::fill`] of the
    /// element.
    #[inline]
    pub fn locate_fill_local(&self, p: Vec3) -> Option<([usize; 3], Vec3, Fill)> {
        let (c, f) = self.grid.locate_local(p)?;
        let fill = self.fill(self.grid.element_index(c[0], c[1], c[2]));
        let inside = match fill {
            Fill::Full => true,
            Fill::Empty => false,
            Fill::Mixed(_) => {
                let (a, b) = raster_cell(f);
                fill.cell(a, b)
            }
        };
        inside.then_some((c, f, fill))
    }

    /// Whether local point `p` lies in the containing solid.
    #[inline]
    pub fn contains_local(&self, p: Vec3) -> bool {
        self.locate_in_solid_local(p).is_some()
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Densities, one per element in flat order.
    pub fn densities(&self) -> &[Real] {
        &self.densities
    }

    /// Unit orientations (zero for void elements given none), flat order.
    pub fn orientations(&self) -> &[Vec3] {
        &self.orientations
    }

    /// Density at or above which an element is solid.
    pub fn solid_threshold(&self) -> Real {
        self.solid_threshold
    }

    /// Whether element `index` is solid.
    #[inline]
    pub fn is_solid(&self, index: usize) -> bool {
        self.solid[index]
    }

    /// Whether element `(ix, iy, iz)` exists and is solid; out-of-grid
    /// coordinates (including negative ones) are void.
    #[inline]
    pub fn is_solid_at(&self, ix: isize, iy: isize, iz: isize) -> bool {
        self.grid
            .element_index_checked(ix, iy, iz)
            .is_some_and(|i| self.solid[i])
    }

    /// Number of solid elements.
    pub fn solid_count(&self) -> usize {
        self.solid.iter().filter(|&&s| s).count()
    }

    /// Volume of the solid, `solid elements · e³`.
    pub fn solid_volume(&self) -> Real {
        self.solid_count() as Real * self.grid.element_size().powi(3)
    }

    /// The same field with every orientation negated (an identical field, as
    /// orientations are bi-directional); used by invariance tests.
    pub fn flipped(&self) -> Self {
        let mut out = self.clone();
        for o in &mut out.orientations {
            *o = -*o;
        }
        out
    }

    /// The same field on a grid moved to `origin`.
    pub fn translated_to(&self, origin: Vec3) -> Result<Self, FieldError> {
        let mut out = self.clone();
        out.grid = self.grid.with_origin(origin)?;
        Ok(out)
    }

    /// The element containing local point `p` if it is solid.
    #[inline]
    pub fn solid_element_at_local(&self, p: Vec3) -> Option<usize> {
        let ([x, y, z], _) = self.grid.locate_local(p)?;
        let i = self.grid.element_index(x, y, z);
        self.solid[i].then_some(i)
    }

    /// Distance from local point `p` to the nearest non-solid region (void
    /// elements, or the smooth solid's void raster cells, and the outside of
    /// the grid), searched up to `max` away.
    /// Returns `None` when `p` is not inside the solid at all, and a value
    /// `>= max` when nothing non-solid is within `max`.
    pub fn depth_local(&self, p: Vec3, max: Real) -> Option<Real> {
        self.depth_within(p, max, false)
    }

    /// Like [`Self::depth_local`], but in the XY plane only: the distance
    /// to the nearest non-solid element of `p`'s own element row (the
    /// depth a road of a layered plan has; its layer lattice keeps it
    /// from the top and bottom faces).
    pub fn depth_in_plane_local(&self, p: Vec3, max: Real) -> Option<Real> {
        self.depth_within(p, max, true)
    }

    fn depth_within(&self, p: Vec3, max: Real, in_plane: bool) -> Option<Real> {
        let ([cx, cy, cz], _) = self.locate_in_solid_local(p)?;
        let e = self.grid.element_size();
        let reach = (max / e).ceil().max(1.0) as isize;
        let reach_z = if in_plane { 0 } else { reach };
        let mut best_sq = max * max;
        let dist_sq = |lo: Vec3, hi: Vec3| {
            let mut d = (lo - p).max(p - hi).max(Vec3::ZERO);
            if in_plane {
                d.z = 0.0;
            }
            d.length_squared()
        };
        for dz in -reach_z..=reach_z {
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (ix, iy, iz) = (cx as isize + dx, cy as isize + dy, cz as isize + dz);
                    let fill = self.fill_at(ix, iy, iz);
                    if fill == Fill::Full {
                        continue;
                    }
                    let lo = Vec3::new(ix as Real, iy as Real, iz as Real) * e;
                    let d = dist_sq(lo, lo + e);
                    if let Fill::Mixed(_) = fill {
                        if d < best_sq {
                            best_sq = best_sq.min(void_cells_dist_sq(fill, lo, e, &dist_sq));
                        }
                    } else {
                        best_sq = best_sq.min(d);
                    }
                }
            }
        }
        Some(best_sq.sqrt())
    }

    /// Whether the horizontal segment `[a, b]` (`b.z = a.z`) lies in the
    /// containing solid of `a`'s element row, at least `inset` (and more
    /// than 0) from every non-solid part of that row and from the grid's
    /// sides: exact, box by box (the linking stage's connectors).
    pub fn segment_inside_in_plane(&self, a: Vec3, b: Vec3, inset: Real) -> bool {
        use crate::geometry::segment_box_distance_2d;
        let Some(([_, _, iz], _)) = self.grid.locate_local(a) else {
            return false;
        };
        if !self.contains_local(a) || !self.contains_local(b) {
            return false;
        }
        let e = self.grid.element_size();
        let r = inset.max(1e-9);
        let cell = |v: Real| (v / e).floor() as isize;
        let (x0, x1) = (cell(a.x.min(b.x) - r) - 1, cell(a.x.max(b.x) + r) + 1);
        let (y0, y1) = (cell(a.y.min(b.y) - r) - 1, cell(a.y.max(b.y) + r) + 1);
        let (pa, pb) = ([a.x, a.y], [b.x, b.y]);
        let c = e / SMOOTH_SUBDIVISION as Real;
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                let fill = self.fill_at(ix, iy, iz as isize);
                if fill == Fill::Full {
                    continue;
                }
                let lo = [ix as Real * e, iy as Real * e];
                let hi = [lo[0] + e, lo[1] + e];
                if segment_box_distance_2d(pa, pb, lo, hi) >= r {
                    continue;
                }
                let Fill::Mixed(_) = fill else {
                    return false;
                };
                for bj in 0..SMOOTH_SUBDIVISION {
                    for ai in 0..SMOOTH_SUBDIVISION {
                        if fill.cell(ai, bj) {
                            continue;
                        }
                        let clo = [lo[0] + ai as Real * c, lo[1] + bj as Real * c];
                        let chi = [clo[0] + c, clo[1] + c];
                        if segment_box_distance_2d(pa, pb, clo, chi) < r {
                            return false;
                        }
                    }
                }
            }
        }
        true
    }
}

/// The smallest `dist_sq` over the void raster cells of a mixed element
/// whose box starts at `lo` (edge `e`, one element high).
fn void_cells_dist_sq(
    fill: Fill,
    lo: Vec3,
    e: Real,
    dist_sq: &impl Fn(Vec3, Vec3) -> Real,
) -> Real {
    let k = SMOOTH_SUBDIVISION;
    let c = e / k as Real;
    let mut best = Real::INFINITY;
    for b in 0..k {
        for a in 0..k {
            if !fill.cell(a, b) {
                let clo = lo + Vec3::new(a as Real * c, b as Real * c, 0.0);
                best = best.min(dist_sq(clo, clo + Vec3::new(c, c, e)));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        Grid::new(2, 2, 1, 1.0, Vec3::ZERO).unwrap()
    }

    #[test]
    fn normalises_and_marks_solid() {
        let f = OrientationField::new(
            grid(),
            vec![1.0, 0.2, 0.5, 0.0],
            vec![
                Vec3::new(3.0, 0.0, 0.0),
                Vec3::ZERO,
                Vec3::new(0.0, 0.0, -2.0),
                Vec3::new(1.0, 1.0, 0.0),
            ],
            0.5,
        )
        .unwrap();
        assert_eq!(f.orientations()[0], Vec3::X);
        assert_eq!(f.orientations()[2], -Vec3::Z);
        assert!(f.is_solid(0) && !f.is_solid(1) && f.is_solid(2) && !f.is_solid(3));
        assert_eq!(f.solid_count(), 2);
    }

    #[test]
    fn normalisation_is_idempotent() {
        // A deterministic spread of directions and lengths.
        let n = 4096;
        let raw: Vec<Vec3> = (0..n)
            .map(|i| {
                let t = i as Real;
                Vec3::new((t * 0.37).sin(), (t * 1.13).cos(), (t * 0.071).sin() * 3.0)
                    * (1.0 + t * 0.01)
            })
            .collect();
        let g = Grid::new(n, 1, 1, 1.0, Vec3::ZERO).unwrap();
        let once = OrientationField::new(g, vec![1.0; n], raw, 0.5).unwrap();
        for o in once.orientations() {
            assert!((o.length() - 1.0).abs() <= UNIT_LENGTH_TOLERANCE, "{o}");
        }
        let twice =
            OrientationField::new(g, vec![1.0; n], once.orientations().to_vec(), 0.5).unwrap();
        assert!(twice == once, "renormalising changed a unit orientation");
    }

    #[test]
    fn errors_name_the_element_and_value() {
        let o = vec![Vec3::X; 4];
        let e = OrientationField::new(grid(), vec![1.0, 1.0, 1.0, Real::NAN], o.clone(), 0.5)
            .unwrap_err();
        assert!(matches!(
            e,
            FieldError::NonFiniteDensity {
                index: 3,
                coords: [1, 1, 0],
                ..
            }
        ));
        let e =
            OrientationField::new(grid(), vec![1.0, 1.5, 1.0, 1.0], o.clone(), 0.5).unwrap_err();
        assert!(e.to_string().contains("element 1 [1, 0, 0]") && e.to_string().contains("1.5"));
        let mut bad = o.clone();
        bad[2] = Vec3::new(0.0, Real::INFINITY, 0.0);
        let e = OrientationField::new(grid(), vec![1.0; 4], bad, 0.5).unwrap_err();
        assert!(matches!(
            e,
            FieldError::NonFiniteOrientation { index: 2, .. }
        ));
        let mut zero = o.clone();
        zero[0] = Vec3::ZERO;
        let e = OrientationField::new(grid(), vec![1.0; 4], zero, 0.5).unwrap_err();
        assert!(matches!(e, FieldError::ZeroOrientation { index: 0, .. }));
        let e = OrientationField::new(grid(), vec![1.0; 3], o.clone(), 0.5).unwrap_err();
        assert!(matches!(
            e,
            FieldError::LengthMismatch {
                what: "densities",
                got: 3,
                expected: 4
            }
        ));
        let e = OrientationField::new(grid(), vec![0.1; 4], o, 0.5).unwrap_err();
        assert!(matches!(e, FieldError::NoSolid { .. }));
    }

    /// A 5 × 4 × 1 field of varied densities, the smooth solid containing.
    fn smooth_field() -> OrientationField {
        let g = Grid::new(5, 4, 1, 1.0, Vec3::ZERO).unwrap();
        let d = (0..20)
            .map(|i| ((i as Real * 1.7).sin() * 0.6 + 0.55).clamp(0.0, 1.0))
            .collect();
        OrientationField::new(g, d, vec![Vec3::X; 20], 0.5)
            .unwrap()
            .with_solid_model(SolidModel::Smooth)
    }

    /// Points on a lattice that is not aligned with the raster.
    fn probes() -> impl Iterator<Item = Vec3> {
        (0..50).flat_map(|j| {
            (0..61).map(move |i| Vec3::new(i as Real * 0.0821, j as Real * 0.0797, 0.5))
        })
    }

    #[test]
    fn smooth_depth_is_the_distance_to_the_void_raster_cells() {
        let f = smooth_field();
        assert_eq!(f.solid_model(), SolidModel::Smooth);
        let max: Real = 0.8;
        let c = 1.0 / SMOOTH_SUBDIVISION as Real;
        let mut inside = 0;
        for p in probes() {
            // Brute force: every void raster cell of the grid, and the
            // outside of the grid.
            let mut best = max.min(p.x).min(5.0 - p.x).min(p.y).min(4.0 - p.y);
            for e in 0..20 {
                let [ex, ey, _] = f.grid().element_coords(e);
                for b in 0..SMOOTH_SUBDIVISION {
                    for a in 0..SMOOTH_SUBDIVISION {
                        if f.fill(e).cell(a, b) {
                            continue;
                        }
                        let lo = [ex as Real + a as Real * c, ey as Real + b as Real * c];
                        let dx = (lo[0] - p.x).max(p.x - lo[0] - c).max(0.0);
                        let dy = (lo[1] - p.y).max(p.y - lo[1] - c).max(0.0);
                        best = best.min(dx.hypot(dy));
                    }
                }
            }
            match f.depth_in_plane_local(p, max) {
                None => assert!(!f.contains_local(p)),
                Some(d) => {
                    inside += 1;
                    assert!(f.contains_local(p));
                    assert!((d - best).abs() < 1e-12, "{p}: {d} against {best}");
                }
            }
        }
        assert!(inside > 500, "{inside}");
        // Some solid is in void elements, and some of solid elements is out.
        let void_in = probes().filter(|&p| {
            f.contains_local(p)
                && !f.is_solid(
                    f.grid()
                        .locate_local(p)
                        .map(|(c, _)| f.grid().element_index(c[0], c[1], c[2]))
                        .unwrap(),
                )
        });
        assert!(void_in.count() > 0);
    }

    #[test]
    fn smooth_segments_inside_have_every_point_deep_enough() {
        let f = smooth_field();
        let pts: Vec<Vec3> = probes()
            .step_by(37)
            .filter(|&p| f.contains_local(p))
            .collect();
        let (mut yes, mut no) = (0, 0);
        for (i, &a) in pts.iter().enumerate() {
            for &b in pts.iter().skip(i + 1).step_by(5) {
                if (b - a).length() > 1.5 {
                    continue;
                }
                let r = 0.1;
                let ok = f.segment_inside_in_plane(a, b, r);
                let n = 200;
                let shallowest = (0..=n)
                    .map(|k| {
                        f.depth_in_plane_local(a.lerp(b, k as Real / n as Real), 1.0)
                            .unwrap_or(-1.0)
                    })
                    .fold(Real::INFINITY, Real::min);
                if ok {
                    yes += 1;
                    assert!(shallowest >= r - 1e-12, "{a} {b}: {shallowest}");
                } else {
                    no += 1;
                    // Refused: a sample is shallow, or the shallowest point
                    // lies between samples (within a step of r).
                    let step = (b - a).length() / n as Real;
                    assert!(shallowest < r + step, "{a} {b} refused at {shallowest}");
                }
            }
        }
        assert!(yes > 5 && no > 5, "{yes} {no}");
    }

    #[test]
    fn depth_measures_distance_to_void() {
        // Solid on the left column (ix = 0), void on the right.
        let f =
            OrientationField::new(grid(), vec![1.0, 0.0, 1.0, 0.0], vec![Vec3::X; 4], 0.5).unwrap();
        let d = f.depth_local(Vec3::new(0.7, 1.0, 0.5), 2.0).unwrap();
        assert!((d - 0.3).abs() < 1e-12, "{d}");
        let d = f.depth_local(Vec3::new(0.5, 1.0, 0.1), 2.0).unwrap();
        assert!((d - 0.1).abs() < 1e-12, "{d}");
        assert!(f.depth_local(Vec3::new(1.5, 0.5, 0.5), 2.0).is_none());
    }
}
