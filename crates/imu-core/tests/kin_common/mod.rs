//! Exact synthetic motion of a serial chain for the kinematics tests: joint trajectories are
//! analytic (sums of sinusoids), and every sensor's body rate is computed in closed form (f64)
//! from them, so the only error left in a test is the estimator's.
#![allow(dead_code)]

pub mod movella;

use std::f64::consts::TAU;

use nalgebra::{UnitQuaternion, Vector3};

/// `x(t) = offset + amp·sin(2π·freq_hz·t + phase)`.
#[derive(Debug, Clone, Copy)]
pub struct Sine {
    pub offset: f64,
    pub amp: f64,
    pub freq_hz: f64,
    pub phase: f64,
}

impl Sine {
    pub const fn new(offset: f64, amp: f64, freq_hz: f64, phase: f64) -> Self {
        Self {
            offset,
            amp,
            freq_hz,
            phase,
        }
    }
    pub const ZERO: Sine = Sine::new(0.0, 0.0, 1.0, 0.0);
    pub fn at(&self, t: f64) -> f64 {
        self.offset + self.amp * (TAU * self.freq_hz * t + self.phase).sin()
    }
    pub fn rate(&self, t: f64) -> f64 {
        self.amp * TAU * self.freq_hz * (TAU * self.freq_hz * t + self.phase).cos()
    }
}

/// One joint's motion.
#[derive(Debug, Clone, Copy)]
pub enum Traj {
    /// Angle about a unit axis (child frame = parent frame at zero pose).
    Hinge { axis: Vector3<f64>, angle: Sine },
    /// Z-Y-X angles: R = Rz(yaw)·Ry(pitch)·Rx(roll).
    Spherical { roll: Sine, pitch: Sine, yaw: Sine },
}

impl Traj {
    pub fn rotation(&self, t: f64) -> UnitQuaternion<f64> {
        match self {
            Traj::Hinge { axis, angle } => UnitQuaternion::from_scaled_axis(axis * angle.at(t)),
            Traj::Spherical { roll, pitch, yaw } => zyx(roll.at(t), pitch.at(t), yaw.at(t)),
        }
    }

    /// Relative angular rate in the child frame, closed form.
    pub fn rel_rate(&self, t: f64) -> Vector3<f64> {
        match self {
            Traj::Hinge { axis, angle } => axis * angle.rate(t),
            Traj::Spherical { roll, pitch, yaw } => {
                let (r, p) = (roll.at(t), pitch.at(t));
                let (dr, dp, dy) = (roll.rate(t), pitch.rate(t), yaw.rate(t));
                Vector3::new(
                    dr - p.sin() * dy,
                    r.cos() * dp + r.sin() * p.cos() * dy,
                    -r.sin() * dp + r.cos() * p.cos() * dy,
                )
            }
        }
    }
}

pub fn zyx(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::z() * yaw)
        * UnitQuaternion::from_scaled_axis(Vector3::y() * pitch)
        * UnitQuaternion::from_scaled_axis(Vector3::x() * roll)
}

/// A serial chain: segment 0 is the root (moving relative to the world by `root`), joint k
/// connects segment k (parent) to segment k+1 (child).
#[derive(Debug, Clone)]
pub struct Motion {
    pub root: Traj,
    pub joints: Vec<Traj>,
}

impl Motion {
    pub fn segments(&self) -> usize {
        self.joints.len() + 1
    }

    /// World orientation of every segment (segment → world).
    pub fn absolute(&self, t: f64) -> Vec<UnitQuaternion<f64>> {
        let mut out = vec![self.root.rotation(t)];
        for j in &self.joints {
            let last = *out.last().unwrap();
            out.push(last * j.rotation(t));
        }
        out
    }

    /// Body rate of every segment in its own frame, closed form:
    /// ω_c = R_pcᵀ·ω_p + ω_rel.
    pub fn body_rates(&self, t: f64) -> Vec<Vector3<f64>> {
        let mut out = vec![self.root.rel_rate(t)];
        for j in &self.joints {
            let w_p = *out.last().unwrap();
            out.push(j.rotation(t).inverse_transform_vector(&w_p) + j.rel_rate(t));
        }
        out
    }
}

/// Angle (rad) between two rotations.
pub fn rot_err(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

pub fn to_f64(q: &UnitQuaternion<f32>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(q.w),
        f64::from(q.i),
        f64::from(q.j),
        f64::from(q.k),
    ))
}

/// Wraps an angle difference into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let mut x = a % TAU;
    if x > std::f64::consts::PI {
        x -= TAU;
    } else if x <= -std::f64::consts::PI {
        x += TAU;
    }
    x
}

/// Tiny deterministic PRNG (xorshift64*), so the tests need no extra dependency.
#[derive(Debug, Clone)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }
    pub fn unit_vector(&mut self) -> Vector3<f64> {
        loop {
            let v = Vector3::new(self.normal(), self.normal(), self.normal());
            let n = v.norm();
            if n > 1e-3 {
                return v / n;
            }
        }
    }
}
