//! The planner: the whole VDPG pipeline on one field ([`plan()`],
//! [`plan_with`]) and its steps, in order — [`nodes`], [`interpolate`],
//! [`integrate`], [`seed`], [`place`](mod@place) (with the [`proximity`] index of
//! placed paths), [`linearize`] — plus [`replan`], which replans only where
//! a new field generation changed. Coordinates in and out of [`plan()`]
//! are world coordinates.

pub mod integrate;
pub mod interpolate;
pub mod linearize;
pub mod nodes;
pub mod place;
pub mod proximity;
pub mod replan;
pub mod seed;

use crate::field::OrientationField;
use crate::interpolate::DirectionField;
use crate::params::PlanParams;
use crate::place::{place, PlacementStats, Progress};
use crate::{DepositionPath, Vec3};

/// The result of planning one field.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Traced streamlines before linearisation (world coordinates).
    pub streamlines: Vec<Vec<Vec3>>,
    /// Linearised deposition paths, one per streamline, in the same order.
    pub paths: Vec<DepositionPath>,
    /// Counters of the placement run.
    pub stats: PlacementStats,
}

impl Plan {
    /// Total number of points over all linearised paths.
    pub fn path_points(&self) -> usize {
        self.paths.iter().map(Vec::len).sum()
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
    let df = DirectionField::new(field);
    let initial = match seeds {
        Some(s) => s.iter().map(|&p| grid.to_local(p)).collect(),
        None => crate::seed::element_centres(field),
    };
    let (lines, stats) = place(&df, params, initial, progress);
    let local: Vec<Vec<Vec3>> = lines.into_iter().map(|l| l.points).collect();
    let linear = crate::linearize::linearize(&local, params.d_lin(), params.d_term());
    let world = |v: Vec<Vec<Vec3>>| -> Vec<Vec<Vec3>> {
        v.into_iter()
            .map(|l| l.into_iter().map(|p| grid.to_world(p)).collect())
            .collect()
    };
    Plan {
        streamlines: world(local),
        paths: world(linear),
        stats,
    }
}
