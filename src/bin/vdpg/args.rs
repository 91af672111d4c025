//! The clap argument groups several commands share. Each command's own
//! flags live in its file under `cmd/` or `pipeline/`.

use crate::log::LogFormat;
use clap::Args;
use std::path::PathBuf;

/// Flags every pipeline process takes.
#[derive(Args)]
pub(crate) struct PipelineArgs {
    /// Service prefix: processes with the same prefix form one pipeline
    /// (1-24 characters of [A-Za-z0-9_-]).
    #[arg(long, default_value = "vdpg")]
    pub prefix: String,
    /// A configuration file (TOML, see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a setting, e.g. `--set plan.d_term=0.35` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print nothing but errors (log level `warn`; `RUST_LOG` overrides).
    #[arg(long, short)]
    pub quiet: bool,
    /// Log lines as text or as one JSON object a line (docs/reliability.md).
    #[arg(long, value_enum, default_value_t = LogFormat::Text, value_name = "FORMAT")]
    pub log_format: LogFormat,
}

impl PipelineArgs {
    /// Installs the logger these flags ask for.
    pub fn init_log(&self) {
        crate::log::init(self.quiet, self.log_format);
    }
}

#[derive(Args)]
pub(crate) struct FieldArgs {
    /// A built-in case (see `vdpg cases`).
    #[arg(long, conflicts_with = "field")]
    pub case: Option<String>,
    /// A field file: .json, .vtk (legacy VTK), .vti (VTK ImageData) or
    /// .vdpg (snapshot), by extension (docs/field-format.md).
    #[arg(long)]
    pub field: Option<PathBuf>,
    /// Name of the density cell array in a VTK field (default: density,
    /// rho, xPhys, … or the only scalar array).
    #[arg(long, value_name = "NAME")]
    pub density_array: Option<String>,
    /// Name of the orientation cell array in a VTK field (default:
    /// orientation, direction, … or the only 3-component array).
    #[arg(long, value_name = "NAME")]
    pub orientation_array: Option<String>,
    /// A configuration file (TOML, see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a setting, e.g. `--set plan.d_term=0.35` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Largest field grid read (elements): a file declaring more is refused
    /// before its arrays are decoded.
    #[arg(long, value_name = "N", default_value_t = vdpg::fieldio::DEFAULT_MAX_ELEMENTS)]
    pub max_elements: usize,
    /// Length unit of the field file's element size and origin, scaled to
    /// millimetres on reading: mm (default), m (SI, as FE codes write) or
    /// in. A JSON field may say it with a "units" key instead.
    #[arg(long, value_name = "UNIT", value_parser = parse_units)]
    pub units: Option<vdpg::units::Units>,
}

/// `--units`: mm, m or in.
pub(crate) fn parse_units(s: &str) -> Result<vdpg::units::Units, String> {
    vdpg::units::Units::parse(s).ok_or_else(|| format!("{s:?} is not a unit: mm, m or in"))
}
