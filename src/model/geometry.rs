//! Exact distances between points and segments, shared by the planner's
//! proximity checks and the metrics.

use crate::{Real, Vec3};

/// Squared distance from point `p` to segment `[a, b]` (a point if `a == b`).
#[inline]
pub fn point_segment_distance_sq(p: Vec3, a: Vec3, b: Vec3) -> Real {
    let ab = b - a;
    let len_sq = ab.length_squared();
    let t = if len_sq > 0.0 {
        ((p - a).dot(ab) / len_sq).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).length_squared()
}

/// Squared distance between segments `[p1, q1]` and `[p2, q2]`, exact
/// (Ericson, *Real-Time Collision Detection*, 5.1.9), including degenerate
/// segments of zero length and parallel segments.
#[inline]
pub fn segment_segment_distance_sq(p1: Vec3, q1: Vec3, p2: Vec3, q2: Vec3) -> Real {
    let (s, t) = closest_parameters(p1, q1, p2, q2);
    let c1 = p1 + (q1 - p1) * s;
    let c2 = p2 + (q2 - p2) * t;
    (c1 - c2).length_squared()
}

/// Parameters `(s, t)` in `[0, 1]²` of the closest points of two segments.
fn closest_parameters(p1: Vec3, q1: Vec3, p2: Vec3, q2: Vec3) -> (Real, Real) {
    const EPS: Real = 1e-300;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    if a <= EPS && e <= EPS {
        return (0.0, 0.0);
    }
    if a <= EPS {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(r);
    if e <= EPS {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(d2);
    let denom = a * e - b * b;
    let mut s = if denom > 0.0 {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

/// Length of a polyline.
pub fn polyline_length(points: &[Vec3]) -> Real {
    points.windows(2).map(|w| (w[1] - w[0]).length()).sum()
}

/// Distance in the plane from segment `[a, b]` to the box `[lo, hi]` (0 when
/// they meet).
pub fn segment_box_distance_2d(a: [Real; 2], b: [Real; 2], lo: [Real; 2], hi: [Real; 2]) -> Real {
    // Liang–Barsky: does the segment meet the box?
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0, 1.0);
    let mut meets = true;
    for k in 0..2 {
        if d[k] == 0.0 {
            if a[k] < lo[k] || a[k] > hi[k] {
                meets = false;
            }
        } else {
            let (u, v) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
            let (u, v) = (u.min(v), u.max(v));
            t0 = Real::max(t0, u);
            t1 = Real::min(t1, v);
        }
    }
    if meets && t0 <= t1 {
        return 0.0;
    }
    let point_box = |p: [Real; 2]| {
        let dx = (lo[0] - p[0]).max(p[0] - hi[0]).max(0.0);
        let dy = (lo[1] - p[1]).max(p[1] - hi[1]).max(0.0);
        dx.hypot(dy)
    };
    let point_segment = |p: [Real; 2]| {
        let len_sq = d[0] * d[0] + d[1] * d[1];
        let t = if len_sq > 0.0 {
            (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len_sq).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
    };
    let corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
    corners
        .iter()
        .map(|&c| point_segment(c))
        .chain([point_box(a), point_box(b)])
        .fold(Real::INFINITY, Real::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v() -> impl Strategy<Value = Vec3> {
        (-3.0..3.0f64, -3.0..3.0f64, -3.0..3.0f64).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    /// Brute force: the minimum over a dense sampling of both segments,
    /// refined by exact point-segment distances at each sample.
    fn brute(p1: Vec3, q1: Vec3, p2: Vec3, q2: Vec3) -> Real {
        let n = 400;
        let mut best = Real::INFINITY;
        for i in 0..=n {
            let t = i as Real / n as Real;
            best = best.min(point_segment_distance_sq(p1.lerp(q1, t), p2, q2));
            best = best.min(point_segment_distance_sq(p2.lerp(q2, t), p1, q1));
        }
        best.sqrt()
    }

    proptest! {
        #[test]
        fn segment_distance_matches_brute_force(p1 in v(), q1 in v(), p2 in v(), q2 in v()) {
            let exact = segment_segment_distance_sq(p1, q1, p2, q2).sqrt();
            let b = brute(p1, q1, p2, q2);
            // The exact value is a lower bound of any sample; sampling at
            // 1/400 of a segment of length ≤ 10.4 is within 0.013 of it.
            prop_assert!(exact <= b + 1e-9, "exact {exact} > brute {b}");
            prop_assert!(b - exact < 0.02, "exact {exact} brute {b}");
            // Symmetric.
            let swapped = segment_segment_distance_sq(p2, q2, p1, q1).sqrt();
            prop_assert!((swapped - exact).abs() < 1e-9);
        }

        #[test]
        fn parallel_and_collinear_segments(a in v(), d in v(), off in v(), t in -2.0..2.0f64) {
            // Second segment parallel to the first, shifted by `off`.
            let exact = segment_segment_distance_sq(a, a + d, a + off + d * t, a + off + d * (t + 0.5)).sqrt();
            let b = brute(a, a + d, a + off + d * t, a + off + d * (t + 0.5));
            prop_assert!(exact <= b + 1e-9 && b - exact < 0.03, "exact {exact} brute {b}");
        }
    }

    #[test]
    fn degenerate_segments_are_points() {
        let p = Vec3::new(1.0, 1.0, 0.0);
        assert_eq!(
            segment_segment_distance_sq(p, p, Vec3::ZERO, Vec3::X * 2.0),
            1.0
        );
        assert_eq!(segment_segment_distance_sq(p, p, p, p), 0.0);
        assert!(
            (polyline_length(&[Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0)]) - 2.0).abs() < 1e-15
        );
    }
}
