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
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        // Every key, optional ones included, for resolving `--set` keys.
        let mut schema = Config::default();
        schema.metrics.road_width = Some(0.0);
        schema.metrics.spacing_radius = Some(0.0);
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
        toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))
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
}
