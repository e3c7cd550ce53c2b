//! The per-sensor orientation filter: state, per-sample update and outputs.

use super::params::OriParams;
use super::quat::{self, Quat};
use crate::types::{ImuSample, STANDARD_GRAVITY_M_S2, SampleFlags, positive_finite};

/// Scale of the bias covariance: `P` is kept in units of (0.01 °/s)² so its entries stay near 1.
const BIAS_UNIT_RAD_S: f32 = 0.01 * core::f32::consts::PI / 180.0;
/// Bias uncertainty (rad/s) whose growth time `bias_forgetting_time_s` defines.
const BIAS_FORGET_REF_RAD_S: f32 = 0.1 * core::f32::consts::PI / 180.0;

/// What one [`OriFilter::update`] produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OriOutput {
    /// Orientation sensor → world (ENU-like: z up; with a magnetometer, y points to magnetic
    /// north), `[w, x, y, z]`. Without magnetometer data this equals `quat_6d`.
    pub quat: Quat,
    /// Heading-free (6D) orientation sensor → world: inclination from the accelerometer, heading
    /// from gyro integration only (it drifts slowly about world z), `[w, x, y, z]`.
    pub quat_6d: Quat,
    /// Current gyro bias estimate in the sensor frame, rad/s (subtract from raw rates).
    pub bias_rad_s: [f32; 3],
    /// Standard deviation of the bias estimate (rad/s), the largest over the three axes.
    pub bias_sigma_rad_s: f32,
    /// Input flags plus what the filter added (`AT_REST`, `ACC_DISTURBED`, `MAG_DISTURBED`,
    /// `INVALID_VALUE`, `GAP_BEFORE`, `BIAS_UPDATED`, saturation bits it detected).
    pub flags: SampleFlags,
    /// Whether the rest detector considers the sensor at rest.
    pub at_rest: bool,
    /// Whether the accelerometer reading deviated from gravity by more than the threshold.
    pub acc_disturbed: bool,
    /// Whether the magnetic field currently disagrees with the reference (heading correction off
    /// or reduced).
    pub mag_disturbed: bool,
    /// Rotation (rad) about world z from the 6D frame to the 9D frame (`quat = Rz(δ)·quat_6d`).
    pub heading_offset_rad: f32,
    /// Whether the filter has had magnetometer readings: `quat`'s heading is then referenced to
    /// the magnetic field (trust it while `mag_disturbed` is clear).
    pub mag_seen: bool,
}

impl OriOutput {
    /// The output before any update: identity orientations, zero bias, no flags.
    pub const EMPTY: Self = Self {
        quat: quat::IDENTITY,
        quat_6d: quat::IDENTITY,
        bias_rad_s: [0.0; 3],
        bias_sigma_rad_s: 0.0,
        flags: SampleFlags(0),
        at_rest: false,
        acc_disturbed: false,
        mag_disturbed: false,
        heading_offset_rad: 0.0,
        mag_seen: false,
    };
}

/// Second-order Butterworth low-pass over `N` values, as a continuous-time state-space system
/// (`x'' = ω²(u − x) − √2·ω·x'`, `ω = √2/τ`, i.e. cutoff `√2/(2πτ)` Hz) integrated with each
/// sample's own step, so irregular sample times need no coefficient recomputation. For its first
/// `τ` seconds it outputs the running mean of its input and starts from there (no start-up
/// transient from zero).
#[derive(Debug, Clone, Copy)]
struct Lp2<const N: usize> {
    x: [f32; N],
    v: [f32; N],
    n: u32,
    t_s: f32,
    /// Step coefficients of the last `(dt_s, tau_s)`: `[dt_s, tau_s, h, a, b, steps]`
    /// (recomputed only when the step or the time constant changes).
    coef: [f32; 6],
}

impl<const N: usize> Lp2<N> {
    const fn new() -> Self {
        Self {
            x: [0.0; N],
            v: [0.0; N],
            n: 0,
            t_s: 0.0,
            coef: [f32::NAN; 6],
        }
    }

    #[inline]
    fn reset(&mut self) {
        self.n = 0;
        self.t_s = 0.0;
    }

    #[inline]
    fn initialising(&self) -> bool {
        self.n == 0
    }

    /// Feeds `u` after a step of `dt_s` with time constant `tau_s`; returns the filtered value.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    fn update(&mut self, u: &[f32; N], dt_s: f32, tau_s: f32) -> [f32; N] {
        // The regular step first: the step and time constant of the cached coefficients (cached
        // only for a positive finite τ, so a NaN never matches), the start-up mean over, one
        // sub-step — what the general path below computes for it, with fewer tests.
        let [c_dt, c_tau, h, a, b, steps] = self.coef;
        if dt_s == c_dt && tau_s == c_tau && self.t_s >= tau_s && steps == 1.0 {
            for ((x, v), ui) in self.x.iter_mut().zip(self.v.iter_mut()).zip(u) {
                *v += a * (ui - *x) - b * *v;
                *x += h * *v;
            }
            return self.x;
        }
        self.update_general(u, dt_s, tau_s)
    }

    /// [`update`](Self::update) for every step (its regular-step shortcut aside). Always inlined
    /// into it, so that the split costs nothing where `update` itself is left to the compiler.
    #[inline(always)]
    fn update_general(&mut self, u: &[f32; N], dt_s: f32, tau_s: f32) -> [f32; N] {
        if !positive_finite(tau_s) {
            // No (or an invalid) time constant: no filtering.
            self.x = *u;
            self.v = [0.0; N];
            self.n = self.n.saturating_add(1);
            return self.x;
        }
        if self.t_s < tau_s {
            self.n = self.n.saturating_add(1);
            self.t_s += dt_s;
            let k = 1.0 / self.n as f32;
            for ((x, v), ui) in self.x.iter_mut().zip(self.v.iter_mut()).zip(u) {
                *x += k * (ui - *x);
                *v = 0.0;
            }
            return self.x;
        }
        if self.coef[0] != dt_s || self.coef[1] != tau_s {
            let w = core::f32::consts::SQRT_2 / tau_s;
            // Semi-implicit Euler is accurate and stable for w·h ≤ 0.5; a longer step (a gap,
            // or a very short τ) is split, and beyond 16 sub-steps the filter settles on the
            // input.
            let steps = libm::ceilf(w * dt_s / 0.5).max(1.0);
            let h = dt_s / steps;
            self.coef = [
                dt_s,
                tau_s,
                h,
                w * w * h,
                core::f32::consts::SQRT_2 * w * h,
                steps,
            ];
        }
        let [_, _, h, a, b, steps] = self.coef;
        if steps > 16.0 {
            self.x = *u;
            self.v = [0.0; N];
            return self.x;
        }
        // (One sub-step is the regular case: the loop below with its count conversion costs
        // more than the step itself.)
        let n = if steps == 1.0 { 1 } else { steps as u32 };
        for _ in 0..n {
            for ((x, v), ui) in self.x.iter_mut().zip(self.v.iter_mut()).zip(u) {
                *v += a * (ui - *x) - b * *v;
                *x += h * *v;
            }
        }
        self.x
    }
}

/// Whether a gyro reading is the usual one, for which [`gyr_validity`] answers `(present,
/// true, false)`: each present axis under the range (which a non-finite value is not) and no
/// saturation flag. [`OriFilter::update_into`] takes it in this one test (and the accelerometer's
/// in [`acc_usual`]); measured by callgrind on the replay, the axis-by-axis tests of the two
/// sensors cost about 50 instructions per sample more.
#[inline(always)]
fn gyr_usual(gyr: &[f32; 3], present: [bool; 3], range_rad_s: f32, input: SampleFlags) -> bool {
    !input.contains(SampleFlags::GYR_SATURATED)
        && (!present[0] || f32::abs(gyr[0]) < range_rad_s)
        && (!present[1] || f32::abs(gyr[1]) < range_rad_s)
        && (!present[2] || f32::abs(gyr[2]) < range_rad_s)
}

/// Whether an accelerometer reading is the usual one, for which [`acc_validity`] answers
/// `(true, false, false)`: every axis under the range, no saturation flag.
#[inline(always)]
fn acc_usual(acc: &[f32; 3], range_m_s2: f32, input: SampleFlags) -> bool {
    !input.contains(SampleFlags::ACC_SATURATED)
        && f32::abs(acc[0]) < range_m_s2
        && f32::abs(acc[1]) < range_m_s2
        && f32::abs(acc[2]) < range_m_s2
}

/// The axis-by-axis gyro test of [`OriFilter::update_into`] (the readings [`gyr_usual`] does
/// not take): which axes are usable (present and finite), whether every present axis is,
/// and whether the reading is saturated (flagged on input, or a usable axis at or beyond
/// `range_rad_s`).
#[cold]
#[inline(never)]
fn gyr_validity(
    gyr: &[f32; 3],
    present: [bool; 3],
    range_rad_s: f32,
    input: SampleFlags,
) -> ([bool; 3], bool, bool) {
    let ok = [
        present[0] && gyr[0].is_finite(),
        present[1] && gyr[1].is_finite(),
        present[2] && gyr[2].is_finite(),
    ];
    let all = (ok[0] || !present[0]) && (ok[1] || !present[1]) && (ok[2] || !present[2]);
    let mut sat = input.contains(SampleFlags::GYR_SATURATED);
    for i in 0..3 {
        if ok[i] && f32::abs(gyr[i]) >= range_rad_s {
            sat = true;
        }
    }
    (ok, all, sat)
}

/// The full accelerometer test of [`OriFilter::update_into`] (the readings [`acc_usual`]
/// does not take): whether the reading is usable, whether it is invalid (partly missing or
/// non-finite; an entirely absent one, all NaN, is not), and whether it is saturated (flagged on
/// input, or a finite reading with an axis at or beyond `range_m_s2`, which makes it unusable).
#[cold]
#[inline(never)]
fn acc_validity(acc: &[f32; 3], range_m_s2: f32, input: SampleFlags) -> (bool, bool, bool) {
    let absent = acc[0].is_nan() && acc[1].is_nan() && acc[2].is_nan();
    let finite = quat::all_finite(acc);
    let sat = input.contains(SampleFlags::ACC_SATURATED)
        || (finite && acc.iter().any(|a| f32::abs(*a) >= range_m_s2));
    (finite && !sat, !finite && !absent, sat)
}

/// First-order gain for a step of `dt_s` and time constant `tau_s` (backward Euler).
#[inline]
fn gain(dt_s: f32, tau_s: f32) -> f32 {
    if tau_s <= 0.0 {
        1.0
    } else {
        dt_s / (tau_s + dt_s)
    }
}

/// Rotation matrix (row-major) of a unit quaternion.
#[inline]
fn rot_matrix(q: &Quat) -> [f32; 9] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// `diag(p, p, p)` (row-major) with the rows and columns of absent gyro axes zero (their bias is known to be
/// zero: a Kalman gain row of zero then never moves it).
const fn diag3_present(p: f32, present: [bool; 3]) -> [f32; 9] {
    let d = [
        if present[0] { p } else { 0.0 },
        if present[1] { p } else { 0.0 },
        if present[2] { p } else { 0.0 },
    ];
    [d[0], 0.0, 0.0, 0.0, d[1], 0.0, 0.0, 0.0, d[2]]
}

/// The largest standard deviation (rad/s) on the diagonal of a bias covariance kept in units
/// of `BIAS_UNIT_RAD_S²`.
#[inline]
fn bias_sigma(p: &[f32; 9]) -> f32 {
    quat::sqrt(p[0].max(p[4]).max(p[8])) * BIAS_UNIT_RAD_S
}

/// `a · b` for row-major 3×3 matrices.
#[inline]
fn mat_mul(a: &[f32; 9], b: &[f32; 9]) -> [f32; 9] {
    let mut c = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            c[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
        }
    }
    c
}

/// `a · bᵀ` for row-major 3×3 matrices.
#[inline]
fn mat_mul_bt(a: &[f32; 9], b: &[f32; 9]) -> [f32; 9] {
    let mut c = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            c[3 * i + j] =
                a[3 * i] * b[3 * j] + a[3 * i + 1] * b[3 * j + 1] + a[3 * i + 2] * b[3 * j + 2];
        }
    }
    c
}

/// Inverse of a 3×3 matrix, `None` when it is (numerically) singular.
#[inline]
fn mat_inv(m: &[f32; 9]) -> Option<[f32; 9]> {
    let c00 = m[4] * m[8] - m[5] * m[7];
    let c01 = m[5] * m[6] - m[3] * m[8];
    let c02 = m[3] * m[7] - m[4] * m[6];
    let det = m[0] * c00 + m[1] * c01 + m[2] * c02;
    if !det.is_finite() || f32::abs(det) < 1e-30 {
        return None;
    }
    let id = 1.0 / det;
    Some([
        c00 * id,
        (m[2] * m[7] - m[1] * m[8]) * id,
        (m[1] * m[5] - m[2] * m[4]) * id,
        c01 * id,
        (m[0] * m[8] - m[2] * m[6]) * id,
        (m[2] * m[3] - m[0] * m[5]) * id,
        c02 * id,
        (m[1] * m[6] - m[0] * m[7]) * id,
        (m[0] * m[4] - m[1] * m[3]) * id,
    ])
}

/// The mutable state of an [`OriFilter`] (small, `Copy`, no heap).
#[derive(Debug, Clone, Copy)]
struct OriState {
    /// Whether a first sample has set the clock.
    started: bool,
    last_t_us: u64,
    /// The 6D orientation `q_acc ⊗ q_gyr`, sensor → 6D world frame, where `q_gyr` (sensor →
    /// almost-inertial frame I) is the gyro strapdown integration: kept as the product and
    /// integrated directly (`q6 ← q6 ⊗ Δq` is `q_gyr ← q_gyr ⊗ Δq` seen through `q_acc`), so
    /// the per-sample output and the rotation of the accelerometer need no product with
    /// `q_acc`; a correction `q_acc ← c ⊗ q_acc` is `q6 ← c ⊗ q6`.
    q6: Quat,
    /// Inclination correction: I → 6D world frame.
    q_acc: Quat,
    /// `[cos(δ/2), sin(δ/2)]` of the heading offset δ (6D → 9D world frame).
    heading_cs: [f32; 2],
    heading_rad: f32,
    /// Accelerometer low-pass in frame I.
    acc_lp: Lp2<3>,
    /// Low-pass of the rotation matrix and of the bias seen in the world frame (motion bias KF).
    r_lp: Lp2<9>,
    rb_lp: Lp2<2>,
    /// Low-pass of the squared bias-corrected rotation rate ((rad/s)²) over `tau_acc_s`.
    gyr_ms_lp: Lp2<1>,
    /// A gyro axis has been missing for longer than `max_dt_s`: no bias update can run, so
    /// the motion-bias low-passes (`r_lp`, `rb_lp`, `gyr_ms_lp`) are not kept; they restart
    /// when the gyro is complete again.
    bias_lp_idle: bool,
    bias_rad_s: [f32; 3],
    /// Bias covariance in (0.01 °/s)², row-major.
    bias_p: [f32; 9],
    /// Standard deviation (rad/s) of the bias estimate, the largest over the axes of `bias_p`
    /// (every output reports it; written only with `bias_p`, by `set_bias_p`).
    bias_sigma_rad_s: f32,
    rest_gyr_lp: Lp2<3>,
    /// The previous sample's `AT_REST` input flag (with `rest_follows_input_flag`).
    input_rest_prev: bool,
    /// Whether the filter follows the input's `AT_REST`: `rest_follows_input_flag` and a sample
    /// has carried the flag (set once, read by the rest test and the rest bias update).
    follow_input_rest: bool,
    rest_acc_lp: Lp2<3>,
    rest_gyr_lp_last: [f32; 3],
    rest_t_s: f32,
    at_rest: bool,
    gyr_was_saturated: bool,
    /// Last valid raw gyro reading per axis (rad/s) and how long (s) it has been held.
    last_gyr_rad_s: [f32; 3],
    gyr_hold_s: f32,
    /// Squared bias-corrected rate of the latest sample ((rad/s)²).
    last_w2: f32,
    recovery_left_s: f32,
    acc_disturbed: bool,
    /// The current correction block: sum of the accelerometer readings rotated into the 6D
    /// world frame (m/s²), their count, the block's length (s), the sum of the squared rates
    /// ((rad/s)²) and whether every sample of the block allowed a bias update.
    blk_acc_w_sum: [f32; 3],
    blk_n: u32,
    blk_dt_s: f32,
    blk_w2_sum: f32,
    blk_bias_ok: bool,
    /// The magnetic reference and disturbance state (the heading itself is above).
    mag: MagState,
}

/// The magnetic field as recent readings show it, to restart a filter's magnetic reference
/// from ([`OriFilter::restart_mag_reference`]), e.g. averaged over the readings a live
/// calibration was fitted on, each corrected and rotated into the filter's 6D world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagReference {
    /// Heading offset from the 6D world frame to the magnetic one (rad): the angle of the
    /// horizontal field from +y towards +x, which [`OriOutput::heading_offset_rad`] converges
    /// to.
    pub heading_offset_rad: f32,
    /// Field magnitude, in the readings' unit.
    pub norm: f32,
    /// Dip angle (rad, positive below the horizon).
    pub dip_rad: f32,
}

impl MagReference {
    /// The circular mean heading offset and the mean norm and dip of `fields`, each a corrected
    /// field already rotated into the 6D world frame (z up). `None` for no usable field (zero,
    /// not finite, or horizontal parts that cancel).
    pub fn from_world_fields(fields: impl IntoIterator<Item = [f32; 3]>) -> Option<Self> {
        let (mut s, mut c, mut norm, mut dip, mut n) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0u32);
        for me in fields {
            let h = quat::sqrt(me[0] * me[0] + me[1] * me[1]);
            let len = quat::sqrt(quat::norm2(&me));
            if !(h > 0.0 && len.is_finite()) {
                continue;
            }
            s += me[0] / h;
            c += me[1] / h;
            norm += len;
            dip += -libm::atan2f(me[2], h);
            n += 1;
        }
        if n == 0 || s * s + c * c < 1e-12 {
            return None;
        }
        let k = 1.0 / n as f32;
        let r = Self {
            heading_offset_rad: libm::atan2f(s, c),
            norm: norm * k,
            dip_rad: dip * k,
        };
        r.is_valid().then_some(r)
    }

    fn is_valid(&self) -> bool {
        self.heading_offset_rad.is_finite()
            && self.norm.is_finite()
            && self.norm > 0.0
            && self.dip_rad.is_finite()
    }
}

/// What the filter has learnt about the magnetic field, all of which
/// [`OriFilter::restart_mag_reference`] forgets.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MagState {
    mag_norm_dip_lp: [f32; 2],
    mag_lp_started: bool,
    mag_ref_norm: f32,
    mag_ref_dip_rad: f32,
    mag_cand_norm: f32,
    mag_cand_dip_rad: f32,
    mag_cand_t_s: f32,
    mag_undisturbed_t_s: f32,
    mag_reject_t_s: f32,
    mag_disturbed: bool,
    k_mag_init: f32,
    mag_seen: bool,
}

impl MagState {
    const fn new() -> Self {
        Self {
            mag_norm_dip_lp: [0.0; 2],
            mag_lp_started: false,
            mag_ref_norm: 0.0,
            mag_ref_dip_rad: 0.0,
            mag_cand_norm: -1.0,
            mag_cand_dip_rad: 0.0,
            mag_cand_t_s: 0.0,
            mag_undisturbed_t_s: 0.0,
            mag_reject_t_s: 0.0,
            mag_disturbed: true,
            k_mag_init: 1.0,
            mag_seen: false,
        }
    }
}

impl OriState {
    /// Sets the bias covariance and the standard deviation derived from it.
    fn set_bias_p(&mut self, p: [f32; 9]) {
        self.bias_p = p;
        self.bias_sigma_rad_s = bias_sigma(&p);
    }

    fn new(p0: f32, gyr_axes_present: [bool; 3]) -> Self {
        let bias_p = diag3_present(p0, gyr_axes_present);
        Self {
            started: false,
            last_t_us: 0,
            q6: quat::IDENTITY,
            q_acc: quat::IDENTITY,
            heading_cs: [1.0, 0.0],
            heading_rad: 0.0,
            acc_lp: Lp2::new(),
            r_lp: Lp2::new(),
            rb_lp: Lp2::new(),
            gyr_ms_lp: Lp2::new(),
            bias_lp_idle: false,
            bias_rad_s: [0.0; 3],
            bias_p,
            bias_sigma_rad_s: bias_sigma(&bias_p),
            rest_gyr_lp: Lp2::new(),
            input_rest_prev: false,
            follow_input_rest: false,
            rest_acc_lp: Lp2::new(),
            rest_gyr_lp_last: [0.0; 3],
            rest_t_s: 0.0,
            at_rest: false,
            gyr_was_saturated: false,
            last_gyr_rad_s: [0.0; 3],
            gyr_hold_s: 0.0,
            last_w2: 0.0,
            recovery_left_s: 0.0,
            acc_disturbed: false,
            blk_acc_w_sum: [0.0; 3],
            blk_n: 0,
            blk_dt_s: 0.0,
            blk_w2_sum: 0.0,
            blk_bias_ok: true,
            mag: MagState::new(),
        }
    }
}

/// Per-sensor orientation filter for 6D (gyro + accelerometer) and 9D (+ magnetometer) input.
///
/// Design (after VQF, Laidig & Seel 2023, with additions): the gyro is integrated into an
/// almost-inertial frame; the accelerometer, rotated into that frame and low-pass filtered there
/// (so external accelerations average out instead of tilting the estimate), gives the
/// inclination correction; the magnetometer gives a separate heading correction that never
/// touches the inclination. A 3-state Kalman filter estimates the gyro bias in motion (from the
/// inclination corrections) and, with higher confidence, at rest. On top of VQF it takes the
/// step from each sample's `t_us` (irregular rates, gaps), skips non-finite and saturated values
/// per sensor, holds the last valid gyro reading over a missing one, re-initialises the
/// inclination after a gyro saturation or a gap instead of waiting for the slow low-pass to forget
/// the corrupted past, and weighs the motion bias measurement by the rotation rate: gyro scale
/// and misalignment errors (`gyr_scale_sigma`, 0.2 % by default) make fast rotations look like
/// bias, which VQF would learn and then carry into the heading once the sensor turns. Behind
/// [`crate::pipeline`] (the tracker's filters) it rests when the pipeline's stricter rest
/// detector says so and its own test does not object ([`OriParams::rest_follows_input_flag`]):
/// VQF's own test takes the slow first second of a motion for rest and learns its rate as bias.
///
/// Recovery after a gyro saturation: the gravity reference is rebuilt from the samples after the
/// saturation ends (a running mean that turns into the usual low-pass after `tau_acc_s`), and the
/// bias estimation pauses for `recovery_s`. The inclination error falls below 2° at once in slow
/// motion (measured 0.01 s after a 0.3 s whip at 12 rad/s with a 6 rad/s gyro range that left a
/// 92° error) and within 0.5 s in any case tested (`tests/ori_filter.rs`,
/// `recovers_from_gyro_saturation`); during strong external accelerations right after the event
/// the running mean needs correspondingly longer. In 6D the heading error accumulated during the
/// saturation is unobservable and stays; in 9D the heading re-converges at the initial fast gain.
#[derive(Debug, Clone, Copy)]
pub struct OriFilter {
    params: OriParams,
    p0: f32,
    v_rate: f32,
    state: OriState,
}

impl OriFilter {
    /// A filter at identity orientation and zero bias with the given parameters.
    pub fn new(params: OriParams) -> Self {
        let p0 = sq(params.bias_sigma_init_rad_s / BIAS_UNIT_RAD_S);
        let v_rate =
            sq(BIAS_FORGET_REF_RAD_S / BIAS_UNIT_RAD_S) / params.bias_forgetting_time_s.max(1e-3);
        Self {
            params,
            p0,
            v_rate,
            state: OriState::new(p0, params.gyr_axes_present),
        }
    }

    /// The parameters the filter was built with.
    pub fn params(&self) -> &OriParams {
        &self.params
    }

    /// Forgets everything (orientation, bias, rest, magnetic reference).
    pub fn reset(&mut self) {
        self.state = OriState::new(self.p0, self.params.gyr_axes_present);
    }

    /// Current heading-free (6D) orientation sensor → world, `[w, x, y, z]`.
    pub fn quat_6d(&self) -> Quat {
        self.state.q6
    }

    /// Current orientation sensor → world including the magnetometer heading, `[w, x, y, z]`.
    pub fn quat_9d(&self) -> Quat {
        let [c, s] = self.state.heading_cs;
        quat::mul(&[c, 0.0, 0.0, s], &self.quat_6d())
    }

    /// Current gyro bias estimate (rad/s, sensor frame).
    pub fn bias_rad_s(&self) -> [f32; 3] {
        self.state.bias_rad_s
    }

    /// Sets the bias estimate (rad/s, sensor frame), e.g. from a calibration, with standard
    /// deviation `sigma_rad_s`. Absent gyro axes ([`OriParams::gyr_axes_present`]) keep a zero
    /// bias.
    pub fn set_bias(&mut self, bias_rad_s: [f32; 3], sigma_rad_s: f32) {
        if quat::all_finite(&bias_rad_s) && sigma_rad_s.is_finite() && sigma_rad_s >= 0.0 {
            let present = self.params.gyr_axes_present;
            self.state.bias_rad_s =
                core::array::from_fn(|i| if present[i] { bias_rad_s[i] } else { 0.0 });
            self.state
                .set_bias_p(diag3_present(sq(sigma_rad_s / BIAS_UNIT_RAD_S), present));
        }
    }

    /// Forgets the magnetic reference (field norm and dip, disturbance state) and takes the
    /// heading from the next magnetometer reading as at the first one, keeping the 6D
    /// orientation and the bias. For when the magnetometer's calibration changes mid-stream:
    /// the corrected field differs from the one the reference was learnt on, and would
    /// otherwise count as a disturbance (readings ignored for up to
    /// [`OriParams::mag_max_rejection_s`]) before it became the new reference.
    ///
    /// With `from`, what recent readings said of the corrected field (e.g. the window a live
    /// calibration was fitted on): the heading offset, the field's norm and dip are taken from
    /// it at once, the field counts as undisturbed, and the heading goes on at the regular gain
    /// ([`OriParams::tau_mag_s`]), instead of being averaged afresh from the next readings while
    /// the sensor may be moving fast.
    pub fn restart_mag_reference(&mut self, from: Option<&MagReference>) {
        self.state.mag = MagState::new();
        let Some(r) = from.filter(|r| r.is_valid()) else {
            return;
        };
        let s = &mut self.state;
        s.mag.mag_seen = true;
        s.mag.k_mag_init = 0.0;
        s.mag.mag_norm_dip_lp = [r.norm, r.dip_rad];
        s.mag.mag_lp_started = true;
        s.mag.mag_ref_norm = r.norm;
        s.mag.mag_ref_dip_rad = r.dip_rad;
        s.mag.mag_cand_norm = r.norm;
        s.mag.mag_cand_dip_rad = r.dip_rad;
        s.mag.mag_disturbed = false;
        s.mag.mag_undisturbed_t_s = self.params.mag_min_undisturbed_s;
        s.heading_rad = quat::wrap_pi(r.heading_offset_rad);
        let h = 0.5 * s.heading_rad;
        s.heading_cs = [libm::cosf(h), libm::sinf(h)];
    }

    /// Feeds one sample and returns the updated estimate. Never panics; a non-finite or saturated
    /// value is skipped (its sensor's update is left out) and flagged.
    pub fn update(&mut self, sample: &ImuSample) -> OriOutput {
        let mut out = OriOutput::EMPTY;
        self.update_into(sample, &mut out);
        out
    }

    /// [`update`](Self::update) writing the estimate into `out` (no copy of the output through
    /// the stack: what a caller that keeps the latest output, like the tracker, wants).
    pub fn update_into(&mut self, sample: &ImuSample, out: &mut OriOutput) {
        let mut flags = sample.flags;
        let p = self.params;

        // Time step from the sample clock.
        let mut dt_s = 0.0_f32;
        let mut gap = false;
        if !self.state.started {
            self.state.started = true;
            self.state.last_t_us = sample.t_us;
        } else if sample.t_us <= self.state.last_t_us {
            // A repeated or backwards time stamp: nothing can be integrated.
            flags.insert(SampleFlags::INVALID_VALUE);
        } else {
            dt_s = (sample.t_us - self.state.last_t_us) as f32 * 1e-6;
            self.state.last_t_us = sample.t_us;
            if dt_s > p.max_dt_s {
                flags.insert(SampleFlags::GAP_BEFORE);
                dt_s = p.max_dt_s;
                gap = true;
            }
        }
        // (A `GAP_BEFORE` on the input — samples lost before this one, by the module's counter —
        // is passed on but needs no recovery when the step itself is short: the rate is
        // integrated over the real step. Recovering from one lost sample at 100 Hz cost a
        // simulated 5-link chain's outer hinge 0.8° RMS: `recovery` restarts the inclination
        // from the accelerometer, mid-motion.)

        // Gyro (an absent axis is neither read nor missing: its rate and bias stay 0).
        let gyr = &sample.gyr_rad_s;
        let present = p.gyr_axes_present;
        let range = p.gyr_range_rad_s;
        let (gyr_axes_ok, gyr_all, gyr_sat) = if gyr_usual(gyr, present, range, sample.flags) {
            (present, true, false)
        } else {
            gyr_validity(gyr, present, range, sample.flags)
        };
        if !gyr_all {
            flags.insert(SampleFlags::INVALID_VALUE);
        }
        if gyr_sat {
            flags.insert(SampleFlags::GYR_SATURATED);
        }
        // A missing or non-finite axis holds its last valid reading for up to `max_dt_s` (the best
        // prediction of a smooth rate); after that it contributes no rotation (rate = bias).
        if gyr_all {
            self.state.gyr_hold_s = 0.0;
        } else {
            self.state.gyr_hold_s += dt_s;
        }
        let hold = self.state.gyr_hold_s <= p.max_dt_s;
        if !hold {
            self.state.bias_lp_idle = true;
        } else if gyr_all && self.state.bias_lp_idle {
            let s = &mut self.state;
            s.bias_lp_idle = false;
            s.r_lp.reset();
            s.rb_lp.reset();
            s.gyr_ms_lp.reset();
        }
        let mut w = [0.0_f32; 3];
        for i in 0..3 {
            if gyr_axes_ok[i] {
                self.state.last_gyr_rad_s[i] = gyr[i];
                w[i] = gyr[i] - self.state.bias_rad_s[i];
            } else if hold {
                w[i] = self.state.last_gyr_rad_s[i] - self.state.bias_rad_s[i];
            }
        }
        self.state.last_w2 = quat::norm2(&w);
        if dt_s > 0.0 {
            // A saturated reading is integrated as the best available lower bound of the rate;
            // the recovery below repairs the inclination afterwards.
            let dq = quat::from_rotation_vector(&[w[0] * dt_s, w[1] * dt_s, w[2] * dt_s]);
            self.state.q6 = quat::normalize(&quat::mul(&self.state.q6, &dq));
        }

        // Recovery after a saturation ends or after a gap: rebuild the gravity reference.
        if (self.state.gyr_was_saturated && !gyr_sat) || gap {
            self.begin_recovery();
        }
        self.state.gyr_was_saturated = gyr_sat;
        if self.state.recovery_left_s > 0.0 {
            self.state.recovery_left_s -= dt_s;
        }
        let gyr_usable = gyr_all && !gyr_sat && dt_s > 0.0;

        // Accelerometer validity: an entirely absent accelerometer (all NAN) is simply skipped;
        // a partly missing or non-finite one is skipped and flagged.
        let acc = &sample.acc_m_s2;
        let mut acc_ok = acc_usual(acc, p.acc_range_m_s2, sample.flags);
        if !acc_ok {
            let (ok, invalid, sat) = acc_validity(acc, p.acc_range_m_s2, sample.flags);
            acc_ok = ok;
            if invalid {
                flags.insert(SampleFlags::INVALID_VALUE);
            }
            if sat {
                flags.insert(SampleFlags::ACC_SATURATED);
            }
        }
        let acc_n2 = quat::norm2(acc);
        if acc_ok && acc_n2 <= 1e-6 {
            // A zero specific force (free fall) carries no direction.
            acc_ok = false;
        }

        // Rest detection (needs a clean gyro and accelerometer).
        if dt_s > 0.0 && gyr_usable && acc_ok {
            // (Every present axis is finite here; an absent one rests at 0.)
            let g = [
                if present[0] { gyr[0] } else { 0.0 },
                if present[1] { gyr[1] } else { 0.0 },
                if present[2] { gyr[2] } else { 0.0 },
            ];
            let input_at_rest = sample.flags.contains(SampleFlags::AT_REST);
            self.state.follow_input_rest |= input_at_rest && p.rest_follows_input_flag;
            self.rest_step(&g, acc, dt_s, input_at_rest);
        } else if dt_s > 0.0 && (!gyr_usable || !acc_ok) {
            self.state.rest_t_s = 0.0;
            self.state.at_rest = false;
        }

        // Inclination correction and motion/rest bias estimation, once per block of at least
        // `correction_period_s` (see `OriParams`); the very first accelerometer reading starts
        // the inclination at once.
        self.state.acc_disturbed = false;
        let bias_ok = gyr_usable && self.state.recovery_left_s <= 0.0;
        if acc_ok {
            let s = &mut self.state;
            // The reading in the 6D world frame; the block sums it there (`q_acc` is constant
            // within a block, so the mean is turned into frame I once, when the block ends).
            let mut acc_w = quat::rotate(&s.q6, acc);
            let acc_w_sum = acc_w;
            // External acceleration = specific force in the world frame minus gravity.
            acc_w[2] -= STANDARD_GRAVITY_M_S2;
            s.acc_disturbed = quat::norm2(&acc_w) > sq(p.acc_dist_th_m_s2);
            let first = s.acc_lp.initialising() && dt_s == 0.0 && s.blk_n == 0;
            if dt_s > 0.0 || first {
                for (sum, a) in s.blk_acc_w_sum.iter_mut().zip(acc_w_sum) {
                    *sum += a;
                }
                s.blk_n += 1;
                s.blk_w2_sum += s.last_w2;
                s.blk_bias_ok &= bias_ok;
                s.blk_dt_s += if first { 1e-3 } else { dt_s };
            }
        } else if dt_s > 0.0 && self.state.blk_n > 0 {
            // A skipped accelerometer reading still lengthens the block it falls in.
            self.state.blk_dt_s += dt_s;
            self.state.blk_bias_ok &= bias_ok;
        }
        let s = &self.state;
        // (`!(a < b)`: a NaN period corrects at every sample.)
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let block_done = !(s.blk_dt_s < p.correction_period_s);
        if s.blk_n > 0 && (block_done || s.acc_lp.initialising()) {
            let inv_n = 1.0 / s.blk_n as f32;
            let acc_w = [
                s.blk_acc_w_sum[0] * inv_n,
                s.blk_acc_w_sum[1] * inv_n,
                s.blk_acc_w_sum[2] * inv_n,
            ];
            let acc_i = quat::rotate_inv(&s.q_acc, &acc_w);
            let w2 = s.blk_w2_sum * inv_n;
            let (dt_blk, blk_bias_ok) = (s.blk_dt_s, s.blk_bias_ok);
            self.reset_block();
            if self.acc_step(&acc_i, w2, dt_blk, blk_bias_ok) {
                flags.insert(SampleFlags::BIAS_UPDATED);
            }
        }
        if self.state.acc_disturbed {
            flags.insert(SampleFlags::ACC_DISTURBED);
        }

        // Heading correction from the magnetometer.
        if p.use_mag {
            let mag = &sample.mag;
            let mag_finite = quat::all_finite(mag);
            let mag_absent = mag[0].is_nan() && mag[1].is_nan() && mag[2].is_nan();
            if !mag_finite && !mag_absent {
                flags.insert(SampleFlags::INVALID_VALUE);
            }
            let mag_sat = sample.flags.contains(SampleFlags::MAG_SATURATED);
            if mag_finite
                && !mag_sat
                && quat::norm2(mag) > 0.0
                && (dt_s > 0.0 || !self.state.mag.mag_seen)
            {
                let dt_m = if dt_s > 0.0 { dt_s } else { 1e-3 };
                self.mag_step(mag, dt_m);
            }
            if self.state.mag.mag_seen && self.state.mag.mag_disturbed {
                flags.insert(SampleFlags::MAG_DISTURBED);
            }
        }

        if self.state.at_rest {
            flags.insert(SampleFlags::AT_REST);
        }
        self.output(flags, out);
    }

    /// Processes a slice of samples; `out` receives as many outputs as both slices allow.
    pub fn process(&mut self, samples: &[ImuSample], out: &mut [OriOutput]) {
        for (s, o) in samples.iter().zip(out.iter_mut()) {
            *o = self.update(s);
        }
    }

    fn output(&self, flags: SampleFlags, out: &mut OriOutput) {
        let q6 = self.quat_6d();
        out.quat = if self.state.mag.mag_seen {
            let [c, s] = self.state.heading_cs;
            quat::normalize(&quat::mul(&[c, 0.0, 0.0, s], &q6))
        } else {
            q6
        };
        out.quat_6d = q6;
        out.bias_rad_s = self.state.bias_rad_s;
        out.bias_sigma_rad_s = self.state.bias_sigma_rad_s;
        out.flags = flags;
        out.at_rest = self.state.at_rest;
        out.acc_disturbed = self.state.acc_disturbed;
        out.mag_disturbed = self.state.mag.mag_seen && self.state.mag.mag_disturbed;
        out.heading_offset_rad = self.state.heading_rad;
        out.mag_seen = self.state.mag.mag_seen;
    }

    /// Starts an empty correction block.
    fn reset_block(&mut self) {
        let s = &mut self.state;
        s.blk_acc_w_sum = [0.0; 3];
        s.blk_n = 0;
        s.blk_dt_s = 0.0;
        s.blk_w2_sum = 0.0;
        s.blk_bias_ok = true;
    }

    fn begin_recovery(&mut self) {
        // Readings of the block so far were rotated with the corrupted strapdown: drop them.
        self.reset_block();
        let s = &mut self.state;
        s.acc_lp.reset();
        s.r_lp.reset();
        s.rb_lp.reset();
        s.recovery_left_s = self.params.recovery_s;
        s.rest_t_s = 0.0;
        s.at_rest = false;
        if s.mag.mag_seen && !s.mag.mag_disturbed {
            s.mag.k_mag_init = 1.0;
        }
    }

    /// The rest test on one sample; `input_at_rest`: the sample's `AT_REST` flag, which with
    /// [`OriParams::rest_follows_input_flag`] (once a sample has carried it) decides together
    /// with this sample's own test.
    fn rest_step(&mut self, gyr: &[f32; 3], acc: &[f32; 3], dt_s: f32, input_at_rest: bool) {
        let p = &self.params;
        let s = &mut self.state;
        let tau = p.rest_filter_tau_s;
        let follow = s.follow_input_rest;
        if follow {
            // The pipeline's rest begins: it starts removing its own bias estimate now (a step
            // in this filter's input), so the rate's low-pass — the rest bias measurement —
            // starts again from the readings that follow.
            if input_at_rest && !s.input_rest_prev {
                s.rest_gyr_lp.reset();
            }
            s.input_rest_prev = input_at_rest;
        }
        let glp = s.rest_gyr_lp.update(gyr, dt_s, tau);
        s.rest_gyr_lp_last = glp;
        let alp = s.rest_acc_lp.update(acc, dt_s, tau);
        let dg = [gyr[0] - glp[0], gyr[1] - glp[1], gyr[2] - glp[2]];
        let da = [acc[0] - alp[0], acc[1] - alp[1], acc[2] - alp[2]];
        let clip = p.bias_clip_rad_s;
        // (The filtered rate's test first: while the sensor turns it holds at every sample and
        // decides at once, where the deviations, near their thresholds in the noise, made a
        // branch that mispredicted.)
        let moving = f32::abs(glp[0]) > clip
            || f32::abs(glp[1]) > clip
            || f32::abs(glp[2]) > clip
            || quat::norm2(&dg) >= sq(p.rest_th_gyr_rad_s)
            || quat::norm2(&da) >= sq(p.rest_th_acc_m_s2);
        if moving {
            s.rest_t_s = 0.0;
            s.at_rest = false;
        } else {
            s.rest_t_s += dt_s;
            if s.rest_t_s >= p.rest_min_s {
                s.at_rest = true;
            }
        }
        if follow {
            // The pipeline's detector has required its stillness for `min_duration_s` already;
            // counting `rest_min_s` again on top made a 3 s start rest too short for the filter
            // to rest at all (its own count could start only once the pipeline's bias removal
            // had brought the rate under the clip).
            s.at_rest = input_at_rest && !moving;
        }
    }

    /// Inclination correction from the mean specific force `acc_i` of a block (frame I, m/s²)
    /// lasting `dt_s`, with the block's mean squared rate `w2` ((rad/s)²); returns whether the
    /// bias was updated.
    fn acc_step(&mut self, acc_i: &[f32; 3], w2: f32, dt_s: f32, bias_ok: bool) -> bool {
        let p = self.params;
        let tau = p.tau_acc_s;
        let s = &mut self.state;

        let lp = s.acc_lp.update(acc_i, dt_s, tau);
        let mut acc_e = quat::rotate(&s.q_acc, &lp);
        let inv = quat::inv_sqrt(quat::norm2(&acc_e));
        if inv == 0.0 {
            return false;
        }
        for a in &mut acc_e {
            *a *= inv;
        }
        // Rotate the filtered gravity direction onto +z (shortest rotation).
        let qw = quat::sqrt(0.5 * (acc_e[2] + 1.0));
        let corr = if qw > 1e-6 {
            let h = 0.5 / qw;
            [qw, h * acc_e[1], -h * acc_e[0], 0.0]
        } else {
            [0.0, 1.0, 0.0, 0.0]
        };
        s.q_acc = quat::normalize(&quat::mul(&corr, &s.q_acc));
        s.q6 = quat::normalize(&quat::mul(&corr, &s.q6));

        // The motion bias estimate needs every gyro axis (see `OriParams::gyr_axes_present`).
        let present = p.gyr_axes_present;
        let motion_bias_est = p.motion_bias_est && present == [true; 3];
        if !(motion_bias_est || p.rest_bias_est) || s.bias_lp_idle {
            return false;
        }
        let b = s.bias_rad_s;
        let (r_lp, w2_lp, rb_lp) = if motion_bias_est {
            let r = rot_matrix(&s.q6);
            let rb = [
                r[0] * b[0] + r[1] * b[1] + r[2] * b[2],
                r[3] * b[0] + r[4] * b[1] + r[5] * b[2],
            ];
            let r_lp = s.r_lp.update(&r, dt_s, tau);
            let [w2_lp] = s.gyr_ms_lp.update(&[w2], dt_s, tau);
            let rb_lp = s.rb_lp.update(&rb, dt_s, tau);
            (r_lp, w2_lp, rb_lp)
        } else {
            ([0.0; 9], 0.0, [0.0; 2])
        };
        if !bias_ok {
            return false;
        }

        // Process noise: the bias may wander (covariance grows up to its initial value; an
        // absent axis's bias stays known).
        let v = self.v_rate * dt_s;
        let mut grown = s.bias_p;
        for (k, i) in [0, 4, 8].into_iter().enumerate() {
            if present[k] && grown[i] < self.p0 {
                grown[i] += v;
            }
        }
        s.set_bias_p(grown);
        // Behind the pipeline the rest low-pass restarts with each rest: until it has one time
        // constant of readings it is a mean of a few (noisier than the rest measurement noise
        // says), and at rest there is no update.
        let rest_update = s.at_rest
            && p.rest_bias_est
            && !(s.follow_input_rest && s.rest_gyr_lp.t_s < p.rest_filter_tau_s);
        let (e, h, wdiag) = if rest_update {
            let pr = sq(p.bias_sigma_rest_rad_s / BIAS_UNIT_RAD_S);
            let wr = pr * pr / v + pr;
            let g = s.rest_gyr_lp_last;
            (
                [g[0] - b[0], g[1] - b[1], g[2] - b[2]],
                [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                [wr, wr, wr],
            )
        } else if motion_bias_est && !s.at_rest {
            let pm = sq(p.bias_sigma_motion_rad_s / BIAS_UNIT_RAD_S);
            // Scale-factor and misalignment errors look like a rate-proportional bias: inflate
            // the measurement noise by (σ_motion² + (s·|ω|)²) / σ_motion².
            let inflate = 1.0
                + sq(p.gyr_scale_sigma) * w2_lp.max(0.0) / sq(p.bias_sigma_motion_rad_s).max(1e-12);
            let wm = (pm * pm / v + pm) * inflate;
            let wv = wm / p.bias_vertical_forgetting_factor.max(1e-10);
            let rl = r_lp;
            (
                [
                    -acc_e[1] / dt_s + rb_lp[0] - (rl[0] * b[0] + rl[1] * b[1] + rl[2] * b[2]),
                    acc_e[0] / dt_s + rb_lp[1] - (rl[3] * b[0] + rl[4] * b[1] + rl[5] * b[2]),
                    -(rl[6] * b[0] + rl[7] * b[1] + rl[8] * b[2]),
                ],
                rl,
                [wm, wm, wv],
            )
        } else {
            return false;
        };
        let clip = p.bias_clip_rad_s;
        let e = [
            e[0].clamp(-clip, clip),
            e[1].clamp(-clip, clip),
            e[2].clamp(-clip, clip),
        ];
        // K = P Hᵀ (W + H P Hᵀ)⁻¹ ; b += K e ; P -= K H P
        let pht = mat_mul_bt(&s.bias_p, &h);
        let mut sm = mat_mul(&h, &pht);
        sm[0] += wdiag[0];
        sm[4] += wdiag[1];
        sm[8] += wdiag[2];
        let Some(si) = mat_inv(&sm) else {
            return false;
        };
        let kmat = mat_mul(&pht, &si);
        let mut nb = [0.0; 3];
        for i in 0..3 {
            nb[i] = b[i] + kmat[3 * i] * e[0] + kmat[3 * i + 1] * e[1] + kmat[3 * i + 2] * e[2];
        }
        let kh = mat_mul(&kmat, &h);
        let khp = mat_mul(&kh, &s.bias_p);
        let mut np = s.bias_p;
        for i in 0..9 {
            np[i] -= khp[i];
        }
        // Keep P symmetric.
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            let m = 0.5 * (np[3 * i + j] + np[3 * j + i]);
            np[3 * i + j] = m;
            np[3 * j + i] = m;
        }
        if !quat::all_finite(&nb) || np.iter().any(|x| !x.is_finite()) {
            return false;
        }
        s.bias_rad_s = [
            nb[0].clamp(-clip, clip),
            nb[1].clamp(-clip, clip),
            nb[2].clamp(-clip, clip),
        ];
        s.set_bias_p(np);
        true
    }

    fn mag_step(&mut self, mag: &[f32; 3], dt_s: f32) {
        let p = self.params;
        let q6 = self.quat_6d();
        let s = &mut self.state;
        let me = quat::rotate(&q6, mag);
        let first = !s.mag.mag_seen;
        s.mag.mag_seen = true;

        if p.mag_dist_rejection {
            let norm = quat::sqrt(quat::norm2(&me));
            if norm <= 0.0 {
                return;
            }
            // Dip angle (rad, positive below the horizon) as atan2 of the vertical and horizontal
            // parts: f32 arithmetic only (libm's asinf works in f64, soft-float on a Cortex-M4F).
            let dip = -libm::atan2f(me[2], quat::sqrt(me[0] * me[0] + me[1] * me[1]));
            if !s.mag.mag_lp_started {
                s.mag.mag_norm_dip_lp = [norm, dip];
                s.mag.mag_lp_started = true;
            } else {
                let k = gain(dt_s, p.mag_current_tau_s);
                s.mag.mag_norm_dip_lp[0] += k * (norm - s.mag.mag_norm_dip_lp[0]);
                s.mag.mag_norm_dip_lp[1] += k * (dip - s.mag.mag_norm_dip_lp[1]);
            }
            let [n, d] = s.mag.mag_norm_dip_lp;
            let k_ref = gain(dt_s, p.mag_ref_tau_s);

            // Is the current field the reference field?
            if f32::abs(n - s.mag.mag_ref_norm) < p.mag_norm_th * s.mag.mag_ref_norm
                && f32::abs(d - s.mag.mag_ref_dip_rad) < p.mag_dip_th_rad
            {
                s.mag.mag_undisturbed_t_s += dt_s;
                if s.mag.mag_undisturbed_t_s >= p.mag_min_undisturbed_s {
                    s.mag.mag_disturbed = false;
                    s.mag.mag_ref_norm += k_ref * (n - s.mag.mag_ref_norm);
                    s.mag.mag_ref_dip_rad += k_ref * (d - s.mag.mag_ref_dip_rad);
                }
            } else {
                s.mag.mag_undisturbed_t_s = 0.0;
                s.mag.mag_disturbed = true;
            }

            // A new homogeneous field that persists during motion becomes the reference.
            if f32::abs(n - s.mag.mag_cand_norm) < p.mag_norm_th * s.mag.mag_cand_norm
                && f32::abs(d - s.mag.mag_cand_dip_rad) < p.mag_dip_th_rad
            {
                if quat::norm2(&s.rest_gyr_lp_last) >= sq(p.mag_new_min_gyr_rad_s) {
                    s.mag.mag_cand_t_s += dt_s;
                }
                s.mag.mag_cand_norm += k_ref * (n - s.mag.mag_cand_norm);
                s.mag.mag_cand_dip_rad += k_ref * (d - s.mag.mag_cand_dip_rad);
                if s.mag.mag_disturbed
                    && (s.mag.mag_cand_t_s >= p.mag_new_time_s
                        || (s.mag.mag_ref_norm == 0.0
                            && s.mag.mag_cand_t_s >= p.mag_new_first_time_s))
                {
                    s.mag.mag_ref_norm = s.mag.mag_cand_norm;
                    s.mag.mag_ref_dip_rad = s.mag.mag_cand_dip_rad;
                    s.mag.mag_disturbed = false;
                    s.mag.mag_undisturbed_t_s = p.mag_min_undisturbed_s;
                }
            } else {
                s.mag.mag_cand_t_s = 0.0;
                s.mag.mag_cand_norm = n;
                s.mag.mag_cand_dip_rad = d;
            }
        } else {
            s.mag.mag_disturbed = false;
        }

        // Heading disagreement: rotate the field by the current offset; it should point to +y.
        let [c, sn] = s.heading_cs;
        let (cd, sd) = (c * c - sn * sn, 2.0 * c * sn);
        let mx = cd * me[0] - sd * me[1];
        let my = sd * me[0] + cd * me[1];
        if mx == 0.0 && my == 0.0 {
            return;
        }
        let dis = libm::atan2f(mx, my);

        let mut k = gain(dt_s, p.tau_mag_s);
        if p.mag_dist_rejection {
            if s.mag.mag_disturbed {
                if s.mag.mag_reject_t_s <= p.mag_max_rejection_s {
                    s.mag.mag_reject_t_s += dt_s;
                    k = 0.0;
                } else {
                    k /= p.mag_rejection_factor.max(1.0);
                }
            } else {
                s.mag.mag_reject_t_s =
                    (s.mag.mag_reject_t_s - p.mag_rejection_factor * dt_s).max(0.0);
            }
        }
        if first {
            s.mag.k_mag_init = 1.0;
        }
        if s.mag.k_mag_init != 0.0 {
            // Gain at least 1/N for the first samples: the heading converges immediately.
            if k < s.mag.k_mag_init {
                k = s.mag.k_mag_init;
            }
            s.mag.k_mag_init /= s.mag.k_mag_init + 1.0;
            if s.mag.k_mag_init * p.tau_mag_s < dt_s {
                s.mag.k_mag_init = 0.0;
            }
        }
        let step = k * dis;
        if step != 0.0 && step.is_finite() {
            s.heading_rad = quat::wrap_pi(s.heading_rad + step);
            let h = 0.5 * step;
            let (ch, sh) = if f32::abs(h) < 0.3 {
                let h2 = h * h;
                (
                    1.0 - h2 * 0.5 + h2 * h2 * (1.0 / 24.0),
                    h * (1.0 - h2 * (1.0 / 6.0) + h2 * h2 * (1.0 / 120.0)),
                )
            } else {
                (libm::cosf(h), libm::sinf(h))
            };
            let nc = c * ch - sn * sh;
            let ns = sn * ch + c * sh;
            let inv = quat::inv_sqrt(nc * nc + ns * ns);
            if inv > 0.0 {
                s.heading_cs = [nc * inv, ns * inv];
            }
        }
    }
}

#[inline]
fn sq(x: f32) -> f32 {
    x * x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Readings at and around the edges the one-test paths decide on.
    const EDGES: [f32; 11] = [
        0.0,
        -0.0,
        1.5,
        -1.5,
        4.0,
        -4.0,
        f32::MAX,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MIN_POSITIVE,
    ];
    /// Ranges: ordinary (4.0 is one of the readings), none, and invalid ones.
    const RANGES: [f32; 5] = [4.0, f32::INFINITY, f32::NAN, 0.0, -1.0];

    fn readings() -> impl Iterator<Item = [f32; 3]> {
        EDGES.into_iter().flat_map(|a| {
            EDGES
                .into_iter()
                .flat_map(move |b| EDGES.map(|c| [a, b, c]))
        })
    }

    fn inputs() -> [SampleFlags; 3] {
        [
            SampleFlags(0),
            SampleFlags(SampleFlags::GYR_SATURATED),
            SampleFlags(SampleFlags::ACC_SATURATED),
        ]
    }

    #[test]
    fn the_low_pass_regular_step_shortcut_computes_what_the_general_path_does() {
        let (mut fast, mut reference) = (Lp2::<2>::new(), Lp2::<2>::new());
        // Regular steps, a change of step, of τ, a gap that needs sub-steps, one beyond 16
        // sub-steps, an invalid τ, a NaN step and a reset, each followed by regular steps.
        let mut steps: Vec<(f32, f32)> = Vec::new();
        for (dt, tau, n) in [
            (1e-3, 0.05, 120),
            (2e-3, 0.05, 40),
            (2e-3, 0.2, 300),
            (0.09, 0.2, 3),
            (1e-3, 0.2, 30),
            (5.0, 0.2, 3),
            (1e-3, 0.2, 30),
            (1e-3, f32::NAN, 3),
            (1e-3, 0.2, 30),
            (f32::NAN, 0.2, 2),
            (1e-3, 0.2, 30),
        ] {
            steps.extend(core::iter::repeat_n((dt, tau), n));
        }
        for (k, &(dt, tau)) in steps.iter().enumerate() {
            if k == 400 {
                fast.reset();
                reference.reset();
            }
            let t = k as f32 * 1e-3;
            let u = [libm::sinf(7.0 * t) + 0.3, libm::cosf(3.0 * t) - 2.0];
            let got = fast.update(&u, dt, tau);
            let want = reference.update_general(&u, dt, tau);
            assert_eq!(
                got.map(f32::to_bits),
                want.map(f32::to_bits),
                "step {k} (dt {dt}, tau {tau}): {got:?} against {want:?}"
            );
        }
    }

    #[test]
    fn a_usual_gyro_reading_is_one_the_axis_by_axis_test_finds_usable() {
        let mut usual = 0;
        for g in readings() {
            for bits in 0..8u8 {
                let present = [bits & 1 != 0, bits & 2 != 0, bits & 4 != 0];
                for range in RANGES {
                    for input in inputs() {
                        if gyr_usual(&g, present, range, input) {
                            usual += 1;
                            assert_eq!(
                                gyr_validity(&g, present, range, input),
                                (present, true, false),
                                "gyr {g:?} present {present:?} range {range} input {input:?}"
                            );
                        }
                    }
                }
            }
        }
        assert!(usual > 1000, "the grid has usual readings ({usual})");
    }

    #[test]
    fn a_usual_accelerometer_reading_is_one_the_full_test_finds_usable() {
        let mut usual = 0;
        for a in readings() {
            for range in RANGES {
                for input in inputs() {
                    if acc_usual(&a, range, input) {
                        usual += 1;
                        assert_eq!(
                            acc_validity(&a, range, input),
                            (true, false, false),
                            "acc {a:?} range {range} input {input:?}"
                        );
                    }
                }
            }
        }
        assert!(usual > 100, "the grid has usual readings ({usual})");
    }
}
