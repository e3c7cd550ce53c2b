//! The thesis's differential inertial method (SEED §4): a joint's motion is the difference of
//! the angular rates of the two bodies it connects, expressed in a common frame.
//!
//! Two per-joint integrators, both fed one sample of the child's rate at a time with the
//! parent's latest rate and the time step from the child's sample times (variable `dt_s`):
//!
//! - [`PlanarJoint`] (§4a): one axis per joint. The joint rate is the child's rate about the
//!   hinge axis (child frame) minus the parent's rate about the same axis (parent frame),
//!   `θ̇ = j_c·ω_c − j_p·ω_p`, integrated to the angle. With all axes along x and aligned
//!   segments this is the thesis's `ω_Jn = ω_sn,x − ω_s(n−1),x`.
//! - [`SpatialJoint`] (§4b): three DOF. The relative rate in the child frame is
//!   `ω_rel = ω_c − R_pcᵀ·ω_p` (`R_pc` maps child vectors into the parent frame, taken from the
//!   previous sample), and `R_pc ← R_pc·exp([ω_rel·Δt]×)` on the rotation group (unit
//!   quaternion), never by adding Euler angles. The chain composes `R_0n = R_0,n−1·R_n−1,n`
//!   (see the tracker and [`crate::fk`]).
//!
//! Because the state is a rotation, nothing degrades at pitch ±90°: only the Z-Y-X Euler readout
//! ([`euler_zyx`]) is singular there (yaw and roll become one angle; see its docs).
//!
//! [`Integration::Thesis`] reproduces the thesis exactly (rectangular rule: the current rate over
//! the step, the previous rotation in the relative rate). [`Integration::Heun`] (the default) is a
//! second-order predictor–corrector: the mean of the previous and current relative rates, the
//! current one re-evaluated at the predicted rotation; on exact synthetic motion it is accurate
//! to O(Δt²), the thesis rule to O(Δt).

use nalgebra::{UnitQuaternion, Vector3};

/// How rates are integrated over one sample step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Integration {
    /// The thesis's rectangular rule: `q_k = q_{k−1} + ω_k·Δt` (and `R·exp(ω_rel,k·Δt)` with
    /// `ω_rel,k` from the previous rotation). First order.
    Thesis,
    /// Heun (trapezoid with a corrected end rate). Second order. The default.
    #[default]
    Heun,
}

/// Angle about a unit axis from rates, one joint of a planar chain (SEED §4a).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarJoint {
    /// Hinge axis in the child frame (unit).
    pub axis_child: Vector3<f32>,
    /// The same axis in the parent frame (unit): `R_pc(0)·axis_child`. For a hinge it does not
    /// change with the angle.
    pub axis_parent: Vector3<f32>,
    /// Current joint angle, rad.
    pub angle_rad: f32,
    prev_rate_rad_s: Option<f32>,
}

impl PlanarJoint {
    /// A joint at `angle_rad` about `axis_child` (child frame) = `axis_parent` (parent frame).
    /// Both axes must be unit vectors.
    pub fn new(axis_child: Vector3<f32>, axis_parent: Vector3<f32>, angle_rad: f32) -> Self {
        Self {
            axis_child,
            axis_parent,
            angle_rad,
            prev_rate_rad_s: None,
        }
    }

    /// The joint rate `j_c·ω_c − j_p·ω_p` in rad/s (`ω_c` child frame, `ω_p` parent frame).
    pub fn rate_rad_s(&self, w_child_rad_s: &Vector3<f32>, w_parent_rad_s: &Vector3<f32>) -> f32 {
        self.axis_child.dot(w_child_rad_s) - self.axis_parent.dot(w_parent_rad_s)
    }

    /// Advances the angle by one step of `dt_s` seconds with the child's current rate and the
    /// parent's latest rate. Returns the joint rate used for this sample (rad/s).
    pub fn step(
        &mut self,
        w_child_rad_s: &Vector3<f32>,
        w_parent_rad_s: &Vector3<f32>,
        dt_s: f32,
        integration: Integration,
    ) -> f32 {
        let rate = self.rate_rad_s(w_child_rad_s, w_parent_rad_s);
        let used = match (integration, self.prev_rate_rad_s) {
            (Integration::Heun, Some(prev)) => 0.5 * (prev + rate),
            _ => rate,
        };
        self.angle_rad += used * dt_s;
        self.prev_rate_rad_s = Some(rate);
        rate
    }

    /// Records the current rates without integrating (first sample, or after a gap).
    pub fn restart(&mut self, w_child_rad_s: &Vector3<f32>, w_parent_rad_s: &Vector3<f32>) {
        self.prev_rate_rad_s = Some(self.rate_rad_s(w_child_rad_s, w_parent_rad_s));
    }

    /// The joint rate (rad/s) of the latest step or restart: what carries the angle forward
    /// between samples (`None` before the first).
    pub const fn latest_rate_rad_s(&self) -> Option<f32> {
        self.prev_rate_rad_s
    }

    /// The joint rotation about the child-frame axis for the current angle (child → parent when
    /// the zero pose is the identity).
    pub fn rotation(&self) -> UnitQuaternion<f32> {
        axis_angle(&self.axis_child, self.angle_rad)
    }
}

/// Relative rotation of a 3-DOF joint ("origin") from rates (SEED §4b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpatialJoint {
    /// `R_pc`: rotates child-frame vectors into the parent frame.
    pub q_pc: UnitQuaternion<f32>,
    prev_w_rel_rad_s: Option<Vector3<f32>>,
}

impl SpatialJoint {
    /// A joint starting at `q_pc` (child → parent).
    pub fn new(q_pc: UnitQuaternion<f32>) -> Self {
        Self {
            q_pc,
            prev_w_rel_rad_s: None,
        }
    }

    /// `ω_rel = ω_c − R_pcᵀ·ω_p` in the child frame for the current `R_pc`.
    pub fn relative_rate(
        &self,
        w_child_rad_s: &Vector3<f32>,
        w_parent_rad_s: &Vector3<f32>,
    ) -> Vector3<f32> {
        w_child_rad_s - self.q_pc.inverse_transform_vector(w_parent_rad_s)
    }

    /// Advances `R_pc` by one step of `dt_s` seconds. Returns the relative rate of this sample
    /// (child frame, rad/s).
    pub fn step(
        &mut self,
        w_child_rad_s: &Vector3<f32>,
        w_parent_rad_s: &Vector3<f32>,
        dt_s: f32,
        integration: Integration,
    ) -> Vector3<f32> {
        let w_rel = self.relative_rate(w_child_rad_s, w_parent_rad_s);
        let w_rel = match (integration, self.prev_w_rel_rad_s) {
            (Integration::Heun, Some(prev)) => {
                let predicted = self.q_pc * exp_map(&((prev + w_rel) * (0.5 * dt_s)));
                let corrected = w_child_rad_s - predicted.inverse_transform_vector(w_parent_rad_s);
                self.q_pc *= exp_map(&((prev + corrected) * (0.5 * dt_s)));
                corrected
            }
            _ => {
                self.q_pc *= exp_map(&(w_rel * dt_s));
                w_rel
            }
        };
        self.q_pc.renormalize_fast();
        self.prev_w_rel_rad_s = Some(w_rel);
        w_rel
    }

    /// The relative rate (child frame, rad/s) of the latest step or restart: what carries the
    /// rotation forward between samples (`None` before the first).
    pub const fn latest_relative_rate_rad_s(&self) -> Option<Vector3<f32>> {
        self.prev_w_rel_rad_s
    }

    /// [`step`](Self::step) for a parent that does not rotate (the world): the relative rate is
    /// the child's rate, so Heun's predictor is not needed and one exponential map is computed
    /// instead of two. Equal to `step(w_child_rad_s, &zero, dt_s, integration)`.
    #[inline]
    pub fn step_fixed_parent(
        &mut self,
        w_child_rad_s: &Vector3<f32>,
        dt_s: f32,
        integration: Integration,
    ) -> Vector3<f32> {
        let w = *w_child_rad_s;
        let used = match (integration, self.prev_w_rel_rad_s) {
            (Integration::Heun, Some(prev)) => (prev + w) * (0.5 * dt_s),
            _ => w * dt_s,
        };
        self.q_pc *= exp_map(&used);
        self.q_pc.renormalize_fast();
        self.prev_w_rel_rad_s = Some(w);
        w
    }

    /// Records the current relative rate without integrating (first sample, or after a gap).
    pub fn restart(&mut self, w_child_rad_s: &Vector3<f32>, w_parent_rad_s: &Vector3<f32>) {
        self.prev_w_rel_rad_s = Some(self.relative_rate(w_child_rad_s, w_parent_rad_s));
    }

    /// Forgets the previous rate (the next step uses the rectangular rule).
    pub fn forget_rate(&mut self) {
        self.prev_w_rel_rad_s = None;
    }
}

/// `exp([v]×)` as a unit quaternion: rotation by `|v|` rad about `v`.
///
/// For `|v| < 0.1` rad (every step of a sampled rate below 100 rad/s at 1 kHz) the half-angle
/// sine and cosine come from their Taylor series to the θ⁴ term (truncation below 3e-11),
/// without a square root or `sinf`/`cosf` — libm evaluates those with f64 kernels, which are
/// soft-float on a Cortex-M4F.
#[inline]
pub fn exp_map(v: &Vector3<f32>) -> UnitQuaternion<f32> {
    let t2 = v.norm_squared();
    if t2 < 0.01 {
        let w = 1.0 - t2 * (1.0 / 8.0) + t2 * t2 * (1.0 / 384.0);
        let s = 0.5 - t2 * (1.0 / 48.0) + t2 * t2 * (1.0 / 3840.0);
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, v.x * s, v.y * s, v.z * s))
    } else {
        UnitQuaternion::from_scaled_axis(*v)
    }
}

/// Rotation by `angle_rad` about the unit `axis`.
pub fn axis_angle(axis: &Vector3<f32>, angle_rad: f32) -> UnitQuaternion<f32> {
    let half = 0.5 * angle_rad;
    let s = libm::sinf(half);
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
        libm::cosf(half),
        axis.x * s,
        axis.y * s,
        axis.z * s,
    ))
}

/// Z-Y-X Euler angles `(roll, pitch, yaw)` in rad of `q`, with `R = Rz(yaw)·Ry(pitch)·Rx(roll)`
/// (SEED §4b step 6): `pitch = atan2(−r31, √(r11² + r21²))`, `yaw = atan2(r21, r11)`,
/// `roll = atan2(r32, r33)`. Ranges: roll, yaw in (−π, π], pitch in [−π/2, π/2].
///
/// At pitch = ±90° (gimbal lock) only `yaw ∓ roll` is defined; when `√(r11² + r21²) < 1e-6` this
/// returns roll = 0 and puts the whole rotation about the vertical into yaw
/// (`yaw = atan2(−r12, r22)`). The rotation itself is never singular — query it with the
/// quaternion accessors when angles near ±90° pitch matter.
pub fn euler_zyx(q: &UnitQuaternion<f32>) -> (f32, f32, f32) {
    let r = q.to_rotation_matrix();
    let m = r.matrix();
    let (r11, r21, r31) = (m[(0, 0)], m[(1, 0)], m[(2, 0)]);
    let c = libm::sqrtf(r11 * r11 + r21 * r21);
    let pitch = libm::atan2f(-r31, c);
    if c < 1e-6 {
        let yaw = libm::atan2f(-m[(0, 1)], m[(1, 1)]);
        (0.0, pitch, yaw)
    } else {
        let yaw = libm::atan2f(r21, r11);
        let roll = libm::atan2f(m[(2, 1)], m[(2, 2)]);
        (roll, pitch, yaw)
    }
}

/// The rotation `Rz(yaw)·Ry(pitch)·Rx(roll)` (angles in rad).
pub fn from_euler_zyx(roll_rad: f32, pitch_rad: f32, yaw_rad: f32) -> UnitQuaternion<f32> {
    let z = Vector3::z();
    let y = Vector3::y();
    let x = Vector3::x();
    axis_angle(&z, yaw_rad) * axis_angle(&y, pitch_rad) * axis_angle(&x, roll_rad)
}

/// Twist angle (rad, in (−π, π]) of `q` about the unit `axis` (swing–twist decomposition):
/// the hinge angle of a relative rotation that may contain some swing.
pub fn twist_angle(q: &UnitQuaternion<f32>, axis: &Vector3<f32>) -> f32 {
    let proj = q.i * axis.x + q.j * axis.y + q.k * axis.z;
    let mut a = 2.0 * libm::atan2f(proj, q.w);
    if a > core::f32::consts::PI {
        a -= 2.0 * core::f32::consts::PI;
    } else if a <= -core::f32::consts::PI {
        a += 2.0 * core::f32::consts::PI;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_parent_step_equals_the_general_step_with_a_still_parent() {
        for integration in [Integration::Thesis, Integration::Heun] {
            let start = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
            let (mut general, mut fixed) = (SpatialJoint::new(start), SpatialJoint::new(start));
            let zero = Vector3::zeros();
            for k in 0..2000 {
                let t = k as f32 * 1e-3;
                let w = Vector3::new(
                    2.0 * libm::sinf(3.0 * t),
                    -1.5 * libm::cosf(2.0 * t),
                    0.7 + libm::sinf(5.0 * t),
                );
                let a = general.step(&w, &zero, 1e-3, integration);
                let b = fixed.step_fixed_parent(&w, 1e-3, integration);
                assert_eq!(a, b, "rate at step {k}");
            }
            let angle = general.q_pc.angle_to(&fixed.q_pc);
            assert!(angle < 1e-5, "{integration:?}: {angle} rad apart");
            assert!(general.q_pc.angle_to(&start) > 0.5, "the joint moved");
        }
    }
}
