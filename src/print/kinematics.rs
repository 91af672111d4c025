//! Five-axis machine kinematics: the rotary axes that tilt the tool
//! against the part, the `[kinematics]` table of a printer profile.
//!
//! A toolpath gives, at every point, the nozzle tip `p` and the tool axis
//! `n` in **part coordinates** (the bed's frame, as the planner and a
//! 3-axis emitter use it). [`Kinematics::inverse`] turns them into a
//! machine [`Pose`] (linear axes in mm, two rotary axes in degrees);
//! [`Kinematics::forward`] turns a pose back into `(p, n)`. Both are pure
//! geometry; this module does no I/O.
//!
//! # Conventions
//!
//! These are the exact definitions; `docs/3d.md` and any G-code consumer
//! are written from them.
//!
//! - Frames are right-handed. At the pose with both rotary axes at 0 the
//!   part, table and machine frames coincide (X right, Y back, Z up).
//! - The **tool axis** `n` is a unit vector from the nozzle tip up into the
//!   nozzle (+Z on a 3-axis printer).
//! - Angles are in degrees. A positive angle about an axis turns
//!   counter-clockwise when seen from the axis's positive end looking toward
//!   the origin (the right-hand rule). The elementary rotations are
//!
//!   ```text
//!   Rx(θ) = | 1    0     0   |   Ry(θ) = |  cos θ  0  sin θ |   Rz(θ) = | cos θ  −sin θ  0 |
//!           | 0  cos θ −sin θ |           |    0    1    0   |           | sin θ   cos θ  0 |
//!           | 0  sin θ  cos θ |           | −sin θ  0  cos θ |           |   0       0    1 |
//!   ```
//!
//! - Write `ρ = √(nx² + ny²)` and `φ = atan2(ny, nx)` for the tool axis
//!   (normalised first).
//!
//! ## Table-table A/C (trunnion), [`Kinematics::TableTableAc`]
//!
//! The tool stays vertical (+Z in the machine frame). C turns the table
//! about its own Z axis, then A tilts the C table about the machine's X
//! axis; both axes pass through `pivot` (where they meet, in part
//! coordinates, which are the table's frame). The angles are the physical
//! rotation of the part: a point fixed to the table at part coordinates `q`
//! is at machine coordinates
//!
//! ```text
//! m = R·(q − pivot) + pivot,   R = Rx(A)·Rz(C)   (C applied first, then A)
//! ```
//!
//! - Inverse: the table is turned so that `R·n = +Z`:
//!   `A = atan2(ρ, nz)`, `C = 90° − φ`, or the other solution
//!   `(−A, C + 180°)`; any `C ± k·360°`. The pose's X, Y, Z are the
//!   machine position of the tip, `R·(p − pivot) + pivot` (machine
//!   coordinates: no rotary tool-centre-point control is assumed).
//! - Forward: `p = Rᵀ·(m − pivot) + pivot`,
//!   `n = Rᵀ·ẑ = (sin A·sin C, sin A·cos C, cos A)`.
//!
//! ## Head-head B/C, [`Kinematics::HeadHeadBc`]
//!
//! The part stays still (part coordinates are the machine's). C turns the
//! head about the machine Z axis, then B tilts it about the turned Y axis;
//! the head's orientation is `R = Rz(C)·Ry(B)` and its tool direction is
//! `n = R·ẑ = (sin B·cos C, sin B·sin C, cos B)` (B > 0 at C = 0 leans the
//! nozzle's top toward +X).
//!
//! - Inverse: `B = atan2(ρ, nz)`, `C = φ`, or `(−B, C + 180°)`; any
//!   `C ± k·360°`. The pose's X, Y, Z are the coordinates of the B/C
//!   rotation centre (where the two axes meet), `p + L·n` with
//!   `L = pivot_length`, as a controller without tool-centre-point control
//!   expects.
//! - Forward: `p = (x, y, z) − L·n`.
//!
//! ## Choosing a solution
//!
//! Of the two solutions and every turn `± k·360°`, only those within the
//! limits (inclusive) count. With a previous pose, the one with the least
//! largest rotary change `max(|Δtilt|, |Δturn|)` wins (ties: the smaller
//! `|tilt|`, then the turn nearest the previous one); without, the smallest
//! `|tilt|`, then the turn nearest 0. When `n` is within
//! [`SINGULAR_ANGLE_RAD`] of the turn axis (`±ẑ` in part coordinates for
//! both machines) the turn is free: the previous turn is kept (0 without a
//! previous pose), brought into the turn limits, and the tilt is 0 (or
//! ±180° for `−ẑ`). Near it, within [`NEAR_SINGULAR_DEG`] of `+ẑ` and with
//! a previous pose, the previous turn is kept too and the tilt is the
//! axis's projection onto that turn's plane, `atan2(ρ·cos(φ − φ_prev), nz)`:
//! there the heading `φ` of a nearly vertical axis is rounding noise (two
//! axes tilted a little either way average to one), and following it would
//! swing the turn axis through tens of degrees for a tilt of hundredths,
//! sweeping the part under the tip. The pose's axis is then off the asked
//! one by at most that angle.
//!
//! Machines differ in which way they count an axis (ISO 841 counts a rotary
//! table's positive direction opposite to a head's): a consumer whose
//! machine counts an axis the other way negates that axis.

use crate::{Real, Vec3};
use glam::DMat3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Angle (radians) between the tool axis and the turn axis within which the
/// turn is free (the kinematic singularity): the previous turn is kept.
pub const SINGULAR_ANGLE_RAD: Real = 1e-9;

/// Angle (degrees) from `+ẑ` within which, given a previous pose, the
/// previous turn is kept and the tilt projected onto its plane (see the
/// module docs): the axis is off by at most this.
pub const NEAR_SINGULAR_DEG: Real = 0.25;

/// Tolerance (degrees) on the rotary limits and in comparing candidate
/// poses: a solution this close to a limit counts as within it (and is
/// clamped onto it), so rounding never refuses a pose on the boundary.
const ANGLE_EPS_DEG: Real = 1e-9;

/// A multi-axis machine's rotary kinematics, the `[kinematics]` table of a
/// printer profile (see the module docs for the exact conventions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Kinematics {
    /// Table-table (trunnion): C turns the table about its own Z axis, A
    /// tilts the C table about the machine's X axis; the tool stays
    /// vertical (+Z). Part coordinates are the table's frame (the bed's,
    /// before any rotation).
    TableTableAc {
        /// Where the A and C axes meet, in part (table) coordinates (mm).
        pivot: [Real; 3],
        /// Lowest A (degrees, in [-180, 180]).
        a_min: Real,
        /// Highest A (degrees, in [-180, 180], at least `a_min`).
        a_max: Real,
        /// Lowest C (degrees).
        c_min: Real,
        /// Highest C (degrees, at least `c_min`).
        c_max: Real,
    },
    /// Head-head: C turns the head about the machine Z axis, B tilts it
    /// about the (turned) Y axis; the part stays still.
    HeadHeadBc {
        /// Distance from the rotation centre (where B and C meet) to the
        /// nozzle tip along the tool (mm, ≥ 0).
        pivot_length: Real,
        /// Lowest B (degrees, in [-180, 180]).
        b_min: Real,
        /// Highest B (degrees, in [-180, 180], at least `b_min`).
        b_max: Real,
        /// Lowest C (degrees).
        c_min: Real,
        /// Highest C (degrees, at least `c_min`).
        c_max: Real,
    },
}

/// A machine pose: linear axes (mm) and the two rotary axes (degrees):
/// `tilt` is A (table-table) or B (head-head), `turn` is C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Machine X (mm): the tip (table-table) or the rotation centre
    /// (head-head).
    pub x: Real,
    /// Machine Y (mm).
    pub y: Real,
    /// Machine Z (mm).
    pub z: Real,
    /// The tilting axis, A or B (degrees).
    pub tilt: Real,
    /// The turning axis, C (degrees).
    pub turn: Real,
}

/// Why kinematics or a pose were refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum KinematicsError {
    /// A kinematics value outside its range.
    #[error("{key} must be {range}, got {value}")]
    Range {
        /// The key, as in a printer profile (`kinematics.a_min`, …).
        key: &'static str,
        /// What it must be.
        range: &'static str,
        /// The value given.
        value: Real,
    },
    /// The tool axis is not a finite, non-zero vector.
    #[error("tool axis {axis} is not a finite non-zero vector")]
    Axis {
        /// The axis given.
        axis: Vec3,
    },
    /// The nozzle tip is not finite.
    #[error("nozzle tip {tip} is not finite")]
    Tip {
        /// The tip given.
        tip: Vec3,
    },
    /// The previous pose's rotary axes are not finite.
    #[error("previous pose's rotary axes (tilt {tilt}, turn {turn}) are not finite")]
    Previous {
        /// Its tilt (degrees).
        tilt: Real,
        /// Its turn (degrees).
        turn: Real,
    },
    /// No pose within the rotary limits gives this tool axis.
    #[error("no pose reaches tip {tip} with tool axis {axis}: {why}")]
    OutOfReach {
        /// The tip (part coordinates).
        tip: Vec3,
        /// The tool axis (normalised).
        axis: Vec3,
        /// Which limits refused each solution.
        why: String,
    },
}

/// The largest change of a rotary axis between two poses (degrees):
/// `max(|Δtilt|, |Δturn|)`, used to report axis-reversal jumps.
pub fn rotary_jump(a: &Pose, b: &Pose) -> Real {
    (a.tilt - b.tilt).abs().max((a.turn - b.turn).abs())
}

/// `deg` in radians, reduced modulo 360° first (exact) so that a turn of
/// thousands of degrees loses no precision.
fn rad(deg: Real) -> Real {
    deg.rem_euclid(360.0).to_radians()
}

impl Kinematics {
    /// The rotary axes' letters, tilt then turn: `['A', 'C']` or
    /// `['B', 'C']`.
    pub fn rotary_names(&self) -> [char; 2] {
        match self {
            Self::TableTableAc { .. } => ['A', 'C'],
            Self::HeadHeadBc { .. } => ['B', 'C'],
        }
    }

    /// The tilt axis's limits `[min, max]` (degrees).
    pub fn tilt_limits(&self) -> [Real; 2] {
        match *self {
            Self::TableTableAc { a_min, a_max, .. } => [a_min, a_max],
            Self::HeadHeadBc { b_min, b_max, .. } => [b_min, b_max],
        }
    }

    /// The turn axis's limits `[min, max]` (degrees).
    pub fn turn_limits(&self) -> [Real; 2] {
        match *self {
            Self::TableTableAc { c_min, c_max, .. } | Self::HeadHeadBc { c_min, c_max, .. } => {
                [c_min, c_max]
            }
        }
    }

    /// Checks every value: finite; tilt limits within [-180, 180]; each
    /// minimum at most its maximum; `pivot_length` ≥ 0.
    pub fn validate(&self) -> Result<(), KinematicsError> {
        let check = |key, range, value: Real, ok: bool| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(KinematicsError::Range { key, range, value })
            }
        };
        let tilt = |v: Real| (-180.0..=180.0).contains(&v);
        let (keys, [t_min, t_max], [c_min, c_max]) = match *self {
            Self::TableTableAc { pivot, .. } => {
                for v in pivot {
                    check("kinematics.pivot", "finite", v, true)?;
                }
                (
                    [
                        "kinematics.a_min",
                        "kinematics.a_max",
                        "at least kinematics.a_min",
                    ],
                    self.tilt_limits(),
                    self.turn_limits(),
                )
            }
            Self::HeadHeadBc { pivot_length, .. } => {
                check(
                    "kinematics.pivot_length",
                    ">= 0",
                    pivot_length,
                    pivot_length >= 0.0,
                )?;
                (
                    [
                        "kinematics.b_min",
                        "kinematics.b_max",
                        "at least kinematics.b_min",
                    ],
                    self.tilt_limits(),
                    self.turn_limits(),
                )
            }
        };
        check(keys[0], "in [-180, 180] degrees", t_min, tilt(t_min))?;
        check(keys[1], "in [-180, 180] degrees", t_max, tilt(t_max))?;
        check(keys[1], keys[2], t_max, t_min <= t_max)?;
        check("kinematics.c_min", "finite", c_min, true)?;
        check("kinematics.c_max", "finite", c_max, true)?;
        check(
            "kinematics.c_max",
            "at least kinematics.c_min",
            c_max,
            c_min <= c_max,
        )
    }

    /// The rotation of a pose: table-table `Rx(A)·Rz(C)` (part to machine),
    /// head-head `Rz(C)·Ry(B)` (the head's orientation).
    fn rotation(&self, tilt: Real, turn: Real) -> DMat3 {
        match self {
            Self::TableTableAc { .. } => {
                DMat3::from_rotation_x(rad(tilt)) * DMat3::from_rotation_z(rad(turn))
            }
            Self::HeadHeadBc { .. } => {
                DMat3::from_rotation_z(rad(turn)) * DMat3::from_rotation_y(rad(tilt))
            }
        }
    }

    /// The pose putting the nozzle tip at `tip` (part coordinates) with the
    /// tool axis along `axis` (part coordinates, from the tip up into the
    /// nozzle; normalised here). Of the two solutions and every turn
    /// `± k·360°` within the limits, the one nearest `previous` (the least
    /// largest rotary change) or, without one, the smallest `|tilt|` then
    /// the turn nearest 0; at the singularity the previous turn is kept.
    /// See the module docs for the formulas.
    ///
    /// # Errors
    ///
    /// [`KinematicsError::Tip`], [`KinematicsError::Axis`] and
    /// [`KinematicsError::Previous`] for non-finite input (or a zero axis);
    /// [`KinematicsError::OutOfReach`] when no solution is within the
    /// limits.
    pub fn inverse(
        &self,
        tip: Vec3,
        axis: Vec3,
        previous: Option<&Pose>,
    ) -> Result<Pose, KinematicsError> {
        if !tip.is_finite() {
            return Err(KinematicsError::Tip { tip });
        }
        let len = axis.length();
        if !(axis.is_finite() && len.is_finite() && len > 0.0) {
            return Err(KinematicsError::Axis { axis });
        }
        if let Some(p) = previous {
            if !(p.tilt.is_finite() && p.turn.is_finite()) {
                return Err(KinematicsError::Previous {
                    tilt: p.tilt,
                    turn: p.turn,
                });
            }
        }
        let n = axis / len;
        let [t_lo, t_hi] = self.tilt_limits();
        let [c_lo, c_hi] = self.turn_limits();
        let target_turn = previous.map_or(0.0, |p| p.turn);
        let rho = n.x.hypot(n.y);

        // (tilt, base turn, turn free?) of each solution.
        let solutions: Vec<(Real, Real, bool)> = if rho <= SINGULAR_ANGLE_RAD.sin() {
            if n.z > 0.0 {
                vec![(0.0, target_turn, true)]
            } else {
                vec![(180.0, target_turn, true), (-180.0, target_turn, true)]
            }
        } else if let (Some(p), true) = (
            previous,
            n.z > 0.0 && rho < NEAR_SINGULAR_DEG.to_radians().sin(),
        ) {
            let phi = n.y.atan2(n.x);
            let phi_prev = match self {
                Self::TableTableAc { .. } => 90.0 - p.turn,
                Self::HeadHeadBc { .. } => p.turn,
            }
            .to_radians();
            let tilt = (rho * (phi - phi_prev).cos()).atan2(n.z).to_degrees();
            vec![(tilt, p.turn, true)]
        } else {
            let tilt = rho.atan2(n.z).to_degrees();
            let phi = n.y.atan2(n.x).to_degrees();
            let turn = match self {
                Self::TableTableAc { .. } => 90.0 - phi,
                Self::HeadHeadBc { .. } => phi,
            };
            let turn = (turn + 180.0).rem_euclid(360.0) - 180.0;
            vec![(tilt, turn, false), (-tilt, turn + 180.0, false)]
        };

        let names = self.rotary_names();
        let mut why = Vec::new();
        let mut best: Option<(Real, Real)> = None;
        for (tilt, base, free) in solutions {
            if !(t_lo - ANGLE_EPS_DEG..=t_hi + ANGLE_EPS_DEG).contains(&tilt) {
                why.push(format!(
                    "tilt {} {tilt:.3}° outside [{t_lo}, {t_hi}]",
                    names[0]
                ));
                continue;
            }
            let tilt = tilt.clamp(t_lo, t_hi);
            let turn = if free {
                Some(target_turn.clamp(c_lo, c_hi))
            } else {
                nearest_turn(base, target_turn, c_lo, c_hi)
            };
            let Some(turn) = turn else {
                why.push(format!(
                    "turn {} {base:.3}° (± k·360°) outside [{c_lo}, {c_hi}]",
                    names[1]
                ));
                continue;
            };
            if best.is_none_or(|b| better((tilt, turn), b, previous)) {
                best = Some((tilt, turn));
            }
        }
        let Some((tilt, turn)) = best else {
            return Err(KinematicsError::OutOfReach {
                tip,
                axis: n,
                why: why.join("; "),
            });
        };
        let r = self.rotation(tilt, turn);
        let m = match *self {
            Self::TableTableAc { pivot, .. } => {
                let pivot = Vec3::from(pivot);
                r * (tip - pivot) + pivot
            }
            Self::HeadHeadBc { pivot_length, .. } => tip + pivot_length * (r * Vec3::Z),
        };
        Ok(Pose {
            x: m.x,
            y: m.y,
            z: m.z,
            tilt,
            turn,
        })
    }

    /// The nozzle tip and the tool axis (unit, from the tip up into the
    /// nozzle), both in part coordinates, of a machine pose: the inverse of
    /// [`Kinematics::inverse`].
    pub fn forward(&self, pose: &Pose) -> (Vec3, Vec3) {
        let r = self.rotation(pose.tilt, pose.turn);
        let m = Vec3::new(pose.x, pose.y, pose.z);
        match *self {
            Self::TableTableAc { pivot, .. } => {
                let pivot = Vec3::from(pivot);
                let rt = r.transpose();
                (rt * (m - pivot) + pivot, rt * Vec3::Z)
            }
            Self::HeadHeadBc { pivot_length, .. } => {
                let n = r * Vec3::Z;
                (m - pivot_length * n, n)
            }
        }
    }
}

/// Of `base + k·360°` within `[lo, hi]` (with [`ANGLE_EPS_DEG`] slack,
/// clamped onto the limits), the one nearest `target`; `None` when none is.
fn nearest_turn(base: Real, target: Real, lo: Real, hi: Real) -> Option<Real> {
    let k_lo = ((lo - ANGLE_EPS_DEG - base) / 360.0).ceil();
    let k_hi = ((hi + ANGLE_EPS_DEG - base) / 360.0).floor();
    if k_lo > k_hi {
        return None;
    }
    let k = ((target - base) / 360.0).round().clamp(k_lo, k_hi);
    Some((base + 360.0 * k).clamp(lo, hi))
}

/// Whether candidate `a` (tilt, turn) beats `b`: with a previous pose the
/// least largest rotary change, then the smaller |tilt|, then the turn
/// nearest the previous one; without, the smaller |tilt|, then the turn
/// nearest 0. Differences within [`ANGLE_EPS_DEG`] are ties (the earlier
/// candidate stays).
fn better(a: (Real, Real), b: (Real, Real), previous: Option<&Pose>) -> bool {
    let keys = |(tilt, turn): (Real, Real)| match previous {
        Some(p) => [
            (tilt - p.tilt).abs().max((turn - p.turn).abs()),
            tilt.abs(),
            (turn - p.turn).abs(),
        ],
        None => [tilt.abs(), turn.abs(), 0.0],
    };
    for (ka, kb) in keys(a).into_iter().zip(keys(b)) {
        if ka < kb - ANGLE_EPS_DEG {
            return true;
        }
        if ka > kb + ANGLE_EPS_DEG {
            return false;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Seeded; `VDPG_TEST_SEED` (decimal) reseeds.
    fn rng() -> (u64, ChaCha8Rng) {
        let seed = std::env::var("VDPG_TEST_SEED")
            .ok()
            .map(|s| s.trim().parse().expect("VDPG_TEST_SEED is a u64"))
            .unwrap_or(0x6b1e_a715);
        (seed, ChaCha8Rng::seed_from_u64(seed))
    }

    fn trunnion() -> Kinematics {
        Kinematics::TableTableAc {
            pivot: [110.0, 110.0, 0.0],
            a_min: -90.0,
            a_max: 90.0,
            c_min: -36000.0,
            c_max: 36000.0,
        }
    }

    /// A trunnion pivoting at the part's origin, C within one turn each way.
    fn trunnion_at_origin() -> Kinematics {
        Kinematics::TableTableAc {
            pivot: [0.0; 3],
            a_min: -90.0,
            a_max: 90.0,
            c_min: -360.0,
            c_max: 360.0,
        }
    }

    fn head(pivot_length: Real) -> Kinematics {
        Kinematics::HeadHeadBc {
            pivot_length,
            b_min: -90.0,
            b_max: 90.0,
            c_min: -36000.0,
            c_max: 36000.0,
        }
    }

    fn axis_at(tilt_deg: Real, around_deg: Real) -> Vec3 {
        let (t, a) = (tilt_deg.to_radians(), around_deg.to_radians());
        Vec3::new(t.sin() * a.cos(), t.sin() * a.sin(), t.cos())
    }

    fn close(a: Vec3, b: Vec3, tol: Real) -> bool {
        (a - b).abs().max_element() <= tol
    }

    #[test]
    fn forward_undoes_inverse_for_random_tips_and_axes() {
        let (seed, mut rng) = rng();
        let kinds = [
            trunnion(),
            head(0.0),
            head(47.5),
            Kinematics::TableTableAc {
                pivot: [-3.0, 20.0, 15.0],
                a_min: -30.0,
                a_max: 120.0,
                c_min: -200.0,
                c_max: 200.0,
            },
            Kinematics::HeadHeadBc {
                pivot_length: 60.0,
                b_min: -120.0,
                b_max: 45.0,
                c_min: 0.0,
                c_max: 360.0,
            },
        ];
        for k in kinds {
            k.validate().unwrap();
            let mut previous: Option<Pose> = None;
            for i in 0..500 {
                let tip = Vec3::new(
                    rng.random_range(0.0..220.0),
                    rng.random_range(0.0..220.0),
                    rng.random_range(0.0..150.0),
                );
                let tilt = rng.random_range(0.0..89.0);
                let n = axis_at(tilt, rng.random_range(-180.0..180.0));
                // Half the calls with the previous pose, unnormalised axes.
                let prev = if i % 2 == 0 { previous.as_ref() } else { None };
                let scale = rng.random_range(0.1..10.0);
                // Every one of these machines reaches every tilt below 89°
                // (one solution or the other).
                let pose = k
                    .inverse(tip, n * scale, prev)
                    .unwrap_or_else(|e| panic!("{k:?} seed {seed}: {e}"));
                let [t_lo, t_hi] = k.tilt_limits();
                let [c_lo, c_hi] = k.turn_limits();
                assert!((t_lo..=t_hi).contains(&pose.tilt), "{pose:?}");
                assert!((c_lo..=c_hi).contains(&pose.turn), "{pose:?}");
                let (p, a) = k.forward(&pose);
                // Exact, but near vertical with a previous pose, where the
                // turn is held and the axis off by at most its tilt.
                let axis_ok = if prev.is_some() && tilt < NEAR_SINGULAR_DEG {
                    a.angle_between(n).to_degrees() <= tilt + 1e-9
                } else {
                    close(a, n, 1e-9)
                };
                assert!(
                    close(p, tip, 1e-9) && axis_ok,
                    "{k:?} seed {seed}: {tip} {n} -> {pose:?} -> {p} {a}"
                );
                previous = Some(pose);
            }
        }
    }

    #[test]
    fn vertical_axis_is_the_three_axis_pose() {
        let k = trunnion_at_origin();
        let tip = Vec3::new(12.5, -40.0, 3.25);
        let p = k.inverse(tip, Vec3::Z, None).unwrap();
        assert_eq!((p.tilt, p.turn), (0.0, 0.0));
        assert!(close(Vec3::new(p.x, p.y, p.z), tip, 1e-12), "{p:?}");
        // Any pivot: with A = C = 0 the table is not moved.
        let p = trunnion().inverse(tip, Vec3::Z * 3.0, None).unwrap();
        assert_eq!((p.tilt, p.turn), (0.0, 0.0));
        assert!(close(Vec3::new(p.x, p.y, p.z), tip, 1e-12), "{p:?}");

        let p = head(40.0).inverse(tip, Vec3::Z, None).unwrap();
        assert_eq!((p.tilt, p.turn), (0.0, 0.0));
        assert!(close(Vec3::new(p.x, p.y, p.z), tip + 40.0 * Vec3::Z, 1e-12));
    }

    #[test]
    fn table_table_oracle_at_30_degrees() {
        let k = trunnion_at_origin();
        let (s, c) = (0.5, (3.0 as Real).sqrt() / 2.0);
        let n = Vec3::new(0.0, -s, c);
        // Rx(−30°)·n = ẑ with C = 0: the smallest |tilt| ties, turn 0 wins.
        let tip = Vec3::new(0.0, 10.0, 0.0);
        let p = k.inverse(tip, n, None).unwrap();
        assert!(
            (p.tilt + 30.0).abs() < 1e-12 && p.turn.abs() < 1e-12,
            "{p:?}"
        );
        // Rx(−30°)·(0, 10, 0) = (0, 10 cos 30°, −10 sin 30°).
        assert!(close(
            Vec3::new(p.x, p.y, p.z),
            Vec3::new(0.0, 10.0 * c, -5.0),
            1e-12
        ));
        // From a previous pose near (30, 180), the other solution.
        let prev = Pose {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            tilt: 25.0,
            turn: 170.0,
        };
        let p = k.inverse(tip, n, Some(&prev)).unwrap();
        assert!(
            (p.tilt - 30.0).abs() < 1e-12 && (p.turn - 180.0).abs() < 1e-12,
            "{p:?}"
        );
        // Rz(180°)·(0, 10, 0) = (0, −10, 0); Rx(30°) of that = (0, −10 cos 30°, −5).
        assert!(close(
            Vec3::new(p.x, p.y, p.z),
            Vec3::new(0.0, -10.0 * c, -5.0),
            1e-12
        ));

        // Head-head: n = (sin 30°, 0, cos 30°) is B = 30°, C = 0.
        let h = head(10.0);
        let n = Vec3::new(s, 0.0, c);
        let p = h.inverse(Vec3::ZERO, n, None).unwrap();
        assert!(
            (p.tilt - 30.0).abs() < 1e-12 && p.turn.abs() < 1e-12,
            "{p:?}"
        );
        assert!(close(
            Vec3::new(p.x, p.y, p.z),
            Vec3::new(5.0, 0.0, 10.0 * c),
            1e-12
        ));
        // n = (0, sin 30°, cos 30°) is B = 30°, C = 90°.
        let p = h.inverse(Vec3::ZERO, Vec3::new(0.0, s, c), None).unwrap();
        assert!(
            (p.tilt - 30.0).abs() < 1e-12 && (p.turn - 90.0).abs() < 1e-12,
            "{p:?}"
        );
    }

    #[test]
    fn circling_axis_turns_without_wrap_jumps() {
        let step = 5.0;
        for k in [trunnion(), head(25.0)] {
            let mut prev: Option<Pose> = None;
            let mut turned = 0.0;
            for i in 0..=288 {
                let n = axis_at(20.0, i as Real * step);
                let p = k
                    .inverse(Vec3::new(100.0, 90.0, 4.0), n, prev.as_ref())
                    .unwrap();
                assert!((p.tilt.abs() - 20.0).abs() < 1e-9, "{p:?}");
                if let Some(q) = prev {
                    let jump = rotary_jump(&p, &q);
                    assert!(jump <= step + 1e-9, "{k:?} step {i}: {q:?} -> {p:?}");
                    turned += p.turn - q.turn;
                }
                prev = Some(p);
            }
            // Four full circles, all of it on C.
            assert!((turned.abs() - 1440.0).abs() < 1e-6, "{turned}");
        }
        // Through the vertical: the tilt changes sign instead of C jumping.
        let k = trunnion();
        let mut prev = None;
        for i in -10..=10 {
            let n = axis_at(2.0 * i as Real, 90.0);
            let p = k.inverse(Vec3::ZERO, n, prev.as_ref()).unwrap();
            if let Some(q) = prev {
                assert!(rotary_jump(&p, &q) <= 2.0 + 1e-9, "{q:?} -> {p:?}");
            }
            prev = Some(p);
        }
    }

    /// Two axes tilted 0.01° either way of vertical average to an axis
    /// whose heading is noise: near the singularity the previous turn is
    /// kept and the tilt projected onto its plane, so the turn does not
    /// follow the noise and the pose's axis stays within the tolerance of
    /// the asked one; further out the exact solution stands.
    #[test]
    fn a_nearly_vertical_axis_keeps_the_previous_turn() {
        for k in [trunnion(), head(10.0)] {
            let prev = Pose {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                tilt: 0.2,
                turn: 40.0,
            };
            for heading in [0.0f64, 55.0, 90.0, 170.0, 260.0] {
                for tilt in [0.01f64, 0.2] {
                    let (h, t) = (heading.to_radians(), tilt.to_radians());
                    let n = Vec3::new(t.sin() * h.cos(), t.sin() * h.sin(), t.cos());
                    let p = k.inverse(Vec3::ONE, n, Some(&prev)).unwrap();
                    assert_eq!(p.turn, 40.0, "{k:?} {heading} {tilt}");
                    let (tip, a) = k.forward(&p);
                    assert!(close(tip, Vec3::ONE, 1e-9));
                    assert!(a.angle_between(n).to_degrees() <= tilt + 1e-9, "{a} {n}");
                    // The tilt is the projection: exact along the turn's plane.
                    assert!(p.tilt.abs() <= tilt + 1e-12);
                }
            }
            let n = Vec3::new(0.3f64.to_radians().sin(), 0.0, 0.3f64.to_radians().cos());
            let p = k.inverse(Vec3::ONE, n, Some(&prev)).unwrap();
            assert!(
                close(k.forward(&p).1, n, 1e-9),
                "outside the tolerance: exact"
            );
        }
    }

    #[test]
    fn singular_axis_keeps_the_previous_turn() {
        for k in [trunnion(), head(10.0)] {
            let prev = Pose {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                tilt: 3.0,
                turn: 123.4,
            };
            for n in [Vec3::Z, Vec3::new(1e-12, -3e-13, 1.0)] {
                let p = k.inverse(Vec3::ONE, n, Some(&prev)).unwrap();
                assert_eq!((p.tilt, p.turn), (0.0, 123.4), "{k:?}");
                let (tip, a) = k.forward(&p);
                assert!(close(tip, Vec3::ONE, 1e-9) && close(a, n.normalize(), 1e-9));
                let p = k.inverse(Vec3::ONE, n, None).unwrap();
                assert_eq!((p.tilt, p.turn), (0.0, 0.0));
            }
            // A previous turn outside the limits comes back onto them.
            let narrow = match k {
                Kinematics::TableTableAc { pivot, .. } => Kinematics::TableTableAc {
                    pivot,
                    a_min: -90.0,
                    a_max: 90.0,
                    c_min: -45.0,
                    c_max: 45.0,
                },
                Kinematics::HeadHeadBc { pivot_length, .. } => Kinematics::HeadHeadBc {
                    pivot_length,
                    b_min: -90.0,
                    b_max: 90.0,
                    c_min: -45.0,
                    c_max: 45.0,
                },
            };
            let p = narrow.inverse(Vec3::ONE, Vec3::Z, Some(&prev)).unwrap();
            assert_eq!(p.turn, 45.0);
        }
    }

    #[test]
    fn axis_beyond_the_tilt_limit_is_refused_naming_it() {
        let n = axis_at(95.0, 30.0);
        let e = trunnion().inverse(Vec3::ZERO, n, None).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, KinematicsError::OutOfReach { .. }), "{msg}");
        for part in ["tilt A 95.000°", "tilt A -95.000°", "[-90, 90]"] {
            assert!(msg.contains(part), "{part}: {msg}");
        }
        let e = head(5.0).inverse(Vec3::ZERO, -Vec3::Z, None).unwrap_err();
        assert!(
            e.to_string().contains("tilt B 180.000° outside [-90, 90]"),
            "{e}"
        );
        // Exactly on the limit is within it.
        let p = trunnion().inverse(Vec3::ZERO, Vec3::X, None).unwrap();
        assert_eq!(p.tilt.abs(), 90.0);
    }

    #[test]
    fn narrow_turn_range_forces_the_other_solution() {
        let (s, c) = (0.5, (3.0 as Real).sqrt() / 2.0);
        // Head-head: (sin 30°, 0, cos 30°) would be B 30°, C 0 — not in
        // [90, 270]; the other solution B −30°, C 180° is.
        let h = Kinematics::HeadHeadBc {
            pivot_length: 20.0,
            b_min: -90.0,
            b_max: 90.0,
            c_min: 90.0,
            c_max: 270.0,
        };
        let n = Vec3::new(s, 0.0, c);
        let p = h.inverse(Vec3::ZERO, n, None).unwrap();
        assert!(
            (p.tilt + 30.0).abs() < 1e-12 && (p.turn - 180.0).abs() < 1e-12,
            "{p:?}"
        );
        let (_, a) = h.forward(&p);
        assert!(close(a, n, 1e-12));
        // Table-table: (0, sin 30°, cos 30°) is A 30°, C 0 or A −30°, C 180°.
        let t = Kinematics::TableTableAc {
            pivot: [0.0; 3],
            a_min: -90.0,
            a_max: 90.0,
            c_min: 90.0,
            c_max: 270.0,
        };
        let n = Vec3::new(0.0, s, c);
        let p = t.inverse(Vec3::ZERO, n, None).unwrap();
        assert!(
            (p.tilt + 30.0).abs() < 1e-12 && (p.turn - 180.0).abs() < 1e-12,
            "{p:?}"
        );
        // A one-sided tilt range forces it too, whatever the previous pose.
        let t = Kinematics::TableTableAc {
            pivot: [0.0; 3],
            a_min: 0.0,
            a_max: 90.0,
            c_min: -360.0,
            c_max: 360.0,
        };
        let prev = Pose {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            tilt: 0.0,
            turn: 0.0,
        };
        let p = t
            .inverse(Vec3::ZERO, Vec3::new(0.0, -s, c), Some(&prev))
            .unwrap();
        assert!(
            (p.tilt - 30.0).abs() < 1e-12 && (p.turn.abs() - 180.0).abs() < 1e-12,
            "{p:?}"
        );
        // A turn range that holds neither solution names both.
        let none = Kinematics::HeadHeadBc {
            pivot_length: 0.0,
            b_min: -90.0,
            b_max: 90.0,
            c_min: 10.0,
            c_max: 20.0,
        };
        let e = none
            .inverse(Vec3::ZERO, Vec3::new(s, 0.0, c), None)
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("turn C 0.000°") && msg.contains("turn C 180.000°"),
            "{msg}"
        );
        assert!(msg.contains("[10, 20]"), "{msg}");
    }

    #[test]
    fn bad_input_is_refused_naming_it() {
        let k = trunnion();
        for axis in [
            Vec3::ZERO,
            Vec3::new(Real::NAN, 0.0, 1.0),
            Vec3::splat(Real::INFINITY),
        ] {
            let e = k.inverse(Vec3::ZERO, axis, None).unwrap_err();
            // NaN is not equal to itself: compare the bits.
            assert!(
                matches!(e, KinematicsError::Axis { axis: a }
                    if a.to_array().map(Real::to_bits) == axis.to_array().map(Real::to_bits)),
                "{e}"
            );
            assert!(e.to_string().contains(&axis.to_string()), "{e}");
        }
        let tip = Vec3::new(0.0, Real::NAN, 0.0);
        assert!(matches!(
            k.inverse(tip, Vec3::Z, None),
            Err(KinematicsError::Tip { .. })
        ));
        let prev = Pose {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            tilt: Real::NAN,
            turn: 0.0,
        };
        assert!(matches!(
            k.inverse(Vec3::ZERO, Vec3::Z, Some(&prev)),
            Err(KinematicsError::Previous { .. })
        ));
    }

    #[test]
    fn validate_names_the_key() {
        let cases: [(Kinematics, &str); 7] = [
            (
                Kinematics::TableTableAc {
                    pivot: [0.0, Real::NAN, 0.0],
                    a_min: -90.0,
                    a_max: 90.0,
                    c_min: 0.0,
                    c_max: 1.0,
                },
                "kinematics.pivot",
            ),
            (
                Kinematics::TableTableAc {
                    pivot: [0.0; 3],
                    a_min: -190.0,
                    a_max: 90.0,
                    c_min: 0.0,
                    c_max: 1.0,
                },
                "kinematics.a_min",
            ),
            (
                Kinematics::TableTableAc {
                    pivot: [0.0; 3],
                    a_min: 10.0,
                    a_max: 5.0,
                    c_min: 0.0,
                    c_max: 1.0,
                },
                "kinematics.a_max",
            ),
            (
                Kinematics::TableTableAc {
                    pivot: [0.0; 3],
                    a_min: -90.0,
                    a_max: 90.0,
                    c_min: 0.0,
                    c_max: -1.0,
                },
                "kinematics.c_max",
            ),
            (
                Kinematics::HeadHeadBc {
                    pivot_length: -1.0,
                    b_min: -90.0,
                    b_max: 90.0,
                    c_min: 0.0,
                    c_max: 1.0,
                },
                "kinematics.pivot_length",
            ),
            (
                Kinematics::HeadHeadBc {
                    pivot_length: 1.0,
                    b_min: -90.0,
                    b_max: Real::INFINITY,
                    c_min: 0.0,
                    c_max: 1.0,
                },
                "kinematics.b_max",
            ),
            (
                Kinematics::HeadHeadBc {
                    pivot_length: 1.0,
                    b_min: -90.0,
                    b_max: 90.0,
                    c_min: Real::NEG_INFINITY,
                    c_max: 1.0,
                },
                "kinematics.c_min",
            ),
        ];
        for (k, want) in cases {
            match k.validate() {
                Err(KinematicsError::Range { key, .. }) => assert_eq!(key, want, "{k:?}"),
                other => panic!("{k:?}: {other:?}"),
            }
        }
        assert_eq!(trunnion().validate(), Ok(()));
        assert_eq!(head(0.0).validate(), Ok(()));
        assert_eq!(trunnion().rotary_names(), ['A', 'C']);
        assert_eq!(head(0.0).rotary_names(), ['B', 'C']);
    }

    #[test]
    fn rotary_jump_is_the_largest_rotary_change() {
        let a = Pose {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            tilt: 10.0,
            turn: -170.0,
        };
        let b = Pose {
            x: 50.0,
            tilt: -5.0,
            turn: 170.0,
            ..a
        };
        assert_eq!(rotary_jump(&a, &b), 340.0);
        assert_eq!(rotary_jump(&a, &a), 0.0);
    }

    #[test]
    fn toml_tables_parse_and_unknown_keys_are_refused() {
        let k: Kinematics = toml::from_str(
            "type = \"table-table-ac\"\npivot = [110.0, 110.0, 0.0]\n\
             a_min = -90.0\na_max = 90.0\nc_min = -36000.0\nc_max = 36000.0\n",
        )
        .unwrap();
        assert_eq!(k, trunnion());
        let k: Kinematics = toml::from_str(
            "type = \"head-head-bc\"\npivot_length = 0.0\n\
             b_min = -90.0\nb_max = 90.0\nc_min = -36000.0\nc_max = 36000.0\n",
        )
        .unwrap();
        assert_eq!(k, head(0.0));
        assert!(toml::from_str::<Kinematics>(
            "type = \"head-head-bc\"\npivot_length = 0.0\npivot = [0.0, 0.0, 0.0]\n\
             b_min = -90.0\nb_max = 90.0\nc_min = 0.0\nc_max = 1.0\n",
        )
        .is_err());
        assert!(toml::from_str::<Kinematics>("type = \"table-table-bc\"\n").is_err());
    }
}
