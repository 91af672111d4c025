//! One layer lattice for planar plans (a 3-axis printer needs one layer
//! height through the whole part).
//!
//! The paper's hexagon seeds put the roads of a planar field on layers
//! `d_sep·sin 60°` apart around *each element centre*, so a part several
//! elements thick gets interleaved lattices (heights no common layer height
//! fits) and no lattice fits the part's thickness. A layered plan instead:
//!
//! 1. **Projects** the orientations onto the layer plane when the field is
//!    nearly planar: every solid element's out-of-plane angle (its *tilt*)
//!    at most [`PlanParams::max_layer_tilt`]. The angle given up is
//!    reported ([`Tilt`]); a field tilted more is planned volumetrically,
//!    as the paper does (3-D printing is another matter).
//! 2. **Fits one lattice** to the solid's height: from the bottom of the
//!    lowest solid element row to the top of the highest, `n` layers of
//!    height `h = T / n`, with `n = ⌈T / h₀⌉` the fewest whole layers no
//!    taller than the target `h₀` ([`PlanParams::layer_height`], by default
//!    the hexagon's `d_sep·sin 60°`, which a road derived from a nozzle puts
//!    at 0.76 of the bore, the top of what slicers allow) — one fewer when
//!    roads stacked in adjacent layers would come closer than `d_term`.
//!    `h` is rounded to whole micrometres,
//!    so every layer's Z is exact at the G-code's 0.001 mm. Road centres
//!    lie at `base + (k + ½)·h`, half a layer inside the bottom and top faces.
//!    A part whose thickness varies keeps the one lattice.
//! 3. **Seeds on the lattice**: every solid element seeds every layer that
//!    crosses it (at the element's centre in X and Y), and a path's hexagon
//!    becomes the lattice hexagon ([`LayerLattice::hexagon`]): two seeds
//!    `d_sep` beside it in its own layer and four `d_sep/2` beside it in
//!    the layers above and below — the paper's hexagon with its rows moved
//!    onto the lattice. A projected field has no vertical component, so
//!    RK4 and the Hermite curve keep a path's Z exactly: every road lies on
//!    a layer.

use crate::field::OrientationField;
use crate::params::PlanParams;
use crate::{Real, Vec3};
use serde::Serialize;

/// The layer lattice of a layered plan, in local coordinates (grid origin
/// at 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LayerLattice {
    /// Local z of the bottom of the first layer (the solid's lowest face).
    pub base: Real,
    /// Layer height (mm), a whole number of micrometres.
    pub height: Real,
    /// Number of layers.
    pub count: usize,
}

/// How far the field's orientations leave the layer plane (degrees), over
/// the solid elements: what a layered plan gives up.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Tilt {
    /// Mean out-of-plane angle.
    pub mean_deg: Real,
    /// Largest out-of-plane angle.
    pub max_deg: Real,
}

/// How a field is planned.
#[derive(Debug, Clone, PartialEq)]
pub enum Layout {
    /// On one layer lattice, orientations projected onto the layer plane.
    Layered {
        /// The lattice.
        lattice: LayerLattice,
        /// The out-of-plane angle the projection gave up.
        tilt: Tilt,
    },
    /// On curved layers ([`crate::plan::curved`]): a layered plan of the
    /// flattened field lifted onto a height map.
    Curved {
        /// The lattice in the flattened space (local z there).
        lattice: LayerLattice,
        /// The angle between the field and the layer surface.
        tilt: Tilt,
        /// The layers' steepest slope (degrees).
        max_slope_deg: Real,
    },
    /// Volumetrically, the paper's hexagon seeds (a field tilted more than
    /// [`PlanParams::max_layer_tilt`], or `layered = false`).
    Volumetric {
        /// The field's tilt.
        tilt: Tilt,
    },
}

impl Layout {
    /// The lattice of a (flat) layered plan; `None` for curved and
    /// volumetric plans.
    pub fn lattice(&self) -> Option<&LayerLattice> {
        match self {
            Layout::Layered { lattice, .. } => Some(lattice),
            Layout::Volumetric { .. } | Layout::Curved { .. } => None,
        }
    }

    /// The field's tilt.
    pub fn tilt(&self) -> Tilt {
        match self {
            Layout::Layered { tilt, .. }
            | Layout::Curved { tilt, .. }
            | Layout::Volumetric { tilt } => *tilt,
        }
    }
}

/// Out-of-plane angle of a unit orientation (degrees).
fn tilt_deg(o: Vec3) -> Real {
    o.z.abs().min(1.0).asin().to_degrees()
}

/// The tilt of `field`'s solid orientations.
pub fn tilt(field: &OrientationField) -> Tilt {
    let (mut sum, mut max, mut n) = (0.0, 0.0_f64, 0usize);
    for (i, &o) in field.orientations().iter().enumerate() {
        if field.is_solid(i) {
            let t = tilt_deg(o);
            sum += t;
            max = max.max(t);
            n += 1;
        }
    }
    Tilt {
        mean_deg: if n > 0 { sum / n as Real } else { 0.0 },
        max_deg: max,
    }
}

/// The lattice `field` is planned on, or `None` when it is planned
/// volumetrically: [`layout`]'s decision without projecting the field.
pub fn lattice(field: &OrientationField, params: &PlanParams) -> Option<LayerLattice> {
    lattice_for_tilt(field, params, tilt(field))
}

fn lattice_for_tilt(
    field: &OrientationField,
    params: &PlanParams,
    t: Tilt,
) -> Option<LayerLattice> {
    (params.layered() && t.max_deg <= params.max_layer_tilt())
        .then(|| LayerLattice::fit(field, params))
}

/// Decides how `field` is planned and returns the field the planner
/// follows: `field` itself when it is planned volumetrically or is exactly
/// planar, else its orientations projected onto the layer plane; either
/// containing by the plan's solid model (`Some` whenever that differs
/// from `field`'s).
pub fn layout(field: &OrientationField, params: &PlanParams) -> (Layout, Option<OrientationField>) {
    let t = tilt(field);
    let (layout, projected) = match lattice_for_tilt(field, params, t) {
        None => (Layout::Volumetric { tilt: t }, None),
        Some(lattice) => (
            Layout::Layered { lattice, tilt: t },
            (t.max_deg > 0.0).then(|| project(field)),
        ),
    };
    // The field as planned also contains by the plan's solid model.
    let model = params.solid_model();
    let projected = match projected {
        Some(f) => Some(f.with_solid_model(model)),
        None if field.solid_model() != model => Some(field.clone().with_solid_model(model)),
        None => None,
    };
    (layout, projected)
}

/// `field` with every orientation projected onto the XY plane (and
/// normalised). Solid elements are at most 60° out of plane (the largest
/// [`PlanParams::max_layer_tilt`]), so no projection vanishes.
fn project(field: &OrientationField) -> OrientationField {
    let orientations = field
        .orientations()
        .iter()
        .map(|&o| {
            let p = Vec3::new(o.x, o.y, 0.0);
            if p.length_squared() > 0.0 {
                p.normalize()
            } else {
                Vec3::ZERO
            }
        })
        .collect();
    OrientationField::new(
        *field.grid(),
        field.densities().to_vec(),
        orientations,
        field.solid_threshold(),
    )
    .expect("projecting a valid field with solid tilts <= 60 degrees keeps it valid")
}

impl LayerLattice {
    /// The lattice fitted to the solid's height (module docs, step 2).
    pub fn fit(field: &OrientationField, params: &PlanParams) -> Self {
        let grid = field.grid();
        let [_, _, nz] = grid.dims();
        let rows: Vec<usize> = (0..nz)
            .filter(|&iz| {
                let [nx, ny, _] = grid.dims();
                (0..nx * ny).any(|j| field.is_solid(j + nx * ny * iz))
            })
            .collect();
        // A valid field has a solid element, hence a row.
        let (lo, hi) = (rows[0], rows[rows.len() - 1]);
        let e = grid.element_size();
        let base = lo as Real * e;
        let thickness = (hi + 1 - lo) as Real * e;
        Self::fit_thickness(base, thickness, params)
    }

    /// The lattice for a solid `thickness` mm high whose bottom is at
    /// local z `base`.
    pub fn fit_thickness(base: Real, thickness: Real, params: &PlanParams) -> Self {
        let target = params.layer_height();
        let min = params.d_term_planned();
        // A hair of slack so a thickness of exactly k targets is k layers.
        let mut n = ((thickness / target - 1e-9).ceil() as usize).max(1);
        while n > 1 && thickness / (n as Real) < min {
            n -= 1;
        }
        let height = ((thickness / n as Real) * 1e3).round() / 1e3;
        Self {
            base,
            height,
            count: n,
        }
    }

    /// Local z of the road centres of layer `k`.
    #[inline]
    pub fn level(&self, k: usize) -> Real {
        self.base + (k as Real + 0.5) * self.height
    }

    /// The layer whose road centres are nearest local `z` (clamped).
    #[inline]
    pub fn index(&self, z: Real) -> usize {
        let k = ((z - self.base) / self.height - 0.5).round();
        (k.max(0.0) as usize).min(self.count.saturating_sub(1))
    }

    /// The layers whose road centres lie in `[z0, z1)`.
    pub fn levels_in(&self, z0: Real, z1: Real) -> impl Iterator<Item = usize> + '_ {
        (0..self.count).filter(move |&k| {
            let z = self.level(k);
            z >= z0 && z < z1
        })
    }

    /// The lattice hexagon around `x` (on layer [`Self::index`] of its z)
    /// for a path with horizontal unit tangent `t`: vertex `k` lies at
    /// `x + u·d_sep·cos(60°k)` in the layer `sign(sin 60°k)` above, with
    /// `u = normalize(ẑ × t)` — [`crate::seed::hexagon`]'s order and in-plane
    /// rotation, its rows moved onto the lattice. Vertices in a layer the
    /// lattice does not have are left out.
    pub fn hexagon(&self, x: Vec3, t: Vec3, d_sep: Real, out: &mut Vec<Vec3>) {
        let (u, _) = crate::seed::normal_frame(t);
        let k = self.index(x.z) as isize;
        const ROWS: [isize; 6] = [0, 1, 1, 0, -1, -1];
        for (v, &row) in ROWS.iter().enumerate() {
            let layer = k + row;
            if layer < 0 || layer >= self.count as isize {
                continue;
            }
            let a = (v as Real) * std::f64::consts::FRAC_PI_3;
            let p = x + u * (d_sep * a.cos());
            out.push(Vec3::new(p.x, p.y, self.level(layer as usize)));
        }
    }

    /// How many seeds [`Self::hexagon`] gives on the layer of `z`.
    pub fn hexagon_len(&self, z: Real) -> usize {
        let k = self.index(z);
        2 + 2 * usize::from(k > 0) + 2 * usize::from(k + 1 < self.count)
    }

    /// The lattice seeds of solid element `e` of `field` (local
    /// coordinates): its centre in X and Y on every layer whose road
    /// centres cross it, lowest first.
    pub fn element_seeds<'f>(
        &'f self,
        field: &'f OrientationField,
        e: usize,
    ) -> impl Iterator<Item = Vec3> + 'f {
        let grid = field.grid();
        let [ix, iy, iz] = grid.element_coords(e);
        let size = grid.element_size();
        let c = grid.element_center_local([ix, iy, iz]);
        let solid = field.is_solid(e);
        self.levels_in(iz as Real * size, (iz + 1) as Real * size)
            .filter(move |_| solid)
            .map(move |k| Vec3::new(c.x, c.y, self.level(k)))
    }

    /// Element-centre seeds of the lattice: [`Self::element_seeds`] of
    /// every element (the placement sorts seeds canonically, so their order
    /// here does not matter).
    pub fn seeds(&self, field: &OrientationField) -> Vec<Vec3> {
        (0..field.grid().element_count())
            .flat_map(|e| self.element_seeds(field, e))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlanConfig;

    fn params() -> PlanParams {
        PlanParams::default()
    }

    trait WithLayer {
        fn clone_with_layer(&self, h: Real) -> PlanParams;
    }

    impl WithLayer for PlanParams {
        fn clone_with_layer(&self, h: Real) -> PlanParams {
            PlanParams::new(PlanConfig {
                layer_height: h,
                ..self.config().clone()
            })
            .unwrap()
        }
    }

    #[test]
    fn whole_layers_fill_the_thickness() {
        let p = params();
        // A 1 mm plate: two layers of 0.5, as a slicer lays them.
        let l = LayerLattice::fit_thickness(0.0, 1.0, &p);
        assert_eq!((l.count, l.height), (2, 0.5));
        // 4 mm: 7 layers of 0.571 (target 0.606).
        let l = LayerLattice::fit_thickness(0.0, 4.0, &p);
        assert_eq!((l.count, l.height), (7, 0.571));
        // 0.85 mm: never a layer over the target, so two of 0.425.
        let l = LayerLattice::fit_thickness(0.0, 0.85, &p);
        assert_eq!((l.count, l.height), (2, 0.425));
        // Exactly two targets: two layers. A thin sheet keeps one layer as
        // thick as it is.
        let l = LayerLattice::fit_thickness(0.0, 1.2, &p.clone_with_layer(0.6));
        assert_eq!((l.count, l.height), (2, 0.6));
        let l = LayerLattice::fit_thickness(2.0, 0.25, &p);
        assert_eq!((l.count, l.height, l.level(0)), (1, 0.25, 2.125));
    }

    #[test]
    fn stacked_roads_keep_d_term() {
        // Target 0.41 with d_term 0.4: 0.81 mm rounds to two layers of
        // 0.405 — under d_term + margin, so one layer.
        let p = PlanParams::new(PlanConfig {
            layer_height: 0.41,
            ..PlanConfig::default()
        })
        .unwrap();
        let l = LayerLattice::fit_thickness(0.0, 0.81, &p);
        assert_eq!(l.count, 1);
    }

    #[test]
    fn lattice_hexagon_sits_on_the_lattice() {
        let l = LayerLattice {
            base: 0.0,
            height: 0.5,
            count: 3,
        };
        let x = Vec3::new(1.0, 1.0, l.level(1));
        let mut h = Vec::new();
        l.hexagon(x, Vec3::X, 0.7, &mut h);
        assert_eq!(h.len(), 6);
        for p in &h {
            let k = l.index(p.z);
            assert_eq!(p.z, l.level(k));
        }
        // Bottom layer: the row below is left out.
        h.clear();
        l.hexagon(Vec3::new(1.0, 1.0, l.level(0)), Vec3::X, 0.7, &mut h);
        assert_eq!(h.len(), 4);
        // Reversing the tangent gives the same points.
        let (mut a, mut b) = (Vec::new(), Vec::new());
        l.hexagon(x, Vec3::new(0.6, 0.8, 0.0), 0.7, &mut a);
        l.hexagon(x, Vec3::new(-0.6, -0.8, 0.0), 0.7, &mut b);
        for p in &a {
            assert!(b.iter().any(|q| (*q - *p).length() < 1e-12));
        }
    }
}

#[cfg(test)]
mod properties {
    use super::*;
    use crate::geometry::segment_segment_distance_sq;
    use crate::grid::Grid;
    use proptest::prelude::*;

    /// A smooth planar field on `nx × ny × nz` unit elements, solid where
    /// a smooth density is high: the direction turns with x, y and z.
    fn field(
        nx: usize,
        ny: usize,
        nz: usize,
        a: Real,
        b: Real,
        c: Real,
        origin: Vec3,
    ) -> OrientationField {
        let g = Grid::new(nx, ny, nz, 1.0, origin).unwrap();
        let n = g.element_count();
        let (mut d, mut o) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let p = g.element_center_local(g.element_coords(i));
            let t = a * p.x + b * p.y + c * p.z;
            o.push(Vec3::new(t.cos(), t.sin(), 0.0));
            d.push(if (p.x * 0.7 + p.y * 1.3).sin() > -0.6 {
                1.0
            } else {
                0.0
            });
        }
        OrientationField::new(g, d, o, 0.5).unwrap()
    }

    fn min_spacing(paths: &[Vec<Vec3>]) -> Real {
        let mut best = Real::INFINITY;
        for (i, p) in paths.iter().enumerate() {
            for q in &paths[i + 1..] {
                for s in p.windows(2) {
                    for t in q.windows(2) {
                        best = best.min(segment_segment_distance_sq(s[0], s[1], t[0], t[1]));
                    }
                }
            }
        }
        best.sqrt()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

        /// Random planar fields several elements thick: every road lies on
        /// a level of the one lattice, distinct roads keep d_term, and the
        /// plan ignores stored signs and where the grid sits.
        #[test]
        fn planar_fields_print_on_one_lattice(
            nx in 6usize..12, ny in 4usize..8, nz in 2usize..5,
            a in -0.4..0.4f64, b in -0.4..0.4f64, c in -0.5..0.5f64,
            shift in -5.0..5.0f64,
        ) {
            let f = field(nx, ny, nz, a, b, c, Vec3::new(1.0, -2.0, 0.5));
            let params = PlanParams::default();
            let plan = crate::plan::plan(&f, &params);
            let lattice = *plan.layout.lattice().expect("a planar field is layered");
            // The solid spans the grid's height: whole layers fill it.
            let want = LayerLattice::fit_thickness(0.0, nz as Real, &params);
            prop_assert_eq!(lattice, want);
            let z0 = f.grid().origin().z;
            for p in plan.paths.iter().chain(&plan.streamlines) {
                for q in p {
                    let k = lattice.index(q.z - z0);
                    prop_assert_eq!(q.z, lattice.level(k) + z0);
                }
            }
            let s = min_spacing(&plan.paths);
            prop_assert!(s >= params.d_term_planned() - 1e-9, "spacing {s}");
            prop_assert_eq!(&crate::plan::plan(&f.flipped(), &params).paths, &plan.paths);
            let moved = f.translated_to(f.grid().origin() + Vec3::new(shift, -shift, 2.0 * shift)).unwrap();
            let offset = moved.grid().origin() - f.grid().origin();
            let m = crate::plan::plan(&moved, &params);
            prop_assert_eq!(m.paths.len(), plan.paths.len());
            for (p, q) in plan.paths.iter().zip(&m.paths) {
                prop_assert_eq!(p.len(), q.len());
                for (x, y) in p.iter().zip(q) {
                    prop_assert!((*x + offset - *y).length() < 1e-9);
                }
            }
        }
    }
}
