//! Principal stress directions of symmetric 2×2 and 3×3 stress tensors.
//!
//! The 2-D case has the textbook closed form; the 3-D case uses the cyclic
//! Jacobi eigenvalue method (rotations that zero one off-diagonal entry at a
//! time), which is short, unconditionally convergent for symmetric matrices
//! and accurate to rounding even for repeated eigenvalues, where closed forms
//! for cubic roots lose their eigenvectors. Tested against faer's dense
//! self-adjoint eigen-decomposition.

use crate::{Real, Vec3};

/// Unit direction of the plane stress principal stress of largest magnitude
/// of `[σx, σy, τxy]`, in the XY plane; `+x` for a zero tensor.
pub fn principal_direction_2d([sx, sy, t]: [Real; 3]) -> Vec3 {
    let centre = (sx + sy) / 2.0;
    let radius = ((sx - sy) / 2.0).hypot(t);
    if radius == 0.0 {
        // Isotropic (or zero) stress: every direction is principal.
        return Vec3::X;
    }
    let theta1 = 0.5 * (2.0 * t).atan2(sx - sy);
    let theta = if (centre + radius).abs() >= (centre - radius).abs() {
        theta1
    } else {
        theta1 + std::f64::consts::FRAC_PI_2
    };
    Vec3::new(theta.cos(), theta.sin(), 0.0)
}

/// Eigenvalues and unit eigenvectors (as columns, `vectors[k]` belongs to
/// `values[k]`) of a symmetric 3×3 matrix, by cyclic Jacobi rotations.
pub fn symmetric_eigen_3x3(a: [[Real; 3]; 3]) -> ([Real; 3], [Vec3; 3]) {
    let mut m = a;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale = m.iter().flatten().fold(0.0 as Real, |s, x| s.max(x.abs()));
    if scale > 0.0 {
        for _sweep in 0..32 {
            let off = m[0][1].abs() + m[0][2].abs() + m[1][2].abs();
            if off <= Real::EPSILON * 1e-3 * scale {
                break;
            }
            for (p, q) in [(0, 1), (0, 2), (1, 2)] {
                if m[p][q] == 0.0 {
                    continue;
                }
                // Rotation angle that annihilates m[p][q] (Numerical Recipes'
                // stable form with t = tan θ of the smaller root).
                let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // m ← Jᵀ·m·J with J the rotation in the (p, q) plane.
                for row in &mut m {
                    let (mkp, mkq) = (row[p], row[q]);
                    row[p] = c * mkp - s * mkq;
                    row[q] = s * mkp + c * mkq;
                }
                let (rp, rq) = (m[p], m[q]);
                m[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
                m[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
                for row in &mut v {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let values = [m[0][0], m[1][1], m[2][2]];
    let vectors = [0, 1, 2].map(|k| Vec3::new(v[0][k], v[1][k], v[2][k]).normalize());
    (values, vectors)
}

/// Unit direction of the principal stress of largest magnitude of a 3-D
/// stress in Voigt order `[σxx, σyy, σzz, τxy, τyz, τzx]`; `+x` for a zero
/// tensor. Ties in magnitude go to the lower eigenvector index, which is
/// deterministic.
pub fn principal_direction_3d(s: [Real; 6]) -> Vec3 {
    let a = [[s[0], s[3], s[5]], [s[3], s[1], s[4]], [s[5], s[4], s[2]]];
    if a.iter().flatten().all(|&x| x == 0.0) {
        return Vec3::X;
    }
    let (values, vectors) = symmetric_eigen_3x3(a);
    let mut best = 0;
    for k in 1..3 {
        if values[k].abs() > values[best].abs() {
            best = k;
        }
    }
    vectors[best]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parallel(a: Vec3, b: Vec3) -> bool {
        (a.dot(b).abs() - 1.0).abs() < 1e-10
    }

    #[test]
    fn known_2d_states() {
        assert!(parallel(principal_direction_2d([-5.0, 1.0, 0.0]), Vec3::X));
        assert!(parallel(principal_direction_2d([1.0, -5.0, 0.0]), Vec3::Y));
        // Pure shear: ±45°; the positive principal stress τ is at +45°.
        let d = principal_direction_2d([0.0, 0.0, 2.0]);
        assert!(parallel(d, Vec3::new(1.0, 1.0, 0.0).normalize()), "{d}");
        assert_eq!(principal_direction_2d([0.0; 3]), Vec3::X);
        // A rotated uniaxial stress σ along angle φ.
        for phi in [0.1, 0.7, 1.3, 2.9] {
            let (c, s) = (Real::cos(phi), Real::sin(phi));
            let sigma = -3.0;
            let d = principal_direction_2d([sigma * c * c, sigma * s * s, sigma * c * s]);
            assert!(parallel(d, Vec3::new(c, s, 0.0)), "{phi}: {d}");
        }
    }

    #[test]
    fn known_3d_states() {
        // Uniaxial along an arbitrary unit axis n: σ = s·n·nᵀ.
        let n = Vec3::new(0.3, -0.5, 0.81).normalize();
        let s = 2.5;
        let voigt = [
            s * n.x * n.x,
            s * n.y * n.y,
            s * n.z * n.z,
            s * n.x * n.y,
            s * n.y * n.z,
            s * n.z * n.x,
        ];
        assert!(parallel(principal_direction_3d(voigt), n));
        // Shear τyz alone: principal axes (0, 1, ±1)/√2; the largest
        // magnitudes tie, either is right.
        let d = principal_direction_3d([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert!(
            d.x.abs() < 1e-12 && (d.y.abs() - d.z.abs()).abs() < 1e-12,
            "{d}"
        );
        // Compression dominates tension: picks the largest |σ|.
        let d = principal_direction_3d([1.0, 2.0, -7.0, 0.0, 0.0, 0.0]);
        assert!(parallel(d, Vec3::Z));
        assert_eq!(principal_direction_3d([0.0; 6]), Vec3::X);
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // matrix index form
    fn jacobi_agrees_with_faer_on_random_matrices() {
        use faer::Mat;
        // A deterministic pseudo-random sequence (no rand in the library).
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as Real / (1u64 << 53) as Real * 2.0 - 1.0
        };
        for case in 0..500 {
            let mut a = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in i..3 {
                    let v = next() * 10.0;
                    a[i][j] = v;
                    a[j][i] = v;
                }
            }
            if case % 50 == 0 {
                // Repeated eigenvalues.
                a = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, -1.0]];
            }
            let (values, vectors) = symmetric_eigen_3x3(a);
            let m = Mat::<Real>::from_fn(3, 3, |i, j| a[i][j]);
            let eig = m.self_adjoint_eigen(faer::Side::Lower).unwrap();
            let mut want: Vec<Real> = (0..3).map(|k| eig.S()[k]).collect();
            let mut got = values.to_vec();
            want.sort_by(Real::total_cmp);
            got.sort_by(Real::total_cmp);
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() < 1e-12 * 10.0,
                    "case {case}: {got:?} {want:?}"
                );
            }
            // A·v = λ·v and orthonormal vectors.
            for k in 0..3 {
                let v = vectors[k];
                let av = Vec3::new(
                    a[0][0] * v.x + a[0][1] * v.y + a[0][2] * v.z,
                    a[1][0] * v.x + a[1][1] * v.y + a[1][2] * v.z,
                    a[2][0] * v.x + a[2][1] * v.y + a[2][2] * v.z,
                );
                assert!((av - v * values[k]).length() < 1e-11, "case {case}");
                for l in 0..k {
                    assert!(v.dot(vectors[l]).abs() < 1e-12);
                }
            }
        }
    }
}
