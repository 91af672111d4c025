//! Reading G-code toolpaths back into polylines; the writer is [`emit`].
//!
//! # Reading
//!
//! [`read_toolpath`] interprets the subset of Marlin-flavour G-code that
//! describes where material goes:
//!
//! * `G0`/`G1` linear moves with `X Y Z E` (other parameters, such as `F`,
//!   are read and ignored). The two are treated alike, as Marlin does: what
//!   makes a move an extrusion is its `E`, not its number.
//! * `G90`/`G91` make `X Y Z` **and `E`** absolute/relative; `M82`/`M83`
//!   make only `E` absolute/relative (so `M83` after `G90` keeps relative
//!   extrusion, as slicers emit it).
//! * `G92` sets the current logical position of the axes it names without
//!   moving (no axis named: all to 0). Paths are reported in *machine*
//!   coordinates: a `G92 X…` shifts how later coordinates are read, not
//!   where the earlier points were. `G92 E0` is the usual extrusion reset.
//! * `G20` (inches) / `G21` (millimetres) select the unit of all later
//!   lengths; everything is returned in millimetres.
//! * `G28` homes the named axes (all of `X Y Z` if none is named; the axis
//!   letters may stand without values) to 0 and ends the current extruded
//!   path; it is not counted as a travel.
//! * `G2`/`G3` arcs are refused ([`GcodeError::Arc`]): vdpg never writes
//!   them, and approximating them silently would hide a mismatch.
//! * Anything else (`M104`, `T0`, `M117 text…`, …) is ignored without being
//!   parsed, and counted in [`Toolpath::ignored_commands`].
//!
//! Comments (`; …` to the end of the line and `( … )`), a leading line
//! number `N123` and a trailing checksum `*71` are stripped. Letters are
//! case-insensitive and may be separated from their numbers by spaces;
//! numbers are decimal without exponent (`X1e3` reads as `X1 E3`, as G-code
//! has it). Several commands on one line (`G21 G90`) are executed in order,
//! sharing the line's parameters.
//!
//! A move *extrudes* when its `E` increases and its `X Y Z` position
//! changes; such moves in an unbroken run form one extruded polyline. A
//! move that names `X`, `Y` or `Z` without increasing `E` is a *travel* and
//! ends the run, even when it goes nowhere (so two paths meeting end to
//! start stay two paths). A move that names no axis but `E` (a retract or
//! unretract, a prime), or increases `E` without moving, is neither: it
//! neither counts as travel nor breaks the run, since the nozzle has not
//! moved. The position before the first move is taken to be the origin.
//!
//! # Writing
//!
//! The writer is [`emit`]: ordering, placement on the bed, printer
//! profiles.

use crate::{DepositionPath, Real, Vec3};
use thiserror::Error;

pub mod emit;

/// A placement offset (machine = part + offset) for G-code that does not
/// record one (a slicer's): XY moves the centre of the extruded moves'
/// bounding box onto the centre of `field`'s solid elements' bounding box;
/// Z puts the lowest extruded Z, a nozzle height above the bed, at half that
/// height above the solid's bottom face (a slicer's first layer: the road's
/// centre at half the layer height). Subtract it from every point to meet
/// the field. `None` without extruded points or solid elements.
///
/// This assumes the slicer only translated the part (no rotation or
/// scaling) and that every layer has the first layer's height; both hold
/// for `scripts/slicer-compare.py`.
pub fn fit_offset(field: &crate::OrientationField, paths: &[DepositionPath]) -> Option<Vec3> {
    let (mut lo, mut hi) = (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY));
    for q in paths.iter().flatten().filter(|q| q.is_finite()) {
        lo = lo.min(*q);
        hi = hi.max(*q);
    }
    if lo.x > hi.x {
        return None;
    }
    let g = field.grid();
    let e = g.element_size();
    let (mut slo, mut shi) = (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY));
    for i in (0..g.element_count()).filter(|&i| field.is_solid(i)) {
        let [x, y, z] = g.element_coords(i);
        let a = g.to_world(Vec3::new(x as Real, y as Real, z as Real) * e);
        slo = slo.min(a);
        shi = shi.max(a + e);
    }
    if slo.x > shi.x {
        return None;
    }
    let centre = (lo + hi) / 2.0 - (slo + shi) / 2.0;
    Some(Vec3::new(centre.x, centre.y, lo.z / 2.0 - slo.z))
}

/// Millimetres per inch.
const MM_PER_INCH: Real = 25.4;

/// Longest piece of source text quoted in an error.
const MAX_QUOTE: usize = 80;

/// What [`read_toolpath`] found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Toolpath {
    /// Extruded polylines in machine coordinates (mm), in file order; each
    /// has at least two points.
    pub paths: Vec<DepositionPath>,
    /// Moves that changed `X Y Z` without increasing `E`.
    pub travel_moves: usize,
    /// Moves that changed `X Y Z` while increasing `E`.
    pub extrusion_moves: usize,
    /// Total `E` increase of extruding moves (mm of filament).
    pub filament_length: Real,
    /// Commands skipped as unknown (whole lines, or commands on a line).
    pub ignored_commands: usize,
    /// Lines of text read.
    pub lines: usize,
    /// Total length of the travel moves (mm, `X Y Z` distance).
    pub travel_length: Real,
    /// Acceleration-free motion time (s): every `G0`/`G1` move takes its
    /// length over the modal feed `F` (for a move of `E` alone, the `E`
    /// distance: a retraction or unretraction); the same model as
    /// [`emit`]'s estimate, so files from different sources compare.
    pub motion_time: Real,
    /// Moves that went somewhere before any `F` was set (not timed).
    pub untimed_moves: usize,
}

/// Why G-code could not be read. Every variant carries the 1-based line
/// number and the offending text (shortened to 80 characters).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GcodeError {
    /// A letter is not followed by a valid decimal number.
    #[error("line {line}: bad number in {text:?}")]
    BadNumber {
        /// 1-based line number.
        line: usize,
        /// The word as written.
        text: String,
    },
    /// A number is too large to represent, or a position overflows.
    #[error("line {line}: {text:?} gives a coordinate that is not finite")]
    NonFinite {
        /// 1-based line number.
        line: usize,
        /// The word as written.
        text: String,
    },
    /// A character that cannot start a word in a command we execute.
    #[error("line {line}: unexpected {text:?} in a motion or mode command")]
    Unexpected {
        /// 1-based line number.
        line: usize,
        /// The offending character(s).
        text: String,
    },
    /// A `G2`/`G3` arc, which this reader refuses.
    #[error("line {line}: arcs (G2/G3) are not supported: {text:?}")]
    Arc {
        /// 1-based line number.
        line: usize,
        /// The line, without comments.
        text: String,
    },
}

/// Reads extruded polylines and move counts from G-code text (see the
/// module docs for the dialect). Never panics.
pub fn read_toolpath(text: &str) -> Result<Toolpath, GcodeError> {
    let mut st = State::default();
    for (i, raw) in text.lines().enumerate() {
        st.out.lines += 1;
        st.line(raw, i + 1)?;
    }
    st.close_path();
    Ok(st.out)
}

/// Machine state while reading.
struct State {
    /// Machine position (mm).
    pos: Vec3,
    /// Machine position minus logical position, per axis (set by `G92`).
    offset: Vec3,
    /// Logical extruder position (mm).
    e: Real,
    /// Millimetres per input unit.
    unit: Real,
    relative_xyz: bool,
    relative_e: bool,
    /// Modal feed (mm/min), 0 before the first `F`.
    feed: Real,
    /// The extruded run being built.
    open: Vec<Vec3>,
    out: Toolpath,
}

impl Default for State {
    fn default() -> Self {
        Self {
            pos: Vec3::ZERO,
            offset: Vec3::ZERO,
            e: 0.0,
            unit: 1.0,
            relative_xyz: false,
            relative_e: false,
            feed: 0.0,
            open: Vec::new(),
            out: Toolpath::default(),
        }
    }
}

/// A word: letter (upper case), its text, and its value if it parsed.
struct Word<'a> {
    letter: char,
    text: &'a str,
    value: Option<Real>,
}

impl State {
    fn line(&mut self, raw: &str, line: usize) -> Result<(), GcodeError> {
        let clean = strip(raw);
        let words = tokenize(&clean);
        let first_command = words
            .iter()
            .position(|w| matches!(w, Ok(w) if matches!(w.letter, 'G' | 'M' | 'T')));
        let Some(first) = first_command else {
            // Blank, comment-only, or no command (e.g. a bare N word).
            if words.iter().any(|w| !matches!(w, Ok(w) if w.letter == 'N')) {
                self.out.ignored_commands += 1;
            }
            return Ok(());
        };
        let Ok(cmd) = &words[first] else {
            return Ok(());
        };
        if !handled(cmd) {
            // Unknown command: its arguments may be free text (M117).
            self.out.ignored_commands += 1;
            return Ok(());
        }
        // `G28 X Y` names axes without values.
        let homing = cmd.letter == 'G' && cmd.value.and_then(code) == Some(28);
        // From here the line is ours: every word must be well formed.
        let mut parsed = Vec::with_capacity(words.len());
        for w in words {
            match w {
                Ok(w) => match w.value {
                    Some(v) if v.is_finite() => parsed.push((w.letter, v, w.text)),
                    Some(_) => {
                        return Err(GcodeError::NonFinite {
                            line,
                            text: quote(w.text),
                        })
                    }
                    None if homing && matches!(w.letter, 'X' | 'Y' | 'Z') => {
                        parsed.push((w.letter, 0.0, w.text))
                    }
                    None => {
                        return Err(GcodeError::BadNumber {
                            line,
                            text: quote(w.text),
                        })
                    }
                },
                Err(text) => {
                    return Err(GcodeError::Unexpected {
                        line,
                        text: quote(text),
                    })
                }
            }
        }
        let params: Vec<(char, Real, &str)> = parsed
            .iter()
            .filter(|(l, _, _)| !matches!(l, 'G' | 'M' | 'T' | 'N'))
            .copied()
            .collect();
        for &(letter, value, _) in parsed
            .iter()
            .filter(|(l, _, _)| matches!(l, 'G' | 'M' | 'T'))
        {
            self.command(letter, value, &params, line, &clean)?;
        }
        Ok(())
    }

    fn command(
        &mut self,
        letter: char,
        value: Real,
        params: &[(char, Real, &str)],
        line: usize,
        clean: &str,
    ) -> Result<(), GcodeError> {
        match (letter, code(value)) {
            ('G', Some(0 | 1)) => self.linear(params, line)?,
            ('G', Some(2 | 3)) => {
                return Err(GcodeError::Arc {
                    line,
                    text: quote(clean.trim()),
                })
            }
            ('G', Some(20)) => self.unit = MM_PER_INCH,
            ('G', Some(21)) => self.unit = 1.0,
            ('G', Some(28)) => self.home(params),
            ('G', Some(90)) => (self.relative_xyz, self.relative_e) = (false, false),
            ('G', Some(91)) => (self.relative_xyz, self.relative_e) = (true, true),
            ('G', Some(92)) => self.set_position(params, line)?,
            ('M', Some(82)) => self.relative_e = false,
            ('M', Some(83)) => self.relative_e = true,
            _ => self.out.ignored_commands += 1,
        }
        Ok(())
    }

    fn linear(&mut self, params: &[(char, Real, &str)], line: usize) -> Result<(), GcodeError> {
        let mut target = self.pos;
        let mut de = 0.0;
        let mut e = self.e;
        let mut names_xyz = false;
        for &(letter, v, text) in params {
            let v = v * self.unit;
            let non_finite = || GcodeError::NonFinite {
                line,
                text: quote(text),
            };
            match letter {
                'X' | 'Y' | 'Z' => {
                    names_xyz = true;
                    let a = (letter as usize) - ('X' as usize);
                    target[a] = if self.relative_xyz {
                        target[a] + v
                    } else {
                        v + self.offset[a]
                    };
                    if !target[a].is_finite() {
                        return Err(non_finite());
                    }
                }
                'E' => {
                    let new = if self.relative_e { e + v } else { v };
                    if !new.is_finite() {
                        return Err(non_finite());
                    }
                    de += new - e;
                    e = new;
                }
                'F' if v > 0.0 => self.feed = v,
                _ => {}
            }
        }
        self.e = e;
        let moved = target != self.pos;
        let distance = if moved {
            (target - self.pos).length()
        } else {
            de.abs()
        };
        if distance > 0.0 {
            if self.feed > 0.0 {
                self.out.motion_time += distance / (self.feed / 60.0);
            } else {
                self.out.untimed_moves += 1;
            }
        }
        if moved && de > 0.0 {
            if self.open.is_empty() {
                self.open.push(self.pos);
            }
            self.open.push(target);
            self.out.extrusion_moves += 1;
            self.out.filament_length += de;
        } else if names_xyz && de <= 0.0 {
            // A travel, even of zero length: the file asked to go somewhere
            // without extruding, so the extruded run ends.
            self.close_path();
            self.out.travel_moves += 1;
            self.out.travel_length += (target - self.pos).length();
        }
        self.pos = target;
        Ok(())
    }

    fn home(&mut self, params: &[(char, Real, &str)]) {
        let named: Vec<usize> = params
            .iter()
            .filter_map(|&(l, _, _)| match l {
                'X' | 'Y' | 'Z' => Some(l as usize - 'X' as usize),
                _ => None,
            })
            .collect();
        let axes = if named.is_empty() {
            vec![0, 1, 2]
        } else {
            named
        };
        self.close_path();
        for a in axes {
            self.pos[a] = 0.0;
            self.offset[a] = 0.0;
        }
    }

    fn set_position(
        &mut self,
        params: &[(char, Real, &str)],
        line: usize,
    ) -> Result<(), GcodeError> {
        let mut any = false;
        for &(letter, v, text) in params {
            let v = v * self.unit;
            match letter {
                'X' | 'Y' | 'Z' => {
                    let a = letter as usize - 'X' as usize;
                    self.offset[a] = self.pos[a] - v;
                    if !self.offset[a].is_finite() {
                        return Err(GcodeError::NonFinite {
                            line,
                            text: quote(text),
                        });
                    }
                    any = true;
                }
                'E' => {
                    self.e = v;
                    any = true;
                }
                _ => {}
            }
        }
        if !any {
            self.offset = self.pos;
            self.e = 0.0;
        }
        Ok(())
    }

    fn close_path(&mut self) {
        if self.open.len() >= 2 {
            self.out.paths.push(std::mem::take(&mut self.open));
        } else {
            self.open.clear();
        }
    }
}

/// Whether a command word is one we execute (and so parse strictly).
fn handled(w: &Word<'_>) -> bool {
    let Some(n) = w.value.and_then(code) else {
        return false;
    };
    match w.letter {
        'G' => matches!(n, 0 | 1 | 2 | 3 | 20 | 21 | 28 | 90 | 91 | 92),
        'M' => matches!(n, 82 | 83),
        _ => false,
    }
}

/// The integer code of a command number (`1`, `01`, `1.0`), if it is one.
fn code(v: Real) -> Option<u32> {
    (v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 10_000.0).then_some(v as u32)
}

/// Removes `;` and `( … )` comments and a trailing `*checksum`.
fn strip(raw: &str) -> String {
    let mut out = String::with_capacity(raw.len());
    let mut in_paren = false;
    for ch in raw.chars() {
        if in_paren {
            if ch == ')' {
                in_paren = false;
            }
            continue;
        }
        match ch {
            ';' => break,
            '(' => in_paren = true,
            _ => out.push(ch),
        }
    }
    if let Some(star) = out.rfind('*') {
        if out[star + 1..].trim().chars().all(|c| c.is_ascii_digit()) {
            out.truncate(star);
        }
    }
    out
}

/// Splits a cleaned line into words; a character that cannot start a word
/// becomes an `Err` with its text.
fn tokenize(line: &str) -> Vec<Result<Word<'_>, &str>> {
    let mut words = Vec::new();
    let mut rest = line;
    loop {
        rest = rest.trim_start();
        let Some(first) = rest.chars().next() else {
            break;
        };
        let flen = first.len_utf8();
        if !first.is_ascii_alphabetic() {
            words.push(Err(&rest[..flen]));
            rest = &rest[flen..];
            continue;
        }
        // Letter, optional spaces, then the number characters.
        let after = &rest[flen..];
        let num_start = after.len() - after.trim_start_matches([' ', '\t']).len();
        let digits = &after[num_start..];
        let num_len = digits
            .char_indices()
            .find(|&(_, c)| !(c.is_ascii_digit() || matches!(c, '.' | '+' | '-')))
            .map_or(digits.len(), |(i, _)| i);
        let number = &digits[..num_len];
        let word_len = flen + num_start + num_len;
        words.push(Ok(Word {
            letter: first.to_ascii_uppercase(),
            text: &rest[..word_len],
            value: parse_number(number),
        }));
        rest = &rest[word_len..];
    }
    words
}

/// A strict decimal: optional sign, digits with an optional fraction, no
/// exponent.
fn parse_number(s: &str) -> Option<Real> {
    let body = s.strip_prefix(['+', '-']).unwrap_or(s);
    let (int, frac) = body.split_once('.').unwrap_or((body, ""));
    let digits = |t: &str| t.chars().all(|c| c.is_ascii_digit());
    if (int.is_empty() && frac.is_empty()) || !digits(int) || !digits(frac) {
        return None;
    }
    s.parse().ok()
}

/// `s` cut to [`MAX_QUOTE`] characters.
fn quote(s: &str) -> String {
    if s.chars().count() <= MAX_QUOTE {
        s.to_string()
    } else {
        let mut q: String = s.chars().take(MAX_QUOTE).collect();
        q.push('…');
        q
    }
}

#[cfg(test)]
mod tests;
