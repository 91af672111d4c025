//! Planner parameters: the raw, deserialisable form and the validated form.
//!
//! Table 1 of the paper gives the defaults of the five named distances; every
//! other default is explained on its field and in `config/default.toml`.
//! Raw values are parsed (from TOML or `--set`) into [`PlanConfig`], then
//! validated once into [`PlanParams`]; the planner only ever sees the latter.

use crate::solid::SolidModel;
use crate::Real;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The order in which open seeds are expanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeedOrder {
    /// The paper's open list: element-centre seeds first, every path's
    /// hexagon seeds appended at the back (first in, first out).
    OpenList,
    /// Jobard–Lefer: the seeds of the newest accepted path are tried first
    /// (a stack of per-path seed lists); element-centre seeds only when no
    /// path seed is left.
    NewestFirst,
    /// Liu et al.'s double queue: a queue of paths, each path's seeds tried
    /// in order before the next path's; element-centre seeds only when the
    /// queue is empty.
    PathQueue,
}

/// Which fixed-radius proximity index the placement loop uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProximityKind {
    /// Uniform hash grid (`proximity::GridIndex`): measured fastest.
    Grid,
    /// kiddo k-d trees (`proximity::KdIndex`).
    KdTree,
}

/// What the planner adds to `d_term` (mm) so that the spacing of the
/// written G-code, not only of the plan, stays at or above `d_term`: each
/// road moves by at most 0.002 mm where the emitter's short-segment floor
/// drops points (`print::gcode::emit::DEFAULT_MAX_MERGE_DEVIATION`) plus
/// 0.0005·√2 mm when X and Y are rounded to 0.001 mm (a layer's Z is the
/// same for all its roads), so two roads by at most
/// 2·(0.002 + 0.00071) = 0.0054 mm; rounded up.
pub const GCODE_SPACING_MARGIN: Real = 0.006;

/// Raw planner settings, as read from the `[plan]` table of a config file.
/// Unknown keys are an error, so a typo never silently keeps a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanConfig {
    /// Seed separation (mm): the road width.
    pub d_sep: Real,
    /// Termination distance (mm): closest two distinct paths may come.
    pub d_term: Real,
    /// RK4 integration step (mm).
    pub d_step: Real,
    /// Maximum chord height of the linearisation (mm).
    pub d_lin: Real,
    /// Shortest path kept (mm).
    pub l_min: Real,
    /// Density at or above which an element is solid.
    pub solid_threshold: Real,
    /// How far inside the solid's surface a path centreline stays (mm).
    pub boundary_inset: Real,
    /// Closest a seed may be to an existing path (mm).
    pub seed_clearance: Real,
    /// Order in which seeds are expanded.
    pub seed_order: SeedOrder,
    /// Halvings of a failed final step before a path ends.
    pub end_refinements: u32,
    /// Samples per integration step kept on the path (Hermite cubic).
    pub substeps: u32,
    /// Longest path traced from one seed (mm).
    pub max_path_length: Real,
    /// Proximity index of the placement loop.
    pub proximity: ProximityKind,
    /// Plan nearly planar fields on one layer lattice (see
    /// [`crate::plan::layers`]); `false` keeps the paper's volumetric
    /// hexagon seeding for every field.
    pub layered: bool,
    /// Largest out-of-plane angle (degrees, 0..=60) of any solid element's
    /// orientation for which a field is planned in layers (its orientations
    /// projected onto the layer plane).
    pub max_layer_tilt: Real,
    /// Target layer height (mm) the lattice is fitted around; 0 means the
    /// hexagon's row pitch `d_sep·sin 60°`.
    pub layer_height: Real,
    /// Longest connector that joins two path ends of one layer into one
    /// road, in road widths (`d_sep`); 0 turns linking off (see
    /// [`crate::plan::link`]).
    pub link_reach: Real,
    /// Contour roads (perimeters) per outline of a layered plan, half a road
    /// inside the solid's surface and a road apart (see
    /// [`crate::plan::contour`]); 0 turns them off.
    pub perimeters: u32,
    /// Largest angle (degrees, 0..=90) between a contour road and the
    /// field where it runs: the contour is left out where the outline
    /// crosses the field more steeply (a voxel staircase along a diagonal
    /// member), and the field-aligned roads fill there instead; 90 keeps
    /// the whole outline.
    pub contour_max_angle: Real,
    /// The solid the plan fills: `"voxel"` (the solid elements) or
    /// `"smooth"` (the density's threshold iso-line interpolated between
    /// element centres in the layer plane, see [`crate::solid`]).
    pub solid: SolidModel,
    /// Largest estimated road length (mm) a plan may lay: a field whose
    /// solid volume over one road's cross-section share exceeds it is
    /// refused before planning ([`crate::plan::size`]).
    pub max_road_length: Real,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            d_sep: 0.7,
            d_term: 0.4,
            d_step: 1.0,
            d_lin: 0.2,
            l_min: 1.0,
            solid_threshold: 0.5,
            boundary_inset: DEFAULT_BOUNDARY_INSET,
            seed_clearance: 0.4,
            seed_order: SeedOrder::NewestFirst,
            end_refinements: 3,
            substeps: 4,
            max_path_length: 10_000.0,
            proximity: ProximityKind::Grid,
            layered: true,
            max_layer_tilt: 15.0,
            layer_height: 0.0,
            link_reach: DEFAULT_LINK_REACH,
            perimeters: DEFAULT_PERIMETERS,
            contour_max_angle: DEFAULT_CONTOUR_MAX_ANGLE,
            solid: SolidModel::Voxel,
            max_road_length: DEFAULT_MAX_ROAD_LENGTH,
        }
    }
}

/// Default of [`PlanConfig::boundary_inset`] (mm): with linking, 0.1 mm
/// brings the road outside the solid from 5.6 % to 3.5 % and the
/// over-deposition from +6.7 % to +2.8 % on the MBB case for 1.5 points of
/// coverage (docs/continuity.md).
pub const DEFAULT_BOUNDARY_INSET: Real = 0.1;

/// Default of [`PlanConfig::max_road_length`] (mm): 2 km of road, about
/// 45 s of planning on the 2-core machine of docs/benchmarks.md (the MBB
/// beam lays 37 m, `bench3d` about 300 m).
pub const DEFAULT_MAX_ROAD_LENGTH: Real = 2.0e6;

/// Default of [`PlanConfig::link_reach`] (road widths), chosen from the
/// measurements in docs/continuity.md.
pub const DEFAULT_LINK_REACH: Real = 2.0;

/// Default of [`PlanConfig::perimeters`], chosen from the measurements in
/// docs/continuity.md.
pub const DEFAULT_PERIMETERS: u32 = 1;

/// Default of [`PlanConfig::contour_max_angle`] (degrees), chosen from the
/// measurements in docs/continuity.md.
pub const DEFAULT_CONTOUR_MAX_ANGLE: Real = 20.0;

/// Nozzle bore (mm) Table 1's road suits: the default printer's
/// (`crate::printer::DEFAULT_PRINTER`), 0.7 mm roads on 0.606 mm layers.
pub const TABLE_1_NOZZLE_MM: Real = 0.8;

/// The `[plan]` keys [`PlanConfig::for_nozzle`] scales with the nozzle, in
/// the order it reports them.
pub const NOZZLE_SCALED_KEYS: [&str; 4] = ["d_sep", "d_term", "seed_clearance", "d_lin"];

impl PlanConfig {
    /// Table 1's road scaled to a nozzle of `nozzle_mm`: `d_sep`, `d_term`,
    /// `seed_clearance` and `d_lin` are multiplied by
    /// `nozzle_mm / `[`TABLE_1_NOZZLE_MM`] (rounded to 10⁻⁶ mm, so that
    /// 1.2 mm gives 1.05, not 1.0499999999999998); every other key keeps
    /// its default.
    ///
    /// Why these ratios: Table 1's 0.7 mm road on its 0.8 mm nozzle is a
    /// road `0.875·nozzle` wide on layers `d_sep·sin 60° = 0.758·nozzle`
    /// high, inside the 75–80 % of the bore slicers allow; the spacing
    /// distances keep their ratio to the road. `d_step` (the integration
    /// step follows the field, not the road) and `l_min` keep their
    /// defaults. [`NOZZLE_SCALED_KEYS`] names the scaled keys.
    ///
    /// `for_nozzle(TABLE_1_NOZZLE_MM)` is exactly [`PlanConfig::default`].
    /// A nozzle that is not a positive finite number gives settings
    /// [`PlanParams::new`] refuses.
    ///
    /// ```
    /// use vdpg::params::PlanConfig;
    /// let c = PlanConfig::for_nozzle(0.4);
    /// assert_eq!((c.d_sep, c.d_term, c.seed_clearance, c.d_lin), (0.35, 0.2, 0.2, 0.1));
    /// assert_eq!(PlanConfig::for_nozzle(0.8), PlanConfig::default());
    /// ```
    pub fn for_nozzle(nozzle_mm: Real) -> PlanConfig {
        let ratio = nozzle_mm / TABLE_1_NOZZLE_MM;
        // Rounding to 1e-6 mm keeps printed and serialised values clean;
        // Table 1's values have fewer decimals, so ratio 1 returns them
        // unchanged.
        let scale = |d: Real| (d * ratio * 1e6).round() / 1e6;
        let d = PlanConfig::default();
        PlanConfig {
            d_sep: scale(d.d_sep),
            d_term: scale(d.d_term),
            seed_clearance: scale(d.seed_clearance),
            d_lin: scale(d.d_lin),
            ..d
        }
    }

    /// The value of a key of [`NOZZLE_SCALED_KEYS`] (`None` for any other
    /// name).
    pub fn scaled_value(&self, key: &str) -> Option<Real> {
        match key {
            "d_sep" => Some(self.d_sep),
            "d_term" => Some(self.d_term),
            "seed_clearance" => Some(self.seed_clearance),
            "d_lin" => Some(self.d_lin),
            _ => None,
        }
    }
}

/// Why a parameter set was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    /// A distance is not a positive finite number.
    #[error("{name} must be a positive finite number of mm, got {}", crate::model::Num(*.value))]
    NotPositive {
        /// Parameter name as in the config file.
        name: &'static str,
        /// The value given.
        value: Real,
    },
    /// A distance is negative or not finite.
    #[error("{name} must be a finite number >= 0, got {}", crate::model::Num(*.value))]
    Negative {
        /// Parameter name as in the config file.
        name: &'static str,
        /// The value given.
        value: Real,
    },
    /// Two parameters are inconsistent.
    #[error("{0}")]
    Inconsistent(String),
    /// An integer parameter is outside its range.
    #[error("{name} must be in {min}..={max}, got {value}")]
    OutOfRange {
        /// Parameter name as in the config file.
        name: &'static str,
        /// The value given.
        value: u32,
        /// Smallest accepted.
        min: u32,
        /// Largest accepted.
        max: u32,
    },
}

/// Validated planner parameters. Build with [`PlanParams::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanParams {
    cfg: PlanConfig,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self::new(PlanConfig::default()).expect("defaults are valid")
    }
}

impl PlanParams {
    /// Validates raw settings.
    pub fn new(cfg: PlanConfig) -> Result<Self, ParamError> {
        let positive = |name, value: Real| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ParamError::NotPositive { name, value })
            }
        };
        let non_negative = |name, value: Real| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(ParamError::Negative { name, value })
            }
        };
        positive("d_sep", cfg.d_sep)?;
        positive("d_term", cfg.d_term)?;
        positive("d_step", cfg.d_step)?;
        positive("d_lin", cfg.d_lin)?;
        positive("max_path_length", cfg.max_path_length)?;
        positive("max_road_length", cfg.max_road_length)?;
        non_negative("l_min", cfg.l_min)?;
        non_negative("boundary_inset", cfg.boundary_inset)?;
        non_negative("seed_clearance", cfg.seed_clearance)?;
        if !(cfg.solid_threshold > 0.0 && cfg.solid_threshold <= 1.0) {
            return Err(ParamError::Inconsistent(format!(
                "solid_threshold must be in (0, 1], got {}",
                crate::model::Num(cfg.solid_threshold)
            )));
        }
        if cfg.d_term > cfg.d_sep {
            return Err(ParamError::Inconsistent(format!(
                "d_term ({}) must not exceed d_sep ({}): seeds are placed d_sep from their \
                 path and would be rejected at once",
                cfg.d_term, cfg.d_sep
            )));
        }
        if cfg.seed_clearance < cfg.d_term {
            return Err(ParamError::Inconsistent(format!(
                "seed_clearance ({}) must be at least d_term ({}): a seed closer than d_term \
                 to a path would end its own path at its first step",
                cfg.seed_clearance, cfg.d_term
            )));
        }
        if cfg.seed_clearance > cfg.d_sep {
            return Err(ParamError::Inconsistent(format!(
                "seed_clearance ({}) must not exceed d_sep ({}): every hexagon seed lies d_sep \
                 from its own path",
                cfg.seed_clearance, cfg.d_sep
            )));
        }
        if cfg.d_lin >= cfg.d_sep {
            return Err(ParamError::Inconsistent(format!(
                "d_lin ({}) must be smaller than d_sep ({})",
                cfg.d_lin, cfg.d_sep
            )));
        }
        if cfg.max_path_length < cfg.l_min {
            return Err(ParamError::Inconsistent(format!(
                "max_path_length ({}) is below l_min ({}): no path could be kept",
                cfg.max_path_length, cfg.l_min
            )));
        }
        non_negative("layer_height", cfg.layer_height)?;
        non_negative("link_reach", cfg.link_reach)?;
        if cfg.layer_height > 0.0 && cfg.layer_height < cfg.d_term + GCODE_SPACING_MARGIN {
            return Err(ParamError::Inconsistent(format!(
                "layer_height ({}) must be at least d_term ({}) plus the G-code margin \
                 ({GCODE_SPACING_MARGIN}): roads stacked in adjacent layers would be closer \
                 than d_term",
                cfg.layer_height, cfg.d_term
            )));
        }
        if !(0.0..=90.0).contains(&cfg.contour_max_angle) {
            return Err(ParamError::Inconsistent(format!(
                "contour_max_angle must be in 0..=90 degrees, got {}",
                crate::model::Num(cfg.contour_max_angle)
            )));
        }
        if !(0.0..=60.0).contains(&cfg.max_layer_tilt) {
            return Err(ParamError::Inconsistent(format!(
                "max_layer_tilt must be in 0..=60 degrees, got {}",
                crate::model::Num(cfg.max_layer_tilt)
            )));
        }
        for (name, value, min, max) in [
            ("end_refinements", cfg.end_refinements, 0, 12),
            ("substeps", cfg.substeps, 1, 64),
            ("perimeters", cfg.perimeters, 0, 20),
        ] {
            if !(min..=max).contains(&value) {
                return Err(ParamError::OutOfRange {
                    name,
                    value,
                    min,
                    max,
                });
            }
        }
        Ok(Self { cfg })
    }

    /// The settings these parameters were built from.
    pub fn config(&self) -> &PlanConfig {
        &self.cfg
    }

    /// Seed separation / road width (mm).
    pub fn d_sep(&self) -> Real {
        self.cfg.d_sep
    }
    /// Target layer height (mm) of layered plans: `layer_height` if set,
    /// else the hexagon's row pitch `d_sep·sin 60°`. The plan's own height
    /// is fitted to the part around it ([`crate::plan::layers::LayerLattice`]).
    pub fn layer_height(&self) -> Real {
        if self.cfg.layer_height > 0.0 {
            self.cfg.layer_height
        } else {
            self.cfg.d_sep * (std::f64::consts::PI / 3.0).sin()
        }
    }
    /// Whether nearly planar fields are planned in layers.
    pub fn layered(&self) -> bool {
        self.cfg.layered
    }
    /// Largest orientation tilt (degrees) planned in layers.
    pub fn max_layer_tilt(&self) -> Real {
        self.cfg.max_layer_tilt
    }
    /// Termination distance (mm): the closest two distinct roads may come,
    /// in the plan and in the G-code.
    pub fn d_term(&self) -> Real {
        self.cfg.d_term
    }
    /// The distance the planner keeps between distinct paths (mm):
    /// `d_term` plus [`GCODE_SPACING_MARGIN`], so the spacing stays at or
    /// above `d_term` in the written G-code too.
    pub fn d_term_planned(&self) -> Real {
        self.cfg.d_term + GCODE_SPACING_MARGIN
    }
    /// The seed clearance the planner applies (mm): `seed_clearance` plus
    /// [`GCODE_SPACING_MARGIN`], so a seed is never refused by the first
    /// check of its own path.
    pub fn seed_clearance_planned(&self) -> Real {
        self.cfg.seed_clearance + GCODE_SPACING_MARGIN
    }
    /// Integration step (mm).
    pub fn d_step(&self) -> Real {
        self.cfg.d_step
    }
    /// Maximum chord height (mm).
    pub fn d_lin(&self) -> Real {
        self.cfg.d_lin
    }
    /// Shortest path kept (mm).
    pub fn l_min(&self) -> Real {
        self.cfg.l_min
    }
    /// Solid density threshold.
    pub fn solid_threshold(&self) -> Real {
        self.cfg.solid_threshold
    }
    /// Boundary inset (mm).
    pub fn boundary_inset(&self) -> Real {
        self.cfg.boundary_inset
    }
    /// Contour roads per outline of a layered plan.
    pub fn perimeters(&self) -> u32 {
        self.cfg.perimeters
    }
    /// Largest angle (degrees) between a contour road and the field.
    pub fn contour_max_angle(&self) -> Real {
        self.cfg.contour_max_angle
    }
    /// The solid the plan fills.
    pub fn solid_model(&self) -> SolidModel {
        self.cfg.solid
    }
    /// Largest estimated road length (mm) of a plan.
    pub fn max_road_length(&self) -> Real {
        self.cfg.max_road_length
    }
    /// Seed clearance (mm).
    pub fn seed_clearance(&self) -> Real {
        self.cfg.seed_clearance
    }
    /// Seed processing order.
    pub fn seed_order(&self) -> SeedOrder {
        self.cfg.seed_order
    }
    /// Halvings of a failed final step.
    pub fn end_refinements(&self) -> u32 {
        self.cfg.end_refinements
    }
    /// Samples kept per integration step.
    pub fn substeps(&self) -> u32 {
        self.cfg.substeps
    }
    /// Longest path (mm).
    pub fn max_path_length(&self) -> Real {
        self.cfg.max_path_length
    }
    /// Proximity index of the placement loop.
    pub fn proximity(&self) -> ProximityKind {
        self.cfg.proximity
    }
    /// Longest connector of linking, in road widths (0: no linking).
    pub fn link_reach(&self) -> Real {
        self.cfg.link_reach
    }
    /// Arc length along its own path beyond which a path's earlier part
    /// counts as an obstacle (closed loops): `π·d_term`, half the
    /// circumference of a circle of diameter `2·d_term`. A smooth path cannot
    /// come back within `d_term` of a point that far behind without looping.
    pub fn self_gap(&self) -> Real {
        std::f64::consts::PI * self.d_term_planned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_table_1() {
        let p = PlanParams::default();
        assert_eq!(
            (p.d_sep(), p.d_term(), p.d_step(), p.d_lin(), p.l_min()),
            (0.7, 0.4, 1.0, 0.2, 1.0)
        );
    }

    #[test]
    fn for_nozzle_scales_the_road_and_keeps_the_rest() {
        assert_eq!(
            PlanConfig::for_nozzle(TABLE_1_NOZZLE_MM),
            PlanConfig::default()
        );
        let d = PlanConfig::default();
        for (nozzle, road) in [(0.4, [0.35, 0.2, 0.2, 0.1]), (1.2, [1.05, 0.6, 0.6, 0.3])] {
            let c = PlanConfig::for_nozzle(nozzle);
            assert_eq!(
                [c.d_sep, c.d_term, c.seed_clearance, c.d_lin],
                road,
                "{nozzle}"
            );
            for (key, value) in NOZZLE_SCALED_KEYS.iter().zip(road) {
                assert_eq!(c.scaled_value(key), Some(value));
            }
            // Everything else is Table 1's.
            let rest = PlanConfig {
                d_sep: d.d_sep,
                d_term: d.d_term,
                seed_clearance: d.seed_clearance,
                d_lin: d.d_lin,
                ..c.clone()
            };
            assert_eq!(rest, d);
            let p = PlanParams::new(c).unwrap();
            // Layers 0.758 of the bore, as on Table 1's printer.
            assert!((p.layer_height() / nozzle - 0.7578).abs() < 1e-4);
        }
        assert_eq!(d.scaled_value("d_step"), None);
        assert!(PlanParams::new(PlanConfig::for_nozzle(0.0)).is_err());
        assert!(PlanParams::new(PlanConfig::for_nozzle(Real::NAN)).is_err());
    }

    #[test]
    fn impossible_parameters_are_refused() {
        let bad = |f: fn(&mut PlanConfig)| {
            let mut c = PlanConfig::default();
            f(&mut c);
            PlanParams::new(c).unwrap_err()
        };
        assert!(matches!(
            bad(|c| c.d_sep = -1.0),
            ParamError::NotPositive { name: "d_sep", .. }
        ));
        assert!(matches!(
            bad(|c| c.d_step = Real::NAN),
            ParamError::NotPositive { .. }
        ));
        assert!(matches!(
            bad(|c| c.d_term = 0.9),
            ParamError::Inconsistent(_)
        ));
        assert!(matches!(
            bad(|c| c.substeps = 0),
            ParamError::OutOfRange { .. }
        ));
        assert!(matches!(
            bad(|c| c.boundary_inset = -0.1),
            ParamError::Negative { .. }
        ));
    }
}
