//! The solid of a field as a closed triangle mesh, and STL output.
//!
//! [`boundary_mesh`] takes every face between a solid element and a
//! non-solid neighbour (a void element or the outside of the grid) and
//! splits it into two triangles, wound counter-clockwise seen from outside
//! (normals point out of the solid). Vertices are the grid's nodes, shared
//! by every face that meets there, in world coordinates.
//!
//! # Closedness
//!
//! Every directed edge `a → b` of the mesh is matched by an edge `b → a`:
//! the boundary of a union of cubes is a closed surface, so the mesh is
//! watertight and its enclosed volume (divergence theorem,
//! [`SurfaceMesh::volume`]) is exactly the solid volume. Where two solid
//! elements touch along an edge only (diagonal neighbours, with the other
//! two elements around that edge void), four boundary faces share the edge:
//! the mesh is closed but **not manifold** there ([`EdgeReport`] counts
//! such edges). STL stores bare coordinates, so splitting the vertices would
//! not survive the file; slicers' mesh repair (admesh in Slic3r and
//! PrusaSlicer) accepts such edges. The MBB case has none: its 208 solid
//! elements give 1352 triangles with every edge shared by exactly two.

use crate::field::OrientationField;
use crate::{Real, Vec3};
use rustc_hash::FxHashMap;
use thiserror::Error;

/// Why [`boundary_mesh`] refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StlError {
    /// More triangles than a binary STL can count (2³² − 1).
    #[error("the solid's surface has {triangles} triangles, more than an STL file can hold")]
    TooManyTriangles {
        /// Triangles needed.
        triangles: u64,
    },
}

/// An indexed triangle mesh (world coordinates, mm).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfaceMesh {
    /// Vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Edge statistics of a mesh (see [`SurfaceMesh::edge_report`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EdgeReport {
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edges whose uses `a → b` and `b → a` differ in number (0 for a
    /// closed, consistently wound mesh).
    pub unmatched: usize,
    /// Edges used by exactly two triangles, once each way.
    pub manifold: usize,
    /// Matched edges used by more than two triangles.
    pub non_manifold: usize,
}

/// Corner offsets of the six faces of a unit cube, counter-clockwise from
/// outside: −X, +X, −Y, +Y, −Z, +Z, with the neighbour direction.
const FACES: [([i8; 3], [[u8; 3]; 4]); 6] = [
    ([-1, 0, 0], [[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0]]),
    ([1, 0, 0], [[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]]),
    ([0, -1, 0], [[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]]),
    ([0, 1, 0], [[0, 1, 0], [0, 1, 1], [1, 1, 1], [1, 1, 0]]),
    ([0, 0, -1], [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0]]),
    ([0, 0, 1], [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]),
];

/// The boundary surface of `field`'s solid elements (see the module docs).
pub fn boundary_mesh(field: &OrientationField) -> Result<SurfaceMesh, StlError> {
    let g = field.grid();
    let [nx, ny, _] = g.dims();
    let e = g.element_size();
    let mut faces = 0u64;
    let solid = |x: usize, y: usize, z: usize, d: [i8; 3]| {
        field.is_solid_at(
            x as isize + d[0] as isize,
            y as isize + d[1] as isize,
            z as isize + d[2] as isize,
        )
    };
    for i in (0..g.element_count()).filter(|&i| field.is_solid(i)) {
        let [x, y, z] = g.element_coords(i);
        faces += FACES.iter().filter(|(d, _)| !solid(x, y, z, *d)).count() as u64;
    }
    if 2 * faces > u32::MAX as u64 {
        return Err(StlError::TooManyTriangles {
            triangles: 2 * faces,
        });
    }
    let mut mesh = SurfaceMesh::default();
    mesh.triangles.reserve(2 * faces as usize);
    let mut index: FxHashMap<usize, u32> = FxHashMap::default();
    let mut vertex = |mesh: &mut SurfaceMesh, n: [usize; 3]| -> u32 {
        let key = n[0] + (nx + 1) * (n[1] + (ny + 1) * n[2]);
        *index.entry(key).or_insert_with(|| {
            let p = Vec3::new(n[0] as Real, n[1] as Real, n[2] as Real) * e;
            mesh.vertices.push(g.to_world(p));
            (mesh.vertices.len() - 1) as u32
        })
    };
    for i in (0..g.element_count()).filter(|&i| field.is_solid(i)) {
        let [x, y, z] = g.element_coords(i);
        for (d, corners) in &FACES {
            if solid(x, y, z, *d) {
                continue;
            }
            let q = corners.map(|c| {
                vertex(
                    &mut mesh,
                    [x + c[0] as usize, y + c[1] as usize, z + c[2] as usize],
                )
            });
            mesh.triangles.push([q[0], q[1], q[2]]);
            mesh.triangles.push([q[0], q[2], q[3]]);
        }
    }
    Ok(mesh)
}

impl SurfaceMesh {
    /// Enclosed volume (mm³) by the divergence theorem: Σ a·(b × c) / 6 over
    /// the triangles. Positive for outward winding; computed relative to the
    /// first vertex, so far-away meshes lose no precision.
    pub fn volume(&self) -> Real {
        let Some(&o) = self.vertices.first() else {
            return 0.0;
        };
        let v = |i: u32| self.vertices[i as usize] - o;
        self.triangles
            .iter()
            .map(|t| v(t[0]).dot(v(t[1]).cross(v(t[2]))))
            .sum::<Real>()
            / 6.0
    }

    /// How the triangles' edges pair up (see [`EdgeReport`]).
    pub fn edge_report(&self) -> EdgeReport {
        // (low, high) → (uses low→high, uses high→low)
        let mut uses: FxHashMap<(u32, u32), (u32, u32)> = FxHashMap::default();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let entry = uses.entry((a.min(b), a.max(b))).or_default();
                if a < b {
                    entry.0 += 1;
                } else {
                    entry.1 += 1;
                }
            }
        }
        let mut r = EdgeReport {
            edges: uses.len(),
            ..Default::default()
        };
        for &(f, b) in uses.values() {
            if f != b {
                r.unmatched += 1;
            } else if f == 1 {
                r.manifold += 1;
            } else {
                r.non_manifold += 1;
            }
        }
        r
    }

    /// The mesh as a binary STL file: an 80-byte header (`header`, cut or
    /// padded with spaces), the triangle count, then per triangle its unit
    /// normal and three corners as little-endian `f32`, and a zero
    /// attribute word.
    pub fn to_binary_stl(&self, header: &str) -> Vec<u8> {
        let mut out = Vec::with_capacity(84 + 50 * self.triangles.len());
        let mut h = [b' '; 80];
        for (slot, byte) in h.iter_mut().zip(header.bytes()) {
            *slot = byte;
        }
        out.extend_from_slice(&h);
        out.extend_from_slice(&(self.triangles.len() as u32).to_le_bytes());
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(c - a).normalize_or_zero();
            for p in [n, a, b, c] {
                for x in p.to_array() {
                    out.extend_from_slice(&(x as f32).to_le_bytes());
                }
            }
            out.extend_from_slice(&0u16.to_le_bytes());
        }
        out
    }
}

#[cfg(test)]
mod tests;
