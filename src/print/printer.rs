//! Printer profiles: the machine, speeds, retraction, temperatures and
//! start/end templates the G-code emitter ([`crate::gcode::emit`]) needs.
//!
//! Profiles are TOML files; every key is required and unknown keys are
//! refused. The built-in profiles live in `config/printers/` (each key is
//! documented there) and are compiled into the library, so
//! [`PrinterProfile::builtin`] works from any directory.

use crate::Real;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Name of the default built-in profile (fits the paper's Table 1 road).
pub const DEFAULT_PRINTER: &str = "generic-175-08";

/// Built-in profiles: name and TOML text.
pub const BUILTIN_PRINTERS: [(&str, &str); 4] = [
    (
        "generic-175-04",
        include_str!("../../config/printers/generic-175-04.toml"),
    ),
    (
        "generic-175-08",
        include_str!("../../config/printers/generic-175-08.toml"),
    ),
    (
        "generic-175-12",
        include_str!("../../config/printers/generic-175-12.toml"),
    ),
    (
        "generic-5axis-ac",
        include_str!("../../config/printers/generic-5axis-ac.toml"),
    ),
];

/// Placeholders the start and end templates may use.
pub const PLACEHOLDERS: [&str; 8] = [
    "nozzle_temp",
    "bed_temp",
    "bed_x",
    "bed_y",
    "max_z",
    "nozzle_diameter",
    "filament_diameter",
    "profile",
];

/// A printer profile (see `config/printers/generic-175-08.toml` for what
/// every key means).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrinterProfile {
    /// Human-readable name.
    pub name: String,
    /// The `[machine]` table.
    pub machine: Machine,
    /// The `[extrusion]` table.
    pub extrusion: Extrusion,
    /// The `[speed]` table.
    pub speed: Speeds,
    /// The `[retraction]` table.
    pub retraction: Retraction,
    /// The `[temperature]` table.
    pub temperature: Temperatures,
    /// The `[gcode]` table.
    pub gcode: Templates,
    /// The `[head]` table: the nozzle cone and the head's body, for the
    /// print checker ([`crate::print::check`]); optional, a common hot
    /// end's shape when missing.
    #[serde(default)]
    pub head: crate::print::check::Head,
    /// The `[kinematics]` table: the rotary axes of a multi-axis machine
    /// ([`crate::print::kinematics`]); absent for a 3-axis printer.
    #[serde(default)]
    pub kinematics: Option<crate::print::kinematics::Kinematics>,
}

/// Machine geometry and limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Machine {
    /// Bed size along X (mm), from the front-left corner.
    pub bed_x: Real,
    /// Bed size along Y (mm).
    pub bed_y: Real,
    /// Highest nozzle Z (mm).
    pub max_z: Real,
    /// Nozzle bore (mm).
    pub nozzle_diameter: Real,
    /// Filament diameter (mm).
    pub filament_diameter: Real,
    /// Filament density (g/cm³), for the mass estimate.
    pub filament_density: Real,
    /// Segments per second the firmware sustains.
    pub max_segment_rate: Real,
}

/// Extrusion settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extrusion {
    /// Factor on every E length.
    pub multiplier: Real,
    /// Absolute E (M82) instead of relative E (M83).
    pub absolute_e: bool,
}

/// Feed rates (mm/s) and the hot end's melt limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Speeds {
    /// Printing feed (mm/s).
    pub print: Real,
    /// Printing feed of the first layer (mm/s).
    pub first_layer: Real,
    /// Travel feed (mm/s).
    pub travel: Real,
    /// Feed of Z-only moves (mm/s).
    pub z: Real,
    /// Largest melt rate (mm³/s).
    pub max_volumetric_flow: Real,
}

/// Retraction and Z-hop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Retraction {
    /// Retraction length (mm of filament); 0 disables it.
    pub length: Real,
    /// Retract / unretract speed (mm/s).
    pub speed: Real,
    /// Nozzle lift during long travels (mm); 0 disables it.
    pub z_hop: Real,
    /// Travels longer than this (mm) retract and hop.
    pub min_travel: Real,
    /// A travel within a layer no longer than this (mm) that stays over the
    /// layer's own roads (every point within one road width of one) moves
    /// straight without retracting: what oozes lands on the part. 0 keeps
    /// `min_travel` the only rule. Default [`DEFAULT_OVER_PART_TRAVEL`].
    #[serde(default = "default_over_part_travel")]
    pub over_part_travel: Real,
}

/// Default of [`Retraction::over_part_travel`] (mm).
pub const DEFAULT_OVER_PART_TRAVEL: Real = 10.0;

fn default_over_part_travel() -> Real {
    DEFAULT_OVER_PART_TRAVEL
}

/// Temperatures and fan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Temperatures {
    /// Hot-end temperature (°C).
    pub nozzle: u32,
    /// Bed temperature (°C); 0: no bed commands.
    pub bed: u32,
    /// Fan duty (0–100 %).
    pub fan_percent: u32,
    /// First layer (1-based) with the fan on.
    pub fan_from_layer: u32,
}

/// Start and end G-code templates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Templates {
    /// Written after heating, before the roads.
    pub start: String,
    /// Written after the roads.
    pub end: String,
}

/// Why a profile was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProfileError {
    /// The text is not valid TOML or does not fit the schema (a missing or
    /// unknown key, a wrong type).
    #[error("invalid printer profile: {0}")]
    Parse(String),
    /// No built-in profile has this name.
    #[error("no built-in printer profile {name:?}; built-in: {known}")]
    UnknownBuiltin {
        /// The name asked for.
        name: String,
        /// The built-in names.
        known: String,
    },
    /// A number is out of its range.
    #[error("printer profile key {key} = {value} is out of range ({range})")]
    OutOfRange {
        /// `table.key`.
        key: &'static str,
        /// The value given.
        value: Real,
        /// The allowed range, in words.
        range: &'static str,
    },
    /// A template uses a placeholder that does not exist, or an unclosed
    /// `{`.
    #[error("printer profile gcode.{template}: unknown placeholder {{{name}}}; known: {known}")]
    Placeholder {
        /// `start` or `end`.
        template: &'static str,
        /// The placeholder text.
        name: String,
        /// The known placeholders.
        known: String,
    },
}

/// Why a road (bead width and height) does not suit a printer's nozzle
/// ([`PrinterProfile::check_road`]). Every variant names the road, the
/// nozzle and the profile, and says what to change.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RoadError {
    /// The width or the height is not a positive finite number.
    #[error(
        "road {width} mm wide, {height} mm high does not suit the {nozzle} mm nozzle of \
         printer {printer:?}: width and height must be positive finite numbers"
    )]
    NotPositive {
        /// Road width (mm).
        width: Real,
        /// Road height (mm).
        height: Real,
        /// Nozzle bore (mm).
        nozzle: Real,
        /// Profile name.
        printer: String,
    },
    /// The layer is taller than the road is wide.
    #[error(
        "road {width} mm wide, {height} mm high does not suit the {nozzle} mm nozzle of \
         printer {printer:?}: the layer is taller than the road is wide"
    )]
    TallerThanWide {
        /// Road width (mm).
        width: Real,
        /// Road height (mm).
        height: Real,
        /// Nozzle bore (mm).
        nozzle: Real,
        /// Profile name.
        printer: String,
    },
    /// The layer is taller than the nozzle bore: the nozzle cannot press
    /// the bead down.
    #[error(
        "road {width} mm wide, {height} mm high does not suit the {nozzle} mm nozzle of \
         printer {printer:?}: the layer is taller than the nozzle bore; use a profile with a \
         larger nozzle (the default generic-175-08 fits d_sep 0.7) or a smaller plan.d_sep"
    )]
    TallerThanBore {
        /// Road width (mm).
        width: Real,
        /// Road height (mm).
        height: Real,
        /// Nozzle bore (mm).
        nozzle: Real,
        /// Profile name.
        printer: String,
    },
    /// The road is more than twice the nozzle bore wide.
    #[error(
        "road {width} mm wide, {height} mm high does not suit the {nozzle} mm nozzle of \
         printer {printer:?}: the road is more than twice the nozzle bore; use a larger \
         nozzle or a smaller plan.d_sep"
    )]
    WiderThanTwiceBore {
        /// Road width (mm).
        width: Real,
        /// Road height (mm).
        height: Real,
        /// Nozzle bore (mm).
        nozzle: Real,
        /// Profile name.
        printer: String,
    },
}

impl PrinterProfile {
    /// Checks that a road `width` wide and `height` high (mm) suits this
    /// printer's nozzle: both positive and finite, `height <= width`,
    /// `height` at most the bore, `width` at most twice the bore. The
    /// emitter refuses what this refuses; `vdpg plan` asks before planning.
    pub fn check_road(&self, width: Real, height: Real) -> Result<(), RoadError> {
        let nozzle = self.machine.nozzle_diameter;
        let printer = self.name.clone();
        if !(width.is_finite() && height.is_finite() && width > 0.0 && height > 0.0) {
            return Err(RoadError::NotPositive {
                width,
                height,
                nozzle,
                printer,
            });
        }
        if height > width {
            return Err(RoadError::TallerThanWide {
                width,
                height,
                nozzle,
                printer,
            });
        }
        if height > nozzle {
            return Err(RoadError::TallerThanBore {
                width,
                height,
                nozzle,
                printer,
            });
        }
        if width > 2.0 * nozzle {
            return Err(RoadError::WiderThanTwiceBore {
                width,
                height,
                nozzle,
                printer,
            });
        }
        Ok(())
    }

    /// Parses and validates a profile.
    pub fn from_toml(text: &str) -> Result<Self, ProfileError> {
        let p: Self = toml::from_str(text).map_err(|e| ProfileError::Parse(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// The built-in profile `name` (see [`BUILTIN_PRINTERS`]).
    pub fn builtin(name: &str) -> Result<Self, ProfileError> {
        let text = BUILTIN_PRINTERS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| ProfileError::UnknownBuiltin {
                name: name.to_owned(),
                known: BUILTIN_PRINTERS.map(|(n, _)| n).join(", "),
            })?;
        Self::from_toml(text)
    }

    /// Checks every range and the templates' placeholders.
    pub fn validate(&self) -> Result<(), ProfileError> {
        self.head.validate().map_err(|e| match e {
            crate::print::check::HeadError::Range { key, range, value } => {
                ProfileError::OutOfRange { key, value, range }
            }
        })?;
        if let Some(k) = &self.kinematics {
            k.validate().map_err(|e| match e {
                crate::print::kinematics::KinematicsError::Range { key, range, value } => {
                    ProfileError::OutOfRange { key, value, range }
                }
                // validate() reports ranges only.
                other => ProfileError::Parse(other.to_string()),
            })?;
        }
        let m = &self.machine;
        let s = &self.speed;
        let r = &self.retraction;
        let positive = [
            ("machine.bed_x", m.bed_x),
            ("machine.bed_y", m.bed_y),
            ("machine.max_z", m.max_z),
            ("machine.nozzle_diameter", m.nozzle_diameter),
            ("machine.filament_diameter", m.filament_diameter),
            ("machine.filament_density", m.filament_density),
            ("machine.max_segment_rate", m.max_segment_rate),
            ("extrusion.multiplier", self.extrusion.multiplier),
            ("speed.print", s.print),
            ("speed.first_layer", s.first_layer),
            ("speed.travel", s.travel),
            ("speed.z", s.z),
            ("speed.max_volumetric_flow", s.max_volumetric_flow),
            ("retraction.speed", r.speed),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ProfileError::OutOfRange {
                    key,
                    value,
                    range: "a finite number > 0",
                });
            }
        }
        for (key, value) in [
            ("retraction.length", r.length),
            ("retraction.z_hop", r.z_hop),
            ("retraction.min_travel", r.min_travel),
            ("retraction.over_part_travel", r.over_part_travel),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ProfileError::OutOfRange {
                    key,
                    value,
                    range: "a finite number >= 0",
                });
            }
        }
        let t = &self.temperature;
        for (key, value, max, range) in [
            ("temperature.nozzle", t.nozzle, 450, "0..=450 °C"),
            ("temperature.bed", t.bed, 150, "0..=150 °C"),
            ("temperature.fan_percent", t.fan_percent, 100, "0..=100 %"),
        ] {
            if value > max {
                return Err(ProfileError::OutOfRange {
                    key,
                    value: value as Real,
                    range,
                });
            }
        }
        for (template, text) in [("start", &self.gcode.start), ("end", &self.gcode.end)] {
            self.fill(text).map_err(|name| ProfileError::Placeholder {
                template,
                name,
                known: PLACEHOLDERS.join(", "),
            })?;
        }
        Ok(())
    }

    /// The value of a placeholder.
    fn placeholder(&self, name: &str) -> Option<String> {
        let m = &self.machine;
        Some(match name {
            "nozzle_temp" => self.temperature.nozzle.to_string(),
            "bed_temp" => self.temperature.bed.to_string(),
            "bed_x" => m.bed_x.to_string(),
            "bed_y" => m.bed_y.to_string(),
            "max_z" => m.max_z.to_string(),
            "nozzle_diameter" => m.nozzle_diameter.to_string(),
            "filament_diameter" => m.filament_diameter.to_string(),
            "profile" => self.name.clone(),
            _ => return None,
        })
    }

    /// `text` with every `{placeholder}` replaced; `Err` names the first
    /// unknown one (or the rest of the text after an unclosed `{`).
    pub fn fill(&self, text: &str) -> Result<String, String> {
        let mut out = String::with_capacity(text.len());
        let mut rest = text;
        while let Some(open) = rest.find('{') {
            out.push_str(&rest[..open]);
            let after = &rest[open + 1..];
            let Some(close) = after.find('}') else {
                return Err(after.chars().take(20).collect());
            };
            let name = &after[..close];
            out.push_str(&self.placeholder(name).ok_or_else(|| name.to_owned())?);
            rest = &after[close + 1..];
        }
        out.push_str(rest);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_parses_and_the_default_exists() {
        for (name, _) in BUILTIN_PRINTERS {
            let p = PrinterProfile::builtin(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(!p.name.is_empty());
        }
        let d = PrinterProfile::builtin(DEFAULT_PRINTER).unwrap();
        assert_eq!(d.machine.nozzle_diameter, 0.8);
        assert_eq!(d.machine.filament_diameter, 1.75);
    }

    #[test]
    fn unknown_names_keys_and_ranges_are_refused() {
        let e = PrinterProfile::builtin("nope").unwrap_err();
        assert!(e.to_string().contains("generic-175-08"), "{e}");
        let text = BUILTIN_PRINTERS[1].1;
        let typo = text.replace("bed_x =", "bedx =");
        assert!(matches!(
            PrinterProfile::from_toml(&typo),
            Err(ProfileError::Parse(_))
        ));
        let bad = text.replace("print = 25.0", "print = -1.0");
        let e = PrinterProfile::from_toml(&bad).unwrap_err();
        assert!(
            matches!(
                e,
                ProfileError::OutOfRange {
                    key: "speed.print",
                    ..
                }
            ),
            "{e}"
        );
        let bad = text.replace("G28 ; home all axes", "G28 {homing}");
        let e = PrinterProfile::from_toml(&bad).unwrap_err();
        assert!(
            matches!(&e, ProfileError::Placeholder { name, .. } if name == "homing"),
            "{e}"
        );
    }

    #[test]
    fn the_5axis_profile_has_kinematics_and_3axis_ones_none() {
        use crate::print::kinematics::Kinematics;
        let p = PrinterProfile::builtin("generic-5axis-ac").unwrap();
        assert_eq!(
            p.kinematics,
            Some(Kinematics::TableTableAc {
                pivot: [110.0, 110.0, 0.0],
                a_min: -90.0,
                a_max: 90.0,
                c_min: -36000.0,
                c_max: 36000.0,
            })
        );
        assert_eq!(p.head.cone_height, 25.0);
        assert_eq!(p.machine.nozzle_diameter, 0.4);
        for name in ["generic-175-04", "generic-175-08", "generic-175-12"] {
            assert_eq!(PrinterProfile::builtin(name).unwrap().kinematics, None);
        }
        let text = BUILTIN_PRINTERS
            .iter()
            .find(|(n, _)| *n == "generic-5axis-ac")
            .unwrap()
            .1;
        let bad = text.replace("a_max = 90.0", "a_max = 190.0");
        assert_ne!(bad, text);
        let e = PrinterProfile::from_toml(&bad).unwrap_err();
        assert!(
            matches!(
                e,
                ProfileError::OutOfRange {
                    key: "kinematics.a_max",
                    value: 190.0,
                    ..
                }
            ),
            "{e}"
        );
        let typo = text.replace("c_min =", "cmin =");
        assert!(matches!(
            PrinterProfile::from_toml(&typo),
            Err(ProfileError::Parse(_))
        ));
        let other = text.replace("\"table-table-ac\"", "\"table-table-bc\"");
        assert!(matches!(
            PrinterProfile::from_toml(&other),
            Err(ProfileError::Parse(_))
        ));
    }

    #[test]
    fn check_road_names_what_does_not_suit_the_nozzle() {
        let p = PrinterProfile::builtin("generic-175-04").unwrap();
        let sin60 = (std::f64::consts::PI / 3.0).sin();
        assert_eq!(p.check_road(0.35, 0.35 * sin60), Ok(()));
        assert_eq!(p.check_road(0.8, 0.4), Ok(()), "bounds are inclusive");
        let e = p.check_road(0.7, 0.7 * sin60).unwrap_err();
        assert!(matches!(e, RoadError::TallerThanBore { nozzle, .. } if nozzle == 0.4));
        let msg = e.to_string();
        for part in [
            "0.7 mm wide",
            "0.606",
            "0.4 mm nozzle",
            "printer \"Generic 1.75 mm filament, 0.4 mm nozzle\"",
            "bore",
        ] {
            assert!(msg.contains(part), "{part}: {msg}");
        }
        assert!(matches!(
            p.check_road(0.81, 0.3),
            Err(RoadError::WiderThanTwiceBore { .. })
        ));
        assert!(matches!(
            p.check_road(0.2, 0.3),
            Err(RoadError::TallerThanWide { .. })
        ));
        for (w, h) in [
            (Real::NAN, 0.2),
            (0.3, 0.0),
            (-1.0, 0.2),
            (0.3, Real::INFINITY),
        ] {
            assert!(matches!(
                p.check_road(w, h),
                Err(RoadError::NotPositive { .. })
            ));
        }
        let d = PrinterProfile::builtin(DEFAULT_PRINTER).unwrap();
        assert_eq!(
            d.check_road(0.7, 0.7 * sin60),
            Ok(()),
            "Table 1 suits the default"
        );
    }

    #[test]
    fn placeholders_are_filled() {
        let p = PrinterProfile::builtin(DEFAULT_PRINTER).unwrap();
        assert_eq!(
            p.fill("M104 S{nozzle_temp} ; {bed_y}").unwrap(),
            "M104 S210 ; 300"
        );
        assert_eq!(p.fill("no braces").unwrap(), "no braces");
        assert!(p.fill("open {bed_x").is_err());
    }
}
