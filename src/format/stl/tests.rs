use super::*;
use crate::cases;
use crate::grid::Grid;

/// A one-layer field of `nx × ny` elements of edge 2 at `origin`, solid
/// where `solid(ix, iy)`.
fn layer(
    nx: usize,
    ny: usize,
    origin: Vec3,
    solid: impl Fn(usize, usize) -> bool,
) -> OrientationField {
    let grid = Grid::new(nx, ny, 1, 2.0, origin).unwrap();
    let dens = (0..nx * ny)
        .map(|i| if solid(i % nx, i / nx) { 1.0 } else { 0.0 })
        .collect();
    OrientationField::new(grid, dens, vec![Vec3::X; nx * ny], 0.5).unwrap()
}

/// Every triangle's normal (from its winding) points out of the solid: a
/// point just outside its centroid along the normal is not in a solid
/// element, a point just inside is.
fn assert_outward(field: &OrientationField, m: &SurfaceMesh) {
    let g = field.grid();
    for t in &m.triangles {
        let [a, b, c] = t.map(|i| m.vertices[i as usize]);
        let n = (b - a).cross(c - a).normalize();
        let centre = (a + b + c) / 3.0;
        let inside = field.solid_element_at_local(g.to_local(centre - n * 1e-3));
        let outside = field.solid_element_at_local(g.to_local(centre + n * 1e-3));
        assert!(inside.is_some() && outside.is_none(), "triangle {t:?}");
    }
}

#[test]
fn a_block_is_a_closed_manifold_with_its_volume() {
    let field = cases::block(3, 2, 2, 1.5, Vec3::X).unwrap();
    let m = boundary_mesh(&field).unwrap();
    // 2·(3·2 + 3·2 + 2·2) faces, two triangles each.
    assert_eq!(m.triangles.len(), 2 * 2 * (6 + 6 + 4));
    let r = m.edge_report();
    assert_eq!((r.unmatched, r.non_manifold), (0, 0));
    assert_eq!(r.manifold, r.edges);
    // A sphere: V − E + F = 2.
    let euler = m.vertices.len() as i64 - r.edges as i64 + m.triangles.len() as i64;
    assert_eq!(euler, 2);
    assert!((m.volume() - field.solid_volume()).abs() < 1e-9);
    assert_outward(&field, &m);
}

#[test]
fn a_ring_has_genus_one_and_edge_contacts_are_counted() {
    // A 3 × 3 ring around a void centre: a torus, V − E + F = 0.
    let ring = layer(3, 3, Vec3::new(5.0, -2.0, 1.0), |x, y| !(x == 1 && y == 1));
    let m = boundary_mesh(&ring).unwrap();
    let r = m.edge_report();
    assert_eq!((r.unmatched, r.non_manifold), (0, 0));
    let euler = m.vertices.len() as i64 - r.edges as i64 + m.triangles.len() as i64;
    assert_eq!(euler, 0);
    assert!((m.volume() - ring.solid_volume()).abs() < 1e-9);
    assert_outward(&ring, &m);

    // Two elements touching along one vertical edge: closed, one
    // non-manifold edge (four faces meet there).
    let diag = layer(2, 2, Vec3::ZERO, |x, y| x == y);
    let m = boundary_mesh(&diag).unwrap();
    let r = m.edge_report();
    assert_eq!((r.unmatched, r.non_manifold), (0, 1));
    assert!((m.volume() - diag.solid_volume()).abs() < 1e-9);
    assert_outward(&diag, &m);
}

#[test]
fn the_mbb_solid_is_closed_with_the_solid_volume() {
    let field = cases::mbb(0.5).unwrap();
    let m = boundary_mesh(&field).unwrap();
    let r = m.edge_report();
    assert_eq!(r.unmatched, 0, "{r:?}");
    assert_eq!(r.manifold + r.non_manifold, r.edges);
    assert!((m.volume() - field.solid_volume()).abs() < 1e-6 * field.solid_volume());
    // The optimiser's MBB: 218 solid elements of edge 4.
    assert_eq!(field.solid_volume(), 218.0 * 64.0);
    assert_outward(&field, &m);
    // Translating the field translates the mesh.
    let shift = Vec3::new(100.0, -50.0, 7.0);
    let moved =
        boundary_mesh(&field.translated_to(field.grid().origin() + shift).unwrap()).unwrap();
    assert_eq!(moved.triangles, m.triangles);
    for (a, b) in m.vertices.iter().zip(&moved.vertices) {
        assert!((*a + shift - *b).length() < 1e-9);
    }
}

#[test]
fn binary_stl_holds_the_triangles() {
    let field = layer(3, 1, Vec3::new(1.0, 2.0, 3.0), |x, _| x != 1);
    let m = boundary_mesh(&field).unwrap();
    let bytes = m.to_binary_stl("vdpg test");
    assert_eq!(bytes.len(), 84 + 50 * m.triangles.len());
    assert_eq!(&bytes[..9], b"vdpg test");
    let count = u32::from_le_bytes(bytes[80..84].try_into().unwrap());
    assert_eq!(count as usize, m.triangles.len());
    let f = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as Real;
    for (k, t) in m.triangles.iter().enumerate() {
        let base = 84 + 50 * k;
        let read =
            |j: usize| Vec3::new(f(base + 12 * j), f(base + 12 * j + 4), f(base + 12 * j + 8));
        let [a, b, c] = t.map(|i| m.vertices[i as usize]);
        let n = (b - a).cross(c - a).normalize();
        assert!((read(0) - n).length() < 1e-6);
        for (j, p) in [a, b, c].into_iter().enumerate() {
            assert!((read(j + 1) - p).length() < 1e-5);
        }
    }
}
