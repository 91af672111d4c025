//! How `vdpg serve` plans a generation: incrementally on top of the
//! previous plan (`vdpg::replan::PlanState`) or afresh, and which wire path
//! ids the result gets (docs/incremental.md, "The daemon").
//!
//! Wire ids: the daemon publishes linked roads (`vdpg::link`); a road's
//! wire id is its [`RoadId`] plus the offset `base` of the `PlanState` it
//! belongs to (a road keeps its id while it is made of the same paths). Every full plan known to be one before
//! planning (first plan, new grid, `--replan full`, final generation) and
//! every plan after a planner failure starts a new `PlanState` (`PathId`s
//! from 0) with `base` moved past every wire id given so far (1 for the
//! first: wire ids start at 1); within one state `RoadId`s only increase,
//! also across the `--full-above` fallback (`PlanState::replace` inside
//! `replan`). So wire ids never repeat in one daemon's life, and ascending
//! wire ids are the plan's order. A new state rather than
//! `PlanState::replace` because `replace` holds the old and the new state
//! at once (a higher peak memory, measured in docs/reliability.md).

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use vdpg::config::{ReplanMode, ReplanSettings};
use vdpg::replan::{
    BlockedEnds, ChangeTolerances, Delta, PlanState, ReplanOptions, ReplanStats, RoadId,
};
use vdpg::{OrientationField, PlanParams, Vec3};
use vdpg_ipc::wire::Point;

/// How a generation is planned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Mode {
    /// Replan only where the field changed (`PlanState::replan`) and send
    /// the delta.
    Incremental,
    /// Plan the whole field afresh (as `vdpg plan` does): every old path
    /// removed, every new one added.
    Full,
}

/// Flags of `vdpg serve` that choose how generations are planned; each
/// overrides its key in the `[replan]` table (config/default.toml).
#[derive(Args, Debug, Clone)]
pub(crate) struct ReplanArgs {
    /// How a generation on the planned grid is planned: `incremental`
    /// replans only the region the change reaches and publishes only the
    /// paths removed and added; `full` plans every generation afresh (every
    /// path removed and added). A first plan, a new grid, a field from a
    /// checkpoint are always planned in full. Default: `[replan] mode`
    /// (incremental).
    #[arg(long, value_enum, value_name = "MODE")]
    replan: Option<Mode>,
    /// Incremental: a solid element counts as changed when its density
    /// changed by more than this (absolute, 0 ..= 1). Default: `[replan]
    /// change_density` (0.05).
    #[arg(long, value_name = "DENSITY", allow_negative_numbers = true)]
    change_density: Option<f64>,
    /// Incremental: a solid element counts as changed when its orientation
    /// line turned by more than this (degrees, 0 ..= 90). Default:
    /// `[replan] change_angle` (1).
    #[arg(long, value_name = "DEGREES", allow_negative_numbers = true)]
    change_angle: Option<f64>,
    /// Incremental: plan in full instead when more than this fraction of
    /// the solid elements changed (0 always, 1 or more never). Default:
    /// `[replan] full_above` (0.3).
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    full_above: Option<f64>,
    /// Incremental: do not also retrace the kept paths that ended near a
    /// removed one (faster, the plan fragments more; docs/incremental.md);
    /// `[replan] blocked_ends = "keep"`.
    #[arg(long)]
    no_retrace_blocked: bool,
    /// How the final generation (the producer's final flag) is planned:
    /// `full` makes the printed part equal `vdpg plan --field` of the final
    /// field bit for bit; `incremental` follows `--replan`. Default:
    /// `[replan] final` (full).
    #[arg(long = "final", value_enum, value_name = "MODE")]
    final_mode: Option<Mode>,
}

impl From<ReplanMode> for Mode {
    fn from(m: ReplanMode) -> Self {
        match m {
            ReplanMode::Incremental => Mode::Incremental,
            ReplanMode::Full => Mode::Full,
        }
    }
}

/// The validated planning policy.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Policy {
    mode: Mode,
    final_mode: Mode,
    tolerances: ChangeTolerances,
    options: ReplanOptions,
}

impl Default for Policy {
    /// The flags' defaults.
    fn default() -> Self {
        Self {
            mode: Mode::Incremental,
            final_mode: Mode::Full,
            tolerances: ChangeTolerances::default(),
            options: ReplanOptions::default(),
        }
    }
}

impl Policy {
    /// Checks the flags over the `[replan]` table.
    pub(crate) fn of(args: &ReplanArgs, table: &ReplanSettings) -> Result<Self> {
        let change_density = args.change_density.unwrap_or(table.change_density);
        let change_angle = args.change_angle.unwrap_or(table.change_angle);
        let full_above = args.full_above.unwrap_or(table.full_above);
        let tolerances = match ChangeTolerances::new(change_density, change_angle) {
            Ok(t) => t,
            Err(e) => {
                bail!("--change-density {change_density} / --change-angle {change_angle}: {e}")
            }
        };
        if full_above.is_nan() || full_above < 0.0 {
            bail!(
                "--full-above {full_above} must be a fraction of at least 0 (0: always plan in full, 1 or more: never)"
            );
        }
        Ok(Self {
            mode: args.replan.unwrap_or(table.mode.into()),
            final_mode: args.final_mode.unwrap_or(table.final_mode.into()),
            tolerances,
            options: ReplanOptions {
                blocked_ends: if args.no_retrace_blocked {
                    BlockedEnds::Keep
                } else {
                    table.blocked_ends
                },
                full_above,
                ..ReplanOptions::default()
            },
        })
    }
}

/// One published path.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PlannedPath {
    pub layer: u32,
    pub points: Vec<Point>,
}

/// Why a generation was planned in full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FullBecause {
    /// No plan yet (or it was dropped after a planner failure).
    First,
    /// The grid differs from the planned one.
    NewGrid,
    /// `--replan full`.
    Asked,
    /// The final generation (`--final full`).
    Final,
    /// More than `--full-above` of the solid elements changed.
    LargeChange,
}

impl FullBecause {
    fn text(self) -> &'static str {
        match self {
            Self::First => "first plan",
            Self::NewGrid => "new grid",
            Self::Asked => "--replan full",
            Self::Final => "final generation",
            Self::LargeChange => "change above --full-above",
        }
    }
}

/// What one plan changed, in wire ids.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Update {
    /// Wire ids removed, ascending.
    pub removed: Vec<u64>,
    /// Wire ids added, ascending (each in [`Planner::path`]).
    pub added: Vec<u64>,
    /// `Some` when planned in full, and why.
    pub full: Option<FullBecause>,
    /// The replan's counters (for a full plan: every element changed).
    pub stats: ReplanStats,
}

/// Why a generation could not be planned; the previous plan stays.
#[derive(Debug, thiserror::Error)]
pub(crate) enum PlanFailure {
    /// The replanner refused the field.
    #[error("replan failed: {0}")]
    Replan(#[from] vdpg::replan::ReplanError),
    /// The planner panicked (a broken invariant); the state is dropped and
    /// the next generation is planned in full.
    #[error("the planner failed ({0}); the next generation is planned in full")]
    Panicked(String),
    /// A newer generation arrived while this one was planned in full
    /// (by the daemon's choice or the replanner's fallback): its plan was
    /// stopped and dropped (the published plan stays).
    #[error("superseded by a newer generation while planning; not planned")]
    Cancelled,
    /// More than 2^64 wire ids.
    #[error("wire path ids exhausted")]
    IdsExhausted,
    /// The plan would exceed `plan.max_road_length`: refused before
    /// planning.
    #[error(transparent)]
    TooLarge(#[from] vdpg::plan::size::PlanTooLarge),
}

/// The daemon's plan: the replanning state and the published paths.
pub(crate) struct Planner {
    policy: Policy,
    params: PlanParams,
    state: Option<PlanState>,
    /// Wire id of `PathId(0)` of the current state.
    base: u64,
    /// Larger than every wire id given so far.
    next_wire: u64,
    /// The published plan, by wire id (ascending = plan order).
    published: BTreeMap<u64, PlannedPath>,
    /// The published plan's layer height (nm; 0: no plan yet, or no layer
    /// lattice), sent in every segment message about it.
    layer_height_nm: u32,
    /// Plans made incrementally / in full so far.
    pub incremental_count: u64,
    pub full_count: u64,
}

impl Planner {
    pub(crate) fn new(policy: Policy, params: PlanParams) -> Self {
        Self {
            policy,
            params,
            state: None,
            base: 1,
            next_wire: 1,
            published: BTreeMap::new(),
            layer_height_nm: 0,
            incremental_count: 0,
            full_count: 0,
        }
    }

    /// Number of published paths.
    pub(crate) fn len(&self) -> usize {
        self.published.len()
    }

    /// The published paths in plan order, with their wire ids.
    pub(crate) fn paths(&self) -> impl Iterator<Item = (u64, &PlannedPath)> {
        self.published.iter().map(|(&id, p)| (id, p))
    }

    /// The published path `id`.
    pub(crate) fn path(&self, id: u64) -> Option<&PlannedPath> {
        self.published.get(&id)
    }

    /// The published plan's layer height in nanometres
    /// (`SegmentHeader::layer_height_nm`): 0 before the first plan.
    pub(crate) fn layer_height_nm(&self) -> u32 {
        self.layer_height_nm
    }

    /// The layer height (nm) of the plan in `self.state`, just planned:
    /// its lattice's, or the hexagon pitch of a volumetric plan (as
    /// `vdpg plan` writes it).
    fn plan_layer_height_nm(&self) -> u32 {
        let h = self
            .state
            .as_ref()
            .and_then(|s| s.layout().lattice().map(|l| l.height));
        vdpg::gcode::emit::layer_height_nm(h.unwrap_or(self.params.layer_height()))
    }

    /// The layer lattice `layer_of` counts on: the local z of the bottom
    /// layer's band and the layer height (mm), of the plan in `state`.
    fn layer_lattice(&self, state: &PlanState) -> (f64, f64) {
        let z0 = state.reference().grid().origin().z;
        match state.layout().lattice() {
            Some(l) => (z0 + l.base, l.height),
            None => (z0, self.params.layer_height()),
        }
    }

    /// Plans `field` (`final_flag`: the producer's last generation) on top
    /// of the current plan. On failure the published plan is unchanged.
    /// A plan in full stops early when `cancel` is set, with
    /// [`PlanFailure::Cancelled`]: one the daemon chose (first, new grid,
    /// final, `--replan full`) leaves the state empty and the next plan
    /// full; the replanner's own fallback to a full plan (a large change,
    /// another layer lattice) leaves the state as it was, so the next
    /// generation is still replanned incrementally. An incremental replan,
    /// which changes the state as it goes, runs to its end.
    pub(crate) fn plan(
        &mut self,
        field: OrientationField,
        final_flag: bool,
        cancel: Option<&std::sync::Arc<std::sync::atomic::AtomicBool>>,
    ) -> Result<Update, PlanFailure> {
        let policy = self.policy;
        // Refused before anything changes: the published plan stays.
        vdpg::plan::size::check(&field, &self.params)?;
        let full = match &self.state {
            None => Some(FullBecause::First),
            Some(s) if s.reference().grid() != field.grid() => Some(FullBecause::NewGrid),
            Some(_) if final_flag && policy.final_mode == Mode::Full => Some(FullBecause::Final),
            Some(_) if policy.mode == Mode::Full => Some(FullBecause::Asked),
            Some(_) => None,
        };
        if full.is_some() {
            // A full plan starts a new state instead of
            // `PlanState::replace`, which holds the old and the new state
            // at once: measured 58.7 MB against 44.4 MB peak RSS of the
            // daemon (docs/reliability.md, "Overload"). The wire ids
            // continue after the old ones all the same.
            self.drop_state();
        }
        let params = &self.params;
        let state = &mut self.state;
        // A panic inside the planner must not end the daemon: the state may
        // be half-updated, so it is dropped (the published plan stays).
        let outcome = catch_unwind(AssertUnwindSafe(|| -> Result<Delta, PlanFailure> {
            match state.as_mut() {
                Some(s) => {
                    let (tol, options) = (&policy.tolerances, &policy.options);
                    match cancel {
                        Some(flag) => s.replan_or_cancel(&field, tol, options, flag),
                        None => s.replan(&field, tol, options),
                    }
                    .map_err(|e| match e {
                        vdpg::replan::ReplanError::Cancelled => PlanFailure::Cancelled,
                        e => PlanFailure::Replan(e),
                    })
                }
                None => {
                    let s = match cancel {
                        Some(flag) => vdpg::plan::cancel::with_token(flag, || {
                            PlanState::new(field, params.clone())
                        })
                        .map_err(|_| PlanFailure::Cancelled)?,
                        None => PlanState::new(field, params.clone()),
                    };
                    let added = s.ids();
                    let roads_added = s.road_ids();
                    *state = Some(s);
                    Ok(Delta {
                        removed: Vec::new(),
                        added,
                        stats: ReplanStats::default(),
                        placement: Default::default(),
                        full: true,
                        roads_removed: Vec::new(),
                        roads_added,
                    })
                }
            }
        }));
        let delta = match outcome {
            Ok(Ok(d)) => d,
            Ok(Err(e)) => {
                // Every same-grid refusal of `replan` (`Field`) comes before
                // it changes the state; `IdsExhausted` may come after.
                if matches!(
                    e,
                    PlanFailure::Replan(vdpg::replan::ReplanError::IdsExhausted)
                ) {
                    self.drop_state();
                }
                return Err(e);
            }
            Err(panic) => {
                self.drop_state();
                let text = panic
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "panic".to_owned());
                return Err(PlanFailure::Panicked(text));
            }
        };
        let full = full.or(delta.full.then_some(FullBecause::LargeChange));
        let Some(state) = self.state.as_ref() else {
            return Err(PlanFailure::Panicked("no plan state".to_owned()));
        };
        let wire = |base: u64, id: RoadId| base.checked_add(id.0).ok_or(PlanFailure::IdsExhausted);
        // A full plan removes every published path (the state's ids are the
        // published ones unless the state was dropped and made anew).
        let removed: Vec<u64> = if full.is_some() {
            self.published.keys().copied().collect()
        } else {
            delta
                .roads_removed
                .iter()
                .map(|&id| wire(self.base, id))
                .collect::<Result<_, _>>()?
        };
        let added: Vec<u64> = delta
            .roads_added
            .iter()
            .map(|&id| wire(self.base, id))
            .collect::<Result<_, _>>()?;
        let points = delta.roads_added.iter().filter_map(|&id| state.road(id));
        let (z0, layer_height) = self.layer_lattice(state);
        self.layer_height_nm = self.plan_layer_height_nm();
        for id in &removed {
            self.published.remove(id);
        }
        for (&id, path) in added.iter().zip(points) {
            self.published.insert(
                id,
                PlannedPath {
                    layer: layer_of(&path, z0, layer_height),
                    points: path
                        .iter()
                        .map(|q| Point {
                            x: q.x,
                            y: q.y,
                            z: q.z,
                        })
                        .collect(),
                },
            );
        }
        if let Some(&last) = added.last() {
            self.next_wire = self.next_wire.max(last.saturating_add(1));
        }
        if full.is_some() {
            self.full_count += 1;
        } else {
            self.incremental_count += 1;
        }
        Ok(Update {
            removed,
            added,
            full,
            stats: delta.stats,
        })
    }

    /// Forgets the plan state (not the published plan): the next plan
    /// starts a new state, its ids after every wire id given.
    fn drop_state(&mut self) {
        self.state = None;
        self.base = self.next_wire;
    }
}

/// The layer of a path: the layer pitch band of its mean height.
fn layer_of(path: &[Vec3], z0: f64, layer_height: f64) -> u32 {
    let mean_z = path.iter().map(|q| q.z).sum::<f64>() / path.len().max(1) as f64;
    ((mean_z - z0) / layer_height)
        .floor()
        .clamp(0.0, u32::MAX as f64) as u32
}

impl Update {
    /// One line for the log: how the plan was made and what it changed.
    pub(crate) fn describe(&self, planner: &Planner) -> String {
        let how = match self.full {
            Some(why) => format!("full plan ({})", why.text()),
            None => format!(
                "incremental replan: {} changed elements, {} dirty",
                self.stats.changed_elements, self.stats.dirty_elements
            ),
        };
        format!(
            "{how}; {} removed, {} added; {} incremental / {} full so far",
            self.removed.len(),
            self.added.len(),
            planner.incremental_count,
            planner.full_count
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        r: ReplanArgs,
    }

    fn policy(args: &[&str]) -> Result<Policy> {
        let cli = Cli::try_parse_from(std::iter::once("t").chain(args.iter().copied()))?;
        Policy::of(&cli.r, &ReplanSettings::default())
    }

    /// A 16 × 12 × 1 solid block along +x, with the elements in `turned`
    /// along +y.
    fn field(turned: &[usize]) -> OrientationField {
        let g = vdpg::Grid::new(16, 12, 1, 1.0, Vec3::ZERO).unwrap();
        let n = g.element_count();
        let o = (0..n)
            .map(|i| {
                if turned.contains(&i) {
                    Vec3::Y
                } else {
                    Vec3::X
                }
            })
            .collect();
        OrientationField::new(g, vec![1.0; n], o, 0.5).unwrap()
    }

    fn world(p: &PlannedPath) -> Vec<Vec3> {
        p.points.iter().map(|q| Vec3::new(q.x, q.y, q.z)).collect()
    }

    #[test]
    fn bad_flags_are_clear_errors() {
        let e = policy(&["--change-density", "2"]).unwrap_err();
        assert!(format!("{e:#}").contains("--change-density 2"), "{e:#}");
        let e = policy(&["--change-angle", "-1"]).unwrap_err();
        assert!(format!("{e:#}").contains("angle_deg"), "{e:#}");
        let e = policy(&["--full-above", "-0.5"]).unwrap_err();
        assert!(format!("{e:#}").contains("--full-above -0.5"), "{e:#}");
        assert!(policy(&["--full-above", "NaN"]).is_err());
        assert!(policy(&["--replan", "partial"]).is_err());
        let p = policy(&[]).unwrap();
        assert_eq!((p.mode, p.final_mode), (Mode::Incremental, Mode::Full));
        assert_eq!(p.options, ReplanOptions::default());
        assert_eq!(p.tolerances, ChangeTolerances::default());
        let d = Policy::default();
        assert_eq!((d.mode, d.final_mode), (p.mode, p.final_mode));
        assert_eq!((d.options, d.tolerances), (p.options, p.tolerances));
        let p = policy(&["--no-retrace-blocked", "--final", "incremental"]).unwrap();
        assert_eq!(p.options.blocked_ends, BlockedEnds::Keep);
        assert_eq!(p.final_mode, Mode::Incremental);
    }

    /// The published plan after each update equals the library's
    /// `PlanState` driven with the same fields (same roads, same order),
    /// the update names exactly the library delta's roads, and wire ids
    /// never repeat — across replans, a forced full plan and a new grid.
    #[test]
    fn a_field_far_beyond_the_road_limit_is_refused_and_the_plan_stays() {
        let params = PlanParams::default();
        let mut planner = Planner::new(policy(&[]).unwrap(), params.clone());
        planner.plan(field(&[]), false, None).unwrap();
        let before: Vec<(u64, Vec<Vec3>)> = planner.paths().map(|(id, p)| (id, world(p))).collect();
        // The same block in elements of 10 m: about 10^12 mm of road.
        let g = vdpg::Grid::new(8, 4, 1, 1e4, Vec3::ZERO).unwrap();
        let huge = OrientationField::new(g, vec![1.0; 32], vec![Vec3::X; 32], 0.5).unwrap();
        let e = planner.plan(huge, false, None).unwrap_err();
        assert!(matches!(e, PlanFailure::TooLarge(_)), "{e}");
        assert!(e.to_string().contains("plan.max_road_length"), "{e}");
        let after: Vec<(u64, Vec<Vec3>)> = planner.paths().map(|(id, p)| (id, world(p))).collect();
        assert_eq!(after, before, "the published plan changed");
    }

    #[test]
    fn the_published_plan_follows_the_library_state() {
        let params = PlanParams::default();
        let pol = policy(&["--full-above", "1"]).unwrap();
        let mut planner = Planner::new(pol, params.clone());
        let fields = [field(&[]), field(&[18]), field(&[18, 150]), field(&[150])];
        let mut oracle = PlanState::new(fields[0].clone(), params.clone());
        let u = planner.plan(fields[0].clone(), false, None).unwrap();
        assert_eq!(u.full, Some(FullBecause::First));
        let mut seen: Vec<u64> = u.added.clone();
        for f in &fields[1..] {
            let d = oracle
                .replan(f, &pol.tolerances, &pol.options)
                .expect("replan");
            let u = planner.plan(f.clone(), false, None).unwrap();
            assert_eq!(u.full, None);
            assert_eq!(
                (u.removed.len(), u.added.len()),
                (d.roads_removed.len(), d.roads_added.len())
            );
            assert!(
                u.removed.len() < oracle.len(),
                "the delta removed the whole plan: {} of {}",
                u.removed.len(),
                oracle.len()
            );
            let got: Vec<Vec<Vec3>> = planner.paths().map(|(_, p)| world(p)).collect();
            assert_eq!(got, oracle.plan().paths);
            seen.extend(&u.added);
        }
        // The final generation: in full, equal to `plan::plan`.
        let last = field(&[3]);
        let before = planner.len();
        let u = planner.plan(last.clone(), true, None).unwrap();
        assert_eq!(u.full, Some(FullBecause::Final));
        assert_eq!((u.removed.len(), u.added.len()), (before, planner.len()));
        let got: Vec<Vec<Vec3>> = planner.paths().map(|(_, p)| world(p)).collect();
        assert_eq!(got, vdpg::plan::plan(&last, &params).paths);
        seen.extend(&u.added);
        // Another grid.
        let g = vdpg::Grid::new(8, 4, 1, 1.0, Vec3::ZERO).unwrap();
        let small = OrientationField::new(g, vec![1.0; 32], vec![Vec3::X; 32], 0.5).unwrap();
        let before = planner.len();
        let u = planner.plan(small, false, None).unwrap();
        assert_eq!(u.full, Some(FullBecause::NewGrid));
        assert_eq!(u.removed.len(), before);
        seen.extend(&u.added);
        let n = seen.len();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), n, "a wire id was given twice");
        assert_eq!((planner.incremental_count, planner.full_count), (3, 3));
    }

    #[test]
    fn full_mode_and_the_large_change_fallback_plan_in_full() {
        let params = PlanParams::default();
        let mut full = Planner::new(policy(&["--replan", "full"]).unwrap(), params.clone());
        full.plan(field(&[]), false, None).unwrap();
        let before = full.len();
        let u = full.plan(field(&[18]), false, None).unwrap();
        assert_eq!(u.full, Some(FullBecause::Asked));
        assert_eq!(u.removed.len(), before);
        let got: Vec<Vec<Vec3>> = full.paths().map(|(_, p)| world(p)).collect();
        assert_eq!(got, vdpg::plan::plan(&field(&[18]), &params).paths);
        // Two elements of 192 are 1.04 %: above --full-above 0.01.
        let mut fallback = Planner::new(policy(&["--full-above", "0.01"]).unwrap(), params);
        fallback.plan(field(&[]), false, None).unwrap();
        let u = fallback.plan(field(&[18, 19]), false, None).unwrap();
        assert_eq!(u.full, Some(FullBecause::LargeChange));
        // An unchanged field: nothing sent but the commit.
        let u = fallback.plan(field(&[18, 19]), false, None).unwrap();
        assert_eq!((u.full, u.removed.len(), u.added.len()), (None, 0, 0));
    }

    /// A newer generation stops the replanner's fallback to a full plan
    /// (a large change) and keeps the state, so the generation after is
    /// still replanned incrementally, to what it would have been without
    /// the cancelled one; a flag set during an incremental replan does not
    /// stop it.
    #[test]
    fn the_large_change_fallback_is_cancelled_and_the_state_kept() {
        use std::sync::atomic::{AtomicBool, Ordering};
        use std::sync::Arc;
        let params = PlanParams::default();
        let policy = policy(&["--full-above", "0.05"]).unwrap();
        let flag = Arc::new(AtomicBool::new(false));
        let mut planner = Planner::new(policy, params.clone());
        planner.plan(field(&[]), false, Some(&flag)).unwrap();
        let published: Vec<(u64, Vec<Vec3>)> =
            planner.paths().map(|(id, p)| (id, world(p))).collect();
        // 24 of 192 elements (12.5 %) turned: above 5 %, planned in full;
        // a newer generation is waiting.
        flag.store(true, Ordering::Release);
        let big: Vec<usize> = (0..24).collect();
        let e = planner.plan(field(&big), false, Some(&flag)).unwrap_err();
        assert!(matches!(e, PlanFailure::Cancelled), "{e}");
        let kept: Vec<(u64, Vec<Vec3>)> = planner.paths().map(|(id, p)| (id, world(p))).collect();
        assert_eq!(kept, published, "the published plan changed");
        // The flag stays set: a small change is replanned incrementally
        // all the same, from the kept state.
        let u = planner.plan(field(&[100]), false, Some(&flag)).unwrap();
        assert_eq!(u.full, None, "the state was not kept");
        let mut without = Planner::new(policy, params);
        without.plan(field(&[]), false, None).unwrap();
        let v = without.plan(field(&[100]), false, None).unwrap();
        assert_eq!((u.removed, u.added), (v.removed, v.added));
        let got: Vec<(u64, Vec<Vec3>)> = planner.paths().map(|(id, p)| (id, world(p))).collect();
        let want: Vec<(u64, Vec<Vec3>)> = without.paths().map(|(id, p)| (id, world(p))).collect();
        assert_eq!(got, want);
        assert_eq!((planner.incremental_count, planner.full_count), (1, 1));
    }
}
