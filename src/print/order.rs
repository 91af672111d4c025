//! Print order of planar plans: paths grouped into layers by Z, layers
//! ascending (paper, section 4.2), and within a layer an order and a
//! direction for every path that keep the travel between paths short.
//!
//! # Layers
//!
//! A path is *planar* when its points' Z spread (max − min) is at most
//! [`OrderOptions::planar_tolerance`]; paths from planar orientation fields
//! have constant Z up to ~1e-9 mm. Any other path makes the plan non-planar
//! and [`order`] refuses it ([`OrderError::NonPlanar`]). Planar paths are
//! sorted by their mean Z and cut into layers wherever a path's Z lies more
//! than [`OrderOptions::layer_tolerance`] above the *first* (lowest) Z of the
//! layer being built, so a slow drift cannot chain layers together.
//!
//! # Travel within a layer
//!
//! Paths are bi-directional: a road may be printed from either end. The
//! order is an open tour over paths, starting where the previous layer
//! ended (the first layer starts at [`OrderOptions::start`], or, without
//! one, at the start of the layer's first path in input order):
//!
//! 1. **Greedy nearest end**: from the current nozzle position, print next
//!    the unprinted path with the nearest end, starting at that end
//!    (ties: the lower input index, then its first point).
//! 2. **2-opt**: reverse a run of consecutive paths (which also flips each
//!    path's direction) when that shortens the tour; with a run of one path
//!    this is a direction flip. Only the two travels at the run's ends
//!    change, so a move is evaluated in O(1).
//! 3. **Or-opt**: move a single path, in either direction, to another place
//!    in the tour when that shortens it.
//!
//! Steps 2 and 3 repeat until neither improves by more than 1e-9 mm or
//! [`OrderOptions::max_evaluations`] move evaluations have been spent in
//! the layer (the work bound; [`Ordering::budget_exhausted`] says whether
//! it was reached). Finally, if a layer's tour came out longer than the
//! layer in input order (input directions), the input order is kept, so the
//! result is **never worse than the input order** (layered the same way).
//!
//! Everything is deterministic: no randomness, ties broken by index.

use crate::{DepositionPath, Real, Vec3};
use thiserror::Error;

/// Settings of [`order`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrderOptions {
    /// Largest Z spread within one path (mm) for it to count as planar.
    /// Default 1e-3 mm: the resolution G-code coordinates are written at.
    pub planar_tolerance: Real,
    /// Paths whose Z lies within this distance (mm) of a layer's lowest Z
    /// belong to that layer. Default 1e-3 mm; layers of a VDPG plan are
    /// `d_sep·sin 60°` (0.61 mm at Table 1) apart.
    pub layer_tolerance: Real,
    /// Where the nozzle is before the first path; `None`: the first
    /// layer's tour starts at its first path (in input order).
    pub start: Option<Vec3>,
    /// Bound on 2-opt and Or-opt move evaluations per layer. Default
    /// 200 million (about a second per layer at most on a laptop core;
    /// a layer of the MBB case needs a few million).
    pub max_evaluations: u64,
    /// Whether to run 2-opt / Or-opt after the greedy tour (`false` keeps
    /// the greedy tour; for comparisons).
    pub improve: bool,
}

impl Default for OrderOptions {
    fn default() -> Self {
        Self {
            planar_tolerance: 1e-3,
            layer_tolerance: 1e-3,
            start: None,
            max_evaluations: 200_000_000,
            improve: true,
        }
    }
}

/// One path in print order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OrderedPath {
    /// Index of the path in the input.
    pub index: usize,
    /// Whether the path is printed from its last point to its first.
    pub reversed: bool,
}

/// One layer: its Z and its paths in print order.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Mean Z of the layer's paths (mm, input coordinates).
    pub z: Real,
    /// Paths in print order.
    pub paths: Vec<OrderedPath>,
}

/// Travel figures of a print order.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Travel {
    /// Total length of the straight moves from each path's end to the next
    /// path's start (mm), layer changes included, Z included; the move from
    /// [`OrderOptions::start`] to the first path is included when a start
    /// is given.
    pub length: Real,
    /// Number of those moves longer than 1e-9 mm.
    pub count: usize,
}

/// The result of [`order`].
#[derive(Debug, Clone, PartialEq)]
pub struct Ordering {
    /// Layers in ascending Z.
    pub layers: Vec<Layer>,
    /// Travel of this order.
    pub travel: Travel,
    /// Travel of the input order, layered the same way (layers ascending,
    /// paths in input order and direction within a layer).
    pub input_travel: Travel,
    /// Travel of the greedy tours before improvement.
    pub greedy_travel: Travel,
    /// Whether some layer stopped improving because the evaluation budget
    /// ran out.
    pub budget_exhausted: bool,
    /// Paths with fewer than two points, left out of the order.
    pub skipped: Vec<usize>,
}

impl Ordering {
    /// Layer index (0-based, ascending Z) of each of `n` input paths; −1
    /// for a path in no layer (skipped, or `n` larger than the input).
    pub fn layer_indices(&self, n: usize) -> Vec<i64> {
        let mut out = vec![-1; n];
        for (k, l) in self.layers.iter().enumerate() {
            for p in &l.paths {
                if let Some(slot) = out.get_mut(p.index) {
                    *slot = k as i64;
                }
            }
        }
        out
    }

    /// The paths in print order, layer after layer.
    pub fn sequence(&self) -> impl Iterator<Item = OrderedPath> + '_ {
        self.layers.iter().flat_map(|l| l.paths.iter().copied())
    }
}

/// Why [`order`] refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum OrderError {
    /// A path's Z varies by more than the planar tolerance: the plan is not
    /// a stack of flat layers.
    #[error(
        "path {path} is not planar: its Z varies from {z_min:.4} to {z_max:.4} mm \
         (tolerance {tolerance} mm), so the plan is not a stack of flat layers"
    )]
    NonPlanar {
        /// Index of the path.
        path: usize,
        /// Lowest Z of the path.
        z_min: Real,
        /// Highest Z of the path.
        z_max: Real,
        /// The planar tolerance.
        tolerance: Real,
    },
    /// A path point has a NaN or infinite coordinate.
    #[error("path {path}, point {point} is not finite")]
    NonFinite {
        /// Index of the path.
        path: usize,
        /// Index of the point.
        point: usize,
    },
    /// An option is negative or not finite.
    #[error("order option {name} must be a finite number >= 0, got {}", crate::model::Num(*.value))]
    BadOption {
        /// Option name.
        name: &'static str,
        /// The value given.
        value: Real,
    },
}

/// Groups `paths` into layers and orders them (see the module docs).
pub fn order(paths: &[DepositionPath], opts: &OrderOptions) -> Result<Ordering, OrderError> {
    for (name, value) in [
        ("planar_tolerance", opts.planar_tolerance),
        ("layer_tolerance", opts.layer_tolerance),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(OrderError::BadOption { name, value });
        }
    }
    if let Some(s) = opts.start {
        if !s.is_finite() {
            return Err(OrderError::BadOption {
                name: "start",
                value: Real::NAN,
            });
        }
    }
    let mut skipped = Vec::new();
    let mut planar: Vec<(Real, usize)> = Vec::with_capacity(paths.len());
    for (i, p) in paths.iter().enumerate() {
        if let Some(point) = p.iter().position(|q| !q.is_finite()) {
            return Err(OrderError::NonFinite { path: i, point });
        }
        if p.len() < 2 {
            skipped.push(i);
            continue;
        }
        let (lo, hi) = p
            .iter()
            .fold((Real::INFINITY, Real::NEG_INFINITY), |(l, h), q| {
                (l.min(q.z), h.max(q.z))
            });
        if hi - lo > opts.planar_tolerance {
            return Err(OrderError::NonPlanar {
                path: i,
                z_min: lo,
                z_max: hi,
                tolerance: opts.planar_tolerance,
            });
        }
        let mean = p.iter().map(|q| q.z).sum::<Real>() / p.len() as Real;
        planar.push((mean, i));
    }
    // Stable by Z then index, so equal Z keeps input order.
    planar.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));

    let mut groups: Vec<Vec<(Real, usize)>> = Vec::new();
    for &(z, i) in &planar {
        match groups.last_mut() {
            Some(g) if z - g[0].0 <= opts.layer_tolerance => g.push((z, i)),
            _ => groups.push(vec![(z, i)]),
        }
    }

    let mut layers = Vec::with_capacity(groups.len());
    let mut input_layers = Vec::with_capacity(groups.len());
    let mut budget_exhausted = false;
    let mut pos = opts.start;
    let mut input_pos = opts.start;
    let mut greedy_pos = opts.start;
    let (mut travel, mut input_travel, mut greedy_travel) =
        (Travel::default(), Travel::default(), Travel::default());
    for g in groups {
        let z = g.iter().map(|e| e.0).sum::<Real>() / g.len() as Real;
        let mut members: Vec<usize> = g.iter().map(|e| e.1).collect();
        members.sort_unstable();
        let input: Vec<OrderedPath> = members
            .iter()
            .map(|&index| OrderedPath {
                index,
                reversed: false,
            })
            .collect();
        // The input baseline continues from where the input order ended.
        add_travel(&mut input_travel, paths, input_pos, &input);
        input_pos = input.last().map(|&o| end(paths, o));

        // The greedy tour of this layer starts where the nozzle is (the
        // layer's first input path when nothing came before); the
        // improvement keeps a free start when nothing came before.
        let greedy = greedy_tour(paths, &members, pos);
        add_travel(&mut greedy_travel, paths, greedy_pos, &greedy);
        greedy_pos = greedy.last().map(|&o| end(paths, o));

        let mut tour = greedy;
        if opts.improve {
            let mut budget = opts.max_evaluations;
            improve(paths, &mut tour, pos, &mut budget);
            budget_exhausted |= budget == 0;
        }
        // Never worse than the input order of this layer from here.
        let cost = |seq: &[OrderedPath]| {
            let mut t = Travel::default();
            add_travel(&mut t, paths, pos, seq);
            t.length
        };
        if cost(&input) < cost(&tour) {
            tour = input.clone();
        }
        add_travel(&mut travel, paths, pos, &tour);
        pos = tour.last().map(|&o| end(paths, o));
        layers.push(Layer { z, paths: tour });
        input_layers.push(Layer { z, paths: input });
    }
    // Layer changes depend on where each layer ended, so compare the whole
    // print too: the input order wins if it is shorter overall.
    if input_travel.length < travel.length {
        layers = input_layers;
        travel = input_travel;
    }
    Ok(Ordering {
        layers,
        travel,
        input_travel,
        greedy_travel,
        budget_exhausted,
        skipped,
    })
}

/// Travel of printing `seq` (paths of `paths`) in this order from `start`.
pub fn travel_of(
    paths: &[Vec<Vec3>],
    start: Option<Vec3>,
    seq: impl IntoIterator<Item = OrderedPath>,
) -> Travel {
    let seq: Vec<OrderedPath> = seq.into_iter().collect();
    let mut t = Travel::default();
    add_travel(&mut t, paths, start, &seq);
    t
}

fn add_travel(t: &mut Travel, paths: &[DepositionPath], from: Option<Vec3>, seq: &[OrderedPath]) {
    let mut at = from;
    for &o in seq {
        let s = begin(paths, o);
        if let Some(a) = at {
            let d = a.distance(s);
            t.length += d;
            if d > 1e-9 {
                t.count += 1;
            }
        }
        at = Some(end(paths, o));
    }
}

fn begin(paths: &[DepositionPath], o: OrderedPath) -> Vec3 {
    let p = &paths[o.index];
    if o.reversed {
        p[p.len() - 1]
    } else {
        p[0]
    }
}

fn end(paths: &[DepositionPath], o: OrderedPath) -> Vec3 {
    let p = &paths[o.index];
    if o.reversed {
        p[0]
    } else {
        p[p.len() - 1]
    }
}

/// Greedy nearest-end tour over `members` (sorted indices) from `start`.
fn greedy_tour(
    paths: &[DepositionPath],
    members: &[usize],
    start: Option<Vec3>,
) -> Vec<OrderedPath> {
    let mut left: Vec<usize> = members.to_vec();
    let mut tour = Vec::with_capacity(left.len());
    let mut at = start.unwrap_or(paths[members[0]][0]);
    while !left.is_empty() {
        let mut best = (Real::INFINITY, 0usize, false);
        for (k, &i) in left.iter().enumerate() {
            let p = &paths[i];
            for (reversed, q) in [(false, p[0]), (true, p[p.len() - 1])] {
                let d = at.distance_squared(q);
                if d < best.0 {
                    best = (d, k, reversed);
                }
            }
        }
        let index = left.remove(best.1);
        let o = OrderedPath {
            index,
            reversed: best.2,
        };
        at = end(paths, o);
        tour.push(o);
    }
    tour
}

/// Smallest improvement (mm) a move must bring.
const GAIN: Real = 1e-9;

/// 2-opt and Or-opt until no move improves or the budget is spent.
fn improve(
    paths: &[Vec<Vec3>],
    tour: &mut Vec<OrderedPath>,
    start: Option<Vec3>,
    budget: &mut u64,
) {
    loop {
        let a = two_opt(paths, tour, start, budget);
        let b = or_opt(paths, tour, start, budget);
        if !(a || b) || *budget == 0 {
            break;
        }
    }
}

/// One full 2-opt sweep (first improvement, repeated); whether it improved.
fn two_opt(
    paths: &[Vec<Vec3>],
    tour: &mut [OrderedPath],
    start: Option<Vec3>,
    budget: &mut u64,
) -> bool {
    let n = tour.len();
    let mut any = false;
    let mut improved = true;
    while improved {
        improved = false;
        for i in 0..n {
            // The position before the run (the start, or the previous end).
            let prev = if i == 0 {
                start
            } else {
                Some(end(paths, tour[i - 1]))
            };
            for j in i..n {
                if *budget == 0 {
                    return any;
                }
                *budget -= 1;
                let next = (j + 1 < n).then(|| begin(paths, tour[j + 1]));
                let (bi, ej) = (begin(paths, tour[i]), end(paths, tour[j]));
                let old =
                    prev.map_or(0.0, |p| p.distance(bi)) + next.map_or(0.0, |q| ej.distance(q));
                // Reversed run: starts at the old end of j, ends at the old
                // start of i.
                let new =
                    prev.map_or(0.0, |p| p.distance(ej)) + next.map_or(0.0, |q| bi.distance(q));
                if new < old - GAIN {
                    tour[i..=j].reverse();
                    for o in &mut tour[i..=j] {
                        o.reversed = !o.reversed;
                    }
                    improved = true;
                    any = true;
                    break;
                }
            }
        }
    }
    any
}

/// One Or-opt sweep: move single paths; whether it improved.
fn or_opt(
    paths: &[Vec<Vec3>],
    tour: &mut Vec<OrderedPath>,
    start: Option<Vec3>,
    budget: &mut u64,
) -> bool {
    let n = tour.len();
    if n < 2 {
        return false;
    }
    let mut any = false;
    let dist = |a: Option<Vec3>, b: Option<Vec3>| match (a, b) {
        (Some(a), Some(b)) => a.distance(b),
        _ => 0.0,
    };
    let mut i = 0;
    while i < n {
        let o = tour[i];
        let prev = if i == 0 {
            start
        } else {
            Some(end(paths, tour[i - 1]))
        };
        let next = (i + 1 < n).then(|| begin(paths, tour[i + 1]));
        let removal_gain =
            dist(prev, Some(begin(paths, o))) + dist(Some(end(paths, o)), next) - dist(prev, next);
        // Try every gap of the tour without `o`: gap k lies before rest[k].
        let rest: Vec<OrderedPath> = tour
            .iter()
            .enumerate()
            .filter(|&(k, _)| k != i)
            .map(|(_, &t)| t)
            .collect();
        let mut best: Option<(Real, usize, bool)> = None;
        for k in 0..=rest.len() {
            if k == i {
                continue; // its own place
            }
            if *budget == 0 {
                return any;
            }
            *budget -= 1;
            let a = if k == 0 {
                start
            } else {
                Some(end(paths, rest[k - 1]))
            };
            let b = (k < rest.len()).then(|| begin(paths, rest[k]));
            for reversed in [false, true] {
                let m = OrderedPath {
                    index: o.index,
                    reversed,
                };
                let add =
                    dist(a, Some(begin(paths, m))) + dist(Some(end(paths, m)), b) - dist(a, b);
                let gain = removal_gain - add;
                if gain > GAIN && best.is_none_or(|(g, _, _)| gain > g) {
                    best = Some((gain, k, reversed));
                }
            }
        }
        if let Some((_, k, reversed)) = best {
            let mut moved = rest;
            moved.insert(
                k,
                OrderedPath {
                    index: o.index,
                    reversed,
                },
            );
            *tour = moved;
            any = true;
        } else {
            i += 1;
        }
    }
    any
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(x0: Real, x1: Real, z: Real) -> Vec<Vec3> {
        vec![Vec3::new(x0, 0.0, z), Vec3::new(x1, 0.0, z)]
    }

    /// Brute-force optimum travel over all orders and directions.
    fn brute(paths: &[Vec<Vec3>], start: Option<Vec3>) -> Real {
        fn rec(
            paths: &[Vec<Vec3>],
            left: &mut Vec<usize>,
            at: Option<Vec3>,
            acc: Real,
            best: &mut Real,
        ) {
            if left.is_empty() {
                *best = best.min(acc);
                return;
            }
            for k in 0..left.len() {
                let i = left.remove(k);
                for reversed in [false, true] {
                    let o = OrderedPath { index: i, reversed };
                    let d = at.map_or(0.0, |a| a.distance(begin(paths, o)));
                    rec(paths, left, Some(end(paths, o)), acc + d, best);
                }
                left.insert(k, i);
            }
        }
        let mut best = Real::INFINITY;
        rec(
            paths,
            &mut (0..paths.len()).collect(),
            start,
            0.0,
            &mut best,
        );
        best
    }

    #[test]
    fn greedy_trap_is_fixed_by_improvement() {
        // From 0 the greedy tour takes the path at 1 first, then must come
        // back across the start to -2 and go out again to 6: travel
        // 1 + 3.5 + 8.5 = 13. Going left first costs 2.5 + 3 + 4.5 = 10.
        let paths = vec![seg(1.0, 1.5, 0.0), seg(-2.0, -2.5, 0.0), seg(6.0, 6.5, 0.0)];
        let start = Some(Vec3::ZERO);
        let greedy = order(
            &paths,
            &OrderOptions {
                start,
                improve: false,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            (greedy.travel.length - 13.0).abs() < 1e-12,
            "{:?}",
            greedy.travel
        );
        let best = order(
            &paths,
            &OrderOptions {
                start,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            (best.travel.length - 10.0).abs() < 1e-12,
            "{:?}",
            best.travel
        );
        assert!((brute(&paths, start) - 10.0).abs() < 1e-12);
        assert_eq!(best.greedy_travel, greedy.travel);
    }

    #[test]
    fn two_opt_alone_uncrosses_a_tour() {
        // Tour 0,1,2,3 with a crossing; reversing the run 1..=2 removes it.
        let paths = vec![
            seg(0.0, 1.0, 0.0),
            vec![Vec3::new(5.0, 3.0, 0.0), Vec3::new(6.0, 3.0, 0.0)],
            vec![Vec3::new(2.0, 3.0, 0.0), Vec3::new(3.0, 3.0, 0.0)],
            seg(7.0, 8.0, 0.0),
        ];
        let mut tour: Vec<OrderedPath> = (0..4)
            .map(|index| OrderedPath {
                index,
                reversed: false,
            })
            .collect();
        let before = travel_of(&paths, None, tour.clone()).length;
        let mut budget = u64::MAX;
        assert!(two_opt(&paths, &mut tour, None, &mut budget));
        let after = travel_of(&paths, None, tour.clone()).length;
        assert!(after < before - 1.0, "{before} -> {after}");
        assert!((after - brute(&paths, None)).abs() < 1e-9, "{after}");
    }

    fn lcg(seed: u64) -> impl FnMut() -> Real {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as Real / (1u64 << 53) as Real
        }
    }

    fn random_paths(seed: u64, n: usize, layers: usize) -> Vec<Vec<Vec3>> {
        let mut r = lcg(seed);
        (0..n)
            .map(|_| {
                let z = (r() * layers as Real).floor() * 0.6;
                let a = Vec3::new(r() * 50.0, r() * 20.0, z);
                let b = a + Vec3::new(r() * 10.0 - 5.0, r() * 10.0 - 5.0, 0.0);
                vec![a, (a + b) * 0.5, b]
            })
            .collect()
    }

    #[test]
    fn never_worse_than_input_order_and_not_below_the_optimum() {
        for seed in 0..40 {
            let paths = random_paths(seed, 6, 1);
            let o = order(&paths, &OrderOptions::default()).unwrap();
            assert!(
                o.travel.length <= o.input_travel.length + 1e-9,
                "seed {seed}"
            );
            assert!(
                o.travel.length <= o.greedy_travel.length + 1e-9,
                "seed {seed}"
            );
            let input = travel_of(
                &paths,
                None,
                (0..paths.len()).map(|index| OrderedPath {
                    index,
                    reversed: false,
                }),
            );
            assert!((input.length - o.input_travel.length).abs() < 1e-9);
            // Free start: the optimum over all starts bounds it below.
            assert!(o.travel.length >= brute(&paths, None) - 1e-9, "seed {seed}");
        }
        for seed in 0..10 {
            let paths = random_paths(100 + seed, 120, 4);
            let o = order(&paths, &OrderOptions::default()).unwrap();
            assert!(o.travel.length <= o.input_travel.length + 1e-9);
            assert!(o.travel.length < o.greedy_travel.length + 1e-9);
            let n: usize = o.layers.iter().map(|l| l.paths.len()).sum();
            assert_eq!(n, 120);
        }
    }

    #[test]
    fn layers_ascend_and_every_path_appears_once() {
        let paths = random_paths(7, 200, 5);
        let o = order(&paths, &OrderOptions::default()).unwrap();
        assert_eq!(o.layers.len(), 5);
        assert!(o.layers.windows(2).all(|w| w[0].z < w[1].z));
        let mut seen: Vec<usize> = o.sequence().map(|p| p.index).collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..200).collect::<Vec<_>>());
        let idx = o.layer_indices(200);
        for (i, p) in paths.iter().enumerate() {
            assert!((o.layers[idx[i] as usize].z - p[0].z).abs() < 1e-12);
        }
        for l in &o.layers {
            for p in &l.paths {
                assert!((paths[p.index][0].z - l.z).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn deterministic() {
        let paths = random_paths(3, 150, 3);
        let a = order(&paths, &OrderOptions::default()).unwrap();
        let b = order(&paths, &OrderOptions::default()).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn budget_bounds_the_work() {
        let paths = random_paths(5, 100, 1);
        let o = order(
            &paths,
            &OrderOptions {
                max_evaluations: 10,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(o.budget_exhausted);
        assert!(o.travel.length <= o.input_travel.length + 1e-9);
    }

    #[test]
    fn non_planar_and_non_finite_paths_are_refused() {
        let paths = vec![
            seg(0.0, 1.0, 0.0),
            vec![Vec3::ZERO, Vec3::new(1.0, 0.0, 0.5)],
        ];
        let e = order(&paths, &OrderOptions::default()).unwrap_err();
        assert!(matches!(e, OrderError::NonPlanar { path: 1, .. }), "{e}");
        assert!(e.to_string().contains("not planar"));
        let paths = vec![vec![Vec3::ZERO, Vec3::new(Real::NAN, 0.0, 0.0)]];
        assert!(matches!(
            order(&paths, &OrderOptions::default()),
            Err(OrderError::NonFinite { path: 0, point: 1 })
        ));
        let e = order(
            &[],
            &OrderOptions {
                layer_tolerance: -1.0,
                ..Default::default()
            },
        );
        assert!(matches!(e, Err(OrderError::BadOption { .. })));
    }

    #[test]
    fn short_paths_are_skipped_and_empty_input_is_fine() {
        let paths = vec![vec![Vec3::ZERO], seg(0.0, 1.0, 0.0)];
        let o = order(&paths, &OrderOptions::default()).unwrap();
        assert_eq!(o.skipped, vec![0]);
        assert_eq!(o.sequence().count(), 1);
        let o = order(&[], &OrderOptions::default()).unwrap();
        assert!(o.layers.is_empty());
        assert_eq!(o.travel, Travel::default());
    }

    #[test]
    fn close_z_values_share_a_layer_but_do_not_chain() {
        let paths: Vec<_> = (0..5).map(|k| seg(0.0, 1.0, k as Real * 0.0006)).collect();
        let o = order(&paths, &OrderOptions::default()).unwrap();
        // 0, 0.0006 within 1e-3 of 0; 0.0012 starts a new layer, and so on.
        assert_eq!(o.layers.len(), 3);
    }
}
