//! Length units of field files: the planner works in millimetres, and a
//! field written by an FE code in SI units (metres) or in inches is scaled
//! on reading (`--units`, or the `units` key of a JSON field).

use crate::Real;
use serde::{Deserialize, Serialize};

/// The length unit a field file's `element_size` and `origin` are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Millimetres (the planner's unit).
    #[default]
    Mm,
    /// Metres (SI, as FE codes write).
    M,
    /// Inches.
    In,
}

impl Units {
    /// Millimetres per unit.
    pub fn to_mm(self) -> Real {
        match self {
            Self::Mm => 1.0,
            Self::M => 1000.0,
            Self::In => 25.4,
        }
    }

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mm => "mm",
            Self::M => "m",
            Self::In => "in",
        }
    }

    /// The unit named `s` (`mm`, `m` or `in`).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "mm" => Some(Self::Mm),
            "m" => Some(Self::M),
            "in" => Some(Self::In),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_scale() {
        for u in [Units::Mm, Units::M, Units::In] {
            assert_eq!(Units::parse(u.name()), Some(u));
        }
        assert_eq!(Units::parse("cm"), None);
        assert_eq!(Units::M.to_mm(), 1000.0);
        assert_eq!(Units::In.to_mm(), 25.4);
        assert_eq!(Units::default(), Units::Mm);
    }
}
