//! Reading inputs and writing outputs: configuration, fields, printer
//! profiles, atomic file writes. Shared by every command.

use crate::args::FieldArgs;
use crate::exit::{Code, Failure, EXIT_INPUT};
use anyhow::{anyhow, Context, Result};
use std::io::Write;
use std::path::Path;
use std::time::Duration;
use vdpg::config::Config;
use vdpg::fieldio::{self, Format, ReadOptions};
use vdpg::metrics::MetricsConfig;
use vdpg::params::NOZZLE_SCALED_KEYS;
use vdpg::printer::PrinterProfile;
use vdpg::units::Units;
use vdpg::{cases, io, OrientationField, PlanConfig, PlanParams};
use vdpg_ipc::producer::{cell_f64, ProducerConfig, WireField};
use vdpg_ipc::publish::ProducerOptions;

/// Reads an input file whole. Only a regular file is read: a FIFO with no
/// writer would block the open for ever, and a device never ends, so
/// anything else is refused with what it is.
pub(crate) fn read_input(path: &Path) -> std::io::Result<Vec<u8>> {
    regular_input(path)?;
    std::fs::read(path)
}

/// [`read_input`] as UTF-8 text; a leading byte-order mark is dropped.
pub(crate) fn read_input_text(path: &Path) -> std::io::Result<String> {
    let bytes = read_input(path)?;
    let text = String::from_utf8(bytes)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_owned(),
        None => text,
    })
}

/// `Ok` for a regular file (or a link to one); what else `path` is, as the
/// error, without opening it.
fn regular_input(path: &Path) -> std::io::Result<()> {
    let kind = std::fs::metadata(path)?.file_type();
    if kind.is_file() {
        return Ok(());
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("{} is not a regular file", special_kind(&kind)),
    ))
}

/// What a file that is not a regular file is, in words.
fn special_kind(kind: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if kind.is_dir() {
        "a directory"
    } else if kind.is_fifo() {
        "a FIFO (named pipe)"
    } else if kind.is_socket() {
        "a socket"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else {
        "a special file"
    }
}

/// The configuration, the validated parameters and the field.
pub(crate) struct Loaded {
    pub config: Config,
    pub params: PlanParams,
    pub metrics: MetricsConfig,
    pub field: OrientationField,
    pub source: String,
    pub road: RoadSource,
}

/// Reads the configuration (file and `--set` overrides) and validates the
/// planner parameters.
pub(crate) fn load_config(path: Option<&Path>, set: &[String]) -> Result<(Config, PlanParams)> {
    let (config, params, _) = load_config_for(path, set, &Printer::default_profile()?)?;
    Ok((config, params))
}

/// The printer of a command's `--printer`, and whether the user gave the
/// flag: only a chosen printer sets the road.
pub(crate) struct Printer {
    /// The profile.
    pub profile: PrinterProfile,
    /// `--printer` as given (a built-in name or a file), or `None` for
    /// [`vdpg::printer::DEFAULT_PRINTER`] by default.
    pub chosen: Option<String>,
}

impl Printer {
    /// The printer of an optional `--printer` flag.
    pub(crate) fn of(flag: Option<&str>) -> Result<Self> {
        match flag {
            Some(spec) => Ok(Self {
                profile: load_printer(spec)?,
                chosen: Some(spec.to_owned()),
            }),
            None => Self::default_profile(),
        }
    }

    /// The default printer, not chosen.
    fn default_profile() -> Result<Self> {
        Ok(Self {
            profile: load_printer(vdpg::printer::DEFAULT_PRINTER)?,
            chosen: None,
        })
    }
}

/// Where the road (`d_sep`, `d_term`, `seed_clearance`, `d_lin`) came from.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RoadSource {
    /// The config file, `--set` and Table 1's defaults (no `--printer`).
    Config,
    /// [`vdpg::PlanConfig::for_nozzle`] of the chosen printer's nozzle;
    /// the `[plan]` keys in `explicit` were set and won.
    Printer {
        /// `--printer` as given.
        printer: String,
        /// Its nozzle bore (mm).
        nozzle: f64,
        /// `[plan]` keys set in the config file or by `--set`, sorted.
        explicit: Vec<String>,
    },
}

impl RoadSource {
    /// The line `vdpg plan` and the pipeline print before planning, or
    /// `None` when no printer set the road.
    pub(crate) fn describe(&self, params: &PlanParams) -> Option<String> {
        let RoadSource::Printer {
            printer,
            nozzle,
            explicit,
        } = self
        else {
            return None;
        };
        let list = |set: bool| {
            NOZZLE_SCALED_KEYS
                .iter()
                .filter(|k| explicit.iter().any(|e| e == *k) == set)
                .map(|k| {
                    format!(
                        "{k} {}",
                        params.config().scaled_value(k).unwrap_or(f64::NAN)
                    )
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let (derived, set) = (list(false), list(true));
        let mut line = format!("road from printer {printer} (nozzle {nozzle} mm): ");
        line.push_str(if derived.is_empty() {
            "nothing derived"
        } else {
            &derived
        });
        if !derived.is_empty() {
            line.push_str(" mm");
        }
        if set.is_empty() {
            line.push_str(" (--set wins)");
        } else {
            line.push_str(&format!("; set explicitly: {set} mm"));
        }
        Some(line)
    }

    /// The summary's `road` object.
    pub(crate) fn summary_json(&self, params: &PlanParams) -> serde_json::Value {
        match self {
            RoadSource::Config => serde_json::json!({ "from": "config" }),
            RoadSource::Printer {
                printer,
                nozzle,
                explicit,
            } => {
                let derived: Vec<&str> = NOZZLE_SCALED_KEYS
                    .iter()
                    .copied()
                    .filter(|k| !explicit.iter().any(|e| e == k))
                    .collect();
                serde_json::json!({
                    "from": "printer",
                    "printer": printer,
                    "nozzle_diameter": nozzle,
                    "derived": derived,
                    "explicit": explicit,
                    "d_sep": params.d_sep(),
                    "layer_height": params.layer_height(),
                })
            }
        }
    }
}

/// Reads the configuration as [`load_config`], but with a chosen printer
/// every scaled `[plan]` key that the file and `--set` leave unset comes
/// from [`vdpg::PlanConfig::for_nozzle`] of its nozzle.
pub(crate) fn load_config_for(
    path: Option<&Path>,
    set: &[String],
    printer: &Printer,
) -> Result<(Config, PlanParams, RoadSource)> {
    let text = match path {
        Some(p) => read_input_text(p)
            .with_context(|| format!("cannot read config file {}", p.display()))?,
        None => String::new(),
    };
    let nozzle = printer.profile.machine.nozzle_diameter;
    let base = match printer.chosen {
        Some(_) => PlanConfig::for_nozzle(nozzle),
        None => PlanConfig::default(),
    };
    let (config, explicit) =
        Config::from_toml_on(&text, set, &base).with_context(|| match path {
            Some(p) => format!("in config file {}", p.display()),
            None => "in --set".to_owned(),
        })?;
    let road = match &printer.chosen {
        Some(spec) => RoadSource::Printer {
            printer: spec.clone(),
            nozzle,
            explicit,
        },
        None => RoadSource::Config,
    };
    let params = PlanParams::new(config.plan.clone()).with_context(|| match &road {
        RoadSource::Printer {
            printer, explicit, ..
        } => {
            let (set, derived): (Vec<&str>, Vec<&str>) = NOZZLE_SCALED_KEYS
                .iter()
                .partition(|k| explicit.iter().any(|e| e == *k));
            format!(
                "invalid [plan] parameters ({} derived from printer {printer}'s {nozzle} mm \
                 nozzle, {} set explicitly: set the others too, or drop the explicit ones)",
                or_none(&derived),
                or_none(&set)
            )
        }
        RoadSource::Config => "invalid [plan] parameters".to_owned(),
    })?;
    Ok((config, params, road))
}

/// `a, b` or `none`.
fn or_none(keys: &[&str]) -> String {
    if keys.is_empty() {
        "none".to_owned()
    } else {
        keys.join(", ")
    }
}

/// Refuses, before planning, a road the printer cannot lay: the plan's
/// road width and `layer_height` through [`PrinterProfile::check_road`],
/// the emitter's own check. `vdpg plan` passes the height of the lattice
/// it will plan on; the pipeline, which has no field yet, the target
/// height (a fitted lattice is within 0.75–1.25 × of it, and the
/// streamer's emitter checks every plan's own).
pub(crate) fn check_road(
    params: &PlanParams,
    layer_height: f64,
    printer: &PrinterProfile,
) -> Result<()> {
    printer
        .check_road(params.d_sep(), layer_height)
        .context("the plan's road does not suit the printer; not planning")
}

/// The configuration and the field of `args`, with the road of Table 1
/// (commands without `--printer`).
pub(crate) fn load(args: &FieldArgs) -> Result<Loaded> {
    load_for(args, &Printer::default_profile()?)
}

/// The configuration and the field of `args`, the road derived from a
/// chosen printer ([`load_config_for`]).
pub(crate) fn load_for(args: &FieldArgs, printer: &Printer) -> Result<Loaded> {
    let (config, params, road) = load_config_for(args.config.as_deref(), &args.set, printer)?;
    let metrics = config
        .metrics
        .resolve(params.d_sep())
        .context("invalid [metrics] settings")?;
    let threshold = params.solid_threshold();
    let (field, source) = match (&args.case, &args.field) {
        (Some(name), _) => (
            cases::by_name(name, threshold).with_context(|| format!("built-in case {name:?}"))?,
            format!("case {name}"),
        ),
        (None, Some(path)) => {
            let options = ReadOptions {
                solid_threshold: threshold,
                arrays: vdpg::vtk::image::ArrayNames {
                    density: args.density_array.clone(),
                    orientation: args.orientation_array.clone(),
                },
                max_elements: args.max_elements,
                units: args.units,
            };
            (read_field_file(path, &options)?, path.display().to_string())
        }
        (None, None) => {
            return Err(anyhow!(
                "no field given: use --case NAME (see `vdpg cases`) or --field FILE"
            ))
        }
    };
    // Containment (the planner's and the metrics') follows plan.solid.
    let field = field.with_solid_model(params.solid_model());
    Ok(Loaded {
        config,
        params,
        metrics,
        field,
        source,
        road,
    })
}

/// A field file's bytes; a JSON file's UTF-8 byte-order mark (which
/// editors on Windows write) is dropped.
fn read_field_bytes(path: &Path, format: Format) -> Result<Vec<u8>> {
    let mut bytes =
        read_input(path).with_context(|| format!("cannot read field file {}", path.display()))?;
    if format == Format::Json && bytes.starts_with(b"\xef\xbb\xbf") {
        bytes.drain(..3);
    }
    Ok(bytes)
}

/// Reads a field file in the format its extension names.
pub(crate) fn read_field_file(path: &Path, options: &ReadOptions) -> Result<OrientationField> {
    let format = Format::from_path(path)?;
    let bytes = read_field_bytes(path, format)?;
    fieldio::read_field(&bytes, format, options)
        .with_context(|| format!("invalid field file {}", path.display()))
}

/// Reads a field file's values as written (for `vdpg publish`, which
/// forwards them unchanged); VTK arrays by their default names.
pub(crate) fn read_raw_field_file(path: &Path, units: Option<Units>) -> Result<io::RawField> {
    let format = Format::from_path(path)?;
    let bytes = read_field_bytes(path, format)?;
    let options = ReadOptions {
        units,
        ..ReadOptions::default()
    };
    fieldio::read_raw_field(&bytes, format, &options)
        .with_context(|| format!("invalid field file {}", path.display()))
}

/// A field's values as the producer puts them on the wire (rounded to
/// `f32`), after the checks `vdpg plan` makes of a field (so nothing is sent
/// that the planner would refuse) and the protocol's grid limit.
pub(crate) fn wire_field(raw: &io::RawField) -> Result<WireField> {
    check_wire_size(raw.grid.element_count())?;
    OrientationField::new(
        raw.grid,
        raw.densities.clone(),
        raw.orientations.clone(),
        vdpg::params::PlanConfig::default().solid_threshold,
    )
    .context("the field is not one vdpg plans")?;
    let dims = raw
        .grid
        .dims()
        .map(|d| u32::try_from(d).unwrap_or(u32::MAX));
    let cells = raw
        .densities
        .iter()
        .zip(&raw.orientations)
        .map(|(&d, o)| cell_f64(d, o.to_array()))
        .collect();
    let (size, origin) = (raw.grid.element_size(), raw.grid.origin().to_array());
    Ok(WireField::new(dims, size, origin, cells)?)
}

/// Whether `raw` holds values the wire's `f32` cells cannot carry exactly
/// (then the daemon plans the rounded field, and `vdpg plan` of the file
/// may differ from the streamed G-code in the last digits).
pub(crate) fn rounds_on_the_wire(raw: &io::RawField) -> bool {
    let exact = |v: f64| f64::from(v as f32) == v;
    !(raw.densities.iter().all(|&d| exact(d))
        && raw
            .orientations
            .iter()
            .all(|o| o.to_array().into_iter().all(exact)))
}

/// Refuses a grid of more elements than one field may have on the wire.
fn check_wire_size(elements: usize) -> Result<()> {
    let max = vdpg_ipc::validate::MAX_ELEMENTS;
    if elements as u64 > max {
        return Err(anyhow!(
            "the grid has {elements} elements, more than the {max} (2^24) a field may have \
             on the wire (docs/ipc.md): nothing was sent"
        ));
    }
    Ok(())
}

/// The producer options of `vdpg publish` and `vdpg optimize --publish`:
/// `timeout` in seconds, per generation.
pub(crate) fn producer_options(config: ProducerConfig, timeout: f64) -> ProducerOptions {
    ProducerOptions {
        config,
        timeout: Duration::from_secs_f64(timeout.clamp(0.0, 1e6)),
        ..ProducerOptions::default()
    }
}

/// Writes a field file (atomically) in the format its extension names.
pub(crate) fn write_field_file(path: &Path, field: &OrientationField) -> Result<()> {
    let format = Format::from_path(path)?;
    write_atomic(path, &fieldio::write_field(field, format))
}

/// A built-in printer profile by name, or a profile file by path (a value
/// ending in `.toml` or naming an existing file).
pub(crate) fn load_printer(spec: &str) -> Result<PrinterProfile> {
    let path = Path::new(spec);
    if spec.ends_with(".toml") || spec.contains('/') || path.is_file() {
        let text = read_input_text(path)
            .with_context(|| format!("cannot read printer profile file {}", path.display()))?;
        PrinterProfile::from_toml(&text)
            .with_context(|| format!("in printer profile {}", path.display()))
    } else {
        PrinterProfile::builtin(spec).context("--printer")
    }
}

/// Whether outputs may create their missing directories (`--mkdir`).
static MAKE_DIRECTORIES: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Lets [`write_atomic`] and [`check_writable`] create an output's missing
/// directories (the global `--mkdir` flag); without it they refuse.
pub(crate) fn set_make_directories(on: bool) {
    MAKE_DIRECTORIES.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, flushed
/// and synced, then renamed over the target. A character device (such as
/// `/dev/null`, or a terminal) is written as a stream instead, never
/// replaced; a FIFO, socket, block device or directory is refused.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_or_probe(path, Some(bytes))
}

/// Whether [`write_atomic`] could write `path`, checked before the work
/// that produces its bytes (so a plan is not made for an output that will
/// be refused): the same refusals of special files, the directory there
/// (or made, with `--mkdir`), and a temporary file created and removed
/// beside the target.
pub(crate) fn check_writable(path: &Path) -> Result<()> {
    write_or_probe(path, None)
}

/// [`write_atomic`] of `bytes`, or with `None` only its checks (a character
/// device is then opened for writing and nothing written).
fn write_or_probe(path: &Path, bytes: Option<&[u8]>) -> Result<()> {
    if let Ok(meta) = std::fs::metadata(path) {
        use std::os::unix::fs::FileTypeExt;
        let kind = meta.file_type();
        if kind.is_char_device() {
            let result = (|| -> std::io::Result<()> {
                let mut f = std::fs::OpenOptions::new().write(true).open(path)?;
                match bytes {
                    Some(b) => {
                        f.write_all(b)?;
                        f.flush()
                    }
                    None => Ok(()),
                }
            })();
            return result.with_context(|| format!("cannot write {}", path.display()));
        }
        if !kind.is_file() {
            return Err(anyhow!(
                "cannot write {}: it is {}, not a regular file (refused, so as not to \
                 replace it or block on it)",
                path.display(),
                special_kind(&kind)
            ));
        }
    }
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.is_dir() {
        if dir.exists() {
            return Err(anyhow!(
                "cannot write {}: {} is not a directory",
                path.display(),
                dir.display()
            ));
        }
        if !MAKE_DIRECTORIES.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(anyhow!(
                "cannot write {}: no such directory {} (create it, or pass --mkdir)",
                path.display(),
                dir.display()
            ));
        }
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let name = path
        .file_name()
        .ok_or_else(|| anyhow!("{} is not a file path", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        let Some(bytes) = bytes else {
            return Ok(());
        };
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        Ok(())
    })();
    if result.is_err() || bytes.is_none() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// A field with every value rounded to `f32` (what the wire carries), as
/// the JSON interchange format written exactly: `vdpg plan --field` of it
/// plans what the daemon plans of the published field.
pub(crate) fn wire_exact_json(f: &vdpg::OrientationField) -> String {
    use std::fmt::Write;
    let g = f.grid();
    let [nx, ny, nz] = g.dims();
    let q = |v: f64| f64::from(v as f32);
    let o = g.origin();
    let mut s = String::new();
    let _ = write!(
        s,
        r#"{{"nx":{nx},"ny":{ny},"nz":{nz},"element_size":{:?},"origin":[{:?},{:?},{:?}],"densities":["#,
        g.element_size(),
        o.x,
        o.y,
        o.z
    );
    for (i, &d) in f.densities().iter().enumerate() {
        let _ = write!(s, "{}{:?}", if i > 0 { "," } else { "" }, q(d));
    }
    s.push_str("],\"orientations\":[");
    for (i, v) in f.orientations().iter().enumerate() {
        let _ = write!(
            s,
            "{}[{:?},{:?},{:?}]",
            if i > 0 { "," } else { "" },
            q(v.x),
            q(v.y),
            q(v.z)
        );
    }
    s.push_str("]}\n");
    s
}

/// The extruding roads of the G-code file `path` in the field's frame:
/// the bed placement undone (`offset`: `X,Y,Z` in mm, `fit` to centre the
/// extrusions on the field's solid with the first layer on its bottom, or
/// `None` for the placement vdpg writes into its own files), the file's
/// toolpath figures, and the placement undone (if any).
pub(crate) fn read_gcode_roads(
    path: &Path,
    offset: Option<&str>,
    field: &vdpg::OrientationField,
) -> Result<
    (
        Vec<vdpg::DepositionPath>,
        vdpg::gcode::Toolpath,
        Option<vdpg::gcode::emit::Placement>,
    ),
    Failure,
> {
    use vdpg::gcode::emit;
    let text = read_input_text(path)
        .with_context(|| format!("cannot read {}", path.display()))
        .code(EXIT_INPUT)?;
    let mut tp = vdpg::gcode::read_toolpath(&text)
        .with_context(|| format!("invalid G-code file {}", path.display()))
        .code(EXIT_INPUT)?;
    let paths = std::mem::take(&mut tp.paths);
    let shift = |offset| emit::Placement {
        offset,
        rotation_deg: 0.0,
    };
    let placement = match offset {
        None => emit::read_placement(&text),
        Some("fit") => Some(shift(
            vdpg::gcode::fit_offset(field, &paths)
                .ok_or_else(|| anyhow::anyhow!("--offset fit: the G-code extrudes nothing"))
                .code(EXIT_INPUT)?,
        )),
        Some(xyz) => Some(shift(parse_offset(xyz).code(EXIT_INPUT)?)),
    };
    let paths = match &placement {
        Some(pl) => paths
            .into_iter()
            .map(|p| p.into_iter().map(|q| pl.undo(q)).collect())
            .collect(),
        None => paths,
    };
    Ok((paths, tp, placement))
}

/// The line that says which bed placement was undone.
pub(crate) fn describe_placement(pl: &vdpg::gcode::emit::Placement) -> String {
    let off = pl.offset;
    let turn = if pl.rotation_deg == 0.0 {
        String::new()
    } else {
        format!(", turned {}° about Z", pl.rotation_deg)
    };
    format!(
        "(undoing the bed placement: offset {:.3} {:.3} {:.3} mm{turn})",
        off.x, off.y, off.z
    )
}

/// `--offset X,Y,Z`.
fn parse_offset(text: &str) -> Result<vdpg::Vec3> {
    let v: Vec<f64> = text
        .split(',')
        .map(|w| w.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .filter(|v: &Vec<f64>| v.len() == 3)
        .ok_or_else(|| {
            anyhow::anyhow!("--offset must be `fit` or three numbers X,Y,Z, got {text:?}")
        })?;
    Ok(vdpg::Vec3::new(v[0], v[1], v[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_beyond_the_protocol_limit_are_refused_before_sending() {
        assert!(check_wire_size(1 << 24).is_ok());
        let e = check_wire_size(4097 * 4096).unwrap_err().to_string();
        assert!(e.contains("16781312 elements") && e.contains("2^24"), "{e}");
    }
}
