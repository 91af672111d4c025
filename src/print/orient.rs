//! The build direction: which way up a part is printed.
//!
//! A printer lays each layer on the one below, so a part's faces that look
//! down over nothing (overhangs) need support, and the field's climb out of
//! the layers is what flat layers give up. A grid field turns onto any of
//! its six axis directions exactly: [`reorient`] applies the proper
//! rotation (never a mirror) that brings [`BuildDirection`] up to `+Z`,
//! and [`choose`] scores the six ([`BuildScore`]) and picks one:
//!
//! 1. the fewest **overhanging elements**: solid elements not on the bed
//!    whose element below is void — each needs support or a bridge;
//! 2. among those within [`OVERHANG_TIE`] of the fewest, the least **climb**:
//!    the solid elements' mean angle between orientation and layer plane,
//!    what flat layers give up;
//! 3. then the lowest part, then the order of [`BuildDirection::ALL`]
//!    (`+z` first, so a part already upright stays as it is).

use crate::field::{FieldError, OrientationField};
use crate::grid::Grid;
use crate::{Real, Vec3};
use std::fmt;
use std::str::FromStr;

/// Overhang counts within this share of the solid elements of the fewest
/// count as tied, and the climb decides.
pub const OVERHANG_TIE: Real = 0.005;

/// One of the field's six axis directions, to point up (`+Z`) on the bed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BuildDirection {
    /// The field's `+z`: as given.
    PosZ,
    /// `−z`: upside down (a half turn about `x`).
    NegZ,
    /// `+x` up (a quarter turn about `y`).
    PosX,
    /// `−x` up.
    NegX,
    /// `+y` up (a quarter turn about `x`).
    PosY,
    /// `−y` up.
    NegY,
}

impl BuildDirection {
    /// All six, in the order ties are broken.
    pub const ALL: [Self; 6] = [
        Self::PosZ,
        Self::NegZ,
        Self::PosX,
        Self::NegX,
        Self::PosY,
        Self::NegY,
    ];

    /// The name as written on the command line: `+z`, `-x`, ….
    pub fn name(self) -> &'static str {
        match self {
            Self::PosZ => "+z",
            Self::NegZ => "-z",
            Self::PosX => "+x",
            Self::NegX => "-x",
            Self::PosY => "+y",
            Self::NegY => "-y",
        }
    }

    /// For each new axis (x, y, z), the field axis it takes and its sign:
    /// a signed permutation of determinant +1, with the new `z` the build
    /// direction.
    fn axes(self) -> [(usize, Real); 3] {
        match self {
            Self::PosZ => [(0, 1.0), (1, 1.0), (2, 1.0)],
            // A half turn about x: (x, −y, −z).
            Self::NegZ => [(0, 1.0), (1, -1.0), (2, -1.0)],
            // A quarter turn about y: (−z, y, x).
            Self::PosX => [(2, -1.0), (1, 1.0), (0, 1.0)],
            // (z, y, −x).
            Self::NegX => [(2, 1.0), (1, 1.0), (0, -1.0)],
            // A quarter turn about x: (x, −z, y).
            Self::PosY => [(0, 1.0), (2, -1.0), (1, 1.0)],
            // (x, z, −y).
            Self::NegY => [(0, 1.0), (2, 1.0), (1, -1.0)],
        }
    }

    /// The rotation as a map of directions (field frame to printed frame).
    pub fn rotate(self, v: Vec3) -> Vec3 {
        let a = v.to_array();
        let [x, y, z] = self.axes().map(|(i, s)| s * a[i]);
        Vec3::new(x, y, z)
    }
}

impl fmt::Display for BuildDirection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A build direction that is not one of `+x -x +y -y +z -z`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a build direction: one of +x, -x, +y, -y, +z, -z")]
pub struct ParseBuildDirectionError(pub String);

impl FromStr for BuildDirection {
    type Err = ParseBuildDirectionError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        let t = t.strip_prefix('+').unwrap_or(&t);
        Ok(match t {
            "z" => Self::PosZ,
            "-z" => Self::NegZ,
            "x" => Self::PosX,
            "-x" => Self::NegX,
            "y" => Self::PosY,
            "-y" => Self::NegY,
            _ => return Err(ParseBuildDirectionError(s.to_string())),
        })
    }
}

/// The field turned so that `dir` points up: densities and orientations
/// moved with their elements, orientations rotated, the grid's origin and
/// element size kept (the part's lowest corner stays where the field's
/// was), the solid model and threshold kept. `+z` gives the field back as
/// it is.
///
/// # Errors
///
/// None for a valid field (the result is the same data rearranged);
/// [`FieldError`] only if the rearranged grid were refused.
pub fn reorient(
    field: &OrientationField,
    dir: BuildDirection,
) -> Result<OrientationField, FieldError> {
    if dir == BuildDirection::PosZ {
        return Ok(field.clone());
    }
    let g = field.grid();
    let old = g.dims();
    let axes = dir.axes();
    let dims = axes.map(|(i, _)| old[i]);
    let grid = Grid::new(dims[0], dims[1], dims[2], g.element_size(), g.origin())?;
    let n = g.element_count();
    let (mut dens, mut ori) = (vec![0.0; n], vec![Vec3::ZERO; n]);
    for (k, (&d, &o)) in field
        .densities()
        .iter()
        .zip(field.orientations())
        .enumerate()
    {
        let c = g.element_coords(k);
        let [i, j, l] = axes.map(|(a, s)| if s > 0.0 { c[a] } else { old[a] - 1 - c[a] });
        let m = grid.element_index(i, j, l);
        dens[m] = d;
        ori[m] = dir.rotate(o);
    }
    Ok(
        OrientationField::new(grid, dens, ori, field.solid_threshold())?
            .with_solid_model(field.solid_model()),
    )
}

/// How a field prints with one direction up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildScore {
    /// The direction.
    pub direction: BuildDirection,
    /// Solid elements above the bed whose element below is void.
    pub overhangs: usize,
    /// `overhangs` over the solid elements.
    pub overhang_share: Real,
    /// The solid elements' mean angle between orientation and the layer
    /// plane (degrees): what flat layers give up.
    pub climb_mean_deg: Real,
    /// The part's height (mm).
    pub height: Real,
}

/// Scores `field` printed with `dir` up (see the module docs).
pub fn score(field: &OrientationField, dir: BuildDirection) -> BuildScore {
    let g = field.grid();
    let d = g.dims();
    let axes = dir.axes();
    let up = axes[2];
    let (mut solid, mut overhangs, mut climb) = (0usize, 0usize, 0.0);
    for k in 0..g.element_count() {
        if !field.is_solid(k) {
            continue;
        }
        solid += 1;
        let c = g.element_coords(k);
        // The element one below in the printed frame: one step against
        // the build direction along its field axis.
        let mut below = [c[0] as isize, c[1] as isize, c[2] as isize];
        below[up.0] -= up.1 as isize;
        let on_bed = below[up.0] < 0 || below[up.0] >= d[up.0] as isize;
        if !on_bed && !field.is_solid_at(below[0], below[1], below[2]) {
            overhangs += 1;
        }
        let o = dir.rotate(field.orientations()[k]);
        climb += o.z.abs().clamp(0.0, 1.0).asin().to_degrees();
    }
    let s = solid.max(1) as Real;
    BuildScore {
        direction: dir,
        overhangs,
        overhang_share: overhangs as Real / s,
        climb_mean_deg: climb / s,
        height: d[up.0] as Real * g.element_size(),
    }
}

/// The six directions scored, and the one chosen (see the module docs).
pub fn choose(field: &OrientationField) -> (BuildDirection, Vec<BuildScore>) {
    let scores: Vec<BuildScore> = BuildDirection::ALL
        .iter()
        .map(|&d| score(field, d))
        .collect();
    let fewest = scores
        .iter()
        .map(|s| s.overhang_share)
        .fold(Real::INFINITY, Real::min);
    let best = scores
        .iter()
        .filter(|s| s.overhang_share <= fewest + OVERHANG_TIE)
        .min_by(|a, b| {
            // Climbs within 0.01° tie, then the height decides.
            let climb = (a.climb_mean_deg * 100.0).round() - (b.climb_mean_deg * 100.0).round();
            climb.total_cmp(&0.0).then(a.height.total_cmp(&b.height))
        })
        .map_or(BuildDirection::PosZ, |s| s.direction);
    (best, scores)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 × 3 × 2 field with distinct densities and orientations.
    fn field() -> OrientationField {
        let grid = Grid::new(4, 3, 2, 0.5, Vec3::new(1.0, 2.0, 3.0)).unwrap();
        let n = grid.element_count();
        let dens: Vec<Real> = (0..n).map(|k| 0.5 + 0.5 * k as Real / n as Real).collect();
        let ori: Vec<Vec3> = (0..n)
            .map(|k| Vec3::new(1.0, 0.1 * k as Real, -0.3).normalize())
            .collect();
        OrientationField::new(grid, dens, ori, 0.5).unwrap()
    }

    #[test]
    fn every_direction_is_a_proper_rotation_bringing_it_up() {
        let ups = [Vec3::Z, -Vec3::Z, Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y];
        for (d, up) in BuildDirection::ALL.into_iter().zip(ups) {
            let m = glam::DMat3::from_cols(d.rotate(Vec3::X), d.rotate(Vec3::Y), d.rotate(Vec3::Z));
            assert!((m.determinant() - 1.0).abs() < 1e-12, "{d}: a mirror");
            assert_eq!(d.rotate(up), Vec3::Z, "{d}");
            assert_eq!(d.name().parse::<BuildDirection>(), Ok(d));
        }
        assert!("up".parse::<BuildDirection>().is_err());
        assert_eq!("Z".parse::<BuildDirection>(), Ok(BuildDirection::PosZ));
    }

    /// Every element lands where the rotation of its centre (about the
    /// part's box) puts it, with its density and its rotated orientation.
    #[test]
    fn reorient_moves_each_element_with_its_centre() {
        let f = field();
        let g = f.grid();
        let size = g.extent();
        for d in BuildDirection::ALL {
            let r = reorient(&f, d).unwrap();
            let rg = r.grid();
            assert_eq!(rg.element_count(), g.element_count());
            assert_eq!(r.solid_count(), f.solid_count());
            // The rotated box's lowest corner, brought to 0.
            let mut lo = Vec3::splat(Real::INFINITY);
            for corner in 0..8 {
                let unit = Vec3::new(
                    (corner & 1) as Real,
                    (corner >> 1 & 1) as Real,
                    (corner >> 2 & 1) as Real,
                );
                lo = lo.min(d.rotate(size * unit));
            }
            let shift = -lo;
            for k in 0..g.element_count() {
                let c = g.element_center_local(g.element_coords(k));
                let q = d.rotate(c) + shift;
                let m = rg
                    .locate_local(q)
                    .map(|(e, _)| rg.element_index(e[0], e[1], e[2]))
                    .unwrap();
                assert_eq!(r.densities()[m], f.densities()[k], "{d} element {k}");
                let o = d.rotate(f.orientations()[k]);
                assert!((r.orientations()[m] - o).length() < 1e-12, "{d}");
            }
            assert_eq!(rg.origin(), g.origin());
        }
    }

    /// An L standing in the x-z plane, its arm over nothing: upright
    /// (`+z`) the arm overhangs. Laid flat (`±y`), on its arm (`−z`) or on
    /// its column (`+x`, the arm standing up) nothing does; of those, the
    /// roads along x stay in the layers but for `+x`, and flat is lowest.
    #[test]
    fn choose_puts_an_overhanging_arm_on_the_bed() {
        // x: 0..6, z: 0..4; a column at x = 0 and an arm along the top.
        let grid = Grid::new(6, 1, 4, 1.0, Vec3::ZERO).unwrap();
        let n = grid.element_count();
        let dens: Vec<Real> = (0..n)
            .map(|k| {
                let [x, _, z] = grid.element_coords(k);
                if x == 0 || z == 3 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let f = OrientationField::new(grid, dens, vec![Vec3::X; n], 0.5).unwrap();
        let up = score(&f, BuildDirection::PosZ);
        assert_eq!(up.overhangs, 5, "{up:?}");
        let (best, scores) = choose(&f);
        let chosen = scores.iter().find(|s| s.direction == best).unwrap();
        assert_eq!(chosen.overhangs, 0, "{scores:?}");
        let of = |d: BuildDirection| *scores.iter().find(|s| s.direction == d).unwrap();
        for d in [
            BuildDirection::NegZ,
            BuildDirection::PosX,
            BuildDirection::PosY,
        ] {
            assert_eq!(of(d).overhangs, 0, "{d}: {scores:?}");
        }
        assert_eq!(
            of(BuildDirection::NegX).overhangs,
            3,
            "the column hangs off"
        );
        assert!((of(BuildDirection::PosX).climb_mean_deg - 90.0).abs() < 1e-9);
        assert_eq!(best, BuildDirection::PosY, "{scores:?}");
        assert!(chosen.climb_mean_deg < 1e-9 && chosen.height == 1.0);
        // The turned field scores upright as the direction did.
        let r = reorient(&f, best).unwrap();
        assert_eq!(score(&r, BuildDirection::PosZ).overhangs, 0);
    }
}
