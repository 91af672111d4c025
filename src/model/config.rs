//! Configuration files: TOML with one table per concern, every key
//! optional (missing keys keep their defaults, documented in
//! `config/default.toml`), unknown keys refused so that a typo never
//! silently keeps a default; plus `key=value` overrides as the CLI's `--set`
//! gives them.

use crate::metrics::{MetricsConfig, MetricsError};
use crate::params::PlanConfig;
use crate::Real;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Everything a config file can hold.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The `[plan]` table: planner parameters.
    pub plan: PlanConfig,
    /// The `[metrics]` table: settings of the quality figures.
    pub metrics: MetricsSettings,
    /// The `[serve]` table: the daemon's limits (`vdpg serve`).
    pub serve: ServeSettings,
    /// The `[replan]` table: how the daemon plans each generation.
    pub replan: ReplanSettings,
    /// The `[optimize]` table: the topology optimiser (`vdpg optimize`).
    pub optimize: OptimizeSettings,
}

/// Linear solver of the optimiser's FE solves (`[optimize] solver`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolverChoice {
    /// By mesh size (docs/topopt.md).
    Auto,
    /// Sparse Cholesky.
    Cholesky,
    /// Jacobi-preconditioned CG.
    Pcg,
    /// Multigrid-preconditioned CG.
    Mg,
}

/// Multigrid smoother (`[optimize] smoother`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherChoice {
    /// Damped Jacobi.
    Jacobi,
    /// Chebyshev polynomial.
    Chebyshev,
}

/// The `[optimize]` table: settings of the SIMP optimiser
/// ([`crate::topopt::Options`]); `vdpg optimize`'s flags override them.
/// The load case and mesh are flags only (they name a problem, not a
/// setting).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizeSettings {
    /// SIMP penalty.
    pub penalty: Real,
    /// Density filter radius, in elements.
    pub filter_radius: Real,
    /// OC move limit.
    pub move_limit: Real,
    /// Poisson's ratio.
    pub poisson: Real,
    /// Iterations at most.
    pub max_iterations: usize,
    /// Stop when the largest density change falls below this.
    pub tolerance: Real,
    /// Linear solver.
    pub solver: SolverChoice,
    /// Multigrid smoother (with `solver = "mg"`).
    pub smoother: SmootherChoice,
    /// Multigrid pre- and post-smoothing steps (with `solver = "mg"`).
    pub mg_sweeps: usize,
    /// Relative residual at which PCG or multigrid CG stops (with `pcg` or
    /// `mg`).
    pub cg_tolerance: Real,
    /// CG iterations at most per solve (with `pcg` or `mg`); unset: 20 000
    /// for `pcg`, 500 for `mg`.
    pub cg_max_iterations: Option<usize>,
}

impl Default for OptimizeSettings {
    fn default() -> Self {
        let o = crate::topopt::Options::default();
        Self {
            penalty: o.penalty,
            filter_radius: o.filter_radius,
            move_limit: o.move_limit,
            poisson: o.poisson,
            max_iterations: o.max_iterations,
            tolerance: o.tolerance,
            solver: SolverChoice::Auto,
            smoother: SmootherChoice::Jacobi,
            mg_sweeps: crate::topopt::fem::DEFAULT_MG_SWEEPS,
            cg_tolerance: crate::topopt::fem::DEFAULT_PCG_TOLERANCE,
            cg_max_iterations: None,
        }
    }
}

/// The `[serve]` table: what the daemon (`vdpg serve`) accepts. Its flags
/// of the same names override these.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServeSettings {
    /// Largest field block accepted, in elements; a larger block is
    /// rejected from its header (its payload is never read).
    pub max_block_elements: u64,
    /// Largest grid accepted, in elements (at most
    /// [`PROTOCOL_MAX_ELEMENTS`]); the daemon allocates the assembled field
    /// from the grid.
    pub max_grid_elements: u64,
    /// Seconds without a block after which an incomplete generation is
    /// abandoned (its producer is gone).
    pub assembly_timeout: Real,
}

/// Largest grid the wire protocol carries, in elements (2^24; docs/ipc.md,
/// `vdpg_ipc::validate::MAX_ELEMENTS`).
pub const PROTOCOL_MAX_ELEMENTS: u64 = 1 << 24;

impl Default for ServeSettings {
    fn default() -> Self {
        Self {
            max_block_elements: 1 << 20,
            max_grid_elements: PROTOCOL_MAX_ELEMENTS,
            assembly_timeout: 10.0,
        }
    }
}

/// How a generation is planned (`[replan] mode` and `final`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplanMode {
    /// Replan only where the field changed
    /// ([`crate::replan::PlanState::replan`]) and send the delta.
    Incremental,
    /// Plan the whole field afresh, as `vdpg plan` does.
    Full,
}

/// The `[replan]` table: how the daemon plans a generation on the grid it
/// already planned (docs/incremental.md). Its flags override these.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplanSettings {
    /// Incremental or full replanning.
    pub mode: ReplanMode,
    /// How the final generation (the producer's final flag) is planned:
    /// `full` makes the printed part equal `vdpg plan --field` of the final
    /// field bit for bit.
    #[serde(rename = "final")]
    pub final_mode: ReplanMode,
    /// A solid element counts as changed when its density changed by more
    /// than this (absolute, 0 ..= 1).
    pub change_density: Real,
    /// A solid element counts as changed when its orientation line turned
    /// by more than this (degrees, 0 ..= 90).
    pub change_angle: Real,
    /// Plan in full instead when more than this fraction of the solid
    /// elements changed (0 always, 1 or more never).
    pub full_above: Real,
    /// Kept paths that ended near a cut-away one: `keep`, `extend` or
    /// `retrace` ([`crate::replan::BlockedEnds`]).
    pub blocked_ends: crate::replan::BlockedEnds,
}

impl Default for ReplanSettings {
    fn default() -> Self {
        use crate::replan;
        Self {
            mode: ReplanMode::Incremental,
            final_mode: ReplanMode::Full,
            change_density: replan::DEFAULT_DENSITY_TOLERANCE,
            change_angle: replan::DEFAULT_ANGLE_TOLERANCE_DEG,
            full_above: replan::DEFAULT_FULL_ABOVE,
            blocked_ends: replan::BlockedEnds::default(),
        }
    }
}

/// The `[metrics]` table. The road width and the spacing radius follow
/// `plan.d_sep` unless set, so changing the road width in one place changes
/// both the plan and how it is judged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsSettings {
    /// Diameter of the swept disc (mm); `plan.d_sep` if unset.
    pub road_width: Option<Real>,
    /// Largest lattice spacing of the coverage estimator (mm).
    pub coverage_cell: Real,
    /// Refinement levels of the coverage estimator's uncertain cells
    /// ([`MetricsConfig::coverage_refine`]).
    pub coverage_refine: u32,
    /// Neighbours farther than this (mm) do not count for spacing figures;
    /// `plan.d_sep` if unset.
    pub spacing_radius: Option<Real>,
}

impl Default for MetricsSettings {
    fn default() -> Self {
        Self {
            road_width: None,
            coverage_cell: MetricsConfig::default().coverage_cell,
            coverage_refine: MetricsConfig::default().coverage_refine,
            spacing_radius: None,
        }
    }
}

impl MetricsSettings {
    /// The validated metrics configuration for a plan with seed separation
    /// `d_sep`.
    pub fn resolve(&self, d_sep: Real) -> Result<MetricsConfig, MetricsError> {
        MetricsConfig::new(
            self.road_width.unwrap_or(d_sep),
            self.coverage_cell,
            self.spacing_radius.unwrap_or(d_sep),
        )?
        .with_coverage_refine(self.coverage_refine)
    }
}

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// The text is not valid TOML or does not fit the schema.
    #[error("invalid configuration: {0}")]
    Parse(String),
    /// A `--set` override is not of the form `key=value`.
    #[error("override {0:?} is not of the form key=value (e.g. plan.d_sep=0.5)")]
    OverrideSyntax(String),
    /// A `--set` key names no setting.
    #[error("unknown setting {key:?}; known settings: {known}")]
    UnknownKey {
        /// The key given.
        key: String,
        /// Every known `table.key`.
        known: String,
    },
}

impl Config {
    /// Parses a TOML document, then applies `overrides` (`table.key=value`,
    /// or `key=value` when the key is unique across tables). Values are TOML
    /// literals; a bare word is taken as a string (`plan.seed_order=open-list`).
    pub fn from_toml(text: &str, overrides: &[String]) -> Result<Self, ConfigError> {
        Self::from_toml_on(text, overrides, &PlanConfig::default()).map(|(config, _)| config)
    }

    /// As [`Config::from_toml`], but every `[plan]` key that neither the
    /// text nor an override sets comes from `plan` instead of the built-in
    /// default (e.g. [`PlanConfig::for_nozzle`]: the road derived from a
    /// printer, explicit settings winning). Also returns the `[plan]` keys
    /// that were set explicitly, sorted.
    pub fn from_toml_on(
        text: &str,
        overrides: &[String],
        plan: &PlanConfig,
    ) -> Result<(Self, Vec<String>), ConfigError> {
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        // Every key, optional ones included, for resolving `--set` keys.
        let mut schema = Config::default();
        schema.metrics.road_width = Some(0.0);
        schema.metrics.spacing_radius = Some(0.0);
        schema.optimize.cg_max_iterations = Some(0);
        let defaults =
            toml::Table::try_from(schema).map_err(|e| ConfigError::Parse(e.to_string()))?;
        for o in overrides {
            let (key, raw) = o
                .split_once('=')
                .ok_or_else(|| ConfigError::OverrideSyntax(o.clone()))?;
            let key = key.trim();
            let (section, name) = resolve_key(&defaults, key)?;
            let value = parse_value(raw.trim());
            table
                .entry(section)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .ok_or_else(|| ConfigError::Parse(format!("{key}: not a table")))?
                .insert(name, value);
        }
        let mut explicit = Vec::new();
        // A `[plan]` that is not a table is left for the schema to refuse.
        if let Some(toml::Value::Table(set)) = table.get("plan") {
            explicit = set.keys().cloned().collect();
            let mut layered =
                toml::Table::try_from(plan).map_err(|e| ConfigError::Parse(e.to_string()))?;
            layered.extend(set.clone());
            table.insert("plan".to_owned(), toml::Value::Table(layered));
        } else if !table.contains_key("plan") {
            let base =
                toml::Table::try_from(plan).map_err(|e| ConfigError::Parse(e.to_string()))?;
            table.insert("plan".to_owned(), toml::Value::Table(base));
        }
        let config = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?;
        Ok((config, explicit))
    }
}

fn resolve_key(defaults: &toml::Table, key: &str) -> Result<(String, String), ConfigError> {
    let known = || {
        let mut all = Vec::new();
        for (section, v) in defaults {
            if let Some(t) = v.as_table() {
                all.extend(t.keys().map(|k| format!("{section}.{k}")));
            }
        }
        all.join(", ")
    };
    let unknown = || ConfigError::UnknownKey {
        key: key.to_owned(),
        known: known(),
    };
    if let Some((section, name)) = key.split_once('.') {
        let has = defaults
            .get(section)
            .and_then(|v| v.as_table())
            .is_some_and(|t| t.contains_key(name));
        return if has {
            Ok((section.to_owned(), name.to_owned()))
        } else {
            Err(unknown())
        };
    }
    let mut hits = defaults
        .iter()
        .filter(|(_, v)| v.as_table().is_some_and(|t| t.contains_key(key)));
    match (hits.next(), hits.next()) {
        (Some((section, _)), None) => Ok((section.clone(), key.to_owned())),
        _ => Err(unknown()),
    }
}

fn parse_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::SeedOrder;

    #[test]
    fn overrides_apply_with_and_without_table() {
        let c = Config::from_toml(
            "[plan]\nd_sep = 0.8\n",
            &["d_term=0.3".into(), "plan.seed_order=open-list".into()],
        )
        .unwrap();
        assert_eq!(c.plan.d_sep, 0.8);
        assert_eq!(c.plan.d_term, 0.3);
        assert_eq!(c.plan.seed_order, SeedOrder::OpenList);
        assert_eq!(c.plan.d_lin, PlanConfig::default().d_lin);
        let c = Config::from_toml("", &["metrics.road_width=0.5".into()]).unwrap();
        assert_eq!(c.metrics.resolve(0.7).unwrap().road_width, 0.5);
        assert_eq!(c.metrics.resolve(0.7).unwrap().spacing_radius, 0.7);
        let c = Config::from_toml("", &["coverage_refine=1".into()]).unwrap();
        assert_eq!(c.metrics.resolve(0.7).unwrap().coverage_refine, 1);
        let c = Config::from_toml("[metrics]\ncoverage_refine = 99\n", &[]).unwrap();
        assert!(matches!(
            c.metrics.resolve(0.7),
            Err(MetricsError::RefineTooDeep { value: 99, .. })
        ));
    }

    #[test]
    fn explicit_plan_keys_win_over_the_base() {
        let base = PlanConfig::for_nozzle(0.4);
        let (c, explicit) =
            Config::from_toml_on("[plan]\nd_lin = 0.15\n", &["d_sep=0.5".into()], &base).unwrap();
        assert_eq!(explicit, ["d_lin", "d_sep"]);
        assert_eq!((c.plan.d_sep, c.plan.d_lin), (0.5, 0.15));
        assert_eq!((c.plan.d_term, c.plan.seed_clearance), (0.2, 0.2));
        let (c, explicit) = Config::from_toml_on("", &[], &base).unwrap();
        assert!(explicit.is_empty());
        assert_eq!(c.plan, base);
        // Other tables' keys are not plan keys.
        let (_, explicit) =
            Config::from_toml_on("", &["metrics.road_width=0.5".into()], &base).unwrap();
        assert!(explicit.is_empty());
        let e = Config::from_toml_on("[plan]\nd_sepp = 1\n", &[], &base).unwrap_err();
        assert!(e.to_string().contains("d_sepp"), "{e}");
    }

    #[test]
    fn typos_are_refused() {
        let e = Config::from_toml("[plan]\nd_sepp = 1\n", &[]).unwrap_err();
        assert!(e.to_string().contains("d_sepp"), "{e}");
        let e = Config::from_toml("", &["plan.nope=1".into()]).unwrap_err();
        assert!(matches!(e, ConfigError::UnknownKey { .. }));
        let e = Config::from_toml("", &["d_sep".into()]).unwrap_err();
        assert!(matches!(e, ConfigError::OverrideSyntax(_)));
        let e = Config::from_toml("", &["d_sep=abc".into()]).unwrap_err();
        assert!(matches!(e, ConfigError::Parse(_)), "{e}");
    }

    #[test]
    fn shipped_default_config_is_the_built_in_default() {
        let text = include_str!("../../config/default.toml");
        assert_eq!(Config::from_toml(text, &[]).unwrap(), Config::default());
    }

    /// Every setting appears (and so is documented) in the shipped file,
    /// optional ones as comments (`# road_width = …`).
    #[test]
    fn shipped_default_config_names_every_key() {
        let text = include_str!("../../config/default.toml");
        let mut schema = Config::default();
        schema.metrics.road_width = Some(0.0);
        schema.metrics.spacing_radius = Some(0.0);
        schema.optimize.cg_max_iterations = Some(0);
        let defaults = toml::Table::try_from(schema).unwrap();
        for (section, keys) in &defaults {
            assert!(
                text.contains(&format!("[{section}]")),
                "[{section}] missing"
            );
            for key in keys.as_table().unwrap().keys() {
                let set = format!("\n{key} = ");
                let commented = format!("\n# {key} = ");
                assert!(
                    text.contains(&set) || text.contains(&commented),
                    "{section}.{key} missing from config/default.toml"
                );
            }
        }
    }

    #[test]
    fn serve_and_replan_tables_take_overrides() {
        let c = Config::from_toml(
            "[serve]\nmax_grid_elements = 1000\n[replan]\nmode = \"full\"\n",
            &[
                "replan.blocked_ends=keep".into(),
                "assembly_timeout=2.5".into(),
                "final=incremental".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.serve.max_grid_elements, 1000);
        assert_eq!(c.serve.assembly_timeout, 2.5);
        assert_eq!(
            c.serve.max_block_elements,
            ServeSettings::default().max_block_elements
        );
        assert_eq!(c.replan.mode, ReplanMode::Full);
        assert_eq!(c.replan.final_mode, ReplanMode::Incremental);
        assert_eq!(c.replan.blocked_ends, crate::replan::BlockedEnds::Keep);
        let e = Config::from_toml("[replan]\nblocked_ends = \"sometimes\"\n", &[]).unwrap_err();
        assert!(e.to_string().contains("sometimes"), "{e}");
    }
}
