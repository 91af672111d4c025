//! What the planner works on: the hexahedral [`grid`] of the topology
//! optimiser, the orientation [`field`] on it, the planner's [`params`] and
//! the [`config`] files that set them, and the exact distances of
//! [`geometry`] that the planner and the metrics share.

pub mod config;
pub mod field;
pub mod geometry;
pub mod grid;
pub mod params;
pub mod solid;
pub mod units;

/// A deposition path: the polyline the nozzle follows while extruding, one
/// road (mm; world or local coordinates, as the function taking it says).
pub type DepositionPath = Vec<crate::Vec3>;

/// A number as error messages show it: as written for everyday values,
/// in exponent form when very large or very small (so `-1e308` is not
/// printed as a 309-digit integer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub crate::Real);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v.is_finite() && v != 0.0 && !(1e-6..1e15).contains(&v.abs()) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Num;

    #[test]
    fn numbers_far_from_one_are_shown_with_an_exponent() {
        assert_eq!(Num(-1e308).to_string(), "-1e308");
        assert_eq!(Num(2.5e-9).to_string(), "2.5e-9");
        assert_eq!(Num(0.7).to_string(), "0.7");
        assert_eq!(Num(-3.0).to_string(), "-3");
        assert_eq!(Num(0.0).to_string(), "0");
        assert_eq!(Num(f64::NAN).to_string(), "NaN");
        assert_eq!(Num(f64::NEG_INFINITY).to_string(), "-inf");
    }
}
