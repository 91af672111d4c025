//! Fourth-order Runge–Kutta advection through the bi-directional field
//! (paper, section 3, step 4 and Fig. 7).
//!
//! Every stage samples the field aligned with the previous stage's velocity
//! (the first with the previous step's direction), which is the paper's rule
//! "take the velocity whose dot product with the previous direction is
//! positive" applied at every stage, so a step can never reverse.
//!
//! Between integration points the path is the cubic Hermite curve through
//! both points with the field's tangents there, sampled at `substeps`
//! points: that is the smooth ("spline-based") streamline the placement
//! checks and the linearisation work on.

use crate::interpolate::DirectionField;
use crate::{Real, Vec3};

/// One accepted RK4 step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Where the step ends.
    pub end: Vec3,
    /// Unit tangent at the end (the field there, aligned with the step).
    pub end_tangent: Vec3,
    /// The three intermediate stage positions `x + h/2·k1`, `x + h/2·k2`,
    /// `x + h·k3`.
    pub stages: [Vec3; 3],
}

/// Why a step could not be taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepFailure {
    /// A stage or the end point left the admissible region.
    Outside,
    /// The field is degenerate at a stage (see [`crate::interpolate`]).
    Degenerate,
}

/// Takes one RK4 step of length `h` from `x`, continuing `direction`.
/// `inside` decides whether a position is admissible (in the solid, past the
/// boundary inset); `x` itself is assumed admissible.
pub fn rk4_step(
    field: &DirectionField<'_>,
    inside: &dyn Fn(Vec3) -> bool,
    x: Vec3,
    direction: Vec3,
    h: Real,
) -> Result<Step, StepFailure> {
    let sample = |p: Vec3, reference: Vec3| -> Result<Vec3, StepFailure> {
        if !inside(p) {
            return Err(StepFailure::Outside);
        }
        field.direction(p, reference).ok_or(StepFailure::Degenerate)
    };
    let k1 = field
        .direction(x, direction)
        .ok_or(StepFailure::Degenerate)?;
    let p2 = x + k1 * (0.5 * h);
    let k2 = sample(p2, k1)?;
    let p3 = x + k2 * (0.5 * h);
    let k3 = sample(p3, k2)?;
    let p4 = x + k3 * h;
    let k4 = sample(p4, k3)?;
    let end = x + (k1 + 2.0 * k2 + 2.0 * k3 + k4) * (h / 6.0);
    let end_tangent = sample(end, end - x)?;
    Ok(Step {
        end,
        end_tangent,
        stages: [p2, p3, p4],
    })
}

/// Point at parameter `t ∈ [0, 1]` of the cubic Hermite curve from `a` (unit
/// tangent `ta`) to `b` (unit tangent `tb`); tangents are scaled by the chord
/// length so the curve has no loops for turns below 90°.
#[inline]
pub fn hermite(a: Vec3, ta: Vec3, b: Vec3, tb: Vec3, t: Real) -> Vec3 {
    let len = (b - a).length();
    let t2 = t * t;
    let t3 = t2 * t;
    let h10 = t3 - 2.0 * t2 + t;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let h11 = t3 - t2;
    // `a·h00 + b·h01` written as `a + (b − a)·h01` (h00 = 1 − h01): a
    // curve between two points of one layer, with horizontal tangents,
    // then keeps their Z bit for bit.
    a + (b - a) * h01 + ta * (h10 * len) + tb * (h11 * len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::OrientationField;
    use crate::grid::Grid;

    /// A rotational field around the z axis through (5, 5): exact
    /// streamlines are circles.
    fn circle_field() -> OrientationField {
        let g = Grid::new(40, 40, 1, 0.25, Vec3::ZERO).unwrap();
        let c = Vec3::new(5.0, 5.0, 0.0);
        let mut o = Vec::new();
        for i in 0..g.element_count() {
            let p = g.element_center_local(g.element_coords(i));
            let r = p - c;
            o.push(Vec3::new(-r.y, r.x, 0.0));
        }
        OrientationField::new(g, vec![1.0; 1600], o, 0.5).unwrap()
    }

    #[test]
    fn rk4_follows_a_circle() {
        let f = circle_field();
        let df = DirectionField::new(&f);
        let inside = |p: Vec3| f.solid_element_at_local(p).is_some();
        let mut x = Vec3::new(8.0, 5.0, 0.125);
        let mut d = Vec3::Y;
        let r0 = 3.0;
        let mut travelled = 0.0;
        for _ in 0..15 {
            let s = rk4_step(&df, &inside, x, d, 0.5).unwrap();
            travelled += (s.end - x).length();
            d = s.end - x;
            x = s.end;
        }
        let r = (x - Vec3::new(5.0, 5.0, 0.125)).length();
        // Interpolation of a sampled field limits accuracy, not RK4.
        assert!((r - r0).abs() < 0.05, "radius drifted to {r}");
        assert!(travelled > 7.0);
    }

    #[test]
    fn steps_continue_the_previous_direction() {
        let f = circle_field();
        let df = DirectionField::new(&f);
        let inside = |p: Vec3| f.solid_element_at_local(p).is_some();
        let x = Vec3::new(8.0, 5.0, 0.125);
        let up = rk4_step(&df, &inside, x, Vec3::Y, 0.5).unwrap();
        let down = rk4_step(&df, &inside, x, -Vec3::Y, 0.5).unwrap();
        assert!(up.end.y > 5.0 && down.end.y < 5.0);
    }

    #[test]
    fn leaving_the_domain_fails_the_step() {
        let f = circle_field();
        let df = DirectionField::new(&f);
        let inside = |p: Vec3| p.x < 8.2;
        assert_eq!(
            rk4_step(&df, &inside, Vec3::new(8.0, 2.0, 0.1), Vec3::X, 1.0),
            Err(StepFailure::Outside)
        );
    }

    #[test]
    fn hermite_hits_end_points_and_tangents() {
        let a = Vec3::ZERO;
        let b = Vec3::new(1.0, 1.0, 0.0);
        assert_eq!(hermite(a, Vec3::X, b, Vec3::Y, 0.0), a);
        assert!((hermite(a, Vec3::X, b, Vec3::Y, 1.0) - b).length() < 1e-15);
        let e = 1e-6;
        let d0 = (hermite(a, Vec3::X, b, Vec3::Y, e) - a) / e;
        assert!((d0.normalize() - Vec3::X).length() < 1e-5);
    }
}
