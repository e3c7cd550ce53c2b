//! Small `f32` quaternion and vector helpers on plain arrays.
//!
//! Quaternions are Hamilton, scalar first `[w, x, y, z]`. [`rotate`] applies `q` to a vector as
//! `q ⊗ v ⊗ q*`, so a sensor → world quaternion maps sensor-frame vectors into the world frame.
//! These helpers use only multiplications, additions and (rarely) a square root, so they are cheap
//! on a single-precision FPU; none of them panics, whatever the input.

/// A quaternion `[w, x, y, z]` (Hamilton, scalar first).
pub type Quat = [f32; 4];

/// The identity rotation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// Hamilton product `a ⊗ b` (apply `b` first, then `a`).
#[inline]
pub fn mul(a: &Quat, b: &Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Conjugate (the inverse of a unit quaternion).
#[inline]
pub fn conj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Rotates `v` by the unit quaternion `q` (`q ⊗ v ⊗ q*`).
#[inline]
pub fn rotate(q: &Quat, v: &[f32; 3]) -> [f32; 3] {
    // t = 2 u × v ; v' = v + w t + u × t
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let tx = 2.0 * (y * v[2] - z * v[1]);
    let ty = 2.0 * (z * v[0] - x * v[2]);
    let tz = 2.0 * (x * v[1] - y * v[0]);
    [
        v[0] + w * tx + (y * tz - z * ty),
        v[1] + w * ty + (z * tx - x * tz),
        v[2] + w * tz + (x * ty - y * tx),
    ]
}

/// Rotates `v` by the inverse of the unit quaternion `q` (`q* ⊗ v ⊗ q`).
#[inline]
pub fn rotate_inv(q: &Quat, v: &[f32; 3]) -> [f32; 3] {
    rotate(&conj(q), v)
}

/// `1/sqrt(x)` for `x > 0` by a bit-level first guess and three Newton steps (relative error
/// below 1e-7). Returns `0.0` for `x <= 0` or non-finite `x`, so callers never divide by zero.
#[inline]
pub fn inv_sqrt(x: f32) -> f32 {
    if x.is_nan() || x <= 0.0 || x.is_infinite() {
        return 0.0;
    }
    let half = 0.5 * x;
    let mut y = f32::from_bits(0x5f37_59df_u32.wrapping_sub(x.to_bits() >> 1));
    y *= 1.5 - half * y * y;
    y *= 1.5 - half * y * y;
    y *= 1.5 - half * y * y;
    y
}

/// `sqrt(x)` for `x >= 0` (0 for negative or non-finite input), via [`inv_sqrt`].
#[inline]
pub fn sqrt(x: f32) -> f32 {
    x * inv_sqrt(x)
}

/// Normalises a quaternion; a zero or non-finite quaternion becomes the identity.
#[inline]
pub fn normalize(q: &Quat) -> Quat {
    let n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let d = n2 - 1.0;
    if f32::abs(d) < 1e-4 {
        // Nearly unit (a renormalisation after a small rotation, the per-sample case): one
        // Newton step from 1, `1/√n² ≈ 1 − d/2`, off by 3d²/8 < 4e-9 — below f32 resolution —
        // instead of the three dependent steps of `inv_sqrt`.
        let s = 1.0 - 0.5 * d;
        return [q[0] * s, q[1] * s, q[2] * s, q[3] * s];
    }
    let s = inv_sqrt(n2);
    if s == 0.0 {
        return IDENTITY;
    }
    [q[0] * s, q[1] * s, q[2] * s, q[3] * s]
}

/// Squared Euclidean norm of a 3-vector.
#[inline]
pub fn norm2(v: &[f32; 3]) -> f32 {
    v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
}

/// Dot product of two 3-vectors.
#[inline]
pub fn dot(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product `a × b`.
#[inline]
pub fn cross(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The unit quaternion of the rotation vector `rv` (axis × angle, rad).
///
/// Uses a Taylor series below 0.5 rad (error < 1e-7) and `sinf`/`cosf` above, so the common
/// per-sample case costs no trigonometric call.
#[inline]
pub fn from_rotation_vector(rv: &[f32; 3]) -> Quat {
    let th2 = norm2(rv);
    let (c, s) = if th2 < 0.25 {
        // cos(θ/2) and sin(θ/2)/θ by their series in θ².
        // Multiplications by the reciprocals: a division per term would sit in every
        // sample's dependency chain.
        let c = 1.0 - th2 * (1.0 / 8.0) + th2 * th2 * (1.0 / 384.0);
        let s = 0.5 - th2 * (1.0 / 48.0) + th2 * th2 * (1.0 / 3840.0);
        (c, s)
    } else {
        let th = sqrt(th2);
        let half = 0.5 * th;
        (libm::cosf(half), libm::sinf(half) / th)
    };
    [c, s * rv[0], s * rv[1], s * rv[2]]
}

/// Rotation angle of a unit quaternion in radians, in `[0, π]`.
#[inline]
pub fn angle(q: &Quat) -> f32 {
    let v = sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    2.0 * libm::atan2f(v, f32::abs(q[0]))
}

/// Heading (rotation about world z) of a sensor → world quaternion, in `(-π, π]`: the yaw of the
/// Z-Y-X decomposition.
#[inline]
pub fn yaw(q: &Quat) -> f32 {
    libm::atan2f(
        2.0 * (q[0] * q[3] + q[1] * q[2]),
        1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]),
    )
}

/// Rotation about world z by `angle_rad` as a quaternion.
#[inline]
pub fn from_yaw(angle_rad: f32) -> Quat {
    let h = 0.5 * angle_rad;
    [libm::cosf(h), 0.0, 0.0, libm::sinf(h)]
}

/// Wraps an angle into `[-π, π]`.
#[inline]
pub fn wrap_pi(a: f32) -> f32 {
    use core::f32::consts::PI;
    if !a.is_finite() {
        return 0.0;
    }
    let mut a = a;
    if !(-PI..=PI).contains(&a) {
        a -= 2.0 * PI * libm::floorf((a + PI) / (2.0 * PI));
    }
    a
}

/// Whether all components are finite.
#[inline]
pub fn all_finite(v: &[f32; 3]) -> bool {
    v[0].is_finite() && v[1].is_finite() && v[2].is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inv_sqrt_is_accurate() {
        for &x in &[1e-6_f32, 0.01, 0.5, 1.0, 2.0, 96.2, 1e6] {
            let r = inv_sqrt(x) * libm::sqrtf(x);
            assert!((r - 1.0).abs() < 3e-7, "x={x} r={r}");
        }
        assert_eq!(inv_sqrt(0.0), 0.0);
        assert_eq!(inv_sqrt(-1.0), 0.0);
        assert_eq!(inv_sqrt(f32::NAN), 0.0);
        assert_eq!(inv_sqrt(f32::INFINITY), 0.0);
    }

    #[test]
    fn rotation_vector_matches_trig() {
        for &th in &[0.0_f32, 1e-3, 0.1, 0.45, 0.6, 2.0, 3.1] {
            let q = from_rotation_vector(&[0.0, th, 0.0]);
            assert!((q[0] - libm::cosf(th / 2.0)).abs() < 1e-6);
            assert!((q[2] - libm::sinf(th / 2.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn rotate_matches_product() {
        let q = normalize(&[0.3, -0.2, 0.9, 0.1]);
        let v = [0.4, -1.2, 2.0];
        let p = mul(&mul(&q, &[0.0, v[0], v[1], v[2]]), &conj(&q));
        let r = rotate(&q, &v);
        for i in 0..3 {
            assert!((p[i + 1] - r[i]).abs() < 1e-5);
        }
        let back = rotate_inv(&q, &r);
        for i in 0..3 {
            assert!((back[i] - v[i]).abs() < 1e-5);
        }
    }

    #[test]
    fn wrap_and_yaw() {
        assert!((wrap_pi(3.0 * core::f32::consts::PI).abs() - core::f32::consts::PI).abs() < 1e-5);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-7);
        assert_eq!(wrap_pi(f32::NAN), 0.0);
        assert!((yaw(&from_yaw(1.2)) - 1.2).abs() < 1e-6);
    }
}
