//! Rest detection and static calibration from a rest period (SEED §2 bias, §3 `R`).
//!
//! - [`RestDetector`]: the sensor is *at rest* once, continuously for at least
//!   [`RestConfig::min_duration_s`] seconds, its signals are **stationary** and consistent with
//!   a sensor that does not turn:
//!   1. the gyro rate stays within [`RestConfig::gyr_dev_max_rad_s`] of its own running mean
//!      (this needs no knowledge of the bias);
//!   2. the running mean of the rate is a plausible *bias*: its norm is at most
//!      [`RestConfig::gyr_bias_max_rad_s`] (a generous limit for an uncalibrated part), and,
//!      when the caller knows the bias ([`RestDetector::update_with_bias`] with `Some(b)`),
//!      each reading is at most [`RestConfig::gyr_norm_max_rad_s`] away from it; when the
//!      bias was measured at rest in this run ([`RestDetector::update_with_fresh_bias`]),
//!      the running mean must also be within [`RestConfig::gyr_mean_fresh_max_rad_s`] of it,
//!      a bound that grows by [`RestConfig::gyr_mean_fresh_growth_rad_s2`] per second since
//!      that measurement (a MEMS bias drifts by far less than a slowly turning sensor moves);
//!   3. the specific force stays within [`RestConfig::acc_dev_max_m_s2`] of its running mean,
//!      `|f|` is within [`RestConfig::acc_g_tol_m_s2`] of g, and the *direction* of the mean
//!      specific force has not turned by more than [`RestConfig::acc_dir_max_rad`] since the
//!      still period began.
//!
//!   Running means are first-order low-passes with time constants in seconds computed from
//!   each sample's `dt`, so irregular sampling is fine. A gap longer than
//!   [`RestConfig::max_gap_s`] restarts the count. A gyro reading off its mean for at most
//!   [`RestConfig::spike_max_s`] (an isolated spike, e.g. the LPR503AL's ±100 °/s rest spikes
//!   when no median runs before the detector) is not at rest itself, but neither counts nor
//!   restarts the count, and does not enter the mean.
//!
//!   **What cannot be told apart.** A slow *constant* rotation gives a stationary gyro signal,
//!   exactly like a bias. Rotation about any axis that is not vertical turns the gravity
//!   direction: at rate `ω` about an axis at angle `φ` from the vertical the still period
//!   breaks after `acc_dir_max_rad / (ω·sin φ)` seconds, so with the defaults (1°, 1.5 s)
//!   rest is never declared for a steady `ω·sin φ` above 0.67 °/s, and slower tilting is at
//!   rest for at most `1° / (ω·sin φ)` s at a time. At the start of a stream the running mean
//!   is still settling (it lags a turn by up to `ω·τ`), which raises that bound to about
//!   1 °/s for the first seconds. Rotation **about the vertical** leaves the
//!   accelerometer unchanged: a constant yaw rate below [`RestConfig::gyr_bias_max_rad_s`]
//!   (default 10 °/s) is indistinguishable from a bias with gyro and accelerometer alone and
//!   is taken as rest while the bias is unknown; once it is known, below
//!   [`RestConfig::gyr_norm_max_rad_s`] (2 °/s) from it, and once it was measured in this run,
//!   below [`RestConfig::gyr_mean_fresh_max_rad_s`] (0.2 °/s) from it, plus the drift allowed
//!   since. Raise `gyr_bias_max_rad_s` for parts whose zero-rate offset can be larger (e.g.
//!   ±20 °/s), at the cost of that blind range. (A bias tracker that learns at every rest
//!   learns what passes as rest: with the 2 °/s bound alone the simulated gimbal's slow
//!   phases, exact sensors and all, were learnt as bias — `imu9-random` 6D RMSE up to 10°;
//!   the human arm's torso sway cost its joints 0.1–0.3°.)
//! - [`StaticCalibrator`]: accumulates a rest period and returns, per axis, the mean (the gyro
//!   bias, the at-rest specific force), the noise variance (for the KFs' `R`), the spread
//!   (max − min) and the drift (least-squares slope × duration), with the sample count; or a
//!   [`CalibrationError`] naming the axis and how far over its limit it was when the period
//!   was not at rest. Statistics use Welford's algorithm on values shifted by the first
//!   sample, which keeps `f32` accurate when the mean is large compared with the noise.
//!
//!   **Isolated outliers** are left out: a reading further from the period's level than both
//!   [`CAL_OUTLIER_SIGMAS`] standard deviations and the criteria's std limit (a spike the
//!   median before the calibrator let through, e.g. two ±100 °/s spikes in consecutive
//!   samples) is removed from every statistic, up to [`CAL_OUTLIERS_MAX`] − 1 per side and
//!   axis, and counted ([`StaticCalibration::gyr_outliers`]). One such reading among 2 500
//!   otherwise moves the bias by `spike / 2 500` (0.08 °/s for a doubled spike) and the std
//!   over its limit, so a still sensor was refused. The calibrator keeps the
//!   [`CAL_OUTLIERS_MAX`] highest and lowest readings of each axis to do this (no other
//!   storage); when all of them on one side are outliers there may be more than it kept, and
//!   that side is left as it is (a period with that many is judged as a whole, as before).

// Per-axis arithmetic over several parallel arrays reads best with an index.
#![allow(clippy::needless_range_loop)]

use core::fmt;

use crate::types::{STANDARD_GRAVITY_M_S2, Vec3, positive_finite};

const DEG: f32 = core::f32::consts::PI / 180.0;

/// Thresholds of the rest detector. Units in the field names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestConfig {
    /// Largest distance of each gyro reading from the *known* bias, rad/s (norm over the axes
    /// present). Only applied when the caller passes a bias.
    pub gyr_norm_max_rad_s: f32,
    /// Largest distance of the gyro rate from its own running mean, rad/s (norm).
    pub gyr_dev_max_rad_s: f32,
    /// Largest norm of the gyro rate's running mean that is still a plausible bias, rad/s:
    /// the limit on an uncalibrated zero-rate offset of the configured part.
    pub gyr_bias_max_rad_s: f32,
    /// Time constant of the running mean of the gyro rate, s.
    pub gyr_mean_tau_s: f32,
    /// Largest distance of the specific force from its running mean, m/s².
    pub acc_dev_max_m_s2: f32,
    /// Largest `| |f| − g |`, m/s². `f32::INFINITY` disables the check (e.g. accelerometer
    /// not scale-calibrated).
    pub acc_g_tol_m_s2: f32,
    /// Largest turn of the mean specific force's direction since the still period began,
    /// rad (what separates a slow tilt from a bias).
    pub acc_dir_max_rad: f32,
    /// Local gravity, m/s².
    pub gravity_m_s2: f32,
    /// Time constant of the running mean of the specific force, s.
    pub acc_mean_tau_s: f32,
    /// How long the conditions must hold before rest is declared, s.
    pub min_duration_s: f32,
    /// A step longer than this restarts the rest count, s.
    pub max_gap_s: f32,
    /// Longest run of gyro readings off their mean that is taken as an isolated spike (held,
    /// not counted, not averaged) rather than as motion, s.
    pub spike_max_s: f32,
    /// Largest distance of the gyro rate's running mean from a bias measured at rest in this
    /// run, rad/s (norm), right after that measurement
    /// ([`RestDetector::update_with_fresh_bias`]).
    pub gyr_mean_fresh_max_rad_s: f32,
    /// Growth of that bound per second since the measurement, rad/s²: the bias drift the
    /// detector allows for (once the bound reaches [`gyr_norm_max_rad_s`](Self::gyr_norm_max_rad_s)
    /// it no longer matters).
    pub gyr_mean_fresh_growth_rad_s2: f32,
}

impl Default for RestConfig {
    /// Gyro: 2 °/s deviation from its mean (τ = 0.5 s), mean within 2 °/s of a known bias and
    /// at most 10 °/s (the plausibility limit of an uncalibrated bias; the simulated LPR503AL
    /// has σ = 2 °/s per axis); accelerometer: 0.5 m/s² deviation (τ = 0.5 s), 0.5 m/s² from
    /// g, direction within 1°; 1.5 s minimum, 0.25 s max gap, spikes up to 0.02 s (two
    /// samples at 100 Hz). Thresholds of the same order as VQF's rest detection. A bias
    /// measured at rest in this run: the mean within 0.2 °/s of it, plus 0.01 °/s per second
    /// since (0.6 °/s per minute, a MEMS gyro warming up).
    ///
    /// (0.2 °/s from `imu-cli eval --seed 1..6`, best method, with the bound alone: 0.3 / 0.2 /
    /// 0.15 / 0.1 °/s gave chain32 mean RMSE 1.18 / 1.16 / 1.16 / 1.16° (none: 1.33), the
    /// human arm 0.77 / 0.75 / 0.74 / 0.74° (0.90), imu9-random 0.97 / 0.95 / 0.94 / 0.94°
    /// (1.04); the FANUC experiments, whose rests are real, within 0.005°.)
    fn default() -> Self {
        Self {
            gyr_norm_max_rad_s: 2.0 * DEG,
            gyr_dev_max_rad_s: 2.0 * DEG,
            gyr_bias_max_rad_s: 10.0 * DEG,
            gyr_mean_tau_s: 0.5,
            acc_dev_max_m_s2: 0.5,
            acc_g_tol_m_s2: 0.5,
            acc_dir_max_rad: 1.0 * DEG,
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            acc_mean_tau_s: 0.5,
            min_duration_s: 1.5,
            max_gap_s: 0.25,
            spike_max_s: 0.02,
            gyr_mean_fresh_max_rad_s: 0.2 * DEG,
            gyr_mean_fresh_growth_rad_s2: 0.01 * DEG,
        }
    }
}

/// Which condition last broke rest (for diagnostics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum RestViolation {
    /// A gyro reading is over [`RestConfig::gyr_norm_max_rad_s`] from the known bias.
    GyroNorm,
    /// The gyro rate left its running mean for longer than [`RestConfig::spike_max_s`].
    GyroDeviation,
    /// The gyro's running mean is over [`RestConfig::gyr_bias_max_rad_s`]: too large for a
    /// bias, the sensor turns.
    GyroBias,
    /// The gyro's running mean is further from a bias measured in this run than
    /// [`RestConfig::gyr_mean_fresh_max_rad_s`] plus the drift allowed since: a slow turn.
    GyroMeanOffBias,
    /// Specific force away from its running mean.
    AccDeviation,
    /// `|f|` away from g.
    AccGravity,
    /// The direction of the mean specific force turned by more than
    /// [`RestConfig::acc_dir_max_rad`] (slow tilt).
    AccDirection,
    /// A gap longer than [`RestConfig::max_gap_s`].
    Gap,
    /// A required value was missing or invalid (no finite gyro or accelerometer axis,
    /// or a saturated reading).
    Invalid,
}

/// Time-based rest detector; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestDetector {
    config: RestConfig,
    acc_mean_m_s2: Vec3,
    have_mean: bool,
    gyr_mean_rad_s: Vec3,
    have_gyr_mean: bool,
    /// Mean specific force when the still period began (direction reference).
    acc_anchor_m_s2: Option<Vec3>,
    still_s: f32,
    spike_s: f32,
    at_rest: bool,
    sample_still: bool,
    last_violation: Option<RestViolation>,
    alpha: LowPassAlpha,
    gyr_alpha: LowPassAlpha,
    /// `sin²(acc_dir_max_rad)`, computed on first use.
    dir_sin2: f32,
}

impl RestDetector {
    /// A detector that starts "moving".
    pub const fn new(config: RestConfig) -> Self {
        Self {
            config,
            acc_mean_m_s2: [0.0; 3],
            have_mean: false,
            gyr_mean_rad_s: [0.0; 3],
            have_gyr_mean: false,
            acc_anchor_m_s2: None,
            still_s: 0.0,
            spike_s: 0.0,
            at_rest: false,
            sample_still: false,
            last_violation: None,
            alpha: LowPassAlpha::new(),
            gyr_alpha: LowPassAlpha::new(),
            dir_sin2: f32::NAN,
        }
    }

    /// The thresholds.
    pub const fn config(&self) -> &RestConfig {
        &self.config
    }

    /// Back to "moving", forget the running means.
    pub fn reset(&mut self) {
        *self = Self::new(self.config);
    }

    /// Whether the last sample is at rest: rest has been declared and this sample met every
    /// condition itself (a held spike sample is not at rest, but does not restart the count).
    pub const fn at_rest(&self) -> bool {
        self.at_rest && self.sample_still
    }

    /// Whether the last sample itself met every condition (`false` for a held spike);
    /// [`at_rest`](Self::at_rest) implies it.
    pub const fn sample_still(&self) -> bool {
        self.sample_still
    }

    /// How long the rest conditions have held, s.
    pub const fn still_duration_s(&self) -> f32 {
        self.still_s
    }

    /// Running mean of the gyro rate, rad/s, sensor frame (as fed in: before bias removal
    /// for [`update_with_bias`](Self::update_with_bias)).
    pub const fn gyr_mean_rad_s(&self) -> Vec3 {
        self.gyr_mean_rad_s
    }

    /// The condition that last reset the count, if any.
    pub const fn last_violation(&self) -> Option<RestViolation> {
        self.last_violation
    }

    /// Feed one sample whose gyro bias has already been removed (the bias is known to be
    /// zero): [`update_with_bias`](Self::update_with_bias) with `Some([0; 3])`.
    pub fn update(&mut self, dt_s: f32, gyr_rad_s: Vec3, acc_m_s2: Vec3, valid: bool) -> bool {
        self.update_with_bias(dt_s, gyr_rad_s, Some([0.0; 3]), acc_m_s2, valid)
    }

    /// Feed one sample: `dt_s` since the previous one (0 for the first), the measured gyro
    /// rate in rad/s (bias **not** removed), the bias estimate when it is known (`None`:
    /// unknown, only the plausibility limit applies; an absent axis may be `NAN`) and the
    /// specific force in m/s² (sensor frame; non-finite axes are ignored — a sensor with no
    /// finite axis, or a saturated one (`valid = false`), breaks rest). Returns whether the
    /// sensor is at rest.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn update_with_bias(
        &mut self,
        dt_s: f32,
        gyr_rad_s: Vec3,
        bias_rad_s: Option<Vec3>,
        acc_m_s2: Vec3,
        valid: bool,
    ) -> bool {
        self.update_with_fresh_bias(dt_s, gyr_rad_s, bias_rad_s, None, acc_m_s2, valid)
    }

    /// [`update_with_bias`](Self::update_with_bias) where the caller also says how long ago,
    /// in seconds, the bias was measured at rest in this run (`None`: not measured here, e.g.
    /// a calibration file of another day, whose bias may be off by the day-to-day offset):
    /// the running mean must then also lie within
    /// [`gyr_mean_fresh_max_rad_s`](RestConfig::gyr_mean_fresh_max_rad_s) +
    /// [`gyr_mean_fresh_growth_rad_s2`](RestConfig::gyr_mean_fresh_growth_rad_s2) · age of it.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn update_with_fresh_bias(
        &mut self,
        dt_s: f32,
        gyr_rad_s: Vec3,
        bias_rad_s: Option<Vec3>,
        bias_age_s: Option<f32>,
        acc_m_s2: Vec3,
        valid: bool,
    ) -> bool {
        let dt = if positive_finite(dt_s) { dt_s } else { 0.0 };
        let mean_max = match (bias_rad_s, bias_age_s) {
            (Some(_), Some(age)) => {
                self.config.gyr_mean_fresh_max_rad_s
                    + self.config.gyr_mean_fresh_growth_rad_s2 * age.max(0.0)
            }
            _ => f32::INFINITY,
        };
        match self.check(dt, gyr_rad_s, bias_rad_s, mean_max, acc_m_s2, valid) {
            Check::Still => {
                self.sample_still = true;
                self.spike_s = 0.0;
                if self.acc_anchor_m_s2.is_none() {
                    self.acc_anchor_m_s2 = Some(self.acc_mean_m_s2);
                } else {
                    self.still_s += dt;
                }
                if self.still_s >= self.config.min_duration_s {
                    self.at_rest = true;
                }
            }
            Check::Spike => {
                self.sample_still = false;
            }
            Check::Broken(v) => {
                self.sample_still = false;
                self.spike_s = 0.0;
                self.still_s = 0.0;
                self.at_rest = false;
                self.acc_anchor_m_s2 = None;
                self.last_violation = Some(v);
            }
        }
        self.at_rest()
    }

    #[cfg_attr(not(target_os = "none"), inline(always))]
    fn check(
        &mut self,
        dt: f32,
        gyr: Vec3,
        bias: Option<Vec3>,
        mean_max: f32,
        acc: Vec3,
        valid: bool,
    ) -> Check {
        if !valid {
            return Check::Broken(RestViolation::Invalid);
        }
        let (_, ng) = finite_sq_norm(gyr);
        let (a2, na) = finite_sq_norm(acc);
        if ng == 0 || na != 3 {
            return Check::Broken(RestViolation::Invalid);
        }
        // Running mean of the specific force (first sample initialises it).
        if !self.have_mean {
            self.acc_mean_m_s2 = acc;
            self.have_mean = true;
        } else {
            let alpha = self.alpha.get(dt, self.config.acc_mean_tau_s);
            for i in 0..3 {
                self.acc_mean_m_s2[i] += alpha * (acc[i] - self.acc_mean_m_s2[i]);
            }
        }
        // Gyro: deviation from the previous mean, then the mean (spikes stay out of it).
        if !self.have_gyr_mean {
            self.gyr_mean_rad_s = gyr;
            self.have_gyr_mean = true;
        }
        let mut dev2 = 0.0;
        let mut inst2 = 0.0;
        for i in 0..3 {
            if gyr[i].is_finite() {
                if !self.gyr_mean_rad_s[i].is_finite() {
                    self.gyr_mean_rad_s[i] = gyr[i];
                }
                let d = gyr[i] - self.gyr_mean_rad_s[i];
                dev2 += d * d;
                if let Some(b) = bias {
                    let r = gyr[i] - if b[i].is_finite() { b[i] } else { 0.0 };
                    inst2 += r * r;
                }
            }
        }
        let dev_max = self.config.gyr_dev_max_rad_s;
        let norm_max = self.config.gyr_norm_max_rad_s;
        let off_mean = dev2 > dev_max * dev_max;
        // With a known bias the reading itself must be near it too (not only the mean,
        // which lags the onset of a motion).
        let off_bias = bias.is_some() && inst2 > norm_max * norm_max;
        if off_mean || off_bias {
            self.spike_s += dt;
            if self.spike_s <= self.config.spike_max_s && self.acc_anchor_m_s2.is_some() {
                return Check::Spike;
            }
            if !off_mean {
                self.update_gyr_mean(dt, gyr);
                return Check::Broken(RestViolation::GyroNorm);
            }
            // A lasting change: the mean restarts from the new level.
            for i in 0..3 {
                if gyr[i].is_finite() {
                    self.gyr_mean_rad_s[i] = gyr[i];
                }
            }
            return Check::Broken(RestViolation::GyroDeviation);
        }
        self.update_gyr_mean(dt, gyr);
        if dt > self.config.max_gap_s {
            return Check::Broken(RestViolation::Gap);
        }
        let mut m2 = 0.0;
        for i in 0..3 {
            let m = self.gyr_mean_rad_s[i];
            if gyr[i].is_finite() && m.is_finite() {
                m2 += m * m;
            }
        }
        let bias_max = self.config.gyr_bias_max_rad_s;
        if m2 > bias_max * bias_max {
            return Check::Broken(RestViolation::GyroBias);
        }
        // A bias measured in this run: the mean itself near it (a slow turn's mean is its rate).
        // (A loop of its own: folded into the one above, the replay's hot path without a fresh
        // bias paid 5–20 instructions per sample more, by callgrind.)
        if let (Some(b), true) = (bias, mean_max < self.config.gyr_norm_max_rad_s) {
            let mut e2 = 0.0;
            for i in 0..3 {
                let m = self.gyr_mean_rad_s[i];
                if gyr[i].is_finite() && m.is_finite() {
                    let d = m - if b[i].is_finite() { b[i] } else { 0.0 };
                    e2 += d * d;
                }
            }
            if e2 > mean_max * mean_max {
                return Check::Broken(RestViolation::GyroMeanOffBias);
            }
        }
        let mut d2 = 0.0;
        for i in 0..3 {
            let d = acc[i] - self.acc_mean_m_s2[i];
            d2 += d * d;
        }
        if d2 > self.config.acc_dev_max_m_s2 * self.config.acc_dev_max_m_s2 {
            return Check::Broken(RestViolation::AccDeviation);
        }
        if f32::abs(libm::sqrtf(a2) - self.config.gravity_m_s2) > self.config.acc_g_tol_m_s2 {
            return Check::Broken(RestViolation::AccGravity);
        }
        if let Some(anchor) = self.acc_anchor_m_s2 {
            if self.dir_sin2.is_nan() {
                let s = sin_0_to_half_pi(
                    self.config
                        .acc_dir_max_rad
                        .clamp(0.0, core::f32::consts::FRAC_PI_2),
                );
                self.dir_sin2 = s * s;
            }
            let m = self.acc_mean_m_s2;
            let c = [
                anchor[1] * m[2] - anchor[2] * m[1],
                anchor[2] * m[0] - anchor[0] * m[2],
                anchor[0] * m[1] - anchor[1] * m[0],
            ];
            let dot = anchor[0] * m[0] + anchor[1] * m[1] + anchor[2] * m[2];
            // Both means are of finite readings (three finite axes are required above).
            let sq = |v: Vec3| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            let (c2, an2, mn2) = (sq(c), sq(anchor), sq(m));
            if dot < 0.0 || c2 > self.dir_sin2 * an2 * mn2 {
                return Check::Broken(RestViolation::AccDirection);
            }
        }
        Check::Still
    }
}

/// `sin x` for `x` in `[0, π/2]` by its Taylor series to `x⁹` (error < 4e-6 there). The rest
/// detector needs it once, for a threshold; libm's `sinf` would pull its f64 argument reduction
/// (several KiB of soft-float code on a Cortex-M4F) into every firmware that embeds the pipeline.
fn sin_0_to_half_pi(x: f32) -> f32 {
    let x2 = x * x;
    x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0))))
}

impl RestDetector {
    #[cfg_attr(not(target_os = "none"), inline(always))]
    fn update_gyr_mean(&mut self, dt: f32, gyr: Vec3) {
        let g_alpha = self.gyr_alpha.get(dt, self.config.gyr_mean_tau_s);
        for i in 0..3 {
            if gyr[i].is_finite() {
                self.gyr_mean_rad_s[i] += g_alpha * (gyr[i] - self.gyr_mean_rad_s[i]);
            }
        }
    }
}

/// Outcome of one sample's check.
enum Check {
    Still,
    /// An isolated gyro spike: held (not counted, not averaged).
    Spike,
    Broken(RestViolation),
}

/// `α = 1 − e^{−Δt/τ}` of a first-order low-pass, cached for the last `(Δt, τ)` so that
/// regular sampling costs one `expf` per stream, not one per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LowPassAlpha {
    dt_s: f32,
    tau_s: f32,
    alpha: f32,
}

impl LowPassAlpha {
    pub(crate) const fn new() -> Self {
        Self {
            dt_s: f32::NAN,
            tau_s: f32::NAN,
            alpha: 0.0,
        }
    }

    /// `α` for step `dt_s` (≥ 0) and time constant `tau_s`; `τ ≤ 0` gives 1 (no smoothing).
    pub(crate) fn get(&mut self, dt_s: f32, tau_s: f32) -> f32 {
        // The cached pair first (cached only for a positive τ, below; a NaN never matches).
        if dt_s == self.dt_s && tau_s == self.tau_s {
            return self.alpha;
        }
        if tau_s.is_nan() || tau_s <= 0.0 {
            return 1.0;
        }
        self.dt_s = dt_s;
        self.tau_s = tau_s;
        self.alpha = 1.0 - libm::expf(-dt_s / tau_s);
        self.alpha
    }
}

/// Squared norm over the finite axes, and how many there were.
#[cfg_attr(not(target_os = "none"), inline(always))]
fn finite_sq_norm(v: Vec3) -> (f32, usize) {
    let mut s = 0.0;
    let mut n = 0;
    for x in v {
        if x.is_finite() {
            s += x * x;
            n += 1;
        }
    }
    (s, n)
}

// ---------------------------------------------------------------------------------------------
// Statistics
// ---------------------------------------------------------------------------------------------

/// Running statistics of one signal over time: mean, variance, min/max and least-squares
/// slope against time. `f32`, Welford on shifted values; no storage of samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisStats {
    n: u32,
    shift: f32,
    mean_d: f32,
    m2: f32,
    mean_t: f32,
    m2_t: f32,
    c_tx: f32,
    min: f32,
    max: f32,
}

impl AxisStats {
    /// No samples yet.
    pub const fn new() -> Self {
        Self {
            n: 0,
            shift: 0.0,
            mean_d: 0.0,
            m2: 0.0,
            mean_t: 0.0,
            m2_t: 0.0,
            c_tx: 0.0,
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
        }
    }

    /// Add value `x` at time `t_s` (seconds since the start of the period). Non-finite
    /// values are ignored.
    pub fn push(&mut self, t_s: f32, x: f32) {
        if !x.is_finite() || !t_s.is_finite() {
            return;
        }
        if self.n == 0 {
            self.shift = x;
        }
        let d = x - self.shift;
        self.n = self.n.saturating_add(1);
        let n = self.n as f32;
        let dx = d - self.mean_d;
        let dt = t_s - self.mean_t;
        self.mean_d += dx / n;
        self.mean_t += dt / n;
        self.m2 += dx * (d - self.mean_d);
        self.m2_t += dt * (t_s - self.mean_t);
        self.c_tx += dt * (d - self.mean_d);
        self.min = self.min.min(x);
        self.max = self.max.max(x);
    }

    /// Takes back a value `x` at `t_s` that [`push`](Self::push) added (Welford in reverse;
    /// min and max are left to the caller, who knows what remains). At most `n − 1` values.
    fn remove(&mut self, t_s: f32, x: f32) {
        if self.n < 2 {
            return;
        }
        let d = x - self.shift;
        self.n -= 1;
        let n = self.n as f32;
        let (mean_d, mean_t) = (self.mean_d, self.mean_t);
        self.mean_d += (mean_d - d) / n;
        self.mean_t += (mean_t - t_s) / n;
        self.m2 = (self.m2 - (d - self.mean_d) * (d - mean_d)).max(0.0);
        self.m2_t = (self.m2_t - (t_s - self.mean_t) * (t_s - mean_t)).max(0.0);
        self.c_tx -= (t_s - self.mean_t) * (d - mean_d);
    }

    /// Number of samples.
    pub const fn count(&self) -> u32 {
        self.n
    }

    /// Mean (`NAN` without samples).
    pub fn mean(&self) -> f32 {
        if self.n == 0 {
            f32::NAN
        } else {
            self.shift + self.mean_d
        }
    }

    /// Sample variance (n − 1 in the denominator; `NAN` with fewer than 2 samples).
    pub fn variance(&self) -> f32 {
        if self.n < 2 {
            f32::NAN
        } else {
            (self.m2 / (self.n - 1) as f32).max(0.0)
        }
    }

    /// Standard deviation.
    pub fn std(&self) -> f32 {
        libm::sqrtf(self.variance())
    }

    /// `max − min` (`NAN` without samples).
    pub fn spread(&self) -> f32 {
        if self.n == 0 {
            f32::NAN
        } else {
            self.max - self.min
        }
    }

    /// Least-squares slope against time, unit per second (0 when time does not vary).
    pub fn slope_per_s(&self) -> f32 {
        if self.n < 2 || self.m2_t <= 0.0 {
            0.0
        } else {
            self.c_tx / self.m2_t
        }
    }
}

/// Highest and lowest readings the calibrator keeps per axis to take isolated outliers out of
/// a rest period (see the module doc); up to one fewer per side can be removed.
pub const CAL_OUTLIERS_MAX: usize = 4;

/// A calibration reading is an outlier when it is further than this many standard deviations
/// (of the period without its kept extremes) from the period's level, and further than the
/// criteria's std limit.
pub const CAL_OUTLIER_SIGMAS: f32 = 8.0;

/// Fewest readings of an axis for outliers to be looked for (the level and spread must come
/// from many more readings than the extremes set aside).
const CAL_OUTLIER_MIN_SAMPLES: u32 = 10 * CAL_OUTLIERS_MAX as u32;

/// The [`CAL_OUTLIERS_MAX`] highest (descending) and lowest (ascending) `(value, t_s)` of one
/// axis.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Extremes {
    hi: [(f32, f32); CAL_OUTLIERS_MAX],
    lo: [(f32, f32); CAL_OUTLIERS_MAX],
}

impl Default for Extremes {
    fn default() -> Self {
        Self::new()
    }
}

impl Extremes {
    const fn new() -> Self {
        Self {
            hi: [(f32::NEG_INFINITY, 0.0); CAL_OUTLIERS_MAX],
            lo: [(f32::INFINITY, 0.0); CAL_OUTLIERS_MAX],
        }
    }

    fn push(&mut self, t_s: f32, x: f32) {
        if !x.is_finite() || !t_s.is_finite() {
            return;
        }
        insert_sorted(&mut self.hi, (x, t_s), |a, b| a > b);
        insert_sorted(&mut self.lo, (x, t_s), |a, b| a < b);
    }

    /// `stats` (which holds every reading pushed here) without the axis's outliers, and how
    /// many were removed.
    fn without_outliers(&self, stats: &AxisStats, std_limit: f32) -> (AxisStats, u32) {
        if stats.count() < CAL_OUTLIER_MIN_SAMPLES {
            return (*stats, 0);
        }
        // The level and spread of the period without any kept extreme.
        let mut trimmed = *stats;
        for &(x, t) in self.hi.iter().chain(&self.lo) {
            trimmed.remove(t, x);
        }
        let level = trimmed.mean();
        let gate = (CAL_OUTLIER_SIGMAS * trimmed.std()).max(std_limit);
        if !gate.is_finite() {
            return (*stats, 0);
        }
        let mut out = *stats;
        let mut removed = 0;
        // Outliers on a side are a prefix of its sorted extremes; a side whose every kept
        // extreme is one may hold more than were kept, and stays as it is.
        let hi_n = self.hi.iter().take_while(|e| e.0 - level > gate).count();
        if hi_n < CAL_OUTLIERS_MAX {
            for &(x, t) in &self.hi[..hi_n] {
                out.remove(t, x);
            }
            out.max = self.hi[hi_n].0;
            removed += hi_n as u32;
        }
        let lo_n = self.lo.iter().take_while(|e| level - e.0 > gate).count();
        if lo_n < CAL_OUTLIERS_MAX {
            for &(x, t) in &self.lo[..lo_n] {
                out.remove(t, x);
            }
            out.min = self.lo[lo_n].0;
            removed += lo_n as u32;
        }
        (out, removed)
    }
}

/// Inserts `e` into `list`, kept sorted by `before` on the value, dropping the last entry.
fn insert_sorted(
    list: &mut [(f32, f32); CAL_OUTLIERS_MAX],
    e: (f32, f32),
    before: impl Fn(f32, f32) -> bool,
) {
    let Some(at) = list.iter().position(|x| before(e.0, x.0)) else {
        return;
    };
    list.copy_within(at..CAL_OUTLIERS_MAX - 1, at + 1);
    list[at] = e;
}

// ---------------------------------------------------------------------------------------------
// Static calibration
// ---------------------------------------------------------------------------------------------

/// Limits a rest period must meet to be accepted as a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationCriteria {
    /// Minimum number of samples with a finite gyro reading.
    pub min_samples: u32,
    /// Minimum duration, s.
    pub min_duration_s: f32,
    /// Largest per-axis gyro standard deviation, rad/s.
    pub gyr_std_max_rad_s: f32,
    /// Largest per-axis gyro drift (slope × duration), rad/s.
    pub gyr_drift_max_rad_s: f32,
    /// Largest per-axis accelerometer standard deviation, m/s².
    pub acc_std_max_m_s2: f32,
    /// Largest per-axis accelerometer drift (slope × duration), m/s² (catches slow tilting).
    pub acc_drift_max_m_s2: f32,
    /// `Some((g, tol))`: require `| |mean f| − g | ≤ tol` (m/s²); `None` skips the check.
    pub gravity_m_s2: Option<(f32, f32)>,
}

impl Default for CalibrationCriteria {
    /// 50 samples, 1 s, gyro std 0.05 rad/s and drift 0.02 rad/s, acc std 0.3 m/s² and
    /// drift 0.2 m/s², `|f|` within 1 m/s² of standard gravity. No accelerometer → the acc
    /// checks are skipped.
    fn default() -> Self {
        Self {
            min_samples: 50,
            min_duration_s: 1.0,
            gyr_std_max_rad_s: 0.05,
            gyr_drift_max_rad_s: 0.02,
            acc_std_max_m_s2: 0.3,
            acc_drift_max_m_s2: 0.2,
            gravity_m_s2: Some((STANDARD_GRAVITY_M_S2, 1.0)),
        }
    }
}

/// Which sensor a calibration statistic belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalSensor {
    /// The gyroscope.
    Gyroscope,
    /// The accelerometer.
    Accelerometer,
}

impl fmt::Display for CalSensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Gyroscope => "gyroscope",
            Self::Accelerometer => "accelerometer",
        })
    }
}

/// Which statistic exceeded its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalStatistic {
    /// Standard deviation.
    Std,
    /// Drift: least-squares slope × duration.
    Drift,
}

/// Why a period was refused as a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum CalibrationError {
    /// Too few samples with a finite gyro reading.
    TooFewSamples {
        /// Samples collected.
        got: u32,
        /// Samples required.
        need: u32,
    },
    /// The period was too short.
    TooShort {
        /// Duration collected, s.
        duration_s: f32,
        /// Duration required, s.
        need_s: f32,
    },
    /// The sensor moved: one axis's statistic was over its limit (the worst axis, by ratio).
    NotAtRest {
        /// Which sensor.
        sensor: CalSensor,
        /// Axis index 0 = x, 1 = y, 2 = z (sensor frame).
        axis: usize,
        /// Which statistic.
        statistic: CalStatistic,
        /// Measured value (rad/s or m/s²).
        value: f32,
        /// The limit (same unit).
        limit: f32,
    },
    /// `|mean specific force|` was not close to gravity (moving, or wrong accelerometer scale).
    GravityMismatch {
        /// Measured `|mean f|`, m/s².
        norm_m_s2: f32,
        /// Expected g, m/s².
        expected_m_s2: f32,
        /// Tolerance, m/s².
        tolerance_m_s2: f32,
    },
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const AXES: [&str; 3] = ["x", "y", "z"];
        match *self {
            Self::TooFewSamples { got, need } => write!(
                f,
                "calibration refused: {got} samples with a gyro reading, need at least {need}"
            ),
            Self::TooShort { duration_s, need_s } => write!(
                f,
                "calibration refused: period lasted {duration_s:.3} s, need at least {need_s:.3} s"
            ),
            Self::NotAtRest {
                sensor,
                axis,
                statistic,
                value,
                limit,
            } => {
                let unit = match sensor {
                    CalSensor::Gyroscope => "rad/s",
                    CalSensor::Accelerometer => "m/s²",
                };
                let what = match statistic {
                    CalStatistic::Std => "standard deviation",
                    CalStatistic::Drift => "drift over the period",
                };
                write!(
                    f,
                    "calibration refused: not at rest: {sensor} {} axis {what} {value:.5} {unit} \
                     exceeds the limit {limit:.5} {unit} ({:.1}×)",
                    AXES.get(axis).copied().unwrap_or("?"),
                    value / limit
                )
            }
            Self::GravityMismatch {
                norm_m_s2,
                expected_m_s2,
                tolerance_m_s2,
            } => write!(
                f,
                "calibration refused: |mean specific force| = {norm_m_s2:.4} m/s², expected \
                 {expected_m_s2:.4} ± {tolerance_m_s2:.4} m/s²"
            ),
        }
    }
}

impl core::error::Error for CalibrationError {}

/// Result of an accepted calibration. All in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticCalibration {
    /// Gyro bias = mean rate at rest per axis, rad/s (`NAN` for an absent axis).
    pub gyr_bias_rad_s: Vec3,
    /// Gyro noise variance per axis, (rad/s)² (the gyro KF's `R`).
    pub gyr_var_rad2_s2: Vec3,
    /// Gyro spread (max − min) per axis, rad/s.
    pub gyr_spread_rad_s: Vec3,
    /// Gyro drift (slope × duration) per axis, rad/s.
    pub gyr_drift_rad_s: Vec3,
    /// Mean specific force at rest per axis, m/s² (gravity included; the thesis's ā_rest).
    pub acc_mean_m_s2: Vec3,
    /// Accelerometer noise variance per axis, (m/s²)² (the acc KF's `R`).
    pub acc_var_m2_s4: Vec3,
    /// Accelerometer spread per axis, m/s².
    pub acc_spread_m_s2: Vec3,
    /// Accelerometer drift per axis, m/s².
    pub acc_drift_m_s2: Vec3,
    /// Samples with a finite gyro reading.
    pub samples: u32,
    /// Isolated outliers left out of each gyro axis's statistics (see the module doc).
    pub gyr_outliers: [u32; 3],
    /// Isolated outliers left out of each accelerometer axis's statistics.
    pub acc_outliers: [u32; 3],
    /// Duration of the period, s.
    pub duration_s: f32,
}

impl StaticCalibration {
    /// Isolated outliers left out of the statistics, every axis of both sensors.
    pub fn outliers(&self) -> u32 {
        self.gyr_outliers.iter().chain(&self.acc_outliers).sum()
    }
}

/// Collects a (supposed) rest period; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StaticCalibrator {
    t0_us: Option<u64>,
    last_t_us: u64,
    gyr: [AxisStats; 3],
    acc: [AxisStats; 3],
    gyr_extremes: [Extremes; 3],
    acc_extremes: [Extremes; 3],
    samples: u32,
}

impl StaticCalibrator {
    /// Empty.
    pub const fn new() -> Self {
        Self {
            t0_us: None,
            last_t_us: 0,
            gyr: [AxisStats::new(); 3],
            acc: [AxisStats::new(); 3],
            gyr_extremes: [Extremes::new(); 3],
            acc_extremes: [Extremes::new(); 3],
            samples: 0,
        }
    }

    /// Forget everything.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Samples with a finite gyro reading so far.
    pub const fn samples(&self) -> u32 {
        self.samples
    }

    /// Add one sample at `t_us` (µs, monotonic) with rate in rad/s and specific force in m/s²
    /// (sensor frame, before bias removal). Non-finite axes are skipped.
    pub fn push(&mut self, t_us: u64, gyr_rad_s: Vec3, acc_m_s2: Vec3) {
        let t0 = *self.t0_us.get_or_insert(t_us);
        let t_s = (t_us.saturating_sub(t0)) as f32 * 1.0e-6;
        self.last_t_us = self.last_t_us.max(t_us);
        if gyr_rad_s.iter().any(|v| v.is_finite()) {
            self.samples = self.samples.saturating_add(1);
        }
        for i in 0..3 {
            self.gyr[i].push(t_s, gyr_rad_s[i]);
            self.acc[i].push(t_s, acc_m_s2[i]);
            self.gyr_extremes[i].push(t_s, gyr_rad_s[i]);
            self.acc_extremes[i].push(t_s, acc_m_s2[i]);
        }
    }

    /// Per-axis gyro statistics (every reading; [`finish`](Self::finish) leaves outliers out).
    pub const fn gyr_stats(&self) -> &[AxisStats; 3] {
        &self.gyr
    }

    /// Per-axis accelerometer statistics (every reading).
    pub const fn acc_stats(&self) -> &[AxisStats; 3] {
        &self.acc
    }

    /// Duration so far, s: the time the samples stand for, one mean sample interval each, so
    /// `n` samples at `rate_hz` cover `n / rate_hz` (the span from the first to the last time
    /// stamp is one interval shorter: a 1 s window `0..=1` holds 286 samples at 285.714 Hz,
    /// whose stamps span only 0.9975 s).
    pub fn duration_s(&self) -> f32 {
        match self.t0_us {
            Some(t0) if self.samples >= 2 => {
                let span_s = self.last_t_us.saturating_sub(t0) as f32 * 1.0e-6;
                span_s * self.samples as f32 / (self.samples - 1) as f32
            }
            _ => 0.0,
        }
    }

    /// The calibration, or why the period was refused.
    pub fn finish(&self, c: &CalibrationCriteria) -> Result<StaticCalibration, CalibrationError> {
        if self.samples < c.min_samples.max(2) {
            return Err(CalibrationError::TooFewSamples {
                got: self.samples,
                need: c.min_samples.max(2),
            });
        }
        let duration_s = self.duration_s();
        if duration_s < c.min_duration_s {
            return Err(CalibrationError::TooShort {
                duration_s,
                need_s: c.min_duration_s,
            });
        }
        // Worst offender by ratio value / limit.
        let mut worst: Option<(f32, CalibrationError)> = None;
        let mut consider = |sensor, axis, statistic, value: f32, limit: f32| {
            let within = value <= limit;
            if !within {
                let ratio = value / limit;
                if worst.is_none_or(|(r, _)| ratio > r) {
                    worst = Some((
                        ratio,
                        CalibrationError::NotAtRest {
                            sensor,
                            axis,
                            statistic,
                            value,
                            limit,
                        },
                    ));
                }
            }
        };
        let mut cal = StaticCalibration {
            gyr_bias_rad_s: [f32::NAN; 3],
            gyr_var_rad2_s2: [f32::NAN; 3],
            gyr_spread_rad_s: [f32::NAN; 3],
            gyr_drift_rad_s: [f32::NAN; 3],
            acc_mean_m_s2: [f32::NAN; 3],
            acc_var_m2_s4: [f32::NAN; 3],
            acc_spread_m_s2: [f32::NAN; 3],
            acc_drift_m_s2: [f32::NAN; 3],
            samples: self.samples,
            gyr_outliers: [0; 3],
            acc_outliers: [0; 3],
            duration_s,
        };
        for i in 0..3 {
            let (g, n) = self.gyr_extremes[i].without_outliers(&self.gyr[i], c.gyr_std_max_rad_s);
            cal.gyr_outliers[i] = n;
            let g = &g;
            if g.count() >= 2 {
                cal.gyr_bias_rad_s[i] = g.mean();
                cal.gyr_var_rad2_s2[i] = g.variance();
                cal.gyr_spread_rad_s[i] = g.spread();
                cal.gyr_drift_rad_s[i] = f32::abs(g.slope_per_s() * duration_s);
                consider(
                    CalSensor::Gyroscope,
                    i,
                    CalStatistic::Std,
                    g.std(),
                    c.gyr_std_max_rad_s,
                );
                consider(
                    CalSensor::Gyroscope,
                    i,
                    CalStatistic::Drift,
                    cal.gyr_drift_rad_s[i],
                    c.gyr_drift_max_rad_s,
                );
            }
            let (a, n) = self.acc_extremes[i].without_outliers(&self.acc[i], c.acc_std_max_m_s2);
            cal.acc_outliers[i] = n;
            let a = &a;
            if a.count() >= 2 {
                cal.acc_mean_m_s2[i] = a.mean();
                cal.acc_var_m2_s4[i] = a.variance();
                cal.acc_spread_m_s2[i] = a.spread();
                cal.acc_drift_m_s2[i] = f32::abs(a.slope_per_s() * duration_s);
                consider(
                    CalSensor::Accelerometer,
                    i,
                    CalStatistic::Std,
                    a.std(),
                    c.acc_std_max_m_s2,
                );
                consider(
                    CalSensor::Accelerometer,
                    i,
                    CalStatistic::Drift,
                    cal.acc_drift_m_s2[i],
                    c.acc_drift_max_m_s2,
                );
            }
        }
        if let Some((_, e)) = worst {
            return Err(e);
        }
        if let Some((g, tol)) = c.gravity_m_s2 {
            let m = cal.acc_mean_m_s2;
            if m.iter().all(|v| v.is_finite()) {
                let norm = libm::sqrtf(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
                let within = f32::abs(norm - g) <= tol;
                if !within {
                    return Err(CalibrationError::GravityMismatch {
                        norm_m_s2: norm,
                        expected_m_s2: g,
                        tolerance_m_s2: tol,
                    });
                }
            }
        }
        Ok(cal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cached_low_pass_gain_is_the_gain_of_the_step_asked_for() {
        let mut a = LowPassAlpha::new();
        let pairs = [
            (1e-3, 0.5),
            (1e-3, 0.5),
            (2e-3, 0.5),
            (2e-3, 0.5),
            (2e-3, 2.0),
            (f32::NAN, 2.0),
            (f32::NAN, 2.0),
            (2e-3, f32::NAN),
            (2e-3, 0.0),
            (2e-3, -1.0),
            (2e-3, 2.0),
            (0.0, 2.0),
            (1e-3, 0.5),
        ];
        for (dt, tau) in pairs {
            let want = if tau > 0.0 {
                1.0 - libm::expf(-dt / tau)
            } else {
                1.0
            };
            let got = a.get(dt, tau);
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "dt {dt}, tau {tau}: {got} against {want}"
            );
        }
    }

    #[test]
    fn series_sine_matches_libm_on_its_range() {
        for k in 0..=1000 {
            let x = k as f32 * core::f32::consts::FRAC_PI_2 / 1000.0;
            let err = (sin_0_to_half_pi(x) - libm::sinf(x)).abs();
            assert!(err < 4e-6, "x {x}: error {err}");
        }
    }

    #[test]
    fn stats_match_two_pass() {
        let xs = [9.81f32, 9.83, 9.79, 9.80, 9.82, 9.81];
        let mut s = AxisStats::new();
        for (k, &x) in xs.iter().enumerate() {
            s.push(k as f32 * 0.01, x);
        }
        let mean: f32 = xs.iter().sum::<f32>() / 6.0;
        let var: f32 = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / 5.0;
        assert!((s.mean() - mean).abs() < 1e-5);
        assert!(
            (s.variance() - var).abs() < 1e-7,
            "{} {}",
            s.variance(),
            var
        );
        assert!((s.spread() - 0.04).abs() < 1e-5);
    }

    /// Deterministic noise in about ±`scale` (sum of two uniforms: triangular).
    fn noise(state: &mut u32, scale: f32) -> f32 {
        let mut u = || {
            *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (*state >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        scale * (u() + u())
    }

    /// 2.5 s at 1 kHz of a still sensor (bias `[0.02, -0.05, 0.01]` rad/s, noise ~0.004 rad/s
    /// and ~0.02 m/s²) with `spikes` `(sample, axis, rad/s)` added to the gyro.
    fn rest_period(spikes: &[(usize, usize, f32)]) -> StaticCalibrator {
        let mut c = StaticCalibrator::new();
        let mut rng = 7u32;
        for k in 0..2500 {
            let mut g = [0.02, -0.05, 0.01].map(|b: f32| b + noise(&mut rng, 0.01));
            let a = [0.1, -0.2, 9.8].map(|m: f32| m + noise(&mut rng, 0.05));
            for &(at, axis, v) in spikes {
                if at == k {
                    g[axis] += v;
                }
            }
            c.push(1_000_000 + k as u64 * 1000, g, a);
        }
        c
    }

    #[test]
    fn removing_a_value_undoes_pushing_it() {
        let (mut with, mut without) = (AxisStats::new(), AxisStats::new());
        let mut rng = 3u32;
        for k in 0..500 {
            let (t, x) = (
                k as f32 * 0.01,
                0.3 + noise(&mut rng, 0.01) + 0.001 * k as f32,
            );
            with.push(t, x);
            without.push(t, x);
            if k == 200 {
                with.push(t + 0.005, 3.6);
            }
        }
        with.remove(2.005, 3.6);
        assert_eq!(with.count(), without.count());
        assert!((with.mean() - without.mean()).abs() < 1e-6);
        assert!((with.variance() - without.variance()).abs() < 1e-7);
        assert!((with.slope_per_s() - without.slope_per_s()).abs() < 1e-5);
    }

    #[test]
    fn calibration_leaves_isolated_outliers_out() {
        let clean = rest_period(&[]).finish(&CalibrationCriteria::default());
        let clean = clean.expect("a still period is accepted");
        assert_eq!((clean.gyr_outliers, clean.acc_outliers), ([0; 3], [0; 3]));
        // Three doubled thesis spikes up on y (one the very first reading), one down; one on z.
        let spikes = [
            (0, 1, 3.5),
            (900, 1, 3.6),
            (901, 1, -3.4),
            (1500, 1, 3.6),
            (2000, 2, -1.7),
        ];
        let cal = rest_period(&spikes)
            .finish(&CalibrationCriteria::default())
            .expect("isolated outliers do not refuse a still period");
        assert_eq!(cal.gyr_outliers, [0, 4, 1]);
        assert_eq!(cal.acc_outliers, [0; 3]);
        assert_eq!(cal.samples, 2500);
        // (The removed readings take their own noise with them: the statistics are those of
        // 2 495 or 2 499 of the clean period's readings, within 1e-5 rad/s of its bias.)
        for i in 0..3 {
            let db = (cal.gyr_bias_rad_s[i] - clean.gyr_bias_rad_s[i]).abs();
            assert!(db < 1e-5, "axis {i}: bias off the clean period's by {db}");
            let dv = (cal.gyr_var_rad2_s2[i] / clean.gyr_var_rad2_s2[i] - 1.0).abs();
            assert!(dv < 1e-2, "axis {i}: variance off by {dv} (relative)");
            let dd = (cal.gyr_drift_rad_s[i] - clean.gyr_drift_rad_s[i]).abs();
            assert!(dd < 1e-5, "axis {i}: drift off by {dd}");
            assert!((cal.gyr_spread_rad_s[i] - clean.gyr_spread_rad_s[i]).abs() < 1e-6);
        }
        // Without the removal the same period was refused: the y std is 0.13 rad/s.
        let y = rest_period(&spikes).gyr_stats()[1];
        assert!(y.std() > 0.1, "{}", y.std());
    }

    #[test]
    fn a_period_with_more_outliers_than_kept_is_judged_whole() {
        // CAL_OUTLIERS_MAX spikes up on x: there may be more than were kept, none is removed.
        let spikes: [(usize, usize, f32); CAL_OUTLIERS_MAX] =
            core::array::from_fn(|k| (300 + 500 * k, 0, 3.0));
        match rest_period(&spikes).finish(&CalibrationCriteria::default()) {
            Err(CalibrationError::NotAtRest {
                sensor: CalSensor::Gyroscope,
                axis: 0,
                statistic: CalStatistic::Std,
                ..
            }) => {}
            other => panic!("expected a refusal on the x std, got {other:?}"),
        }
        // Real motion in the period (0.3 rad/s for 0.2 s on z) is no outlier either.
        let turn: Vec<_> = (1000..1200).map(|k| (k, 2, 0.3)).collect();
        let r = rest_period(&turn).finish(&CalibrationCriteria::default());
        assert!(
            matches!(r, Err(CalibrationError::NotAtRest { axis: 2, .. })),
            "{r:?}"
        );
    }

    #[test]
    fn detector_declares_rest_after_duration_with_irregular_dt() {
        let mut d = RestDetector::new(RestConfig::default());
        let mut t = 0.0;
        let mut k = 0u32;
        while t < 1.4 {
            let dt = if k % 3 == 0 { 0.02 } else { 0.005 };
            t += dt;
            k += 1;
            assert!(!d.update(dt, [0.001, 0.0, 0.0], [0.0, 0.0, 9.81], true));
        }
        for _ in 0..20 {
            d.update(0.01, [0.001, 0.0, 0.0], [0.0, 0.0, 9.81], true);
        }
        assert!(d.at_rest());
        // One sample off the mean is held as a spike (not at rest itself, the count goes on);
        // a lasting change breaks rest.
        assert!(!d.update(0.01, [0.2, 0.0, 0.0], [0.0, 0.0, 9.81], true));
        assert!(!d.sample_still());
        assert!(d.update(0.01, [0.001, 0.0, 0.0], [0.0, 0.0, 9.81], true));
        d.update(0.01, [0.2, 0.0, 0.0], [0.0, 0.0, 9.81], true);
        for _ in 0..2 {
            assert!(!d.update(0.01, [0.2, 0.0, 0.0], [0.0, 0.0, 9.81], true));
        }
        assert_eq!(d.last_violation(), Some(RestViolation::GyroDeviation));
        // Then the mean restarts at the new level, which is off the known (zero) bias.
        assert!(!d.update(0.01, [0.2, 0.0, 0.0], [0.0, 0.0, 9.81], true));
        assert_eq!(d.last_violation(), Some(RestViolation::GyroNorm));
    }
}
