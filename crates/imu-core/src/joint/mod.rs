//! Relative orientation and joint angles from two sensors' orientation estimates, with
//! magnetometer-free heading correction from a joint's kinematic constraint.
//!
//! Each sensor's 6D orientation ([`OriOutput::quat_6d`](crate::orientation::OriOutput)) has a
//! correct inclination but its own slowly drifting heading, so the two sensors' world frames
//! differ by an unknown rotation δ about the vertical. A joint's kinematics make δ observable
//! (after Laidig, Lehmann, Bégin & Seel 2019 for 1-DoF and Laidig et al. 2017 for 2-DoF joints):
//!
//! - **Hinge** (1 DoF): the joint axis, fixed in both sensor frames (`j_p`, `j_c`), is one
//!   physical line, so `q_p·j_p = Rz(δ)·q_c·j_c`. The horizontal directions of the two sides give
//!   δ directly; the measurement is weighted by how horizontal the axis is (a vertical axis says
//!   nothing about heading).
//! - **Two axes** (2 DoF, e.g. a universal joint or elbow flexion + pronation): the first axis
//!   `j_p` fixed in the parent and the second `j_c` fixed in the child stay perpendicular:
//!   `(q_p·j_p) · (Rz(δ)·q_c·j_c) = 0`.
//! - **Free** (spherical, 3 DoF): no constraint; δ is taken from the inputs as given (pass 9D
//!   quaternions for a magnetometer heading, or accept the relative heading drift of 6D inputs).
//!
//! δ is tracked by a two-state Kalman filter (δ and its drift rate, the difference of the two
//! sensors' residual vertical gyro biases, both random walks) corrected by the constraint with a
//! noise density that covers soft tissue, axis errors and inclination errors. The noise is given
//! as densities, so the behaviour does not depend on the sample rate; the drift-rate state removes
//! the lag a plain random-walk model would have while the gyro biases are still converging.
//!
//! Angles: the relative orientation child sensor → parent sensor is
//! `q_rel = q_p⁻¹ ⊗ Rz(δ) ⊗ q_c`; relative to the zero pose `q_zero` (the relative orientation at
//! which all joint angles are zero) the joint rotation is `q_j = q_rel ⊗ q_zero⁻¹`, expressed in
//! the parent sensor frame. A hinge's angle is the twist of `q_j` about `j_p` (right-handed,
//! radians); roll/pitch/yaw are the Z-Y-X Euler angles of `q_j`.
//!
//! ```
//! use imu_core::joint::{JointEstimator, JointKind, JointParams};
//!
//! // Knee-like hinge about the sensors' common y axis; both sensors level, child bent by 0.5 rad.
//! let params = JointParams::new(JointKind::Hinge { axis_parent: [0.0, 1.0, 0.0], axis_child: [0.0, 1.0, 0.0] });
//! let mut joint = JointEstimator::new(params);
//! let q_parent = [1.0, 0.0, 0.0, 0.0];
//! let q_child = [libm::cosf(0.25), 0.0, libm::sinf(0.25), 0.0];
//! let out = joint.update(0, &q_parent, &q_child);
//! assert!((out.angle_rad - 0.5).abs() < 1e-4);
//! ```

use crate::orientation::OriOutput;
use crate::orientation::quat::{self, Quat};

/// Which kinematic constraint the joint imposes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// 1-DoF hinge. `axis_parent`: the axis in the parent sensor frame; `axis_child`: the same
    /// axis in the child sensor frame (unit vectors, dimensionless; normalised on construction).
    /// Their signs must agree (both point along the same physical direction).
    Hinge {
        /// Axis in the parent sensor frame.
        axis_parent: [f32; 3],
        /// Axis in the child sensor frame.
        axis_child: [f32; 3],
    },
    /// 2-DoF joint: `axis_parent` fixed in the parent, `axis_child` fixed in the child, always
    /// perpendicular to each other.
    TwoAxis {
        /// First axis, in the parent sensor frame.
        axis_parent: [f32; 3],
        /// Second axis, in the child sensor frame.
        axis_child: [f32; 3],
    },
    /// No constraint (spherical joint): the relative heading comes from the inputs.
    Free,
}

impl JointKind {
    /// A hinge whose axis is given in the child frame (as in the chain file) with the zero pose
    /// `zero_rel` (child sensor → parent sensor at zero angle): the parent-side axis is
    /// `zero_rel · axis_child`.
    pub fn hinge_from_child_axis(axis_child: [f32; 3], zero_rel: &Quat) -> Self {
        Self::Hinge {
            axis_parent: quat::rotate(&quat::normalize(zero_rel), &axis_child),
            axis_child,
        }
    }
}

/// Configuration of a [`JointEstimator`] (immutable; every field names its unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointParams {
    /// The constraint.
    pub kind: JointKind,
    /// Relative orientation child sensor → parent sensor at which all joint angles are zero
    /// (`[w, x, y, z]`); identity when the sensor frames coincide at the zero pose.
    pub zero_rel: Quat,
    /// Random-walk density (rad/√s) of the heading offset between the two 6D frames.
    pub heading_random_walk_rad_sqrt_s: f32,
    /// Random-walk density (rad/s/√s) of the heading offset's drift rate (the difference of the
    /// two sensors' residual vertical gyro biases, which changes slowly as the biases converge).
    pub drift_rate_random_walk_rad_s_sqrt_s: f32,
    /// Initial standard deviation (rad/s) of the drift rate.
    pub initial_drift_rate_sigma_rad_s: f32,
    /// Noise density (rad·√s) of the constraint's heading measurement for a horizontal axis.
    pub constraint_noise_rad_sqrt_s: f32,
    /// Measurements are skipped while the horizontal part of the axis (product of both sides'
    /// horizontal norms, dimensionless 0..1) is below this.
    pub min_horizontal: f32,
    /// Hinge: measurements are skipped when the vertical components of the two sides' axes
    /// differ by more than this (dimensionless, 0..2): the hinge model does not hold then.
    pub max_vertical_mismatch: f32,
    /// Initial heading offset δ (rad) and its standard deviation (rad).
    pub initial_heading_rad: f32,
    /// Standard deviation (rad) of the initial heading offset.
    pub initial_heading_sigma_rad: f32,
    /// Largest time step (s) used for the process noise (longer steps are gaps).
    pub max_dt_s: f32,
}

impl JointParams {
    /// Defaults for the given constraint: a 3 s correction time constant, identity zero pose.
    pub fn new(kind: JointKind) -> Self {
        let kind = match kind {
            JointKind::Hinge {
                axis_parent,
                axis_child,
            } => JointKind::Hinge {
                axis_parent: unit(&axis_parent),
                axis_child: unit(&axis_child),
            },
            JointKind::TwoAxis {
                axis_parent,
                axis_child,
            } => JointKind::TwoAxis {
                axis_parent: unit(&axis_parent),
                axis_child: unit(&axis_child),
            },
            JointKind::Free => JointKind::Free,
        };
        Self {
            kind,
            zero_rel: quat::IDENTITY,
            heading_random_walk_rad_sqrt_s: 0.3_f32.to_radians(),
            drift_rate_random_walk_rad_s_sqrt_s: 0.05_f32.to_radians(),
            initial_drift_rate_sigma_rad_s: 1.0_f32.to_radians(),
            constraint_noise_rad_sqrt_s: 1.5_f32.to_radians(),
            min_horizontal: 0.05,
            max_vertical_mismatch: 0.35,
            initial_heading_rad: 0.0,
            initial_heading_sigma_rad: core::f32::consts::PI,
            max_dt_s: 0.5,
        }
    }
}

/// What one [`JointEstimator::update`] produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointOutput {
    /// Hinge angle (rad, right-handed about the axis, 0 at the zero pose); for other kinds the
    /// rotation angle about the parent-side axis (`TwoAxis`) or `NAN` (`Free`).
    pub angle_rad: f32,
    /// Z-Y-X roll of the joint rotation (rad).
    pub roll_rad: f32,
    /// Z-Y-X pitch of the joint rotation (rad).
    pub pitch_rad: f32,
    /// Z-Y-X yaw of the joint rotation (rad).
    pub yaw_rad: f32,
    /// Relative orientation child sensor → parent sensor, `[w, x, y, z]`.
    pub rel_quat: Quat,
    /// Child sensor orientation in the parent's world frame (`Rz(δ) ⊗ q_c`), `[w, x, y, z]`.
    pub child_quat: Quat,
    /// Heading offset δ (rad) from the child's to the parent's world frame.
    pub heading_offset_rad: f32,
    /// Standard deviation (rad) of δ.
    pub heading_sigma_rad: f32,
    /// Whether the constraint corrected δ on this update.
    pub constraint_used: bool,
    /// Whether an input was non-finite (the update was skipped; outputs repeat the last ones).
    pub invalid_input: bool,
}

/// Tracks the relative heading and the joint angles of one joint between two sensors.
#[derive(Debug, Clone, Copy)]
pub struct JointEstimator {
    params: JointParams,
    zero_inv: Quat,
    delta_rad: f32,
    /// Drift rate of δ (rad/s).
    rate_rad_s: f32,
    /// Covariance of `[δ, rate]` (row-major 2×2).
    p: [f32; 4],
    started: bool,
    last_t_us: u64,
    last: Option<JointOutput>,
}

impl JointEstimator {
    /// A new estimator with δ at `params.initial_heading_rad`.
    pub fn new(params: JointParams) -> Self {
        Self {
            params,
            zero_inv: quat::conj(&quat::normalize(&params.zero_rel)),
            delta_rad: quat::wrap_pi(params.initial_heading_rad),
            rate_rad_s: 0.0,
            p: [
                params.initial_heading_sigma_rad * params.initial_heading_sigma_rad,
                0.0,
                0.0,
                params.initial_drift_rate_sigma_rad_s * params.initial_drift_rate_sigma_rad_s,
            ],
            started: false,
            last_t_us: 0,
            last: None,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &JointParams {
        &self.params
    }

    /// Sets δ (rad) and its standard deviation (rad), e.g. from two magnetometer headings.
    pub fn set_heading_offset(&mut self, delta_rad: f32, sigma_rad: f32) {
        if delta_rad.is_finite() && sigma_rad.is_finite() {
            self.delta_rad = quat::wrap_pi(delta_rad);
            self.p[0] = sigma_rad * sigma_rad;
            self.p[1] = 0.0;
            self.p[2] = 0.0;
        }
    }

    /// Convenience: [`update`](Self::update) with the 6D quaternions of two filter outputs
    /// (the 9D ones for [`JointKind::Free`], whose relative heading comes from the inputs).
    pub fn update_from_outputs(
        &mut self,
        t_us: u64,
        parent: &OriOutput,
        child: &OriOutput,
    ) -> JointOutput {
        match self.params.kind {
            JointKind::Free => self.update(t_us, &parent.quat, &child.quat),
            _ => self.update(t_us, &parent.quat_6d, &child.quat_6d),
        }
    }

    /// Feeds the latest orientations (sensor → world, `[w, x, y, z]`) of the parent and child
    /// sensors at time `t_us` (µs, the sensors' clock). For constrained kinds pass the 6D
    /// (heading-free) quaternions. Never panics; non-finite inputs are skipped and reported.
    pub fn update(&mut self, t_us: u64, q_parent: &Quat, q_child: &Quat) -> JointOutput {
        let finite = q_parent.iter().chain(q_child.iter()).all(|x| x.is_finite());
        if !finite {
            let mut o = self
                .last
                .unwrap_or(self.compose(&quat::IDENTITY, &quat::IDENTITY, false));
            o.invalid_input = true;
            return o;
        }
        let qp = quat::normalize(q_parent);
        let qc = quat::normalize(q_child);
        let mut dt_s = 0.0;
        if !self.started {
            self.started = true;
        } else if t_us > self.last_t_us {
            dt_s = ((t_us - self.last_t_us) as f32 * 1e-6).min(self.params.max_dt_s);
        }
        self.last_t_us = self.last_t_us.max(t_us);
        // Predict: δ += rate·dt; P = F P Fᵀ + Q.
        self.delta_rad = quat::wrap_pi(self.delta_rad + self.rate_rad_s * dt_s);
        let rw = self.params.heading_random_walk_rad_sqrt_s;
        let rrw = self.params.drift_rate_random_walk_rad_s_sqrt_s;
        let [p00, p01, p10, p11] = self.p;
        let p00 = p00 + dt_s * (p01 + p10) + dt_s * dt_s * p11 + rw * rw * dt_s;
        let p01 = p01 + dt_s * p11;
        let p11 = p11 + rrw * rrw * dt_s;
        self.p = [p00.min(10.0), p01, p01, p11.min(1.0)];

        // Noise variance of one measurement: density² / dt (rate independent); the first
        // update (dt = 0) uses a nominal 10 ms.
        let nd = self.params.constraint_noise_rad_sqrt_s;
        let r_base = nd * nd / if dt_s > 0.0 { dt_s } else { 0.01 };
        let mut used = false;
        match self.params.kind {
            JointKind::Hinge {
                axis_parent,
                axis_child,
            } => {
                let a = quat::rotate(&qp, &axis_parent);
                let b = self.rotate_z(&quat::rotate(&qc, &axis_child));
                let ha = quat::sqrt(a[0] * a[0] + a[1] * a[1]);
                let hb = quat::sqrt(b[0] * b[0] + b[1] * b[1]);
                let h = ha * hb;
                if h >= self.params.min_horizontal
                    && f32::abs(a[2] - b[2]) <= self.params.max_vertical_mismatch
                {
                    // Angle that turns b's horizontal direction onto a's.
                    let innov = libm::atan2f(b[0] * a[1] - b[1] * a[0], b[0] * a[0] + b[1] * a[1]);
                    self.correct(1.0, innov, r_base / (h * h), core::f32::consts::PI);
                    used = true;
                }
            }
            JointKind::TwoAxis {
                axis_parent,
                axis_child,
            } => {
                let a = quat::rotate(&qp, &axis_parent);
                let b = self.rotate_z(&quat::rotate(&qc, &axis_child));
                let res = quat::dot(&a, &b);
                // d(res)/dδ = a · (z × b)
                let hj = a[1] * b[0] - a[0] * b[1];
                if f32::abs(hj) >= self.params.min_horizontal {
                    self.correct(hj, -res, r_base, 0.2);
                    used = true;
                }
            }
            JointKind::Free => {}
        }
        let o = self.compose(&qp, &qc, used);
        self.last = Some(o);
        o
    }

    /// Scalar measurement update with `H = [h, 0]`, innovation `innov` and variance `r`; the
    /// step on δ is limited to `max_step_rad` (linearisation range).
    fn correct(&mut self, h: f32, innov: f32, r: f32, max_step_rad: f32) {
        let [p00, p01, _, p11] = self.p;
        let s = h * h * p00 + r;
        if s.is_nan() || s <= 0.0 || s.is_infinite() {
            return;
        }
        let k0 = p00 * h / s;
        let k1 = p01 * h / s;
        let step = (k0 * innov).clamp(-max_step_rad, max_step_rad);
        self.delta_rad = quat::wrap_pi(self.delta_rad + step);
        self.rate_rad_s = (self.rate_rad_s + k1 * innov).clamp(-0.1, 0.1);
        // P = (I − K H) P
        let n00 = p00 - k0 * h * p00;
        let n01 = p01 - k0 * h * p01;
        let n11 = p11 - k1 * h * p01;
        self.p = [n00.max(0.0), n01, n01, n11.max(0.0)];
    }

    /// `[cos(δ/2), sin(δ/2)]`: one sine/cosine pair per update serves both the rotation of
    /// vectors by δ and the heading quaternion.
    fn half_cs(&self) -> [f32; 2] {
        let h = 0.5 * self.delta_rad;
        [libm::cosf(h), libm::sinf(h)]
    }

    fn rotate_z(&self, v: &[f32; 3]) -> [f32; 3] {
        let [ch, sh] = self.half_cs();
        let (c, s) = (ch * ch - sh * sh, 2.0 * ch * sh);
        [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
    }

    fn compose(&self, qp: &Quat, qc: &Quat, used: bool) -> JointOutput {
        let [ch, sh] = self.half_cs();
        let child_quat = quat::normalize(&quat::mul(&[ch, 0.0, 0.0, sh], qc));
        let rel = quat::normalize(&quat::mul(&quat::conj(qp), &child_quat));
        let qj = quat::mul(&rel, &self.zero_inv);
        let angle_rad = match self.params.kind {
            JointKind::Hinge { axis_parent, .. } | JointKind::TwoAxis { axis_parent, .. } => {
                let proj = qj[1] * axis_parent[0] + qj[2] * axis_parent[1] + qj[3] * axis_parent[2];
                quat::wrap_pi(2.0 * libm::atan2f(proj, qj[0]))
            }
            JointKind::Free => f32::NAN,
        };
        let (roll_rad, pitch_rad, yaw_rad) = euler_zyx(&qj);
        JointOutput {
            angle_rad,
            roll_rad,
            pitch_rad,
            yaw_rad,
            rel_quat: rel,
            child_quat,
            heading_offset_rad: self.delta_rad,
            heading_sigma_rad: quat::sqrt(self.p[0]),
            constraint_used: used,
            invalid_input: false,
        }
    }
}

/// Z-Y-X Euler angles `(roll, pitch, yaw)` in radians of a unit quaternion
/// (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
pub fn euler_zyx(q: &Quat) -> (f32, f32, f32) {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let roll = libm::atan2f(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
    let sp = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0);
    // asin via atan2 keeps the arithmetic in f32 (libm's asinf works in f64).
    let pitch = libm::atan2f(sp, quat::sqrt(1.0 - sp * sp));
    let yaw = libm::atan2f(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

fn unit(v: &[f32; 3]) -> [f32; 3] {
    let s = quat::inv_sqrt(quat::norm2(v));
    if s == 0.0 {
        [1.0, 0.0, 0.0]
    } else {
        [v[0] * s, v[1] * s, v[2] * s]
    }
}
