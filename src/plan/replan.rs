//! Incremental replanning: when a new field generation arrives, replan only
//! where the field changed and keep every other path (with its id).
//!
//! [`PlanState`] holds what a daemon holds between generations: the field
//! the current paths were planned on (the *reference* field), its nodal
//! orientations, and the paths with stable [`PathId`]s. [`PlanState::replan`]
//! takes the next generation and returns a [`Delta`] (removed ids, added
//! ids); [`PlanState::plan`] gives the new full plan. `docs/incremental.md`
//! has the rule below at more length, with the figures.
//!
//! # The dirty region
//!
//! 1. **Changed elements** `C` ([`detect_changes`]): a solid/void flip, or a
//!    solid element whose density moved by more than
//!    [`ChangeTolerances::density`] or whose orientation turned by more than
//!    [`ChangeTolerances::angle_deg`] (the angle between lines: `v` and `−v`
//!    are the same orientation). Changes of void elements are ignored: the
//!    planner never reads them (node mapping only averages solid elements).
//! 2. **Dirty nodes**: the 8 nodes of each element of `C` (a node's
//!    orientation depends only on its up to 8 surrounding elements).
//! 3. **Dirty elements** `D`: every element with a dirty node — the 1-ring
//!    (3 × 3 × 3 block) around each changed element, the elements whose
//!    shape-function interpolation uses a dirty node — and, with a
//!    `boundary_inset`, the `⌈inset / e⌉`-ring around each flip (the
//!    admissible region near a point depends on the elements that far).
//! 4. **Cut paths**: the streamline segments of a path that come within
//!    `margin = max(d_step, d_term)` of a dirty element are cut away
//!    (tested on boxes of segment runs, so a superset). When at most
//!    [`ReplanOptions::trim_below`] of the paths are touched, the runs left
//!    are kept as pieces (trimmed back to their old chord vertices) and
//!    extended at their cut ends; otherwise touched paths are removed
//!    whole.
//!
//! **Why that is sufficient.** Everything the placement loop reads from the
//! field for one path — RK stage points `x + h/2·k`, `x + h·k`, end
//! tangents, the Hermite samples and the admissible-region checks, for
//! accepted and refused steps alike — lies within `d_step` of the path's
//! polyline (every stage is at most one step `h ≤ d_step` from the step's
//! start). A kept path, and every segment of a piece, is farther than
//! `d_step` from every dirty element, so each of its field evaluations
//! gives bit for bit the value it gave when it was traced: a kept path is
//! the path the planner would trace again from its seed given the same
//! obstacles, and a piece is an integral curve of the new field. Ends that
//! may have stopped at cut-away geometry are re-opened
//! ([`ReplanOptions::blocked_ends`]). Spacing is exact: pieces keep
//! their old chords, and extensions and new paths are placed with every
//! kept streamline, polyline and chord as obstacles, then linearised
//! against them ([`crate::linearize::linearize_frozen`]), so no two
//! distinct paths of the result come closer than `d_term`, before or
//! after linearisation.
//!
//! **What is not guaranteed.** The result is not the plan a full replan
//! would give: new paths fill the gap in another order than a full run
//! would, and extensions start where their pieces end rather than at
//! `d_sep` from a neighbour; `docs/incremental.md` measures the
//! difference.
//!
//! **Tolerances and drift.** Elements below the tolerances keep their
//! *reference* values (the values the paths were traced with), so changes
//! that stay below the tolerance at every generation cannot add up
//! unnoticed: each generation is compared with the reference, not with the
//! previous generation. The plan is exactly the plan of the reference
//! field, which agrees with the latest field on every element that changed
//! beyond the tolerances. [`ChangeTolerances::exact`] makes it the latest
//! field itself.
//!
//! # Bounded work
//!
//! Change detection and the reference update are `O(elements)`. Node
//! remapping touches the dirty nodes only; seeds come from the gap alone;
//! kept paths are found through a per-element list of the paths near each
//! element, and enter the placement's proximity index only when a query
//! comes near them ([`ReplanStats::obstacle_paths`] counts them). The gap
//! to refill is the dirty elements and the elements the cut-away segments
//! passed through; its solid element centres and the hexagon seeds of kept
//! paths that fall in it are the only seeds.
//!
//! ```
//! use vdpg::replan::{ChangeTolerances, PlanState, ReplanOptions};
//! use vdpg::{cases, PlanParams};
//! let field = cases::mbb(0.5).unwrap();
//! let mut state = PlanState::new(field.clone(), PlanParams::default());
//! let delta = state
//!     .replan(&field.flipped(), &ChangeTolerances::exact(), &ReplanOptions::default())
//!     .unwrap();
//! assert!(delta.removed.is_empty() && delta.added.is_empty());
//! ```

use crate::field::{FieldError, OrientationField};
use crate::interpolate::DirectionField;
use crate::layers::Layout;
use crate::linearize::Frozen;
use crate::nodes::{map_to_nodes, NodeField};
use crate::params::PlanParams;
use crate::place::{place_around, Piece, PlacementStats};
use crate::plan::Plan;
use crate::proximity::{GridIndex, SegmentIndex, SegmentRecord};
use crate::seed::hexagon;
use crate::solid::SolidModel;
use crate::{Grid, Real, Vec3};
use std::cell::RefCell;
use std::collections::HashMap;
use thiserror::Error;

/// Default of [`ChangeTolerances::density`]: a solid element's density
/// only decides which neighbour fixes the sign at its nodes (solid/void
/// flips always count), so small changes rarely alter a node; 0.05 is five
/// times the optimiser's own stopping change (0.01).
pub const DEFAULT_DENSITY_TOLERANCE: Real = 0.05;

/// Default of [`ChangeTolerances::angle_deg`]: 1°, the alignment budget of
/// the parity test (the kept paths follow orientations at most this far
/// from the latest field's).
pub const DEFAULT_ANGLE_TOLERANCE_DEG: Real = 1.0;

/// How much an element must change to count as changed. Build with
/// [`ChangeTolerances::new`]; [`Default`] gives the documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeTolerances {
    density: Real,
    angle_deg: Real,
}

impl Default for ChangeTolerances {
    fn default() -> Self {
        Self {
            density: DEFAULT_DENSITY_TOLERANCE,
            angle_deg: DEFAULT_ANGLE_TOLERANCE_DEG,
        }
    }
}

impl ChangeTolerances {
    /// Tolerances on density (absolute, in `[0, 1]`) and on the angle
    /// between orientation lines (degrees, in `[0, 90]`); a change counts
    /// when it is strictly larger.
    pub fn new(density: Real, angle_deg: Real) -> Result<Self, ReplanError> {
        if !(0.0..=1.0).contains(&density) {
            return Err(ReplanError::BadTolerance {
                name: "density",
                value: density,
                range: "[0, 1]",
            });
        }
        if !(0.0..=90.0).contains(&angle_deg) {
            return Err(ReplanError::BadTolerance {
                name: "angle_deg",
                value: angle_deg,
                range: "[0, 90] degrees",
            });
        }
        Ok(Self { density, angle_deg })
    }

    /// Zero tolerances: any change of a solid element's density or
    /// orientation line counts (a sign flip still does not).
    pub fn exact() -> Self {
        Self {
            density: 0.0,
            angle_deg: 0.0,
        }
    }

    /// Density tolerance.
    pub fn density(&self) -> Real {
        self.density
    }

    /// Angle tolerance, degrees.
    pub fn angle_deg(&self) -> Real {
        self.angle_deg
    }
}

/// Options of [`PlanState::replan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplanOptions {
    /// What happens to kept paths with an end within `d_term + d_step`
    /// of a cut-away segment (they may have ended because of it).
    pub blocked_ends: BlockedEnds,
    /// Plan the whole field afresh ([`PlanState::replace`]) when more than
    /// this fraction of the solid elements changed: a large change costs an
    /// incremental replan more than a full plan (docs/incremental.md,
    /// "Speed"). `1.0` or more never falls back; `0.0` always does.
    pub full_above: Real,
    /// Cut paths (keep their runs as pieces, extend blocked ends) only when
    /// at most this share of the plan's paths comes near the change;
    /// above it every such path is removed whole and blocked paths are
    /// retraced, which keeps a plan that is mostly replanned anyway closer
    /// to a full plan (docs/incremental.md, "The rule", step 5).
    pub trim_below: Real,
}

/// What a replan does with a kept path whose end lies near a cut-away
/// segment ([`ReplanOptions::blocked_ends`]): the path may have stopped
/// there only because of what was cut, and left alone it leaves a gap that
/// a full plan would not (docs/incremental.md, "The rule", step 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlockedEnds {
    /// Leave such paths as they are: fastest, the plan fragments more.
    Keep,
    /// Extend them at the blocked end, keeping their chords (the default:
    /// measured closest to a full replan). Applies when paths are cut
    /// ([`ReplanOptions::trim_below`]); above that share they are
    /// retraced.
    #[default]
    Extend,
    /// Remove them whole and refill around them.
    Retrace,
}

/// Default of [`ReplanOptions::trim_below`].
pub const DEFAULT_TRIM_BELOW: Real = 0.25;

/// Default of [`ReplanOptions::full_above`].
pub const DEFAULT_FULL_ABOVE: Real = 0.3;

impl ReplanOptions {
    /// The defaults without the full-plan fallback: every replan is
    /// incremental, however much changed.
    pub fn always_incremental() -> Self {
        Self {
            full_above: Real::INFINITY,
            ..Self::default()
        }
    }
}

impl Default for ReplanOptions {
    fn default() -> Self {
        Self {
            blocked_ends: BlockedEnds::Extend,
            full_above: DEFAULT_FULL_ABOVE,
            trim_below: DEFAULT_TRIM_BELOW,
        }
    }
}

/// Why a replan was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReplanError {
    /// The new field is on another grid (dimensions, element size or
    /// origin); a replan needs the same grid.
    #[error(
        "the new field's grid ({new_dims:?} elements of {new_size} at {new_origin:?}) differs from \
         the planned one ({old_dims:?} of {old_size} at {old_origin:?}): plan it afresh"
    )]
    GridMismatch {
        /// Planned grid dimensions.
        old_dims: [usize; 3],
        /// Planned element size.
        old_size: Real,
        /// Planned origin.
        old_origin: [Real; 3],
        /// New grid dimensions.
        new_dims: [usize; 3],
        /// New element size.
        new_size: Real,
        /// New origin.
        new_origin: [Real; 3],
    },
    /// A tolerance is out of range.
    #[error("change tolerance {name} must be in {range}, got {value}")]
    BadTolerance {
        /// `"density"` or `"angle_deg"`.
        name: &'static str,
        /// The value given.
        value: Real,
        /// The accepted range.
        range: &'static str,
    },
    /// The updated reference field was refused (cannot happen for valid
    /// inputs; kept rather than panic).
    #[error("updating the reference field failed")]
    Field(#[source] FieldError),
    /// More paths than ids.
    #[error("path ids exhausted")]
    IdsExhausted,
    /// [`PlanState::replan_or_cancel`]'s flag was set while it planned in
    /// full: that plan was dropped and the state is unchanged.
    #[error("cancelled while planning in full; the plan state is unchanged")]
    Cancelled,
}

/// Stable id of a path across replans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PathId(pub u64);

/// Stable id of a linked road ([`crate::link`]) across replans: a road
/// keeps its id while it is made of the same paths, in the same order and
/// directions (and so has the same points); any other road gets a new id,
/// larger than every earlier one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct RoadId(pub u64);

/// Elements of `new` that differ from `old` beyond `tol` (see the
/// [module docs](self)), ascending. Both fields must be on the same grid.
pub fn detect_changes(
    old: &OrientationField,
    new: &OrientationField,
    tol: &ChangeTolerances,
) -> Result<Vec<usize>, ReplanError> {
    check_grid(old.grid(), new.grid())?;
    let all = old.solid_threshold() != new.solid_threshold();
    let cos_tol = tol.angle_deg.to_radians().cos();
    let (od, nd) = (old.densities(), new.densities());
    let (oo, no) = (old.orientations(), new.orientations());
    let smooth = new.solid_model() == SolidModel::Smooth;
    Ok((0..old.grid().element_count())
        .filter(|&i| {
            let (s0, s1) = (old.is_solid(i), new.is_solid(i));
            if all || s0 != s1 {
                return true;
            }
            // The smooth solid moves with a void element's density too.
            if !s0 && !smooth {
                return false;
            }
            if (nd[i] - od[i]).abs() > tol.density {
                return true;
            }
            let (a, b) = (oo[i], no[i]);
            if a == b || a == -b {
                return false;
            }
            if tol.angle_deg == 0.0 {
                return true;
            }
            // Angle between lines: atan2 is accurate near 0° where acos is
            // not; the cosine pre-test skips it for clear cases.
            let c = a.dot(b).abs();
            if c < cos_tol - 1e-9 {
                return true;
            }
            a.cross(b).length().atan2(c).to_degrees() > tol.angle_deg
        })
        .collect())
}

fn check_grid(old: &Grid, new: &Grid) -> Result<(), ReplanError> {
    if old == new {
        return Ok(());
    }
    Err(ReplanError::GridMismatch {
        old_dims: old.dims(),
        old_size: old.element_size(),
        old_origin: old.origin().to_array(),
        new_dims: new.dims(),
        new_size: new.element_size(),
        new_origin: new.origin().to_array(),
    })
}

/// What one replan did; counts describe how local the work was.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplanStats {
    /// Elements changed beyond the tolerances.
    pub changed_elements: usize,
    /// Nodes mapped again.
    pub dirty_nodes: usize,
    /// Elements whose interpolation (or admissibility) changed.
    pub dirty_elements: usize,
    /// Paths cut because they come near a dirty element (their remaining
    /// runs are kept as pieces).
    pub removed_dirty: usize,
    /// Kept paths re-opened because an end was near a cut-away segment
    /// ([`ReplanOptions::blocked_ends`]).
    pub removed_blocked: usize,
    /// Whether paths were cut into pieces ([`ReplanOptions::trim_below`]).
    pub trimmed: bool,
    /// Pieces extended (runs of cut paths, and re-opened paths).
    pub pieces: usize,
    /// Pieces dropped because they stayed shorter than `l_min`.
    pub pieces_dropped: usize,
    /// Elements of the gap (dirty elements and those the cut-away segments
    /// passed through).
    pub gap_elements: usize,
    /// Seeds offered: hexagon seeds around neighbouring kept paths.
    pub path_seeds: usize,
    /// Seeds offered: centres of the gap's solid elements.
    pub centre_seeds: usize,
    /// Kept paths loaded into the placement's proximity index.
    pub obstacle_paths: usize,
    /// Paths added.
    pub added: usize,
}

/// The result of a replan: what changed in the plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Delta {
    /// Ids of the removed paths, ascending.
    pub removed: Vec<PathId>,
    /// Ids of the added paths, ascending (all larger than any earlier id).
    pub added: Vec<PathId>,
    /// Counters of the work done.
    pub stats: ReplanStats,
    /// Counters of the placement run into the gap (or of the full run).
    pub placement: PlacementStats,
    /// Whether the plan was made afresh ([`PlanState::replace`], or the
    /// [`ReplanOptions::full_above`] fallback): every earlier id removed.
    pub full: bool,
    /// Ids of the removed roads, ascending.
    pub roads_removed: Vec<RoadId>,
    /// Ids of the added roads, ascending (all larger than any earlier id).
    pub roads_added: Vec<RoadId>,
}

impl Delta {
    /// Whether the plan is unchanged.
    pub fn is_empty(&self) -> bool {
        self.removed.is_empty()
            && self.added.is_empty()
            && self.roads_removed.is_empty()
            && self.roads_added.is_empty()
    }
}

/// One stored path (local coordinates).
#[derive(Debug, Clone)]
struct Stored {
    id: PathId,
    streamline: Vec<Vec3>,
    linear: Vec<Vec3>,
    /// A contour road ([`crate::plan::contour`]): it follows the solid
    /// only, so a replan that keeps the solid keeps it.
    contour: bool,
    /// Elements within the registration margin of the path.
    elements: Vec<u32>,
}

/// One linked road (local coordinates).
#[derive(Debug, Clone)]
struct LinkedRoad {
    id: RoadId,
    /// Its paths in road order, each reversed or not.
    parts: Vec<(PathId, bool)>,
    points: Vec<Vec3>,
}

/// Spacing (mm) of the points at which [`PlanState`] finds where a
/// generation's contour roads moved.
const MOVED_STEP: Real = 0.05;

/// A planned field and its paths, ready for the next generation.
#[derive(Debug, Clone)]
pub struct PlanState {
    params: PlanParams,
    /// Layered (and the lattice) or volumetric, decided on the first field;
    /// a generation that needs another lattice is planned in full.
    layout: Layout,
    /// The field the paths follow: projected onto the layer plane in a
    /// layered plan.
    reference: OrientationField,
    nodes: NodeField,
    /// Slots of paths; `None` for a free slot.
    slots: Vec<Option<Stored>>,
    free: Vec<u32>,
    /// Per element, the slots of the paths registered there.
    element_paths: Vec<Vec<u32>>,
    next_id: u64,
    /// The paths linked into roads, ascending id.
    roads: Vec<LinkedRoad>,
    next_road: u64,
    link: crate::link::LinkStats,
    margin: Real,
    stats: PlacementStats,
    /// Scratch of [`PlanState::elements_near`]: a stamp per element.
    scratch: RefCell<(Vec<u32>, u32)>,
}

impl PlanState {
    /// Plans `field` in full (the same plan as [`crate::plan::plan`]) and
    /// keeps it for replanning; ids are given in placement order from 0.
    pub fn new(field: OrientationField, params: PlanParams) -> Self {
        Self::fresh(field, params, 0, 0)
    }

    /// Plans `field` in full with path ids from `first_id`, road ids from
    /// `first_road`.
    fn fresh(field: OrientationField, params: PlanParams, first_id: u64, first_road: u64) -> Self {
        let (layout, projected) = crate::layers::layout(&field, &params);
        let field = projected.unwrap_or(field);
        let nodes = map_to_nodes(&field);
        let n = field.grid().element_count();
        let margin = params.d_step().max(params.d_term_planned());
        let mut state = Self {
            params,
            layout,
            reference: field,
            nodes,
            slots: Vec::new(),
            free: Vec::new(),
            element_paths: vec![Vec::new(); n],
            next_id: first_id,
            roads: Vec::new(),
            next_road: first_road,
            link: Default::default(),
            margin,
            stats: PlacementStats::default(),
            scratch: RefCell::new((Vec::new(), 0)),
        };
        let df = DirectionField::with_nodes(&state.reference, state.nodes.clone());
        let lattice = state.layout.lattice();
        let seeds = match lattice {
            Some(l) => l.seeds(&state.reference),
            None => crate::seed::element_centres(&state.reference),
        };
        let pieces = crate::plan::pieces(&df, &state.params, lattice, seeds, &mut |_| {});
        state.stats = pieces.stats;
        // Ids run out only after 2^64 paths; such a path is dropped.
        for (k, (s, l)) in pieces
            .streamlines
            .into_iter()
            .zip(pieces.linear)
            .enumerate()
        {
            let _ = state.store_as(s, l, k < pieces.contours);
        }
        // Road ids run out only after 2^64 roads: the plan keeps its paths
        // unlinked then.
        let _ = state.relink();
        state
    }

    /// Links the paths into roads again (after they changed): a road made
    /// of the same parts keeps its id, every other gets a new one. Returns
    /// the removed and the added road ids, ascending.
    fn relink(&mut self) -> Result<(Vec<RoadId>, Vec<RoadId>), ReplanError> {
        let mut stored: Vec<&Stored> = self.slots.iter().flatten().collect();
        stored.sort_unstable_by_key(|s| (!s.contour, s.id));
        let linear: Vec<&[Vec3]> = stored.iter().map(|s| s.linear.as_slice()).collect();
        let (roads, link) = crate::link::link(
            &linear,
            &self.reference,
            self.layout.lattice(),
            &self.params,
        );
        let mut old: HashMap<Vec<(PathId, bool)>, RoadId> =
            self.roads.drain(..).map(|r| (r.parts, r.id)).collect();
        let mut added = Vec::new();
        let mut next = Vec::with_capacity(roads.len());
        for r in roads {
            let parts: Vec<(PathId, bool)> = r
                .parts
                .iter()
                .map(|p| (stored[p.path].id, p.reversed))
                .collect();
            let id = match old.remove(&parts) {
                Some(id) => id,
                None => {
                    let id = RoadId(self.next_road);
                    self.next_road = self
                        .next_road
                        .checked_add(1)
                        .ok_or(ReplanError::IdsExhausted)?;
                    added.push(id);
                    id
                }
            };
            next.push(LinkedRoad {
                id,
                parts,
                points: r.points,
            });
        }
        next.sort_unstable_by_key(|r| r.id);
        self.roads = next;
        self.link = link;
        let mut removed: Vec<RoadId> = old.into_values().collect();
        removed.sort_unstable();
        added.sort_unstable();
        Ok((removed, added))
    }

    /// Replaces the plan by a full plan of `field`, on any grid (the way to
    /// follow a grid change). Every current id is removed; the new paths
    /// get ids larger than any earlier one, in placement order, so a
    /// consumer's ids stay unique.
    pub fn replace(&mut self, field: OrientationField) -> Delta {
        let fresh = Self::fresh(field, self.params.clone(), self.next_id, self.next_road);
        self.install(fresh)
    }

    /// [`replace`](Self::replace), dropped with the state unchanged when
    /// `cancel` is set before the new plan ends.
    fn replace_or_cancel(
        &mut self,
        field: OrientationField,
        cancel: Option<&std::sync::Arc<std::sync::atomic::AtomicBool>>,
    ) -> Result<Delta, ReplanError> {
        let Some(flag) = cancel else {
            return Ok(self.replace(field));
        };
        let (params, next_id, next_road) = (self.params.clone(), self.next_id, self.next_road);
        let fresh = crate::plan::cancel::with_token(flag, || {
            Self::fresh(field, params, next_id, next_road)
        })
        .map_err(|_| ReplanError::Cancelled)?;
        Ok(self.install(fresh))
    }

    /// Puts `fresh` in place of this state: every old path removed, every
    /// new one added.
    fn install(&mut self, fresh: Self) -> Delta {
        let removed = self.ids();
        let roads_removed = self.road_ids();
        *self = fresh;
        let added = self.ids();
        let roads_added = self.road_ids();
        let n = self.reference.grid().element_count();
        Delta {
            stats: ReplanStats {
                changed_elements: n,
                dirty_elements: n,
                removed_dirty: removed.len(),
                gap_elements: n,
                added: added.len(),
                ..ReplanStats::default()
            },
            removed,
            added,
            placement: self.stats,
            full: true,
            roads_removed,
            roads_added,
        }
    }

    /// The parameters the plan is made with.
    pub fn params(&self) -> &PlanParams {
        &self.params
    }

    /// Layered (with the lattice) or volumetric.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The reference field: the field the current paths follow (see the
    /// [module docs](self), "Tolerances and drift").
    pub fn reference(&self) -> &OrientationField {
        &self.reference
    }

    /// Number of paths.
    pub fn len(&self) -> usize {
        self.slots.len() - self.free.len()
    }

    /// Whether there are no paths.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Ids of all paths, ascending.
    pub fn ids(&self) -> Vec<PathId> {
        let mut ids: Vec<PathId> = self.slots.iter().flatten().map(|s| s.id).collect();
        ids.sort_unstable();
        ids
    }

    /// Ids of all roads, ascending (the order of [`PlanState::plan`]'s
    /// paths).
    pub fn road_ids(&self) -> Vec<RoadId> {
        self.roads.iter().map(|r| r.id).collect()
    }

    /// The points of road `id` (world coordinates), if it is in the plan.
    pub fn road(&self, id: RoadId) -> Option<Vec<Vec3>> {
        let grid = self.reference.grid();
        let k = self.roads.binary_search_by_key(&id, |r| r.id).ok()?;
        Some(
            self.roads[k]
                .points
                .iter()
                .map(|&p| grid.to_world(p))
                .collect(),
        )
    }

    /// The streamline and linearised path of `id` (world coordinates), if
    /// it is in the plan.
    pub fn path(&self, id: PathId) -> Option<(Vec<Vec3>, Vec<Vec3>)> {
        let grid = self.reference.grid();
        let s = self.slots.iter().flatten().find(|s| s.id == id)?;
        let w = |v: &[Vec3]| v.iter().map(|&p| grid.to_world(p)).collect();
        Some((w(&s.streamline), w(&s.linear)))
    }

    /// The full plan, paths in id order, world coordinates; `stats` are the
    /// counters of the latest placement run (the full one, or the last
    /// replan's run into its gap).
    pub fn plan(&self) -> Plan {
        let grid = self.reference.grid();
        let mut stored: Vec<&Stored> = self.slots.iter().flatten().collect();
        stored.sort_unstable_by_key(|s| (!s.contour, s.id));
        let w = |v: &[Vec3]| -> Vec<Vec3> { v.iter().map(|&p| grid.to_world(p)).collect() };
        let index: HashMap<PathId, usize> =
            stored.iter().enumerate().map(|(k, s)| (s.id, k)).collect();
        Plan {
            streamlines: stored.iter().map(|s| w(&s.streamline)).collect(),
            pieces: stored.iter().map(|s| w(&s.linear)).collect(),
            contour_pieces: stored.iter().filter(|s| s.contour).count(),
            paths: self.roads.iter().map(|r| w(&r.points)).collect(),
            parts: self
                .roads
                .iter()
                .map(|r| {
                    r.parts
                        .iter()
                        .map(|&(id, reversed)| crate::link::Part {
                            path: index[&id],
                            reversed,
                        })
                        .collect()
                })
                .collect(),
            link: self.link,
            stats: self.stats,
            layout: self.layout.clone(),
        }
    }

    /// Replans for the next field generation `field` (same grid): detects
    /// the changed elements, removes the paths near them, and plans into
    /// the gap around the kept paths. See the [module docs](self).
    pub fn replan(
        &mut self,
        field: &OrientationField,
        tol: &ChangeTolerances,
        options: &ReplanOptions,
    ) -> Result<Delta, ReplanError> {
        self.replan_with(field, tol, options, None)
    }

    /// [`replan`](Self::replan) that a newer request can stop: when it
    /// falls back to planning in full (another layer lattice, or more than
    /// [`ReplanOptions::full_above`] of the solid changed) and `cancel` is
    /// set before that plan ends, it returns [`ReplanError::Cancelled`]
    /// with the state as it was. The incremental path (bounded by
    /// `full_above`) changes the state as it goes and so runs to its end;
    /// it is never cancelled half-done.
    pub fn replan_or_cancel(
        &mut self,
        field: &OrientationField,
        tol: &ChangeTolerances,
        options: &ReplanOptions,
        cancel: &std::sync::Arc<std::sync::atomic::AtomicBool>,
    ) -> Result<Delta, ReplanError> {
        self.replan_with(field, tol, options, Some(cancel))
    }

    fn replan_with(
        &mut self,
        field: &OrientationField,
        tol: &ChangeTolerances,
        options: &ReplanOptions,
        cancel: Option<&std::sync::Arc<std::sync::atomic::AtomicBool>>,
    ) -> Result<Delta, ReplanError> {
        check_grid(self.reference.grid(), field.grid())?;
        // The generation as the planner follows it: projected when layered.
        // Another lattice (the solid grew or shrank through its height, or
        // it now tilts too much to be layered) moves every road: plan anew.
        let (layout, projected) = crate::layers::layout(field, &self.params);
        if layout.lattice() != self.layout.lattice() {
            return self.replace_or_cancel(field.clone(), cancel);
        }
        let field = projected.as_ref().unwrap_or(field);
        let changed = detect_changes(&self.reference, field, tol)?;
        let mut stats = ReplanStats {
            changed_elements: changed.len(),
            ..ReplanStats::default()
        };
        if changed.is_empty() {
            self.layout = layout;
            return Ok(Delta {
                removed: Vec::new(),
                added: Vec::new(),
                stats,
                placement: PlacementStats::default(),
                full: false,
                roads_removed: Vec::new(),
                roads_added: Vec::new(),
            });
        }
        let solid = self.reference.solid_count().max(field.solid_count()).max(1);
        if changed.len() as Real > options.full_above * solid as Real {
            let mut delta = self.replace_or_cancel(field.clone(), cancel)?;
            delta.stats.changed_elements = changed.len();
            return Ok(delta);
        }
        // From here on the state changes as the replan goes.
        self.layout = layout;
        let grid = *self.reference.grid();
        let n = grid.element_count();
        let mut flips: Vec<usize> = changed
            .iter()
            .copied()
            .filter(|&i| self.reference.is_solid(i) != field.is_solid(i))
            .collect();

        // The reference takes the new values of the changed elements only.
        let mut dens = self.reference.densities().to_vec();
        let mut orients = self.reference.orientations().to_vec();
        for &i in &changed {
            dens[i] = field.densities()[i];
            orients[i] = field.orientations()[i];
        }
        let model = self.params.solid_model();
        let reference = OrientationField::new(grid, dens, orients, field.solid_threshold())
            .map_err(ReplanError::Field)?
            .with_solid_model(model);
        // The smooth solid also moves where no element flips (a density
        // change moves the iso-line up to an element away): every element
        // whose raster changed counts as a flip.
        if model == SolidModel::Smooth {
            flips = (0..n)
                .filter(|&i| self.reference.fill(i) != reference.fill(i))
                .collect();
        }
        self.reference = reference;

        // Dirty nodes, remapped.
        let mut nodes: Vec<usize> = Vec::with_capacity(changed.len() * 8);
        for &i in &changed {
            let [x, y, z] = grid.element_coords(i);
            nodes.extend(grid.element_nodes(x, y, z));
        }
        nodes.sort_unstable();
        nodes.dedup();
        self.nodes.remap(&self.reference, &nodes);
        stats.dirty_nodes = nodes.len();

        // Dirty elements: the 1-ring of the changed ones, and the inset
        // ring of the flips.
        let mut in_gap = vec![false; n];
        let mut gap: Vec<usize> = Vec::new();
        ring(&grid, &changed, 1, &mut in_gap, &mut gap);
        ring(&grid, &flips, 1, &mut in_gap, &mut gap);
        let inset = self.params.boundary_inset();
        if inset > 0.0 && !flips.is_empty() {
            let r = (inset / grid.element_size()).ceil() as usize;
            ring(&grid, &flips, r.max(1), &mut in_gap, &mut gap);
        }
        // The contour roads of the new reference: those that differ from the
        // stored ones replace them, and the elements near either are dirty,
        // so the streamlines placed against the old ones are replanned.
        let (old_contours, new_contours, moved) = self.contour_changes();
        if !moved.is_empty() {
            let points: Vec<[Vec3; 2]> = moved.iter().map(|&q| [q, q]).collect();
            let lines: Vec<&[Vec3]> = points.iter().map(|w| w.as_slice()).collect();
            // Kept paths end up at least this far from where the contours
            // moved (the taint rule below), their chords `d_lin` less; the
            // points are MOVED_STEP apart.
            let reach = self
                .margin
                .max(self.params.d_term_planned() + self.params.d_lin())
                + MOVED_STEP;
            for e in self.elements_near(&lines, reach) {
                let e = e as usize;
                if !in_gap[e] {
                    in_gap[e] = true;
                    gap.push(e);
                }
            }
        }
        stats.dirty_elements = gap.len();

        // Paths near dirty elements lose the segments that come within the
        // margin of one; the runs of segments left are pieces, extended at
        // their cut ends by the placement.
        let dirty = in_gap.clone();
        let mut touched: Vec<u32> = Vec::new();
        let mut seen = vec![false; self.slots.len()];
        for &e in &gap {
            for &s in &self.element_paths[e] {
                if !std::mem::replace(&mut seen[s as usize], true) {
                    touched.push(s);
                }
            }
        }
        touched.sort_unstable_by_key(|&s| self.slots[s as usize].as_ref().map(|p| p.id));
        let trim = touched.len() as Real <= options.trim_below * self.len() as Real;
        stats.trimmed = trim;
        // Cutting keeps every run of a cut path as a piece; otherwise the
        // path goes whole.
        let min_share = if trim { 0.0 } else { Real::INFINITY };
        let extend_blocked = trim && options.blocked_ends == BlockedEnds::Extend;
        let mut removed_slots: Vec<u32> = Vec::new();
        let mut pieces: Vec<Piece> = Vec::new();
        let mut cut_away: Vec<[Vec3; 2]> = Vec::new();
        for &s in &touched {
            let stored = self.slots[s as usize]
                .as_ref()
                .expect("registered slot is set");
            if stored.contour {
                // Replaced above if it changed, kept whole otherwise.
                continue;
            }
            let line = &stored.streamline;
            let mut taint: Vec<bool> = line
                .windows(2)
                .map(|w| self.meets(&dirty, w[0], w[1], self.margin))
                .collect();
            if !taint.contains(&true) {
                // Only its polyline came near: it reads no changed value.
                continue;
            }
            separate_pieces(line, &mut taint, self.params.self_gap());
            removed_slots.push(s);
            let vertices = vertex_indices(line, &stored.linear);
            let arc = |lo: usize, hi: usize| -> Real {
                line[lo..=hi]
                    .windows(2)
                    .map(|w| (w[1] - w[0]).length())
                    .sum()
            };
            let min_run = min_share * arc(0, line.len() - 1);
            let mut k = 0;
            while k < taint.len() {
                let run = taint[k..].iter().take_while(|&&t| t == taint[k]).count();
                let (lo, hi) = (k, k + run);
                k += run;
                // A kept run is trimmed back to the linearised vertices in
                // it, so its chords are kept unchanged.
                let inner = if taint[lo] {
                    None
                } else {
                    vertices.as_ref().and_then(|v| {
                        let a = *v.iter().find(|&&i| i >= lo)?;
                        let b = *v.iter().rev().find(|&&i| i <= hi)?;
                        (a < b && arc(a, b) >= min_run).then_some((a, b))
                    })
                };
                let Some((a, b)) = inner else {
                    cut_away.extend((lo..hi).map(|i| [line[i], line[i + 1]]));
                    continue;
                };
                cut_away.extend((lo..a).chain(b..hi).map(|i| [line[i], line[i + 1]]));
                let v = vertices.as_ref().expect("a run with vertices");
                pieces.push(Piece {
                    points: line[a..=b].to_vec(),
                    chords: v
                        .iter()
                        .filter(|&&i| i >= a && i <= b)
                        .map(|&i| line[i])
                        .collect(),
                    extend_start: a > 0,
                    extend_end: b + 1 < line.len(),
                });
            }
        }
        stats.removed_dirty = removed_slots.len();
        removed_slots.extend(&old_contours);
        let mut is_removed = vec![false; self.slots.len()];
        for &s in &removed_slots {
            is_removed[s as usize] = true;
        }

        // Ends that may have stopped at a cut-away segment are extended too:
        // the free ends of pieces, and those of kept paths (re-opened).
        let reach = self.params.d_term_planned() + self.params.d_step();
        let mut cut_index = GridIndex::new(2.0 * reach);
        for &[a, b] in &cut_away {
            cut_index.insert(SegmentRecord {
                a,
                b,
                path: 0,
                arc_a: 0.0,
                arc_b: 0.0,
            });
        }
        let near_cut = |q: Vec3| cut_index.any_within(q, q, reach, &|_| true);
        if options.blocked_ends != BlockedEnds::Keep && !cut_away.is_empty() {
            if extend_blocked {
                for piece in &mut pieces {
                    piece.extend_start |= near_cut(piece.points[0]);
                    piece.extend_end |= near_cut(piece.points[piece.points.len() - 1]);
                }
            }
            let cut_lines: Vec<&[Vec3]> = cut_away.iter().map(|w| w.as_slice()).collect();
            let mut candidates: Vec<u32> = self
                .elements_near(&cut_lines, reach)
                .into_iter()
                .flat_map(|e| self.element_paths[e as usize].iter().copied())
                .filter(|&c| !is_removed[c as usize])
                .filter(|&c| !self.slots[c as usize].as_ref().is_some_and(|s| s.contour))
                .collect();
            candidates.sort_unstable();
            candidates.dedup();
            candidates.sort_unstable_by_key(|&c| self.slots[c as usize].as_ref().map(|p| p.id));
            let mut retraced: Vec<[Vec3; 2]> = Vec::new();
            for c in candidates {
                let stored = self.slots[c as usize]
                    .as_ref()
                    .expect("registered slot is set");
                let line = &stored.streamline;
                let (start, end) = (near_cut(line[0]), near_cut(line[line.len() - 1]));
                if (start || end) && !extend_blocked {
                    retraced.extend(line.windows(2).map(|w| [w[0], w[1]]));
                    removed_slots.push(c);
                    stats.removed_blocked += 1;
                } else if start || end {
                    pieces.push(Piece {
                        points: line.clone(),
                        chords: stored.linear.clone(),
                        extend_start: start,
                        extend_end: end,
                    });
                    removed_slots.push(c);
                    stats.removed_blocked += 1;
                }
            }
            cut_away.extend(retraced);
        }
        pieces.retain(|p| p.points.len() >= 2);
        stats.pieces = pieces.len();

        // The gap: dirty elements and the elements the cut-away segments
        // passed through.
        let mut removed_ids = self.unstore_all(&removed_slots);
        removed_ids.sort_unstable();
        // The new contours are obstacles of the placement below.
        let mut added = Vec::with_capacity(new_contours.len());
        for c in new_contours {
            added.push(self.store_as(c.clone(), c, true)?);
        }
        let cut_lines: Vec<&[Vec3]> = cut_away.iter().map(|w| w.as_slice()).collect();
        for e in self.elements_near(&cut_lines, 0.0) {
            let e = e as usize;
            if !in_gap[e] {
                in_gap[e] = true;
                gap.push(e);
            }
        }
        stats.gap_elements = gap.len();

        // Seeds: hexagons around the kept neighbours and the pieces, then
        // element centres.
        let mut path_seeds = self.neighbour_seeds(&gap, &in_gap);
        for piece in pieces.iter().rev() {
            let seeds = self.hexagon_seeds_in(&piece.points, &in_gap);
            if !seeds.is_empty() {
                path_seeds.push(seeds);
            }
        }
        stats.path_seeds = path_seeds.iter().map(Vec::len).sum();
        gap.sort_unstable();
        let centres: Vec<Vec3> = match self.layout.lattice() {
            Some(l) => gap
                .iter()
                .flat_map(|&e| l.element_seeds(&self.reference, e))
                .collect(),
            None => gap
                .iter()
                .filter(|&&e| self.reference.is_solid(e))
                .map(|&e| grid.element_center_local(grid.element_coords(e)))
                .collect(),
        };
        stats.centre_seeds = centres.len();

        // Extend the pieces and place into the gap, with the kept paths as
        // obstacles; pieces that stay shorter than l_min are dropped.
        let nodes_now = std::mem::take(&mut self.nodes);
        let df = DirectionField::with_nodes(&self.reference, nodes_now);
        let obstacles = LazyObstacles::new(self, crate::place::grid_cell(&self.params));
        let n_pieces = pieces.len();
        let kept_parts: Vec<(usize, Vec<Vec3>)> = pieces
            .iter()
            .map(|p| (p.points.len(), p.chords.clone()))
            .collect();
        let lattice = self.layout.lattice().copied();
        let (lines, placement, obstacles, heads) = place_around(
            &df,
            &self.params,
            lattice.as_ref(),
            obstacles,
            pieces,
            path_seeds,
            centres,
            &mut |_| {},
        );
        stats.obstacle_paths = obstacles.loaded_count();
        drop(obstacles);
        self.nodes = df.into_nodes();
        let l_min = self.params.l_min();
        let mut local: Vec<Vec<Vec3>> = Vec::with_capacity(lines.len());
        let mut frozen: Vec<Option<Frozen>> = Vec::with_capacity(n_pieces);
        for (i, line) in lines.into_iter().enumerate() {
            if let Some((n, chords)) = kept_parts.get(i) {
                if line.length < l_min || line.points.len() < 2 {
                    stats.pieces_dropped += 1;
                    continue;
                }
                frozen.push(Some(Frozen {
                    start: heads[i],
                    end: heads[i] + n - 1,
                    chords: chords.clone(),
                }));
            }
            local.push(line.points);
        }

        // Linearise the new parts against the kept polylines near them;
        // the pieces keep their chords.
        // 1e-6 beyond the linearisation's own reach (clearance + d_lin + 1e-9).
        let reach = self.params.d_term_planned() + self.params.d_lin() + 1e-6;
        let fixed_slots = self.kept_near(&local, reach);
        let fixed: Vec<&[Vec3]> = fixed_slots
            .iter()
            .filter_map(|&s| self.slots[s as usize].as_ref())
            .map(|s| s.linear.as_slice())
            .collect();
        let linear = crate::linearize::linearize_in(
            &fixed,
            &local,
            &frozen,
            self.params.d_lin(),
            self.params.d_term_planned(),
            self.layout.lattice(),
        );
        for (s, l) in local.into_iter().zip(linear) {
            added.push(self.store(s, l)?);
        }
        stats.added = added.len();
        self.stats = placement;
        let (roads_removed, roads_added) = self.relink()?;
        Ok(Delta {
            removed: removed_ids,
            added,
            stats,
            placement,
            full: false,
            roads_removed,
            roads_added,
        })
    }

    /// The stored contour roads that the current reference no longer has
    /// (their slots, ascending), the reference's contour roads not stored
    /// yet (in [`crate::plan::contour::contours`]' order), and points where
    /// the one lies off the other, [`MOVED_STEP`] apart (a road that changed
    /// in one place is replaced whole, but only where it moved are the
    /// roads beside it placed against another contour).
    fn contour_changes(&self) -> (Vec<u32>, Vec<Vec<Vec3>>, Vec<Vec3>) {
        let Some(lattice) = self.layout.lattice() else {
            return (Vec::new(), Vec::new(), Vec::new());
        };
        let df = DirectionField::with_nodes(&self.reference, self.nodes.clone());
        let fresh = crate::plan::contour::contours(&df, lattice, &self.params);
        // Exact comparison: the same contour has the same bits.
        let key = |l: &[Vec3]| -> Vec<[u64; 3]> {
            l.iter()
                .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
                .collect()
        };
        let mut stored: HashMap<Vec<[u64; 3]>, u32> = HashMap::new();
        for (slot, s) in self.slots.iter().enumerate() {
            if let Some(s) = s.as_ref().filter(|s| s.contour) {
                stored.insert(key(&s.linear), slot as u32);
            }
        }
        let mut new = Vec::new();
        for c in fresh {
            if stored.remove(&key(&c)).is_none() {
                new.push(c);
            }
        }
        let mut old: Vec<u32> = stored.into_values().collect();
        old.sort_unstable();
        // Where the two differ: points every MOVED_STEP along each side's
        // roads farther than 1e-9 mm from the other side's.
        let old_lines: Vec<&[Vec3]> = old
            .iter()
            .filter_map(|&slot| self.slots[slot as usize].as_ref())
            .map(|s| s.linear.as_slice())
            .collect();
        let new_lines: Vec<&[Vec3]> = new.iter().map(Vec::as_slice).collect();
        let mut moved = Vec::new();
        for (from, to) in [(&old_lines, &new_lines), (&new_lines, &old_lines)] {
            let mut index = GridIndex::new(1.0);
            for l in to.iter() {
                for w in l.windows(2) {
                    index.insert(SegmentRecord {
                        a: w[0],
                        b: w[1],
                        path: 0,
                        arc_a: 0.0,
                        arc_b: 0.0,
                    });
                }
            }
            for l in from.iter() {
                for w in l.windows(2) {
                    let n = ((w[1] - w[0]).length() / MOVED_STEP).ceil().max(1.0) as usize;
                    for k in 0..=n {
                        let q = w[0].lerp(w[1], k as Real / n as Real);
                        if !index.any_within(q, q, 1e-9, &|_| true) {
                            moved.push(q);
                        }
                    }
                }
            }
        }
        (old, new, moved)
    }

    fn store(&mut self, streamline: Vec<Vec3>, linear: Vec<Vec3>) -> Result<PathId, ReplanError> {
        self.store_as(streamline, linear, false)
    }

    fn store_as(
        &mut self,
        streamline: Vec<Vec3>,
        linear: Vec<Vec3>,
        contour: bool,
    ) -> Result<PathId, ReplanError> {
        let id = PathId(self.next_id);
        self.next_id = self
            .next_id
            .checked_add(1)
            .ok_or(ReplanError::IdsExhausted)?;
        let slot = match self.free.pop() {
            Some(s) => s,
            None => {
                self.slots.push(None);
                u32::try_from(self.slots.len() - 1).map_err(|_| ReplanError::IdsExhausted)?
            }
        };
        let elements = self.elements_near(&[&streamline, &linear], self.margin);
        for &e in &elements {
            self.element_paths[e as usize].push(slot);
        }
        self.slots[slot as usize] = Some(Stored {
            id,
            streamline,
            linear,
            contour,
            elements,
        });
        Ok(id)
    }

    /// Removes the paths in `slots` (distinct, set) and returns their ids.
    /// Each element list they were registered in is filtered once, however
    /// many of them it held (neighbouring paths share most elements).
    fn unstore_all(&mut self, slots: &[u32]) -> Vec<PathId> {
        let mut gone = vec![false; self.slots.len()];
        let mut touched = vec![false; self.element_paths.len()];
        let mut elements: Vec<u32> = Vec::new();
        let mut ids = Vec::with_capacity(slots.len());
        for &slot in slots {
            let stored = self.slots[slot as usize]
                .take()
                .expect("a removed slot holds a path");
            gone[slot as usize] = true;
            for e in stored.elements {
                if !std::mem::replace(&mut touched[e as usize], true) {
                    elements.push(e);
                }
            }
            ids.push(stored.id);
            self.free.push(slot);
        }
        for e in elements {
            self.element_paths[e as usize].retain(|&s| !gone[s as usize]);
        }
        ids
    }

    /// Distinct elements whose cube meets the bounding box, grown by
    /// `margin`, of a segment of one of `polylines` (in no particular
    /// order). Consecutive segments are taken together while their box
    /// stays within one element size: the box of a run holds each of its
    /// segments' boxes, so the set is a superset of the per-segment one,
    /// by at most a ring of elements, at a fraction of the visits.
    fn elements_near(&self, polylines: &[&[Vec3]], margin: Real) -> Vec<u32> {
        let grid = self.reference.grid();
        let extent = grid.element_size();
        let mut scratch = self.scratch.borrow_mut();
        let (stamps, stamp) = &mut *scratch;
        if stamps.len() != grid.element_count() {
            *stamps = vec![0; grid.element_count()];
        }
        *stamp = stamp.wrapping_add(1);
        if *stamp == 0 {
            stamps.fill(0);
            *stamp = 1;
        }
        let mut out: Vec<u32> = Vec::new();
        let mut visit = |lo: Vec3, hi: Vec3| {
            if let Some(r) = grid.elements_overlapping(lo - margin, hi + margin) {
                for z in r[2].0..=r[2].1 {
                    for y in r[1].0..=r[1].1 {
                        for x in r[0].0..=r[0].1 {
                            let e = grid.element_index(x, y, z);
                            if stamps[e] != *stamp {
                                stamps[e] = *stamp;
                                out.push(e as u32);
                            }
                        }
                    }
                }
            }
        };
        for line in polylines {
            if line.len() == 1 {
                visit(line[0], line[0]);
                continue;
            }
            let mut i = 0;
            while i + 1 < line.len() {
                let (a, b) = (line[i], line[i + 1]);
                let len = (b - a).length();
                if len > extent {
                    // A long chord: its box would hold far more elements
                    // than it passes; cover it piece by piece instead.
                    let pieces = ((len / extent).ceil() as usize).clamp(1, 1 << 20);
                    for k in 0..pieces {
                        let p = a.lerp(b, k as Real / pieces as Real);
                        let q = a.lerp(b, (k + 1) as Real / pieces as Real);
                        visit(p.min(q), p.max(q));
                    }
                    i += 1;
                    continue;
                }
                let (mut lo, mut hi) = (a.min(b), a.max(b));
                let mut j = i + 1;
                while j + 1 < line.len() {
                    let (l, h) = (lo.min(line[j + 1]), hi.max(line[j + 1]));
                    if (h - l).max_element() > extent {
                        break;
                    }
                    (lo, hi) = (l, h);
                    j += 1;
                }
                visit(lo, hi);
                i = j;
            }
        }
        out
    }

    /// Kept slots registered at an element within `reach` of a segment of
    /// `lines`, ascending by id.
    fn kept_near(&self, lines: &[Vec<Vec3>], reach: Real) -> Vec<u32> {
        let refs: Vec<&[Vec3]> = lines.iter().map(Vec::as_slice).collect();
        let mut slots: Vec<u32> = self
            .elements_near(&refs, reach)
            .into_iter()
            .flat_map(|e| self.element_paths[e as usize].iter().copied())
            .collect();
        slots.sort_unstable();
        slots.dedup();
        slots.sort_by_key(|&s| self.slots[s as usize].as_ref().map(|p| p.id));
        slots
    }

    /// Whether the box of segment `a`–`b`, grown by `margin`, meets an
    /// element of `mask`.
    fn meets(&self, mask: &[bool], a: Vec3, b: Vec3, margin: Real) -> bool {
        let grid = self.reference.grid();
        let Some(r) = grid.elements_overlapping(a.min(b) - margin, a.max(b) + margin) else {
            return false;
        };
        for z in r[2].0..=r[2].1 {
            for y in r[1].0..=r[1].1 {
                for x in r[0].0..=r[0].1 {
                    if mask[grid.element_index(x, y, z)] {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// Hexagon seeds (one list per kept path registered in the gap, in id
    /// order) that fall in the gap, at the integration points of those
    /// paths.
    fn neighbour_seeds(&self, gap: &[usize], in_gap: &[bool]) -> Vec<Vec<Vec3>> {
        let mut slots: Vec<u32> = gap
            .iter()
            .flat_map(|&e| self.element_paths[e].iter().copied())
            .collect();
        slots.sort_unstable();
        slots.dedup();
        slots.sort_by_key(|&s| self.slots[s as usize].as_ref().map(|p| p.id));
        let mut lists = Vec::new();
        for &s in &slots {
            let p = &self.slots[s as usize]
                .as_ref()
                .expect("kept slot is set")
                .streamline;
            let seeds = self.hexagon_seeds_in(p, in_gap);
            if !seeds.is_empty() {
                lists.push(seeds);
            }
        }
        // The stack of NewestFirst pops the last list first: the lowest id.
        lists.reverse();
        lists
    }

    /// The hexagon seeds around every `substeps`-th point of `p` (its
    /// integration points) that fall in an element of `in_gap`.
    fn hexagon_seeds_in(&self, p: &[Vec3], in_gap: &[bool]) -> Vec<Vec3> {
        let grid = self.reference.grid();
        let step = self.params.substeps() as usize;
        let d_sep = self.params.d_sep();
        let mut seeds = Vec::new();
        let mut i = 0;
        while i < p.len() {
            let (a, b) = (p[i.saturating_sub(1)], p[(i + 1).min(p.len() - 1)]);
            let t = (b - a).normalize_or_zero();
            if t != Vec3::ZERO {
                let mut hex = Vec::with_capacity(6);
                match self.layout.lattice() {
                    Some(l) => l.hexagon(p[i], t, d_sep, &mut hex),
                    None => hex.extend(hexagon(p[i], t, d_sep)),
                }
                for q in hex {
                    let in_it = grid
                        .locate_local(q)
                        .is_some_and(|(c, _)| in_gap[grid.element_index(c[0], c[1], c[2])]);
                    if in_it {
                        seeds.push(q);
                    }
                }
            }
            i += step.max(1);
        }
        seeds
    }
}

/// Grows every cut inside `line` (a run of `taint`ed segments with
/// untainted ones on both sides) until it is longer than `self_gap` along
/// the line. The runs left on either side become distinct paths; parts of
/// one path farther apart along it than `self_gap` keep `d_term` from each
/// other (the near-self rule of the placement and the linearisation), but
/// nearer parts need not — a hairpin's two legs — and would end closer
/// than `d_term` as two paths.
fn separate_pieces(line: &[Vec3], taint: &mut [bool], self_gap: Real) {
    let seg: Vec<Real> = line.windows(2).map(|w| (w[1] - w[0]).length()).collect();
    let n = taint.len();
    let mut k = 0;
    while k < n {
        if !taint[k] {
            k += 1;
            continue;
        }
        let (mut lo, mut hi) = (k, k);
        while hi < n && taint[hi] {
            hi += 1;
        }
        if lo == 0 || hi == n {
            k = hi;
            continue;
        }
        let mut len: Real = seg[lo..hi].iter().sum();
        while len <= self_gap && (lo > 0 || hi < n) {
            if hi < n {
                len += seg[hi];
                taint[hi] = true;
                hi += 1;
            }
            if len <= self_gap && lo > 0 {
                lo -= 1;
                len += seg[lo];
                taint[lo] = true;
            }
        }
        k = hi;
    }
}

/// Index in `line` of each vertex of its linearisation `linear` (the
/// linearisation keeps a subsequence of the points); `None` if `linear`
/// is not one.
fn vertex_indices(line: &[Vec3], linear: &[Vec3]) -> Option<Vec<usize>> {
    let mut out = Vec::with_capacity(linear.len());
    let mut j = 0;
    for v in linear {
        while j < line.len() && line[j] != *v {
            j += 1;
        }
        if j == line.len() {
            return None;
        }
        out.push(j);
        j += 1;
    }
    Some(out)
}

/// Adds to `out` (and marks in `mask`) every element within `r` elements
/// (Chebyshev distance) of one of `centre`.
fn ring(grid: &Grid, centre: &[usize], r: usize, mask: &mut [bool], out: &mut Vec<usize>) {
    let [nx, ny, nz] = grid.dims();
    for &c in centre {
        let [x, y, z] = grid.element_coords(c);
        for ez in z.saturating_sub(r)..=(z + r).min(nz - 1) {
            for ey in y.saturating_sub(r)..=(y + r).min(ny - 1) {
                for ex in x.saturating_sub(r)..=(x + r).min(nx - 1) {
                    let e = grid.element_index(ex, ey, ez);
                    if !mask[e] {
                        mask[e] = true;
                        out.push(e);
                    }
                }
            }
        }
    }
}

/// The placement's obstacle index during a replan: kept paths enter it
/// (streamline and linearised polyline) the first time a query comes
/// within its radius of an element they are registered at. Every kept
/// segment within `r` of a query passes through an element the query's box
/// grown by `r` meets, and every path is registered at every element its
/// segments meet, so the lazy index answers exactly as one holding every
/// kept path.
struct LazyObstacles<'s> {
    state: &'s PlanState,
    inner: RefCell<GridIndex>,
    loaded_elements: RefCell<Vec<bool>>,
    loaded_slots: RefCell<Vec<bool>>,
    loaded: RefCell<usize>,
}

impl<'s> LazyObstacles<'s> {
    fn new(state: &'s PlanState, cell: Real) -> Self {
        Self {
            state,
            inner: RefCell::new(GridIndex::with_layers(
                cell,
                state.layout.lattice(),
                Vec3::ZERO,
                state.reference.grid().extent(),
            )),
            loaded_elements: RefCell::new(vec![false; state.element_paths.len()]),
            loaded_slots: RefCell::new(vec![false; state.slots.len()]),
            loaded: RefCell::new(0),
        }
    }

    fn loaded_count(&self) -> usize {
        *self.loaded.borrow()
    }

    fn load(&self, a: Vec3, b: Vec3, radius: Real) {
        let grid = self.state.reference.grid();
        let Some(r) = grid.elements_overlapping(a.min(b) - radius, a.max(b) + radius) else {
            return;
        };
        let mut elements = self.loaded_elements.borrow_mut();
        for z in r[2].0..=r[2].1 {
            for y in r[1].0..=r[1].1 {
                for x in r[0].0..=r[0].1 {
                    let e = grid.element_index(x, y, z);
                    if elements[e] {
                        continue;
                    }
                    elements[e] = true;
                    for &s in &self.state.element_paths[e] {
                        let mut slots = self.loaded_slots.borrow_mut();
                        if slots[s as usize] {
                            continue;
                        }
                        slots[s as usize] = true;
                        *self.loaded.borrow_mut() += 1;
                        let p = self.state.slots[s as usize]
                            .as_ref()
                            .expect("registered slot is set");
                        let mut inner = self.inner.borrow_mut();
                        for line in [&p.streamline, &p.linear] {
                            for w in line.windows(2) {
                                inner.insert(SegmentRecord {
                                    a: w[0],
                                    b: w[1],
                                    path: u32::MAX,
                                    arc_a: 0.0,
                                    arc_b: 0.0,
                                });
                            }
                        }
                    }
                }
            }
        }
    }
}

impl SegmentIndex for LazyObstacles<'_> {
    fn insert(&mut self, seg: SegmentRecord) {
        self.inner.get_mut().insert(seg);
    }

    fn any_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
    ) -> bool {
        self.load(a, b, radius);
        self.inner.borrow().any_within(a, b, radius, keep)
    }

    fn all_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
        out: &mut Vec<(SegmentRecord, Real)>,
    ) {
        self.load(a, b, radius);
        self.inner.borrow().all_within(a, b, radius, keep, out);
    }

    fn near_box(
        &self,
        lo: Vec3,
        hi: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
        out: &mut Vec<SegmentRecord>,
    ) {
        // Load what lies around the ball holding the box, then gather.
        let (centre, reach) = crate::proximity::ball_around(lo, hi, radius);
        self.load(centre, centre, reach);
        self.inner.borrow().near_box(lo, hi, radius, keep, out);
    }

    fn len(&self) -> usize {
        self.inner.borrow().len()
    }

    fn clear(&mut self) {
        self.inner.get_mut().clear();
        self.loaded_elements.get_mut().fill(false);
        self.loaded_slots.get_mut().fill(false);
    }
}

#[cfg(test)]
mod tests;
