//! Mapping element orientations to the grid's nodes (paper, section 3, step 1
//! and Fig. 5).
//!
//! For each node, the solid elements around it (up to eight) are gathered;
//! the densest is *fixed* (ties broken by the lower flat index, so the result
//! is deterministic); every other orientation that forms a negative dot
//! product with the fixed one is negated; the repaired orientations are
//! averaged and normalised.
//!
//! **Degenerate nodes.** After the repair every vector `v_i` satisfies
//! `v_i · f ≥ 0` for the fixed unit vector `f`, and `f` itself is in the sum,
//! so `(Σ v_i) · f ≥ 1`: the average of a node with at least one solid
//! neighbour is never zero, and no tolerance is needed. A node with no solid
//! neighbour has no orientation ([`NodeField::get`] returns `None`); it is
//! never a corner of a solid element, so interpolation inside the solid never
//! meets one. Degeneracy that can still occur — corner vectors that cancel
//! *after* being aligned with the travel direction — is handled in
//! [`crate::interpolate`].

use crate::field::OrientationField;
use crate::Vec3;

/// Unit orientation per node, or none where no solid element touches it.
/// The default is a node field of no nodes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeField {
    vectors: Vec<Vec3>,
    defined: Vec<bool>,
}

impl NodeField {
    /// The orientation at node `index`, if the node touches the solid.
    #[inline]
    pub fn get(&self, index: usize) -> Option<Vec3> {
        self.defined[index].then(|| self.vectors[index])
    }

    /// The orientation at node `index`, zero where undefined.
    #[inline]
    pub fn get_or_zero(&self, index: usize) -> Vec3 {
        self.vectors[index]
    }

    /// Number of nodes (with or without an orientation).
    pub fn len(&self) -> usize {
        self.vectors.len()
    }

    /// Whether the grid has no nodes (never, for a valid grid).
    pub fn is_empty(&self) -> bool {
        self.vectors.is_empty()
    }

    /// Number of nodes with an orientation.
    pub fn defined_count(&self) -> usize {
        self.defined.iter().filter(|&&d| d).count()
    }
}

/// Maps element orientations to nodes as the paper describes.
pub fn map_to_nodes(field: &OrientationField) -> NodeField {
    let grid = field.grid();
    let [nx, ny, nz] = grid.dims();
    let mut vectors = vec![Vec3::ZERO; grid.node_count()];
    let mut defined = vec![false; grid.node_count()];
    let mut around: Vec<usize> = Vec::with_capacity(8);
    for kz in 0..=nz {
        for ky in 0..=ny {
            for kx in 0..=nx {
                if let Some(v) = map_node(field, [kx, ky, kz], &mut around) {
                    let n = grid.node_index(kx, ky, kz);
                    vectors[n] = v;
                    defined[n] = true;
                }
            }
        }
    }
    NodeField { vectors, defined }
}

impl NodeField {
    /// Maps the nodes listed in `nodes` again from `field` (which must be
    /// on the grid this node field was mapped on) and leaves every other
    /// node as it is: the incremental replanner's update after the
    /// elements around those nodes changed. The result equals
    /// [`map_to_nodes`] of `field` whenever every node whose surrounding
    /// elements differ is listed.
    ///
    /// # Panics
    /// If a listed node is not a node of `field`'s grid, or the node field
    /// has another node count (broken caller invariants).
    pub fn remap(&mut self, field: &OrientationField, nodes: &[usize]) {
        let grid = field.grid();
        assert_eq!(self.vectors.len(), grid.node_count(), "same grid");
        let mut around: Vec<usize> = Vec::with_capacity(8);
        for &n in nodes {
            let v = map_node(field, grid.node_coords(n), &mut around);
            self.vectors[n] = v.unwrap_or(Vec3::ZERO);
            self.defined[n] = v.is_some();
        }
    }
}

/// The mapped orientation of node `(kx, ky, kz)`, `None` without a solid
/// neighbour; `around` is scratch space.
fn map_node(
    field: &OrientationField,
    [kx, ky, kz]: [usize; 3],
    around: &mut Vec<usize>,
) -> Option<Vec3> {
    let grid = field.grid();
    let [nx, ny, nz] = grid.dims();
    let dens = field.densities();
    let orients = field.orientations();
    around.clear();
    for ez in kz.saturating_sub(1)..(kz + 1).min(nz) {
        for ey in ky.saturating_sub(1)..(ky + 1).min(ny) {
            for ex in kx.saturating_sub(1)..(kx + 1).min(nx) {
                let e = grid.element_index(ex, ey, ez);
                if field.is_solid(e) {
                    around.push(e);
                }
            }
        }
    }
    // Densest first; the lower flat index wins a tie.
    let &fixed = around
        .iter()
        .min_by(|&&a, &&b| dens[b].total_cmp(&dens[a]).then(a.cmp(&b)))?;
    let f = orients[fixed];
    let sum: Vec3 = around
        .iter()
        .map(|&e| {
            let v = orients[e];
            if v.dot(f) < 0.0 {
                -v
            } else {
                v
            }
        })
        .sum();
    // (Σ v)·f ≥ 1, see the module docs, so the sum is not zero.
    debug_assert!(sum.dot(f) >= 1.0 - 1e-9);
    Some(sum.normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;
    use crate::Real;

    fn field(dens: Vec<Real>, orients: Vec<Vec3>) -> OrientationField {
        let g = Grid::new(2, 1, 1, 1.0, Vec3::ZERO).unwrap();
        OrientationField::new(g, dens, orients, 0.5).unwrap()
    }

    #[test]
    fn opposing_neighbours_do_not_cancel() {
        // Two elements with opposite signs of the same direction.
        let f = field(vec![1.0, 0.9], vec![Vec3::X, -Vec3::X]);
        let n = map_to_nodes(&f);
        let g = f.grid();
        // Shared face nodes (x = 1) average X and flipped -X = X.
        assert_eq!(n.get(g.node_index(1, 0, 0)), Some(Vec3::X));
        // Nodes at x = 2 see only the second element: -X, unflipped.
        assert_eq!(n.get(g.node_index(2, 0, 0)), Some(-Vec3::X));
    }

    #[test]
    fn densest_element_is_fixed() {
        let d = Vec3::new(1.0, 1.0, 0.0).normalize();
        // The second element is denser: its sign is kept.
        let f = field(
            vec![0.6, 1.0],
            vec![d, Vec3::new(-1.0, -0.2, 0.0).normalize()],
        );
        let n = map_to_nodes(&f);
        let v = n.get(f.grid().node_index(1, 0, 0)).unwrap();
        assert!(v.x < 0.0, "sign of the densest element kept: {v}");
        let expected = (Vec3::new(-1.0, -0.2, 0.0).normalize() - d).normalize();
        assert!((v - expected).length() < 1e-12);
    }

    #[test]
    fn orthogonal_neighbours_average_to_the_diagonal() {
        let f = field(vec![1.0, 1.0], vec![Vec3::X, Vec3::Y]);
        let n = map_to_nodes(&f);
        let v = n.get(f.grid().node_index(1, 0, 0)).unwrap();
        assert!((v - Vec3::new(1.0, 1.0, 0.0).normalize()).length() < 1e-12);
    }

    #[test]
    fn void_neighbourhood_is_undefined() {
        let f = field(vec![1.0, 0.0], vec![Vec3::X, Vec3::ZERO]);
        let n = map_to_nodes(&f);
        assert!(n.get(f.grid().node_index(2, 0, 0)).is_none());
        assert_eq!(n.defined_count(), 8);
    }

    #[test]
    fn flipping_the_field_negates_every_node_exactly() {
        let f = field(
            vec![0.7, 0.9],
            vec![Vec3::new(0.3, 1.0, 0.2), Vec3::new(-1.0, 0.4, 0.0)],
        );
        let a = map_to_nodes(&f);
        let b = map_to_nodes(&f.flipped());
        for i in 0..f.grid().node_count() {
            assert_eq!(a.get(i).map(|v| -v), b.get(i));
        }
    }
}
