//! An independent print checker: replays roads in their print order with a
//! model of the nozzle and the head above it, and reports where the head
//! would meet material already printed (or the bed) and how much of each
//! road has material or the bed under it. It shares no code with the
//! planner or the emitter (its own spatial grid, its own geometry), so the
//! tests can use it to judge what they print.
//!
//! **Geometry (3-axis, tool axis +Z).** A road is the polyline of the
//! nozzle tip, which is the top of the bead it lays: the bead fills
//! `[z − h, z]` and `w/2` either side (`w`, `h`: [`Bead`]). The head is,
//! around the tip, a cone of half-angle `α` opening upwards from a flat
//! tip of radius `r_tip`, `cone_height` tall, and above it a cylinder of
//! radius `body_radius` that reaches up without end (the heater block, fan
//! duct, carriage and gantry; [`Head`]). Printed material
//! meets the head at tip `p` when a printed bead top `q` lies above the tip
//! (`q.z > p.z + tolerance`) and the top edge of its cross-section (`w`
//! wide across its road) is horizontally inside the head's radius at that
//! height: `r_tip + (q.z − p.z)·tan α` in the cone, `body_radius` in the
//! body (there by columns of at most 1 mm: a top up to a column's diagonal
//! beyond the radius may count, never one inside it is missed). The bead the nozzle
//! is laying, within `r_tip + w` of arc behind the tip, is its own
//! footprint and does not count.
//!
//! **Support.** A point of a road is supported when it is on the bed (`z ≤
//! h + gap + tolerance`) or printed material lies under it: a bead top
//! between `support_gap` below the bead's bottom and half a bead below the
//! tip (`p.z − h − gap ≤ q.z ≤ p.z − h/2`), whose bead lies under the tip
//! or within `w/4` of it (a road laid in the groove between two below, as
//! hexagonal packing lays it, is over their seam). A printed bead is `w/2`
//! about its road and round about the road's first and last points and
//! outside its corners: where the nozzle stops or starts, the melt under
//! its flat spreads as far from the point as it does across the road. A
//! tilted tool is supported along its axis: printed road (between its
//! samples too) within `3w/4` of the axis, between `h/2` and `h + gap`
//! below the tip along it. A road's end point stands for no road and
//! starts no unsupported stretch.
//!
//! Roads are sampled every [`CheckSettings::step`] of arc (and at every
//! vertex); lengths in the report are sums of the sampled pieces.

use crate::{Real, Vec3};
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

/// Default [`Head::press_depth`] (mm): a third of a 0.3 mm bead.
pub const DEFAULT_PRESS_DEPTH: Real = 0.1;

/// The nozzle tip and the head above it (3-axis: the tool axis is +Z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Head {
    /// Radius of the nozzle's flat tip (mm).
    pub tip_radius: Real,
    /// Half-angle of the nozzle cone from the tool axis (degrees).
    pub cone_half_angle: Real,
    /// Height of the cone above the tip (mm).
    pub cone_height: Real,
    /// Radius of the head's body above the cone (heater block, fan duct,
    /// carriage), a cylinder about the tool axis (mm).
    pub body_radius: Real,
    /// Height of that body (mm): informative; the checker takes the body,
    /// and the carriage and gantry above it, as reaching up without end.
    pub body_height: Real,
    /// How deep the flat tip may press into printed material (mm): on a
    /// sloped road the roads beside it rise across the tip's flat, which
    /// smooths their tops, as on every non-planar print; deeper is a
    /// collision. Planar prints never press.
    pub press_depth: Real,
}

impl Default for Head {
    /// A common E3D-V6-class hot end: a 40° cone 5 mm tall from a 0.5 mm
    /// tip, under a heater block and fan duct within 25 mm, 30 mm tall.
    fn default() -> Self {
        Self {
            tip_radius: 0.5,
            cone_half_angle: 40.0,
            cone_height: 5.0,
            body_radius: 25.0,
            body_height: 30.0,
            press_depth: DEFAULT_PRESS_DEPTH,
        }
    }
}

/// Why a head model is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeadError {
    /// A length or angle outside its range.
    #[error("{key} must be {range}, got {value}")]
    Range {
        /// The key (`head.tip_radius`, …, as in a printer profile).
        key: &'static str,
        /// What it must be.
        range: &'static str,
        /// The value given.
        value: Real,
    },
}

impl Head {
    /// Checks every value: finite, lengths ≥ 0 (the cone's height > 0), the
    /// half-angle in [0, 89]°, the body no narrower than the cone's top.
    pub fn validate(&self) -> Result<(), HeadError> {
        let range = |key, range, value: Real, ok: bool| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(HeadError::Range { key, range, value })
            }
        };
        range(
            "head.tip_radius",
            ">= 0",
            self.tip_radius,
            self.tip_radius >= 0.0,
        )?;
        range(
            "head.cone_half_angle",
            "in [0, 89] degrees",
            self.cone_half_angle,
            (0.0..=89.0).contains(&self.cone_half_angle),
        )?;
        range(
            "head.cone_height",
            "> 0",
            self.cone_height,
            self.cone_height > 0.0,
        )?;
        range(
            "head.body_radius",
            "at least the cone's top radius",
            self.body_radius,
            self.body_radius >= self.cone_top_radius(),
        )?;
        range(
            "head.body_height",
            ">= 0",
            self.body_height,
            self.body_height >= 0.0,
        )?;
        range(
            "head.press_depth",
            "in [0, 1] mm",
            self.press_depth,
            (0.0..=1.0).contains(&self.press_depth),
        )
    }

    /// Radius of the cone where it meets the body.
    pub fn cone_top_radius(&self) -> Real {
        self.tip_radius + self.cone_height * self.cone_half_angle.to_radians().tan()
    }

    /// The steepest slope (degrees) of curved layers this head, held
    /// vertical, prints with beads `width` wide, when roads climb side by
    /// side: a road laid before rises uphill of the tip by `ρ·tan s`, and
    /// the cone (widened by `margin`) must stay clear of it wherever it
    /// rises more than [`Self::press_depth`]:
    /// `tan s ≤ press / (r_tip + w/2 + margin + press·tan α)`. (The layer
    /// below, `h` lower, allows more: `press + h` in the numerator.) A flat
    /// tip on a slope presses into the road beside it uphill by
    /// `r_tip·tan s`, so this is a few degrees for a usual nozzle.
    pub fn max_layer_slope(&self, width: Real, margin: Real) -> Real {
        let reach = self.tip_radius + 0.5 * width + margin;
        let press = self.press_depth;
        let tan_a = self.cone_half_angle.to_radians().tan();
        (press / (reach + press * tan_a)).atan().to_degrees()
    }
}

/// The bead a road lays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bead {
    /// Width (mm).
    pub width: Real,
    /// Height (mm).
    pub height: Real,
}

/// How finely and how strictly the checker looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckSettings {
    /// Sampling step along each road (mm).
    pub step: Real,
    /// Heights within this of each other are level (mm): printed material
    /// this little above the tip does not count as met.
    pub tolerance: Real,
    /// How far below a bead's bottom the material under it may lie and
    /// still support it (mm).
    pub support_gap: Real,
}

impl Default for CheckSettings {
    fn default() -> Self {
        Self {
            step: 0.25,
            tolerance: 1e-3,
            support_gap: 0.1,
        }
    }
}

/// What part of the head met printed material.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Part {
    /// The nozzle cone.
    Cone,
    /// The body above it.
    Body,
    /// The tip below the bed.
    Bed,
}

/// One place where the head met something.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Collision {
    /// The road being printed (its index in print order).
    pub road: usize,
    /// The tip's position.
    pub at: [Real; 3],
    /// The road met (`None` for the bed).
    pub with_road: Option<usize>,
    /// Where on the head.
    pub part: Part,
    /// Whether the head met it on a travel (before road `road`) rather
    /// than while printing `road`.
    pub travel: bool,
}

/// A stretch of road with nothing under it: consecutive unsupported
/// samples of one road.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Unsupported {
    /// The road (its index in print order).
    pub road: usize,
    /// Where the stretch starts.
    pub at: [Real; 3],
    /// Its length (mm).
    pub length: Real,
}

/// The checker's findings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckReport {
    /// Road length checked (mm).
    pub length: Real,
    /// Length of road whose samples met nothing (mm).
    pub clear_length: Real,
    /// Length of road with material or the bed under it (mm).
    pub supported_length: Real,
    /// Collisions, at most one per road and part, in print order.
    pub collisions: Vec<Collision>,
    /// The unsupported stretches, in print order.
    pub unsupported: Vec<Unsupported>,
    /// Sampled points at which the head met something.
    pub colliding_samples: usize,
    /// Roads (and travels) with at least one collision.
    pub colliding_roads: usize,
    /// Sampled points of travels at which the head met something.
    pub travel_collisions: usize,
    /// Largest tilt of the tool axis from +Z along the roads (degrees).
    pub max_tilt: Real,
}

impl CheckReport {
    /// `supported_length / length` (1 for no road).
    pub fn supported_share(&self) -> Real {
        if self.length > 0.0 {
            self.supported_length / self.length
        } else {
            1.0
        }
    }
}

/// A printed bead top, with the road and arc position it belongs to and
/// the road's horizontal direction there (zero where it runs vertically).
#[derive(Debug, Clone, Copy)]
struct Printed {
    at: Vec3,
    road: u32,
    arc: Real,
    along: [Real; 2],
    /// The horizontal length of road the sample stands for behind it and
    /// ahead of it: half-way to its neighbours, none past the road's ends.
    back: Real,
    fwd: Real,
    /// The road's horizontal direction before the sample (`along` after it).
    back_along: [Real; 2],
    /// The next sample of its road (itself for the last).
    next: Vec3,
    /// Whether this is the road's first or last sample (its bead is round
    /// there).
    first: bool,
    last: bool,
}

impl Printed {
    /// Horizontal distance from `p` to this sample's bead: the sample
    /// stands for the road half-way to its neighbours (`back` of it along
    /// the road before it, `fwd` along the road after it, horizontally),
    /// `w` wide across the road (a disk of radius `w/2` where the road is
    /// vertical). Where the road starts or ends the bead is round, `w/2`
    /// about its first and last points: where the nozzle starts or stops,
    /// the melt under its flat spreads as far from the point as it does
    /// across the road (the sequencer's support rule counts the same end
    /// cap). Inside a road the bead between samples is the neighbouring
    /// samples' stretches, so a sloped road's material is at its own
    /// height, not at this sample's; outside a corner it is round about
    /// the corner's sample.
    fn distance(&self, p: Vec3, w: Real) -> Real {
        let (dx, dy) = (p.x - self.at.x, p.y - self.at.y);
        // The half-stretch from the sample along `t` for `len`, round past
        // its far end where that is the road's end.
        let half = |[tx, ty]: [Real; 2], len: Real, end: bool| {
            if tx == 0.0 && ty == 0.0 {
                return ((dx * dx + dy * dy).sqrt() - w / 2.0).max(0.0);
            }
            let s = dx * tx + dy * ty;
            let along = (-s).max(s - len).max(0.0);
            let across = (-dx * ty + dy * tx).abs();
            if end && s > len {
                ((along * along + across * across).sqrt() - w / 2.0).max(0.0)
            } else {
                (along * along + (across - w / 2.0).max(0.0).powi(2)).sqrt()
            }
        };
        let [bx, by] = self.back_along;
        let [tx, ty] = self.along;
        let d = half(self.along, self.fwd, self.last).min(half([-bx, -by], self.back, self.first));
        // Outside a corner, behind both half-stretches, the bead is round
        // about the corner.
        if dx * tx + dy * ty < 0.0 && dx * bx + dy * by > 0.0 {
            d.min(((dx * dx + dy * dy).sqrt() - w / 2.0).max(0.0))
        } else {
            d
        }
    }
}

/// Printed samples in cubic cells (for the cone and support, which look
/// a few millimetres around the tip).
struct Cells {
    size: Real,
    cells: FxHashMap<(i64, i64, i64), Vec<Printed>>,
}

impl Cells {
    fn key(&self, p: Vec3) -> (i64, i64, i64) {
        let k = |v: Real| (v / self.size).floor() as i64;
        (k(p.x), k(p.y), k(p.z))
    }

    fn insert(&mut self, q: Printed) {
        let k = self.key(q.at);
        self.cells.entry(k).or_default().push(q);
    }

    /// Every sample within `radius` horizontally of `c` (by cell) whose
    /// height is within `[lo, hi]` (by cell).
    fn near(&self, c: Vec3, radius: Real, lo: Real, hi: Real, mut f: impl FnMut(&Printed)) {
        let (x0, y0, z0) = self.key(Vec3::new(c.x - radius, c.y - radius, lo));
        let (x1, y1, z1) = self.key(Vec3::new(c.x + radius, c.y + radius, hi));
        for ix in x0..=x1 {
            for iy in y0..=y1 {
                for iz in z0..=z1 {
                    if let Some(v) = self.cells.get(&(ix, iy, iz)) {
                        v.iter().for_each(&mut f);
                    }
                }
            }
        }
    }
}

/// The highest bead top printed in each column of a dense horizontal
/// raster over the roads' extent (with the road it belongs to), and a
/// coarser raster of the same maxima, for the body's wide look.
struct Columns {
    origin: [Real; 2],
    size: Real,
    dims: [usize; 2],
    top: Vec<(Real, u32)>,
    coarse: Vec<Real>,
}

/// Fine columns per coarse column, along each axis.
const COARSE: usize = 8;

impl Columns {
    fn new(roads: &[Vec<Vec3>], margin: Real, size: Real) -> Self {
        let (mut lo, mut hi) = ([Real::INFINITY; 2], [Real::NEG_INFINITY; 2]);
        for p in roads.iter().flatten() {
            lo = [lo[0].min(p.x), lo[1].min(p.y)];
            hi = [hi[0].max(p.x), hi[1].max(p.y)];
        }
        if lo[0] > hi[0] {
            (lo, hi) = ([0.0; 2], [0.0; 2]);
        }
        let origin = [lo[0] - margin, lo[1] - margin];
        let n = |a: Real, b: Real| (((b - a) + 2.0 * margin) / size).ceil() as usize + 1;
        // A raster beyond 2^24 columns (a part over 4 m across at 1 mm)
        // takes coarser columns instead.
        let mut size = size;
        let mut dims = [n(lo[0], hi[0]), n(lo[1], hi[1])];
        while dims[0].saturating_mul(dims[1]) > 1 << 24 {
            size *= 2.0;
            dims = [
                (((hi[0] - lo[0]) + 2.0 * margin) / size).ceil() as usize + 1,
                (((hi[1] - lo[1]) + 2.0 * margin) / size).ceil() as usize + 1,
            ];
        }
        let coarse = dims.map(|d| d.div_ceil(COARSE));
        Self {
            origin,
            size,
            dims,
            top: vec![(Real::NEG_INFINITY, 0); dims[0] * dims[1]],
            coarse: vec![Real::NEG_INFINITY; coarse[0] * coarse[1]],
        }
    }

    fn cell(&self, x: Real, y: Real) -> Option<[usize; 2]> {
        let i = ((x - self.origin[0]) / self.size).floor();
        let j = ((y - self.origin[1]) / self.size).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.dims[0] && (j as usize) < self.dims[1])
            .then_some([i as usize, j as usize])
    }

    fn insert(&mut self, q: Vec3, road: u32) {
        if let Some([i, j]) = self.cell(q.x, q.y) {
            let t = &mut self.top[j * self.dims[0] + i];
            if q.z > t.0 {
                *t = (q.z, road);
            }
            let cw = self.dims[0].div_ceil(COARSE);
            let c = &mut self.coarse[(j / COARSE) * cw + i / COARSE];
            *c = c.max(q.z);
        }
    }

    /// A column whose nearest point is within `radius` of `c` horizontally
    /// and whose top is above `above`, if any: its road. Conservative by
    /// the column's size: a top just outside the radius may count.
    fn any_above(&self, c: Vec3, radius: Real, above: Real) -> Option<u32> {
        let cw = self.dims[0].div_ceil(COARSE);
        let coarse_size = self.size * COARSE as Real;
        let span = |v: Real, o: Real, s: Real, n: usize| {
            let a = ((v - radius - o) / s).floor().max(0.0) as usize;
            let b = (((v + radius - o) / s).floor().max(0.0) as usize).min(n.saturating_sub(1));
            a..=b
        };
        let ch = self.dims[1].div_ceil(COARSE);
        let gap = |v: Real, a: Real, s: Real| (a - v).max(v - (a + s)).max(0.0);
        for cj in span(c.y, self.origin[1], coarse_size, ch) {
            for ci in span(c.x, self.origin[0], coarse_size, cw) {
                if self.coarse[cj * cw + ci] <= above {
                    continue;
                }
                let (i0, j0) = (ci * COARSE, cj * COARSE);
                for j in j0..(j0 + COARSE).min(self.dims[1]) {
                    let gy = gap(c.y, self.origin[1] + j as Real * self.size, self.size);
                    for i in i0..(i0 + COARSE).min(self.dims[0]) {
                        let (top, road) = self.top[j * self.dims[0] + i];
                        if top <= above {
                            continue;
                        }
                        let gx = gap(c.x, self.origin[0] + i as Real * self.size, self.size);
                        if gx * gx + gy * gy <= radius * radius {
                            return Some(road);
                        }
                    }
                }
            }
        }
        None
    }
}

/// One move of the head, in print order: a road (extruding) or a travel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Move {
    /// The tip's polyline (mm).
    pub points: Vec<Vec3>,
    /// The tool axis at each point (unit, from the tip up into the
    /// nozzle); empty for +Z throughout (a 3-axis printer).
    pub axes: Vec<Vec3>,
    /// The bead height of each segment (mm); empty for the [`Bead`]'s.
    pub heights: Vec<Real>,
    /// Whether it lays material (a road) or not (a travel).
    pub extruding: bool,
}

impl Move {
    /// A road along `points` with the tool along +Z and the nominal bead.
    pub fn road(points: Vec<Vec3>) -> Self {
        Self {
            points,
            extruding: true,
            ..Self::default()
        }
    }
}

/// A sample of a move: tip position, arc position, the length it stands
/// for, the road's horizontal direction, the tool axis and bead height.
#[derive(Debug, Clone, Copy)]
struct Sample {
    at: Vec3,
    arc: Real,
    len: Real,
    along: [Real; 2],
    /// Horizontal length from this sample to the next.
    run: Real,
    axis: Vec3,
    height: Real,
}

/// Samples of `m` every `step` of arc and at its vertices.
fn samples(m: &Move, step: Real, bead_height: Real) -> Vec<Sample> {
    let road = &m.points;
    let axis_at = |i: usize| m.axes.get(i).copied().unwrap_or(Vec3::Z);
    let height_of = |i: usize| m.heights.get(i).copied().unwrap_or(bead_height);
    let mut out = Vec::new();
    let mut arc = 0.0;
    let mut along = [0.0; 2];
    for (i, w) in road.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let len = (b - a).length();
        let h = ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt();
        along = if h > 1e-12 * len.max(1.0) {
            [(b.x - a.x) / h, (b.y - a.y) / h]
        } else {
            [0.0, 0.0]
        };
        let n = (len / step).ceil().max(1.0) as usize;
        let (na, nb) = (axis_at(i), axis_at(i + 1));
        for k in 0..n {
            let t = k as Real / n as Real;
            out.push(Sample {
                at: a + (b - a) * t,
                arc: arc + len * t,
                len: len / n as Real,
                along,
                run: h / n as Real,
                axis: (na * (1.0 - t) + nb * t).try_normalize().unwrap_or(Vec3::Z),
                height: height_of(i),
            });
        }
        arc += len;
    }
    if let Some(&last) = road.last() {
        let i = road.len().saturating_sub(2);
        out.push(Sample {
            at: last,
            arc,
            len: 0.0,
            along,
            run: 0.0,
            axis: axis_at(road.len() - 1),
            height: height_of(i),
        });
    }
    out
}

/// Checks `roads`, printed in this order (each the tip's polyline), with
/// `head` and `bead` (see the [module docs](self)): a 3-axis print with
/// the nominal bead and no travel.
pub fn check(
    roads: &[Vec<Vec3>],
    head: &Head,
    bead: Bead,
    settings: &CheckSettings,
) -> CheckReport {
    let moves: Vec<Move> = roads.iter().map(|r| Move::road(r.clone())).collect();
    check_moves(&moves, head, bead, settings)
}

/// The lowest point of the head (tip disk, cone, body) at a tip `p` with
/// tool axis `n`, as a height: below 0 the head is in the bed.
fn head_bottom(head: &Head, p: Vec3, n: Vec3) -> Real {
    let sin = (1.0 - n.z * n.z).max(0.0).sqrt();
    let top_r = head.cone_top_radius();
    let rim = |along: Real, radius: Real| p.z + along * n.z - radius * sin;
    rim(0.0, head.tip_radius)
        .min(rim(head.cone_height, top_r))
        .min(rim(head.cone_height, head.body_radius))
}

/// Checks `moves` in this order: roads lay material, travels only move
/// the head; both are checked against what is printed and the bed. A move
/// with tool axes tilted from +Z is checked about its own axis (cone and
/// body, isotropic bead edges `w/2` about each printed sample, which is
/// conservative; support along it, the printed road between samples
/// too), and its body against every printed sample within reach.
pub fn check_moves(
    moves: &[Move],
    head: &Head,
    bead: Bead,
    settings: &CheckSettings,
) -> CheckReport {
    let w = bead.width;
    let cone_reach = head.cone_top_radius() + w / 2.0;
    let body_reach = head.body_radius + w / 2.0;
    let mut cells = Cells {
        size: 2.0_f64.max(w),
        cells: FxHashMap::default(),
    };
    let all: Vec<Vec<Vec3>> = moves.iter().map(|m| m.points.clone()).collect();
    let mut columns = Columns::new(&all, body_reach, 1.0_f64.max(w / 2.0));
    let (mut lo, mut hi) = (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY));
    for p in all.iter().flatten() {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let mut report = CheckReport {
        length: 0.0,
        clear_length: 0.0,
        supported_length: 0.0,
        collisions: Vec::new(),
        unsupported: Vec::new(),
        colliding_samples: 0,
        colliding_roads: 0,
        travel_collisions: 0,
        max_tilt: 0.0,
    };
    let own_footprint = head.tip_radius + w;
    let tol = settings.tolerance;
    let press = settings.tolerance.max(head.press_depth);
    let tan_a = head.cone_half_angle.to_radians().tan();
    let mut road_index = 0usize;
    for m in moves {
        let r = road_index;
        let pts = samples(m, settings.step.max(1e-3), bead.height);
        let mut parts_seen = [false; 3];
        // Whether the last sample of this road was unsupported (its
        // stretch is the last one in the list).
        let mut in_gap = false;
        // This road's samples join the columns once it is done: the body
        // is above the cone, which its own road never reaches but by
        // descending (the cone test sees that).
        for (i, q) in pts.iter().enumerate() {
            let (p, arc, len, n) = (q.at, q.arc, q.len, q.axis);
            let tilted = n.z < 1.0 - 1e-12;
            if m.extruding {
                report.length += len;
                report.max_tilt = report
                    .max_tilt
                    .max(n.z.clamp(-1.0, 1.0).acos().to_degrees());
            }
            let own =
                |o: &Printed| m.extruding && o.road as usize == r && arc - o.arc <= own_footprint;
            let mut met: Option<(Option<usize>, Part)> = None;
            if head_bottom(head, p, n) < -tol {
                met = Some((None, Part::Bed));
            }
            if met.is_none() && !tilted {
                cells.near(p, cone_reach, p.z + press, p.z + head.cone_height, |o| {
                    let dz = o.at.z - p.z;
                    if met.is_some() || own(o) || dz <= press || dz > head.cone_height {
                        return;
                    }
                    let radius = head.tip_radius + dz * tan_a;
                    if o.distance(p, w) <= radius {
                        met = Some((Some(o.road as usize), Part::Cone));
                    }
                });
                if met.is_none() {
                    if let Some(k) = columns.any_above(p, body_reach, p.z + head.cone_height) {
                        met = Some((Some(k as usize), Part::Body));
                    }
                }
            } else if met.is_none() {
                // About the tilted axis: every printed sample that can be
                // in reach of the cone or the body.
                let reach = body_reach;
                let lo_z = p.z - reach;
                cells.near(p, reach, lo_z.max(lo.z - 1.0), hi.z + 1.0, |o| {
                    if met.is_some() || own(o) {
                        return;
                    }
                    let d = o.at - p;
                    let dz = d.dot(n);
                    if dz <= press {
                        return;
                    }
                    let rho = ((d.length_squared() - dz * dz).max(0.0)).sqrt() - w / 2.0;
                    if dz <= head.cone_height {
                        if rho <= head.tip_radius + dz * tan_a {
                            met = Some((Some(o.road as usize), Part::Cone));
                        }
                    } else if rho <= head.body_radius {
                        met = Some((Some(o.road as usize), Part::Body));
                    }
                });
            }
            if m.extruding {
                let h = q.height;
                let gap = settings.support_gap;
                let mut supported = if tilted {
                    n.z > 1e-9 && p.z / n.z <= h + gap + tol
                } else {
                    p.z <= h + gap + tol
                };
                if !supported {
                    let (lo_d, hi_d) = (h / 2.0, h + settings.support_gap);
                    let reach = hi_d + w;
                    cells.near(p, reach, p.z - reach, p.z, |o| {
                        if supported || own(o) {
                            return;
                        }
                        if tilted {
                            // The sample and the point of the road from it
                            // to the next sample nearest the tip.
                            let ab = o.next - o.at;
                            let t = ((p - o.at).dot(ab) / ab.length_squared().max(1e-18))
                                .clamp(0.0, 1.0);
                            supported = [o.at, o.at + ab * t].iter().any(|&c| {
                                let d = p - c;
                                let dz = d.dot(n);
                                let rho = ((d.length_squared() - dz * dz).max(0.0)).sqrt();
                                (lo_d..=hi_d).contains(&dz) && rho <= 0.75 * w
                            });
                        } else {
                            supported = (p.z - hi_d..=p.z - lo_d).contains(&o.at.z)
                                && o.distance(p, w) <= w / 4.0;
                        }
                    });
                }
                if supported {
                    report.supported_length += len;
                } else if in_gap {
                    if let Some(u) = report.unsupported.last_mut() {
                        u.length += len;
                    }
                } else if len > 0.0 {
                    report.unsupported.push(Unsupported {
                        road: r,
                        at: p.to_array(),
                        length: len,
                    });
                }
                // A road's end point stands for no road (its bead is the
                // stretch before it, sampled there): it starts no stretch.
                in_gap = !supported && (in_gap || len > 0.0);
            }
            match met {
                None => {
                    if m.extruding {
                        report.clear_length += len;
                    }
                }
                Some((with_road, part)) => {
                    report.colliding_samples += 1;
                    if !m.extruding {
                        report.travel_collisions += 1;
                    }
                    let k = part as usize;
                    if !parts_seen[k] {
                        parts_seen[k] = true;
                        report.collisions.push(Collision {
                            road: r,
                            at: p.to_array(),
                            with_road,
                            part,
                            travel: !m.extruding,
                        });
                    }
                }
            }
            if m.extruding {
                cells.insert(Printed {
                    at: p,
                    road: r as u32,
                    arc,
                    along: q.along,
                    back: if i == 0 { 0.0 } else { 0.5 * pts[i - 1].run },
                    back_along: if i == 0 { q.along } else { pts[i - 1].along },
                    next: pts.get(i + 1).map_or(p, |n| n.at),
                    fwd: 0.5 * q.run,
                    first: i == 0,
                    last: i + 1 == pts.len(),
                });
            }
        }
        if m.extruding {
            for q in &pts {
                columns.insert(q.at, r as u32);
            }
        }
        if parts_seen.iter().any(|&s| s) {
            report.colliding_roads += 1;
        }
        if m.extruding {
            road_index += 1;
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layer_slope_limit_keeps_the_road_beside_out_of_the_cone() {
        let head = Head {
            tip_radius: 0.5,
            cone_half_angle: 40.0,
            press_depth: 0.1,
            ..Head::default()
        };
        let w = 0.4;
        let s = head.max_layer_slope(w, 0.0);
        // Hand-computed: atan(0.1 / (0.7 + 0.1·tan 40°)) = atan(0.12756) = 7.27°.
        assert!((s - 7.27).abs() < 0.01, "{s}");
        // At that slope the road beside, rising uphill, touches the cone
        // exactly where it has risen the press depth above the tip; a
        // degree steeper it is inside the cone there.
        let inside = |deg: Real| {
            let t = deg.to_radians().tan();
            (0..4000).any(|i| {
                let rho = i as Real * 0.001;
                let rise = rho * t;
                rise > head.press_depth + 1e-9
                    && rho < head.tip_radius + w / 2.0 + rise * 40f64.to_radians().tan() - 1e-9
            })
        };
        assert!(!inside(s - 0.01));
        assert!(inside(s + 1.0));
        assert!(head.max_layer_slope(w, 0.25) < s);
    }

    const BEAD: Bead = Bead {
        width: 0.7,
        height: 0.5,
    };

    fn line(a: [Real; 3], b: [Real; 3]) -> Vec<Vec3> {
        vec![Vec3::from(a), Vec3::from(b)]
    }

    fn run(roads: &[Vec<Vec3>]) -> CheckReport {
        check(roads, &Head::default(), BEAD, &CheckSettings::default())
    }

    #[test]
    fn planar_layers_in_order_meet_nothing_and_are_supported() {
        // Two layers of three parallel roads 0.7 apart, the upper layer
        // crossing the lower one.
        let mut roads = Vec::new();
        for k in 0..3 {
            let y = 0.7 * k as Real;
            roads.push(line([0.0, y, 0.5], [1.4, y, 0.5]));
        }
        for k in 0..3 {
            let x = 0.7 * k as Real;
            roads.push(line([x, 0.0, 1.0], [x, 1.4, 1.0]));
        }
        let r = run(&roads);
        assert!(r.collisions.is_empty(), "{:?}", r.collisions);
        assert!((r.length - 6.0 * 1.4).abs() < 1e-9, "{}", r.length);
        assert!((r.supported_share() - 1.0).abs() < 1e-12, "{r:?}");
        assert_eq!(r.clear_length, r.length);
    }

    /// A road printed lower than, and beside, one already printed: the
    /// cone meets it where the bead's edge is inside the cone's radius at
    /// the height difference (0.5 + 0.6·tan 40° = 1.003 mm; the bead's
    /// edge 1.3 − 0.35 = 0.95 mm away: met; at 1.5 mm, 1.15: clear).
    #[test]
    fn the_cone_meets_a_higher_road_beside_the_tip_by_the_oracle() {
        let high = line([0.0, 0.0, 1.1], [10.0, 0.0, 1.1]);
        for (y, meets) in [(1.3, true), (1.5, false)] {
            let low = line([0.0, y, 0.5], [10.0, y, 0.5]);
            let r = run(&[high.clone(), low]);
            assert_eq!(!r.collisions.is_empty(), meets, "y {y}: {r:?}");
            if meets {
                let c = r.collisions[0];
                assert_eq!((c.road, c.with_road, c.part), (1, Some(0), Part::Cone));
                assert_eq!(r.colliding_roads, 1);
            }
        }
        // The same two roads in the other order: the higher one printed
        // last meets nothing.
        let r = run(&[line([0.0, 1.3, 0.5], [10.0, 1.3, 0.5]), high]);
        assert!(r.collisions.is_empty(), "{r:?}");
    }

    #[test]
    fn the_body_meets_tall_material_far_from_the_tip() {
        // A column of roads 10 mm high, 20 mm from where the tip then
        // prints at the bed: inside the 25 mm body, above the 5 mm cone.
        let tower: Vec<Vec<Vec3>> = (1..=20)
            .map(|k| line([20.0, 0.0, 0.5 * k as Real], [21.0, 0.0, 0.5 * k as Real]))
            .collect();
        let mut roads = tower.clone();
        roads.push(line([0.0, 0.0, 0.5], [1.0, 0.0, 0.5]));
        let r = run(&roads);
        let last = r.collisions.last().copied().expect("a collision");
        assert_eq!((last.road, last.part), (20, Part::Body), "{r:?}");
        // 30 mm away: clear.
        let mut roads = tower;
        roads.push(line([-10.0, 0.0, 0.5], [-9.0, 0.0, 0.5]));
        assert!(run(&roads).collisions.iter().all(|c| c.road != 20));
    }

    /// A road on the bed and one a bead above it reaching 3 mm past its
    /// end: the overhang is one stretch, listed with its road, where it
    /// starts (a quarter bead past the round end of the bead below, `3w/4`
    /// past its last point, to within a sampling step) and its length.
    #[test]
    fn an_overhang_is_listed_as_one_stretch_with_its_place_and_length() {
        let h = BEAD.height;
        let r = run(&[
            line([0.0, 0.0, h], [5.0, 0.0, h]),
            line([3.0, 0.0, 2.0 * h], [8.0, 0.0, 2.0 * h]),
        ]);
        assert_eq!(r.unsupported.len(), 1, "{:?}", r.unsupported);
        let u = r.unsupported[0];
        assert_eq!(u.road, 1);
        let edge = 5.0 + 0.75 * BEAD.width;
        let step = CheckSettings::default().step;
        assert!(u.at[0] > edge && u.at[0] <= edge + step, "{u:?}");
        assert!((u.length - (8.0 - u.at[0])).abs() < 0.1, "{u:?}");
        assert!((r.length - r.supported_length - u.length).abs() < 1e-9);
    }

    /// A road on the bed turning a right angle at (5, 0), and a bead above
    /// it probed at three places: beside the first leg just before the
    /// corner (the half of the road the corner's sample stands for lies
    /// along the leg it ends), and outside the corner, where the bead is
    /// round about it, within and just beyond `3w/4`.
    #[test]
    fn a_corner_bead_is_round_outside_and_along_its_legs_inside() {
        let h = BEAD.height;
        let w = BEAD.width;
        let below = vec![
            Vec3::new(0.0, 0.0, h),
            Vec3::new(5.0, 0.0, h),
            Vec3::new(5.0, 5.0, h),
        ];
        let probe = |x: Real, y: Real| {
            let r = run(&[
                below.clone(),
                line([x, y, 2.0 * h], [x, y - 0.001, 2.0 * h]),
            ]);
            r.unsupported.is_empty()
        };
        // Beside the first leg, 0.1 mm before the corner, 3w/4 − 0.01 out.
        assert!(probe(4.9, -(0.75 * w - 0.01)));
        assert!(!probe(4.9, -(0.75 * w + 0.01)));
        // Outside the corner, on its diagonal.
        let d = |r: Real| r / 2f64.sqrt();
        assert!(probe(5.0 + d(0.75 * w - 0.01), -d(0.75 * w - 0.01)));
        assert!(!probe(5.0 + d(0.75 * w + 0.01), -d(0.75 * w + 0.01)));
    }

    #[test]
    fn a_road_over_nothing_is_unsupported_and_a_descending_steep_road_meets_itself() {
        let r = run(&[line([0.0, 0.0, 3.0], [5.0, 0.0, 3.0])]);
        assert_eq!(r.supported_length, 0.0);
        assert!((r.length - 5.0).abs() < 1e-9);
        // Down at 60° from the horizontal (steeper than the 50° the 40°
        // cone allows): the cone drags through the bead just laid.
        let steep = vec![
            Vec3::new(0.0, 0.0, 5.0),
            Vec3::new(2.0, 0.0, 5.0 - 2.0 * 3f64.sqrt()),
        ];
        let r = run(&[steep]);
        assert_eq!(
            r.collisions.first().map(|c| c.part),
            Some(Part::Cone),
            "{r:?}"
        );
        // Down at 30°: clear.
        let gentle = vec![
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(2.0, 0.0, 2.0 - 2.0 / 3f64.sqrt()),
        ];
        assert!(run(&[gentle]).collisions.is_empty());
        // Below the bed.
        let r = run(&[line([0.0, 0.0, -0.2], [1.0, 0.0, -0.2])]);
        assert_eq!(r.collisions[0].part, Part::Bed);
    }

    /// A road printed high above the bed and, a bead above it and
    /// 0.52 mm to its side, a short road with the tool tilted 0.5° that
    /// lies half-way between two of the printed road's samples: the
    /// printed road between its samples is under the tilted tip
    /// (`3w/4` = 0.525 mm), its samples alone are not (0.535 mm).
    #[test]
    fn a_tilted_tip_is_supported_by_the_road_between_printed_samples() {
        let h = BEAD.height;
        let printed = Move::road(line([0.0, 0.0, 30.0], [10.0, 0.0, 30.0]));
        let t = 0.5f64.to_radians();
        let axis = Vec3::new(0.0, t.sin(), t.cos());
        let above = Move {
            points: line([5.125, 0.52, 30.0 + h], [5.1251, 0.52, 30.0 + h]),
            axes: vec![axis; 2],
            heights: Vec::new(),
            extruding: true,
        };
        let r = check_moves(
            &[printed, above],
            &Head::default(),
            BEAD,
            &CheckSettings::default(),
        );
        // The printed road has nothing under it; the one above is held.
        assert!(r.unsupported.iter().all(|u| u.road == 0), "{r:?}");
        assert!((r.supported_length - 1e-4).abs() < 1e-9, "{r:?}");
    }

    /// A road beside a printed one at the same height, 1.2 mm away: with
    /// the tool along +Z nothing is met; tilted 60° towards it, the
    /// neighbour is 1.2·sin 60° = 1.04 mm up the axis and 0.6 mm from it
    /// (its edge 0.25 mm), inside the cone's 0.5 + 1.04·tan 40° = 1.37 mm;
    /// tilted away it is below the tip. A travel under the printed road's
    /// top meets it too, and is not counted as road.
    #[test]
    fn a_tilted_head_and_a_travel_are_checked_about_their_own_axis() {
        // High above the bed, so that the tilted body stays clear of it.
        let printed = Move::road(line([0.0, 0.0, 30.0], [10.0, 0.0, 30.0]));
        let beside = |axis: Vec3| Move {
            points: line([0.0, 1.2, 30.0], [10.0, 1.2, 30.0]),
            axes: vec![axis; 2],
            heights: Vec::new(),
            extruding: true,
        };
        let t = 60f64.to_radians();
        let run = |m: Move| {
            check_moves(
                &[printed.clone(), m],
                &Head::default(),
                BEAD,
                &CheckSettings::default(),
            )
        };
        assert!(run(beside(Vec3::Z)).collisions.is_empty());
        let towards = run(beside(Vec3::new(0.0, -t.sin(), t.cos())));
        assert_eq!(
            towards.collisions.first().map(|c| c.part),
            Some(Part::Cone),
            "{towards:?}"
        );
        assert!((towards.max_tilt - 60.0).abs() < 1e-9);
        let away = run(beside(Vec3::new(0.0, t.sin(), t.cos())));
        assert!(
            away.collisions.iter().all(|c| c.part != Part::Cone),
            "{away:?}"
        );
        let travel = Move {
            points: line([5.0, -3.0, 29.8], [5.0, 3.0, 29.8]),
            ..Move::default()
        };
        let r = check_moves(
            &[printed, travel],
            &Head::default(),
            BEAD,
            &CheckSettings::default(),
        );
        assert!(r.travel_collisions > 0, "{r:?}");
        assert!(r.collisions[0].travel);
        assert!(
            (r.length - 10.0).abs() < 1e-9,
            "travel is not road: {}",
            r.length
        );
    }

    #[test]
    fn bad_head_values_are_refused_with_the_key() {
        let bad = [
            Head {
                cone_half_angle: 90.0,
                ..Head::default()
            },
            Head {
                tip_radius: Real::NAN,
                ..Head::default()
            },
            Head {
                body_radius: 1.0,
                ..Head::default()
            },
        ];
        for (h, key) in bad
            .iter()
            .zip(["cone_half_angle", "tip_radius", "body_radius"])
        {
            let e = h.validate().unwrap_err();
            assert!(e.to_string().contains(key), "{e}");
        }
        Head::default().validate().unwrap();
    }
}
