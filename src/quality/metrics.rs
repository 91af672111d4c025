//! The independent quality checker: spacing, volumetric coverage, overlap,
//! over-deposition and alignment of a set of deposition paths.
//!
//! This module checks the planner, so it shares none of the planner's
//! machinery: candidate searches go through kiddo's
//! [`kiddo::ImmutableKdTree`], not [`crate::proximity`];
//! only the exact distance formulas of [`crate::geometry`] are shared.
//! `docs/metrics.md` repeats these definitions at more length.
//!
//! # Input
//!
//! Paths are polylines in **world** coordinates; they are moved into the
//! field's local frame ([`crate::Grid::to_local`]) first, so translating the
//! field and the paths together changes no metric (beyond rounding). Every
//! coordinate must be finite. A point closer than [`MIN_SEGMENT_LENGTH`] to
//! the previous kept point of its path is skipped, so degenerate segments
//! (no direction, no volume) never arise and the kept segments stay
//! connected; `segment_count` counts the kept segments, while path lengths
//! are summed over all points. A path with fewer than two distinct points
//! still counts as a path but has no segments.
//!
//! # Spacing
//!
//! For every segment, the exact segment-to-segment distance
//! ([`crate::geometry::segment_segment_distance_sq`]) to the nearest segment
//! of **another** path, considering only neighbours at most
//! `spacing_radius` away. Segments with no such neighbour are excluded (they
//! are not "infinitely well spaced", they are simply not measured).
//! `min_spacing` is the minimum over the measured segments, `p1_spacing` the
//! 1st percentile by the nearest-rank rule: sort the `n` measured values
//! ascending and take the one at 1-based rank `⌈0.01·n⌉`. Both are `None`
//! when no segment has a neighbour within the radius.
//!
//! # Tubes
//!
//! The deposited road is modelled as a disc of diameter `road_width`
//! (radius `r`) swept along every segment: each segment contributes a
//! cylinder of radius `r` cut **flat** at both its end points. At every
//! interior vertex `v` of a path, where the direction turns from `u₁` to
//! `u₂`, a *joint* fills the outer side of the turn: the part of the ball
//! of radius `r` around `v` that lies ahead of the incoming segment's end
//! plane and behind the outgoing segment's start plane,
//! `B(v, r) ∩ {(p − v)·u₁ ≥ 0} ∩ {(p − v)·u₂ ≤ 0}`. So a path has **flat
//! ends at its two ends and round joints inside**, and nothing sticks out
//! behind a path's end however short its end segments are. Consequences: a
//! straight path of length `L` sweeps exactly `π r² L` whatever its
//! segmentation (no end caps, zero overlap for a lone path; a collinear
//! joint is a disc of no volume); at a bend of angle θ the joint adds a
//! spherical wedge of `2θr³/3` on the outer side while the two cylinders
//! overlap on the inner side, and that overlap is reported as overlap, as
//! in the printed road.
//!
//! * `tube_volume` = Σ π r² L over all segments (the extruded volume);
//! * `union_volume_total` = volume of the union of all pieces;
//! * `union_volume_in_solid` = the part of it inside the solid elements;
//! * `coverage` = `union_volume_in_solid / solid_volume`;
//! * `overlap` = `(tube_volume − union_volume_total) / tube_volume`
//!   (0 when nothing is deposited);
//! * `over_deposition` = `tube_volume / solid_volume − 1` (negative values
//!   are under-deposition);
//! * `outside_solid_volume` = `union_volume_total − union_volume_in_solid`.
//!
//! The paper (section 4.2) gives only one union volume (10300 of a 13312
//! solid, tubes 14979); it does not separate the part outside the solid.
//! [`volume_ratios`] reproduces its 77.37 %, 31.24 % and 12.52 % from those
//! volumes.
//!
//! # Volume estimator and its error bound
//!
//! Volumes are estimated by stratified sampling on a regular lattice in
//! local coordinates. Each element edge `e` is divided into
//! `n = ⌈e / coverage_cell⌉` cells, so the lattice spacing is
//! `c = e / n ≤ coverage_cell`, the lattice starts at the grid origin and
//! tiles every element exactly; it extends beyond the grid (and through void
//! elements) wherever the tubes go, so that `union_volume_total` includes the
//! tube parts outside the solid. A cell is decided by certificates where
//! possible, else refined into sub-cells, and the sub-cells that remain
//! undecided count as covered, with their whole volume, when their *sample
//! point* is in some piece.
//!
//! Every cylinder and every joint (a *piece*) is convex, and for each a
//! function `o` is defined with the piece equal to `{o ≤ 0}`:
//!
//! * cylinder of segment `[a, b]`, length `L`, axial coordinate `s` of `p`
//!   measured from `a`: `o(p) = max(dist(p, [a, b]) − r, −s, s − L)`;
//! * joint at `v`: `o(p) = max(|p − v| − r, −(p − v)·u₁, (p − v)·u₂)`.
//!
//! Each term is the (signed) distance to a convex set — a capsule, a ball,
//! a half-space — and the piece is their intersection, so when `o(p) > 0`
//! it is a lower bound of the distance from `p` to the piece, and when
//! `o(p) ≤ 0` its negation is exactly the depth of `p` inside the piece.
//! Let `F = min o` over all pieces and `h = c·√3/2` the half-diagonal of a
//! cell. Two certificates, evaluated at the cell **centre**, decide a cell
//! without sampling:
//!
//! * *out*: `F(centre) > h` — the whole cell lies outside every piece;
//! * *in*: `F(centre) < −h` — the ball of radius `h` around the centre, and
//!   so the whole cell, lies in one piece; or the centre is closer than
//!   `r − h` to some segment and farther than `r + h` from every path end
//!   point. (The pieces of a path fill every point within `r` of its
//!   polyline except near its two end points: a point whose nearest
//!   polyline point is inside a segment lies in that segment's cylinder, one
//!   whose nearest point is an interior vertex lies in that vertex's joint.
//!   Without this second test the flat interfaces between consecutive short
//!   cylinders, each of depth at most `L/2`, would leave most covered cells
//!   undecided.)
//!
//! Every other cell is *uncertain*: the tubes' surface may cut it.
//!
//! ## Refinement
//!
//! An uncertain cell is split into 8 sub-cells of edge `c/2` and
//! half-diagonal `h/2`, and each is certified again with the same two
//! certificates at its own centre against its own half-diagonal; the
//! sub-cells still uncertain are split again, down to
//! `coverage_refine` levels (0: no refinement). Since every `o` is
//! 1-Lipschitz and a child's centre is half its parent's half-diagonal away
//! from the parent's centre, a piece with `o > h_k` at a level-`k` centre
//! cannot matter for any descendant: each uncertain cell carries the list
//! of the pieces near it (those with `o ≤ h_k`, the segments within `r`,
//! the path ends within `r + h_k`), which only shrinks going down, so
//! refinement evaluates only the few pieces near the cell. A sub-cell at
//! level `k` of lattice cell `g` is exactly cell `2ᵏ·g + offset` of the
//! lattice of spacing `c/2ᵏ`, so refining `k` levels gives essentially the
//! figures of that finer lattice (a test finds them within two finest
//! cells; rounding at a certificate's threshold, and the unrefined lattice
//! feeding the capsule test only the segments whose rows it scans, may
//! differ) while certifying the bulk at the coarse spacing.
//!
//! A sub-cell still uncertain at the last level is classified by its sample
//! point, a fixed pseudo-random point inside it (a hash of its index on the
//! finest lattice, so results are deterministic and translation-invariant).
//! Jittering matters: with the sample at the cell centre, roads laid out on
//! a pitch commensurate with the lattice (layers 0.6 mm apart on a 0.1 mm
//! lattice) are biased by several percent (a test shows 6 %); jittered, the
//! error averages out.
//!
//! ## Error bound and standard error
//!
//! Certified (sub-)cells are classified exactly, and a sampled sub-cell
//! errs by at most its volume `v = (c/2^D)³` (`D = coverage_refine`), so,
//! rigorously (up to floating-point rounding in evaluating the
//! certificates),
//!
//! `|estimated − true union volume| ≤ (number of sampled sub-cells) · v`,
//!
//! separately for the part in the solid and for the total.
//! `coverage_error_bound` is the in-solid bound divided by the solid
//! volume: an absolute bound on the error of the `coverage` fraction. The
//! undecided shell around the tubes' surface has thickness about `2h/2^D`,
//! so the bound shrinks linearly with `c` and halves with every level,
//! while the work of refinement grows about fourfold per level (the shell's
//! area divided by the sub-cells' face area). Thin roads have much surface
//! for their volume: unrefined, at `c = 0.1`, the shell of a road of
//! radius 0.35 holds about as much as the road itself, so the bound is
//! large where the actual error is tiny (see `docs/metrics.md`).
//!
//! `coverage_std_error` is a statistical estimate beside the bound. Taking
//! the sample hash as random, a sampled sub-cell whose covered fraction is
//! `p` contributes `v` with probability `p`: a Bernoulli trial of variance
//! `v² p (1 − p) ≤ v²/4`, independent between sub-cells. The standard
//! error of the in-solid union volume is therefore at most `√(Σ v²)/2 =
//! √n · v / 2` over the `n` sampled sub-cells in the solid;
//! `coverage_std_error` is that divided by the solid volume. It is a
//! typical error, not a bound (errors of a few standard errors occur), and
//! an upper estimate of it: where the surface cuts a cell at a uniformly
//! distributed offset the actual spread is about 0.6 of it (a test
//! measures this).
//!
//! The lattice is processed in blocks of 32³ cells, in parallel (rayon);
//! only blocks within `r + h` of a segment are visited. The candidate
//! pieces of a block come from one kd-tree query around the block's centre;
//! each candidate then visits only the cells, row by row along x, where it
//! can matter (within `r + h` of its axis and at most `h` beyond its flat
//! ends; for joints, within `r + h` of the vertex and at most `h` outside
//! its planes). Long segments are represented in the kd-tree by several
//! points, at most `road_width` apart, so one long segment does not inflate
//! every query radius. The results do not depend on the block size or on
//! the number of threads.
//!
//! # Alignment
//!
//! Every segment is cut into `⌈L / (e/4)⌉` equal pieces; at each piece's
//! midpoint the element containing it is looked up. In a solid element the
//! angle between the segment and the element's orientation, folded into
//! `[0°, 90°]` (orientations are bi-directional), is weighted by the piece
//! length; pieces in void elements or outside the grid are skipped and their
//! length reported as `alignment_outside_length`. `alignment_error_deg` is the
//! length-weighted mean, `None` when no piece lies in the solid.
//!
//! # Work limits
//!
//! Degenerate inputs must not hang the checker: the lattice may hold at most
//! [`MAX_COVERAGE_CELLS`] sampled cells, the kd-tree [`MAX_INDEX_POINTS`]
//! points, the alignment [`MAX_ALIGNMENT_SAMPLES`] samples, and
//! `road_width / coverage_cell` is at most [`MAX_CELL_RATIO`]; beyond these,
//! [`MetricsError::TooManySamples`] or a configuration error is returned.

use crate::field::OrientationField;
use crate::geometry::segment_segment_distance_sq;
use crate::{DepositionPath, Real, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use rustc_hash::FxHashSet;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A path point closer than this (mm) to the previous kept point of its
/// path is skipped.
pub const MIN_SEGMENT_LENGTH: Real = 1e-9;

/// Largest accepted `road_width / coverage_cell`.
pub const MAX_CELL_RATIO: Real = 200.0;

/// Most lattice cells the coverage estimator samples.
pub const MAX_COVERAGE_CELLS: u64 = 1 << 32;

/// Most points in the candidate kd-tree (segments split into pieces of at
/// most `road_width`).
pub const MAX_INDEX_POINTS: u64 = 1 << 26;

/// Most alignment samples (pieces of at most `element_size / 4`).
pub const MAX_ALIGNMENT_SAMPLES: u64 = 1 << 30;

/// Largest accepted distance of a path point from the grid origin, in
/// lattice cells.
pub const MAX_LATTICE_INDEX: Real = (1u64 << 40) as Real;

/// Deepest accepted [`MetricsConfig::coverage_refine`]. Each level halves
/// the error bound and multiplies the refinement work by about 4.
pub const MAX_COVERAGE_REFINE: u32 = 6;

/// Lattice cells per block edge.
const BLOCK: usize = 32;
/// Cells per block.
const BLOCK_CELLS: usize = BLOCK * BLOCK * BLOCK;

/// Settings of the checker; the `[metrics]` table of a config file.
/// Unknown keys are an error. Build validated values with
/// [`MetricsConfig::new`]; [`compute`] validates again, so a hand-built
/// value can never make it misbehave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// Diameter of the swept disc (mm): the road width, the paper's `d_sep`.
    pub road_width: Real,
    /// Largest lattice spacing of the volume estimator (mm); the spacing
    /// used is `e / ⌈e / coverage_cell⌉` for element size `e`.
    pub coverage_cell: Real,
    /// Only neighbours at most this far (mm) count for spacing.
    pub spacing_radius: Real,
    /// Levels of adaptive refinement of the coverage estimator's uncertain
    /// cells, `0..=`[`MAX_COVERAGE_REFINE`]: an uncertain cell is split into
    /// 8 sub-cells, each certified again, down to this depth; cells still
    /// uncertain at the last level are sampled. Each level halves the error
    /// bound (see the module docs).
    pub coverage_refine: u32,
}

/// Default of [`MetricsConfig::coverage_refine`] (chosen from the
/// measurements in `docs/metrics.md`).
pub const DEFAULT_COVERAGE_REFINE: u32 = 1;

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            road_width: 0.7,
            coverage_cell: 0.1,
            spacing_radius: 0.7,
            coverage_refine: DEFAULT_COVERAGE_REFINE,
        }
    }
}

impl MetricsConfig {
    /// Validated settings: all three values positive and finite, and
    /// `road_width / coverage_cell ≤` [`MAX_CELL_RATIO`]; the refinement
    /// depth is [`DEFAULT_COVERAGE_REFINE`] (change it with
    /// [`MetricsConfig::with_coverage_refine`]).
    pub fn new(
        road_width: Real,
        coverage_cell: Real,
        spacing_radius: Real,
    ) -> Result<Self, MetricsError> {
        let cfg = Self {
            road_width,
            coverage_cell,
            spacing_radius,
            coverage_refine: DEFAULT_COVERAGE_REFINE,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// The same settings with refinement depth `coverage_refine`, which
    /// must be at most [`MAX_COVERAGE_REFINE`].
    pub fn with_coverage_refine(self, coverage_refine: u32) -> Result<Self, MetricsError> {
        let cfg = Self {
            coverage_refine,
            ..self
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the settings (see [`MetricsConfig::new`] and
    /// [`MetricsConfig::with_coverage_refine`]).
    pub fn validate(&self) -> Result<(), MetricsError> {
        if self.coverage_refine > MAX_COVERAGE_REFINE {
            return Err(MetricsError::RefineTooDeep {
                value: self.coverage_refine,
                max: MAX_COVERAGE_REFINE,
            });
        }
        for (name, value) in [
            ("road_width", self.road_width),
            ("coverage_cell", self.coverage_cell),
            ("spacing_radius", self.spacing_radius),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(MetricsError::NotPositive { name, value });
            }
        }
        if self.road_width / self.coverage_cell > MAX_CELL_RATIO {
            return Err(MetricsError::CellTooSmall {
                coverage_cell: self.coverage_cell,
                road_width: self.road_width,
            });
        }
        Ok(())
    }
}

/// Why metrics could not be computed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MetricsError {
    /// A setting is not a positive finite number.
    #[error("metrics setting {name} must be a positive finite number, got {value}")]
    NotPositive {
        /// Setting name as in the config file.
        name: &'static str,
        /// The value given.
        value: Real,
    },
    /// The refinement depth is beyond [`MAX_COVERAGE_REFINE`].
    #[error("metrics setting coverage_refine must be at most {max}, got {value}")]
    RefineTooDeep {
        /// The depth given.
        value: u32,
        /// The largest accepted depth.
        max: u32,
    },
    /// The lattice is too fine for the road width.
    #[error(
        "coverage_cell {coverage_cell} is too small for road_width {road_width}: \
         road_width / coverage_cell may be at most {max}",
        max = MAX_CELL_RATIO
    )]
    CellTooSmall {
        /// The lattice spacing asked for.
        coverage_cell: Real,
        /// The road width.
        road_width: Real,
    },
    /// A path point has a NaN or infinite coordinate.
    #[error("path {path}, point {point} is not finite ({value:?})")]
    NonFinitePoint {
        /// Index of the path in the input.
        path: usize,
        /// Index of the point in the path.
        point: usize,
        /// The coordinates given (world).
        value: [Real; 3],
    },
    /// A path point is absurdly far from the grid.
    #[error(
        "path {path}, point {point} ({value:?}) is more than {max:e} lattice cells from the grid origin",
        max = MAX_LATTICE_INDEX
    )]
    PointTooFar {
        /// Index of the path in the input.
        path: usize,
        /// Index of the point in the path.
        point: usize,
        /// The coordinates given (world).
        value: [Real; 3],
    },
    /// The computation would exceed one of the work limits.
    #[error("{what}: {count} needed, at most {max} allowed")]
    TooManySamples {
        /// Which limit: lattice cells, kd-tree points or alignment samples.
        what: &'static str,
        /// How many would be needed (at least).
        count: u64,
        /// The limit.
        max: u64,
    },
    /// kiddo refused to build the candidate tree.
    #[error("building the candidate kd-tree failed: {0}")]
    Index(String),
}

/// The quality of a set of paths. Volumes in mm³, lengths in mm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanMetrics {
    /// Number of paths given (including ones without segments).
    pub path_count: usize,
    /// Non-degenerate segments over all paths.
    pub segment_count: usize,
    /// Total path length.
    pub total_length: Real,
    /// Mean path length (0 without paths).
    pub mean_path_length: Real,
    /// Shortest path (0 without paths).
    pub min_path_length: Real,
    /// Longest path (0 without paths).
    pub max_path_length: Real,
    /// Spacing between paths (see the module docs); in JSON its fields are
    /// `min_spacing`, `p1_spacing` and `spaced_segment_count`.
    #[serde(flatten)]
    pub spacing: SpacingSummary,
    /// Coverage, overlap and over-deposition; in JSON `coverage`,
    /// `overlap` and `over_deposition`.
    #[serde(flatten)]
    pub ratios: VolumeRatios,
    /// Volume of the tube union inside the solid.
    pub union_volume_in_solid: Real,
    /// Volume of the tube union, inside or outside the solid.
    pub union_volume_total: Real,
    /// Σ π r² L over all segments.
    pub tube_volume: Real,
    /// Volume of the solid elements.
    pub solid_volume: Real,
    /// `union_volume_total − union_volume_in_solid`.
    pub outside_solid_volume: Real,
    /// Rigorous absolute bound on the error of `coverage` (a fraction of
    /// the solid volume): the volume of the cells (after refinement) that
    /// no certificate decided and that lie in the solid, divided by the
    /// solid volume. It shrinks linearly with the lattice spacing and
    /// halves with every refinement level (see the module docs).
    pub coverage_error_bound: Real,
    /// Statistical standard error of `coverage` (a fraction of the solid
    /// volume), an upper estimate: every sampled cell of volume `v` is a
    /// Bernoulli trial of its covered fraction `p` (variance
    /// `v² p (1 − p) ≤ v²/4`), so the standard error of the in-solid union
    /// volume is at most `√(Σ v²) / 2` over the sampled cells in the solid.
    /// Treats the sample hash as random; a typical error, not a bound.
    pub coverage_std_error: Real,
    /// Rigorous absolute bound on the error of `union_volume_in_solid`.
    pub union_in_solid_error_bound: Real,
    /// Rigorous absolute bound on the error of `union_volume_total`.
    pub union_total_error_bound: Real,
    /// Lattice spacing actually used, `e / ⌈e / coverage_cell⌉`.
    pub lattice_cell: Real,
    /// Length-weighted mean angle (degrees, in `[0, 90]`) between segments
    /// and the orientation of the solid element they pass through; `None`
    /// if no path length lies in the solid.
    pub alignment_error_deg: Option<Real>,
    /// Path length inside solid elements (the alignment weight).
    pub alignment_inside_length: Real,
    /// Path length in void elements or outside the grid (not aligned).
    pub alignment_outside_length: Real,
}

/// The three ratios of the paper's section 4.2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VolumeRatios {
    /// `union_in_solid / solid`.
    pub coverage: Real,
    /// `(tube − union_total) / tube`, 0 if `tube` is 0.
    pub overlap: Real,
    /// `tube / solid − 1`.
    pub over_deposition: Real,
}

/// The ratios from the volumes: `coverage = union_in_solid / solid`,
/// `overlap = (tube − union_total) / tube` (0 when `tube` is 0),
/// `over_deposition = tube / solid − 1`. `solid` must be positive.
pub fn volume_ratios(
    union_in_solid: Real,
    union_total: Real,
    tube: Real,
    solid: Real,
) -> VolumeRatios {
    VolumeRatios {
        coverage: union_in_solid / solid,
        overlap: if tube > 0.0 {
            (tube - union_total) / tube
        } else {
            0.0
        },
        over_deposition: tube / solid - 1.0,
    }
}

/// Per-segment spacing and its summary; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Spacing {
    /// For every kept segment (see the module docs), in path order then
    /// point order,
    /// the distance to the nearest segment of another path if one is within
    /// the radius.
    pub per_segment: Vec<Option<Real>>,
    /// Minimum, 1st percentile and count of the measured values.
    pub summary: SpacingSummary,
}

/// The summary of a [`Spacing`], as [`PlanMetrics::spacing`] reports it.
/// The serialised names are those of the metrics JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpacingSummary {
    /// Smallest distance from a segment to another path, `None` if no
    /// segment has a neighbour within the radius.
    #[serde(rename = "min_spacing")]
    pub min: Option<Real>,
    /// 1st percentile (nearest rank) of those distances.
    #[serde(rename = "p1_spacing")]
    pub p1: Option<Real>,
    /// Segments that have a neighbour within the radius (those `min` and
    /// `p1` are taken over).
    #[serde(rename = "spaced_segment_count")]
    pub measured: usize,
}

/// Spacing of `paths` (any coordinates: spacing is translation-invariant),
/// counting neighbours at most `radius` away; the same computation as in
/// [`compute`]. Refuses non-finite points and a radius that is not positive
/// and finite.
pub fn spacing(paths: &[DepositionPath], radius: Real) -> Result<Spacing, MetricsError> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(MetricsError::NotPositive {
            name: "spacing_radius",
            value: radius,
        });
    }
    check_points(paths, |p| p, Real::INFINITY)?;
    let prep = Prepared::new(paths);
    let index = CandidateIndex::new(&prep.segs, radius)?;
    Ok(spacing_of(&prep.segs, &index, radius))
}

/// Every metric of `paths` (world coordinates) against `field`.
pub fn compute(
    field: &OrientationField,
    paths: &[DepositionPath],
    cfg: &MetricsConfig,
) -> Result<PlanMetrics, MetricsError> {
    cfg.validate()?;
    let grid = field.grid();
    let e = grid.element_size();
    let n_cells = (e / cfg.coverage_cell).ceil().max(1.0);
    let cell = e / n_cells;
    check_points(paths, |p| grid.to_local(p), MAX_LATTICE_INDEX * cell)?;
    let local: Vec<Vec<Vec3>> = paths
        .iter()
        .map(|p| p.iter().map(|&q| grid.to_local(q)).collect())
        .collect();
    let prep = Prepared::new(&local);
    let r = cfg.road_width / 2.0;

    // Cheap work-limit checks first, so that absurd input fails fast.
    let piece = e / 4.0;
    check_alignment_samples(&prep.segs, piece)?;
    let index = CandidateIndex::new(&prep.segs, cfg.road_width)?;
    let cov = Coverage {
        field,
        segs: &prep.segs,
        index: &index,
        r,
        cell,
        n_per_element: n_cells as i64,
        refine: cfg.coverage_refine,
    }
    .run()?;
    let spacing = spacing_of(&prep.segs, &index, cfg.spacing_radius);
    let alignment = alignment_of(field, &prep.segs, piece);

    let tube_volume: Real = prep
        .segs
        .iter()
        .map(|s| std::f64::consts::PI * r * r * s.len)
        .sum();
    let solid_volume = field.solid_volume();
    // Counts are in units of the smallest (deepest) sub-cells.
    let leaf = cell / (1u64 << cfg.coverage_refine) as Real;
    let leaf_volume = leaf * leaf * leaf;
    let union_in_solid = cov.union_solid as Real * leaf_volume;
    let union_total = cov.union_total as Real * leaf_volume;
    let ratios = volume_ratios(union_in_solid, union_total, tube_volume, solid_volume);
    let in_solid_bound = cov.uncertain_solid as Real * leaf_volume;
    // Every sampled cell is a leaf, so √(Σ v²)/2 = √n · v / 2.
    let in_solid_std_error = (cov.uncertain_solid as Real).sqrt() * leaf_volume / 2.0;

    let path_count = local.len();
    let total_length: Real = prep.path_lengths.iter().sum();
    let (min_len, max_len) = prep
        .path_lengths
        .iter()
        .fold(None, |acc: Option<(Real, Real)>, &l| match acc {
            None => Some((l, l)),
            Some((lo, hi)) => Some((lo.min(l), hi.max(l))),
        })
        .unwrap_or((0.0, 0.0));
    Ok(PlanMetrics {
        path_count,
        segment_count: prep.segs.len(),
        total_length,
        mean_path_length: if path_count > 0 {
            total_length / path_count as Real
        } else {
            0.0
        },
        min_path_length: min_len,
        max_path_length: max_len,
        spacing: spacing.summary,
        ratios,
        union_volume_in_solid: union_in_solid,
        union_volume_total: union_total,
        tube_volume,
        solid_volume,
        outside_solid_volume: union_total - union_in_solid,
        coverage_error_bound: in_solid_bound / solid_volume,
        coverage_std_error: in_solid_std_error / solid_volume,
        union_in_solid_error_bound: in_solid_bound,
        union_total_error_bound: cov.uncertain_total as Real * leaf_volume,
        lattice_cell: cell,
        alignment_error_deg: alignment.mean_deg,
        alignment_inside_length: alignment.inside,
        alignment_outside_length: alignment.outside,
    })
}

/// Refuses non-finite points, and points whose local coordinates (through
/// `to_local`) exceed `max_abs` in magnitude.
fn check_points(
    paths: &[Vec<Vec3>],
    to_local: impl Fn(Vec3) -> Vec3,
    max_abs: Real,
) -> Result<(), MetricsError> {
    for (path, pts) in paths.iter().enumerate() {
        for (point, &p) in pts.iter().enumerate() {
            if !p.is_finite() {
                return Err(MetricsError::NonFinitePoint {
                    path,
                    point,
                    value: p.to_array(),
                });
            }
            let l = to_local(p);
            if !l.is_finite() || l.abs().max_element() > max_abs {
                return Err(MetricsError::PointTooFar {
                    path,
                    point,
                    value: p.to_array(),
                });
            }
        }
    }
    Ok(())
}

/// A non-degenerate segment with what the estimators need.
#[derive(Debug, Clone, Copy)]
struct Seg {
    a: Vec3,
    b: Vec3,
    /// `b − a`.
    ab: Vec3,
    /// `(b − a) / len`.
    u: Vec3,
    len: Real,
    inv_len_sq: Real,
    path: u32,
    /// First segment of its path: `a` is a path end.
    start: bool,
    /// Direction of the path's next segment, if any: there is a joint at
    /// `b`; otherwise `b` is a path end.
    next: Option<Vec3>,
}

/// Segments of all paths (local coordinates) and per-path lengths.
struct Prepared {
    segs: Vec<Seg>,
    path_lengths: Vec<Real>,
}

impl Prepared {
    /// Splits paths into segments, merging runs of points closer than
    /// [`MIN_SEGMENT_LENGTH`] to the last kept point (so the kept segments
    /// stay connected).
    fn new(paths: &[Vec<Vec3>]) -> Self {
        let mut segs: Vec<Seg> = Vec::new();
        let mut path_lengths = Vec::with_capacity(paths.len());
        for (pi, pts) in paths.iter().enumerate() {
            let first = segs.len();
            let mut length = 0.0;
            for w in pts.windows(2) {
                length += (w[1] - w[0]).length();
            }
            if let Some(&start) = pts.first() {
                let mut last = start;
                for &q in &pts[1..] {
                    let ab = q - last;
                    let len = ab.length();
                    if len >= MIN_SEGMENT_LENGTH {
                        segs.push(Seg {
                            a: last,
                            b: q,
                            ab,
                            u: ab / len,
                            len,
                            inv_len_sq: 1.0 / (len * len),
                            // Path indices beyond u32 cannot occur: the
                            // kd-tree limit refuses that many segments first.
                            path: pi as u32,
                            start: false,
                            next: None,
                        });
                        last = q;
                    }
                }
            }
            if let Some(s) = segs.get_mut(first) {
                s.start = true;
            }
            for i in first + 1..segs.len() {
                segs[i - 1].next = Some(segs[i].u);
            }
            path_lengths.push(length);
        }
        Self { segs, path_lengths }
    }
}

/// Candidate search: a kd-tree over points along the segments, at most
/// `part` apart, each naming its segment.
struct CandidateIndex {
    tree: Option<ImmutableKdTree<f64, 3>>,
    owner: Vec<u32>,
    /// Largest distance from any point of a segment to the nearest index
    /// point of that segment.
    reach: Real,
}

impl CandidateIndex {
    fn new(segs: &[Seg], part: Real) -> Result<Self, MetricsError> {
        let mut count: u64 = 0;
        for s in segs {
            count = count.saturating_add((s.len / part).ceil().max(1.0) as u64);
            if count > MAX_INDEX_POINTS {
                return Err(MetricsError::TooManySamples {
                    what: "kd-tree points (segments split into pieces)",
                    count,
                    max: MAX_INDEX_POINTS,
                });
            }
        }
        let mut points = Vec::with_capacity(count as usize);
        let mut owner = Vec::with_capacity(count as usize);
        let mut reach: Real = 0.0;
        for (i, s) in segs.iter().enumerate() {
            let k = (s.len / part).ceil().max(1.0);
            reach = reach.max(s.len / (2.0 * k));
            for j in 0..k as usize {
                let p = s.a + s.ab * ((j as Real + 0.5) / k);
                points.push(p.to_array());
                owner.push(i as u32);
            }
        }
        // Rounding of the part positions is far below this margin.
        reach *= 1.0 + 1e-9;
        let tree = if points.is_empty() {
            None
        } else {
            Some(
                ImmutableKdTree::<f64, 3>::new_from_slice(&points)
                    .map_err(|e| MetricsError::Index(e.to_string()))?,
            )
        };
        Ok(Self { tree, owner, reach })
    }

    /// Calls `visit` with the index of every segment that may come within
    /// `radius` of point `p` (possibly more than once, possibly more).
    fn candidates(&self, p: Vec3, radius: Real, mut visit: impl FnMut(usize)) {
        if let Some(tree) = &self.tree {
            let q = radius + self.reach;
            tree.query(&p.to_array())
                .within::<SquaredEuclidean<f64>>(q * q)
                .unsorted()
                .visit(|hit| visit(self.owner[hit.item as usize] as usize));
        }
    }
}

fn spacing_of(segs: &[Seg], index: &CandidateIndex, radius: Real) -> Spacing {
    let radius_sq = radius * radius;
    let per_segment: Vec<Option<Real>> = segs
        .par_iter()
        .map(|s| {
            let mid = (s.a + s.b) * 0.5;
            let mut best = Real::INFINITY;
            index.candidates(mid, radius + s.len * 0.5, |j| {
                let o = &segs[j];
                if o.path != s.path {
                    let d = segment_segment_distance_sq(s.a, s.b, o.a, o.b);
                    if d <= radius_sq && d < best {
                        best = d;
                    }
                }
            });
            best.is_finite().then(|| best.sqrt())
        })
        .collect();
    let mut measured: Vec<Real> = per_segment.iter().flatten().copied().collect();
    measured.sort_unstable_by(Real::total_cmp);
    let n = measured.len();
    let p1 = (n > 0).then(|| {
        let rank = ((0.01 * n as Real).ceil() as usize).max(1);
        measured[rank - 1]
    });
    Spacing {
        per_segment,
        summary: SpacingSummary {
            min: measured.first().copied(),
            p1,
            measured: n,
        },
    }
}

struct Alignment {
    mean_deg: Option<Real>,
    inside: Real,
    outside: Real,
}

fn check_alignment_samples(segs: &[Seg], piece: Real) -> Result<(), MetricsError> {
    let mut count: u64 = 0;
    for s in segs {
        count = count.saturating_add((s.len / piece).ceil().max(1.0) as u64);
        if count > MAX_ALIGNMENT_SAMPLES {
            return Err(MetricsError::TooManySamples {
                what: "alignment samples (pieces of element_size/4)",
                count,
                max: MAX_ALIGNMENT_SAMPLES,
            });
        }
    }
    Ok(())
}

/// Alignment with pieces of at most `piece` (see the module docs); the
/// sample count has been checked.
fn alignment_of(field: &OrientationField, segs: &[Seg], piece: Real) -> Alignment {
    let orientations = field.orientations();
    // Per segment: (Σ angle·length, inside length, outside length); summed
    // in order afterwards so the result does not depend on thread timing.
    let per: Vec<(Real, Real, Real)> = segs
        .par_iter()
        .map(|s| {
            let k = (s.len / piece).ceil().max(1.0);
            let w = s.len / k;
            let u = s.ab / s.len;
            let (mut sum, mut inside, mut outside) = (0.0, 0.0, 0.0);
            for j in 0..k as usize {
                let p = s.a + s.ab * ((j as Real + 0.5) / k);
                match field.solid_element_at_local(p) {
                    Some(i) => {
                        let o = orientations[i];
                        let angle = u.cross(o).length().atan2(u.dot(o).abs()).to_degrees();
                        sum += angle * w;
                        inside += w;
                    }
                    None => outside += w,
                }
            }
            (sum, inside, outside)
        })
        .collect();
    let (sum, inside, outside) = per.iter().fold((0.0, 0.0, 0.0), |(a, b, c), &(x, y, z)| {
        (a + x, b + y, c + z)
    });
    Alignment {
        mean_deg: (inside > 0.0).then(|| sum / inside),
        inside,
        outside,
    }
}

/// Volumes counted by the coverage estimator, in units of the deepest
/// sub-cells (`(c / 2^refine)³`).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
struct CoverageCounts {
    union_solid: u64,
    uncertain_solid: u64,
    union_total: u64,
    uncertain_total: u64,
}

impl std::ops::Add for CoverageCounts {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            union_solid: self.union_solid + o.union_solid,
            uncertain_solid: self.uncertain_solid + o.uncertain_solid,
            union_total: self.union_total + o.union_total,
            uncertain_total: self.uncertain_total + o.uncertain_total,
        }
    }
}

/// The coverage estimator (see the module docs).
struct Coverage<'a> {
    field: &'a OrientationField,
    segs: &'a [Seg],
    index: &'a CandidateIndex,
    /// Tube radius.
    r: Real,
    /// Lattice spacing.
    cell: Real,
    /// Cells per element edge.
    n_per_element: i64,
    /// Refinement depth of uncertain cells.
    refine: u32,
}

impl Coverage<'_> {
    fn run(&self) -> Result<CoverageCounts, MetricsError> {
        let h = self.cell * 3f64.sqrt() / 2.0;
        let reach = self.r + h;
        let block_len = self.cell * BLOCK as Real;
        // Blocks near any segment: walk every segment in pieces no longer
        // than the index spacing and mark the blocks their padded boxes
        // touch.
        let mut blocks: FxHashSet<[i64; 3]> = FxHashSet::default();
        let part = 2.0 * self.r;
        for s in self.segs {
            let k = (s.len / part).ceil().max(1.0);
            for j in 0..k as usize {
                let p0 = s.a + s.ab * (j as Real / k);
                let p1 = s.a + s.ab * ((j + 1) as Real / k);
                let lo = ((p0.min(p1) - reach) / block_len).floor();
                let hi = ((p0.max(p1) + reach) / block_len).floor();
                for z in lo.z as i64..=hi.z as i64 {
                    for y in lo.y as i64..=hi.y as i64 {
                        for x in lo.x as i64..=hi.x as i64 {
                            blocks.insert([x, y, z]);
                        }
                    }
                }
                let cells = (blocks.len() as u64).saturating_mul(BLOCK_CELLS as u64);
                if cells > MAX_COVERAGE_CELLS {
                    return Err(MetricsError::TooManySamples {
                        what: "coverage lattice cells",
                        count: cells,
                        max: MAX_COVERAGE_CELLS,
                    });
                }
            }
        }
        let mut blocks: Vec<[i64; 3]> = blocks.into_iter().collect();
        blocks.sort_unstable();
        Ok(blocks
            .par_iter()
            .map_init(Scratch::new, |scratch, &key| self.block(key, h, scratch))
            .reduce(CoverageCounts::default, |a, b| a + b))
    }

    /// Samples one block of `BLOCK³` cells starting at lattice index
    /// `key · BLOCK`.
    fn block(&self, key: [i64; 3], h: Real, scratch: &mut Scratch) -> CoverageCounts {
        let c = self.cell;
        let r = self.r;
        let reach = r + h;
        let b = BLOCK as i64;
        let base = [key[0] * b, key[1] * b, key[2] * b];
        let centre = Vec3::new(
            (base[0] as Real + BLOCK as Real / 2.0) * c,
            (base[1] as Real + BLOCK as Real / 2.0) * c,
            (base[2] as Real + BLOCK as Real / 2.0) * c,
        );
        let half_diag = BLOCK as Real * c * 3f64.sqrt() / 2.0;
        let Scratch {
            cands,
            f,
            capsule,
            near_end,
            state,
            pairs,
            offsets,
            cursor,
            pieces,
            levels,
        } = scratch;
        cands.clear();
        self.index
            .candidates(centre, half_diag + reach, |j| cands.push(j));
        if cands.is_empty() {
            return CoverageCounts::default();
        }
        cands.sort_unstable();
        cands.dedup();
        f.fill(Real::INFINITY);
        capsule.fill(Real::INFINITY);
        near_end.fill(false);
        let mut any = false;
        // Pass 1, at cell centres: `F` for the certificates, the distance to
        // the nearest segment, and the cells near path ends.
        for &j in cands.iter() {
            let s = &self.segs[j];
            if let Some(range) = cell_range(s.a.min(s.b) - reach, s.a.max(s.b) + reach, base, c) {
                any = true;
                // Outside these rows, `o > h`: the piece cannot change a
                // certificate (and the skipped distances exceed `r + h`).
                scan(range, base, c, cylinder_rows(s, reach, h), |i, p| {
                    let (o, dist_sq) = cylinder(s, p, r);
                    f[i] = f[i].min(o);
                    capsule[i] = capsule[i].min(dist_sq);
                });
            }
            match s.next {
                Some(u2) => {
                    if let Some(range) = cell_range(s.b - reach, s.b + reach, base, c) {
                        let u1 = s.ab / s.len;
                        scan(range, base, c, joint_rows(s, u2, reach, h), |i, p| {
                            f[i] = f[i].min(joint(s, u1, u2, p, r));
                        });
                    }
                }
                None => mark_near(s.b, reach, base, c, near_end),
            }
            if s.start {
                mark_near(s.a, reach, base, c, near_end);
            }
        }
        if !any {
            return CoverageCounts::default();
        }
        // Classify: certainly out, certainly in (deep in one piece, or deep
        // in a capsule away from path ends; see the module docs), or
        // uncertain, to be sampled at a jittered point.
        let deep_sq = if r > h { (r - h) * (r - h) } else { -1.0 };
        let mut n_uncertain = 0usize;
        for z in 0..BLOCK {
            for y in 0..BLOCK {
                let row = (z * BLOCK + y) * BLOCK;
                for x in 0..BLOCK {
                    let i = row + x;
                    let v = f[i];
                    state[i] = if v > h {
                        CellState::Out
                    } else if v < -h || (capsule[i] < deep_sq && !near_end[i]) {
                        CellState::In
                    } else {
                        n_uncertain += 1;
                        CellState::Uncertain
                    };
                }
            }
        }
        // Pass 2: the pieces that matter for each uncertain cell (see
        // `Refiner`), gathered as (cell, piece) pairs and then bucketed by
        // cell. Sample points and sub-cells lie within `h` of their
        // centres, so the rows of pass 1 contain every piece that can
        // matter.
        pairs.clear();
        if n_uncertain > 0 {
            let refining = self.refine > 0;
            let r_sq = r * r;
            for &j in cands.iter() {
                let s = &self.segs[j];
                let id = (j as u32) << 2;
                if let Some(range) = cell_range(s.a.min(s.b) - reach, s.a.max(s.b) + reach, base, c)
                {
                    scan(range, base, c, cylinder_rows(s, reach, h), |i, p| {
                        if state[i] == CellState::Uncertain {
                            let (o, dist_sq) = cylinder(s, p, r);
                            if o <= h || (refining && dist_sq < r_sq) {
                                pairs.push((i as u32, id | PIECE_CYLINDER));
                            }
                        }
                    });
                }
                match s.next {
                    Some(u2) => {
                        if let Some(range) = cell_range(s.b - reach, s.b + reach, base, c) {
                            scan(range, base, c, joint_rows(s, u2, reach, h), |i, p| {
                                if state[i] == CellState::Uncertain && joint(s, s.u, u2, p, r) <= h
                                {
                                    pairs.push((i as u32, id | PIECE_JOINT));
                                }
                            });
                        }
                    }
                    None if refining => {
                        near_pairs(s.b, reach, base, c, state, id | PIECE_END_B, pairs);
                    }
                    None => {}
                }
                if s.start && refining {
                    near_pairs(s.a, reach, base, c, state, id | PIECE_END_A, pairs);
                }
            }
            // Bucket by cell (counting sort; the order within a cell does
            // not matter, every use is a minimum or an `any`).
            offsets.fill(0);
            for &(i, _) in pairs.iter() {
                offsets[i as usize + 1] += 1;
            }
            for i in 0..BLOCK_CELLS {
                offsets[i + 1] += offsets[i];
            }
            pieces.clear();
            pieces.resize(pairs.len(), 0);
            cursor.copy_from_slice(&offsets[..BLOCK_CELLS]);
            for &(i, piece) in pairs.iter() {
                let k = &mut cursor[i as usize];
                pieces[*k as usize] = piece;
                *k += 1;
            }
        }
        let refiner = Refiner {
            segs: self.segs,
            r,
            h,
            cell: c,
            depth: self.refine,
        };
        let whole = 1u64 << (3 * self.refine);
        let n = self.n_per_element;
        let elem = |a: usize, i: usize| (base[a] + i as i64).div_euclid(n) as isize;
        let mut out = CoverageCounts::default();
        for z in 0..BLOCK {
            let ez = elem(2, z);
            for y in 0..BLOCK {
                let ey = elem(1, y);
                let row = (z * BLOCK + y) * BLOCK;
                for x in 0..BLOCK {
                    let i = row + x;
                    let tally = match state[i] {
                        CellState::Out => continue,
                        CellState::In => Tally {
                            covered: whole,
                            uncertain: 0,
                        },
                        CellState::Uncertain => {
                            let g = [base[0] + x as i64, base[1] + y as i64, base[2] + z as i64];
                            let list = &pieces[offsets[i] as usize..offsets[i + 1] as usize];
                            refiner.cell(g, list, levels)
                        }
                    };
                    let solid = self.field.is_solid_at(elem(0, x), ey, ez);
                    out.union_total += tally.covered;
                    out.uncertain_total += tally.uncertain;
                    if solid {
                        out.union_solid += tally.covered;
                        out.uncertain_solid += tally.uncertain;
                    }
                }
            }
        }
        out
    }
}

/// Piece kinds, in the low two bits of a piece id (the segment index in
/// the others): the cylinder of a segment, the joint at its end `b`, and
/// its end points `a` and `b` when they are path ends.
const PIECE_CYLINDER: u32 = 0;
/// See [`PIECE_CYLINDER`].
const PIECE_JOINT: u32 = 1;
/// See [`PIECE_CYLINDER`].
const PIECE_END_A: u32 = 2;
/// See [`PIECE_CYLINDER`].
const PIECE_END_B: u32 = 3;

/// Covered and uncertain volume of one lattice cell, in units of the
/// deepest sub-cells.
#[derive(Debug, Default, Clone, Copy)]
struct Tally {
    covered: u64,
    uncertain: u64,
}

/// Decides an uncertain lattice cell by adaptive refinement.
///
/// A node (the cell, or a sub-cell at level `k`, edge `c/2ᵏ`, half-diagonal
/// `h_k = h/2ᵏ`) comes with the list of pieces that can matter for it:
/// every cylinder and joint with `o ≤ h_k` at its centre, every path end
/// within `r + h_k` of its centre, and the cylinders whose segment is
/// within `r` of its centre. Each `o` is 1-Lipschitz (a maximum of
/// distances to convex sets and of signed distances to planes), and a
/// child's centre is `h_{k+1} = h_k/2` from its parent's, so a piece that
/// fails these tests at a node fails them at every descendant: the lists
/// only shrink going down and every certificate below sees all the pieces
/// it needs (the capsule test may see fewer segments, which only weakens
/// it). A node still uncertain at the last level is sampled at a jittered
/// point, hashed from its index on the finest lattice.
struct Refiner<'a> {
    segs: &'a [Seg],
    r: Real,
    /// Half-diagonal of a lattice cell.
    h: Real,
    /// Lattice spacing.
    cell: Real,
    depth: u32,
}

impl Refiner<'_> {
    /// The tally of the uncertain lattice cell `g` whose pieces are `list`,
    /// using `levels` (one buffer per level) for the sub-cells' lists.
    fn cell(&self, g: [i64; 3], list: &[u32], levels: &mut [Vec<u32>]) -> Tally {
        let mut t = Tally::default();
        if self.depth == 0 {
            let q = jittered(g, self.cell);
            t.uncertain = 1;
            t.covered = list.iter().any(|&piece| self.o(piece, q) <= 0.0) as u64;
        } else {
            self.children(g, 0, list, levels, &mut t);
        }
        t
    }

    /// `o` of a cylinder or joint piece at `p` (+∞ for path ends).
    #[inline]
    fn o(&self, piece: u32, p: Vec3) -> Real {
        let s = &self.segs[(piece >> 2) as usize];
        match (piece & 3, s.next) {
            (PIECE_CYLINDER, _) => cylinder(s, p, self.r).0,
            (PIECE_JOINT, Some(u2)) => joint(s, s.u, u2, p, self.r),
            _ => Real::INFINITY,
        }
    }

    /// Certifies the 8 children of node `g` at level `k` (lattice index at
    /// that level), refining or sampling the uncertain ones, into `t`.
    fn children(&self, g: [i64; 3], k: u32, list: &[u32], levels: &mut [Vec<u32>], t: &mut Tally) {
        let level = k + 1;
        let scale = (1u64 << level) as Real;
        let ck = self.cell / scale;
        let hk = self.h / scale;
        let leaf = level == self.depth;
        let r = self.r;
        let r_sq = r * r;
        let deep_sq = if r > hk { (r - hk) * (r - hk) } else { -1.0 };
        let near_sq = (r + hk) * (r + hk);
        let unit = 1u64 << (3 * (self.depth - level));
        let Some((buf, rest)) = levels.split_first_mut() else {
            return;
        };
        'child: for child in 0..8i64 {
            let gc = [
                2 * g[0] + (child & 1),
                2 * g[1] + ((child >> 1) & 1),
                2 * g[2] + (child >> 2),
            ];
            let p = Vec3::new(
                (gc[0] as Real + 0.5) * ck,
                (gc[1] as Real + 0.5) * ck,
                (gc[2] as Real + 0.5) * ck,
            );
            buf.clear();
            let mut f = Real::INFINITY;
            let mut capsule = Real::INFINITY;
            let mut near_end = false;
            for &piece in list {
                let s = &self.segs[(piece >> 2) as usize];
                match (piece & 3, s.next) {
                    (PIECE_CYLINDER, _) => {
                        let (o, dist_sq) = cylinder(s, p, r);
                        if o < -hk {
                            // Deep in this piece: certainly in.
                            t.covered += unit;
                            continue 'child;
                        }
                        f = f.min(o);
                        capsule = capsule.min(dist_sq);
                        if o <= hk || (!leaf && dist_sq < r_sq) {
                            buf.push(piece);
                        }
                    }
                    (PIECE_JOINT, Some(u2)) => {
                        let o = joint(s, s.u, u2, p, r);
                        if o < -hk {
                            t.covered += unit;
                            continue 'child;
                        }
                        f = f.min(o);
                        if o <= hk {
                            buf.push(piece);
                        }
                    }
                    (kind, _) => {
                        let e = if kind == PIECE_END_A { s.a } else { s.b };
                        if (p - e).length_squared() <= near_sq {
                            near_end = true;
                            if !leaf {
                                buf.push(piece);
                            }
                        }
                    }
                }
            }
            if f > hk {
                continue;
            }
            if capsule < deep_sq && !near_end {
                t.covered += unit;
                continue;
            }
            if leaf {
                let q = jittered(gc, ck);
                t.uncertain += 1;
                t.covered += buf.iter().any(|&piece| self.o(piece, q) <= 0.0) as u64;
            } else {
                self.children(gc, level, buf, rest, t);
            }
        }
    }
}

/// Pushes `(cell, piece)` for every uncertain cell of the block at `base`
/// whose centre lies within `reach` of `v`.
fn near_pairs(
    v: Vec3,
    reach: Real,
    base: [i64; 3],
    c: Real,
    state: &[CellState],
    piece: u32,
    pairs: &mut Vec<(u32, u32)>,
) {
    if let Some(range) = cell_range(v - reach, v + reach, base, c) {
        scan(range, base, c, ball_rows(v, reach), |i, p| {
            if state[i] == CellState::Uncertain && (p - v).length_squared() <= reach * reach {
                pairs.push((i as u32, piece));
            }
        });
    }
}

/// `o` of the cylinder of `s` at `p`, and the squared distance from `p` to
/// the segment (both valid everywhere).
#[inline(always)]
fn cylinder(s: &Seg, p: Vec3, r: Real) -> (Real, Real) {
    let d = p - s.a;
    let t = d.dot(s.ab) * s.inv_len_sq;
    let beyond = (-t * s.len).max((t - 1.0) * s.len);
    let e = d - s.ab * t.clamp(0.0, 1.0);
    let dist_sq = e.length_squared();
    ((dist_sq.sqrt() - r).max(beyond), dist_sq)
}

/// `o` of the joint at the end `b` of `s` (incoming direction `u1`),
/// turning to direction `u2`, at `p`.
#[inline(always)]
fn joint(s: &Seg, u1: Vec3, u2: Vec3, p: Vec3, r: Real) -> Real {
    let d = p - s.b;
    (d.length() - r).max(-d.dot(u1)).max(d.dot(u2))
}

/// What the certificates say about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CellState {
    /// Wholly outside the tubes.
    Out,
    /// Wholly inside the tubes.
    In,
    /// Possibly cut by the tubes' surface.
    Uncertain,
}

/// The sample point of lattice cell `g`: a fixed pseudo-random position
/// inside the cell (a hash of its lattice index).
#[inline]
fn jittered(g: [i64; 3], c: Real) -> Vec3 {
    fn mix(mut z: u64) -> u64 {
        // splitmix64's finaliser.
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    let mut h = mix(g[0] as u64 ^ 0x9e37_79b9_7f4a_7c15);
    h = mix(h ^ g[1] as u64);
    h = mix(h ^ g[2] as u64);
    let unit = |k: u64| (mix(h.wrapping_add(k)) >> 11) as Real / (1u64 << 53) as Real;
    Vec3::new(
        (g[0] as Real + unit(1)) * c,
        (g[1] as Real + unit(2)) * c,
        (g[2] as Real + unit(3)) * c,
    )
}

/// Per-thread buffers of the coverage estimator.
struct Scratch {
    /// Candidate segments of the block.
    cands: Vec<usize>,
    /// `F` per cell.
    f: Vec<Real>,
    /// Squared distance to the nearest segment per cell (capsule test).
    capsule: Vec<Real>,
    /// Whether a cell centre is within `r + h` of a path's end point.
    near_end: Vec<bool>,
    /// Certificate per cell.
    state: Vec<CellState>,
    /// (cell, piece id) pairs of the uncertain cells.
    pairs: Vec<(u32, u32)>,
    /// Start of each cell's pieces in `pieces` (`BLOCK_CELLS + 1` entries).
    offsets: Vec<u32>,
    /// Fill positions while bucketing.
    cursor: Vec<u32>,
    /// Piece ids of the uncertain cells, bucketed by cell.
    pieces: Vec<u32>,
    /// Piece lists of the sub-cells, one per refinement level.
    levels: Vec<Vec<u32>>,
}

impl Scratch {
    fn new() -> Self {
        Self {
            cands: Vec::new(),
            f: vec![Real::INFINITY; BLOCK_CELLS],
            capsule: vec![Real::INFINITY; BLOCK_CELLS],
            near_end: vec![false; BLOCK_CELLS],
            state: vec![CellState::Out; BLOCK_CELLS],
            pairs: Vec::new(),
            offsets: vec![0; BLOCK_CELLS + 1],
            cursor: vec![0; BLOCK_CELLS],
            pieces: Vec::new(),
            levels: (0..MAX_COVERAGE_REFINE).map(|_| Vec::new()).collect(),
        }
    }
}

/// Block-relative cell index ranges (inclusive) of the lattice cells of the
/// block at lattice index `base` whose centres lie in `[lo, hi]`, or `None`.
#[inline]
fn cell_range(lo: Vec3, hi: Vec3, base: [i64; 3], c: Real) -> Option<[(usize, usize); 3]> {
    let b = BLOCK as i64;
    let mut range = [(0usize, 0usize); 3];
    for a in 0..3 {
        let first = ((lo[a] / c - 0.5).ceil() as i64).max(base[a]);
        let last = ((hi[a] / c - 0.5).floor() as i64).min(base[a] + b - 1);
        if first > last {
            return None;
        }
        range[a] = ((first - base[a]) as usize, (last - base[a]) as usize);
    }
    Some(range)
}

/// Calls `visit(cell index in block, cell centre)` for every cell in
/// `range` whose centre, on its row along x at `(y, z)`, lies in the
/// interval `rows(y, z)` (`None`: none of the row).
#[inline]
fn scan(
    range: [(usize, usize); 3],
    base: [i64; 3],
    c: Real,
    rows: impl Fn(Real, Real) -> Option<(Real, Real)>,
    mut visit: impl FnMut(usize, Vec3),
) {
    // Widening of the row intervals against rounding: the visitor checks
    // each cell exactly, so this costs time only.
    const PAD: Real = 1e-7;
    let centre = |a: usize, i: usize| (base[a] + i as i64) as Real * c + 0.5 * c;
    let (x0, x1) = (range[0].0 as Real, range[0].1 as Real);
    for z in range[2].0..=range[2].1 {
        let pz = centre(2, z);
        for y in range[1].0..=range[1].1 {
            let py = centre(1, y);
            let Some((lo, hi)) = rows(py, pz) else {
                continue;
            };
            // Block-relative indices of the first and last centre inside
            // (clamped before rounding, so the values stay small).
            let bx = base[0] as Real;
            let first = ceil_small(((lo - PAD) / c - 0.5 - bx).clamp(x0 - 1.0, x1 + 1.0)).max(x0);
            let last = floor_small(((hi + PAD) / c - 0.5 - bx).clamp(x0 - 1.0, x1 + 1.0)).min(x1);
            if first > last {
                continue;
            }
            let row = (z * BLOCK + y) * BLOCK;
            for x in first as usize..=last as usize {
                visit(row + x, Vec3::new(centre(0, x), py, pz));
            }
        }
    }
}

/// `x.floor()` for `|x|` well below 2⁶³, without a libm call.
#[inline(always)]
fn floor_small(x: Real) -> Real {
    let t = x as i64 as Real;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()` for `|x|` well below 2⁶³, without a libm call.
#[inline(always)]
fn ceil_small(x: Real) -> Real {
    -floor_small(-x)
}

/// Below this a direction component counts as zero for row clipping.
const TINY: Real = 1e-12;

/// Narrows `[lo, hi]` to the `x` with `alpha + beta·x ≤ bound`.
#[inline]
fn clip_linear(
    (lo, hi): (Real, Real),
    alpha: Real,
    beta: Real,
    bound: Real,
) -> Option<(Real, Real)> {
    if beta.abs() < TINY {
        return (alpha <= bound).then_some((lo, hi));
    }
    let x = (bound - alpha) / beta;
    let (lo, hi) = if beta > 0.0 {
        (lo, hi.min(x))
    } else {
        (lo.max(x), hi)
    };
    (lo <= hi).then_some((lo, hi))
}

/// Row intervals of the points within `reach` of the line of `s` and at
/// most `slack` beyond its flat ends: a superset of where
/// [`cylinder`] answers.
#[inline]
fn cylinder_rows(
    s: &Seg,
    reach: Real,
    slack: Real,
) -> impl Fn(Real, Real) -> Option<(Real, Real)> + '_ {
    let u = s.ab / s.len;
    move |py, pz| {
        // p(x) = (x, py, pz); w = p(0) − a.
        let w = Vec3::new(-s.a.x, py - s.a.y, pz - s.a.z);
        let wu = w.dot(u);
        // |P(w + x·ex)|² ≤ reach², P projecting out u.
        let qa = 1.0 - u.x * u.x;
        let qb = w.x - wu * u.x;
        let qc = w.length_squared() - wu * wu - reach * reach;
        let iv = if qa < TINY {
            if qc > 0.0 {
                return None;
            }
            (Real::NEG_INFINITY, Real::INFINITY)
        } else {
            let disc = qb * qb - qa * qc;
            if disc < 0.0 {
                return None;
            }
            let sq = disc.sqrt();
            ((-qb - sq) / qa, (-qb + sq) / qa)
        };
        // Axial position s(x) = wu + x·u.x within [−slack, len + slack].
        let iv = clip_linear(iv, -wu, -u.x, slack)?;
        clip_linear(iv, wu, u.x, s.len + slack)
    }
}

/// Row intervals of the points within `reach` of the end `b` of `s` and
/// at most `slack` outside the joint's two planes: a superset of where
/// [`joint`] answers.
#[inline]
fn joint_rows(
    s: &Seg,
    u2: Vec3,
    reach: Real,
    slack: Real,
) -> impl Fn(Real, Real) -> Option<(Real, Real)> + '_ {
    let u1 = s.ab / s.len;
    let ball = ball_rows(s.b, reach);
    move |py, pz| {
        let iv = ball(py, pz)?;
        // d(x) = p(x) − b = (x − b.x, py − b.y, pz − b.z).
        let (dy, dz) = (py - s.b.y, pz - s.b.z);
        let d1 = dy * u1.y + dz * u1.z - s.b.x * u1.x;
        let d2 = dy * u2.y + dz * u2.z - s.b.x * u2.x;
        // −d·u1 ≤ slack and d·u2 ≤ slack.
        let iv = clip_linear(iv, -d1, -u1.x, slack)?;
        clip_linear(iv, d2, u2.x, slack)
    }
}

/// Row intervals of the ball of radius `reach` around `v`.
#[inline]
fn ball_rows(v: Vec3, reach: Real) -> impl Fn(Real, Real) -> Option<(Real, Real)> {
    move |py, pz| {
        let rest = reach * reach - (py - v.y).powi(2) - (pz - v.z).powi(2);
        (rest >= 0.0).then(|| {
            let half = rest.sqrt();
            (v.x - half, v.x + half)
        })
    }
}

/// Marks the cells whose centres lie within `reach` of `v`.
fn mark_near(v: Vec3, reach: Real, base: [i64; 3], c: Real, near: &mut [bool]) {
    if let Some(range) = cell_range(v - reach, v + reach, base, c) {
        scan(range, base, c, ball_rows(v, reach), |i, p| {
            if (p - v).length_squared() <= reach * reach {
                near[i] = true;
            }
        });
    }
}

#[cfg(test)]
mod tests;
