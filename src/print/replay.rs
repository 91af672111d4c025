//! Replaying G-code text through a machine's kinematics into the
//! [`Move`]s the independent [`check`](crate::print::check) judges: roads
//! and travels in **part coordinates**, with the tool axis and the bead
//! height of every piece, plus what only the machine's axes show (rotary
//! limits, axis-reversal jumps within a road).
//!
//! The parser is its own, shared with neither emitter nor with
//! [`read_toolpath`](crate::gcode::read_toolpath), so that a test judging
//! the emitters' output through it checks them rather than repeats them.
//!
//! # Dialect
//!
//! * `G0`/`G1` with `X Y Z`, the machine's two rotary axes (`A C` or
//!   `B C`, [`Kinematics::rotary_names`]; none on a 3-axis machine), `E`
//!   and `F`. The two are treated alike: what makes a move a road is its
//!   `E`. `F` is read and ignored.
//! * `G90`/`G91` make `X Y Z`, the rotary axes **and `E`** absolute or
//!   relative; `M82`/`M83` only `E`.
//! * `G92` sets the logical position of the axes it names (all to 0 when it
//!   names none) without moving; positions are replayed in machine
//!   coordinates, the kinematics' frame.
//! * `G21` millimetres, `G20` inches (lengths and `E`; angles stay degrees).
//! * `G28` ends the current move and homes the axes it names (`X Y Z` when
//!   it names none; letters may stand without values): a homed linear axis
//!   is at an unknown place again (home differs between machines), a homed
//!   rotary axis at 0.
//! * `G2`/`G3` arcs are refused; any other command (`M104`, `G4`, `T0`,
//!   `M117 text…`) is skipped unparsed and counted in [`Replay::ignored`].
//!
//! Comments (`;` to the end of the line, `( … )`), a leading `N` line
//! number and a trailing `*` checksum are stripped; letters are
//! case-insensitive and numbers plain decimals. Several commands on one line
//! (`G90 G1 X1`) run in order and share the line's words. A word the
//! command does not take, a repeated word and a rotary letter the machine
//! has not are errors, as are axis words without a command: each would
//! silently move the replay away from the file.
//!
//! # Moves
//!
//! The linear axes' position is unknown until a move (or `G92`) names them;
//! the rotary axes start at 0 (a planar file for a 5-axis machine names
//! none). A move from an unknown position only sets it: no travel is
//! replayed from a guessed place, and a road from one is refused
//! ([`ReplayError::UnknownStart`]).
//!
//! A move that names an axis and raises `E` while the tip moves (in part
//! coordinates) or the rotary axes turn is *extruding*; consecutive ones
//! form one road [`Move`]. Its bead height over each `G1` is the one whose
//! [`bead_area`] at `bead_width` is
//! `ΔE · filament_area / (multiplier · length)`, the length being the tip's
//! path in part coordinates (refused when no height gives that area, or
//! when `E` falls while the tip moves). A move that raises `E` in place is
//! a prime: neither road nor travel. A move that names an axis without
//! raising `E` is a *travel*, even when it goes nowhere; consecutive ones
//! form one travel [`Move`]. A move of `E` alone that lowers it (a
//! retraction) is neither, but ends the road, as every travel does.
//!
//! **5-axis.** Each machine position goes through
//! [`Kinematics::forward`] to the tip and tool axis in part coordinates. A
//! move that turns a rotary axis interpolates every axis linearly in
//! machine (joint) space, which moves the tip along a curve in part
//! coordinates: it is replayed as pieces of at most [`ROTARY_STEP_DEG`] of
//! rotary change and [`LINEAR_STEP_MM`] of tip travel, so the checker
//! samples the curve. Every named rotary value is compared with the
//! kinematics' limits ([`Replay::axis_limit_violations`]); a rotary change
//! of more than `jump_limit` within one extruding move is a reversal (the
//! machine flips the part or head while the bead is laid,
//! [`Replay::reversals`]).

use crate::print::check::Move;
use crate::print::kinematics::{rotary_jump, Kinematics, KinematicsError, Pose};
use crate::print::nonplanar::{bead_area, bead_height};
use crate::{Real, Vec3};
use serde::Serialize;
use thiserror::Error;

/// Largest rotary change (degrees) of one replayed piece of a move that
/// turns a rotary axis.
pub const ROTARY_STEP_DEG: Real = 1.0;

/// Largest tip travel (mm, part coordinates) of one replayed piece of a
/// move that turns a rotary axis; also the linear axes' change per piece.
pub const LINEAR_STEP_MM: Real = 0.5;

/// Most pieces one move is replayed as (a turn of tens of thousands of
/// degrees is replayed more coarsely rather than exhausting memory).
pub const MAX_PIECES_PER_MOVE: usize = 10_000;

/// Most points a replay holds (48 bytes each): a file asking for more is
/// refused ([`ReplayError::TooLarge`]).
pub const MAX_POINTS: usize = 20_000_000;

/// A rotary value this far (degrees) beyond a limit still counts as within
/// it: G-code writes angles to 3 decimals, so a pose clamped onto a limit
/// may be written half a thousandth beyond it.
pub const LIMIT_SLACK_DEG: Real = 1e-3;

/// A tip that moves less than this (mm) has not moved.
pub const MIN_MOVE_MM: Real = 1e-9;

/// Half the last place of an `E` word written to 5 decimals (mm of
/// filament): what rounding may have added to a move's extrusion.
const E_ROUNDING: Real = 5e-6;

/// What rounding each of X, Y, Z to 3 decimals may have taken from a
/// move's length (mm): half the last place, along the diagonal.
const XYZ_ROUNDING: Real = 0.5e-3 * 1.732_050_807_568_877_2;

/// Largest linear position (mm, either sign) a file may command: a
/// kilometre, far beyond any printer, so that no length overflows.
pub const MAX_POSITION_MM: Real = 1e6;

/// Largest rotary position (degrees, either sign) a file may command.
pub const MAX_ANGLE_DEG: Real = 1e7;

/// A usual `jump_limit` (degrees): no well-formed road turns a rotary axis
/// this much in one move.
pub const DEFAULT_JUMP_LIMIT_DEG: Real = 30.0;

/// Longest piece of source text quoted in an error.
const MAX_QUOTE: usize = 80;

/// Millimetres per inch.
const MM_PER_INCH: Real = 25.4;

/// A rotary axis commanded outside the kinematics' limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AxisViolation {
    /// 1-based line number.
    pub line: usize,
    /// The axis letter (`A`, `B` or `C`).
    pub axis: char,
    /// The machine value commanded (degrees).
    pub value: Real,
    /// The axis's limits `[min, max]` (degrees).
    pub limits: [Real; 2],
}

/// A rotary change of more than the jump limit within one extruding move:
/// the machine flips while the bead is laid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reversal {
    /// 1-based line number of the move.
    pub line: usize,
    /// The axis that turned most (`A`, `B` or `C`).
    pub axis: char,
    /// Its change (degrees).
    pub jump: Real,
}

/// What [`replay`] found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Replay {
    /// Roads and travels in file order, in part coordinates (each with at
    /// least two points; tool axes empty on a 3-axis machine; a road's
    /// heights from its `E`).
    pub moves: Vec<Move>,
    /// `G0`/`G1` moves that laid material.
    pub extruding_moves: usize,
    /// `G0`/`G1` moves that named an axis without laying material
    /// (including those that only set an unknown position).
    pub travel_moves: usize,
    /// Commands skipped (whole lines, or lines without a command).
    pub ignored: usize,
    /// Rotary values commanded outside the limits, in file order.
    pub axis_limit_violations: Vec<AxisViolation>,
    /// Largest rotary change within one extruding move (degrees).
    pub max_rotary_step: Real,
    /// Rotary changes of more than the jump limit within an extruding
    /// move, in file order.
    pub reversals: Vec<Reversal>,
}

impl Replay {
    /// Road moves.
    pub fn roads(&self) -> usize {
        self.moves.iter().filter(|m| m.extruding).count()
    }

    /// Travel moves.
    pub fn travels(&self) -> usize {
        self.moves.iter().filter(|m| !m.extruding).count()
    }

    /// Tip path length of the roads (`true`) or travels (`false`) (mm).
    pub fn length(&self, extruding: bool) -> Real {
        self.moves
            .iter()
            .filter(|m| m.extruding == extruding)
            .flat_map(|m| m.points.windows(2))
            .map(|w| (w[1] - w[0]).length())
            .sum()
    }

    /// Thinnest and thickest bead of the roads (mm), `None` without any.
    pub fn bead_heights(&self) -> Option<[Real; 2]> {
        let mut it = self
            .moves
            .iter()
            .filter(|m| m.extruding)
            .flat_map(|m| m.heights.iter().copied());
        let first = it.next()?;
        Some(it.fold([first, first], |[lo, hi], h| [lo.min(h), hi.max(h)]))
    }

    /// The road-length-weighted mean bead height (mm), `None` without a
    /// road of positive length.
    pub fn mean_bead_height(&self) -> Option<Real> {
        let (mut sum, mut len) = (0.0, 0.0);
        for m in self.moves.iter().filter(|m| m.extruding) {
            for (w, h) in m.points.windows(2).zip(&m.heights) {
                let l = (w[1] - w[0]).length();
                sum += h * l;
                len += l;
            }
        }
        (len > 0.0).then(|| sum / len)
    }
}

/// Why G-code could not be replayed. Every variant about the text carries
/// the 1-based line number and the line without its comments (shortened
/// to 80 characters).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReplayError {
    /// An argument of [`replay`] out of its range.
    #[error("{name} must be {range}, got {value}")]
    Setting {
        /// The argument.
        name: &'static str,
        /// What it must be.
        range: &'static str,
        /// The value given.
        value: Real,
    },
    /// The kinematics are invalid.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// A word that is not a letter and a decimal number (a missing value, a
    /// stray character, `X1.2.3`, `Xnan`).
    #[error("line {line}: bad word {word:?} in {text:?}")]
    BadWord {
        /// 1-based line number.
        line: usize,
        /// The word as written.
        word: String,
        /// The line.
        text: String,
    },
    /// A value too large to represent, or a position that overflows.
    #[error("line {line}: {word:?} gives a position that is not finite in {text:?}")]
    NonFinite {
        /// 1-based line number.
        line: usize,
        /// The word as written.
        word: String,
        /// The line.
        text: String,
    },
    /// A position beyond [`MAX_POSITION_MM`] or [`MAX_ANGLE_DEG`].
    #[error(
        "line {line}: {word:?} gives a position beyond ±{MAX_POSITION_MM} mm or \
         ±{MAX_ANGLE_DEG}° in {text:?}"
    )]
    OutOfRange {
        /// 1-based line number.
        line: usize,
        /// The word as written.
        word: String,
        /// The line.
        text: String,
    },
    /// A word the line's commands do not take (or a command besides a
    /// motion one that this replay does not run).
    #[error("line {line}: unexpected word {word:?} in {text:?}")]
    UnknownWord {
        /// 1-based line number.
        line: usize,
        /// The word as written.
        word: String,
        /// The line.
        text: String,
    },
    /// A rotary letter the machine does not have.
    #[error(
        "line {line}: {letter} is not an axis of this machine (rotary axes: {axes}) in {text:?}"
    )]
    NotAnAxis {
        /// 1-based line number.
        line: usize,
        /// The letter.
        letter: char,
        /// The machine's rotary axes (`A, C`, `B, C` or `none`).
        axes: String,
        /// The line.
        text: String,
    },
    /// A word given twice on one line.
    #[error("line {line}: {letter} given twice in {text:?}")]
    Repeated {
        /// 1-based line number.
        line: usize,
        /// The letter.
        letter: char,
        /// The line.
        text: String,
    },
    /// A `G2`/`G3` arc.
    #[error("line {line}: arcs (G2/G3) are not supported: {text:?}")]
    Arc {
        /// 1-based line number.
        line: usize,
        /// The line.
        text: String,
    },
    /// Axis words without a `G0`/`G1` (modal motion), which this replay
    /// refuses rather than guess.
    #[error("line {line}: axis words without a G0/G1 command in {text:?}")]
    NoCommand {
        /// 1-based line number.
        line: usize,
        /// The line.
        text: String,
    },
    /// `E` falls while the tip moves.
    #[error("line {line}: E falls by {retract} mm while the tip moves in {text:?}")]
    NegativeExtrusion {
        /// 1-based line number.
        line: usize,
        /// How much it falls (mm of filament).
        retract: Real,
        /// The line.
        text: String,
    },
    /// No bead height of the given width has the cross-section the move's
    /// `E` gives.
    #[error(
        "line {line}: E gives a bead cross-section of {area:.4} mm², more than the {max_area:.4} mm² \
         a {width} mm wide bead can have, in {text:?}"
    )]
    NoHeight {
        /// 1-based line number.
        line: usize,
        /// The cross-section (mm²).
        area: Real,
        /// The largest cross-section at this width (mm²).
        max_area: Real,
        /// The bead width (mm).
        width: Real,
        /// The line.
        text: String,
    },
    /// An extruding move from a position no move has set.
    #[error("line {line}: extrudes from a position no move has set (X, Y and Z) in {text:?}")]
    UnknownStart {
        /// 1-based line number.
        line: usize,
        /// The line.
        text: String,
    },
    /// The replay would hold more than [`MAX_POINTS`] points.
    #[error("line {line}: the replay would hold more than {max} points")]
    TooLarge {
        /// 1-based line number.
        line: usize,
        /// [`MAX_POINTS`].
        max: usize,
    },
}

/// Replays G-code `text` (see the [module docs](self)) on a machine with
/// `kinematics` (`None`: 3-axis, tip = `X Y Z`, tool axis +Z), beads
/// `bead_width` wide from filament `filament_diameter` thick with the
/// extrusion `multiplier`, reporting rotary changes of more than
/// `jump_limit` degrees within a road. Never panics.
///
/// # Errors
///
/// [`ReplayError::Setting`] for a non-positive or non-finite argument,
/// [`ReplayError::Kinematics`] for invalid kinematics, and the other
/// variants, each naming the line, for text this replay refuses.
pub fn replay(
    text: &str,
    kinematics: Option<&Kinematics>,
    bead_width: Real,
    filament_diameter: Real,
    multiplier: Real,
    jump_limit: Real,
) -> Result<Replay, ReplayError> {
    for (name, value) in [
        ("bead_width", bead_width),
        ("filament_diameter", filament_diameter),
        ("multiplier", multiplier),
        ("jump_limit", jump_limit),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(ReplayError::Setting {
                name,
                range: "finite and > 0",
                value,
            });
        }
    }
    if let Some(k) = kinematics {
        k.validate()?;
    }
    let mut m = Machine::new(
        kinematics,
        bead_width,
        std::f64::consts::FRAC_PI_4 * filament_diameter * filament_diameter,
        multiplier,
        jump_limit,
    );
    for (i, raw) in text.lines().enumerate() {
        m.line(raw, i + 1)?;
    }
    m.close();
    Ok(m.out)
}

/// Axis indices into a machine position: X, Y, Z, tilt, turn.
const TILT: usize = 3;
const TURN: usize = 4;

/// The move being built.
struct Open {
    m: Move,
    /// Per segment; `None` where the tip did not move (filled from the
    /// neighbours when the road closes).
    heights: Vec<Option<Real>>,
}

/// The replay's state.
struct Machine<'k> {
    kin: Option<&'k Kinematics>,
    /// Machine position: X, Y, Z (mm), tilt, turn (degrees).
    pos: [Real; 5],
    /// Whether each axis's position is known.
    known: [bool; 5],
    /// Machine minus logical position per axis (`G92`).
    offset: [Real; 5],
    /// Logical extruder position (mm).
    e: Real,
    /// Millimetres per input unit.
    unit: Real,
    relative_xyz: bool,
    relative_e: bool,
    width: Real,
    filament_area: Real,
    multiplier: Real,
    jump_limit: Real,
    open: Option<Open>,
    points: usize,
    out: Replay,
}

/// A word: its letter (upper case), its text and its value (`None`: a bare
/// letter, which only `G28` takes).
#[derive(Debug, Clone, Copy)]
struct Word<'a> {
    letter: char,
    text: &'a str,
    value: Option<Real>,
}

/// `s` shortened to [`MAX_QUOTE`] characters.
fn quote(s: &str) -> String {
    let s = s.trim();
    match s.char_indices().nth(MAX_QUOTE) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s.to_owned(),
    }
}

/// The line without comments (`;…`, `(…)`) and checksum (`*…`).
fn strip(raw: &str) -> String {
    let mut out = String::with_capacity(raw.len());
    let mut in_paren = false;
    for c in raw.chars() {
        match c {
            ';' | '*' if !in_paren => break,
            '(' => in_paren = true,
            ')' if in_paren => in_paren = false,
            _ if !in_paren => out.push(c),
            _ => {}
        }
    }
    out
}

/// The words of a stripped line; `Err` with the offending text.
fn words(clean: &str) -> Vec<Result<Word<'_>, &str>> {
    let b = clean.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_whitespace() {
            i += 1;
            continue;
        }
        let start = i;
        if !b[i].is_ascii_alphabetic() {
            // Up to the next whitespace, on a character boundary.
            let end = clean[i..]
                .find(char::is_whitespace)
                .map_or(clean.len(), |k| i + k);
            out.push(Err(&clean[start..end]));
            i = end;
            continue;
        }
        let letter = (b[i] as char).to_ascii_uppercase();
        i += 1;
        while i < b.len() && b[i] == b' ' {
            i += 1;
        }
        let num = i;
        while i < b.len() && matches!(b[i], b'0'..=b'9' | b'.' | b'+' | b'-') {
            i += 1;
        }
        let value = if i > num {
            match clean[num..i].parse::<Real>() {
                Ok(v) => Some(v),
                Err(_) => {
                    out.push(Err(&clean[start..i]));
                    continue;
                }
            }
        } else {
            None
        };
        out.push(Ok(Word {
            letter,
            text: clean[start..i].trim_end(),
            value,
        }));
    }
    out
}

/// The integer code of a command word (`G1` → 1); `None` for `G1.5`.
fn code(v: Real) -> Option<u32> {
    ((0.0..=1e6).contains(&v) && v.fract() == 0.0).then_some(v as u32)
}

/// The commands this replay runs.
fn handled(letter: char, value: Real) -> bool {
    matches!(
        (letter, code(value)),
        ('G', Some(0 | 1 | 2 | 3 | 20 | 21 | 28 | 90 | 91 | 92)) | ('M', Some(82 | 83))
    )
}

impl<'k> Machine<'k> {
    fn new(
        kin: Option<&'k Kinematics>,
        width: Real,
        filament_area: Real,
        multiplier: Real,
        jump_limit: Real,
    ) -> Self {
        Self {
            kin,
            pos: [0.0; 5],
            known: [false, false, false, true, true],
            offset: [0.0; 5],
            e: 0.0,
            unit: 1.0,
            relative_xyz: false,
            relative_e: false,
            width,
            filament_area,
            multiplier,
            jump_limit,
            open: None,
            points: 0,
            out: Replay::default(),
        }
    }

    /// The axis index of a letter, or why it is not one.
    fn axis(&self, letter: char) -> Option<usize> {
        match letter {
            'X' => Some(0),
            'Y' => Some(1),
            'Z' => Some(2),
            _ => {
                let names = self.kin.map(|k| k.rotary_names())?;
                if letter == names[0] {
                    Some(TILT)
                } else if letter == names[1] {
                    Some(TURN)
                } else {
                    None
                }
            }
        }
    }

    fn axes_text(&self) -> String {
        self.kin.map_or("none".to_owned(), |k| {
            let [a, c] = k.rotary_names();
            format!("{a}, {c}")
        })
    }

    fn line(&mut self, raw: &str, line: usize) -> Result<(), ReplayError> {
        let clean = strip(raw);
        let text = || quote(&clean);
        let all = words(&clean);
        // A leading line number is not a command.
        let body: Vec<_> = all
            .iter()
            .skip_while(|w| matches!(w, Ok(w) if w.letter == 'N'))
            .copied()
            .collect();
        let Some(first) = body.first() else {
            return Ok(());
        };
        let first = match first {
            Ok(w) if matches!(w.letter, 'G' | 'M' | 'T') => *w,
            _ => {
                // No command: refuse axis words (modal motion), skip the
                // rest (`%`, stray text).
                let motion = body.iter().any(|w| {
                    matches!(w, Ok(w) if matches!(w.letter, 'X' | 'Y' | 'Z' | 'A' | 'B' | 'C' | 'E'))
                });
                if motion {
                    return Err(ReplayError::NoCommand { line, text: text() });
                }
                self.out.ignored += 1;
                return Ok(());
            }
        };
        match first.value {
            Some(v) if first.letter == 'G' && matches!(code(v), Some(2 | 3)) => {
                return Err(ReplayError::Arc { line, text: text() })
            }
            Some(v) if handled(first.letter, v) => {}
            Some(_) => {
                // Not ours: its arguments may be free text (`M117`).
                self.out.ignored += 1;
                return Ok(());
            }
            None => {
                return Err(ReplayError::BadWord {
                    line,
                    word: first.text.to_owned(),
                    text: text(),
                })
            }
        }
        let homing = body
            .iter()
            .any(|w| matches!(w, Ok(w) if w.letter == 'G' && w.value.and_then(code) == Some(28)));
        let mut commands = Vec::new();
        let mut params: Vec<(char, Real, &str)> = Vec::new();
        for w in body {
            let w = w.map_err(|word| ReplayError::BadWord {
                line,
                word: word.to_owned(),
                text: text(),
            })?;
            let value = match w.value {
                Some(v) if v.is_finite() => v,
                Some(_) => {
                    return Err(ReplayError::NonFinite {
                        line,
                        word: w.text.to_owned(),
                        text: text(),
                    })
                }
                None if homing && matches!(w.letter, 'X' | 'Y' | 'Z' | 'A' | 'B' | 'C') => 0.0,
                None => {
                    return Err(ReplayError::BadWord {
                        line,
                        word: w.text.to_owned(),
                        text: text(),
                    })
                }
            };
            match w.letter {
                'G' | 'M' => {
                    if !handled(w.letter, value) {
                        return Err(ReplayError::UnknownWord {
                            line,
                            word: w.text.to_owned(),
                            text: text(),
                        });
                    }
                    commands.push((w.letter, value));
                }
                'X' | 'Y' | 'Z' | 'E' | 'F' => params.push((w.letter, value, w.text)),
                'A' | 'B' | 'C' => {
                    if self.axis(w.letter).is_none() {
                        return Err(ReplayError::NotAnAxis {
                            line,
                            letter: w.letter,
                            axes: self.axes_text(),
                            text: text(),
                        });
                    }
                    params.push((w.letter, value, w.text));
                }
                _ => {
                    return Err(ReplayError::UnknownWord {
                        line,
                        word: w.text.to_owned(),
                        text: text(),
                    })
                }
            }
        }
        for (k, p) in params.iter().enumerate() {
            if params[..k].iter().any(|q| q.0 == p.0) {
                return Err(ReplayError::Repeated {
                    line,
                    letter: p.0,
                    text: text(),
                });
            }
        }
        for (letter, value) in commands {
            match (letter, code(value)) {
                ('G', Some(0 | 1)) => self.linear(&params, line, &clean)?,
                ('G', Some(2 | 3)) => return Err(ReplayError::Arc { line, text: text() }),
                ('G', Some(20)) => self.unit = MM_PER_INCH,
                ('G', Some(21)) => self.unit = 1.0,
                ('G', Some(28)) => self.home(&params),
                ('G', Some(90)) => (self.relative_xyz, self.relative_e) = (false, false),
                ('G', Some(91)) => (self.relative_xyz, self.relative_e) = (true, true),
                ('G', Some(92)) => self.set_position(&params, line, &clean)?,
                ('M', Some(82)) => self.relative_e = false,
                ('M', Some(83)) => self.relative_e = true,
                _ => self.out.ignored += 1,
            }
        }
        Ok(())
    }

    /// The value of a word in machine units (mm for lengths and `E`).
    fn scale(&self, letter: char, v: Real) -> Real {
        if matches!(letter, 'A' | 'B' | 'C') {
            v
        } else {
            v * self.unit
        }
    }

    fn all_known(&self) -> bool {
        self.known.iter().all(|&k| k)
    }

    /// Tip and tool axis (part coordinates) of a machine position.
    fn forward(&self, p: &[Real; 5]) -> (Vec3, Vec3) {
        match self.kin {
            None => (Vec3::new(p[0], p[1], p[2]), Vec3::Z),
            Some(k) => k.forward(&pose(p)),
        }
    }

    /// The tip and axis along the joint-space move `from → to`, excluding
    /// `from`'s, ending at `to`'s: one point for a move that turns no
    /// rotary axis (the tip's path is then straight), else pieces of at
    /// most [`ROTARY_STEP_DEG`] and [`LINEAR_STEP_MM`].
    fn path(&self, from: &[Real; 5], to: &[Real; 5]) -> Vec<(Vec3, Vec3)> {
        let rot = (to[TILT] - from[TILT])
            .abs()
            .max((to[TURN] - from[TURN]).abs());
        if self.kin.is_none() || rot == 0.0 {
            return vec![self.forward(to)];
        }
        let lin = Vec3::new(to[0] - from[0], to[1] - from[1], to[2] - from[2]).length();
        let pieces = |n: Real| (n.ceil().max(1.0) as usize).min(MAX_PIECES_PER_MOVE);
        let at = |n: usize| -> Vec<(Vec3, Vec3)> {
            (1..=n)
                .map(|k| {
                    let t = k as Real / n as Real;
                    let mut q = [0.0; 5];
                    for i in 0..5 {
                        q[i] = from[i] + (to[i] - from[i]) * t;
                    }
                    if k == n {
                        q = *to;
                    }
                    self.forward(&q)
                })
                .collect()
        };
        let n = pieces((rot / ROTARY_STEP_DEG).max(lin / LINEAR_STEP_MM));
        let pts = at(n);
        // The tip may sweep far from a pivot: refine once so that no piece
        // is longer than the step.
        let mut prev = self.forward(from).0;
        let mut longest: Real = 0.0;
        for (q, _) in &pts {
            longest = longest.max((*q - prev).length());
            prev = *q;
        }
        if longest > LINEAR_STEP_MM && n < MAX_PIECES_PER_MOVE {
            at(pieces(n as Real * longest / LINEAR_STEP_MM))
        } else {
            pts
        }
    }

    /// Closes the open move (kept when it has two points or more).
    fn close(&mut self) {
        let Some(Open { mut m, heights }) = self.open.take() else {
            return;
        };
        if m.points.len() < 2 {
            return;
        }
        if m.extruding {
            // Where the tip turned in place, the height of the nearest
            // piece before (or after) it; none at all: the nominal bead.
            let first = heights.iter().flatten().next().copied();
            m.heights = match first {
                None => Vec::new(),
                Some(f) => {
                    let mut last = f;
                    heights
                        .iter()
                        .map(|h| {
                            if let Some(h) = h {
                                last = *h;
                            }
                            last
                        })
                        .collect()
                }
            };
        }
        self.out.moves.push(m);
    }

    /// Makes the open move a road (`extruding`) or travel starting at the
    /// tip `(p, n)`.
    fn open_as(&mut self, extruding: bool, p: Vec3, n: Vec3) {
        if self
            .open
            .as_ref()
            .is_some_and(|o| o.m.extruding == extruding)
        {
            return;
        }
        self.close();
        let three_axis = self.kin.is_none();
        self.open = Some(Open {
            m: Move {
                points: vec![p],
                axes: if three_axis { Vec::new() } else { vec![n] },
                heights: Vec::new(),
                extruding,
            },
            heights: Vec::new(),
        });
    }

    fn linear(
        &mut self,
        params: &[(char, Real, &str)],
        line: usize,
        clean: &str,
    ) -> Result<(), ReplayError> {
        let non_finite = |word: &str| ReplayError::NonFinite {
            line,
            word: word.to_owned(),
            text: quote(clean),
        };
        let mut target = self.pos;
        let mut named = [false; 5];
        let mut de = 0.0;
        let mut e = self.e;
        for &(letter, v, word) in params {
            let v = self.scale(letter, v);
            if letter == 'E' {
                let new = if self.relative_e { e + v } else { v };
                if !new.is_finite() {
                    return Err(non_finite(word));
                }
                de = new - e;
                e = new;
            } else if let Some(i) = self.axis(letter) {
                target[i] = if self.relative_xyz {
                    self.pos[i] + v
                } else {
                    v + self.offset[i]
                };
                if !target[i].is_finite() {
                    return Err(non_finite(word));
                }
                if !in_range(i, target[i]) {
                    return Err(ReplayError::OutOfRange {
                        line,
                        word: word.to_owned(),
                        text: quote(clean),
                    });
                }
                named[i] = true;
            }
        }
        if !de.is_finite() {
            return Err(non_finite("E"));
        }
        self.e = e;
        if !named.iter().any(|&n| n) {
            if de < 0.0 {
                // A retraction ends the road.
                self.close();
            }
            return Ok(());
        }
        if let Some(k) = self.kin {
            let names = k.rotary_names();
            for (i, limits) in [(TILT, k.tilt_limits()), (TURN, k.turn_limits())] {
                let v = target[i];
                if named[i] && (v < limits[0] - LIMIT_SLACK_DEG || v > limits[1] + LIMIT_SLACK_DEG)
                {
                    self.out.axis_limit_violations.push(AxisViolation {
                        line,
                        axis: names[i - TILT],
                        value: v,
                        limits,
                    });
                }
            }
        }
        let from = self.pos;
        let was_known = self.all_known();
        if !self.relative_xyz {
            for (known, named) in self.known.iter_mut().zip(named) {
                *known |= named;
            }
        }
        self.pos = target;
        if !was_known {
            if de > 0.0 {
                return Err(ReplayError::UnknownStart {
                    line,
                    text: quote(clean),
                });
            }
            // Only sets the position: nothing replayed from a guess.
            self.close();
            self.out.travel_moves += 1;
            return Ok(());
        }
        let (p0, n0) = self.forward(&from);
        let pts = self.path(&from, &target);
        if let Some((q, _)) = pts.iter().find(|(q, n)| !(q.is_finite() && n.is_finite())) {
            return Err(non_finite(&format!("{q}")));
        }
        let length: Real = std::iter::once(p0)
            .chain(pts.iter().map(|(q, _)| *q))
            .collect::<Vec<_>>()
            .windows(2)
            .map(|w| (w[1] - w[0]).length())
            .sum();
        let jump = rotary_jump(&pose(&from), &pose(&target));
        let moved = length > MIN_MOVE_MM || jump > 0.0;
        let extruding = de > 0.0;
        if de > 0.0 && !moved {
            // A prime in place.
            return Ok(());
        }
        if de < 0.0 {
            if moved {
                return Err(ReplayError::NegativeExtrusion {
                    line,
                    retract: -de,
                    text: quote(clean),
                });
            }
            self.close();
            return Ok(());
        }
        self.points += pts.len();
        if self.points > MAX_POINTS {
            return Err(ReplayError::TooLarge {
                line,
                max: MAX_POINTS,
            });
        }
        let height = if extruding && length > MIN_MOVE_MM {
            let area = de * self.filament_area / (self.multiplier * length);
            // The same move as rounded by the file's words (5 decimals of
            // E, 3 of each coordinate), read the most favourable way: a
            // short move's cross-section is mostly rounding.
            let rounded = (de - E_ROUNDING).max(0.0) * self.filament_area
                / (self.multiplier * (length + XYZ_ROUNDING));
            match bead_height(self.width, area).or_else(|| bead_height(self.width, rounded)) {
                Some(h) if h.is_finite() => Some(h),
                _ => {
                    let k = 1.0 - std::f64::consts::FRAC_PI_4;
                    return Err(ReplayError::NoHeight {
                        line,
                        area,
                        max_area: bead_area(self.width, self.width / (2.0 * k)),
                        width: self.width,
                        text: quote(clean),
                    });
                }
            }
        } else {
            None
        };
        if extruding {
            self.out.extruding_moves += 1;
            self.out.max_rotary_step = self.out.max_rotary_step.max(jump);
            if jump > self.jump_limit {
                let names = self.kin.map_or(['A', 'C'], |k| k.rotary_names());
                let tilt = (target[TILT] - from[TILT]).abs();
                let turn = (target[TURN] - from[TURN]).abs();
                self.out.reversals.push(Reversal {
                    line,
                    axis: if tilt >= turn { names[0] } else { names[1] },
                    jump,
                });
            }
        } else {
            self.out.travel_moves += 1;
        }
        self.open_as(extruding, p0, n0);
        let three_axis = self.kin.is_none();
        if let Some(open) = self.open.as_mut() {
            for (q, n) in pts {
                let last = open.m.points.last().copied().unwrap_or(q);
                let last_n = open.m.axes.last().copied().unwrap_or(n);
                if (q - last).length() <= MIN_MOVE_MM && (n - last_n).length() <= 1e-12 {
                    continue;
                }
                open.m.points.push(q);
                if !three_axis {
                    open.m.axes.push(n);
                }
                if extruding {
                    open.heights.push(height);
                }
            }
        }
        Ok(())
    }

    fn home(&mut self, params: &[(char, Real, &str)]) {
        self.close();
        let named: Vec<usize> = params
            .iter()
            .filter_map(|&(l, _, _)| self.axis(l))
            .collect();
        let axes = if named.is_empty() {
            vec![0, 1, 2]
        } else {
            named
        };
        for i in axes {
            self.pos[i] = 0.0;
            self.offset[i] = 0.0;
            self.known[i] = i >= TILT;
        }
    }

    fn set_position(
        &mut self,
        params: &[(char, Real, &str)],
        line: usize,
        clean: &str,
    ) -> Result<(), ReplayError> {
        let named: Vec<(char, Real, &str)> = if params.iter().any(|p| p.0 != 'F') {
            params.iter().copied().filter(|p| p.0 != 'F').collect()
        } else {
            // No axis: all of them to 0.
            let mut all = vec![
                ('X', 0.0, "X"),
                ('Y', 0.0, "Y"),
                ('Z', 0.0, "Z"),
                ('E', 0.0, "E"),
            ];
            if let Some(k) = self.kin {
                let [a, c] = k.rotary_names();
                all.extend([(a, 0.0, if a == 'A' { "A" } else { "B" }), (c, 0.0, "C")]);
            }
            all
        };
        for (letter, v, word) in named {
            let v = self.scale(letter, v);
            if letter == 'E' {
                self.e = v;
                continue;
            }
            let Some(i) = self.axis(letter) else {
                continue;
            };
            if !in_range(i, v) {
                return Err(ReplayError::OutOfRange {
                    line,
                    word: word.to_owned(),
                    text: quote(clean),
                });
            }
            if self.known[i] {
                self.offset[i] = self.pos[i] - v;
                if !self.offset[i].is_finite() {
                    return Err(ReplayError::NonFinite {
                        line,
                        word: word.to_owned(),
                        text: quote(clean),
                    });
                }
            } else {
                // An unknown axis: the file defines where it is.
                (self.pos[i], self.offset[i], self.known[i]) = (v, 0.0, true);
            }
        }
        Ok(())
    }
}

/// Whether `v` is within [`MAX_POSITION_MM`] (linear axis `i`) or
/// [`MAX_ANGLE_DEG`] (rotary).
fn in_range(i: usize, v: Real) -> bool {
    let max = if i >= TILT {
        MAX_ANGLE_DEG
    } else {
        MAX_POSITION_MM
    };
    v.abs() <= max
}

fn pose(p: &[Real; 5]) -> Pose {
    Pose {
        x: p[0],
        y: p[1],
        z: p[2],
        tilt: p[TILT],
        turn: p[TURN],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::print::printer::PrinterProfile;
    use std::fmt::Write as _;

    const W: Real = 0.7;
    const FILAMENT: Real = 1.75;

    /// E for a bead `h` high over `len` mm (multiplier 1): the oracle.
    fn e_of(h: Real, len: Real) -> Real {
        bead_area(W, h) * len / (std::f64::consts::FRAC_PI_4 * FILAMENT * FILAMENT)
    }

    fn three_axis(text: &str) -> Result<Replay, ReplayError> {
        replay(text, None, W, FILAMENT, 1.0, DEFAULT_JUMP_LIMIT_DEG)
    }

    fn ac() -> Kinematics {
        PrinterProfile::builtin("generic-5axis-ac")
            .unwrap()
            .kinematics
            .unwrap()
    }

    fn bc() -> Kinematics {
        Kinematics::HeadHeadBc {
            pivot_length: 60.0,
            b_min: -90.0,
            b_max: 90.0,
            c_min: -36000.0,
            c_max: 36000.0,
        }
    }

    fn five_axis(text: &str, k: &Kinematics) -> Result<Replay, ReplayError> {
        replay(text, Some(k), W, FILAMENT, 1.0, DEFAULT_JUMP_LIMIT_DEG)
    }

    fn close(a: Vec3, b: [Real; 3], tol: Real) -> bool {
        (a - Vec3::from(b)).length() < tol
    }

    /// Two roads (relative E, then absolute E after `M82`) with a retract,
    /// a lifted travel and an unretract between them: the moves, the bead
    /// heights `bead_area` gives back and the counts.
    #[test]
    fn a_three_axis_snippet_gives_its_roads_travel_and_heights() {
        let text = format!(
            "G21 ; mm\nG90\nM83\nG92 E0\nG0 X0 Y0 Z0.3 F6000\n\
             G1 X10 Y0 E{:.9} F1200\nG1 X10 Y5 E{:.9}\nG1 E-0.8 F2100 ; retract\n\
             G0 Z0.6\nG0 X0 Y5\nG0 Z0.3\nG1 E0.8 ; unretract\nM82\nG92 E0\n\
             G1 X0 Y10 E{:.9}\nG1 X5 Y10 E{:.9}\nM107 ; fan off\n",
            e_of(0.3, 10.0),
            e_of(0.25, 5.0),
            e_of(0.3, 5.0),
            e_of(0.3, 5.0) + e_of(0.35, 5.0),
        );
        let r = three_axis(&text).unwrap();
        assert_eq!(r.moves.len(), 3, "{:?}", r.moves);
        let [a, t, b] = [&r.moves[0], &r.moves[1], &r.moves[2]];
        assert!(a.extruding && !t.extruding && b.extruding);
        let pts = |m: &Move| m.points.iter().map(|p| p.to_array()).collect::<Vec<_>>();
        assert_eq!(
            pts(a),
            [[0.0, 0.0, 0.3], [10.0, 0.0, 0.3], [10.0, 5.0, 0.3]]
        );
        assert_eq!(
            pts(t),
            [
                [10.0, 5.0, 0.3],
                [10.0, 5.0, 0.6],
                [0.0, 5.0, 0.6],
                [0.0, 5.0, 0.3]
            ]
        );
        assert_eq!(
            pts(b),
            [[0.0, 5.0, 0.3], [0.0, 10.0, 0.3], [5.0, 10.0, 0.3]]
        );
        for (m, want) in [(a, [0.3, 0.25]), (b, [0.3, 0.35])] {
            assert_eq!(m.heights.len(), 2);
            for (h, w) in m.heights.iter().zip(want) {
                assert!((h - w).abs() < 1e-6, "{:?} vs {want:?}", m.heights);
            }
            assert!(m.axes.is_empty(), "3-axis: +Z throughout");
        }
        assert!(t.heights.is_empty());
        // The first G0 only sets the unknown start; three travels follow.
        assert_eq!((r.extruding_moves, r.travel_moves, r.ignored), (4, 4, 1));
        assert!(r.axis_limit_violations.is_empty() && r.reversals.is_empty());
        assert_eq!(r.max_rotary_step, 0.0);
        assert_eq!((r.roads(), r.travels()), (2, 1));
        assert!((r.length(true) - 25.0).abs() < 1e-12);
        assert!((r.length(false) - 10.6).abs() < 1e-12);
        let [lo, hi] = r.bead_heights().unwrap();
        assert!((lo - 0.25).abs() < 1e-6 && (hi - 0.35).abs() < 1e-6);
    }

    /// A retraction, and a travel that goes nowhere, each break a road; a
    /// prime in place and `G92 E` do not; `G91` moves relatively, `G92 X`
    /// shifts the logical origin, `G20` reads inches.
    #[test]
    fn retractions_and_null_travels_break_roads_and_primes_do_not() {
        let e = e_of(0.3, 1.0);
        let text = format!(
            "G0 X0 Y0 Z0.3\nM83\nG1 X1 E{e:.9}\nG1 E0.01 ; prime\nG92 E5\n\
             G1 X2 E{e:.9}\nG1 E-0.5\nG1 E0.5\nG1 X3 E{e:.9}\nG0 X3\nG1 X4 E{e:.9}\n\
             G91\nG1 X1 E{e:.9}\nG90\nG92 X0\nG0 X1 Y0\nG20\nG0 X1\n"
        );
        let r = three_axis(&text).unwrap();
        let roads: Vec<Vec<[Real; 3]>> = r
            .moves
            .iter()
            .filter(|m| m.extruding)
            .map(|m| m.points.iter().map(|p| p.to_array()).collect())
            .collect();
        assert_eq!(
            roads,
            [
                vec![[0.0, 0.0, 0.3], [1.0, 0.0, 0.3], [2.0, 0.0, 0.3]],
                vec![[2.0, 0.0, 0.3], [3.0, 0.0, 0.3]],
                vec![[3.0, 0.0, 0.3], [4.0, 0.0, 0.3], [5.0, 0.0, 0.3]],
            ]
        );
        // G92 X0 at X5, then X1 (logical) is machine X6; one inch is 25.4.
        let last = r.moves.last().unwrap();
        assert!(!last.extruding);
        let ends: Vec<[Real; 3]> = last.points.iter().map(|p| p.to_array()).collect();
        assert_eq!(ends, [[5.0, 0.0, 0.3], [6.0, 0.0, 0.3], [30.4, 0.0, 0.3]]);
        assert_eq!(r.extruding_moves, 5);
    }

    /// Poses from `Kinematics::inverse` for known tips and tool axes,
    /// written as G-code, replay to those tips and axes (within 1e-3), on
    /// both machines; the moves that turn are replayed as short pieces and
    /// the heights come back from E.
    #[test]
    fn five_axis_poses_round_trip_through_forward_kinematics() {
        for k in [ac(), bc()] {
            let [a, c] = k.rotary_names();
            let tips: Vec<(Vec3, Vec3)> = (0..=20)
                .map(|i| {
                    let i = i as Real;
                    let (th, ph) = ((5.0 + 1.5 * i).to_radians(), (20.0 + 4.0 * i).to_radians());
                    (
                        Vec3::new(100.0 + 0.4 * i, 105.0 + 0.1 * i, 5.0 + 0.05 * i),
                        Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()),
                    )
                })
                .collect();
            let mut poses: Vec<Pose> = Vec::new();
            for (p, n) in &tips {
                let pose = k.inverse(*p, *n, poses.last()).unwrap();
                poses.push(pose);
            }
            let word = |q: &Pose| {
                format!(
                    "X{:.6} Y{:.6} Z{:.6} {a}{:.6} {c}{:.6}",
                    q.x, q.y, q.z, q.tilt, q.turn
                )
            };
            let mut text = String::from("G21\nG90\nM83\n");
            let lifted = Pose {
                z: poses[0].z + 10.0,
                ..poses[0]
            };
            let _ = writeln!(text, "G0 {} F6000", word(&lifted));
            let _ = writeln!(text, "G0 {}", word(&poses[0]));
            let mut max_step: Real = 0.0;
            for i in 1..tips.len() {
                let len = (tips[i].0 - tips[i - 1].0).length();
                let _ = writeln!(text, "G1 {} E{:.9} F1200", word(&poses[i]), e_of(0.3, len));
                max_step = max_step.max(rotary_jump(&poses[i - 1], &poses[i]));
            }
            let r = five_axis(&text, &k).unwrap();
            assert_eq!(r.moves.len(), 2, "{k:?}: a travel down, one road");
            assert!(!r.moves[0].extruding && r.moves[1].extruding);
            let road = &r.moves[1];
            assert_eq!(road.axes.len(), road.points.len());
            assert_eq!(road.heights.len(), road.points.len() - 1);
            assert!(
                road.points.len() > 3 * tips.len(),
                "turning moves are replayed in pieces: {}",
                road.points.len()
            );
            // Every tip and axis in order; the replayed points between.
            let mut j = 0;
            for (p, n) in &tips {
                while j < road.points.len() && !close(road.points[j], p.to_array(), 1e-3) {
                    j += 1;
                }
                assert!(j < road.points.len(), "{k:?}: tip {p} not replayed");
                assert!(
                    close(road.axes[j], n.to_array(), 1e-3),
                    "{k:?}: axis at {p}"
                );
            }
            assert_eq!(j, road.points.len() - 1);
            for w in road.points.windows(2) {
                assert!((w[1] - w[0]).length() <= LINEAR_STEP_MM + 1e-9);
            }
            // E was written for the chord between tips; the joint-space
            // path is a little longer, the more so the farther the tip is
            // from the rotation centre (60 mm on the B/C head), so the
            // heights come back a little lower.
            for h in &road.heights {
                assert!(*h <= 0.3 + 1e-4 && *h > 0.3 * 0.98, "{k:?}: height {h}");
            }
            assert!((r.max_rotary_step - max_step).abs() < 1e-5, "{k:?}");
            assert!(r.axis_limit_violations.is_empty() && r.reversals.is_empty());
            assert_eq!((r.extruding_moves, r.travel_moves), (20, 2));
        }
    }

    /// A turning travel's tip follows the joint-space curve, not the chord:
    /// a quarter turn of C about the pivot at A = 0 keeps the tip on its
    /// circle about the pivot's axis.
    #[test]
    fn a_turning_move_follows_the_joint_space_curve() {
        let k = ac();
        let r = five_axis("G0 X120 Y110 Z5 A0 C0\nG0 C90\n", &k).unwrap();
        let m = &r.moves[0];
        assert!(m.points.len() >= 91, "{}", m.points.len());
        for p in &m.points {
            let rho = (p.x - 110.0).hypot(p.y - 110.0);
            assert!((rho - 10.0).abs() < 1e-9 && (p.z - 5.0).abs() < 1e-9, "{p}");
        }
        // C turns the part clockwise seen from above: the tip, fixed in
        // the machine, meets the part at −90° about the pivot.
        assert!(close(*m.points.last().unwrap(), [110.0, 100.0, 5.0], 1e-9));
    }

    #[test]
    fn a_rotary_value_beyond_its_limit_is_reported_and_the_replay_goes_on() {
        let k = ac();
        let r = five_axis(
            "G0 X100 Y100 Z50 A95 C0\nG0 A10 C40000\nG0 A-90.0005 C0\nG0 Z60\n",
            &k,
        )
        .unwrap();
        assert_eq!(
            r.axis_limit_violations,
            [
                AxisViolation {
                    line: 1,
                    axis: 'A',
                    value: 95.0,
                    limits: [-90.0, 90.0]
                },
                AxisViolation {
                    line: 2,
                    axis: 'C',
                    value: 40000.0,
                    limits: [-36000.0, 36000.0]
                },
            ],
            "-90.0005 is within the written precision"
        );
        assert_eq!(r.travel_moves, 4);
        assert_eq!(r.travels(), 1);
    }

    /// A half turn of C within a road is a reversal (and is replayed as
    /// pieces sweeping the part under the tip); the same turn on a travel,
    /// or below a larger jump limit, is not.
    #[test]
    fn a_half_turn_of_c_within_a_road_is_a_reversal() {
        let k = ac();
        let text = "M83\nG0 X100 Y100 Z10 A20 C0\nG1 X101 E0.05\nG1 X102 C180 E0.5\n\
                    G1 X103 C181 E0.05\nG0 C0\n";
        let r = five_axis(text, &k).unwrap();
        assert_eq!(
            r.reversals,
            [Reversal {
                line: 4,
                axis: 'C',
                jump: 180.0
            }]
        );
        assert!((r.max_rotary_step - 180.0).abs() < 1e-12);
        let road = &r.moves[0];
        assert!(
            road.extruding && road.points.len() > 180,
            "{}",
            road.points.len()
        );
        let r = replay(text, Some(&k), W, FILAMENT, 1.0, 200.0).unwrap();
        assert!(r.reversals.is_empty());
    }

    /// A move of a few microns carries an E that, rounded to 5 decimals,
    /// reads as more than a bead can hold: what the rounding of its words
    /// explains is accepted (at the height the most favourable reading
    /// gives); a real over-extrusion on the same move is not.
    #[test]
    fn a_short_moves_rounded_e_is_read_within_its_rounding() {
        let max = bead_area(W, W / (2.0 * (1.0 - std::f64::consts::FRAC_PI_4)));
        let len = 0.002;
        let fil = std::f64::consts::FRAC_PI_4 * FILAMENT * FILAMENT;
        // The largest bead's E, plus less than rounding to 5 decimals adds.
        let e = max * len / fil + 4e-6;
        assert!(e * fil / len > max, "the words read over the bound");
        let text = format!("G90\nM83\nG0 X0 Y0 Z0.3\nG1 X{len} E{e:.6}\n");
        let r = three_axis(&text).unwrap();
        let h = r.moves[0].heights[0];
        assert!(h > 0.0 && h <= W / (2.0 * (1.0 - std::f64::consts::FRAC_PI_4)));
        let text = format!("G90\nM83\nG0 X0 Y0 Z0.3\nG1 X{len} E{:.5}\n", 2.0 * e);
        let msg = three_axis(&text).unwrap_err().to_string();
        assert!(msg.contains("cross-section"), "{msg}");
    }

    #[test]
    fn malformed_lines_are_refused_with_their_line_number() {
        let k = ac();
        let huge = format!("G1 X{}", "9".repeat(400));
        let cases: Vec<(&str, Option<&Kinematics>, &str)> = vec![
            ("G1 X1.2.3", None, "bad word \"X1.2.3\""),
            ("G1 Xabc", None, "bad word"),
            ("G1 X", None, "bad word \"X\""),
            ("G1 X1 @", None, "bad word \"@\""),
            ("G", None, "bad word \"G\""),
            ("G1 X1 Q5", None, "unexpected word \"Q5\""),
            ("G1 X1 M400", None, "unexpected word \"M400\""),
            ("G1 X1 X2", None, "X given twice"),
            ("G2 X1 Y1 I1 J0", None, "arcs"),
            ("X10 Y10", None, "without a G0/G1"),
            ("G1 X5 E-1", None, "E falls by 1 mm"),
            ("G1 X1 E100", None, "cross-section"),
            (
                "G1 A5",
                None,
                "A is not an axis of this machine (rotary axes: none)",
            ),
            (
                "G1 B5",
                Some(&k),
                "B is not an axis of this machine (rotary axes: A, C)",
            ),
            (&huge, None, "not finite"),
            ("G1 X2000000", None, "beyond ±1000000 mm"),
            ("G92 X-999999\nG1 X999999", None, "beyond ±1000000 mm"),
            ("G1 C11111111", Some(&k), "beyond"),
            (
                "G28\nG1 X1 Y1 E1",
                None,
                "extrudes from a position no move has set",
            ),
        ];
        for (bad, kin, says) in cases {
            let text = format!("G21\nG90 ; absolute\nG0 X0 Y0 Z1\n{bad}\nG1 X2\n");
            let e = replay(&text, kin, W, FILAMENT, 1.0, 30.0).unwrap_err();
            let msg = e.to_string();
            let line = 3 + bad.lines().count();
            assert!(msg.starts_with(&format!("line {line}: ")), "{bad:?}: {msg}");
            assert!(msg.contains(says), "{bad:?}: {msg}");
        }
        for (w, f, m, j) in [
            (0.0, 1.75, 1.0, 30.0),
            (0.7, Real::NAN, 1.0, 30.0),
            (0.7, 1.75, -1.0, 30.0),
            (0.7, 1.75, 1.0, Real::INFINITY),
        ] {
            assert!(matches!(
                replay("", None, w, f, m, j),
                Err(ReplayError::Setting { .. })
            ));
        }
        let bad = Kinematics::TableTableAc {
            pivot: [0.0; 3],
            a_min: 10.0,
            a_max: -10.0,
            c_min: 0.0,
            c_max: 1.0,
        };
        assert!(matches!(
            replay("", Some(&bad), W, FILAMENT, 1.0, 30.0),
            Err(ReplayError::Kinematics(_))
        ));
    }

    /// Skipped: unknown commands (with free text), comments, line numbers,
    /// checksums, blank lines, `%`.
    #[test]
    fn unknown_commands_and_comments_are_skipped_and_counted() {
        let text = "%\nM117 Hello X1 world\nN10 G0 X1 Y1 Z1*71\n(a comment) G0 X2 (more)\n\
                    T0\nM104 S200\n\n;only a comment\nG4 P100\nG92.1\n";
        let r = three_axis(text).unwrap();
        assert_eq!(r.ignored, 6);
        assert_eq!(r.travel_moves, 2);
        let pts: Vec<[Real; 3]> = r.moves[0].points.iter().map(|p| p.to_array()).collect();
        assert_eq!(pts, [[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]]);
    }

    proptest::proptest! {
        /// Arbitrary G-code-like text never panics, on either machine.
        #[test]
        fn replay_never_panics(lines in proptest::collection::vec(
            "[GMNXYZABCEF0-9 .;()*+-]{0,24}", 0..40)) {
            let text = lines.join("\n");
            let k = ac();
            let _ = replay(&text, None, W, FILAMENT, 1.0, 30.0);
            let _ = replay(&text, Some(&k), W, FILAMENT, 1.0, 30.0);
            let _ = replay(&text, Some(&bc()), W, FILAMENT, 1.0, 30.0);
        }

        /// Plausible commands with arbitrary values (large, negative,
        /// tiny) never panic either.
        #[test]
        fn replay_never_panics_on_plausible_commands(lines in proptest::collection::vec(
            ("G0|G1|G1|G1|G90|G91|G92|G28|G20|M82|M83",
             proptest::collection::vec("[XYZACE]-?[0-9]{1,12}(\\.[0-9]{1,4})?", 0..6)),
            0..40)) {
            let text: String = lines
                .iter()
                .map(|(c, w)| format!("{c} {}\n", w.join(" ")))
                .collect();
            let k = ac();
            let _ = replay(&text, None, W, FILAMENT, 1.0, 30.0);
            let _ = replay(&text, Some(&k), W, FILAMENT, 1.0, 30.0);
        }
    }
}

#[cfg(test)]
mod emitted_tests {
    use super::*;
    use crate::print::check::{check_moves, Bead, CheckSettings};
    use crate::print::nonplanar::{emit, NonPlanarEmitted, NonPlanarOptions};
    use crate::print::printer::PrinterProfile;

    /// Five layers of six concentric arcs (radius 10 + 0.35k, 0.6 rad)
    /// thickening quadratically along the arc, so that the upper roads
    /// climb ever more steeply (to 17°) and turn: the tool tilts and turns
    /// along every upper road.
    pub(crate) fn arcs() -> Vec<Vec<Vec3>> {
        let mut paths = Vec::new();
        for layer in 0..5 {
            for k in 0..6 {
                let r = 10.0 + 0.35 * k as Real;
                paths.push(
                    (0..=24)
                        .map(|i| {
                            let t = i as Real / 24.0;
                            let phi = 0.6 * t;
                            let z = 0.3 + layer as Real * (0.15 + 0.25 * t * t);
                            Vec3::new(r * phi.cos(), r * phi.sin(), z)
                        })
                        .collect(),
                );
            }
        }
        paths
    }

    fn emitted() -> (PrinterProfile, NonPlanarEmitted) {
        let printer = PrinterProfile::builtin("generic-5axis-ac").unwrap();
        let e = emit(&arcs(), &NonPlanarOptions::new(&printer, 0.35, 0.3)).unwrap();
        (printer, e)
    }

    /// The non-planar writer's 5-axis G-code replays to the roads the
    /// writer recorded in part coordinates: the same roads, every written
    /// tip (within the G-code's 3 decimals) and tool axis in order, the
    /// writer's bead heights back from E (within 2 %: the joint-space path
    /// is a little longer than the chord E was written for), the writer's
    /// largest rotary step, and the checker's figures on both alike.
    #[test]
    fn the_5axis_writer_replays_to_its_own_moves() {
        let (printer, e) = emitted();
        let r = &e.report;
        assert!(r.refused_length < 1e-9 && r.max_tilt > 10.0, "{r:?}");
        let rp = replay(
            &e.gcode,
            printer.kinematics.as_ref(),
            0.35,
            printer.machine.filament_diameter,
            printer.extrusion.multiplier,
            DEFAULT_JUMP_LIMIT_DEG,
        )
        .unwrap();
        let written: Vec<&Move> = e.moves.iter().filter(|m| m.extruding).collect();
        let replayed: Vec<&Move> = rp.moves.iter().filter(|m| m.extruding).collect();
        assert_eq!(written.len(), replayed.len());
        assert_eq!(written.len(), r.pieces);
        let mut worst = [0.0 as Real; 3];
        for (w, g) in written.iter().zip(&replayed) {
            let mut j = 0;
            for (i, (p, n)) in w.points.iter().zip(&w.axes).enumerate() {
                while j < g.points.len() && (g.points[j] - *p).length() > 2e-3 {
                    j += 1;
                }
                assert!(j < g.points.len(), "tip {p} not replayed");
                worst[0] = worst[0].max((g.points[j] - *p).length());
                worst[1] = worst[1].max((g.axes[j] - *n).length());
                if i > 0 {
                    let rel = (g.heights[j - 1] - w.heights[i - 1]).abs() / w.heights[i - 1];
                    worst[2] = worst[2].max(rel);
                }
            }
            assert_eq!(j, g.points.len() - 1);
        }
        eprintln!("worst tip, axis, relative height: {worst:?}");
        assert!(worst[1] < 1e-4 && worst[2] < 0.02, "{worst:?}");
        assert!((rp.max_rotary_step - r.max_rotary_step).abs() < 2e-3);
        assert!(rp.max_rotary_step > 0.1, "the tool turns along the roads");
        assert!(rp.axis_limit_violations.is_empty() && rp.reversals.is_empty());
        let bead = Bead {
            width: 0.35,
            height: 0.3,
        };
        let settings = CheckSettings::default();
        let a = check_moves(&e.moves, &printer.head, bead, &settings);
        let b = check_moves(&rp.moves, &printer.head, bead, &settings);
        eprintln!("writer's moves {a:?}\nreplayed {b:?}");
        assert!((a.length - b.length).abs() < 1e-3 * a.length);
        assert!((a.max_tilt - b.max_tilt).abs() < 1e-2);
        assert_eq!((a.collisions.len(), b.collisions.len()), (0, 0));
        assert!(b.supported_share() >= a.supported_share() - 1e-3);
    }
}
