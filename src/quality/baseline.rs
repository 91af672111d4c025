//! The standard-slicer baseline: rectilinear roads that ignore the field.
//!
//! A layer-based planner of the kind the paper compared against (Slic3r's
//! rectilinear solid infill): for every layer Z it takes the solid's cross
//! section, insets it by half a road, and fills it with straight parallel
//! roads one road width apart, the direction alternating from layer to
//! layer. The result is a set of polylines in the same form as the
//! planner's ([`Baseline::paths`], world coordinates), so the same
//! [`metrics::compute`](crate::metrics::compute), [`order`](crate::order)
//! and [`emit`](crate::gcode::emit) apply to both and the figures compare.
//!
//! # Construction
//!
//! * **Cross section.** Layer Z (world) lies in element layer
//!   `iz = ⌊(Z − origin.z) / e⌋`; the section is the union of the squares of
//!   the solid elements `(ix, iy, iz)`. A Z outside the grid gives an empty
//!   layer.
//! * **Inset.** A road centre `p` is allowed where the distance from `p` to
//!   everything not in the section (void elements of the layer and the
//!   outside of the grid) is at least [`BaselineOptions::inset`]
//!   (default `w/2`, so the road's edge touches the surface). This is
//!   exact: the forbidden region is the union of the void squares dilated by
//!   the inset (rounded squares) and the grid's bounding rectangle shrunk by
//!   it, and every road line is cut against each of them analytically.
//! * **Roads.** Lines at angle θ (measured from +X) at offsets
//!   `s_min + inset + k·spacing` along the line normal, where `s_min` is the
//!   smallest normal offset of the grid's rectangle; so for θ = 0 the first
//!   road runs `inset` above the grid's lower face. The allowed pieces of
//!   every line, at least [`BaselineOptions::min_length`] long, are the
//!   roads (two points each). Roads are not joined into a zigzag; the print
//!   order ([`order`](crate::order)) flips every other one, and travel
//!   between neighbours is one road width.
//! * **Angles.** [`Infill::Diagonal`] (default): +45° on even layers, −45°
//!   on odd ones, as Slic3r and PrusaSlicer do for rectilinear solid infill;
//!   [`Infill::Orthogonal`]: 0° / 90°.
//!
//! The layer Zs are an input: pass the planned layers' Zs (see
//! [`order::Ordering::layers`](crate::order::Ordering)) so that both plans
//! have the same layers. No perimeter loop is laid (vdpg's own plan has
//! none either).

use crate::field::OrientationField;
use crate::{DepositionPath, Real, Vec3};
use thiserror::Error;

/// Most roads (line candidates) over all layers before
/// [`BaselineError::TooManyLines`]: 2²⁴.
pub const MAX_LINES: u64 = 1 << 24;

/// Most (line, void element) intersections computed before
/// [`BaselineError::TooManyLines`]: 2²⁸.
pub const MAX_CUTS: u64 = 1 << 28;

/// Road directions from layer to layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Infill {
    /// +45° on even layers, −45° on odd ones (slicers' default).
    #[default]
    Diagonal,
    /// 0° on even layers, 90° on odd ones.
    Orthogonal,
}

impl Infill {
    /// Road angle (radians from +X) of layer `k`.
    pub fn angle(self, k: usize) -> Real {
        let even = k.is_multiple_of(2);
        match (self, even) {
            (Infill::Diagonal, true) => std::f64::consts::FRAC_PI_4,
            (Infill::Diagonal, false) => -std::f64::consts::FRAC_PI_4,
            (Infill::Orthogonal, true) => 0.0,
            (Infill::Orthogonal, false) => std::f64::consts::FRAC_PI_2,
        }
    }
}

/// Settings of [`rectilinear`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineOptions {
    /// Distance between neighbouring road centrelines (mm); a slicer's
    /// 100 % infill: the road width (default 0.7 mm, the paper's `d_sep`).
    pub spacing: Real,
    /// Smallest distance from a road centreline to the surface (mm);
    /// default 0.35, half the road width.
    pub inset: Real,
    /// Shortest road kept (mm); default 0.35. Shorter pieces (corners of
    /// diagonal lines) are dropped, as slicers drop tiny infill.
    pub min_length: Real,
    /// Road directions.
    pub infill: Infill,
}

impl Default for BaselineOptions {
    fn default() -> Self {
        Self::for_road(0.7)
    }
}

impl BaselineOptions {
    /// The settings for road width `w`: spacing `w`, inset `w/2`, shortest
    /// road `w/2`, diagonal infill.
    pub fn for_road(w: Real) -> Self {
        Self {
            spacing: w,
            inset: w / 2.0,
            min_length: w / 2.0,
            infill: Infill::Diagonal,
        }
    }
}

/// Why [`rectilinear`] refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BaselineError {
    /// An option is out of range (spacing must be positive, inset and
    /// shortest road non-negative, all finite).
    #[error("baseline option {name} must be a finite number {rule}, got {}", crate::model::Num(*.value))]
    BadOption {
        /// Option name.
        name: &'static str,
        /// What it must be.
        rule: &'static str,
        /// The value given.
        value: Real,
    },
    /// A layer Z is not finite.
    #[error("baseline layer {layer} has a Z that is not finite: {z}")]
    NonFiniteZ {
        /// Index in the input.
        layer: usize,
        /// The value given.
        z: Real,
    },
    /// The work would exceed [`MAX_LINES`] or [`MAX_CUTS`] (the spacing is
    /// tiny for the grid).
    #[error(
        "the baseline would need more than {limit} {what}: the spacing is too small for the grid"
    )]
    TooManyLines {
        /// What ran over.
        what: &'static str,
        /// The limit.
        limit: u64,
    },
}

/// One layer of a [`Baseline`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineLayer {
    /// Z of the layer (world, mm).
    pub z: Real,
    /// Road angle (degrees from +X).
    pub angle_deg: Real,
    /// Roads laid in the layer.
    pub roads: usize,
}

/// The result of [`rectilinear`].
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    /// Roads (two points each, world coordinates), layer after layer in the
    /// order of the input Zs.
    pub paths: Vec<DepositionPath>,
    /// Per input Z.
    pub layers: Vec<BaselineLayer>,
}

/// Rectilinear roads filling the cross sections of `field`'s solid at
/// `layer_zs` (world Z, any order; see the module docs). Never panics.
pub fn rectilinear(
    field: &OrientationField,
    layer_zs: &[Real],
    opts: &BaselineOptions,
) -> Result<Baseline, BaselineError> {
    let bad = |name, rule, value| BaselineError::BadOption { name, rule, value };
    if !(opts.spacing.is_finite() && opts.spacing > 0.0) {
        return Err(bad("spacing", "> 0", opts.spacing));
    }
    if !(opts.inset.is_finite() && opts.inset >= 0.0) {
        return Err(bad("inset", ">= 0", opts.inset));
    }
    if !(opts.min_length.is_finite() && opts.min_length >= 0.0) {
        return Err(bad("min_length", ">= 0", opts.min_length));
    }
    if let Some((layer, &z)) = layer_zs.iter().enumerate().find(|(_, z)| !z.is_finite()) {
        return Err(BaselineError::NonFiniteZ { layer, z });
    }
    let grid = field.grid();
    let e = grid.element_size();
    let ext = grid.extent();
    // Work limits first: lines per layer from the rectangle's width across.
    let lines_per_layer = ((ext.x + ext.y) / opts.spacing).ceil() + 2.0;
    if lines_per_layer * layer_zs.len() as Real > MAX_LINES as Real {
        return Err(BaselineError::TooManyLines {
            what: "roads",
            limit: MAX_LINES,
        });
    }
    let rho = e * std::f64::consts::FRAC_1_SQRT_2 + opts.inset;
    let [nx, ny, nz] = grid.dims();
    let lines_per_cell = (2.0 * rho / opts.spacing).ceil() + 1.0;
    if lines_per_cell * (nx * ny) as Real * layer_zs.len() as Real > MAX_CUTS as Real {
        return Err(BaselineError::TooManyLines {
            what: "road cuts",
            limit: MAX_CUTS,
        });
    }

    let mut out = Baseline {
        paths: Vec::new(),
        layers: Vec::with_capacity(layer_zs.len()),
    };
    for (k, &z) in layer_zs.iter().enumerate() {
        let theta = opts.infill.angle(k);
        let z_local = z - grid.origin().z;
        let iz = (z_local / e).floor();
        let before = out.paths.len();
        if iz >= 0.0 && iz < nz as Real {
            let iz = iz as usize;
            let void: Vec<[usize; 2]> = (0..ny)
                .flat_map(|iy| (0..nx).map(move |ix| [ix, iy]))
                .filter(|&[ix, iy]| !field.is_solid(grid.element_index(ix, iy, iz)))
                .collect();
            if void.len() < nx * ny {
                let section = Section {
                    e,
                    size: [ext.x, ext.y],
                    void: &void,
                };
                for (a, b) in section.roads(theta, opts) {
                    let to_world = |p: [Real; 2]| {
                        grid.to_world(Vec3::new(p[0], p[1], 0.0)) + Vec3::Z * z_local
                    };
                    out.paths.push(vec![to_world(a), to_world(b)]);
                }
            }
        }
        out.layers.push(BaselineLayer {
            z,
            angle_deg: theta.to_degrees(),
            roads: out.paths.len() - before,
        });
    }
    Ok(out)
}

/// One layer's cross section in local XY.
struct Section<'a> {
    e: Real,
    /// The grid rectangle `[0, size[0]] × [0, size[1]]`.
    size: [Real; 2],
    /// Void elements of the layer.
    void: &'a [[usize; 2]],
}

impl Section<'_> {
    /// The allowed pieces of every road line at angle `theta`, as end-point
    /// pairs in local XY.
    fn roads(&self, theta: Real, opts: &BaselineOptions) -> Vec<([Real; 2], [Real; 2])> {
        let d = [theta.cos(), theta.sin()];
        let n = [-d[1], d[0]];
        let [sx, sy] = self.size;
        let corners = [[0.0, 0.0], [sx, 0.0], [0.0, sy], [sx, sy]];
        let s_of = |p: [Real; 2]| p[0] * n[0] + p[1] * n[1];
        let s_min = corners
            .iter()
            .map(|&c| s_of(c))
            .fold(Real::INFINITY, Real::min);
        let s_max = corners
            .iter()
            .map(|&c| s_of(c))
            .fold(Real::NEG_INFINITY, Real::max);
        let first = s_min + opts.inset;
        if first > s_max {
            return Vec::new();
        }
        let count = ((s_max - first) / opts.spacing).floor() as usize + 1;
        // Void cells touching each line: a cell's dilated square lies within
        // ρ of its centre.
        let rho = self.e * std::f64::consts::FRAC_1_SQRT_2 + opts.inset;
        let mut near: Vec<Vec<usize>> = vec![Vec::new(); count];
        for (i, &[ix, iy]) in self.void.iter().enumerate() {
            let c = [(ix as Real + 0.5) * self.e, (iy as Real + 0.5) * self.e];
            let s = s_of(c);
            let lo = ((s - rho - first) / opts.spacing).ceil().max(0.0);
            let hi = ((s + rho - first) / opts.spacing).floor();
            if hi < 0.0 || lo >= count as Real {
                continue;
            }
            for cells in &mut near[lo as usize..=(hi as usize).min(count - 1)] {
                cells.push(i);
            }
        }
        let r = opts.inset;
        let mut out = Vec::new();
        let mut cuts: Vec<(Real, Real)> = Vec::new();
        for (k, cells) in near.iter().enumerate() {
            let s = first + k as Real * opts.spacing;
            let o = [n[0] * s, n[1] * s];
            let Some((t0, t1)) = clip_rect(o, d, [r, r], [sx - r, sy - r]) else {
                continue;
            };
            cuts.clear();
            for &i in cells {
                let [ix, iy] = self.void[i];
                let lo = [ix as Real * self.e, iy as Real * self.e];
                let hi = [lo[0] + self.e, lo[1] + self.e];
                if let Some(c) = clip_rounded(o, d, lo, hi, r) {
                    cuts.push(c);
                }
            }
            cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut start = t0;
            let mut emit = |a: Real, b: Real| {
                if b - a >= opts.min_length && b > a {
                    out.push((
                        [o[0] + a * d[0], o[1] + a * d[1]],
                        [o[0] + b * d[0], o[1] + b * d[1]],
                    ));
                }
            };
            for &(c0, c1) in &cuts {
                if c0 > start {
                    emit(start, c0.min(t1));
                }
                start = start.max(c1);
                if start >= t1 {
                    break;
                }
            }
            if start < t1 {
                emit(start, t1);
            }
        }
        out
    }
}

/// Parameter interval of the line `o + t·d` inside the rectangle
/// `[lo, hi]` (closed), if any.
fn clip_rect(o: [Real; 2], d: [Real; 2], lo: [Real; 2], hi: [Real; 2]) -> Option<(Real, Real)> {
    let (mut t0, mut t1) = (Real::NEG_INFINITY, Real::INFINITY);
    for a in 0..2 {
        if lo[a] > hi[a] {
            return None;
        }
        if d[a].abs() < 1e-15 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return None;
            }
        } else {
            let (u, v) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
            t0 = t0.max(u.min(v));
            t1 = t1.min(u.max(v));
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

/// Parameter interval of the line `o + t·d` (`d` a unit vector) within
/// distance `r` of the rectangle `[lo, hi]`, if any: the union of two
/// crossed rectangles and four corner discs, which is convex.
fn clip_rounded(
    o: [Real; 2],
    d: [Real; 2],
    lo: [Real; 2],
    hi: [Real; 2],
    r: Real,
) -> Option<(Real, Real)> {
    let mut acc: Option<(Real, Real)> = None;
    let mut add = |iv: Option<(Real, Real)>| {
        if let Some((a, b)) = iv {
            acc = Some(match acc {
                Some((x, y)) => (x.min(a), y.max(b)),
                None => (a, b),
            });
        }
    };
    add(clip_rect(o, d, [lo[0] - r, lo[1]], [hi[0] + r, hi[1]]));
    add(clip_rect(o, d, [lo[0], lo[1] - r], [hi[0], hi[1] + r]));
    for c in [lo, [hi[0], lo[1]], [lo[0], hi[1]], hi] {
        let w = [c[0] - o[0], c[1] - o[1]];
        let along = w[0] * d[0] + w[1] * d[1];
        let perp_sq = (w[0] * w[0] + w[1] * w[1]) - along * along;
        let disc = r * r - perp_sq;
        if disc >= 0.0 {
            let h = disc.sqrt();
            add(Some((along - h, along + h)));
        }
    }
    acc
}

#[cfg(test)]
mod tests;
