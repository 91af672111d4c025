//! An independent G-code safety checker, written from the G-code text and
//! the Marlin/RepRap semantics alone (no code of vdpg's emitter or reader):
//!
//! - every move stays inside the configured build volume
//!   (`0..=x`, `0..=y`, `0..=z`), never below the bed;
//! - no positive E before the hot end was waited for (`M109 S…`/`R…`, or
//!   `M104 S…` then `M116`) at an extrusion temperature (≥ 170 °C, Marlin's
//!   `EXTRUDE_MINTEMP`), nor after it was switched off;
//! - every number is finite and sane (coordinates within
//!   ±[`MAX_ABS_COORDINATE`], feeds in `(0, MAX_FEED]`);
//! - in absolute E, E only decreases at a retraction (an `E`-only move) or
//!   a `G92` reset; in relative E, negative E only on an `E`-only move.
//!
//! [`assert_safe`] is called on every G-code file the integration tests
//! produce; `gcode_safety.rs` checks that each rule can fail.

use std::path::Path;

/// Coordinates beyond this (mm) are absurd for any printer.
pub const MAX_ABS_COORDINATE: f64 = 10_000.0;
/// Feeds above this (mm/min, i.e. 1 m/s) are absurd for any printer.
pub const MAX_FEED: f64 = 60_000.0;
/// Lowest hot-end temperature at which extruding is allowed (°C).
pub const MIN_EXTRUDE_TEMP: f64 = 170.0;

/// The build volume: `0..=x`, `0..=y`, `0..=z` (mm).
#[derive(Debug, Clone, Copy)]
pub struct Volume {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// The volume of a printer profile's TOML text (`[machine]` `bed_x`,
/// `bed_y`, `max_z`), read with the `toml` crate.
pub fn volume_of_profile(text: &str) -> Volume {
    let t: toml::Table = toml::from_str(text).expect("profile TOML");
    let m = t["machine"].as_table().expect("[machine]");
    let f = |k: &str| m[k].as_float().unwrap_or_else(|| panic!("machine.{k}"));
    Volume {
        x: f("bed_x"),
        y: f("bed_y"),
        z: f("max_z"),
    }
}

/// The volume of the built-in profile `name` (`config/printers/<name>.toml`).
pub fn volume_of_builtin(name: &str) -> Volume {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/printers")
        .join(format!("{name}.toml"));
    volume_of_profile(&std::fs::read_to_string(&path).expect("profile file"))
}

/// What the checker saw, so a caller can tell it checked something.
#[derive(Debug, Default, Clone, Copy)]
pub struct Seen {
    /// G0/G1 moves.
    pub moves: usize,
    /// Moves that extruded (E increased while X, Y or Z changed).
    pub extrusions: usize,
    /// Retractions (E decreased on an E-only move).
    pub retractions: usize,
}

/// The words of one line: comments (`;…`, `(…)`), a line number and a
/// checksum removed; `(letter, number text)` pairs.
fn words(line: &str) -> Vec<(char, String)> {
    let mut code = String::new();
    let mut in_paren = false;
    for c in line.split(';').next().unwrap_or("").chars() {
        match c {
            '(' => in_paren = true,
            ')' => in_paren = false,
            _ if !in_paren => code.push(c),
            _ => {}
        }
    }
    let code = code.split('*').next().unwrap_or("");
    let mut out: Vec<(char, String)> = Vec::new();
    for c in code.chars() {
        if c.is_ascii_alphabetic() {
            out.push((c.to_ascii_uppercase(), String::new()));
        } else if !c.is_whitespace() {
            match out.last_mut() {
                Some(w) => w.1.push(c),
                None => out.push(('?', c.to_string())),
            }
        }
    }
    out
}

/// Checks `gcode` against `volume`; every violation, with its line.
pub fn check(gcode: &str, volume: Volume) -> Result<Seen, Vec<String>> {
    let mut errors = Vec::new();
    let mut seen = Seen::default();
    // Unknown until homed or set: an axis is only range-checked once known.
    let mut pos: [Option<f64>; 3] = [None; 3];
    let mut e = 0.0f64;
    let (mut rel_xyz, mut rel_e) = (false, false);
    let mut unit = 1.0f64;
    let mut target_temp = 0.0f64;
    let mut hot = false;
    let limit = [volume.x, volume.y, volume.z];
    for (i, line) in gcode.lines().enumerate() {
        let n = i + 1;
        let mut err = |m: String| errors.push(format!("line {n} `{}`: {m}", line.trim()));
        let ws = words(line);
        let mut nums: Vec<(char, Option<f64>)> = Vec::new();
        for (l, t) in &ws {
            if *l == '?' {
                err(format!("text {t:?} outside a word"));
                continue;
            }
            if t.is_empty() {
                nums.push((*l, None));
                continue;
            }
            match t.parse::<f64>() {
                Ok(v) if v.is_finite() => nums.push((*l, Some(v))),
                _ => err(format!("{l}{t} is not a finite number")),
            }
        }
        let Some(&(letter, Some(code))) = nums.first() else {
            continue;
        };
        let param = |c: char| nums[1..].iter().find(|w| w.0 == c).and_then(|w| w.1);
        match (letter, code as i64) {
            ('G', 0 | 1) => {
                seen.moves += 1;
                // NaN and inf print as letters (`XNaN` reads as X N a N):
                // a move word without a number, or a letter a move has no
                // use for, is refused.
                for w in &nums[1..] {
                    if w.1.is_none() || !"XYZEF".contains(w.0) {
                        err(format!("move parameter {} has no finite number", w.0));
                    }
                }
                if let Some(f) = param('F') {
                    if !(f > 0.0 && f * unit <= MAX_FEED) {
                        err(format!("feed F{f} outside (0, {MAX_FEED}] mm/min"));
                    }
                }
                let mut moved = false;
                for (k, axis) in ['X', 'Y', 'Z'].into_iter().enumerate() {
                    let Some(v) = param(axis) else { continue };
                    let v = v * unit;
                    let new = if rel_xyz {
                        pos[k].map(|p| p + v)
                    } else {
                        Some(v)
                    };
                    if rel_xyz && pos[k].is_none() {
                        err(format!("relative {axis} move from an unknown position"));
                    }
                    if new != pos[k] {
                        moved = true;
                    }
                    pos[k] = new;
                }
                for (k, axis) in ['X', 'Y', 'Z'].into_iter().enumerate() {
                    if let Some(p) = pos[k] {
                        if p.abs() > MAX_ABS_COORDINATE {
                            err(format!("{axis} = {p} mm is absurd"));
                        } else if !(-1e-9..=limit[k] + 1e-9).contains(&p) {
                            err(format!(
                                "{axis} = {p} mm is outside the build volume 0..{}",
                                limit[k]
                            ));
                        }
                    }
                }
                if let Some(v) = param('E') {
                    let v = v * unit;
                    let de = if rel_e { v } else { v - e };
                    if de > 1e-12 && !hot {
                        err(format!(
                            "extrudes (E +{de:.5}) before the hot end is at temperature"
                        ));
                    }
                    if de < -1e-12 {
                        if moved {
                            err(format!("E decreases by {:.5} during a move", -de));
                        } else {
                            seen.retractions += 1;
                        }
                    }
                    if de > 1e-12 && moved {
                        seen.extrusions += 1;
                    }
                    if v.abs() > MAX_ABS_COORDINATE * 100.0 {
                        err(format!("E = {v} is absurd"));
                    }
                    e = if rel_e { e + v } else { v };
                }
            }
            ('G', 2 | 3) => err("arc moves are not checked (refused)".into()),
            ('G', 20) => unit = 25.4,
            ('G', 21) => unit = 1.0,
            ('G', 28) => {
                let named: Vec<usize> = ['X', 'Y', 'Z']
                    .into_iter()
                    .enumerate()
                    .filter(|(_, a)| nums[1..].iter().any(|w| w.0 == *a))
                    .map(|(k, _)| k)
                    .collect();
                let all = named.is_empty();
                for (k, p) in pos.iter_mut().enumerate() {
                    if all || named.contains(&k) {
                        *p = Some(0.0);
                    }
                }
            }
            ('G', 90) => (rel_xyz, rel_e) = (false, false),
            ('G', 91) => (rel_xyz, rel_e) = (true, true),
            ('G', 92) => {
                // Only an E reset keeps the checker's frame; vdpg and
                // slicers use G92 for E only.
                for (k, axis) in ['X', 'Y', 'Z'].into_iter().enumerate() {
                    if let Some(v) = param(axis) {
                        err(format!("G92 {axis}{v} moves the coordinate frame"));
                        pos[k] = None;
                    }
                }
                if let Some(v) = param('E') {
                    e = v * unit;
                } else if nums.len() == 1 {
                    e = 0.0;
                }
            }
            ('M', 82) => rel_e = false,
            ('M', 83) => rel_e = true,
            ('M', 104) => {
                let s = param('S').unwrap_or(0.0);
                // A new target is not reached until waited for.
                if s != target_temp {
                    hot = false;
                }
                target_temp = s;
            }
            ('M', 109) => {
                let s = param('S').or(param('R')).unwrap_or(target_temp);
                target_temp = s;
                hot = s >= MIN_EXTRUDE_TEMP;
            }
            ('M', 116) => hot = target_temp >= MIN_EXTRUDE_TEMP,
            _ => {}
        }
    }
    if errors.is_empty() {
        Ok(seen)
    } else {
        Err(errors)
    }
}

/// Panics with every violation (at most 20 shown) unless `gcode` is safe
/// for `volume` and extrudes at all.
pub fn assert_safe(gcode: &str, volume: Volume) -> Seen {
    match check(gcode, volume) {
        Ok(seen) => {
            assert!(seen.extrusions > 0, "the G-code extrudes nothing: {seen:?}");
            seen
        }
        Err(e) => panic!(
            "unsafe G-code ({} violations):\n{}",
            e.len(),
            e.iter().take(20).cloned().collect::<Vec<_>>().join("\n")
        ),
    }
}

/// [`assert_safe`] on a file.
pub fn assert_safe_file(path: &Path, volume: Volume) -> Seen {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    assert_safe(&text, volume)
}

/// [`assert_safe_file`] with the default printer's volume.
pub fn assert_safe_default(path: &Path) -> Seen {
    assert_safe_file(path, volume_of_builtin(vdpg::printer::DEFAULT_PRINTER))
}

/// `vdpg plan --field FIELD --gcode ref.gcode` in `dir`, planned in one
/// process; the text of `ref.gcode` (the G-code other runs must equal).
pub fn plan_reference(dir: &Path, field: &str) -> String {
    let out = super::proc::vdpg(
        dir,
        &[
            "plan",
            "--field",
            field,
            "--gcode",
            "ref.gcode",
            "--no-metrics",
            "-q",
        ],
    );
    assert!(out.status.success(), "{}", super::proc::text(&out));
    std::fs::read_to_string(dir.join("ref.gcode")).expect("ref.gcode")
}
