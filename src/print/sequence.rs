//! Print order of a volumetric (non-planar) plan: a precedence graph
//! between the samples of every road, and a tour through it that prints
//! each road in as few pieces as the graph allows.
//!
//! # The precedence graph
//!
//! Every road is sampled at its vertices and at most [`SequenceSettings::step`]
//! apart along it. Each sample `r` has a tool axis `n_r` ([`ToolAxis`]: +Z
//! on a 3-axis printer; on a 5-axis one the most vertical direction in the
//! plane normal to the road, tilted at most `max_tilt`). The head at `r` is
//! the [`Head`] about `n_r`: a flat tip of radius `r_tip`, a cone of
//! half-angle `α` and height `H`, above it a body of radius `R_b` reaching
//! up without end. A printed sample is material `w/2` wide about its road
//! (the bead's top edge). Then **`r` must be printed before `p`** when the
//! head at `r` would meet `p`'s material: with `Δ = (p − r)·n_r` the
//! height along `r`'s axis and `ρ` the distance from that axis,
//!
//! * cone: `press < Δ ≤ H` and `ρ < r_tip + w/2 + Δ·tan α`;
//! * body: `Δ > H` and `ρ < R_b + w/2`.
//!
//! `press` ([`Head::press_depth`]) is how deep the flat tip may press into
//! material beside it: on a sloped road the roads beside it rise across
//! the tip's flat, which smooths their tops (every non-planar print on a
//! flat-tipped nozzle does); 0 makes any material above the tip a
//! conflict. Support follows from the same relation: material under the
//! tip (`ρ ≤ 3w/4`, the groove between two roads of hexagonal packing)
//! between half a bead and a bead below is inside the tip's reach, so it is
//! printed first whenever it exists. Support is looked for in the printed
//! road as laid: its samples and the segments pieces laid between them
//! (a road crossing another between its samples rests on it).
//!
//! The cone relation is tested exactly, sample against sample, with the
//! cone half a step wider for the road between samples, and kept as a
//! count per sample of the open samples it waits on. The body relation is
//! enforced by a height band: a sample is printed only while it is at most
//! `band = H·cos τ − R_b·sin τ` above the lowest sample not yet printed
//! (`τ`: the largest tilt used), which holds every body conflict (a body
//! point is at least `band` above its tip) and a little more: a part
//! narrower than the body is printed in bands `band` tall.
//!
//! # The tour
//!
//! A sample is *ready* when every sample that must come before it is
//! printed (or refused). Printing proceeds in runs along one road. A run
//! starts at a ready, supported sample that can lay at least one segment
//! (its next sample is ready too, or a printed neighbour can be joined;
//! either way with something under every point of the segment, looked
//! for at most `w/4` apart, else the segment crosses a gap in what is
//! below and is not laid): the nearest such end of an unprinted stretch of road within
//! [`SequenceSettings::search_radius`] of the nozzle, else the lowest such
//! sample (among the lowest 512 ready ones). It follows its road while
//! the next sample is ready and supported; where it stops, the road is
//! split and its rest is a later piece. A piece is joined onto a piece
//! printed before only where the head is clear of everything printed
//! since; where it cannot be, the segment between the two pieces is left
//! out and counted ([`Sequence::unjoined_length`]: road in = printed +
//! refused + unjoined). This is the graph's cycles being broken where they
//! are: two sloped roads side by side each wait on the other's lower part,
//! so they are printed alternately in pieces.
//!
//! With ranks, a ready sample of the lowest open rank that cannot start
//! and never will is refused before a higher rank starts: one with nothing
//! under it (what could come under it would have to be printed first, so
//! it would not be ready), or one with no open neighbour on its road that
//! cannot join a printed one. Left open, it would hold the rank above
//! within its head's reach, and that the rank above it, each road there
//! cut into pieces around it.
//!
//! When no run can start, the tour refuses the lowest ready sample with
//! nothing under it (no printed sample within `3w/4` of its axis between
//! `h_min/2` and `h_max + gap` below it along the axis, and the bed not
//! within `h_max + gap`): what could support it would have to be printed
//! first, so it never gets support ([`Refusal::Unsupported`]). Failing
//! that, on a 5-axis machine, tilted heads wait on each other: the lowest
//! sample's tilted blockers are set to +Z (the 3-axis relation has no
//! cycles). Failing that, the lowest sample is refused as
//! [`Refusal::Unordered`]. Tool axes near the bed are tilted back until
//! the head clears it, and along each road an axis's heading turns at most
//! [`MAX_HEADING_STEP_DEG`] per sample (held where the axis is near
//! vertical), so the machine's turn axis never sweeps the tip off the
//! road between two samples.
//!
//! # Bead height
//!
//! Each printed sample's bead height is its distance along the tool axis
//! to the material under it (or the bed), within `[h_min, h_max]`: the
//! flow follows the gap to the road below ([`Piece::heights`]). The
//! writer lays that bead half-way to the sample's neighbours, so the
//! height is moved, as little as it can be, to one that rests on what is
//! under that whole stretch too (material `d` below holds a bead `h` when
//! `h/2 ≤ d ≤ h + gap`, the bed when `d ≤ h + gap`), [`HEIGHT_MARGIN`]
//! inside those bounds where it can be. A bead is `w/2` about its road
//! and round at its ends: support is printed road within `3w/4` of the
//! tool axis, the same bead the checker
//! ([`check`](crate::print::check)) holds.
//!
//! # Filler
//!
//! A curved layer is not everywhere one bead above the layer below it: in
//! places the layer below has a hole (no road of the plan passes there), so
//! a road above has nothing under it within `h_max + gap` and would be
//! refused, or a segment of it crosses the hole and would not be laid.
//! Bridging it would sag. Instead, on a plan in layers (given ranks), each
//! road is first looked at `w/4` apart against the whole plan as if
//! printed: where nothing is under a point, the column below it gets beads
//! of filler `h` apart along the tool axis, down to the first that rests
//! on the plan's road or the bed (or stops above a level the plan's road
//! already takes), at most [`SequenceSettings::fill_layers`] deep; deeper
//! holes are left as they are. Each level of a hole is a filler road,
//! lapping `w/2` along the road onto what is beside the hole at each end,
//! ranked with the layer it fills, and the order then takes the filler
//! roads with the plan's, under the same rules. Filler is printed as road
//! ([`Piece::filler`]) but not counted as the plan's road:
//! [`Sequence::filler_length`]. Without ranks there is no filler: a
//! volumetric plan's roads are not in layers, and its unsupported roads
//! would stand on columns of it.
//!
//! Everything is deterministic: ties broken by index.

use crate::print::check::Head;
use crate::{Real, Vec3};
use rustc_hash::FxHashMap;
use thiserror::Error;

/// The tool axis per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ToolAxis {
    /// +Z everywhere: a 3-axis printer.
    Vertical,
    /// The most vertical direction in the plane normal to the road (the
    /// road's slope is the tilt), tilted at most `max_tilt` degrees from
    /// +Z: a 5-axis machine.
    Normal {
        /// Largest tilt from +Z (degrees).
        max_tilt: Real,
    },
}

/// Settings of [`sequence`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceSettings {
    /// Largest distance between samples along a road (mm).
    pub step: Real,
    /// Bead width (mm).
    pub width: Real,
    /// Nominal bead height (mm): the plan's layer pitch.
    pub height: Real,
    /// Thinnest bead (mm).
    pub min_height: Real,
    /// Thickest bead (mm).
    pub max_height: Real,
    /// How much more than `max_height` the gap under a bead may be and it
    /// still counts as supported (mm; the bead sags onto it).
    pub support_gap: Real,
    /// How far from the nozzle to look for the next run's start (mm).
    pub search_radius: Real,
    /// The tool axis.
    pub axis: ToolAxis,
    /// How many beads of filler may be stacked under a hole in the layer
    /// below a road ([module docs](self#filler)); 0 refuses those roads.
    pub fill_layers: usize,
}

/// How far inside the bounds of support a bead height is chosen where it
/// can be (mm): the flow is not exact, and a bead read back from the `E`
/// and rounded coordinates of the shortest half-gaps is a few per cent
/// off the one planned ([`SAME_POINT`]).
pub const HEIGHT_MARGIN: Real = 0.02;

/// The default largest distance between samples along a road (mm).
pub const DEFAULT_STEP: Real = 0.5;

/// The default [`SequenceSettings::fill_layers`]: a hole up to five beads
/// deep is filled (the built-in `3d` case's deepest is four).
pub const DEFAULT_FILL_LAYERS: usize = 5;

impl SequenceSettings {
    /// Settings for beads `width × height`: samples every 0.5 mm, beads
    /// from half to one and a half times `height` (at most `max_height`),
    /// a 0.1 mm support gap, next runs looked for within 20 mm.
    pub fn new(width: Real, height: Real, max_height: Real, axis: ToolAxis) -> Self {
        Self {
            step: DEFAULT_STEP,
            width,
            height,
            min_height: 0.5 * height,
            max_height: (1.5 * height).min(max_height).max(height),
            support_gap: 0.1,
            search_radius: 20.0,
            axis,
            fill_layers: DEFAULT_FILL_LAYERS,
        }
    }
}

/// Why [`sequence`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SequenceError {
    /// A setting out of its range.
    #[error("sequence setting {name} must be {range}, got {value}")]
    Setting {
        /// Which.
        name: &'static str,
        /// Its range.
        range: &'static str,
        /// The value.
        value: Real,
    },
    /// Not one rank per road.
    #[error("{ranks} ranks for {roads} roads")]
    Ranks {
        /// Ranks given.
        ranks: usize,
        /// Roads given.
        roads: usize,
    },
    /// A road point that is not finite.
    #[error("road {road} point {point} is not finite: {value:?}")]
    BadPoint {
        /// Road index.
        road: usize,
        /// Point index.
        point: usize,
        /// The value.
        value: [Real; 3],
    },
    /// The head cannot tilt as far as asked without its body reaching
    /// below the tip.
    #[error(
        "a tilt of {tilt}° puts the head's body below its tip (cone height {cone_height} mm, body radius {body_radius} mm): lower max_tilt"
    )]
    Tilt {
        /// The tilt asked for.
        tilt: Real,
        /// The head's cone height.
        cone_height: Real,
        /// The head's body radius.
        body_radius: Real,
    },
}

/// A stretch of road printed in one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Piece {
    /// The road it is part of (index in the input).
    pub road: usize,
    /// Its points, in printing order (the road's vertices and samples).
    pub points: Vec<Vec3>,
    /// The tool axis at each point (unit).
    pub axes: Vec<Vec3>,
    /// The bead height at each point (mm).
    pub heights: Vec<Real>,
    /// Filler laid under `road` ([module docs](self#filler)), not road of
    /// the plan.
    pub filler: bool,
}

impl Piece {
    /// Length along the points (mm).
    pub fn length(&self) -> Real {
        self.points.windows(2).map(|w| (w[1] - w[0]).length()).sum()
    }
}

/// Why a stretch of road is not printed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Refusal {
    /// Nothing under it when it could be printed: an overhang or a bridge
    /// (or the road under it was refused).
    Unsupported,
    /// No order prints it: every way to it waits on something else.
    Unordered,
}

/// A refused stretch of road.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Refused {
    /// The road (index in the input).
    pub road: usize,
    /// Where it starts.
    pub at: [Real; 3],
    /// Its length (mm).
    pub length: Real,
    /// Why.
    pub why: Refusal,
}

/// What [`sequence`] made.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// The pieces in print order.
    pub pieces: Vec<Piece>,
    /// The refused stretches.
    pub refused: Vec<Refused>,
    /// Road length in (mm).
    pub length: Real,
    /// Road length printed (mm).
    pub printed_length: Real,
    /// Road length refused (mm).
    pub refused_length: Real,
    /// Road length not laid between printed samples (mm): the half
    /// segment from a printed sample to a refused one, and the gaps
    /// between pieces of one road that could not be joined (where a piece
    /// meets one printed before and the head, back there, would meet what
    /// was printed since). `length = printed + refused + unjoined`.
    pub unjoined_length: Real,
    /// Those gaps: road segments between two printed samples, not printed.
    pub unjoined_gaps: usize,
    /// Roads given.
    pub roads: usize,
    /// Samples whose axis was set to +Z to break a cycle of tilted heads.
    pub untilted: usize,
    /// The height band (mm) the body's reach allows.
    pub band: Real,
    /// Filler printed (mm), not counted in `printed_length`.
    pub filler_length: Real,
    /// Filler planned but refused (mm).
    pub filler_refused_length: Real,
    /// Filler roads planned (stretches of a hole at one level).
    pub fills: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Open,
    Printed,
    Refused,
}

struct Sample {
    at: Vec3,
    axis: Vec3,
    road: u32,
    /// Length of road this sample stands for (half of each neighbour gap).
    len: Real,
}

/// Cubic cells of sample ids.
struct Cells {
    size: Real,
    map: FxHashMap<(i32, i32, i32), Vec<u32>>,
}

impl Cells {
    fn key(&self, p: Vec3) -> (i32, i32, i32) {
        let k = |v: Real| (v / self.size).floor() as i32;
        (k(p.x), k(p.y), k(p.z))
    }
    fn insert(&mut self, p: Vec3, id: u32) {
        let k = self.key(p);
        self.map.entry(k).or_default().push(id);
    }
    fn remove(&mut self, p: Vec3, id: u32) {
        let k = self.key(p);
        if let Some(v) = self.map.get_mut(&k) {
            if let Some(i) = v.iter().position(|&x| x == id) {
                v.swap_remove(i);
            }
        }
    }
    /// Ids in the cells overlapping the box `lo..hi`; `f` returns true to stop.
    fn any(&self, lo: Vec3, hi: Vec3, mut f: impl FnMut(u32) -> bool) -> bool {
        let (a, b) = (self.key(lo), self.key(hi));
        for i in a.0..=b.0 {
            for j in a.1..=b.1 {
                for k in a.2..=b.2 {
                    if let Some(v) = self.map.get(&(i, j, k)) {
                        for &id in v {
                            if f(id) {
                                return true;
                            }
                        }
                    }
                }
            }
        }
        false
    }
}

/// The tool axis for a road with unit tangent `t`: the most vertical unit
/// vector normal to `t`, tilted at most `max_tilt` (radians) from +Z.
pub fn normal_axis(t: Vec3, max_tilt: Real) -> Vec3 {
    let n = Vec3::Z - t * t.z;
    let Some(n) = n.try_normalize() else {
        // A vertical road: any horizontal axis is normal; +Z keeps it
        // printable as a 3-axis road.
        return Vec3::Z;
    };
    let tilt = n.z.clamp(-1.0, 1.0).acos();
    if tilt <= max_tilt {
        return n;
    }
    // Tilt towards n, only as far as allowed.
    let h = Vec3::new(n.x, n.y, 0.0).normalize_or_zero();
    Vec3::Z * max_tilt.cos() + h * max_tilt.sin()
}

/// The largest change of a tilted axis's heading from one sample to the
/// next (degrees).
///
/// A machine interpolates its joints linearly between two poses, so a
/// turn of `ΔC` sweeps a tip `r` from the turn axis up to
/// `r·(1 − cos(ΔC/2))` off the road: 0.017 mm at `r` = 50 mm for 3°, but
/// 8.8 mm at 30 mm for the 90° a heading can swing through where the axis
/// passes near vertical (the kinematic singularity). Holding the heading
/// there costs little: the axis leaves the road's normal plane by at most
/// its own (small) tilt.
pub const MAX_HEADING_STEP_DEG: Real = 3.0;

/// Below this tilt (degrees) an axis's heading is free: the previous one is
/// kept.
pub const FREE_TILT_DEG: Real = 1.0;

/// Rate-limits the headings of the axes along one road: each heading
/// (a line: a tilt of `−τ` about heading `ψ` is `τ` about `ψ + 180°`)
/// turns at most [`MAX_HEADING_STEP_DEG`] per sample towards the wanted
/// one, and is held where the wanted tilt is below [`FREE_TILT_DEG`]; the
/// tilt is the wanted one projected onto the heading, `τ·cos(ψ − ψ_w)`, so
/// it never grows (the head stays as clear of the bed) and passes through
/// 0 where the road's heading swings fastest. The first heading is the
/// first one with a tilt above [`FREE_TILT_DEG`].
fn steady_headings(axes: &mut [Vec3]) {
    let free = FREE_TILT_DEG.to_radians();
    let max_step = MAX_HEADING_STEP_DEG.to_radians();
    let polar = |n: Vec3| {
        let tilt = n.z.clamp(-1.0, 1.0).acos();
        (tilt, n.y.atan2(n.x))
    };
    let Some(mut held) = axes
        .iter()
        .map(|&n| polar(n))
        .find(|&(tilt, _)| tilt > free)
        .map(|(_, psi)| psi)
    else {
        // Nowhere tilted enough to have a heading: vertical throughout.
        axes.iter_mut().for_each(|n| *n = Vec3::Z);
        return;
    };
    let pi = std::f64::consts::PI;
    for n in axes.iter_mut() {
        let (tilt, psi) = polar(*n);
        if tilt > free {
            // The wanted heading's line nearest the held one.
            let d = (psi - held + 0.5 * pi).rem_euclid(pi) - 0.5 * pi;
            held += d.clamp(-max_step, max_step);
        }
        let a = tilt * (psi - held).cos();
        *n = Vec3::new(a.sin() * held.cos(), a.sin() * held.sin(), a.cos());
    }
}

/// The lowest point of the head (tip disk, cone top, body bottom) at tip
/// `p` with tool axis `n`.
fn head_bottom(head: &Head, p: Vec3, n: Vec3) -> Real {
    let sin = (1.0 - n.z * n.z).max(0.0).sqrt();
    let rim = |along: Real, radius: Real| p.z + along * n.z - radius * sin;
    rim(0.0, head.tip_radius)
        .min(rim(head.cone_height, head.cone_top_radius()))
        .min(rim(head.cone_height, head.body_radius))
}

/// `n`, tilted back towards +Z (in 1° steps) until the head at `p` is
/// clear of the bed.
fn clear_of_bed(head: &Head, p: Vec3, n: Vec3) -> Vec3 {
    if head_bottom(head, p, n) >= 0.0 {
        return n;
    }
    let lean = Vec3::new(n.x, n.y, 0.0).normalize_or_zero();
    let mut tilt = n.z.clamp(-1.0, 1.0).acos();
    while tilt > 0.0 {
        tilt = (tilt - 1f64.to_radians()).max(0.0);
        let m = Vec3::Z * tilt.cos() + lean * tilt.sin();
        if head_bottom(head, p, m) >= 0.0 {
            return m;
        }
    }
    Vec3::Z
}

/// Orders `roads` (each a polyline of the nozzle tip) for printing with
/// `head` (see the [module docs](self)). Never panics.
pub fn sequence(
    roads: &[Vec<Vec3>],
    head: &Head,
    settings: &SequenceSettings,
) -> Result<Sequence, SequenceError> {
    sequence_ranked(roads, None, head, settings)
}

/// [`sequence`] with a rank per road (the layer of a curved-layer plan):
/// runs start on the lowest rank with a road that can start, nearest
/// first, before any other rule; the precedence graph is the same, so a
/// road of a higher rank still goes first where it must.
pub fn sequence_ranked(
    roads: &[Vec<Vec3>],
    ranks: Option<&[u32]>,
    head: &Head,
    settings: &SequenceSettings,
) -> Result<Sequence, SequenceError> {
    let s = settings;
    if let Some(r) = ranks {
        if r.len() != roads.len() {
            return Err(SequenceError::Ranks {
                ranks: r.len(),
                roads: roads.len(),
            });
        }
    }
    for (name, value, ok, range) in [
        ("step", s.step, s.step > 1e-3, "> 0.001 mm"),
        ("width", s.width, s.width > 0.0, "> 0"),
        ("height", s.height, s.height > 0.0, "> 0"),
        (
            "min_height",
            s.min_height,
            s.min_height > 0.0 && s.min_height <= s.height,
            "in (0, height]",
        ),
        (
            "max_height",
            s.max_height,
            s.max_height >= s.height,
            ">= height",
        ),
        ("support_gap", s.support_gap, s.support_gap >= 0.0, ">= 0"),
        (
            "search_radius",
            s.search_radius,
            s.search_radius >= 0.0,
            ">= 0",
        ),
    ] {
        if !(value.is_finite() && ok) {
            return Err(SequenceError::Setting { name, range, value });
        }
    }
    let max_tilt = match s.axis {
        ToolAxis::Vertical => 0.0,
        ToolAxis::Normal { max_tilt } => {
            if !(max_tilt.is_finite() && (0.0..=89.0).contains(&max_tilt)) {
                return Err(SequenceError::Setting {
                    name: "max_tilt",
                    range: "in [0, 89] degrees",
                    value: max_tilt,
                });
            }
            max_tilt.to_radians()
        }
    };
    for (i, road) in roads.iter().enumerate() {
        if let Some((j, q)) = road.iter().enumerate().find(|(_, q)| !q.is_finite()) {
            return Err(SequenceError::BadPoint {
                road: i,
                point: j,
                value: q.to_array(),
            });
        }
    }
    if s.fill_layers > MAX_FILL_LAYERS {
        return Err(SequenceError::Setting {
            name: "fill_layers",
            range: "at most 10",
            value: s.fill_layers as Real,
        });
    }
    // Filler fills holes in a stack of layers: without ranks there are
    // none (a volumetric plan's unsupported roads would stand on columns
    // of it).
    let fills = match ranks {
        Some(ranks) if s.fill_layers > 0 => fillers(roads, ranks, head, s, max_tilt),
        _ => Vec::new(),
    };
    if fills.is_empty() {
        return order(roads, ranks, roads.len(), head, s, max_tilt);
    }
    let mut all = roads.to_vec();
    let mut all_ranks = ranks.map(<[u32]>::to_vec).unwrap_or_default();
    for (poly, _, rank) in &fills {
        all.push(poly.clone());
        all_ranks.push(*rank);
    }
    let mut seq = order(&all, Some(&all_ranks), roads.len(), head, s, max_tilt)?;
    for piece in &mut seq.pieces {
        if piece.filler {
            piece.road = fills[piece.road - roads.len()].1;
        }
    }
    seq.fills = fills.len();
    Ok(seq)
}

/// Road points nearer than this are one sample (mm). The writer lays each
/// sample's bead half-way to the next, and the G-code rounds coordinates
/// to 0.1 µm and `E` to 10 nm of filament: over a 10 µm half-gap the bead
/// read back from them is within a few per cent of the one written (a 1 µm
/// move reads back as any bead at all).
pub const SAME_POINT: Real = 0.02;

/// The most filler levels [`SequenceSettings::fill_layers`] may ask for.
pub const MAX_FILL_LAYERS: usize = 10;

/// The samples of `roads` (validated) and each road's range of them: its
/// vertices and points at most `step` apart, with the tool axis from the
/// tangent averaged over ±1 mm.
fn sample_roads(
    roads: &[Vec<Vec3>],
    head: &Head,
    s: &SequenceSettings,
    max_tilt: Real,
) -> (Vec<Sample>, Vec<std::ops::Range<usize>>) {
    let mut samples: Vec<Sample> = Vec::new();
    let mut spans: Vec<std::ops::Range<usize>> = Vec::with_capacity(roads.len());
    for (r, road) in roads.iter().enumerate() {
        let first = samples.len();
        let mut pts: Vec<Vec3> = Vec::new();
        for w in road.windows(2) {
            let (a, b) = (w[0], w[1]);
            let n = ((b - a).length() / s.step).ceil().max(1.0) as usize;
            for k in 0..n {
                pts.push(a + (b - a) * (k as Real / n as Real));
            }
        }
        if let Some(&last) = road.last() {
            pts.push(last);
        }
        // Points nearer than the G-code's resolution are one: a move
        // between them reads back as any bead at all.
        pts.dedup_by(|a, b| (*a - *b).length() < SAME_POINT);
        let arc: Vec<Real> = std::iter::once(0.0)
            .chain(pts.windows(2).scan(0.0, |acc, w| {
                *acc += (w[1] - w[0]).length();
                Some(*acc)
            }))
            .collect();
        let at = |a: Real| -> Vec3 {
            let i = arc.partition_point(|&x| x < a).min(pts.len() - 1);
            if i == 0 {
                return pts[0];
            }
            let (a0, a1) = (arc[i - 1], arc[i]);
            let t = if a1 > a0 { (a - a0) / (a1 - a0) } else { 0.0 };
            pts[i - 1] + (pts[i] - pts[i - 1]) * t.clamp(0.0, 1.0)
        };
        let total = arc.last().copied().unwrap_or(0.0);
        for (k, &p) in pts.iter().enumerate() {
            let axis = match s.axis {
                ToolAxis::Vertical => Vec3::Z,
                ToolAxis::Normal { .. } => {
                    let (a0, a1) = ((arc[k] - 1.0).max(0.0), (arc[k] + 1.0).min(total));
                    match (at(a1) - at(a0)).try_normalize() {
                        Some(t) => clear_of_bed(head, p, normal_axis(t, max_tilt)),
                        None => Vec3::Z,
                    }
                }
            };
            let prev = if k > 0 { arc[k] - arc[k - 1] } else { 0.0 };
            let next = if k + 1 < pts.len() {
                arc[k + 1] - arc[k]
            } else {
                0.0
            };
            samples.push(Sample {
                at: p,
                axis,
                road: r as u32,
                len: 0.5 * (prev + next),
            });
        }
        if matches!(s.axis, ToolAxis::Normal { .. }) {
            let mut axes: Vec<Vec3> = samples[first..].iter().map(|q| q.axis).collect();
            steady_headings(&mut axes);
            for (q, a) in samples[first..].iter_mut().zip(axes) {
                q.axis = a;
            }
        }
        spans.push(first..samples.len());
    }
    (samples, spans)
}

/// Orders `roads` (validated), of which those from `n_roads` on are
/// filler.
fn order(
    roads: &[Vec<Vec3>],
    ranks: Option<&[u32]>,
    n_roads: usize,
    head: &Head,
    s: &SequenceSettings,
    max_tilt: Real,
) -> Result<Sequence, SequenceError> {
    let (mut samples, spans) = sample_roads(roads, head, s, max_tilt);
    let tilt_used = samples
        .iter()
        .map(|q| q.axis.z.clamp(-1.0, 1.0).acos())
        .fold(0.0, Real::max);
    let band = head.cone_height * tilt_used.cos() - head.body_radius * tilt_used.sin();
    if band <= 0.0 {
        return Err(SequenceError::Tilt {
            tilt: tilt_used.to_degrees(),
            cone_height: head.cone_height,
            body_radius: head.body_radius,
        });
    }
    // Strictly inside: a body point is at least `band` above its tip.
    let band = band - 1e-6;

    let n = samples.len();
    let mut state = vec![State::Open; n];
    let mut heights = vec![0.0; n];
    let road_of: Vec<usize> = samples.iter().map(|q| q.road as usize).collect();
    let mut open = Cells {
        size: 1.0,
        map: FxHashMap::default(),
    };
    let mut printed = Cells {
        size: 1.0,
        map: FxHashMap::default(),
    };
    for (i, q) in samples.iter().enumerate() {
        open.insert(q.at, i as u32);
    }
    // Open samples by height, for the lowest one (lazily skipping done).
    let mut by_z: Vec<u32> = (0..n as u32).collect();
    by_z.sort_by(|&a, &b| {
        samples[a as usize]
            .at
            .z
            .total_cmp(&samples[b as usize].at.z)
            .then(a.cmp(&b))
    });
    let mut low = 0usize;
    // With ranks: open samples by rank, then height.
    let sample_rank: Vec<u32> = match ranks {
        Some(r) => samples.iter().map(|q| r[q.road as usize]).collect(),
        None => Vec::new(),
    };
    let rank = |e: usize| sample_rank.get(e).copied().unwrap_or(0);
    let mut by_rank: Vec<u32> = Vec::new();
    if ranks.is_some() {
        by_rank = by_z.clone();
        by_rank.sort_by_key(|&a| rank(a as usize));
    }
    let mut low_rank = 0usize;

    let tan_a = head.cone_half_angle.to_radians().tan();
    let r0 = head.tip_radius + s.width / 2.0;
    let press = head.press_depth;
    // Open samples more than the band below are held by the band rule, so
    // the cone need only be looked for that far down.
    let depth = head.cone_height.min(band);
    let reach = r0
        + 0.5 * s.step
        + depth
            * (head.cone_half_angle.to_radians() + max_tilt)
                .tan()
                .min(1e3);
    let reach = reach.min(head.body_radius + s.width / 2.0);
    let tol = 1e-6;
    // How far above a sample a tilted head's cone may start.
    let rise = reach * max_tilt.sin() + tol;

    // Does open sample r's head meet p (r before p)?
    let blocks = |samples: &[Sample], r: usize, p: Vec3| -> bool {
        let q = &samples[r];
        let d = p - q.at;
        let dz = d.dot(q.axis);
        if dz <= press + tol || dz > head.cone_height {
            return false;
        }
        let rho2 = (d.length_squared() - dz * dz).max(0.0);
        // Half a step wider: the road between samples is material too.
        let lim = r0 + 0.5 * s.step + dz * tan_a;
        rho2 < lim * lim
    };

    // The precedence graph: for every sample, the samples its head would
    // meet (within the band; beyond it the band rule holds them), and for
    // every sample the number of open samples that must come first.
    let mut all = Cells {
        size: 1.0,
        map: FxHashMap::default(),
    };
    for (i, q) in samples.iter().enumerate() {
        all.insert(q.at, i as u32);
    }
    let depth = depth + tol;
    let targets = |samples: &[Sample], r: usize| -> Vec<u32> {
        let q = samples[r].at;
        let lo = Vec3::new(q.x - reach, q.y - reach, q.z - rise);
        let hi = Vec3::new(q.x + reach, q.y + reach, q.z + depth);
        let mut out = Vec::new();
        all.any(lo, hi, |id| {
            if id as usize != r && blocks(samples, r, samples[id as usize].at) {
                out.push(id);
            }
            false
        });
        out
    };
    let mut lists: Vec<Vec<u32>> = (0..n).map(|r| targets(&samples, r)).collect();
    let mut need = vec![0u32; n];
    for l in &lists {
        for &p in l {
            need[p as usize] += 1;
        }
    }

    let mut seq = Sequence {
        pieces: Vec::new(),
        refused: Vec::new(),
        length: samples
            .iter()
            .filter(|q| (q.road as usize) < n_roads)
            .map(|q| q.len)
            .sum(),
        printed_length: 0.0,
        refused_length: 0.0,
        unjoined_length: 0.0,
        unjoined_gaps: 0,
        roads: n_roads,
        untilted: 0,
        band,
        filler_length: 0.0,
        filler_refused_length: 0.0,
        fills: 0,
    };
    let mut pos: Option<Vec3> = None;
    let mut top = Real::NEG_INFINITY;
    // Per sample: whether a piece laid the segment to the next sample.
    let mut laid = vec![false; n];
    // Unprinted stretch ends by 2-D cell, for the nearest start.
    let mut ends: FxHashMap<(i32, i32), Vec<u32>> = FxHashMap::default();
    let end_key = |p: Vec3| ((p.x / 2.0).floor() as i32, (p.y / 2.0).floor() as i32);
    for span in &spans {
        if !span.is_empty() {
            for i in [span.start, span.end - 1] {
                ends.entry(end_key(samples[i].at))
                    .or_default()
                    .push(i as u32);
            }
        }
    }

    // The view of the state the decisions read (rebuilt after each change).
    macro_rules! ctx {
        ($zmin:expr) => {
            Ctx {
                samples: &samples,
                state: &state,
                open: &open,
                printed: &printed,
                spans: &spans,
                road_of: &road_of,
                settings: s,
                zmin: $zmin,
                band,
                reach,
                rise,
                cone_height: head.cone_height,
                head,
                blocks: &blocks,
                need: &need,
                laid: &laid,
                top,
            }
        };
    }
    loop {
        while low < n && state[by_z[low] as usize] != State::Open {
            low += 1;
        }
        if low == n {
            break;
        }
        let zmin = samples[by_z[low] as usize].at.z;
        let ctx = ctx!(zmin);
        while low_rank < by_rank.len() && state[by_rank[low_rank] as usize] != State::Open {
            low_rank += 1;
        }
        let rmin = by_rank.get(low_rank).map(|&e| rank(e as usize));
        // The next run's start: the nearest ready stretch end.
        let mut start: Option<(usize, i32)> = None;
        if let Some(at) = pos {
            let cells = (s.search_radius / 2.0).ceil() as i32;
            let (cx, cy) = end_key(at);
            let mut best: Option<(Real, usize)> = None;
            for ring in 0..=cells {
                if let Some((d, _)) = best {
                    // Every end in a further ring is at least this far.
                    if d < 2.0 * (ring as Real - 1.0).max(0.0) {
                        break;
                    }
                }
                let mut cand: Vec<(Real, usize)> = Vec::new();
                for ix in (cx - ring)..=(cx + ring) {
                    for iy in (cy - ring)..=(cy + ring) {
                        if (ix - cx).abs() != ring && (iy - cy).abs() != ring {
                            continue;
                        }
                        if let Some(v) = ends.get_mut(&(ix, iy)) {
                            // Drop what is no longer an open stretch end.
                            v.retain(|&e| {
                                let e = e as usize;
                                state[e] == State::Open && ctx.is_end(e)
                            });
                            v.sort_unstable();
                            v.dedup();
                            for &e in v.iter() {
                                let e = e as usize;
                                cand.push(((samples[e].at - at).length(), e));
                            }
                        }
                    }
                }
                cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                for (d, e) in cand {
                    if best.is_some_and(|(bd, _)| bd <= d) || d > s.search_radius {
                        break;
                    }
                    if rmin.is_none_or(|r| rank(e) == r) && ctx.can_start(e) {
                        best = Some((d, e));
                        break;
                    }
                }
            }
            if let Some((_, e)) = best {
                start = Some((e, ctx.direction(e)));
            }
        }
        // Ready samples of the lowest rank that cannot start and never will:
        // with nothing under them (what could come under them would be
        // printed first, so they would not be ready), or lone (no open
        // neighbour on their road) and unable to join one (what is printed
        // around them only grows). Left open they would hold the rank above
        // them, and that the one above, each a run cut short.
        let mut stuck: Vec<usize> = Vec::new();
        if let (None, Some(r)) = (start, rmin) {
            // The lowest rank's samples, lowest first, that can start.
            for &e in &by_rank[low_rank..] {
                let e = e as usize;
                if rank(e) != r {
                    break;
                }
                if state[e] == State::Open && samples[e].at.z <= zmin + band && ctx.ready(e) {
                    if ctx.can_start(e) {
                        start = Some((e, ctx.direction(e)));
                        break;
                    }
                    if ctx.is_lone(e) || ctx.support(e).is_none() {
                        stuck.push(e);
                    }
                }
            }
        }
        if start.is_none() && !stuck.is_empty() {
            for e in stuck {
                let why = if ctx!(zmin).support(e).is_none() {
                    Refusal::Unsupported
                } else {
                    Refusal::Unordered
                };
                refuse(&mut seq, &mut state, &samples, &mut open, e, why, n_roads);
                for &q in &lists[e] {
                    need[q as usize] -= 1;
                }
            }
            continue;
        }
        let start = match start {
            Some(s) => s,
            None => {
                // The lowest open samples, in order, that can start a run.
                let mut found = None;
                let mut k = low;
                let mut looked = 0;
                // The lowest sample that could be printed but for support.
                let mut unsupported: Option<usize> = None;
                // Ready samples are few and cheap to find; looking at the
                // lowest 512 of them bounds the support queries.
                while k < n && looked < 512 {
                    let e = by_z[k] as usize;
                    k += 1;
                    if samples[e].at.z > zmin + band {
                        break;
                    }
                    if state[e] != State::Open || !ctx.ready(e) {
                        continue;
                    }
                    looked += 1;
                    if ctx.can_start(e) {
                        found = Some(e);
                        break;
                    }
                    if unsupported.is_none() && ctx.support(e).is_none() {
                        unsupported = Some(e);
                    }
                }
                match found {
                    Some(e) => (e, ctx.direction(e)),
                    None => {
                        // Nothing can start: refuse what will never have
                        // support (the lowest such), else break a cycle of
                        // tilted heads, else refuse the lowest sample.
                        let e = unsupported.unwrap_or(by_z[low] as usize);
                        let blockers =
                            if unsupported.is_none() && matches!(s.axis, ToolAxis::Normal { .. }) {
                                ctx.blockers(e)
                                    .into_iter()
                                    .filter(|&b| samples[b].axis != Vec3::Z)
                                    .collect()
                            } else {
                                Vec::new()
                            };
                        let why = if ctx.ready(e) && ctx.support(e).is_none() {
                            Refusal::Unsupported
                        } else {
                            Refusal::Unordered
                        };
                        if !blockers.is_empty() {
                            // Tilted heads waiting on each other: the
                            // 3-axis relation has no cycles.
                            for b in blockers {
                                for &q in &lists[b] {
                                    need[q as usize] -= 1;
                                }
                                samples[b].axis = Vec3::Z;
                                lists[b] = targets(&samples, b);
                                for &q in &lists[b] {
                                    need[q as usize] += 1;
                                }
                                seq.untilted += 1;
                            }
                            continue;
                        }
                        refuse(&mut seq, &mut state, &samples, &mut open, e, why, n_roads);
                        for &q in &lists[e] {
                            need[q as usize] -= 1;
                        }
                        for j in [e.wrapping_sub(1), e + 1] {
                            if spans[road_of[e]].contains(&j) && state[j] == State::Open {
                                ends.entry(end_key(samples[j].at))
                                    .or_default()
                                    .push(j as u32);
                            }
                        }
                        continue;
                    }
                }
            }
        };
        // The run: from the printed sample behind the start (if any, so
        // the road is joined), then while the next sample is ready and
        // supported.
        let (mut i, dir) = start;
        let road = road_of[i];
        let span = spans[road].clone();
        let mut run: Vec<usize> = Vec::new();
        let behind = i as i64 - dir as i64;
        if behind >= 0
            && span.contains(&(behind as usize))
            && state[behind as usize] == State::Printed
            && clear(&ctx, behind as usize)
            && ctx.between_held(behind as usize, i)
        {
            run.push(behind as usize);
        }
        loop {
            let ctx = ctx!(zmin);
            let h = if ctx.ready(i) && run.last().is_none_or(|&b| ctx.between_held(b, i)) {
                ctx.support(i)
            } else {
                None
            };
            let Some(h) = h.map(|h| ctx.bead_height(i, h)) else {
                break;
            };
            state[i] = State::Printed;
            top = top.max(samples[i].at.z);
            for &q in &lists[i] {
                need[q as usize] -= 1;
            }
            heights[i] = h;
            open.remove(samples[i].at, i as u32);
            printed.insert(samples[i].at, i as u32);
            run.push(i);
            let next = i as i64 + dir as i64;
            if next < 0 || !span.contains(&(next as usize)) {
                break;
            }
            i = next as usize;
            if state[i] != State::Open {
                // Joined to a piece printed before, if the head is clear
                // there now.
                if state[i] == State::Printed {
                    let ctx = ctx!(zmin);
                    if clear(&ctx, i) && run.last().is_some_and(|&b| ctx.between_held(b, i)) {
                        run.push(i);
                    }
                }
                break;
            }
        }
        if let (Some(&first), Some(&last)) = (run.first(), run.last()) {
            for j in [first as i64 - dir as i64, last as i64 + dir as i64] {
                if j >= 0 && span.contains(&(j as usize)) && state[j as usize] == State::Open {
                    let j = j as usize;
                    ends.entry(end_key(samples[j].at))
                        .or_default()
                        .push(j as u32);
                }
            }
        }
        for w in run.windows(2) {
            laid[w[0].min(w[1])] = true;
        }
        if run.len() >= 2 {
            let piece = Piece {
                road,
                points: run.iter().map(|&k| samples[k].at).collect(),
                axes: run.iter().map(|&k| samples[k].axis).collect(),
                heights: run.iter().map(|&k| heights[k]).collect(),
                filler: road >= n_roads,
            };
            if piece.filler {
                seq.filler_length += piece.length();
            } else {
                seq.printed_length += piece.length();
            }
            pos = piece.points.last().copied();
            seq.pieces.push(piece);
        } else if let Some(&k) = run.first() {
            // can_start promised a segment; should it not come, the
            // sample stays material (it was checked as such) and the
            // next run from beside it joins it.
            pos = Some(samples[k].at);
        }
    }
    // What no piece laid between two samples: half of it at each printed
    // end (a refused end's half is in its sample's refused length).
    for span in &spans[..n_roads] {
        for k in span.start..span.end.saturating_sub(1) {
            if laid[k] {
                continue;
            }
            let half = 0.5 * (samples[k + 1].at - samples[k].at).length();
            let ends = [k, k + 1].map(|j| state[j] == State::Printed);
            seq.unjoined_length += half * ends.iter().filter(|&&e| e).count() as Real;
            seq.unjoined_gaps += usize::from(ends[0] && ends[1]);
        }
    }
    merge_refused(&mut seq);
    Ok(seq)
}

/// Is the head clear of everything printed at printed sample `k` (to
/// come back to it and join a road on)? The cone about its axis, and the
/// body by the band: nothing printed more than `band` above it within the
/// body's reach.
fn clear(ctx: &Ctx<'_>, k: usize) -> bool {
    let (samples, head, s) = (ctx.samples, ctx.head, ctx.settings);
    let (p, n) = (samples[k].at, samples[k].axis);
    let tan_a = head.cone_half_angle.to_radians().tan();
    let r0 = head.tip_radius + s.width / 2.0 + 0.5 * s.step;
    let rb = head.body_radius + s.width / 2.0;
    let meets_cone = |id: u32| {
        let id = id as usize;
        if id == k {
            return false;
        }
        let d = samples[id].at - p;
        let dz = d.dot(n);
        if dz <= head.press_depth + 1e-6 || dz > head.cone_height {
            return false;
        }
        let rho2 = (d.length_squared() - dz * dz).max(0.0);
        let lim = r0 + dz * tan_a;
        rho2 < lim * lim
    };
    let r = ctx.reach;
    let cone_lo = Vec3::new(p.x - r, p.y - r, p.z - ctx.rise);
    let cone_hi = Vec3::new(p.x + r, p.y + r, p.z + head.cone_height);
    if ctx.printed.any(cone_lo, cone_hi, meets_cone) {
        return false;
    }
    // The body: only material more than the band above can meet it.
    if ctx.top <= p.z + ctx.band {
        return true;
    }
    let lo = Vec3::new(p.x - rb, p.y - rb, p.z + ctx.band);
    let hi = Vec3::new(p.x + rb, p.y + rb, ctx.top + 1.0);
    !ctx.printed.any(lo, hi, |id| {
        let d = samples[id as usize].at - p;
        d.z > ctx.band && d.x * d.x + d.y * d.y < rb * rb
    })
}

fn refuse(
    seq: &mut Sequence,
    state: &mut [State],
    samples: &[Sample],
    open: &mut Cells,
    e: usize,
    why: Refusal,
    n_roads: usize,
) {
    state[e] = State::Refused;
    open.remove(samples[e].at, e as u32);
    if samples[e].road as usize >= n_roads {
        seq.filler_refused_length += samples[e].len;
        return;
    }
    seq.refused_length += samples[e].len;
    seq.refused.push(Refused {
        road: samples[e].road as usize,
        at: samples[e].at.to_array(),
        length: samples[e].len,
        why,
    });
}

/// Joins refused samples of one road that follow each other in the list.
fn merge_refused(seq: &mut Sequence) {
    let mut out: Vec<Refused> = Vec::with_capacity(seq.refused.len());
    for r in seq.refused.drain(..) {
        match out.last_mut() {
            Some(last) if last.road == r.road && last.why == r.why => last.length += r.length,
            _ => out.push(r),
        }
    }
    seq.refused = out;
}

type Blocks<'a> = dyn Fn(&[Sample], usize, Vec3) -> bool + 'a;

struct Ctx<'a> {
    samples: &'a [Sample],
    state: &'a [State],
    open: &'a Cells,
    printed: &'a Cells,
    spans: &'a [std::ops::Range<usize>],
    road_of: &'a [usize],
    settings: &'a SequenceSettings,
    zmin: Real,
    band: Real,
    reach: Real,
    rise: Real,
    cone_height: Real,
    head: &'a Head,
    blocks: &'a Blocks<'a>,
    need: &'a [u32],
    /// Per sample: whether a piece laid the segment to the next sample.
    laid: &'a [bool],
    /// Highest printed sample.
    top: Real,
}

impl Ctx<'_> {
    /// Open neighbours along the road: is `e` an end of an open stretch?
    fn is_end(&self, e: usize) -> bool {
        let span = &self.spans[self.road_of[e]];
        e == span.start
            || e + 1 == span.end
            || self.state[e - 1] != State::Open
            || self.state[e + 1] != State::Open
    }

    /// The direction a run from `e` goes: away from the done side (at an
    /// end), else up the road.
    fn direction(&self, e: usize) -> i32 {
        let span = &self.spans[self.road_of[e]];
        let open = |j: i64| {
            j >= span.start as i64 && j < span.end as i64 && self.state[j as usize] == State::Open
        };
        match (open(e as i64 - 1), open(e as i64 + 1)) {
            (false, true) => 1,
            (true, false) => -1,
            (false, false) => 1,
            (true, true) => {
                if self.samples[e + 1].at.z >= self.samples[e - 1].at.z {
                    1
                } else {
                    -1
                }
            }
        }
    }

    fn candidates(&self, p: Vec3, mut f: impl FnMut(usize) -> bool) -> bool {
        let r = self.reach;
        let lo = Vec3::new(
            p.x - r,
            p.y - r,
            p.z - self.cone_height.min(self.band + 1e-6),
        );
        let hi = Vec3::new(p.x + r, p.y + r, p.z + self.rise);
        self.open.any(lo, hi, |id| f(id as usize))
    }

    /// Every open sample that must be printed before `e` is done, and the
    /// band allows it.
    fn ready(&self, e: usize) -> bool {
        let p = self.samples[e].at;
        p.z <= self.zmin + self.band && self.need[e] == 0
    }

    /// Is `e` ready with `except` taken as printed?
    fn ready_except(&self, e: usize, except: usize) -> bool {
        let p = self.samples[e].at;
        let own =
            (self.state[except] == State::Open && (self.blocks)(self.samples, except, p)) as u32;
        p.z <= self.zmin + self.band && self.need[e] == own
    }

    /// Can a run start at `e` and lay at least one segment: `e` ready and
    /// supported, and joined to a printed sample behind it or followed by
    /// a ready one?
    /// Has `e` no open neighbour on its road?
    fn is_lone(&self, e: usize) -> bool {
        let span = &self.spans[self.road_of[e]];
        [e.wrapping_sub(1), e + 1]
            .into_iter()
            .all(|j| !span.contains(&j) || self.state[j] != State::Open)
    }

    fn can_start(&self, e: usize) -> bool {
        if !(self.ready(e) && self.support(e).is_some()) {
            return false;
        }
        let span = &self.spans[self.road_of[e]];
        let dir = self.direction(e) as i64;
        let (behind, next) = (e as i64 - dir, e as i64 + dir);
        let inside = |j: i64| j >= 0 && span.contains(&(j as usize));
        let joins = |j: i64| {
            inside(j)
                && self.state[j as usize] == State::Printed
                && clear(self, j as usize)
                && self.between_held(j as usize, e)
        };
        joins(behind)
            || (inside(next)
                && self.state[next as usize] == State::Open
                && self.ready_except(next as usize, e)
                && self.support(next as usize).is_some()
                && self.between_held(e, next as usize))
            || joins(next)
    }

    fn blockers(&self, e: usize) -> Vec<usize> {
        let p = self.samples[e].at;
        let mut out = Vec::new();
        self.candidates(p, |r| {
            if r != e && (self.blocks)(self.samples, r, p) {
                out.push(r);
            }
            false
        });
        out
    }

    /// The bead height at `e` if something printed (or the bed) is under it.
    fn support(&self, e: usize) -> Option<Real> {
        let s = self.settings;
        let q = &self.samples[e];
        let mut best: Option<Real> = None;
        self.under(q.at, q.axis, |d, _| {
            if best.is_none_or(|b| d < b) {
                best = Some(d);
            }
        });
        best.map(|d| d.clamp(s.min_height, s.max_height))
    }

    /// Points of the road from sample `a` towards `b`, with their tool
    /// axes, at most `w/4` apart (at least every quarter of the way), up
    /// to `to` of the way (not `a` itself): where the writer lays the road
    /// between the two, and the checker reads it.
    fn between(&self, a: usize, b: usize, to: Real) -> impl Iterator<Item = (Vec3, Vec3)> + '_ {
        let (p, q) = (&self.samples[a], &self.samples[b]);
        let n = (((q.at - p.at).length() / (0.25 * self.settings.width)).ceil() as usize).max(4);
        (1..n)
            .map(move |k| k as Real / n as Real)
            .take_while(move |&t| t <= to + 1e-9)
            .map(move |t| {
                let axis = (p.axis * (1.0 - t) + q.axis * t)
                    .try_normalize()
                    .unwrap_or(p.axis);
                (p.at + (q.at - p.at) * t, axis)
            })
    }

    /// Is something printed (or the bed) under the road between samples
    /// `a` and `b`, all the way? The writer lays the road between them in
    /// a straight line; where nothing is under part of it, it crosses a
    /// gap in what is below and is not laid.
    fn between_held(&self, a: usize, b: usize) -> bool {
        let laid = self.as_laid();
        self.between(a, b, 1.0)
            .all(|(p, n)| laid.under_until(p, n, |_, _| true))
    }

    /// Calls `f(d, bed)` for what is under `p` along `n`, `d` below it:
    /// the bed within `h_max + gap`, and each point of the printed road as
    /// laid (each printed sample and the segments pieces laid from it, its
    /// point nearest the tip) within `3w/4` of the axis and between
    /// `h_min/2` and `h_max + gap` below.
    fn under(&self, p: Vec3, n: Vec3, mut f: impl FnMut(Real, bool)) {
        self.as_laid().under_until(p, n, |d, bed| {
            f(d, bed);
            false
        });
    }

    /// The printed road, for the support queries.
    fn as_laid(&self) -> Laid<'_> {
        Laid {
            samples: self.samples,
            cells: self.printed,
            laid: self.laid,
            s: self.settings,
        }
    }

    /// What is under `p` along `n`: `(d, bed)` for each of [`Ctx::under`].
    fn under_list(&self, p: Vec3, n: Vec3) -> Vec<(Real, bool)> {
        let mut out = Vec::new();
        self.under(p, n, |d, bed| out.push((d, bed)));
        out
    }

    /// The bead heights `under` (an [`Ctx::under_list`]) holds, as
    /// intervals within `[h_min, h_max]`, `margin` inside their support
    /// bounds: material `d` below holds a bead `h` when `h/2 ≤ d ≤ h + gap`
    /// (the bead rests on it, at most `gap` above it, and does not press it
    /// more than half a bead), the bed when `d ≤ h + gap`.
    fn held(&self, under: &[(Real, bool)], margin: Real) -> Vec<(Real, Real)> {
        let s = self.settings;
        let out = under
            .iter()
            .filter_map(|&(d, bed)| {
                let lo = (d - s.support_gap + margin).max(s.min_height);
                let hi = if bed {
                    s.max_height
                } else {
                    (2.0 * d - margin).min(s.max_height)
                };
                (lo <= hi).then_some((lo, hi))
            })
            .collect();
        merged(out)
    }

    /// The bead height for `e`, supported at `h0` (its [`Ctx::support`]):
    /// the writer lays each sample's bead half-way to its neighbours on
    /// the road, and there the material under it may be other than under
    /// the sample (the end of a road below, the bed's edge of reach). Of
    /// the heights supported at the sample and along both half-ways
    /// ([`Ctx::between`]), the one nearest `h0`, as far as [`HEIGHT_MARGIN`]
    /// inside the bounds of support as it can be; `h0` where there is none
    /// (the road between is then over a gap the checker reports).
    fn bead_height(&self, e: usize, h0: Real) -> Real {
        let q = &self.samples[e];
        let span = &self.spans[self.road_of[e]];
        let mut points: Vec<Vec<(Real, bool)>> = vec![self.under_list(q.at, q.axis)];
        for j in [e.wrapping_sub(1), e + 1] {
            if span.contains(&j) {
                points.extend(self.between(e, j, 0.5).map(|(p, n)| self.under_list(p, n)));
            }
        }
        for margin in [1.0, 0.5, 0.25, 0.0].map(|f| f * HEIGHT_MARGIN) {
            let mut ok = vec![(Real::NEG_INFINITY, Real::INFINITY)];
            for under in &points {
                let there = self.held(under, margin);
                ok = merged(
                    ok.iter()
                        .flat_map(|&(a, b)| {
                            there
                                .iter()
                                .map(move |&(c, d)| (a.max(c), b.min(d)))
                                .filter(|(lo, hi)| lo <= hi)
                        })
                        .collect(),
                );
                if ok.is_empty() {
                    break;
                }
            }
            if let Some(h) = ok
                .iter()
                .map(|&(lo, hi)| h0.clamp(lo, hi))
                .min_by(|a, b| (a - h0).abs().total_cmp(&(b - h0).abs()))
            {
                return h;
            }
        }
        h0
    }
}

/// Road as laid, as the support queries read it: samples in `cells`, and
/// the segments `laid` from them.
#[derive(Clone, Copy)]
struct Laid<'a> {
    samples: &'a [Sample],
    cells: &'a Cells,
    laid: &'a [bool],
    s: &'a SequenceSettings,
}

impl Laid<'_> {
    /// [`Ctx::under`] until `f` returns true (then true).
    fn under_until(&self, p: Vec3, n: Vec3, mut f: impl FnMut(Real, bool) -> bool) -> bool {
        let (samples, laid, s) = (self.samples, self.laid, self.s);
        let lo_d = s.min_height / 2.0;
        let hi_d = s.max_height + s.support_gap;
        let radial = 0.75 * s.width;
        if n.z > 1e-9 {
            let bed = p.z / n.z;
            if bed <= hi_d && f(bed, true) {
                return true;
            }
        }
        // A segment reaches at most a step from its sample; what is under
        // `p` along an axis tilted up from the bed is at most `radial`
        // above it.
        let r = hi_d + radial + s.step;
        let mut consider = |c: Vec3| -> bool {
            let d = p - c;
            let dz = d.dot(n);
            if dz < lo_d || dz > hi_d {
                return false;
            }
            (d.length_squared() - dz * dz).max(0.0) <= radial * radial && f(dz, false)
        };
        let hi = Vec3::new(p.x + r, p.y + r, p.z + radial + s.step);
        self.cells.any(p - Vec3::splat(r), hi, |id| {
            let k = id as usize;
            let a = samples[k].at;
            if consider(a) {
                return true;
            }
            if laid[k] {
                let b = samples[k + 1].at;
                let ab = b - a;
                let t = ((p - a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
                return consider(a + ab * t);
            }
            false
        })
    }
}

/// Filler for the holes in the layers under `roads` (validated, ranked
/// `ranks`; [module docs](self#filler)): per filler road its polyline, the
/// road it lies under and its rank.
fn fillers(
    roads: &[Vec<Vec3>],
    ranks: &[u32],
    head: &Head,
    s: &SequenceSettings,
    max_tilt: Real,
) -> Vec<(Vec<Vec3>, usize, u32)> {
    let (samples, spans) = sample_roads(roads, head, s, max_tilt);
    let mut cells = Cells {
        size: 1.0,
        map: FxHashMap::default(),
    };
    for (i, q) in samples.iter().enumerate() {
        cells.insert(q.at, i as u32);
    }
    // The whole plan as if printed: every segment of every road laid.
    let laid: Vec<bool> = (0..samples.len())
        .map(|k| k + 1 < spans[samples[k].road as usize].end)
        .collect();
    let h = s.height;
    // Is the level of `q` (along `n`) taken, by the plan's road (printed
    // or not, within `w/2` of the axis and `h_min/2` of the level) or by
    // the bed?
    let taken = |q: Vec3, n: Vec3| -> bool {
        let (lo, radial) = (0.5 * s.min_height, 0.5 * s.width);
        if n.z > 1e-9 && q.z / n.z < lo {
            return true;
        }
        let hit = |c: Vec3| {
            let d = q - c;
            let dz = d.dot(n);
            dz.abs() < lo && (d.length_squared() - dz * dz).max(0.0) < radial * radial
        };
        let r = lo + radial + s.step;
        cells.any(q - Vec3::splat(r), q + Vec3::splat(r), |id| {
            let k = id as usize;
            let a = samples[k].at;
            if hit(a) {
                return true;
            }
            if laid[k] {
                let ab = samples[k + 1].at - a;
                let t = ((q - a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
                return hit(a + ab * t);
            }
            false
        })
    };
    let plan = Laid {
        samples: &samples,
        cells: &cells,
        laid: &laid,
        s,
    };
    let held = |q: Vec3, n: Vec3| plan.under_until(q, n, |_, _| true);
    // How many beads of filler the column under `q` needs: 0 where
    // something is under it, `j` where the `j`-th bead down rests on
    // printed road or the bed, `j − 1` where that level is road already;
    // `None` deeper than `fill_layers`.
    let need = |q: Vec3, n: Vec3| -> Option<usize> {
        if held(q, n) {
            return Some(0);
        }
        (1..=s.fill_layers).find_map(|j| {
            let c = q - n * (j as Real * h);
            if taken(c, n) {
                Some(j - 1)
            } else if held(c, n) {
                Some(j)
            } else {
                None
            }
        })
    };
    let mut out = Vec::new();
    for (r, span) in spans.iter().enumerate() {
        if span.len() < 2 {
            continue;
        }
        // The road as points at most `w/4` apart, with their axes.
        let mut pts: Vec<(Vec3, Vec3)> = vec![(samples[span.start].at, samples[span.start].axis)];
        for k in span.start..span.end - 1 {
            let (a, b) = (&samples[k], &samples[k + 1]);
            let m = (((b.at - a.at).length() / (0.25 * s.width)).ceil() as usize).max(4);
            for i in 1..=m {
                let t = i as Real / m as Real;
                let axis = (a.axis * (1.0 - t) + b.axis * t)
                    .try_normalize()
                    .unwrap_or(a.axis);
                pts.push((a.at + (b.at - a.at) * t, axis));
            }
        }
        let depth: Vec<Option<usize>> = pts.iter().map(|&(q, n)| need(q, n)).collect();
        let gap = |k: usize| (pts[k].0 - pts[k - 1].0).length();
        for j in 1..=s.fill_layers {
            let mut i = 0;
            while i < pts.len() {
                if depth[i].is_none_or(|d| d < j) {
                    i += 1;
                    continue;
                }
                let a = i;
                while i < pts.len() && depth[i].is_some_and(|d| d >= j) {
                    i += 1;
                }
                // The filler's ends lap `w/2` along the road onto what is
                // beside the hole (so a hole under a road's last point
                // still gets a filler a bead long).
                let (mut lo, mut hi, mut back, mut on) = (a, i, 0.0, 0.0);
                while lo > 0 && back < 0.5 * s.width {
                    back += gap(lo);
                    lo -= 1;
                }
                while hi < pts.len() && on < 0.5 * s.width {
                    on += gap(hi);
                    hi += 1;
                }
                let below = j as Real * h;
                let poly = pts[lo..hi].iter().map(|&(q, n)| q - n * below).collect();
                let rank = ranks[r].saturating_sub(j as u32);
                out.push((poly, r, rank));
            }
        }
    }
    out
}

/// `intervals` as disjoint intervals, in order.
fn merged(mut intervals: Vec<(Real, Real)>) -> Vec<(Real, Real)> {
    intervals.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(Real, Real)> = Vec::with_capacity(intervals.len());
    for (lo, hi) in intervals {
        match out.last_mut() {
            Some(last) if lo <= last.1 => last.1 = last.1.max(hi),
            _ => out.push((lo, hi)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(a: [Real; 3], b: [Real; 3]) -> Vec<Vec3> {
        vec![Vec3::from(a), Vec3::from(b)]
    }

    fn settings(axis: ToolAxis) -> SequenceSettings {
        SequenceSettings::new(0.4, 0.35, 0.4, axis)
    }

    #[test]
    fn ranks_order_the_starts_and_support_still_comes_first() {
        let head = Head::default();
        let set = settings(ToolAxis::Vertical);
        // Three roads on the bed, 30 mm apart: nothing orders them but
        // the ranks.
        let roads: Vec<Vec<Vec3>> = (0..3)
            .map(|k| {
                let y = 30.0 * k as Real;
                line([0.0, y, 0.35], [10.0, y, 0.35])
            })
            .collect();
        let order = |ranks: Option<&[u32]>| -> Vec<usize> {
            sequence_ranked(&roads, ranks, &head, &set)
                .unwrap()
                .pieces
                .iter()
                .map(|p| p.road)
                .collect()
        };
        assert_eq!(order(Some(&[2, 0, 1])), vec![1, 2, 0]);
        assert_eq!(order(Some(&[0, 1, 2])), vec![0, 1, 2]);
        // A road resting on another waits for it whatever its rank.
        let stacked = vec![
            line([0.0, 0.0, 0.7], [10.0, 0.0, 0.7]),
            line([0.0, 0.0, 0.35], [10.0, 0.0, 0.35]),
        ];
        let s = sequence_ranked(&stacked, Some(&[0, 1]), &head, &set).unwrap();
        let first: Vec<usize> = s.pieces.iter().map(|p| p.road).collect();
        assert_eq!(first, vec![1, 0], "{:?}", s.refused);
        assert!(matches!(
            sequence_ranked(&stacked, Some(&[0]), &head, &set),
            Err(SequenceError::Ranks { ranks: 1, roads: 2 })
        ));
    }

    #[test]
    fn planar_layers_come_out_layer_by_layer_each_road_whole() {
        // Two layers of three roads, given top layer first.
        let mut roads = Vec::new();
        for k in 0..3 {
            roads.push(line(
                [0.0, 0.4 * k as Real, 0.7],
                [10.0, 0.4 * k as Real, 0.7],
            ));
        }
        for k in 0..3 {
            roads.push(line(
                [0.0, 0.4 * k as Real, 0.35],
                [10.0, 0.4 * k as Real, 0.35],
            ));
        }
        let s = sequence(&roads, &Head::default(), &settings(ToolAxis::Vertical)).unwrap();
        assert_eq!(
            s.pieces.len(),
            6,
            "{:?}",
            s.pieces.iter().map(|p| p.road).collect::<Vec<_>>()
        );
        assert!(s.refused.is_empty());
        let order: Vec<usize> = s.pieces.iter().map(|p| p.road).collect();
        assert!(order[..3].iter().all(|&r| r >= 3), "{order:?}");
        assert!((s.printed_length - 60.0).abs() < 1e-9);
        for p in &s.pieces {
            assert!(
                p.heights.iter().all(|&h| (h - 0.35).abs() < 1e-9),
                "{:?}",
                p.heights
            );
        }
    }

    /// A road over a hole in the layer below: the middle layer has no
    /// road from x = 4 to 6, so the top road's middle is 0.7 mm over the
    /// bottom road, out of a bead's reach (0.4 + 0.1 mm). Without filler
    /// it is refused there; with it, a bead of filler is laid in the hole
    /// (after the bottom road, before the top one) and the top road is
    /// printed whole. Without ranks (roads not in layers) there is no
    /// filler.
    #[test]
    fn a_hole_in_the_layer_below_is_filled_and_the_road_above_printed_whole() {
        let roads = vec![
            line([0.0, 0.0, 0.35], [10.0, 0.0, 0.35]),
            line([0.0, 0.0, 0.7], [4.0, 0.0, 0.7]),
            line([6.0, 0.0, 0.7], [10.0, 0.0, 0.7]),
            line([0.0, 0.0, 1.05], [10.0, 0.0, 1.05]),
        ];
        let ranks = [0, 1, 1, 2];
        let head = Head::default();
        let mut set = settings(ToolAxis::Vertical);
        set.fill_layers = 0;
        let bare = sequence_ranked(&roads, Some(&ranks), &head, &set).unwrap();
        assert!(bare.refused_length > 1.0, "{:?}", bare.refused);
        assert!(bare.refused.iter().all(|r| r.road == 3));
        assert_eq!((bare.fills, bare.filler_length), (0, 0.0));
        set.fill_layers = DEFAULT_FILL_LAYERS;
        // Without ranks, roads are not in layers: no filler either.
        let unranked = sequence(&roads, &head, &set).unwrap();
        assert_eq!(unranked.refused_length, bare.refused_length);
        assert_eq!(unranked.fills, 0);

        let s = sequence_ranked(&roads, Some(&ranks), &head, &set).unwrap();
        assert_eq!(s.refused, vec![]);
        assert_eq!(s.unjoined_length, 0.0);
        assert!(
            (s.printed_length - 28.0).abs() < 1e-9,
            "{}",
            s.printed_length
        );
        assert_eq!(s.fills, 1);
        let fill: Vec<(usize, &Piece)> = s
            .pieces
            .iter()
            .enumerate()
            .filter(|(_, p)| p.filler)
            .collect();
        assert_eq!(fill.len(), 1, "{:?}", s.pieces);
        let (at, f) = fill[0];
        assert_eq!(f.road, 3, "filler is laid under the road it holds up");
        // At the middle layer's height, under where the top road has
        // nothing under it (more than 3w/4 = 0.3 mm past the ends beside
        // the hole: from 4.4 to 5.6, its points w/4 apart), lapping w/2
        // onto the ends.
        let xs: Vec<Real> = f.points.iter().map(|q| q.x).collect();
        let (x0, x1) = (xs[0].min(xs[xs.len() - 1]), xs[0].max(xs[xs.len() - 1]));
        assert!((x0 - 4.2).abs() < 1e-9 && (x1 - 5.8).abs() < 1e-9, "{xs:?}");
        assert!(f.points.iter().all(|q| (q.z - 0.7).abs() < 1e-9));
        assert!(
            f.heights.iter().all(|&h| (h - 0.35).abs() < 1e-9),
            "{:?}",
            f.heights
        );
        assert!((s.filler_length - (x1 - x0)).abs() < 1e-9);
        // The top road's piece over the hole comes after the filler.
        let over = s
            .pieces
            .iter()
            .position(|p| {
                p.road == 3 && !p.filler && p.points.iter().any(|q| (q.x - 5.0).abs() < 0.3)
            })
            .unwrap();
        assert!(at < over, "{:?}", s.pieces);
    }

    /// A road ending in two points 2 µm apart (as roads lifted onto curved
    /// layers can): a move between them would read back from the G-code as
    /// any bead; they are one sample.
    #[test]
    fn road_points_nearer_than_the_gcode_resolution_are_one_sample() {
        let roads = vec![vec![
            Vec3::new(0.0, 0.0, 0.35),
            Vec3::new(1.0, 0.0, 0.35),
            Vec3::new(1.002, 0.0, 0.35),
        ]];
        let s = sequence(&roads, &Head::default(), &settings(ToolAxis::Vertical)).unwrap();
        let pts: Vec<Vec3> = s.pieces.iter().flat_map(|p| p.points.clone()).collect();
        assert!(
            pts.windows(2).all(|w| (w[1] - w[0]).length() >= SAME_POINT),
            "{pts:?}"
        );
        assert!(
            (s.printed_length - 1.0).abs() < 1e-9,
            "{}",
            s.printed_length
        );
    }

    #[test]
    fn a_road_over_nothing_is_refused() {
        let roads = vec![
            line([0.0, 0.0, 0.35], [5.0, 0.0, 0.35]),
            line([20.0, 0.0, 3.0], [25.0, 0.0, 3.0]),
        ];
        let s = sequence(&roads, &Head::default(), &settings(ToolAxis::Vertical)).unwrap();
        assert_eq!(s.pieces.len(), 1);
        assert!((s.refused_length - 5.0).abs() < 1e-9, "{:?}", s.refused);
        assert_eq!(s.refused[0].road, 1);
        assert_eq!((s.unjoined_length, s.unjoined_gaps), (0.0, 0));
    }

    /// A road crossing two below it over their groove, between their
    /// samples (0.32 mm from the nearest, more than the 0.3 mm the tip
    /// reaches): the roads below as laid, segments and all, hold it up, and
    /// it is printed whole. Road in = printed + refused + unjoined.
    #[test]
    fn a_road_over_the_groove_between_samples_is_supported() {
        let roads = vec![
            line([0.0, -0.2, 0.35], [10.0, -0.2, 0.35]),
            line([0.0, 0.2, 0.35], [10.0, 0.2, 0.35]),
            line([0.25, -0.35, 0.7], [0.25, 0.35, 0.7]),
        ];
        let s = sequence(&roads, &Head::default(), &settings(ToolAxis::Vertical)).unwrap();
        assert!(s.refused.is_empty(), "{:?}", s.refused);
        assert_eq!(s.pieces.len(), 3);
        assert_eq!(s.pieces[2].road, 2);
        assert!((s.pieces[2].heights[1] - 0.35).abs() < 1e-9);
        let sum = s.printed_length + s.refused_length + s.unjoined_length;
        assert!((sum - s.length).abs() < 1e-9, "{s:?}");
    }

    /// Rank 0: a road on the bed and, beside it, a short one floating with
    /// nothing under it whose head reaches the road above; rank 1: a road
    /// on the first. Without filler (which would hold the floating road
    /// up from the bed), the floating road is refused before rank 1
    /// starts, so it does not cut the road above into pieces around it.
    #[test]
    fn what_never_can_start_is_refused_before_the_rank_above_is_cut_around_it() {
        let roads = vec![
            line([0.0, 0.0, 0.35], [10.0, 0.0, 0.35]),
            line([4.0, 0.8, 0.55], [6.0, 0.8, 0.55]),
            line([0.0, 0.0, 0.7], [10.0, 0.0, 0.7]),
        ];
        let mut set = settings(ToolAxis::Vertical);
        set.fill_layers = 0;
        let s = sequence_ranked(&roads, Some(&[0, 0, 1]), &Head::default(), &set).unwrap();
        let order: Vec<usize> = s.pieces.iter().map(|p| p.road).collect();
        assert_eq!(order, [0, 2], "{:?}", s.refused);
        assert_eq!(s.refused.len(), 1, "{:?}", s.refused);
        assert_eq!(
            (s.refused[0].road, s.refused[0].why),
            (1, Refusal::Unsupported)
        );
        assert!((s.pieces[1].length() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_descending_road_is_printed_uphill() {
        // One ramp on the bed's first layer, given top first.
        let roads = vec![line([0.0, 0.0, 0.9], [10.0, 0.0, 0.35])];
        let s = sequence(&roads, &Head::default(), &settings(ToolAxis::Vertical)).unwrap();
        let p = &s.pieces[0];
        assert!(p.points[0].z < p.points.last().unwrap().z, "{:?}", p.points);
    }

    /// A road climbing a 10° slope and turning back on it (a U-turn of
    /// radius 2 mm, sampled every 0.1 mm): the wanted heading swings 180°
    /// through the vertical at the turn's apex. The steadied headings turn
    /// at most the limit per sample, the tilt never exceeds the wanted one,
    /// and the axis stays within the wanted tilt of the wanted axis.
    #[test]
    fn headings_turn_at_most_the_limit_through_a_u_turn_on_a_slope() {
        let slope = 10f64.to_radians().tan();
        let road: Vec<Vec3> = (0..=200)
            .map(|i| {
                let s = i as Real * 0.1 - 10.0;
                let (x, y) = if s < 0.0 {
                    (s, -2.0)
                } else if s < 2.0 * std::f64::consts::PI {
                    let a = s / 2.0 - 0.5 * std::f64::consts::PI;
                    (2.0 * a.cos(), 2.0 * a.sin())
                } else {
                    (-(s - 2.0 * std::f64::consts::PI), 2.0)
                };
                Vec3::new(x, y, 5.0 + slope * x)
            })
            .collect();
        let wanted: Vec<Vec3> = road
            .windows(2)
            .map(|w| normal_axis((w[1] - w[0]).normalize(), 60f64.to_radians()))
            .collect();
        let mut axes = wanted.clone();
        steady_headings(&mut axes);
        let tilt = |n: Vec3| n.z.clamp(-1.0, 1.0).acos();
        let mut prev: Option<Real> = None;
        let mut swing: Real = 0.0;
        for (w, a) in wanted.iter().zip(&axes) {
            assert!(tilt(*a) <= tilt(*w) + 1e-12, "{a} against {w}");
            assert!(a.angle_between(*w) <= tilt(*w) + 1e-9, "{a} against {w}");
            if tilt(*a) > 1e-6 {
                // The heading as a line, through the signed tilt.
                let psi = a.y.atan2(a.x).rem_euclid(std::f64::consts::PI);
                if let Some(p) = prev {
                    let d = (psi - p + 0.5 * std::f64::consts::PI).rem_euclid(std::f64::consts::PI)
                        - 0.5 * std::f64::consts::PI;
                    assert!(d.abs().to_degrees() <= MAX_HEADING_STEP_DEG + 1e-9, "{d}");
                }
                prev = Some(psi);
            }
        }
        for w in wanted.windows(2) {
            let h = |n: Vec3| n.y.atan2(n.x);
            swing = swing.max((h(w[1]) - h(w[0])).abs().to_degrees());
        }
        assert!(swing > 10.0, "the wanted heading swings: {swing}°");
        // On the straight legs the axis is the wanted one.
        assert!(axes[20].angle_between(wanted[20]) < 1e-9);
        assert!(axes[190].angle_between(wanted[190]) < 1e-9);
    }

    #[test]
    fn tilted_axes_are_normal_to_the_road() {
        let t = Vec3::new(1.0, 0.0, 1.0).normalize();
        let n = normal_axis(t, 60f64.to_radians());
        assert!(n.dot(t).abs() < 1e-12);
        assert!((n.z - 45f64.to_radians().cos()).abs() < 1e-12);
        let n = normal_axis(t, 30f64.to_radians());
        assert!((n.z - 30f64.to_radians().cos()).abs() < 1e-12);
        assert!(n.x < 0.0, "leans against the climb: {n}");
    }
}
