//! The planner: the whole VDPG pipeline on one field ([`plan()`],
//! [`plan_with`]) and its steps, in order — [`nodes`], [`interpolate`],
//! [`integrate`], [`seed`], [`place`](mod@place) (with the [`proximity`] index of
//! placed paths), [`linearize`] — plus [`replan`], which replans only where
//! a new field generation changed. Coordinates in and out of [`plan()`]
//! are world coordinates.

pub mod cancel;
pub mod contour;
pub mod curved;
pub mod integrate;
pub mod interpolate;
pub mod layers;
pub mod linearize;
pub mod link;
pub mod nodes;
pub mod place;
pub mod proximity;
pub mod replan;
pub mod seed;
pub mod size;

use crate::field::OrientationField;
use crate::interpolate::DirectionField;
use crate::layers::Layout;
use crate::params::PlanParams;
use crate::place::{place_among, PlacementStats, Progress};
use crate::{DepositionPath, Vec3};

/// The result of planning one field.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Traced streamlines before linearisation (world coordinates).
    pub streamlines: Vec<Vec<Vec3>>,
    /// Linearised streamlines, one per streamline, in the same order.
    pub pieces: Vec<DepositionPath>,
    /// How many of the first `streamlines` and `pieces` are contour roads
    /// ([`contour`]) rather than traced streamlines (for which the two are
    /// the same polyline).
    pub contour_pieces: usize,
    /// The roads printed: the pieces joined end to end by [`link`]'s
    /// connectors (a piece no connector joins is a road of its own).
    pub paths: Vec<DepositionPath>,
    /// Per road, the pieces it is made of, in road order.
    pub parts: Vec<Vec<link::Part>>,
    /// What linking did.
    pub link: link::LinkStats,
    /// Counters of the placement run.
    pub stats: PlacementStats,
    /// Layered (with its lattice, local z) or volumetric, and the field's
    /// tilt ([`layers`]).
    pub layout: Layout,
}

impl Plan {
    /// Total number of points over all linearised paths.
    pub fn path_points(&self) -> usize {
        self.paths.iter().map(Vec::len).sum()
    }

    /// The layer height the plan is printed with (mm): its lattice's, or
    /// for a volumetric plan the hexagon's row pitch
    /// ([`PlanParams::layer_height`]).
    pub fn layer_height(&self, params: &PlanParams) -> crate::Real {
        match &self.layout {
            Layout::Layered { lattice, .. } | Layout::Curved { lattice, .. } => lattice.height,
            Layout::Volumetric { .. } => params.layer_height(),
        }
    }
}

/// Plans `field` with the element-centre seeds of the paper.
pub fn plan(field: &OrientationField, params: &PlanParams) -> Plan {
    plan_with(field, params, None, &mut |_| {})
}

/// Plans `field`; `seeds` (world coordinates) replaces the element-centre
/// seeds when given, and `progress` hears after every traced seed.
pub fn plan_with(
    field: &OrientationField,
    params: &PlanParams,
    seeds: Option<&[Vec3]>,
    progress: &mut dyn FnMut(Progress),
) -> Plan {
    let grid = *field.grid();
    let (layout, projected) = crate::layers::layout(field, params);
    let field = projected.as_ref().unwrap_or(field);
    let lattice = layout.lattice();
    let df = DirectionField::new(field);
    let initial = match (seeds, lattice) {
        // Given seeds go onto the nearest layer of a layered plan.
        (Some(s), Some(l)) => s
            .iter()
            .map(|&p| {
                let q = grid.to_local(p);
                Vec3::new(q.x, q.y, l.level(l.index(q.z)))
            })
            .collect(),
        (Some(s), None) => s.iter().map(|&p| grid.to_local(p)).collect(),
        (None, Some(l)) => l.seeds(field),
        (None, None) => crate::seed::element_centres(field),
    };
    let pieces = pieces(&df, params, lattice, initial, progress);
    let contour_pieces = pieces.contours;
    let stats = pieces.stats;
    let (local, linear) = (pieces.streamlines, pieces.linear);
    let (roads, link) = link::link(&linear, field, lattice, params);
    let world = |v: Vec<Vec<Vec3>>| -> Vec<Vec<Vec3>> {
        v.into_iter()
            .map(|l| l.into_iter().map(|p| grid.to_world(p)).collect())
            .collect()
    };
    let (parts, road_points) = roads.into_iter().map(|r| (r.parts, r.points)).unzip();
    Plan {
        streamlines: world(local),
        pieces: world(linear),
        contour_pieces,
        paths: world(road_points),
        parts,
        link,
        stats,
        layout,
    }
}

/// The pieces of a plan, before linking (local coordinates).
pub(crate) struct Pieces {
    /// How many of the first pieces are contour roads.
    pub contours: usize,
    /// Per piece, its polyline before linearisation (a contour's is its
    /// road).
    pub streamlines: Vec<Vec<Vec3>>,
    /// Per piece, the linearised road.
    pub linear: Vec<Vec<Vec3>>,
    /// Counters of the placement run.
    pub stats: PlacementStats,
}

/// The planner's steps up to linking, shared by [`plan_with`] and
/// [`replan::PlanState`]'s full plans: the contour roads of a layered plan,
/// the streamlines placed around them from `initial` seeds, and the
/// streamlines linearised beside them.
pub(crate) fn pieces(
    df: &DirectionField<'_>,
    params: &PlanParams,
    lattice: Option<&crate::layers::LayerLattice>,
    initial: Vec<Vec3>,
    progress: &mut dyn FnMut(Progress),
) -> Pieces {
    let contours = lattice.map_or_else(Vec::new, |l| contour::contours(df, l, params));
    let (lines, stats) = place_among(df, params, lattice, &contours, initial, progress);
    let mut traced: Vec<Vec<Vec3>> = lines.into_iter().map(|l| l.points).collect();
    if cancel::requested() {
        // Cancelled: the result is dropped, skip the linearisation.
        traced.clear();
    }
    let fixed: Vec<&[Vec3]> = contours.iter().map(Vec::as_slice).collect();
    let linear = crate::linearize::linearize_in(
        &fixed,
        &traced,
        &[],
        params.d_lin(),
        params.d_term_planned(),
        lattice,
    );
    let n = contours.len();
    let mut streamlines = contours.clone();
    streamlines.extend(traced);
    let mut all = contours;
    all.extend(linear);
    Pieces {
        contours: n,
        streamlines,
        linear: all,
        stats,
    }
}
