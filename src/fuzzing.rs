//! Fuzz target bodies: one function per decoder of outside data, taking
//! raw bytes. The cargo-fuzz crate (`fuzz/`, nightly) and the stable
//! corpus-replay test (`tests/integration/fuzz_replay.rs`) call these same
//! functions, so a crash the fuzzer found stays a regression test. Each
//! must return normally for every input: an `Err` from the decoder is the
//! right answer to bad input, a panic is a bug. Not part of the API
//! (docs/reliability.md, "Fuzzing").
//!
//! The planner's decoders only: the IPC targets (`ipc_block`,
//! `ipc_messages`) live in `vdpg_ipc::validate::fuzzing`, so the planner
//! does not link the IPC crate.

use crate::config::Config;
use crate::fieldio::{read_field, Format, ReadOptions};
use crate::gcode::emit::{
    emit, read_offset, read_placement, EmitOptions, DEFAULT_MAX_MERGE_DEVIATION,
};
use crate::order::OrderOptions;
use crate::params::PlanParams;
use crate::printer::PrinterProfile;
use crate::Vec3;

/// A target body.
pub type Target = fn(&[u8]);

/// Every planner target: `(name, body)`. The name is the cargo-fuzz target
/// and the folder of its seed corpus, `fuzz/corpus/<name>/`.
pub const TARGETS: &[(&str, Target)] = &[
    ("field_json", field_json),
    ("field_vtk", field_vtk),
    ("field_vti", field_vti),
    ("field_snapshot", field_snapshot),
    ("gcode_read", gcode_read),
    ("config_toml", config_toml),
    ("printer_toml", printer_toml),
];

fn field(data: &[u8], format: Format) {
    let _ = read_field(data, format, &ReadOptions::default());
}

/// JSON field reader ([`crate::io`] through [`read_field`]).
pub fn field_json(data: &[u8]) {
    field(data, Format::Json);
}

/// Legacy VTK reader ([`crate::vtk::legacy`]).
pub fn field_vtk(data: &[u8]) {
    field(data, Format::Vtk);
}

/// VTK XML ImageData reader ([`crate::vtk::xml`]).
pub fn field_vti(data: &[u8]) {
    field(data, Format::Vti);
}

/// Snapshot reader ([`crate::snapshot`]).
pub fn field_snapshot(data: &[u8]) {
    field(data, Format::Snapshot);
}

/// The G-code reader of `vdpg metrics --gcode`: [`crate::gcode::read_toolpath`]
/// and the placement comment [`read_offset`]. The binary reads the file
/// as UTF-8 first, so non-UTF-8 input is refused before the reader.
pub fn gcode_read(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = crate::gcode::read_toolpath(text);
    let _ = read_offset(text);
    let _ = read_placement(text);
}

/// The config loader as `load_config` in the binary runs it: TOML, then
/// `--set` overrides (the lines after a NUL byte, one per line), then the
/// planner parameters and the metrics settings validated.
pub fn config_toml(data: &[u8]) {
    let (toml, sets) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let (Ok(toml), Ok(sets)) = (std::str::from_utf8(toml), std::str::from_utf8(sets)) else {
        return;
    };
    let overrides: Vec<String> = sets.lines().map(str::to_owned).collect();
    let Ok(config) = Config::from_toml(toml, &overrides) else {
        return;
    };
    let Ok(params) = PlanParams::new(config.plan.clone()) else {
        return;
    };
    let _ = config.metrics.resolve(params.d_sep());
}

/// A printer profile ([`PrinterProfile::from_toml`], which validates); an
/// accepted profile then writes a small two-layer plan, so every value a
/// profile may hold goes through the emitter too.
pub fn printer_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(printer) = PrinterProfile::from_toml(text) else {
        return;
    };
    let d = printer.machine.nozzle_diameter;
    let (w, h) = (d, 0.5 * d);
    let paths: Vec<Vec<Vec3>> = (0..2)
        .flat_map(|layer| {
            let z = layer as f64 * h;
            (0..3).map(move |k| {
                let y = k as f64 * w;
                vec![
                    Vec3::new(0.0, y, z),
                    Vec3::new(5.0 * w, y, z),
                    Vec3::new(10.0 * w, y + 0.1 * w, z),
                ]
            })
        })
        .collect();
    let opts = EmitOptions {
        printer: &printer,
        road_width: w,
        layer_height: h,
        order: OrderOptions::default(),
        max_merge_deviation: DEFAULT_MAX_MERGE_DEVIATION,
    };
    let _ = emit(&paths, &opts);
}
