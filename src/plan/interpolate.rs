//! The continuous direction field: 8-node hexahedral shape functions over the
//! nodal orientations (paper, section 3, step 1 and Fig. 4b).
//!
//! Orientations are bi-directional, so before weighting, each corner vector
//! is aligned with a *reference* direction (the current travel direction):
//! a corner with a negative dot product is negated. Without this, two
//! corners that describe the same line with opposite signs would cancel and
//! the result would depend on the stored signs; with it, flipping every sign
//! of the input changes nothing.
//!
//! The interpolated vector can still be (nearly) zero when every aligned
//! corner is (nearly) orthogonal to the reference — the field turns by about
//! 90° inside one element. That is reported as `None` ("degenerate") and the
//! planner ends the path there rather than pick an arbitrary direction.

use crate::field::OrientationField;
use crate::nodes::NodeField;
use crate::{Real, Vec3};

/// Interpolated vectors shorter than this are degenerate: the corner vectors
/// nearly cancel, so the direction carries no information. Unit corners
/// aligned with the reference give a length of at least the weighted mean of
/// their cosines with it; 1e-3 corresponds to an average turn of ~89.9°.
pub const DEGENERATE_LENGTH: Real = 1e-3;

/// The field as the integrator sees it: element data plus nodal orientations.
#[derive(Debug, Clone)]
pub struct DirectionField<'a> {
    field: &'a OrientationField,
    nodes: NodeField,
}

impl<'a> DirectionField<'a> {
    /// Maps `field` to its nodes and wraps both.
    pub fn new(field: &'a OrientationField) -> Self {
        Self {
            field,
            nodes: crate::nodes::map_to_nodes(field),
        }
    }

    /// Wraps `field` with nodal orientations mapped before (by
    /// [`crate::nodes::map_to_nodes`], possibly updated with
    /// [`NodeField::remap`]); they must be `field`'s own mapping for the
    /// planner to follow `field`.
    ///
    /// # Panics
    /// If `nodes` does not have one entry per node of `field`'s grid.
    pub fn with_nodes(field: &'a OrientationField, nodes: NodeField) -> Self {
        assert_eq!(
            nodes.len(),
            field.grid().node_count(),
            "node field of another grid"
        );
        Self { field, nodes }
    }

    /// Gives the nodal orientations back.
    pub fn into_nodes(self) -> NodeField {
        self.nodes
    }

    /// The underlying element field.
    pub fn field(&self) -> &'a OrientationField {
        self.field
    }

    /// The nodal orientations.
    pub fn nodes(&self) -> &NodeField {
        &self.nodes
    }

    #[inline]
    fn corners(&self, p: Vec3) -> Option<([Vec3; 8], [Real; 8])> {
        let grid = self.field.grid();
        // In the smooth solid a void element's point has a direction too:
        // at least the node it shares with a solid element is defined.
        let ([ix, iy, iz], f) = self.field.locate_in_solid_local(p)?;
        let ids = grid.element_nodes(ix, iy, iz);
        let vecs = ids.map(|n| self.nodes.get_or_zero(n));
        let w = std::array::from_fn(|c| {
            let wx = if c & 1 == 1 { f.x } else { 1.0 - f.x };
            let wy = if c & 2 == 2 { f.y } else { 1.0 - f.y };
            let wz = if c & 4 == 4 { f.z } else { 1.0 - f.z };
            wx * wy * wz
        });
        Some((vecs, w))
    }

    /// Unit direction at local point `p`, aligned with `reference`; `None`
    /// outside the solid or where the field is degenerate.
    #[inline]
    pub fn direction(&self, p: Vec3, reference: Vec3) -> Option<Vec3> {
        let (vecs, w) = self.corners(p)?;
        let mut sum = Vec3::ZERO;
        for c in 0..8 {
            sum += align(vecs[c], reference) * w[c];
        }
        let len = sum.length();
        (len >= DEGENERATE_LENGTH).then(|| sum / len)
    }

    /// Direction at a seed, where there is no travel direction yet: the
    /// corners are aligned with the corner of largest weight (the nearest
    /// node), and the sign is made canonical (first non-zero component
    /// positive) so that the result does not depend on stored signs.
    pub fn seed_direction(&self, p: Vec3) -> Option<Vec3> {
        let (vecs, w) = self.corners(p)?;
        let mut best = 0;
        for c in 1..8 {
            if w[c] > w[best] {
                best = c;
            }
        }
        let d = self.direction(p, vecs[best])?;
        Some(canonical_sign(d))
    }
}

/// `v` or `-v`, whichever points along `reference`; a vector exactly
/// orthogonal to it takes its canonical sign, so that the choice never
/// depends on the sign `v` was stored with.
#[inline]
pub fn align(v: Vec3, reference: Vec3) -> Vec3 {
    let s = v.dot(reference);
    if s > 0.0 {
        v
    } else if s < 0.0 {
        -v
    } else {
        canonical_sign(v)
    }
}

/// `v` or `-v`, whichever has its first non-zero component positive.
#[inline]
pub fn canonical_sign(v: Vec3) -> Vec3 {
    let flip = v.x < 0.0 || (v.x == 0.0 && (v.y < 0.0 || (v.y == 0.0 && v.z < 0.0)));
    if flip {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;

    fn field(orients: Vec<Vec3>) -> OrientationField {
        let g = Grid::new(2, 1, 1, 1.0, Vec3::ZERO).unwrap();
        OrientationField::new(g, vec![1.0; 2], orients, 0.5).unwrap()
    }

    #[test]
    fn uniform_field_is_reproduced_everywhere() {
        let d = Vec3::new(1.0, 2.0, 0.5).normalize();
        let f = field(vec![d, -d]);
        let df = DirectionField::new(&f);
        for p in [
            Vec3::new(0.1, 0.2, 0.3),
            Vec3::new(1.0, 0.5, 0.5),
            Vec3::new(1.9, 0.9, 0.99),
        ] {
            let v = df.direction(p, Vec3::X).unwrap();
            assert!((v - d).length() < 1e-12, "{p}: {v}");
            let v = df.direction(p, -Vec3::X).unwrap();
            assert!((v + d).length() < 1e-12);
        }
    }

    #[test]
    fn interpolates_between_nodes_with_shape_functions() {
        // Left element X, right element Y: node columns x=0: X, x=1: diag, x=2: Y.
        let f = field(vec![Vec3::X, Vec3::Y]);
        let df = DirectionField::new(&f);
        let diag = Vec3::new(1.0, 1.0, 0.0).normalize();
        let p = Vec3::new(0.25, 0.5, 0.5);
        let expected = (Vec3::X * 0.75 + diag * 0.25).normalize();
        let v = df.direction(p, Vec3::X).unwrap();
        assert!((v - expected).length() < 1e-12, "{v} vs {expected}");
    }

    #[test]
    fn outside_or_void_is_none() {
        let g = Grid::new(2, 1, 1, 1.0, Vec3::ZERO).unwrap();
        let f = OrientationField::new(g, vec![1.0, 0.0], vec![Vec3::X, Vec3::ZERO], 0.5).unwrap();
        let df = DirectionField::new(&f);
        assert!(df.direction(Vec3::new(1.5, 0.5, 0.5), Vec3::X).is_none());
        assert!(df.direction(Vec3::new(-0.5, 0.5, 0.5), Vec3::X).is_none());
        assert!(df.direction(Vec3::new(0.5, 0.5, 0.5), Vec3::X).is_some());
    }

    #[test]
    fn never_points_against_the_reference() {
        // Random orientations: the aligned direction never reverses travel.
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
        };
        let g = Grid::new(3, 3, 3, 1.0, Vec3::ZERO).unwrap();
        let o = (0..27).map(|_| Vec3::new(rnd(), rnd(), rnd())).collect();
        let f = OrientationField::new(g, vec![1.0; 27], o, 0.5).unwrap();
        let df = DirectionField::new(&f);
        for _ in 0..2000 {
            let p = Vec3::new(rnd() + 1.5, rnd() + 1.5, rnd() + 1.5);
            let r = Vec3::new(rnd(), rnd(), rnd());
            if let Some(v) = df.direction(p, r) {
                assert!(v.dot(r) >= 0.0);
                assert!((v.length() - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn seed_direction_ignores_stored_signs() {
        let f = field(vec![Vec3::new(-1.0, 0.3, 0.0), Vec3::new(0.8, -0.5, 0.1)]);
        let a = DirectionField::new(&f);
        let flipped = f.flipped();
        let b = DirectionField::new(&flipped);
        for p in [Vec3::new(0.3, 0.4, 0.5), Vec3::new(1.2, 0.1, 0.9)] {
            assert_eq!(a.seed_direction(p), b.seed_direction(p));
            assert!(a.seed_direction(p).unwrap().x > 0.0);
        }
    }
}
