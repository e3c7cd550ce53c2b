//! Initial orientation from gravity (SEED §5).
//!
//! At rest (or constant velocity) an accelerometer senses only the reaction to gravity. With
//! world z up and `R = Rz(yaw)·Ry(pitch)·Rx(roll)` mapping sensor → world,
//! `f = Rᵀ·[0, 0, g] = g·[−sin θ, cos θ sin ψ, cos θ cos ψ]`, so (sensor-frame `f` in m/s²)
//!
//! - roll  `ψ = atan2(f_y, f_z)`,
//! - pitch `θ = atan2(−f_x, √(f_y² + f_z²))`,
//!
//! accepted only when `| |f| − g |` is within a tolerance (the gate; it cannot tell rest from
//! constant velocity, so pair it with a small gyro rate, e.g. the rest detector). Yaw never
//! appears in `f` and is reported as unknown (`None`), with one exception documented on
//! [`xz_plane_tilt_rad`].

// Per-axis arithmetic over several parallel arrays reads best with an index.
#![allow(clippy::needless_range_loop)]

use core::fmt;

use crate::types::{STANDARD_GRAVITY_M_S2, Vec3};

/// Gate for [`tilt_from_gravity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityGate {
    /// Local gravity, m/s².
    pub gravity_m_s2: f32,
    /// Largest accepted `| |f| − g |`, m/s².
    pub tolerance_m_s2: f32,
    /// How close to the sensor XY plane gravity must be for the special XZ-plane reading
    /// ([`xz_plane_tilt_rad`]), rad.
    pub xz_pose_tolerance_rad: f32,
}

impl Default for GravityGate {
    /// Standard gravity, ±0.5 m/s², XZ pose within 5°.
    fn default() -> Self {
        Self {
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            tolerance_m_s2: 0.5,
            xz_pose_tolerance_rad: 5.0 * core::f32::consts::PI / 180.0,
        }
    }
}

/// Roll and pitch from gravity (Z-Y-X Euler angles of sensor → world, world z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialTilt {
    /// Roll `ψ` about x, rad, in (−π, π].
    pub roll_rad: f32,
    /// Pitch `θ` about y, rad, in [−π/2, π/2].
    pub pitch_rad: f32,
    /// Yaw `φ` about world z: `None` = unknown (unobservable from gravity). `Some` only for
    /// the thesis's special pose, see [`xz_plane_tilt_rad`] — and then it is **not a
    /// heading**.
    pub yaw_rad: Option<f32>,
    /// `|f|` that passed the gate, m/s².
    pub norm_m_s2: f32,
}

/// Why gravity could not give a tilt.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum GravityError {
    /// An axis of `f` was not finite.
    NonFinite {
        /// Axis index 0 = x, 1 = y, 2 = z.
        axis: usize,
    },
    /// `|f|` was too far from g (moving, free fall, or wrong scale).
    NotGravity {
        /// Measured `|f|`, m/s².
        norm_m_s2: f32,
        /// Expected g, m/s².
        expected_m_s2: f32,
        /// Tolerance, m/s².
        tolerance_m_s2: f32,
    },
}

impl fmt::Display for GravityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NonFinite { axis } => {
                write!(f, "specific force axis {axis} is not finite")
            }
            Self::NotGravity {
                norm_m_s2,
                expected_m_s2,
                tolerance_m_s2,
            } => write!(
                f,
                "|f| = {norm_m_s2:.4} m/s² is not gravity ({expected_m_s2:.4} ± {tolerance_m_s2:.4} m/s²): \
                 sensor not at rest?"
            ),
        }
    }
}

impl core::error::Error for GravityError {}

/// Roll and pitch from a sensor-frame specific force `f_m_s2` (m/s²), gated on `|f| ≈ g`.
/// `yaw_rad` is `Some` only in the XZ-plane pose (see [`xz_plane_tilt_rad`]).
pub fn tilt_from_gravity(f_m_s2: Vec3, gate: &GravityGate) -> Result<InitialTilt, GravityError> {
    if let Some(axis) = f_m_s2.iter().position(|v| !v.is_finite()) {
        return Err(GravityError::NonFinite { axis });
    }
    let [fx, fy, fz] = f_m_s2;
    let norm = libm::sqrtf(fx * fx + fy * fy + fz * fz);
    let within = f32::abs(norm - gate.gravity_m_s2) <= gate.tolerance_m_s2;
    if !within {
        return Err(GravityError::NotGravity {
            norm_m_s2: norm,
            expected_m_s2: gate.gravity_m_s2,
            tolerance_m_s2: gate.tolerance_m_s2,
        });
    }
    let roll_rad = libm::atan2f(fy, fz);
    let pitch_rad = libm::atan2f(-fx, libm::sqrtf(fy * fy + fz * fz));
    Ok(InitialTilt {
        roll_rad,
        pitch_rad,
        yaw_rad: xz_reading_near_pose(f_m_s2, gate.xz_pose_tolerance_rad),
        norm_m_s2: norm,
    })
}

/// Reference pose of the thesis's XZ-plane reading: the link in the XZ plane with pitch
/// `θ = +90°` (sensor x pointing down, `f ≈ [−g, 0, 0]`) or `θ = −90°` (x up, `f ≈ [g, 0, 0]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum XzReference {
    /// `R₀ = Ry(+90°)`.
    PitchPlus90,
    /// `R₀ = Ry(−90°)`.
    PitchMinus90,
}

/// The thesis's special-case "yaw" (SEED §5), exactly what it is.
///
/// When the link lies in the XZ plane — the reference pose `R₀ = Ry(±90°)`, sensor x axis
/// vertical, sensor z axis horizontal — gravity lies in the sensor XY plane. A rotation `φ'`
/// about the **sensor** z axis away from `R₀` (`R = R₀·Rz(φ')`) gives
/// `f = g·[∓cos φ', ±sin φ', 0]`, so `φ' = atan2(f_y, −f_x)` for `+90°` and
/// `atan2(−f_y, f_x)` for `−90°`, over the full circle.
///
/// Because the sensor z axis is horizontal (along world x) in this family of poses, `φ'` is
/// a **tilt about a horizontal axis, not a heading**; in strict Z-Y-X terms `R₀` is gimbal
/// lock (only `yaw ∓ roll` is defined). The thesis's consequence: the link must lie in the
/// XZ plane when monitoring starts. Returns `None` (unknown) unless `f` is finite, non-zero
/// and within `plane_tolerance_rad` of the sensor XY plane (`|asin(f_z/|f|)|`).
pub fn xz_plane_tilt_rad(
    f_m_s2: Vec3,
    reference: XzReference,
    plane_tolerance_rad: f32,
) -> Option<f32> {
    let [fx, fy, fz] = f_m_s2;
    if !(fx.is_finite() && fy.is_finite() && fz.is_finite()) {
        return None;
    }
    let norm = libm::sqrtf(fx * fx + fy * fy + fz * fz);
    if norm <= 0.0 || f32::abs(libm::asinf((fz / norm).clamp(-1.0, 1.0))) > plane_tolerance_rad {
        return None;
    }
    Some(match reference {
        XzReference::PitchPlus90 => libm::atan2f(fy, -fx),
        XzReference::PitchMinus90 => libm::atan2f(-fy, fx),
    })
}

/// The XZ-plane reading as [`tilt_from_gravity`] reports it: only when `f` is within
/// `tolerance_rad` of the sensor XY plane **and** the sensor x axis is nearer vertical than
/// horizontal (`|f_x| ≥ |f_y|`, i.e. `|pitch| ≥ 45°`), which selects the reference pose
/// unambiguously (`+90°` when `f_x < 0`) and limits the reading to `|φ'| ≤ 45°`.
fn xz_reading_near_pose(f_m_s2: Vec3, tolerance_rad: f32) -> Option<f32> {
    let [fx, fy, _] = f_m_s2;
    let x_dominates = f32::abs(fx) >= f32::abs(fy);
    if !x_dominates || fx == 0.0 {
        return None;
    }
    let reference = if fx < 0.0 {
        XzReference::PitchPlus90
    } else {
        XzReference::PitchMinus90
    };
    xz_plane_tilt_rad(f_m_s2, reference, tolerance_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    fn f_of(r: &Rotation3<f32>) -> Vec3 {
        let f = r.transpose() * Vector3::new(0.0, 0.0, STANDARD_GRAVITY_M_S2);
        [f.x, f.y, f.z]
    }

    #[test]
    fn roll_pitch_recovered() {
        let gate = GravityGate::default();
        for &(roll, pitch) in &[(0.3f32, -0.4f32), (-2.5, 1.2), (1.0, 0.0), (0.0, -1.3)] {
            let r = Rotation3::from_euler_angles(roll, pitch, 0.7);
            let t = tilt_from_gravity(f_of(&r), &gate).unwrap();
            assert!((t.roll_rad - roll).abs() < 1e-4, "{roll} {}", t.roll_rad);
            assert!((t.pitch_rad - pitch).abs() < 1e-4);
            assert_eq!(t.yaw_rad, None);
        }
    }

    #[test]
    fn xz_plane_reading() {
        let gate = GravityGate::default();
        for &sign in &[1.0f32, -1.0] {
            for &phi in &[0.0f32, 0.5, -0.7, 0.2] {
                let r = Rotation3::from_axis_angle(
                    &Vector3::y_axis(),
                    sign * core::f32::consts::FRAC_PI_2,
                ) * Rotation3::from_axis_angle(&Vector3::z_axis(), phi);
                let t = tilt_from_gravity(f_of(&r), &gate).unwrap();
                let y = t.yaw_rad.expect("special pose");
                assert!((y - phi).abs() < 1e-3, "sign {sign} phi {phi} got {y}");
            }
            // The explicit-reference form reads the full circle.
            let reference = if sign > 0.0 {
                XzReference::PitchPlus90
            } else {
                XzReference::PitchMinus90
            };
            for &phi in &[2.0f32, -2.9, 1.2] {
                let r = Rotation3::from_axis_angle(
                    &Vector3::y_axis(),
                    sign * core::f32::consts::FRAC_PI_2,
                ) * Rotation3::from_axis_angle(&Vector3::z_axis(), phi);
                let y = xz_plane_tilt_rad(f_of(&r), reference, 0.05).unwrap();
                assert!((y - phi).abs() < 1e-3, "sign {sign} phi {phi} got {y}");
            }
        }
        // Out of the XZ-plane family: unknown.
        let r = Rotation3::from_euler_angles(0.3, 0.2, 0.0);
        assert_eq!(
            xz_plane_tilt_rad(f_of(&r), XzReference::PitchPlus90, 0.05),
            None
        );
    }

    #[test]
    fn gate_rejects_motion() {
        let e = tilt_from_gravity([0.0, 0.0, 12.0], &GravityGate::default()).unwrap_err();
        assert!(matches!(e, GravityError::NotGravity { .. }));
        let e = tilt_from_gravity([0.0, f32::NAN, 9.8], &GravityGate::default()).unwrap_err();
        assert_eq!(e, GravityError::NonFinite { axis: 1 });
    }
}
