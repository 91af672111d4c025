//! How much road a plan would lay, estimated from the field before
//! planning, so a field far too large for the machine (or in the wrong
//! unit: a part in micrometres read as millimetres) is refused in
//! milliseconds instead of planned for minutes (issue 20, item 8).
//!
//! The estimate is the solid's volume over one road's share of the cross
//! section, `d_sep` wide and the hexagon's row pitch `d_sep · sin 60°` high
//! (the lattice's layer height is about that): on the built-in MBB beam
//! 13 952 mm³ / 0.424 mm² = 32.9 m against 36.8 m planned.

use crate::field::OrientationField;
use crate::params::PlanParams;
use crate::Real;
use thiserror::Error;

/// The plan would be larger than [`PlanParams::max_road_length`] allows.
#[derive(Debug, Clone, PartialEq, Error)]
#[error(
    "the plan would lay about {} mm of road (solid volume {} mm³ over a road section of {:.3} mm²), \
     more than plan.max_road_length = {} mm: check the field's units (--units), or raise the limit",
    approx(*.estimate),
    approx(*.solid_volume),
    .section,
    crate::model::Num(*.limit)
)]
pub struct PlanTooLarge {
    /// Estimated road length (mm).
    pub estimate: Real,
    /// The solid's volume (mm³).
    pub solid_volume: Real,
    /// One road's cross-section share (mm²).
    pub section: Real,
    /// The limit (mm).
    pub limit: Real,
}

/// `v` to four significant digits, in exponent form when large.
fn approx(v: Real) -> String {
    if v.abs() >= 1e7 {
        format!("{v:.3e}")
    } else {
        format!("{v:.0}")
    }
}

/// The estimated road length of a plan of `field` with `params` (mm; see
/// the module docs).
pub fn estimated_road_length(field: &OrientationField, params: &PlanParams) -> Real {
    field.solid_volume() / road_section(params)
}

fn road_section(params: &PlanParams) -> Real {
    let d = params.d_sep();
    d * d * (std::f64::consts::PI / 3.0).sin()
}

/// Refuses a plan whose [`estimated_road_length`] exceeds
/// [`PlanParams::max_road_length`]; returns the estimate otherwise.
pub fn check(field: &OrientationField, params: &PlanParams) -> Result<Real, PlanTooLarge> {
    let estimate = estimated_road_length(field, params);
    let limit = params.max_road_length();
    if estimate > limit {
        return Err(PlanTooLarge {
            estimate,
            solid_volume: field.solid_volume(),
            section: road_section(params),
            limit,
        });
    }
    Ok(estimate)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{cases, PlanConfig, Vec3};

    #[test]
    fn the_estimate_is_near_the_planned_length_and_a_huge_part_is_refused() {
        let f = cases::block(20, 6, 1, 1.0, Vec3::X).unwrap();
        let p = PlanParams::default();
        let est = check(&f, &p).unwrap();
        let planned: Real = crate::plan::plan(&f, &p)
            .paths
            .iter()
            .map(|l| crate::geometry::polyline_length(l))
            .sum();
        assert!(
            (est / planned - 1.0).abs() < 0.35,
            "{est} against {planned}"
        );
        // The same block in elements of 10 m (a unit mix-up): refused at once.
        let huge = cases::block(20, 6, 1, 1e4, Vec3::X).unwrap();
        let e = check(&huge, &p).unwrap_err();
        assert!(e.estimate > p.max_road_length() && e.limit == p.max_road_length());
        assert!(
            e.to_string().contains("plan.max_road_length") && e.to_string().contains("--units")
        );
        // A raised limit lets it through.
        let raised = PlanParams::new(PlanConfig {
            max_road_length: 1e15,
            ..PlanConfig::default()
        })
        .unwrap();
        assert!(check(&huge, &raised).is_ok());
    }
}
