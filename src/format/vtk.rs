//! Paths as VTK PolyData (legacy `.vtk`, ASCII), for ParaView and other
//! VTK readers: one polyline (`LINES` cell) per path, with two per-point
//! integer scalars, `layer` (0-based layer of a planar plan, −1 when the
//! plan is not planar or the path has no layer) and `path_id` (the path's
//! index in the plan). [`toolpath`] writes the roads as the G-code prints
//! them, in print order, with bead heights and tool axes.
//!
//! ```
//! use vdpg::{vtk, Vec3};
//! let paths = vec![vec![Vec3::ZERO, Vec3::X]];
//! let text = vtk::polydata(&paths, &[0]).unwrap();
//! assert!(text.contains("DATASET POLYDATA") && text.contains("LINES 1 3"));
//! ```
//!
//! Orientation fields are read and written as VTK images by the submodules
//! [`legacy`] (`.vtk`) and [`xml`] (`.vti`), through [`image`]; the usual
//! entry point is [`crate::fieldio`].

pub mod image;
pub mod legacy;
pub mod xml;

use crate::DepositionPath;
use std::fmt::Write as _;
use thiserror::Error;

/// Why [`polydata`] refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VtkError {
    /// `layers` does not have one entry per path.
    #[error("{layers} layer indices for {paths} paths")]
    LayerCount {
        /// Entries in `layers`.
        layers: usize,
        /// Paths given.
        paths: usize,
    },
    /// A point has a NaN or infinite coordinate (VTK readers refuse them).
    #[error("path {path}, point {point} is not finite")]
    NonFinite {
        /// Index of the path.
        path: usize,
        /// Index of the point.
        point: usize,
    },
}

/// The head of a legacy-VTK PolyData file: `lines` as polylines (points
/// shifted by `shift`), up to the `POINT_DATA` line for their points.
fn polylines(title: &str, lines: &[&[crate::Vec3]], shift: crate::Vec3) -> String {
    let n: usize = lines.iter().map(|l| l.len()).sum();
    let mut out = String::with_capacity(n * 60);
    // Writing into a String cannot fail.
    out.push_str("# vtk DataFile Version 3.0\n");
    let _ = writeln!(out, "{title}");
    out.push_str("ASCII\nDATASET POLYDATA\n");
    let _ = writeln!(out, "POINTS {n} double");
    for q in lines.iter().flat_map(|l| l.iter()) {
        // No shift keeps the points bit for bit (−0 stays −0).
        let q = if shift == crate::Vec3::ZERO {
            *q
        } else {
            *q + shift
        };
        let _ = writeln!(out, "{} {} {}", q.x, q.y, q.z);
    }
    let _ = writeln!(out, "LINES {} {}", lines.len(), n + lines.len());
    let mut next = 0usize;
    for l in lines {
        let _ = write!(out, "{}", l.len());
        for k in next..next + l.len() {
            let _ = write!(out, " {k}");
        }
        out.push('\n');
        next += l.len();
    }
    let _ = writeln!(out, "POINT_DATA {n}");
    out
}

/// The legacy-VTK text of `paths`; `layers[i]` is path `i`'s layer (−1 for
/// none). Paths with fewer than two points are left out (their index is
/// still their `path_id`'s gap).
pub fn polydata(paths: &[DepositionPath], layers: &[i64]) -> Result<String, VtkError> {
    if layers.len() != paths.len() {
        return Err(VtkError::LayerCount {
            layers: layers.len(),
            paths: paths.len(),
        });
    }
    for (path, p) in paths.iter().enumerate() {
        if let Some(point) = p.iter().position(|q| !q.is_finite()) {
            return Err(VtkError::NonFinite { path, point });
        }
    }
    let kept: Vec<usize> = (0..paths.len()).filter(|&i| paths[i].len() >= 2).collect();
    let lines: Vec<&[crate::Vec3]> = kept.iter().map(|&i| &paths[i][..]).collect();
    let title = format!("vdpg deposition paths: {} paths", kept.len());
    let mut out = polylines(&title, &lines, crate::Vec3::ZERO);
    let ids: Vec<i64> = (0..paths.len() as i64).collect();
    for (name, values) in [("layer", layers), ("path_id", &ids[..])] {
        let _ = writeln!(out, "SCALARS {name} int 1\nLOOKUP_TABLE default");
        for &i in &kept {
            for _ in 0..paths[i].len() {
                let _ = writeln!(out, "{}", values[i]);
            }
        }
    }
    Ok(out)
}

/// The roads of a toolpath as the G-code prints them, as legacy-VTK text:
/// one polyline per extruding move of `moves`, in print order, shifted by
/// `shift` (e.g. back from the bed to the plan's frame), with per-point
/// `order` (the road's place in print order, 0-based), `bead_height`
/// (the height of the segment arriving at the point, the first point the
/// first segment's; `nominal_height` for a move without heights) and the
/// vectors `tool_axis` (+Z for a move without axes): ParaView's Glyph
/// filter draws the axes, colouring by `order` shows the sequence.
/// Moves with fewer than two points are left out.
///
/// # Errors
///
/// [`VtkError::NonFinite`] for a non-finite point (its move's index).
pub fn toolpath(
    moves: &[crate::print::check::Move],
    shift: crate::Vec3,
    nominal_height: crate::Real,
) -> Result<String, VtkError> {
    let roads: Vec<&crate::print::check::Move> = moves
        .iter()
        .filter(|m| m.extruding && m.points.len() >= 2)
        .collect();
    for (path, m) in roads.iter().enumerate() {
        if let Some(point) = m.points.iter().position(|q| !(*q + shift).is_finite()) {
            return Err(VtkError::NonFinite { path, point });
        }
    }
    let lines: Vec<&[crate::Vec3]> = roads.iter().map(|m| &m.points[..]).collect();
    let title = format!("vdpg toolpath: {} roads in print order", roads.len());
    let mut out = polylines(&title, &lines, shift);
    out.push_str("SCALARS order int 1\nLOOKUP_TABLE default\n");
    for (i, m) in roads.iter().enumerate() {
        for _ in 0..m.points.len() {
            let _ = writeln!(out, "{i}");
        }
    }
    out.push_str("SCALARS bead_height double 1\nLOOKUP_TABLE default\n");
    for m in &roads {
        for j in 0..m.points.len() {
            let h = m
                .heights
                .get(j.saturating_sub(1))
                .copied()
                .unwrap_or(nominal_height);
            let _ = writeln!(out, "{h}");
        }
    }
    out.push_str("VECTORS tool_axis double\n");
    for m in &roads {
        for j in 0..m.points.len() {
            let a = m.axes.get(j).copied().unwrap_or(crate::Vec3::Z);
            let _ = writeln!(out, "{} {} {}", a.x, a.y, a.z);
        }
    }
    Ok(out)
}

/// An as-printed evaluation ([`crate::quality::mechanics::Evaluation`])
/// as a legacy VTK image (`STRUCTURED_POINTS`, ASCII) for ParaView: one
/// cell per finite element and layer (`x` fastest, then `y`, then the
/// layers, bottom up, each `thickness / layers` high), with the cell
/// arrays `failure_index` (Tsai–Hill at the unit load), `fill` (the filled
/// share), `road_angle_deg` (the main road direction, −1 where no road is)
/// and the vector `road_direction`.
pub fn evaluation(r: &crate::quality::mechanics::Evaluation) -> String {
    let [cx, cy] = r.cells;
    let layers = r.index.len();
    let h = r.thickness / layers.max(1) as crate::Real;
    let mut s = String::new();
    let _ = writeln!(s, "# vtk DataFile Version 3.0");
    let _ = writeln!(s, "vdpg evaluate: {} ({} layers)", r.material, layers);
    let _ = writeln!(s, "ASCII\nDATASET STRUCTURED_POINTS");
    let _ = writeln!(s, "DIMENSIONS {} {} {}", cx + 1, cy + 1, layers + 1);
    let _ = writeln!(s, "ORIGIN {} {} {}", r.origin[0], r.origin[1], r.origin[2]);
    let _ = writeln!(s, "SPACING {} {} {}", r.cell, r.cell, h);
    let _ = writeln!(s, "CELL_DATA {}", cx * cy * layers);
    let scalars = |s: &mut String, name: &str, value: &dyn Fn(usize, usize) -> f64| {
        let _ = writeln!(s, "SCALARS {name} double 1\nLOOKUP_TABLE default");
        for k in 0..layers {
            for c in 0..cx * cy {
                let _ = writeln!(s, "{}", value(k, c));
            }
        }
    };
    scalars(&mut s, "failure_index", &|k, c| f64::from(r.index[k][c]));
    scalars(&mut s, "fill", &|k, c| f64::from(r.fill[k][c]));
    scalars(&mut s, "road_angle_deg", &|k, c| {
        let a = f64::from(r.angle[k][c]);
        if a.is_finite() {
            a.to_degrees()
        } else {
            -1.0
        }
    });
    let _ = writeln!(s, "VECTORS road_direction double");
    for k in 0..layers {
        for c in 0..cx * cy {
            let a = f64::from(r.angle[k][c]);
            let (x, y) = if a.is_finite() {
                (a.cos(), a.sin())
            } else {
                (0.0, 0.0)
            };
            let _ = writeln!(s, "{x} {y} 0");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    /// A road of three points with its axes and segment heights, a travel
    /// and a one-point move: the road alone, shifted, each point with its
    /// order, the height of the segment arriving there and its axis.
    #[test]
    fn a_toolpath_keeps_the_roads_in_order_with_heights_and_axes() {
        use crate::print::check::Move;
        use crate::Vec3;
        let tilted = Vec3::new(0.6, 0.0, 0.8);
        let road = Move {
            points: vec![Vec3::ZERO, Vec3::X, Vec3::new(2.0, 0.0, 0.5)],
            axes: vec![Vec3::Z, tilted, tilted],
            heights: vec![0.2, 0.3],
            extruding: true,
        };
        let travel = Move {
            extruding: false,
            ..Move::road(vec![Vec3::ZERO, Vec3::Y])
        };
        let dot = Move::road(vec![Vec3::ONE]);
        let text = super::toolpath(&[travel, road, dot], Vec3::new(0.0, 0.0, 1.0), 0.25).unwrap();
        assert!(
            text.contains("POINTS 3 double\n0 0 1\n1 0 1\n2 0 1.5\n"),
            "{text}"
        );
        assert!(text.contains("LINES 1 4\n3 0 1 2\n"), "{text}");
        assert!(text.contains("SCALARS order int 1\nLOOKUP_TABLE default\n0\n0\n0\n"));
        assert!(
            text.contains("LOOKUP_TABLE default\n0.2\n0.2\n0.3\n"),
            "{text}"
        );
        assert!(text.ends_with("VECTORS tool_axis double\n0 0 1\n0.6 0 0.8\n0.6 0 0.8\n"));
        let bad = Move::road(vec![Vec3::ZERO, Vec3::splat(f64::NAN)]);
        assert!(super::toolpath(&[bad], Vec3::ZERO, 0.2).is_err());
    }

    #[test]
    fn an_evaluation_reads_back_as_a_vtk_image_with_its_arrays() {
        use crate::mechanics::{evaluate, material::built_in, EvaluateConfig};
        use crate::{Real, Vec3};
        let field = crate::cases::block(20, 4, 1, 2.0, Vec3::X).unwrap();
        let paths: Vec<DepositionPath> = (0..16)
            .map(|k| {
                let y = 0.25 + 0.5 * k as Real;
                vec![Vec3::new(0.0, y, 1.0), Vec3::new(40.0, y, 1.0)]
            })
            .collect();
        let m = built_in("pla").unwrap().unwrap();
        let cfg = EvaluateConfig {
            refine: 2,
            road_width: 0.5,
            ..EvaluateConfig::default()
        };
        let r = evaluate(&field, "mbb", &paths, &m, &cfg).unwrap();
        let image = legacy::read(evaluation(&r).as_bytes()).unwrap();
        assert_eq!(image.point_dims, [41, 9, 2]);
        let index = image
            .cell_arrays
            .iter()
            .find(|a| a.name == "failure_index")
            .unwrap();
        assert_eq!(index.values.len(), 40 * 8);
        for (got, want) in index.values.iter().zip(&r.index[0]) {
            assert!((got - Real::from(*want)).abs() <= 1e-6 * got.abs().max(1e-12));
        }
        let dir = image
            .cell_arrays
            .iter()
            .find(|a| a.name == "road_direction")
            .unwrap();
        assert_eq!(dir.components, 3);
        // Roads along x.
        assert!((dir.values[0] - 1.0).abs() < 0.01, "{}", dir.values[0]);
    }

    use super::*;
    use crate::Vec3;

    #[test]
    fn sections_and_counts_are_consistent() {
        let paths = vec![
            vec![Vec3::ZERO, Vec3::X, Vec3::new(2.0, 0.5, 0.0)],
            vec![Vec3::Y],
            vec![Vec3::new(0.0, 1.0, 0.6), Vec3::new(1.0, 1.0, 0.6)],
        ];
        let t = polydata(&paths, &[0, -1, 1]).unwrap();
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[0], "# vtk DataFile Version 3.0");
        assert_eq!(lines[4], "POINTS 5 double");
        assert_eq!(lines[5], "0 0 0");
        assert_eq!(lines[10], "LINES 2 7");
        assert_eq!(lines[11], "3 0 1 2");
        assert_eq!(lines[12], "2 3 4");
        assert_eq!(lines[13], "POINT_DATA 5");
        assert_eq!(
            &lines[14..16],
            ["SCALARS layer int 1", "LOOKUP_TABLE default"]
        );
        assert_eq!(&lines[16..21], ["0", "0", "0", "1", "1"]);
        assert_eq!(
            &lines[21..23],
            ["SCALARS path_id int 1", "LOOKUP_TABLE default"]
        );
        assert_eq!(&lines[23..28], ["0", "0", "0", "2", "2"]);
        assert_eq!(lines.len(), 28);
    }

    #[test]
    fn bad_input_is_refused() {
        let paths = vec![vec![Vec3::ZERO, Vec3::splat(f64::NAN)]];
        assert_eq!(
            polydata(&paths, &[0]),
            Err(VtkError::NonFinite { path: 0, point: 1 })
        );
        assert!(matches!(
            polydata(&paths, &[]),
            Err(VtkError::LayerCount { .. })
        ));
        let empty = polydata(&[], &[]).unwrap();
        assert!(empty.contains("POINTS 0 double") && empty.contains("LINES 0 0"));
    }
}
