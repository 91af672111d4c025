//! Paths as VTK PolyData (legacy `.vtk`, ASCII), for ParaView and other
//! VTK readers: one polyline (`LINES` cell) per path, with two per-point
//! integer scalars, `layer` (0-based layer of a planar plan, −1 when the
//! plan is not planar or the path has no layer) and `path_id` (the path's
//! index in the plan).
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
    let n: usize = kept.iter().map(|&i| paths[i].len()).sum();
    let mut out = String::with_capacity(n * 40);
    // Writing into a String cannot fail.
    out.push_str("# vtk DataFile Version 3.0\n");
    let _ = writeln!(out, "vdpg deposition paths: {} paths", kept.len());
    out.push_str("ASCII\nDATASET POLYDATA\n");
    let _ = writeln!(out, "POINTS {n} double");
    for &i in &kept {
        for q in &paths[i] {
            let _ = writeln!(out, "{} {} {}", q.x, q.y, q.z);
        }
    }
    let _ = writeln!(out, "LINES {} {}", kept.len(), n + kept.len());
    let mut next = 0usize;
    for &i in &kept {
        let len = paths[i].len();
        let _ = write!(out, "{len}");
        for k in next..next + len {
            let _ = write!(out, " {k}");
        }
        out.push('\n');
        next += len;
    }
    let _ = writeln!(out, "POINT_DATA {n}");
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

#[cfg(test)]
mod tests {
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
