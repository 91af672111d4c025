//! Reading inputs and writing outputs: configuration, fields, printer
//! profiles, atomic file writes. Shared by every command.

use crate::args::FieldArgs;
use anyhow::{anyhow, Context, Result};
use std::io::Write;
use std::path::Path;
use std::time::Duration;
use vdpg::config::Config;
use vdpg::fieldio::{self, Format, ReadOptions};
use vdpg::metrics::MetricsConfig;
use vdpg::printer::PrinterProfile;
use vdpg::{cases, io, OrientationField, PlanParams};
use vdpg_ipc::producer::{cell_f64, ProducerConfig, WireField};
use vdpg_ipc::publish::ProducerOptions;

/// The configuration, the validated parameters and the field.
pub(crate) struct Loaded {
    pub config: Config,
    pub params: PlanParams,
    pub metrics: MetricsConfig,
    pub field: OrientationField,
    pub source: String,
}

/// Reads the configuration (file and `--set` overrides) and validates the
/// planner parameters.
pub(crate) fn load_config(path: Option<&Path>, set: &[String]) -> Result<(Config, PlanParams)> {
    let text = match path {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("cannot read config file {}", p.display()))?,
        None => String::new(),
    };
    let config = Config::from_toml(&text, set).with_context(|| match path {
        Some(p) => format!("in config file {}", p.display()),
        None => "in --set".to_owned(),
    })?;
    let params = PlanParams::new(config.plan.clone()).context("invalid [plan] parameters")?;
    Ok((config, params))
}

pub(crate) fn load(args: &FieldArgs) -> Result<Loaded> {
    let (config, params) = load_config(args.config.as_deref(), &args.set)?;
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
            };
            (read_field_file(path, &options)?, path.display().to_string())
        }
        (None, None) => {
            return Err(anyhow!(
                "no field given: use --case NAME (see `vdpg cases`) or --field FILE"
            ))
        }
    };
    Ok(Loaded {
        config,
        params,
        metrics,
        field,
        source,
    })
}

/// Reads a field file in the format its extension names.
pub(crate) fn read_field_file(path: &Path, options: &ReadOptions) -> Result<OrientationField> {
    let format = Format::from_path(path)?;
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read field file {}", path.display()))?;
    fieldio::read_field(&bytes, format, options)
        .with_context(|| format!("invalid field file {}", path.display()))
}

/// Reads a field file's values as written (for `vdpg publish`, which
/// forwards them unchanged); VTK arrays by their default names.
pub(crate) fn read_raw_field_file(path: &Path) -> Result<io::RawField> {
    let format = Format::from_path(path)?;
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read field file {}", path.display()))?;
    fieldio::read_raw_field(&bytes, format, &ReadOptions::default())
        .with_context(|| format!("invalid field file {}", path.display()))
}

/// A field's values as the producer puts them on the wire (rounded to
/// `f32`).
pub(crate) fn wire_field(raw: &io::RawField) -> Result<WireField> {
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
    if spec.ends_with(".toml") || path.is_file() {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read printer profile {}", path.display()))?;
        PrinterProfile::from_toml(&text)
            .with_context(|| format!("in printer profile {}", path.display()))
    } else {
        PrinterProfile::builtin(spec).context("--printer")
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, flushed
/// and synced, then renamed over the target.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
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
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        Ok(())
    })();
    if result.is_err() {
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
