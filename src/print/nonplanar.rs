//! G-code for volumetric plans: non-planar roads on a 3-axis printer, and
//! the same with a tool axis per point on a 5-axis machine (the printer
//! profile's `[kinematics]`), plus a neutral per-point toolpath
//! (`x y z i j k width height`) that robot toolchains read.
//!
//! The plan is placed as the planar emitter places it (centred on the bed,
//! its lowest point a thinnest bead above it, a full one on 5-axis), ordered by [`sequence`](crate::print::sequence) (supported
//! and collision-free pieces, the rest refused and reported), and written:
//!
//! * **Roads**: one `G1` per half-gap between samples, so that every
//!   sample's bead height holds on both sides of it: `E` is the bead's
//!   cross-section (a rectangle of the bead height with semicircular
//!   sides, as in the planar emitter) times the length, over the
//!   filament's section. The feed is the profile's printing feed, lowered
//!   so that the thickest bead stays within `max_volumetric_flow`.
//!   Coordinates are written to 0.1 µm (the order's samples are at least
//!   [`SAME_POINT`](crate::print::sequence::SAME_POINT) apart), so each
//!   bead reads back from its `E` as written, within a few per cent. Filler
//!   pieces are marked `;vdpg:piece K filler under road R`.
//! * **Travels** (3-axis): retract, lift straight up to clear everything
//!   printed near the way (the highest top within the cone's reach of the
//!   travel's rectangle, or the highest top anywhere less the cone's
//!   height, whichever is higher, plus the Z-hop), move across, go
//!   straight down to the next piece and unretract. Straight up from a
//!   piece's end and straight down onto a piece's start meet nothing the
//!   order allowed (see [`sequence`](crate::print::sequence)).
//! * **5-axis**: every point's pose from [`Kinematics::inverse`]
//!   (continuous with the previous one); `G1 X Y Z A|B C E F` in machine
//!   coordinates. A travel that tilts the tool by at most
//!   [`LOCAL_TRAVEL_TURN_DEG`] lifts along the tool axis just clear of what
//!   is printed near the way (of everything printed so far when it turns
//!   more than that; plus what the head's tilt and the tilt's change about
//!   the pivot take), moves over, and comes down along the next axis, the
//!   rotary axes changing on the move over; one that tilts more lifts to
//!   `safe_z` (machine Z above the part's bounding sphere about the
//!   pivot), turns there, and comes down along the next tool axis.
//!
//! The time estimate is acceleration-free (the tip's path length over its
//! feed; the rotary axes are taken as no slower), a lower bound like the
//! planar one.

use crate::print::check::Move;
use crate::print::kinematics::{rotary_jump, Kinematics, KinematicsError, Pose, NEAR_SINGULAR_DEG};
use crate::print::printer::PrinterProfile;
use crate::print::sequence::{
    sequence_ranked, Piece, Refused, Sequence, SequenceError, SequenceSettings, ToolAxis,
};
use crate::{DepositionPath, Real, Vec3};
use std::fmt::Write as _;
use thiserror::Error;

/// Default largest tilt of the tool from +Z on a 5-axis machine (degrees).
pub const DEFAULT_MAX_TILT: Real = 45.0;

/// Inputs of [`emit`] besides the paths.
#[derive(Debug, Clone, PartialEq)]
pub struct NonPlanarOptions<'a> {
    /// The printer (with `[kinematics]` for 5-axis output).
    pub printer: &'a PrinterProfile,
    /// Bead width (mm): the plan's `d_sep`.
    pub road_width: Real,
    /// Nominal bead height (mm): the plan's layer pitch.
    pub layer_height: Real,
    /// Largest tilt of the tool from +Z (degrees; 5-axis only).
    pub max_tilt: Real,
    /// Sample spacing along roads (mm).
    pub step: Real,
    /// A rank per path, the layer of a curved-layer plan: the order prints
    /// the lowest rank first where the precedence graph allows
    /// ([`crate::print::sequence::sequence_ranked`]).
    pub ranks: Option<&'a [u32]>,
    /// How many beads of filler the order may stack under a hole in the
    /// layer below a road ([`SequenceSettings::fill_layers`]; 0: none,
    /// such roads are refused).
    pub fill_layers: usize,
}

impl<'a> NonPlanarOptions<'a> {
    /// Beads `road_width × layer_height` on `printer`, tilting at most
    /// [`DEFAULT_MAX_TILT`], samples every 0.5 mm.
    pub fn new(printer: &'a PrinterProfile, road_width: Real, layer_height: Real) -> Self {
        Self {
            printer,
            road_width,
            layer_height,
            max_tilt: DEFAULT_MAX_TILT,
            step: crate::print::sequence::DEFAULT_STEP,
            ranks: None,
            fill_layers: crate::print::sequence::DEFAULT_FILL_LAYERS,
        }
    }
}

/// Why [`emit`] wrote nothing.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NonPlanarError {
    /// The road does not suit the printer.
    #[error(transparent)]
    Road(#[from] crate::print::printer::RoadError),
    /// The order could not be made.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// A pose the machine cannot reach.
    #[error("piece {piece} point {point}: {source}")]
    Kinematics {
        /// Piece index in print order.
        piece: usize,
        /// Point index in the piece.
        point: usize,
        /// What the kinematics said.
        #[source]
        source: KinematicsError,
    },
    /// The part does not fit the printer.
    #[error(
        "the part needs {needed:.1} mm along {axis} but printer {printer} has {available:.1} mm"
    )]
    OutsideBuildVolume {
        /// The printer's name.
        printer: String,
        /// X, Y or Z.
        axis: char,
        /// What the part needs (mm).
        needed: Real,
        /// What the printer has (mm).
        available: Real,
    },
    /// Nothing could be printed.
    #[error("no road of the plan can be printed on this machine ({refused:.1} mm refused: nothing under it)")]
    Nothing {
        /// Road length refused (mm).
        refused: Real,
    },
}

/// The figures of a non-planar print.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NonPlanarReport {
    /// `"3-axis"` or `"5-axis A/C"`, `"5-axis B/C"`.
    pub machine: String,
    /// Roads of the plan.
    pub roads: usize,
    /// Pieces printed (road starts).
    pub pieces: usize,
    /// Plan road length (mm).
    pub length: Real,
    /// Road printed (mm).
    pub printed_length: Real,
    /// Road refused (mm).
    pub refused_length: Real,
    /// Road not laid between printed samples (mm;
    /// [`Sequence::unjoined_length`]): beside refused stretches, and in
    /// gaps between pieces of one road that could not be joined.
    pub unjoined_length: Real,
    /// Those gaps.
    pub unjoined_gaps: usize,
    /// Filler printed under holes in the layer below a road (mm; not in
    /// `printed_length`, see [`crate::print::sequence`]).
    pub filler_length: Real,
    /// Filler planned but refused (mm).
    pub filler_refused_length: Real,
    /// Filler stretches planned.
    pub fills: usize,
    /// The refused stretches (road, place, length, why), at most 100.
    pub refused: Vec<Refused>,
    /// Refused stretches in all.
    pub refused_stretches: usize,
    /// Road starts per metre printed.
    pub starts_per_metre: Real,
    /// Travel length (mm).
    pub travel_length: Real,
    /// Filament (mm).
    pub filament: Real,
    /// Acceleration-free time estimate (s).
    pub print_time: Real,
    /// Largest tool tilt from +Z (degrees).
    pub max_tilt: Real,
    /// Largest rotary change between two consecutive poses of a road
    /// (degrees; 5-axis).
    pub max_rotary_step: Real,
    /// Samples set to +Z to break a cycle of tilted heads.
    pub untilted: usize,
    /// The height band the head's body allows (mm).
    pub band: Real,
    /// Thinnest and thickest bead written (mm).
    pub bead_heights: [Real; 2],
    /// Placement: machine (part) = plan + offset (mm).
    pub offset: [Real; 3],
}

/// What [`emit`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct NonPlanarEmitted {
    /// The G-code.
    pub gcode: String,
    /// The neutral per-point toolpath (`x y z i j k width height`).
    pub toolpath: String,
    /// The figures.
    pub report: NonPlanarReport,
    /// Roads and travels in part coordinates, in order (what the G-code
    /// does), for the checker.
    pub moves: Vec<Move>,
}

/// The bead's cross-section (mm²) for width `w` and height `h`: a
/// rectangle with semicircular sides (the planar emitter's model).
pub fn bead_area(w: Real, h: Real) -> Real {
    h * (w - h * (1.0 - std::f64::consts::FRAC_PI_4))
}

/// The bead height of cross-section `area` at width `w` (the inverse of
/// [`bead_area`]; `None` when no height gives it).
pub fn bead_height(w: Real, area: Real) -> Option<Real> {
    let k = 1.0 - std::f64::consts::FRAC_PI_4;
    // k h² − w h + area = 0, the smaller root.
    let disc = w * w - 4.0 * k * area;
    (disc >= 0.0 && area >= 0.0).then(|| (w - disc.sqrt()) / (2.0 * k))
}

/// Orders, places and writes `paths` (see the module docs). Never panics.
pub fn emit(
    paths: &[DepositionPath],
    opts: &NonPlanarOptions<'_>,
) -> Result<NonPlanarEmitted, NonPlanarError> {
    let p = opts.printer;
    let m = &p.machine;
    let (w, h) = (opts.road_width, opts.layer_height);
    p.check_road(w, h)?;
    let kin = p.kinematics;
    let axis = match kin {
        None => ToolAxis::Vertical,
        Some(_) => ToolAxis::Normal {
            max_tilt: opts.max_tilt,
        },
    };
    // Placement: centred on the bed, the lowest point a thinnest bead
    // above it, so the most low roads reach the bed.
    let (mut lo, mut hi) = (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY));
    for q in paths.iter().flatten() {
        if q.is_finite() {
            lo = lo.min(*q);
            hi = hi.max(*q);
        }
    }
    if lo.x > hi.x {
        return Err(NonPlanarError::Nothing { refused: 0.0 });
    }
    let centre = (lo + hi) * 0.5;
    let (cx, cy) = match kin {
        Some(Kinematics::TableTableAc { pivot, .. }) => (pivot[0], pivot[1]),
        _ => (m.bed_x / 2.0, m.bed_y / 2.0),
    };
    let mut settings = SequenceSettings::new(w, h, m.nozzle_diameter, axis);
    settings.step = opts.step;
    settings.fill_layers = opts.fill_layers;
    // The lowest point a thinnest bead up, on either machine: a tilted
    // tool's flat dips `r_tip·sin τ` below the tip, and the order tilts the
    // axes back near the bed until the head clears it.
    let offset = Vec3::new(cx - centre.x, cy - centre.y, settings.min_height - lo.z);
    for (axis, needed, available) in [
        ('X', hi.x - lo.x + w, m.bed_x),
        ('Y', hi.y - lo.y + w, m.bed_y),
        ('Z', hi.z - lo.z + h + p.retraction.z_hop, m.max_z),
    ] {
        if needed > available {
            return Err(NonPlanarError::OutsideBuildVolume {
                printer: p.name.clone(),
                axis,
                needed,
                available,
            });
        }
    }
    let placed: Vec<Vec<Vec3>> = paths
        .iter()
        .map(|r| r.iter().map(|&q| q + offset).collect())
        .collect();
    let seq = sequence_ranked(&placed, opts.ranks, &p.head, &settings)?;
    if seq.pieces.is_empty() {
        return Err(NonPlanarError::Nothing {
            refused: seq.refused_length,
        });
    }
    let mut writer = Writer::new(opts, &seq);
    writer.write(&seq)?;
    Ok(writer.finish(&seq, offset))
}

/// The largest change of tilt (degrees) a 5-axis travel makes low, near
/// the part: within it, and turning no more than it, the head lifts to
/// clear what is printed near the way, as a 3-axis one does; turning more,
/// to clear everything printed so far; tilting more, to safe height.
pub const LOCAL_TRAVEL_TURN_DEG: Real = 3.0;

/// The running state of the writer.
struct Writer<'a, 'b> {
    o: &'b NonPlanarOptions<'a>,
    out: String,
    toolpath: String,
    moves: Vec<Move>,
    e: Real,
    retracted: bool,
    pos: Option<(Vec3, Vec3)>,
    pose: Option<Pose>,
    time: Real,
    filament: Real,
    travel: Real,
    max_step: Real,
    heights: [Real; 2],
    print_feed: Real,
    tops: Tops,
    safe_z: Real,
    /// The farthest tip from the table's pivot (mm; 0 for a head-head
    /// machine, whose part does not move).
    part_radius: Real,
}

/// The highest printed top per 1 mm column, for the travels' lift.
struct Tops {
    origin: [Real; 2],
    dims: [usize; 2],
    top: Vec<Real>,
    max: Real,
}

impl Tops {
    fn new(seq: &Sequence, margin: Real) -> Self {
        let (mut lo, mut hi) = ([Real::INFINITY; 2], [Real::NEG_INFINITY; 2]);
        for q in seq.pieces.iter().flat_map(|p| &p.points) {
            lo = [lo[0].min(q.x), lo[1].min(q.y)];
            hi = [hi[0].max(q.x), hi[1].max(q.y)];
        }
        let origin = [lo[0] - margin, lo[1] - margin];
        let dims = [
            ((hi[0] - lo[0] + 2.0 * margin).ceil() as usize + 1).min(1 << 12),
            ((hi[1] - lo[1] + 2.0 * margin).ceil() as usize + 1).min(1 << 12),
        ];
        Self {
            origin,
            dims,
            top: vec![Real::NEG_INFINITY; dims[0] * dims[1]],
            max: Real::NEG_INFINITY,
        }
    }
    fn index(&self, x: Real, y: Real) -> [usize; 2] {
        let c = |v: Real, o: Real, n: usize| ((v - o).floor().max(0.0) as usize).min(n - 1);
        [
            c(x, self.origin[0], self.dims[0]),
            c(y, self.origin[1], self.dims[1]),
        ]
    }
    fn insert(&mut self, q: Vec3) {
        let [i, j] = self.index(q.x, q.y);
        let t = &mut self.top[j * self.dims[0] + i];
        *t = t.max(q.z);
        self.max = self.max.max(q.z);
    }
    /// The highest top in the rectangle around `a` and `b` grown by `r`.
    fn highest(&self, a: Vec3, b: Vec3, r: Real) -> Real {
        let [i0, j0] = self.index(a.x.min(b.x) - r, a.y.min(b.y) - r);
        let [i1, j1] = self.index(a.x.max(b.x) + r, a.y.max(b.y) + r);
        let mut best = Real::NEG_INFINITY;
        for j in j0..=j1 {
            for i in i0..=i1 {
                best = best.max(self.top[j * self.dims[0] + i]);
            }
        }
        best
    }
}

fn fmt_e(e: Real) -> String {
    format!("{e:.5}")
}

impl<'a, 'b> Writer<'a, 'b> {
    fn new(o: &'b NonPlanarOptions<'a>, seq: &Sequence) -> Self {
        let p = o.printer;
        let hmax = seq
            .pieces
            .iter()
            .flat_map(|q| q.heights.iter().copied())
            .fold(o.layer_height, Real::max);
        let flow_feed = p.speed.max_volumetric_flow / bead_area(o.road_width, hmax);
        let print_feed = p.speed.print.min(flow_feed);
        let reach = p.head.cone_top_radius() + o.road_width;
        // 5-axis: machine Z above the part's bounding sphere about the
        // pivot, with the head's tip clear by the Z-hop.
        let part_radius = match p.kinematics {
            Some(Kinematics::TableTableAc { pivot, .. }) => {
                let c = Vec3::from(pivot);
                seq.pieces
                    .iter()
                    .flat_map(|q| &q.points)
                    .map(|q| (*q - c).length())
                    .fold(0.0, Real::max)
            }
            _ => 0.0,
        };
        let safe_z = match p.kinematics {
            Some(Kinematics::TableTableAc { pivot, .. }) => {
                pivot[2] + part_radius + p.retraction.z_hop.max(1.0)
            }
            _ => 0.0,
        };
        Self {
            o,
            out: String::new(),
            toolpath: String::new(),
            moves: Vec::new(),
            e: 0.0,
            retracted: false,
            pos: None,
            pose: None,
            time: 0.0,
            filament: 0.0,
            travel: 0.0,
            max_step: 0.0,
            heights: [Real::INFINITY, 0.0],
            print_feed,
            tops: Tops::new(seq, reach + 1.0),
            safe_z,
            part_radius,
        }
    }

    fn e_word(&mut self, de: Real) -> String {
        if self.o.printer.extrusion.absolute_e {
            self.e += de;
            fmt_e(self.e)
        } else {
            fmt_e(de)
        }
    }

    fn retract(&mut self) {
        let r = &self.o.printer.retraction;
        if self.retracted || r.length <= 0.0 || self.pos.is_none() {
            return;
        }
        let e = self.e_word(-r.length);
        let _ = writeln!(self.out, "G1 E{e} F{:.0} ; retract", r.speed * 60.0);
        self.time += r.length / r.speed;
        self.retracted = true;
    }

    fn unretract(&mut self) {
        let r = &self.o.printer.retraction;
        if !self.retracted {
            return;
        }
        let e = self.e_word(r.length);
        let _ = writeln!(self.out, "G1 E{e} F{:.0} ; unretract", r.speed * 60.0);
        self.time += r.length / r.speed;
        self.retracted = false;
    }

    /// A move of the tip to `q` with axis `n` (part coordinates), with
    /// `e` extruded, at `feed` (mm/s).
    fn go(
        &mut self,
        g: u8,
        q: Vec3,
        n: Vec3,
        de: Option<Real>,
        feed: Real,
        (piece, point): (usize, usize),
    ) -> Result<(), NonPlanarError> {
        let len = self.pos.map_or(0.0, |(a, _)| (q - a).length());
        let f = feed * 60.0;
        match self.o.printer.kinematics {
            None => {
                let _ = write!(self.out, "G{g} X{:.4} Y{:.4} Z{:.4}", q.x, q.y, q.z);
            }
            Some(k) => {
                let pose = k.inverse(q, n, self.pose.as_ref()).map_err(|source| {
                    NonPlanarError::Kinematics {
                        piece,
                        point,
                        source,
                    }
                })?;
                if let (Some(prev), true) = (self.pose.as_ref(), de.is_some()) {
                    self.max_step = self
                        .max_step
                        .max(crate::print::kinematics::rotary_jump(prev, &pose));
                }
                let [a, c] = k.rotary_names();
                let _ = write!(
                    self.out,
                    "G{g} X{:.4} Y{:.4} Z{:.4} {a}{:.4} {c}{:.4}",
                    pose.x, pose.y, pose.z, pose.tilt, pose.turn
                );
                self.pose = Some(pose);
            }
        }
        if let Some(de) = de {
            let e = self.e_word(de);
            let _ = write!(self.out, " E{e}");
            self.filament += de;
        }
        let _ = writeln!(self.out, " F{f:.0}");
        self.time += len / feed;
        self.pos = Some((q, n));
        Ok(())
    }

    fn header(&mut self, seq: &Sequence) {
        let p = self.o.printer;
        let t = &p.temperature;
        let machine = machine_name(p.kinematics);
        let _ = writeln!(
            self.out,
            "; generated by vdpg {} (non-planar, {machine})",
            env!("CARGO_PKG_VERSION")
        );
        let _ = writeln!(self.out, "; printer: {}", p.name);
        let _ = writeln!(
            self.out,
            "; road width {:.4} mm, nominal bead height {:.4} mm, {} pieces of {} roads",
            self.o.road_width,
            self.o.layer_height,
            seq.pieces.len(),
            seq.roads
        );
        let _ = writeln!(
            self.out,
            "; road printed {:.1} mm of {:.1} mm; refused {:.1} mm; not laid {:.1} mm ({} unjoined gaps)",
            seq.printed_length,
            seq.length,
            seq.refused_length,
            seq.unjoined_length,
            seq.unjoined_gaps
        );
        if t.bed > 0 {
            let _ = writeln!(self.out, "M140 S{} ; bed", t.bed);
        }
        let _ = writeln!(self.out, "M104 S{} ; nozzle", t.nozzle);
        if t.bed > 0 {
            let _ = writeln!(self.out, "M190 S{} ; wait for the bed", t.bed);
        }
        let _ = writeln!(self.out, "M109 S{} ; wait for the nozzle", t.nozzle);
        let start = p
            .fill(&p.gcode.start)
            .unwrap_or_else(|_| p.gcode.start.clone());
        self.out.push_str(start.trim_matches('\n'));
        self.out.push('\n');
        self.out.push_str("G21 ; millimetres\nG90 ; absolute XYZ\n");
        self.out.push_str(if p.extrusion.absolute_e {
            "M82 ; absolute E\n"
        } else {
            "M83 ; relative E\n"
        });
        self.out.push_str("G92 E0\n");
        if t.fan_percent > 0 {
            let _ = writeln!(
                self.out,
                "M106 S{:.0}",
                255.0 * t.fan_percent as Real / 100.0
            );
        }
        let _ = writeln!(
            self.toolpath,
            "# vdpg toolpath 1: x y z i j k width height (mm; i j k the unit tool axis from the tip into the nozzle), part coordinates as placed on the bed"
        );
        let _ = writeln!(self.toolpath, "# printer: {}; {machine}", p.name);
    }

    /// The tool axis halfway from the last pose (axis `na`) to tip `b`
    /// with axis `nb`: on a 5-axis machine the one at the rotary axes'
    /// mean, where the machine's joint interpolation passes anyway (the
    /// mean of two axes tilted a little either way of vertical has a
    /// heading that is rounding noise, which the turn axis would swing
    /// to); on 3 axes, or without a pose for `b`, the normalised sum.
    fn mid_axis(&self, b: Vec3, na: Vec3, nb: Vec3) -> Vec3 {
        let sum = (na + nb).try_normalize().unwrap_or(na);
        let (Some(kin), Some(pa)) = (self.o.printer.kinematics, self.pose) else {
            return sum;
        };
        match kin.inverse(b, nb, Some(&pa)) {
            Ok(pb) => {
                let mean = Pose {
                    tilt: 0.5 * (pa.tilt + pb.tilt),
                    turn: 0.5 * (pa.turn + pb.turn),
                    ..pa
                };
                kin.forward(&mean).1
            }
            Err(_) => sum,
        }
    }

    /// The road of piece `k` from its start `start` (axis `n0`), the tip
    /// there: half-gaps, each with its sample's bead height.
    fn write_piece(
        &mut self,
        k: usize,
        piece: &Piece,
        start: Vec3,
        n0: Vec3,
    ) -> Result<(), NonPlanarError> {
        let p = self.o.printer;
        let w = self.o.road_width;
        let fil_area = std::f64::consts::FRAC_PI_4 * p.machine.filament_diameter.powi(2);
        // The road: half-gaps, each with its sample's bead height.
        // Filler is its own kind of road: slicers' previews colour by it.
        let kind = if piece.filler {
            "filler under road"
        } else {
            "road"
        };
        let _ = writeln!(self.out, ";vdpg:piece {k} {kind} {}", piece.road);
        let _ = writeln!(self.toolpath, "# piece {k} {kind} {}", piece.road);
        let mut road = Move {
            points: vec![start],
            axes: vec![n0],
            heights: Vec::new(),
            extruding: true,
        };
        let line = |t: &mut String, q: Vec3, n: Vec3, h: Real| {
            let _ = writeln!(
                t,
                "{:.4} {:.4} {:.4} {:.6} {:.6} {:.6} {:.4} {:.4}",
                q.x, q.y, q.z, n.x, n.y, n.z, w, h
            );
        };
        line(&mut self.toolpath, start, n0, piece.heights[0]);
        let feed = self.print_feed;
        // Every sample, each bead over the half-gaps the order checked it
        // on: samples are at least `SAME_POINT` apart, so no half-gap is so
        // short that rounding its ends (to 0.1 µm) changes its length, and
        // the bead read back from its `E`, by more than a few per cent.
        for i in 1..piece.points.len() {
            let j = i - 1;
            let (a, b) = (piece.points[j], piece.points[i]);
            let (na, nb) = (piece.axes[j], piece.axes[i]);
            let (ha, hb) = (piece.heights[j], piece.heights[i]);
            let mid = (a + b) * 0.5;
            let nm = self.mid_axis(b, na, nb);
            for (q, n, hh) in [(mid, nm, ha), (b, nb, hb)] {
                let from = road.points.last().copied().unwrap_or(q);
                let len = (q - from).length();
                if len < 1e-9 {
                    continue;
                }
                let de = bead_area(w, hh) * len / fil_area * p.extrusion.multiplier;
                self.go(1, q, n, Some(de), feed, (k, i))?;
                road.points.push(q);
                road.axes.push(n);
                road.heights.push(hh);
                self.heights = [self.heights[0].min(hh), self.heights[1].max(hh)];
            }
            line(&mut self.toolpath, b, nb, hb);
        }
        for &q in &road.points {
            self.tops.insert(q);
        }
        self.moves.push(road);
        Ok(())
    }

    /// A travel at safe height: up along the tool from pose `prev` to safe
    /// machine Z, over and turning there to `target`'s rotary values, down
    /// along the next axis `n0` onto `start` (piece `k`), recorded in
    /// `travel` (the turn sampled in part coordinates).
    #[allow(clippy::too_many_arguments)]
    fn travel_high(
        &mut self,
        kin: Kinematics,
        prev: Pose,
        target: Pose,
        start: Vec3,
        n0: Vec3,
        k: usize,
        travel: &mut Move,
    ) -> Result<(), NonPlanarError> {
        let p = self.o.printer;
        let (travel_f, z_f) = (p.speed.travel, p.speed.z);
        let from = self.pos.map_or(start, |(q, _)| q);
        let up_pose = Pose {
            z: self.safe_z.max(prev.z),
            ..prev
        };
        let (up, _) = kin.forward(&up_pose);
        let down_pose = Pose {
            z: up_pose.z.max(target.z),
            ..target
        };
        let (above, _) = kin.forward(&down_pose);
        let [a, c] = kin.rotary_names();
        let _ = writeln!(self.out, "G0 Z{:.3} F{:.0}", up_pose.z, z_f * 60.0);
        let _ = writeln!(
            self.out,
            "G0 X{:.3} Y{:.3} {a}{:.3} {c}{:.3} F{:.0}",
            down_pose.x,
            down_pose.y,
            down_pose.tilt,
            down_pose.turn,
            travel_f * 60.0
        );
        // The turn at safe height (the move names no Z), in part
        // coordinates.
        let turned = Pose {
            z: up_pose.z,
            ..down_pose
        };
        let (tip, ax) = kin.forward(&up_pose);
        travel.points.push(tip);
        travel.axes.push(ax);
        for (tip, ax) in joint_curve(kin, &up_pose, &turned) {
            travel.points.push(tip);
            travel.axes.push(ax);
        }
        self.time += ((up - from).length() + (start - above).length()) / z_f
            + (Vec3::new(down_pose.x, down_pose.y, 0.0) - Vec3::new(up_pose.x, up_pose.y, 0.0))
                .length()
                / travel_f;
        self.pose = Some(down_pose);
        self.pos = Some((above, n0));
        self.go(0, start, n0, None, z_f, (k, 0))?;
        travel.points.push(start);
        travel.axes.push(n0);
        Ok(())
    }

    fn write(&mut self, seq: &Sequence) -> Result<(), NonPlanarError> {
        self.header(seq);
        let p = self.o.printer;
        let travel_f = p.speed.travel;
        let z_f = p.speed.z;
        let w = self.o.road_width;
        let reach = p.head.cone_top_radius() + w;
        for (k, piece) in seq.pieces.iter().enumerate() {
            let (start, n0) = (piece.points[0], piece.axes[0]);
            // The travel.
            let mut travel = Move::default();
            if let Some((from, nf)) = self.pos {
                self.retract();
                travel.points.push(from);
                travel.axes.push(nf);
                match p.kinematics {
                    None => {
                        let lift = self
                            .tops
                            .highest(from, start, reach)
                            .max(self.tops.max - p.head.cone_height)
                            .max(from.z)
                            .max(start.z)
                            + p.retraction.z_hop.max(0.2);
                        let up = Vec3::new(from.x, from.y, lift);
                        let over = Vec3::new(start.x, start.y, lift);
                        self.go(0, up, Vec3::Z, None, z_f, (k, 0))?;
                        self.go(0, over, Vec3::Z, None, travel_f, (k, 0))?;
                        self.go(0, start, Vec3::Z, None, z_f, (k, 0))?;
                        travel.points.extend([up, over, start]);
                        travel.axes.extend([Vec3::Z; 3]);
                    }
                    Some(kin) => {
                        let prev = self.pose.expect("a pose after the first piece");
                        let lead = lead_pose(kin, piece, Some(&prev));
                        let target = kin
                            .inverse(start, n0, Some(lead.as_ref().unwrap_or(&prev)))
                            .map_err(|source| NonPlanarError::Kinematics {
                                piece: k,
                                point: 0,
                                source,
                            })?;
                        let d_tilt = (prev.tilt - target.tilt).abs();
                        if d_tilt <= LOCAL_TRAVEL_TURN_DEG {
                            // Hardly a tilt: up along the tool to clear what
                            // is printed near the way (as on 3 axes, and the
                            // head's tilt more) or, to turn more than a
                            // little, everything printed so far; over, down
                            // the next axis. The tilt's change moves the
                            // part's heights by up to r·sin Δ about the pivot.
                            let tilt = nf.z.min(n0.z).clamp(-1.0, 1.0).acos();
                            let h = &p.head;
                            let turning = rotary_jump(&prev, &target) > LOCAL_TRAVEL_TURN_DEG;
                            let near = if turning {
                                self.tops.max
                            } else {
                                self.tops.highest(from, start, reach)
                            };
                            let lift = near
                                .max(
                                    self.tops.max - h.cone_height * tilt.cos()
                                        + h.body_radius * tilt.sin(),
                                )
                                .max(from.z)
                                .max(start.z)
                                + p.retraction.z_hop.max(0.2)
                                + reach * tilt.sin()
                                + self.part_radius * d_tilt.to_radians().sin();
                            let up = from + nf * ((lift - from.z) / nf.z.max(0.1));
                            let over = start + n0 * ((lift - start.z) / n0.z.max(0.1));
                            self.go(0, up, nf, None, z_f, (k, 0))?;
                            let up_pose = self.pose.expect("a pose after a move");
                            // The solution nearest the turn the road sets in
                            // with (the inverse keeps the reference's turn
                            // for a nearly vertical axis).
                            self.pose = Some(target);
                            self.go(0, over, n0, None, travel_f, (k, 0))?;
                            let over_pose = self.pose.expect("a pose after a move");
                            self.go(0, start, n0, None, z_f, (k, 0))?;
                            // The move over along its joint-space curve.
                            travel.points.push(up);
                            travel.axes.push(nf);
                            for (tip, ax) in joint_curve(kin, &up_pose, &over_pose) {
                                travel.points.push(tip);
                                travel.axes.push(ax);
                            }
                            travel.points.push(start);
                            travel.axes.push(n0);
                        } else {
                            // Lift along the tool to safe machine Z, turn
                            // there, come down along the next axis.
                            self.travel_high(kin, prev, target, start, n0, k, &mut travel)?;
                        }
                    }
                }
                self.travel += travel
                    .points
                    .windows(2)
                    .map(|w| (w[1] - w[0]).length())
                    .sum::<Real>();
                travel.extruding = false;
                self.moves.push(travel);
                self.unretract();
            } else {
                // The first piece: straight down onto it from above.
                match p.kinematics {
                    None => {
                        let _ = writeln!(
                            self.out,
                            "G0 X{:.3} Y{:.3} Z{:.3} F{:.0}",
                            start.x,
                            start.y,
                            start.z + p.retraction.z_hop.max(0.2),
                            travel_f * 60.0
                        );
                        self.pos = Some((start + Vec3::Z * p.retraction.z_hop.max(0.2), Vec3::Z));
                    }
                    Some(kin) => {
                        let lead = lead_pose(kin, piece, None);
                        let pose = kin.inverse(start, n0, lead.as_ref()).map_err(|source| {
                            NonPlanarError::Kinematics {
                                piece: k,
                                point: 0,
                                source,
                            }
                        })?;
                        let above = Pose {
                            z: self.safe_z.max(pose.z),
                            ..pose
                        };
                        let [a, c] = kin.rotary_names();
                        let _ = writeln!(
                            self.out,
                            "G0 X{:.3} Y{:.3} Z{:.3} {a}{:.3} {c}{:.3} F{:.0}",
                            above.x,
                            above.y,
                            above.z,
                            above.tilt,
                            above.turn,
                            travel_f * 60.0
                        );
                        self.pose = Some(above);
                        self.pos = Some((kin.forward(&above).0, n0));
                    }
                }
                self.go(0, start, n0, None, z_f, (k, 0))?;
            }
            self.write_piece(k, piece, start, n0)?;
        }
        self.retract();
        let t = &p.temperature;
        self.out.push_str("M107 ; fan off\nM104 S0 ; nozzle off\n");
        if t.bed > 0 {
            self.out.push_str("M140 S0 ; bed off\n");
        }
        let end = p.fill(&p.gcode.end).unwrap_or_else(|_| p.gcode.end.clone());
        self.out.push_str(end.trim_matches('\n'));
        self.out.push('\n');
        Ok(())
    }

    fn finish(self, seq: &Sequence, offset: Vec3) -> NonPlanarEmitted {
        let printed_m = seq.printed_length / 1000.0;
        let report = NonPlanarReport {
            machine: machine_name(self.o.printer.kinematics),
            roads: seq.roads,
            pieces: seq.pieces.len(),
            length: seq.length,
            printed_length: seq.printed_length,
            refused_length: seq.refused_length,
            unjoined_length: seq.unjoined_length,
            unjoined_gaps: seq.unjoined_gaps,
            filler_length: seq.filler_length,
            filler_refused_length: seq.filler_refused_length,
            fills: seq.fills,
            refused: seq.refused.iter().take(100).cloned().collect(),
            refused_stretches: seq.refused.len(),
            starts_per_metre: if printed_m > 0.0 {
                seq.pieces.len() as Real / printed_m
            } else {
                0.0
            },
            travel_length: self.travel,
            filament: self.filament,
            print_time: self.time,
            max_tilt: seq
                .pieces
                .iter()
                .flat_map(|p| &p.axes)
                .map(|n| n.z.clamp(-1.0, 1.0).acos().to_degrees())
                .fold(0.0, Real::max),
            max_rotary_step: self.max_step,
            untilted: seq.untilted,
            band: seq.band,
            bead_heights: if self.heights[0].is_finite() {
                self.heights
            } else {
                [0.0, 0.0]
            },
            offset: offset.to_array(),
        };
        NonPlanarEmitted {
            gcode: self.out,
            toolpath: self.toolpath,
            report,
            moves: self.moves,
        }
    }
}

/// Tips and axes (part coordinates) along the joint-space line from pose
/// `a` to `b`, both ends included: 16 steps, what a controller
/// interpolating its joints passes through.
fn joint_curve(kin: Kinematics, a: &Pose, b: &Pose) -> Vec<(Vec3, Vec3)> {
    let steps = 16;
    (1..=steps)
        .map(|s| {
            let t = s as Real / steps as Real;
            kin.forward(&Pose {
                x: a.x + (b.x - a.x) * t,
                y: a.y + (b.y - a.y) * t,
                z: a.z + (b.z - a.z) * t,
                tilt: a.tilt + (b.tilt - a.tilt) * t,
                turn: a.turn + (b.turn - a.turn) * t,
            })
        })
        .collect()
}

/// The pose of the first axis of `piece` tilted beyond
/// [`NEAR_SINGULAR_DEG`] (nearest `previous`), as the reference for the
/// piece's first pose: where a piece starts nearly vertical the inverse
/// keeps the reference's turn, so the turn is made on the travel, at safe
/// height, not on the road where its heading sets in.
fn lead_pose(kin: Kinematics, piece: &Piece, previous: Option<&Pose>) -> Option<Pose> {
    let cos = NEAR_SINGULAR_DEG.to_radians().cos();
    piece
        .points
        .iter()
        .zip(&piece.axes)
        .find(|(_, n)| n.normalize_or_zero().z < cos)
        .and_then(|(&q, &n)| kin.inverse(q, n, previous).ok())
}

fn machine_name(k: Option<Kinematics>) -> String {
    match k {
        None => "3-axis".to_owned(),
        Some(k) => {
            let [a, c] = k.rotary_names();
            format!("5-axis {a}/{c}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bead_height_inverts_bead_area() {
        for h in [0.1, 0.2, 0.35, 0.4] {
            let a = bead_area(0.4, h);
            assert!((bead_height(0.4, a).unwrap() - h).abs() < 1e-12);
        }
        assert!(bead_height(0.4, 10.0).is_none());
    }
}

#[cfg(test)]
mod emitted_tests {
    use super::*;
    use crate::print::check::{check, check_moves, Bead, CheckReport, CheckSettings};

    /// Four curved layers of eight roads 0.4 apart, fanning out along +x
    /// (layer k at `0.35·(k+1)·(1 + 0.015x)`, so each rests on the one
    /// below and the top one slopes by 1.2°): printed whole, with no
    /// collision and fully supported by the independent checker.
    #[test]
    fn curved_layers_print_whole_and_the_checker_finds_no_collision() {
        let mut paths = Vec::new();
        for layer in 0..4 {
            for k in 0..8 {
                let y = 0.4 * k as Real + 0.2 * (layer % 2) as Real;
                paths.push(
                    (0..=20)
                        .map(|i| {
                            let x = i as Real;
                            Vec3::new(x, y, 0.35 * (layer + 1) as Real * (1.0 + 0.015 * x))
                        })
                        .collect::<Vec<_>>(),
                );
            }
        }
        let printer = PrinterProfile::builtin("generic-175-04").unwrap();
        let h = 0.4 * (std::f64::consts::PI / 3.0).sin();
        let e = emit(&paths, &NonPlanarOptions::new(&printer, 0.4, h)).unwrap();
        let r = &e.report;
        assert!(r.refused_length < 1e-9, "{r:?}");
        assert!((r.printed_length - r.length).abs() < 1e-6, "{r:?}");
        assert!(e.gcode.contains(";vdpg:piece 0 road"));
        let points: usize = e
            .moves
            .iter()
            .filter(|m| m.extruding)
            .map(|m| m.points.len())
            .sum();
        // One toolpath line per sample; the G-code has the half-gaps too.
        let lines = e.toolpath.lines().filter(|l| !l.starts_with('#')).count();
        assert_eq!(2 * lines - r.pieces, points, "{lines} {points}");
        let c = check_moves(
            &e.moves,
            &printer.head,
            Bead {
                width: 0.4,
                height: h,
            },
            &CheckSettings::default(),
        );
        assert_eq!(c.collisions, vec![], "{c:?}");
        assert!(
            (c.length - r.printed_length).abs() < 1e-6,
            "{} {}",
            c.length,
            r.printed_length
        );
        assert!(c.supported_share() > 1.0 - 1e-9, "{c:?}");
        assert_eq!(r.pieces, 32, "every road in one piece: {r:?}");
    }

    fn check_emitted(e: &NonPlanarEmitted, printer: &PrinterProfile, h: Real) -> CheckReport {
        let bead = Bead {
            width: 0.4,
            height: h,
        };
        check_moves(&e.moves, &printer.head, bead, &CheckSettings::default())
    }

    /// Three layers 0.3 mm apart: a road on the bed, two roads on it with
    /// a 0.9 mm gap between their ends, and a road over both. Without
    /// filler: its samples beside the gap (0.25 and 0.15 mm past the ends,
    /// within `3w/4`) are supported, the road between them is not: it is
    /// not laid, the road is two pieces, and what is printed is supported
    /// all the way. The same road laid through the gap has an unsupported
    /// stretch there.
    #[test]
    fn a_road_is_not_laid_over_a_gap_between_supported_samples() {
        let paths = gap_paths();
        let printer = PrinterProfile::builtin("generic-175-04").unwrap();
        let mut opts = NonPlanarOptions::new(&printer, 0.4, 0.3);
        opts.ranks = Some(&[0, 1, 1, 2]);
        opts.fill_layers = 0;
        let e = emit(&paths, &opts).unwrap();
        let r = &e.report;
        // Part coordinates as placed: the bed road's bead top is 0.15 mm up
        // (a thinnest bead), the top road 0.6 mm above it.
        let roads: Vec<&Move> = e.moves.iter().filter(|m| m.extruding).collect();
        let x0 = roads[0]
            .points
            .iter()
            .map(|q| q.x)
            .fold(Real::INFINITY, Real::min);
        let mut ends: Vec<Real> = roads
            .iter()
            .filter(|m| (m.points[0].z - 0.75).abs() < 1e-6)
            .flat_map(|m| [m.points[0].x - x0, m.points[m.points.len() - 1].x - x0])
            .collect();
        ends.sort_by(Real::total_cmp);
        assert_eq!(ends.len(), 4, "the top road in two pieces: {ends:?}");
        for (got, want) in ends.iter().zip([0.35, 4.85, 5.35, 10.35]) {
            assert!((got - want).abs() < 1e-6, "{ends:?}");
        }
        assert!((r.unjoined_length - 0.5).abs() < 1e-6, "{r:?}");
        let c = check_emitted(&e, &printer, 0.3);
        assert_eq!(c.collisions, vec![], "{c:?}");
        assert_eq!(c.unsupported, vec![], "{c:?}");
        // Laid through: the checker finds the gap, past the reach of both
        // ends (4.6 + 0.3 to 5.5 − 0.3).
        let line = |x0: Real, x1: Real, z: Real| vec![Vec3::new(x0, 0.0, z), Vec3::new(x1, 0.0, z)];
        let z = |k: Real| 0.15 + 0.3 * k;
        let whole = [
            line(0.0, 10.5, z(0.0)),
            line(0.0, 4.6, z(1.0)),
            line(5.5, 10.5, z(1.0)),
            line(0.35, 10.35, z(2.0)),
        ];
        let c = check(
            &whole,
            &printer.head,
            Bead {
                width: 0.4,
                height: 0.3,
            },
            &CheckSettings::default(),
        );
        assert_eq!(c.unsupported.len(), 1, "{:?}", c.unsupported);
        let u = c.unsupported[0];
        assert_eq!(u.road, 3);
        assert!(
            u.at[0] > 4.9 && u.at[0] < 4.9 + 0.25 && u.length < 0.3 + 0.25,
            "{u:?}"
        );
    }

    /// A road on the bed, two 0.3 mm above it with a 0.9 mm gap between
    /// their ends, and a road over both (`x` in mm).
    fn gap_paths() -> Vec<Vec<Vec3>> {
        let line = |x0: Real, x1: Real, z: Real| vec![Vec3::new(x0, 0.0, z), Vec3::new(x1, 0.0, z)];
        vec![
            line(0.0, 10.5, 0.0),
            line(0.0, 4.6, 0.3),
            line(5.5, 10.5, 0.3),
            line(0.35, 10.35, 0.6),
        ]
    }

    /// The same gap, the roads ranked as the layers they are, with filler:
    /// a bead of it is laid in the gap, on the
    /// bed road, before the road over it, which is then printed whole in
    /// one piece; the checker finds everything supported and no collision.
    #[test]
    fn a_gap_in_the_layer_below_is_filled_and_the_road_over_it_laid_whole() {
        let printer = PrinterProfile::builtin("generic-175-04").unwrap();
        let mut opts = NonPlanarOptions::new(&printer, 0.4, 0.3);
        opts.ranks = Some(&[0, 1, 1, 2]);
        let e = emit(&gap_paths(), &opts).unwrap();
        let r = &e.report;
        assert_eq!((r.unjoined_length, r.refused_length), (0.0, 0.0), "{r:?}");
        assert!((r.printed_length - r.length).abs() < 1e-9, "{r:?}");
        assert_eq!(r.fills, 1, "{r:?}");
        // The gap (0.9 mm) less what the ends' beads already cover there,
        // and a point's lap onto each end.
        assert!(r.filler_length > 0.4 && r.filler_length < 1.2, "{r:?}");
        assert!(e.gcode.contains(" filler under road 3\n"), "{}", e.gcode);
        let top: Vec<&Move> = e
            .moves
            .iter()
            .filter(|m| m.extruding && m.points.iter().all(|q| (q.z - 0.75).abs() < 1e-6))
            .collect();
        assert_eq!(top.len(), 1, "the top road in one piece: {top:?}");
        let c = check_emitted(&e, &printer, 0.3);
        assert_eq!(c.collisions, vec![], "{c:?}");
        assert_eq!(c.unsupported, vec![], "{c:?}");
    }

    /// A road on the bed to x = 5 and one 0.3 mm above it, its samples
    /// 1 mm apart: the sample 0.25 mm past the end below rests on it, but
    /// the half of the road it lays towards the next sample reaches past
    /// that road's round end to where only the bed, 0.45 mm down, is under
    /// it, which holds a bead of at least 0.35 mm. That sample's bead is
    /// made thick enough, and the checker finds the road supported all the
    /// way (with the 0.3 mm bead its sample alone would take, it is not).
    #[test]
    fn a_samples_bead_is_supported_over_the_half_of_the_road_it_lays() {
        let paths = vec![
            vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(5.0, 0.0, 0.0)],
            vec![Vec3::new(0.25, 0.0, 0.3), Vec3::new(8.25, 0.0, 0.3)],
        ];
        let printer = PrinterProfile::builtin("generic-175-04").unwrap();
        let mut opts = NonPlanarOptions::new(&printer, 0.4, 0.3);
        opts.step = 1.0;
        let e = emit(&paths, &opts).unwrap();
        let roads: Vec<&Move> = e.moves.iter().filter(|m| m.extruding).collect();
        assert_eq!(roads.len(), 2, "{roads:?}");
        let x0 = roads[0]
            .points
            .iter()
            .map(|q| q.x)
            .fold(Real::INFINITY, Real::min);
        let top = roads[1];
        // The move from that sample (its heights are per move).
        let k = top
            .points
            .iter()
            .position(|q| (q.x - x0 - 5.25).abs() < 1e-6)
            .unwrap();
        let h = top.heights[if top.points[0].x < top.points[1].x {
            k
        } else {
            k - 1
        }];
        assert!((0.35 + 1e-9..=0.4).contains(&h), "{h} {:?}", top.heights);
        let c = check_emitted(&e, &printer, 0.3);
        assert_eq!(c.unsupported, vec![], "{c:?}");
        assert_eq!(c.collisions, vec![], "{c:?}");
    }
}
