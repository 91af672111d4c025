//! Fields for the tests: JSON texts, files whose decimals are exact (so
//! `vdpg plan --field` reads the bits a daemon received), and fields as
//! wire blocks.

use std::path::Path;
use vdpg::OrientationField;
use vdpg_ipc::wire::{Cell, FieldBlockHeader, FLAG_END_OF_GENERATION, PROTOCOL_VERSION};

/// Minimal field JSON: an `nx × ny × nz` solid block along +x, with element
/// `bad` (if any) given `bad_json` as its orientation text.
pub fn block_json(nx: usize, ny: usize, nz: usize, e: f64, bad: Option<(usize, &str)>) -> String {
    let n = nx * ny * nz;
    let dens = vec!["1.0"; n].join(",");
    let orients: Vec<String> = (0..n)
        .map(|i| match bad {
            Some((j, t)) if j == i => t.to_owned(),
            _ => "[1.0,0.0,0.0]".to_owned(),
        })
        .collect();
    format!(
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":{e},"origin":[0,0,0],"densities":[{dens}],"orientations":[{}],"note":"unknown keys are ignored"}}"#,
        orients.join(",")
    )
}

/// Writes [`block_json`] (no bad element) to `dir/name`.
pub fn write_block(dir: &Path, name: &str, [nx, ny, nz]: [usize; 3], e: f64) {
    std::fs::write(dir.join(name), block_json(nx, ny, nz, e, None)).expect("write field");
}

/// A solid 4 × 2 × 4 block (element 2 mm) whose orientation climbs at 45°
/// in XZ: its paths change Z, so its plan is not planar.
pub fn tilted_json() -> String {
    let (nx, ny, nz) = (4, 2, 4);
    let n = nx * ny * nz;
    format!(
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":2.0,"origin":[0,0,0],"densities":[{}],"orientations":[{}]}}"#,
        vec!["1.0"; n].join(","),
        vec!["[0.70710678,0.0,0.70710678]"; n].join(",")
    )
}

/// `f` as a field file whose decimals are exact, every density and
/// orientation component passed through `value` first.
fn write_exact_with(f: &OrientationField, path: &Path, value: impl Fn(f64) -> f64) {
    let g = f.grid();
    let [nx, ny, nz] = g.dims();
    let dens: Vec<String> = f
        .densities()
        .iter()
        .map(|&d| format!("{:?}", value(d)))
        .collect();
    let ors: Vec<String> = f
        .orientations()
        .iter()
        .map(|o| format!("[{:?},{:?},{:?}]", value(o.x), value(o.y), value(o.z)))
        .collect();
    let o = g.origin();
    let text = format!(
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":{:?},"origin":[{:?},{:?},{:?}],"densities":[{}],"orientations":[{}]}}"#,
        g.element_size(),
        o.x,
        o.y,
        o.z,
        dens.join(","),
        ors.join(",")
    );
    std::fs::write(path, text).expect("write field");
}

/// `f` as a field file whose decimals are exact (`vdpg plan` reads the
/// same bits the daemon received for a field built from `f32` cells).
pub fn write_field_exact(f: &OrientationField, path: &Path) {
    write_exact_with(f, path, |v| v);
}

/// The MBB field with every value rounded to `f32` (what the wire carries),
/// written with exact decimal forms, so that `vdpg plan --field` and the
/// daemon plan bit-identical fields.
pub fn write_wire_exact_mbb(path: &Path) {
    let f = vdpg::cases::mbb(0.5).expect("mbb");
    write_exact_with(&f, path, |v| f64::from(v as f32));
}

/// The header of a single-block generation of a `grid_dims` grid (field 1,
/// generation 1, origin 0, end of generation): tests change what they need
/// with `..block_header(…)`.
pub fn block_header(grid_dims: [u32; 3], element_size: f64) -> FieldBlockHeader {
    FieldBlockHeader {
        protocol_version: PROTOCOL_VERSION,
        flags: FLAG_END_OF_GENERATION,
        field_id: 1,
        generation: 1,
        grid_dims,
        block_index: 0,
        element_size,
        origin: [0.0; 3],
        block_origin: [0; 3],
        block_dims: grid_dims,
        block_count: 1,
        reserved: 0,
    }
}

/// `n` solid cells oriented along `orientation`.
pub fn solid_cells(n: usize, orientation: [f32; 3]) -> Vec<Cell> {
    vec![
        Cell {
            density: 1.0,
            orientation,
        };
        n
    ]
}

/// A field as one block covering its grid: header and cells (`f32`, as
/// the wire carries it).
pub fn whole_block(f: &OrientationField, field_id: u64) -> (FieldBlockHeader, Vec<Cell>) {
    let g = f.grid();
    let cells = f
        .densities()
        .iter()
        .zip(f.orientations())
        .map(|(&d, o)| Cell {
            density: d as f32,
            orientation: [o.x as f32, o.y as f32, o.z as f32],
        })
        .collect();
    let h = FieldBlockHeader {
        field_id,
        origin: g.origin().to_array(),
        ..block_header(g.dims().map(|d| d as u32), g.element_size())
    };
    (h, cells)
}
