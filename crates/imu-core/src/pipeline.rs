//! The per-module signal pipeline a firmware author embeds (SEED §2 gyro pipeline):
//!
//! ```text
//! raw ModuleRecord ─ sensor model ─┐
//!                                  ├─ median(3) ─ rest detection ─ − bias ─ bias tracking
//! SI ImuSample (CSV) ──────────────┘                         └─ thesis KFs (gyro [θ, ω]; acc [p, v, a])
//! ```
//!
//! - Configured by a plain [`PipelineConfig`] (`Copy`, no allocation); state is fixed-size.
//! - Every output is an [`ImuSample`] in SI units in the sensor frame, gyro bias removed, with
//!   [`SampleFlags`]: `*_SATURATED` (sensor model), `SPIKE_REMOVED` (the median replaced
//!   the newest gyro reading by more than [`PipelineConfig::spike_flag_min_rad_s`]), `AT_REST`, `BIAS_UPDATED`, `INVALID_VALUE`, `STALE` and
//!   `GAP_BEFORE` (from the record).
//! - Invalid values: an infinite or implausibly large reading
//!   ([`PipelineConfig::gyr_abs_max_rad_s`]), an impossible raw word, or a NaN on an axis that
//!   has delivered finite values before while the same sensor's other axes are finite in
//!   this sample (a dropout) is flagged `INVALID_VALUE`; that axis is `NAN` in the output and
//!   touches no filter state. A sensor that is entirely NaN in a sample is absent from it
//!   (imu-csv: "no value in this row", e.g. sensors at other rates), and an axis that has
//!   never delivered a value is absent (a 2-axis gyro's z), neither is flagged.
//! - The specific force is passed on with gravity included (orientation filters need it);
//!   the thesis's gravity removal by the at-rest mean happens only inside the optional
//!   accelerometer KF.
//! - A `STALE` sample (the master had nothing new) changes no state: the previous clean
//!   values are repeated with the new time and the `STALE` flag.
//! - Time comes with each sample (`t_us`, µs, monotonic; [`TimeUnwrapper`] turns the
//!   record's wrapping 32-bit master time into it); `dt` may vary from sample to sample.
//! - The calibration (bias, noise variances) is a plain [`Calibration`] struct that can be
//!   exported, saved and loaded; [`ModulePipeline::start_calibration`] /
//!   [`ModulePipeline::finish_calibration`] measure one from a rest period.

// Per-axis arithmetic over several parallel arrays reads best with an index.
#![allow(clippy::needless_range_loop)]

use core::fmt;

use imu_proto::{GyroRaw, ModuleRecord, RecordFlags};

use crate::kalman::{
    AccKf, AccKfParams, GyroBiasKf, GyroBiasKfParams, GyroKf, GyroKfParams, RateIntegrator,
};
use crate::median::Median3Axis;
use crate::rest::{
    CalibrationCriteria, CalibrationError, LowPassAlpha, RestConfig, RestDetector,
    StaticCalibration, StaticCalibrator,
};
use crate::sensor::{Decoded, Digital3, Lis331dlh, Lpr503al};
use crate::types::{ImuSample, SampleFlags, Vec3, positive_finite};

/// Length of the pipeline's median window (the thesis's 3).
pub const MEDIAN_LEN: usize = 3;

/// Accelerometer model for raw records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AccModel {
    /// LIS331DLH (the thesis module).
    Lis331dlh(Lis331dlh),
    /// Generic digital 3-axis accelerometer (`scale` in m/s² per count).
    Digital(Digital3),
}

impl AccModel {
    /// Output words → m/s², sensor frame.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn to_si(&self, words: [i16; 3]) -> Decoded {
        match self {
            Self::Lis331dlh(m) => m.to_si(words),
            Self::Digital(m) => m.to_si(words),
        }
    }

    /// m/s², sensor frame → output words (for the simulator).
    pub fn to_raw(&self, acc_m_s2: Vec3) -> [i16; 3] {
        match self {
            Self::Lis331dlh(m) => m.to_raw(acc_m_s2),
            Self::Digital(m) => m.to_raw(acc_m_s2),
        }
    }
}

/// Gyroscope model for raw records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GyroModel {
    /// LPR503AL on an ADC (records carry [`GyroRaw::Adc2`]); no z axis.
    Lpr503al(Lpr503al),
    /// Generic digital 3-axis gyroscope (records carry [`GyroRaw::Digital3`]; `scale` in rad/s
    /// per count).
    Digital(Digital3),
}

impl GyroModel {
    /// Which axes this model measures.
    pub const fn axes_present(&self) -> [bool; 3] {
        match self {
            Self::Lpr503al(_) => [true, true, false],
            Self::Digital(_) => [true; 3],
        }
    }

    /// Raw reading → rad/s, sensor frame, or the mismatch if the record carries the other kind.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn to_si(&self, raw: &GyroRaw) -> Result<Decoded, PipelineError> {
        match (self, raw) {
            (Self::Lpr503al(m), GyroRaw::Adc2(adc)) => Ok(m.to_si(*adc)),
            (Self::Digital(m), GyroRaw::Digital3(w)) => Ok(m.to_si(*w)),
            (Self::Lpr503al(_), GyroRaw::Digital3(_)) => Err(PipelineError::GyroModelMismatch {
                configured: "LPR503AL (ADC, 2 axes)",
                record: "Digital3",
            }),
            (Self::Digital(_), GyroRaw::Adc2(_)) => Err(PipelineError::GyroModelMismatch {
                configured: "digital 3-axis",
                record: "Adc2",
            }),
        }
    }

    /// rad/s, sensor frame → the raw reading this model's part would give (for the simulator).
    pub fn to_raw(&self, gyr_rad_s: Vec3) -> GyroRaw {
        match self {
            Self::Lpr503al(m) => GyroRaw::Adc2(m.to_raw(gyr_rad_s)),
            Self::Digital(m) => GyroRaw::Digital3(m.to_raw(gyr_rad_s)),
        }
    }
}

/// Magnetometer model for raw records.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum MagModel {
    /// No magnetometer: magnetometer words in records are ignored (output `NAN`).
    #[default]
    None,
    /// Generic digital 3-axis magnetometer (`scale` in any unit per count).
    Digital(Digital3),
}

/// How the gyro bias is kept up to date after the initial calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BiasTracking {
    /// Fixed bias from the calibration (the thesis).
    Off,
    /// While at rest, low-pass the (median-filtered) rate toward the bias:
    /// `b += (1 − e^{−Δt/τ})·(m − b)`. The residual of a bias step decays as `e^{−t/τ}`
    /// over the time `t` spent at rest: below 5 % after `3τ`, below 1 % after `4.6τ`. An
    /// unknown bias (no calibration) starts as the running mean of the first `τ` of rest
    /// instead, so a short start rest already gives the whole bias, to within the noise.
    LowPass {
        /// Time constant, s.
        tau_s: f32,
    },
    /// For a sensor whose orientation filter tracks the bias itself but only up to a limit
    /// (`OriParams::bias_clip_rad_s`, 2 °/s): the bias is learnt as by
    /// [`BiasTracking::LowPass`] during the first rest only, then held, and only its part
    /// beyond `leave_rad_s` per axis is removed from the output. A bias the filter can learn is
    /// left to it (two trackers of one bias fight over it: BROAD 01 2.43° → 1.95° total RMSE
    /// with the filter alone); a larger one, which the filter alone never learns, arrives at
    /// the filter within its reach.
    FirstRest {
        /// Time constant, s.
        tau_s: f32,
        /// Largest bias per axis left in the output for the filter behind, rad/s.
        leave_rad_s: f32,
    },
    /// Carry the bias in a [`GyroBiasKf`] per axis (state `[θ, ω, b]`, random-walk bias,
    /// `ω = 0` pseudo-measurement at rest). The calibration bias is removed first; the KF
    /// tracks the remainder. Time constant: [`GyroBiasKfParams::bias_time_constant_s`].
    Kalman(GyroBiasKfParams),
}

/// A module's calibration: what a CLI saves and loads. Sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Gyro bias per axis, rad/s (subtracted from the median output).
    pub gyr_bias_rad_s: Vec3,
    /// Gyro noise variance per axis, (rad/s)²; `NAN` = unknown (the KF keeps its configured `R`).
    /// [`ModulePipeline::finish_calibration`] measures it after the median, i.e. the noise the
    /// KF actually sees (a median of 3 lowers white-noise variance by roughly half).
    pub gyr_var_rad2_s2: Vec3,
    /// Mean specific force at rest per axis, m/s² (gravity included; used by the thesis
    /// accelerometer KF for gravity removal); `NAN` = unknown.
    pub acc_rest_mean_m_s2: Vec3,
    /// Accelerometer noise variance per axis, (m/s²)²; `NAN` = unknown.
    pub acc_var_m2_s4: Vec3,
    /// Magnetometer hard-iron offset `b` per axis, in the magnetometer's unit, sensor frame
    /// (`[0; 3]`: none). The output field is `W·(m − b)`
    /// ([`crate::calib::magnetic`] fits both from motion).
    pub mag_hard_iron: Vec3,
    /// Magnetometer soft-iron correction `W`, row-major (identity: none).
    pub mag_soft_iron: [[f32; 3]; 3],
}

/// The identity matrix: no soft-iron correction.
pub const MAG_SOFT_IRON_NONE: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

impl Calibration {
    /// Zero bias, everything else unknown, no magnetometer correction.
    pub const NONE: Self = Self {
        gyr_bias_rad_s: [0.0; 3],
        gyr_var_rad2_s2: [f32::NAN; 3],
        acc_rest_mean_m_s2: [f32::NAN; 3],
        acc_var_m2_s4: [f32::NAN; 3],
        mag_hard_iron: [0.0; 3],
        mag_soft_iron: MAG_SOFT_IRON_NONE,
    };

    /// Whether the magnetometer fields change a reading (finite and not the identity).
    pub fn corrects_mag(&self) -> bool {
        let finite = self.mag_hard_iron.iter().all(|v| v.is_finite())
            && self.mag_soft_iron.iter().flatten().all(|v| v.is_finite());
        finite && (self.mag_hard_iron != [0.0; 3] || self.mag_soft_iron != MAG_SOFT_IRON_NONE)
    }
}

impl Default for Calibration {
    fn default() -> Self {
        Self::NONE
    }
}

impl From<&StaticCalibration> for Calibration {
    /// Bias and variances from an accepted rest period (absent axes: bias 0, variance `NAN`).
    fn from(c: &StaticCalibration) -> Self {
        let mut bias = c.gyr_bias_rad_s;
        for b in &mut bias {
            if !b.is_finite() {
                *b = 0.0;
            }
        }
        Self {
            gyr_bias_rad_s: bias,
            gyr_var_rad2_s2: c.gyr_var_rad2_s2,
            acc_rest_mean_m_s2: c.acc_mean_m_s2,
            acc_var_m2_s4: c.acc_var_m2_s4,
            ..Self::NONE
        }
    }
}

/// Everything that configures a [`ModulePipeline`]. Plain data, `Copy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineConfig {
    /// Accelerometer model (raw records only).
    pub acc_model: AccModel,
    /// Gyroscope model (raw records only).
    pub gyro_model: GyroModel,
    /// Magnetometer model (raw records only).
    pub mag_model: MagModel,
    /// Which gyro axes to use; `false` forces an axis absent (ignored, output `NAN`). Raw
    /// input also applies the gyro model's axes (the LPR503AL has no z). Absent axes need not
    /// be declared here: an axis that never delivers a value is treated as absent anyway.
    pub gyr_axes_present: [bool; 3],
    /// Median of [`MEDIAN_LEN`] on each gyro axis (the thesis: on).
    pub median_gyro: bool,
    /// Spike gate for the gyro median, rad/s ([`Median::push_gated`](crate::median::Median::push_gated)):
    /// `Some(g)` passes a reading unchanged unless it is more than `g` from the window median,
    /// which removes spikes without the plain median's one-sample lag during motion; a held-back
    /// reading whose next reading shows it was the start of motion is added to that one (the
    /// rotation is kept). `None` = the thesis's plain median. About 20 °/s (0.35 rad/s) separates the
    /// thesis's ±100 °/s rest spikes from robot motion at 100 Hz.
    pub gyro_spike_gate_rad_s: Option<f32>,
    /// `SPIKE_REMOVED` is raised only when the median moved a gyro reading by more than this,
    /// rad/s. A plain median replaces the newest sample of a noisy signal about two times in
    /// three; flagging every such sample would say nothing. Default 0.35 rad/s (≈ 20 °/s).
    pub spike_flag_min_rad_s: f32,
    /// Plausibility limit of a gyro reading, rad/s: a larger magnitude (no MEMS gyro measures
    /// it) is treated as an invalid value. Default 1000 rad/s.
    pub gyr_abs_max_rad_s: f32,
    /// Plausibility limit of an accelerometer reading, m/s². Default 10 000 m/s² (≈ 1000 g).
    pub acc_abs_max_m_s2: f32,
    /// Median of [`MEDIAN_LEN`] on each accelerometer axis (the thesis: off).
    pub median_acc: bool,
    /// Bias tracking after calibration.
    pub bias_tracking: BiasTracking,
    /// Rest detector thresholds.
    pub rest: RestConfig,
    /// Run the thesis's per-axis angle estimators: the gyro KF and the raw rate integration
    /// ([`ModulePipeline::gyro_kf_angle_rad`], [`ModulePipeline::gyro_kf_rate_rad_s`],
    /// [`ModulePipeline::raw_angle_rad`]). They are outputs of their own: the pipeline's output
    /// sample and the [`Tracker`](crate::tracker::Tracker) do not use them, so a consumer that
    /// never reads them (a replay) can switch them off and save about a quarter of the
    /// pipeline's work. Default `true`.
    pub thesis_angles: bool,
    /// Thesis gyro KF parameters (each axis).
    pub gyro_kf: GyroKfParams,
    /// Use the calibration's gyro variance as the gyro KF's `R` when it is known.
    pub gyro_kf_r_from_calibration: bool,
    /// Thesis accelerometer KF parameters; `None` = do not run it. It needs
    /// [`Calibration::acc_rest_mean_m_s2`] for gravity removal.
    pub acc_kf: Option<AccKfParams>,
    /// Calibration to start from.
    pub calibration: Calibration,
}

impl Default for PipelineConfig {
    /// The thesis module (LIS331DLH ±2 g, LPR503AL 1x on a 10-bit 3.3 V ADC), median(3) on
    /// the gyro behind a 0.35 rad/s (≈ 20 °/s) spike gate (spikes removed, no median lag in
    /// motion: a plain median cost ≈ 0.9° of inclination on BROAD's fast trial and 0.2–0.3°
    /// on the simulated FANUC runs), low-pass bias tracking with τ = 5 s at rest, default rest
    /// thresholds and KF parameters, no accelerometer KF, zero bias.
    /// [`PipelineConfig::thesis`] is the thesis's processing exactly.
    fn default() -> Self {
        Self {
            acc_model: AccModel::Lis331dlh(Lis331dlh::default()),
            gyro_model: GyroModel::Lpr503al(Lpr503al::default()),
            mag_model: MagModel::None,
            gyr_axes_present: [true; 3],
            median_gyro: true,
            gyro_spike_gate_rad_s: Some(0.35),
            spike_flag_min_rad_s: 0.35,
            gyr_abs_max_rad_s: 1000.0,
            acc_abs_max_m_s2: 10_000.0,
            median_acc: false,
            bias_tracking: BiasTracking::LowPass { tau_s: 5.0 },
            rest: RestConfig::default(),
            thesis_angles: true,
            gyro_kf: GyroKfParams::default(),
            gyro_kf_r_from_calibration: true,
            acc_kf: None,
            calibration: Calibration::NONE,
        }
    }
}

impl PipelineConfig {
    /// The gyro axes raw records deliver, `[x, y, z]`: the sensor model's that
    /// [`gyr_axes_present`](Self::gyr_axes_present) keeps (SI samples have
    /// `gyr_axes_present`'s).
    pub fn record_gyro_axes(&self) -> [bool; 3] {
        let m = self.gyro_model.axes_present();
        core::array::from_fn(|i| self.gyr_axes_present[i] && m[i])
    }

    /// The thesis's processing exactly: [`Default`] but with the calibration bias held
    /// fixed ([`BiasTracking::Off`]) and the plain median(3) (no spike gate).
    pub fn thesis() -> Self {
        Self {
            bias_tracking: BiasTracking::Off,
            gyro_spike_gate_rad_s: None,
            ..Self::default()
        }
    }
}

/// A configuration value out of its valid range (from [`PipelineConfig::validate`]).
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfigError {
    /// Dotted path of the field, e.g. `"gyro_model.Lpr503al.adc_bits"`.
    pub field: &'static str,
    /// The offending value (as `f32`).
    pub value: f32,
    /// What the field must satisfy.
    pub requirement: &'static str,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid pipeline configuration: {} = {} (must be {})",
            self.field, self.value, self.requirement
        )
    }
}

impl core::error::Error for ConfigError {}

/// `Err` unless `ok`.
fn require(
    ok: bool,
    field: &'static str,
    value: f32,
    requirement: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            value,
            requirement,
        })
    }
}

fn non_neg(x: f32) -> bool {
    x.is_finite() && x >= 0.0
}

fn check_digital(d: &Digital3, prefix: &'static [&'static str; 4]) -> Result<(), ConfigError> {
    require(
        d.scale.is_finite() && d.scale != 0.0,
        prefix[0],
        d.scale,
        "finite and non-zero",
    )?;
    require(
        d.right_shift <= 15,
        prefix[1],
        f32::from(d.right_shift),
        "at most 15",
    )?;
    require(
        d.min_count < d.max_count,
        prefix[2],
        f32::from(d.min_count),
        "below max_count",
    )?;
    for &o in &d.offset_counts {
        require(o.is_finite(), prefix[3], o, "finite")?;
    }
    Ok(())
}

impl PipelineConfig {
    /// Check every numeric field; the first one out of range is returned with its path.
    /// [`ModulePipeline::new`] never panics on a bad configuration (bad values only lead to
    /// flagged or skipped samples); use this (or [`ModulePipeline::try_new`]) to refuse it up
    /// front, e.g. when a front end loads a configuration file.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if let AccModel::Digital(d) = &self.acc_model {
            check_digital(
                d,
                &[
                    "acc_model.Digital.scale",
                    "acc_model.Digital.right_shift",
                    "acc_model.Digital.min_count",
                    "acc_model.Digital.offset_counts",
                ],
            )?;
        }
        match &self.gyro_model {
            GyroModel::Lpr503al(m) => {
                require(
                    positive_finite(m.sensitivity_v_per_dps),
                    "gyro_model.Lpr503al.sensitivity_v_per_dps",
                    m.sensitivity_v_per_dps,
                    "positive",
                )?;
                require(
                    positive_finite(m.adc_ref_v),
                    "gyro_model.Lpr503al.adc_ref_v",
                    m.adc_ref_v,
                    "positive",
                )?;
                require(
                    (1..=16).contains(&m.adc_bits),
                    "gyro_model.Lpr503al.adc_bits",
                    f32::from(m.adc_bits),
                    "1..=16",
                )?;
                require(
                    m.zero_rate_v.is_finite(),
                    "gyro_model.Lpr503al.zero_rate_v",
                    m.zero_rate_v,
                    "finite",
                )?;
                require(
                    positive_finite(m.full_scale_dps),
                    "gyro_model.Lpr503al.full_scale_dps",
                    m.full_scale_dps,
                    "positive",
                )?;
            }
            GyroModel::Digital(d) => check_digital(
                d,
                &[
                    "gyro_model.Digital.scale",
                    "gyro_model.Digital.right_shift",
                    "gyro_model.Digital.min_count",
                    "gyro_model.Digital.offset_counts",
                ],
            )?,
        }
        if let MagModel::Digital(d) = &self.mag_model {
            check_digital(
                d,
                &[
                    "mag_model.Digital.scale",
                    "mag_model.Digital.right_shift",
                    "mag_model.Digital.min_count",
                    "mag_model.Digital.offset_counts",
                ],
            )?;
        }
        if let Some(g) = self.gyro_spike_gate_rad_s {
            require(non_neg(g), "gyro_spike_gate_rad_s", g, "finite and ≥ 0")?;
        }
        require(
            positive_finite(self.gyr_abs_max_rad_s),
            "gyr_abs_max_rad_s",
            self.gyr_abs_max_rad_s,
            "positive",
        )?;
        require(
            positive_finite(self.acc_abs_max_m_s2),
            "acc_abs_max_m_s2",
            self.acc_abs_max_m_s2,
            "positive",
        )?;
        require(
            non_neg(self.spike_flag_min_rad_s),
            "spike_flag_min_rad_s",
            self.spike_flag_min_rad_s,
            "finite and ≥ 0",
        )?;
        match self.bias_tracking {
            BiasTracking::Off => {}
            BiasTracking::LowPass { tau_s } => {
                require(
                    positive_finite(tau_s),
                    "bias_tracking.LowPass.tau_s",
                    tau_s,
                    "positive",
                )?;
            }
            BiasTracking::FirstRest { tau_s, leave_rad_s } => {
                require(
                    positive_finite(tau_s),
                    "bias_tracking.FirstRest.tau_s",
                    tau_s,
                    "positive",
                )?;
                require(
                    leave_rad_s >= 0.0,
                    "bias_tracking.FirstRest.leave_rad_s",
                    leave_rad_s,
                    "non-negative",
                )?;
            }
            BiasTracking::Kalman(k) => {
                require(
                    non_neg(k.q),
                    "bias_tracking.Kalman.q",
                    k.q,
                    "finite and ≥ 0",
                )?;
                require(
                    non_neg(k.q_bias_rad2_s3),
                    "bias_tracking.Kalman.q_bias_rad2_s3",
                    k.q_bias_rad2_s3,
                    "finite and ≥ 0",
                )?;
                require(
                    positive_finite(k.r_rad2_s2),
                    "bias_tracking.Kalman.r_rad2_s2",
                    k.r_rad2_s2,
                    "positive",
                )?;
                require(
                    positive_finite(k.r_rest_rad2_s2),
                    "bias_tracking.Kalman.r_rest_rad2_s2",
                    k.r_rest_rad2_s2,
                    "positive",
                )?;
                for &p0 in &k.p0 {
                    require(non_neg(p0), "bias_tracking.Kalman.p0", p0, "finite and ≥ 0")?;
                }
            }
        }
        let r = &self.rest;
        require(
            positive_finite(r.gyr_norm_max_rad_s),
            "rest.gyr_norm_max_rad_s",
            r.gyr_norm_max_rad_s,
            "positive",
        )?;
        require(
            positive_finite(r.acc_dev_max_m_s2),
            "rest.acc_dev_max_m_s2",
            r.acc_dev_max_m_s2,
            "positive",
        )?;
        require(
            r.acc_g_tol_m_s2 > 0.0,
            "rest.acc_g_tol_m_s2",
            r.acc_g_tol_m_s2,
            "positive (infinity disables the check)",
        )?;
        require(
            positive_finite(r.gravity_m_s2),
            "rest.gravity_m_s2",
            r.gravity_m_s2,
            "positive",
        )?;
        require(
            non_neg(r.acc_mean_tau_s),
            "rest.acc_mean_tau_s",
            r.acc_mean_tau_s,
            "finite and ≥ 0",
        )?;
        require(
            positive_finite(r.gyr_dev_max_rad_s),
            "rest.gyr_dev_max_rad_s",
            r.gyr_dev_max_rad_s,
            "positive",
        )?;
        require(
            positive_finite(r.gyr_bias_max_rad_s),
            "rest.gyr_bias_max_rad_s",
            r.gyr_bias_max_rad_s,
            "positive",
        )?;
        require(
            non_neg(r.gyr_mean_tau_s),
            "rest.gyr_mean_tau_s",
            r.gyr_mean_tau_s,
            "finite and ≥ 0",
        )?;
        require(
            positive_finite(r.acc_dir_max_rad),
            "rest.acc_dir_max_rad",
            r.acc_dir_max_rad,
            "positive",
        )?;
        require(
            non_neg(r.spike_max_s),
            "rest.spike_max_s",
            r.spike_max_s,
            "finite and ≥ 0",
        )?;
        require(
            r.gyr_mean_fresh_max_rad_s > 0.0,
            "rest.gyr_mean_fresh_max_rad_s",
            r.gyr_mean_fresh_max_rad_s,
            "positive (infinity disables the check)",
        )?;
        require(
            r.gyr_mean_fresh_growth_rad_s2 >= 0.0,
            "rest.gyr_mean_fresh_growth_rad_s2",
            r.gyr_mean_fresh_growth_rad_s2,
            "≥ 0",
        )?;
        require(
            non_neg(r.min_duration_s),
            "rest.min_duration_s",
            r.min_duration_s,
            "finite and ≥ 0",
        )?;
        require(
            positive_finite(r.max_gap_s),
            "rest.max_gap_s",
            r.max_gap_s,
            "positive",
        )?;
        let g = &self.gyro_kf;
        require(non_neg(g.q), "gyro_kf.q", g.q, "finite and ≥ 0")?;
        require(
            positive_finite(g.r_rad2_s2),
            "gyro_kf.r_rad2_s2",
            g.r_rad2_s2,
            "positive",
        )?;
        for &p0 in &g.p0 {
            require(non_neg(p0), "gyro_kf.p0", p0, "finite and ≥ 0")?;
        }
        if let Some(a) = &self.acc_kf {
            require(non_neg(a.q), "acc_kf.q", a.q, "finite and ≥ 0")?;
            require(
                positive_finite(a.r_m2_s4),
                "acc_kf.r_m2_s4",
                a.r_m2_s4,
                "positive",
            )?;
            for &p0 in &a.p0 {
                require(non_neg(p0), "acc_kf.p0", p0, "finite and ≥ 0")?;
            }
        }
        for &b in &self.calibration.gyr_bias_rad_s {
            require(b.is_finite(), "calibration.gyr_bias_rad_s", b, "finite")?;
        }
        Ok(())
    }
}

/// Why a sample was refused (the pipeline state is unchanged).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PipelineError {
    /// The sample's time is before the previous sample's.
    TimeWentBackwards {
        /// Previous sample time, µs.
        prev_t_us: u64,
        /// This sample's time, µs.
        t_us: u64,
    },
    /// The record's gyro reading is of another kind than the configured model.
    GyroModelMismatch {
        /// The configured model.
        configured: &'static str,
        /// What the record carried.
        record: &'static str,
    },
}

impl fmt::Display for PipelineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::TimeWentBackwards { prev_t_us, t_us } => write!(
                f,
                "sample time {t_us} µs is before the previous sample's {prev_t_us} µs"
            ),
            Self::GyroModelMismatch { configured, record } => write!(
                f,
                "gyro model mismatch: configured {configured}, record carries a {record} reading"
            ),
        }
    }
}

impl core::error::Error for PipelineError {}

/// Unwraps the master's 32-bit microsecond clock (wraps every 2³² µs ≈ 71.6 min) into a
/// monotonic 64-bit time. A step back of more than half the range is taken as a wrap; a
/// sample slightly older than a wrap (a late one) is placed before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TimeUnwrapper {
    last: Option<u32>,
    epoch: u64,
}

impl TimeUnwrapper {
    /// Nothing seen yet; the first time is in epoch 0.
    pub const fn new() -> Self {
        Self {
            last: None,
            epoch: 0,
        }
    }

    /// The unwrapped time in µs for the raw master time `t_us`.
    pub fn unwrap(&mut self, t_us: u32) -> u64 {
        const HALF: u32 = 1 << 31;
        if let Some(last) = self.last {
            if t_us < last && last - t_us > HALF {
                self.epoch += 1;
            } else if t_us > last && t_us - last > HALF && self.epoch > 0 {
                // A late sample from before the last wrap: do not move the state.
                return ((self.epoch - 1) << 32) | u64::from(t_us);
            }
        }
        self.last = Some(t_us);
        (self.epoch << 32) | u64::from(t_us)
    }
}

/// One module's signal pipeline; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModulePipeline {
    config: PipelineConfig,
    median_gyr: Median3Axis<MEDIAN_LEN>,
    median_acc: Median3Axis<MEDIAN_LEN>,
    rest: RestDetector,
    /// Bias subtracted from the median output (calibration + low-pass tracking), rad/s.
    bias_rad_s: Vec3,
    bias_kf: [GyroBiasKf; 3],
    gyro_kf: [GyroKf; 3],
    raw_angle: [RateIntegrator; 3],
    acc_kf: [AccKf; 3],
    calibration: Calibration,
    last_t_us: Option<u64>,
    last_seq: Option<u8>,
    last_out: ImuSample,
    last_gyr_rad_s: Vec3,
    last_acc_m_s2: Vec3,
    /// Gyro axes whose KF has had a finite measurement.
    gyr_seen: [bool; 3],
    /// Input axes that have had a finite value (a NaN on such an axis, while the sensor's
    /// other axes are finite, is a dropout and flagged; an axis never seen is absent).
    gyr_in_seen: [bool; 3],
    acc_in_seen: [bool; 3],
    bias_alpha: LowPassAlpha,
    calibrator: Option<StaticCalibrator>,
    /// Whether the bias is known (measured calibration, or learnt at rest long enough for
    /// the tracker to settle); the rest detector then bounds the rate around it.
    bias_known: bool,
    /// Time spent at rest with bias tracking since the bias became unknown, s.
    bias_learn_s: f32,
    /// Seconds since the bias was last measured at rest in this run (a finished static
    /// calibration, or tracking at rest once it has settled); `None` when it was not (a
    /// calibration file may be of another day). The rest detector then bounds the rate's
    /// mean around it ([`RestDetector::update_with_fresh_bias`]).
    bias_age_s: Option<f32>,
    /// [`BiasTracking::FirstRest`]: the first rest with bias learning has ended.
    bias_first_rest_over: bool,
    /// The calibration corrects the magnetometer ([`Calibration::corrects_mag`]).
    mag_corrected: bool,
}

impl ModulePipeline {
    /// A pipeline starting from `config.calibration`.
    pub fn new(config: PipelineConfig) -> Self {
        let bias_params = match config.bias_tracking {
            BiasTracking::Kalman(p) => p,
            _ => GyroBiasKfParams::default(),
        };
        let acc_params = config.acc_kf.unwrap_or_default();
        let mut p = Self {
            config,
            median_gyr: Median3Axis::new(),
            median_acc: Median3Axis::new(),
            rest: RestDetector::new(config.rest),
            bias_rad_s: [0.0; 3],
            bias_kf: [GyroBiasKf::new(bias_params); 3],
            gyro_kf: [GyroKf::new(config.gyro_kf); 3],
            raw_angle: [RateIntegrator::new(); 3],
            acc_kf: [AccKf::new(acc_params); 3],
            calibration: Calibration::NONE,
            last_t_us: None,
            last_seq: None,
            last_out: ImuSample::empty(0),
            last_gyr_rad_s: [f32::NAN; 3],
            last_acc_m_s2: [f32::NAN; 3],
            gyr_seen: [false; 3],
            gyr_in_seen: [false; 3],
            acc_in_seen: [false; 3],
            bias_alpha: LowPassAlpha::new(),
            calibrator: None,
            bias_known: false,
            bias_learn_s: 0.0,
            bias_age_s: None,
            bias_first_rest_over: false,
            mag_corrected: false,
        };
        p.set_calibration(&config.calibration);
        p
    }

    /// A pipeline, after [`PipelineConfig::validate`].
    pub fn try_new(config: PipelineConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self::new(config))
    }

    /// The configuration.
    pub const fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Back to the start state, keeping the current calibration.
    pub fn reset(&mut self) {
        let cal = self.calibration();
        *self = Self::new(self.config);
        self.set_calibration(&cal);
    }

    /// Install a calibration: bias (resets tracked bias to it) and, when
    /// [`PipelineConfig::gyro_kf_r_from_calibration`], the gyro KFs' `R` from the variances;
    /// the accelerometer KFs' `R` from the accelerometer variances when known.
    pub fn set_calibration(&mut self, cal: &Calibration) {
        let mut c = *cal;
        for b in &mut c.gyr_bias_rad_s {
            if !b.is_finite() {
                *b = 0.0;
            }
        }
        self.calibration = c;
        self.mag_corrected = c.corrects_mag();
        self.bias_rad_s = c.gyr_bias_rad_s;
        // Calibration::NONE (zero bias, unknown variance) says nothing about the bias.
        self.bias_known = c.gyr_bias_rad_s.iter().any(|&b| b != 0.0)
            || c.gyr_var_rad2_s2.iter().any(|&v| positive_finite(v));
        self.bias_learn_s = 0.0;
        self.bias_age_s = None;
        self.bias_first_rest_over = false;
        let bias_params = match self.config.bias_tracking {
            BiasTracking::Kalman(p) => p,
            _ => GyroBiasKfParams::default(),
        };
        for i in 0..3 {
            let mut kf = GyroBiasKf::new(bias_params);
            if self.config.gyro_kf_r_from_calibration && positive_finite(c.gyr_var_rad2_s2[i]) {
                self.gyro_kf[i].set_r(c.gyr_var_rad2_s2[i]);
                kf.set_r(c.gyr_var_rad2_s2[i]);
            }
            self.bias_kf[i] = kf;
            if positive_finite(c.acc_var_m2_s4[i]) {
                self.acc_kf[i].set_r(c.acc_var_m2_s4[i]);
            }
        }
    }

    /// Replaces only the magnetometer correction `W·(m − b)` of the calibration (hard iron
    /// `b`, soft iron `W`, e.g. a fit from the motion so far), leaving the bias, its tracking
    /// and the variances as they are. Samples from the next one on are corrected.
    pub fn set_mag_calibration(&mut self, hard_iron: Vec3, soft_iron: [[f32; 3]; 3]) {
        self.calibration.mag_hard_iron = hard_iron;
        self.calibration.mag_soft_iron = soft_iron;
        self.mag_corrected = self.calibration.corrects_mag();
    }

    /// The current calibration, with the gyro bias as currently tracked.
    pub fn calibration(&self) -> Calibration {
        Calibration {
            gyr_bias_rad_s: self.bias_rad_s(),
            ..self.calibration
        }
    }

    /// Gyro bias currently subtracted, rad/s, sensor frame.
    pub fn bias_rad_s(&self) -> Vec3 {
        match self.config.bias_tracking {
            BiasTracking::Kalman(_) => core::array::from_fn(|i| {
                self.calibration.gyr_bias_rad_s[i] + self.bias_kf[i].bias_rad_s()
            }),
            _ => self.bias_rad_s,
        }
    }

    /// Whether the gyro bias is known: from a measured (or non-zero) calibration, or learnt
    /// at rest for long enough that the tracking has settled (3τ for
    /// [`BiasTracking::LowPass`], 3.5 time constants for [`BiasTracking::Kalman`]). Until
    /// then rest is detected without a bound around the bias (only its plausibility limit
    /// [`RestConfig::gyr_bias_max_rad_s`]), which is what lets an unknown bias be learnt.
    pub const fn bias_known(&self) -> bool {
        self.bias_known
    }

    /// Whether the last sample was at rest.
    pub const fn at_rest(&self) -> bool {
        self.rest.at_rest()
    }

    /// The rest detector (state and diagnostics).
    pub const fn rest_detector(&self) -> &RestDetector {
        &self.rest
    }

    /// Thesis gyro KF per axis (x, y, z).
    pub const fn gyro_kf(&self) -> &[GyroKf; 3] {
        &self.gyro_kf
    }

    /// Thesis gyro KF integrated angle per sensor axis, rad (`NAN` for an axis that has not
    /// had a finite reading yet, e.g. the LPR503AL's z, and for every axis while
    /// [`PipelineConfig::thesis_angles`] is off).
    pub fn gyro_kf_angle_rad(&self) -> Vec3 {
        let present = self.gyr_seen;
        core::array::from_fn(|i| {
            if present[i] {
                self.gyro_kf[i].angle_rad()
            } else {
                f32::NAN
            }
        })
    }

    /// Thesis gyro KF filtered rate per sensor axis, rad/s (`NAN` for an axis that has not
    /// had a finite reading yet, or with [`PipelineConfig::thesis_angles`] off).
    pub fn gyro_kf_rate_rad_s(&self) -> Vec3 {
        let present = self.gyr_seen;
        core::array::from_fn(|i| {
            if present[i] {
                self.gyro_kf[i].rate_rad_s()
            } else {
                f32::NAN
            }
        })
    }

    /// The thesis's raw baseline: rectangular integration of the clean rate per sensor axis,
    /// rad (`NAN` for an axis that has not had a finite reading yet, or with
    /// [`PipelineConfig::thesis_angles`] off).
    pub fn raw_angle_rad(&self) -> Vec3 {
        core::array::from_fn(|i| {
            if self.gyr_seen[i] {
                self.raw_angle[i].angle_rad()
            } else {
                f32::NAN
            }
        })
    }

    /// Bias-tracking KF per axis (meaningful with [`BiasTracking::Kalman`]).
    pub const fn gyro_bias_kf(&self) -> &[GyroBiasKf; 3] {
        &self.bias_kf
    }

    /// Thesis accelerometer KF per axis, when configured.
    pub fn acc_kf(&self) -> Option<&[AccKf; 3]> {
        self.config.acc_kf.map(|_| &self.acc_kf)
    }

    /// The last output sample.
    pub const fn last_output(&self) -> &ImuSample {
        &self.last_out
    }

    /// Start collecting a static calibration from the following samples (median-filtered,
    /// before bias removal). Restarts a collection in progress.
    pub fn start_calibration(&mut self) {
        self.calibrator = Some(StaticCalibrator::new());
    }

    /// The calibration being collected, if any.
    pub const fn calibrator(&self) -> Option<&StaticCalibrator> {
        self.calibrator.as_ref()
    }

    /// Stop collecting and evaluate the period against `criteria`. On success the result is
    /// installed ([`set_calibration`](Self::set_calibration), keeping the magnetometer
    /// correction, which a rest cannot measure) and returned; on refusal the previous
    /// calibration stays. `None` when no collection was started.
    pub fn finish_calibration(
        &mut self,
        criteria: &CalibrationCriteria,
    ) -> Option<Result<StaticCalibration, CalibrationError>> {
        let cal = self.calibrator.take()?;
        let result = cal.finish(criteria);
        if let Ok(c) = &result {
            self.set_calibration(&Calibration {
                mag_hard_iron: self.calibration.mag_hard_iron,
                mag_soft_iron: self.calibration.mag_soft_iron,
                ..Calibration::from(c)
            });
            // Measured at rest just now.
            self.bias_age_s = Some(0.0);
        }
        Some(result)
    }

    /// The gyro axes [`process_record`](Self::process_record) delivers, `[x, y, z]`: those of
    /// the sensor model that [`PipelineConfig::gyr_axes_present`] keeps (an absent axis is
    /// always `NAN`). SI samples ([`process_sample`](Self::process_sample)) have the axes of
    /// [`PipelineConfig::gyr_axes_present`].
    pub fn record_gyro_axes(&self) -> [bool; 3] {
        self.config.record_gyro_axes()
    }

    /// Process one raw record at unwrapped time `t_us` (µs; see [`TimeUnwrapper`]).
    pub fn process_record(
        &mut self,
        rec: &ModuleRecord,
        t_us: u64,
    ) -> Result<ImuSample, PipelineError> {
        let mut out = ImuSample::empty(t_us);
        self.process_record_into(rec, t_us, &mut out)?;
        Ok(out)
    }

    /// [`process_record`](Self::process_record) writing the output sample into `out` (left
    /// unchanged on an error): a caller that keeps the latest sample avoids copying it through
    /// the stack.
    pub fn process_record_into(
        &mut self,
        rec: &ModuleRecord,
        t_us: u64,
        out: &mut ImuSample,
    ) -> Result<(), PipelineError> {
        let mut flags = SampleFlags(0);
        if rec.flags.contains(RecordFlags::STALE) {
            flags.insert(SampleFlags::STALE);
        }
        if rec.flags.contains(RecordFlags::OVERRUN) {
            flags.insert(SampleFlags::GAP_BEFORE);
        }
        let mut acc = [f32::NAN; 3];
        if let Some(words) = rec.acc {
            let d = self.config.acc_model.to_si(words);
            acc = d.value;
            flags.insert(d.flags.0);
        }
        let mut gyr = [f32::NAN; 3];
        if let Some(raw) = &rec.gyro {
            let d = self.config.gyro_model.to_si(raw)?;
            gyr = d.value;
            flags.insert(d.flags.0);
        }
        let mut mag = [f32::NAN; 3];
        if let (Some(words), MagModel::Digital(m)) = (rec.mag, self.config.mag_model) {
            let d = m.to_si(words);
            mag = d.value;
            flags.insert(d.flags.0);
        }
        let present = self.record_gyro_axes();
        let stale = flags.contains(SampleFlags::STALE);
        if !stale {
            if let Some(last) = self.last_seq {
                if rec.sample_seq != last.wrapping_add(1) {
                    // The module's counter skipped: samples were lost before this one.
                    flags.insert(SampleFlags::GAP_BEFORE);
                }
            }
        }
        self.process_inner(t_us, acc, gyr, mag, flags, present, out)?;
        if !stale {
            self.last_seq = Some(rec.sample_seq);
        }
        Ok(())
    }

    /// The calibration's magnetometer correction `W·(m − b)`, on a complete reading only. Out
    /// of line: most modules have no magnetometer correction, and inlined it cost every
    /// sample of the pipeline 25 instructions on the Cortex-M4F.
    #[inline(never)]
    fn correct_mag(&self, m: &mut Vec3) {
        if m.iter().all(|v| v.is_finite()) {
            *m = crate::calib::magnetic::apply(
                &self.calibration.mag_hard_iron,
                &self.calibration.mag_soft_iron,
                *m,
            );
        }
    }

    /// Process one SI sample (CSV input: the sensor model is skipped; median, bias removal,
    /// rest detection, bias tracking and the KFs still apply). Input flags are kept.
    pub fn process_sample(&mut self, s: &ImuSample) -> Result<ImuSample, PipelineError> {
        let mut out = ImuSample::empty(s.t_us);
        self.process_sample_into(s, &mut out)?;
        Ok(out)
    }

    /// [`process_sample`](Self::process_sample) writing the output sample into `out` (left
    /// unchanged on an error).
    pub fn process_sample_into(
        &mut self,
        s: &ImuSample,
        out: &mut ImuSample,
    ) -> Result<(), PipelineError> {
        let present = self.config.gyr_axes_present;
        self.process_inner(
            s.t_us,
            s.acc_m_s2,
            s.gyr_rad_s,
            s.mag,
            s.flags,
            present,
            out,
        )
    }

    // The per-sample stages are forced inline on hosts: the sample then stays in registers
    // (copying [f32; 3] values through the stack stalls on store forwarding, measured on the
    // replay). On a microcontroller (`target_os = "none"`) they are left to the compiler, which
    // keeps the flash footprint.
    #[allow(clippy::too_many_arguments)]
    #[cfg_attr(not(target_os = "none"), inline(always))]
    fn process_inner(
        &mut self,
        t_us: u64,
        acc_in: Vec3,
        gyr_in: Vec3,
        mag_in: Vec3,
        flags_in: SampleFlags,
        gyr_present: [bool; 3],
        dst: &mut ImuSample,
    ) -> Result<(), PipelineError> {
        let dt_s = match self.last_t_us {
            Some(prev) if t_us < prev => {
                return Err(PipelineError::TimeWentBackwards {
                    prev_t_us: prev,
                    t_us,
                });
            }
            Some(prev) => {
                // Convert through u32 when it fits: a native conversion on Cortex-M4F
                // (u64 → f32 is a library call there).
                let d = t_us - prev;
                let d_f = match u32::try_from(d) {
                    Ok(d32) => d32 as f32,
                    Err(_) => d as f32,
                };
                d_f * 1.0e-6
            }
            None => 0.0,
        };
        let mut flags = flags_in;
        if flags.contains(SampleFlags::STALE) {
            let mut out = self.last_out;
            out.t_us = t_us;
            out.flags = SampleFlags(
                SampleFlags::STALE | (self.last_out.flags.0 & SampleFlags::AT_REST) | flags.0,
            );
            *dst = out;
            return Ok(());
        }
        self.last_t_us = Some(t_us);

        // Gyroscope: validity, median, bias removal. A non-finite or implausible value of an
        // axis the part has is invalid (flagged when implausible, or when the axis has had
        // values and the rest of the sensor is there: a dropout).
        let (gyr_valid, gyr_invalid) = valid_axes(
            gyr_in,
            gyr_present,
            self.config.gyr_abs_max_rad_s,
            &mut self.gyr_in_seen,
        );
        if gyr_invalid {
            flags.insert(SampleFlags::INVALID_VALUE);
        }
        let gyr_med = if self.config.median_gyro {
            let m = self
                .median_gyr
                .push_gated(gyr_valid, self.config.gyro_spike_gate_rad_s);
            let min = self.config.spike_flag_min_rad_s;
            let spike = (0..3).any(|i| m.replaced[i] && f32::abs(gyr_valid[i] - m.value[i]) > min);
            if spike {
                flags.insert(SampleFlags::SPIKE_REMOVED);
            }
            m.value
        } else {
            gyr_valid
        };
        let bias = self.bias_rad_s();
        // `FirstRest` removes only the part beyond `leave`; the plain subtraction otherwise
        // (no per-axis comparisons: measured on the Cortex-M4F, +49 instructions per sample).
        let leave = match self.config.bias_tracking {
            BiasTracking::FirstRest { leave_rad_s, .. } => leave_rad_s,
            _ => 0.0,
        };
        let gyr_out: Vec3 = if leave > 0.0 {
            core::array::from_fn(|i| {
                let b = bias[i];
                let removed = if b > leave {
                    b - leave
                } else if b < -leave {
                    b + leave
                } else {
                    0.0
                };
                gyr_med[i] - removed
            })
        } else {
            core::array::from_fn(|i| gyr_med[i] - bias[i])
        };

        // Accelerometer: validity, optional median.
        let (acc_valid, acc_invalid) = valid_axes(
            acc_in,
            [true; 3],
            self.config.acc_abs_max_m_s2,
            &mut self.acc_in_seen,
        );
        if acc_invalid {
            flags.insert(SampleFlags::INVALID_VALUE);
        }
        let acc_out = if self.config.median_acc {
            self.median_acc.push(acc_valid).value
        } else {
            acc_valid
        };

        // Magnetometer: infinities are invalid; the calibration's hard- and soft-iron
        // correction applies to a complete reading.
        let mut mag_out = mag_in;
        for m in &mut mag_out {
            if m.is_infinite() {
                *m = f32::NAN;
                flags.insert(SampleFlags::INVALID_VALUE);
            }
        }
        if self.mag_corrected {
            self.correct_mag(&mut mag_out);
        }

        // Rest detection on the median output before bias removal, so that an unknown
        // bias cannot keep the sensor from ever being at rest (latest value of a sensor
        // absent from this sample is held).
        // (Held values go to the detector from locals: reading the fields straight back after
        // storing them stalls on store forwarding.)
        let gyr_rest = if gyr_med.iter().any(|v| v.is_finite()) {
            gyr_med
        } else {
            self.last_gyr_rad_s
        };
        let acc_rest = if acc_out.iter().all(|v| v.is_finite()) {
            acc_out
        } else {
            self.last_acc_m_s2
        };
        self.last_gyr_rad_s = gyr_rest;
        self.last_acc_m_s2 = acc_rest;
        let sat = SampleFlags::ACC_SATURATED | SampleFlags::GYR_SATURATED;
        let valid = flags.0 & sat == 0;
        let known_bias = if self.bias_known { Some(bias) } else { None };
        if let Some(age) = &mut self.bias_age_s {
            *age += dt_s;
        }
        let at_rest = self.rest.update_with_fresh_bias(
            dt_s,
            gyr_rest,
            known_bias,
            self.bias_age_s,
            acc_rest,
            valid,
        );
        if at_rest {
            flags.insert(SampleFlags::AT_REST);
        }
        let learn = at_rest;

        // Calibration collection (pre-bias values).
        if let Some(c) = &mut self.calibrator {
            c.push(t_us, gyr_med, acc_out);
        }

        // Bias tracking.
        match self.config.bias_tracking {
            BiasTracking::Off => {}
            BiasTracking::LowPass { tau_s } | BiasTracking::FirstRest { tau_s, .. } => {
                let first_only =
                    matches!(self.config.bias_tracking, BiasTracking::FirstRest { .. });
                if first_only && !learn && self.bias_learn_s > 0.0 {
                    self.bias_first_rest_over = true;
                }
                if learn && dt_s > 0.0 && tau_s > 0.0 && !(first_only && self.bias_first_rest_over)
                {
                    // Until the bias is known, and for the first τ of rest, the running mean of
                    // the rest readings (a low-pass from the unknown start would carry most of
                    // the bias for seconds: after a 2 s start rest still 2/3 of it at τ = 5 s).
                    let alpha = if !self.bias_known && self.bias_learn_s < tau_s {
                        dt_s / (self.bias_learn_s + dt_s)
                    } else {
                        self.bias_alpha.get(dt_s, tau_s)
                    };
                    let mut updated = false;
                    for i in 0..3 {
                        if gyr_med[i].is_finite() {
                            self.bias_rad_s[i] += alpha * (gyr_med[i] - self.bias_rad_s[i]);
                            updated = true;
                        }
                    }
                    if updated {
                        flags.insert(SampleFlags::BIAS_UPDATED);
                        self.bias_learn_s += dt_s;
                        if self.bias_learn_s >= 3.0 * tau_s {
                            // Settled on this run's rests (within 5 % of a step): measured.
                            self.bias_known = true;
                            self.bias_age_s = Some(0.0);
                        }
                    }
                }
            }
            BiasTracking::Kalman(params) => {
                let mut updated = false;
                for i in 0..3 {
                    if !gyr_present[i] {
                        continue;
                    }
                    let z = gyr_med[i] - self.calibration.gyr_bias_rad_s[i];
                    self.bias_kf[i].predict(dt_s);
                    if learn && z.is_finite() {
                        self.bias_kf[i].update_rest();
                        updated = true;
                    }
                    self.bias_kf[i].update(z);
                }
                if updated {
                    flags.insert(SampleFlags::BIAS_UPDATED);
                    self.bias_learn_s += dt_s;
                    if self.bias_learn_s >= 3.5 * params.bias_time_constant_s(dt_s) {
                        self.bias_known = true;
                        self.bias_age_s = Some(0.0);
                    }
                }
            }
        }

        // Thesis KFs.
        if self.config.thesis_angles {
            for i in 0..3 {
                self.raw_angle[i].step(dt_s, gyr_out[i]);
                self.gyro_kf[i].predict(dt_s);
                if self.gyro_kf[i].update(gyr_out[i]) {
                    self.gyr_seen[i] = true;
                }
            }
        }
        if self.config.acc_kf.is_some() {
            for i in 0..3 {
                self.acc_kf[i].predict(dt_s);
                let z = acc_out[i] - self.calibration.acc_rest_mean_m_s2[i];
                self.acc_kf[i].update(z);
            }
        }

        let out = ImuSample {
            t_us,
            acc_m_s2: acc_out,
            gyr_rad_s: gyr_out,
            mag: mag_out,
            flags,
        };
        self.last_out = out;
        *dst = out;
        Ok(())
    }
}

/// The valid axes of a 3-axis reading (`NAN` elsewhere) and whether it is invalid: an axis in
/// `present` whose value is non-finite or above `abs_max` is dropped; that is flagged when the
/// value is implausible (above `abs_max`, infinities included) or when the axis has had
/// values before (`seen`, updated here) while the sensor itself is there (some axis not NaN).
#[inline]
fn valid_axes(x: Vec3, present: [bool; 3], abs_max: f32, seen: &mut [bool; 3]) -> (Vec3, bool) {
    // The common reading, every present axis finite and plausible, in one test (`|x| ≤ lim`
    // holds exactly for a finite `x` within `abs_max`; a NaN `abs_max` bounds nothing, as below).
    let lim = abs_max.min(f32::MAX);
    if (0..3).all(|i| !present[i] || f32::abs(x[i]) <= lim) {
        for i in 0..3 {
            seen[i] |= present[i];
        }
        return (
            core::array::from_fn(|i| if present[i] { x[i] } else { f32::NAN }),
            false,
        );
    }
    valid_axes_each(x, present, abs_max, seen)
}

/// [`valid_axes`] axis by axis, for the readings its one test does not take.
#[cold]
#[inline(never)]
fn valid_axes_each(
    x: Vec3,
    present: [bool; 3],
    abs_max: f32,
    seen: &mut [bool; 3],
) -> (Vec3, bool) {
    let sensor_present = !(x[0].is_nan() && x[1].is_nan() && x[2].is_nan());
    let mut out = [f32::NAN; 3];
    let mut invalid = false;
    for i in 0..3 {
        let implausible = f32::abs(x[i]) > abs_max;
        let ok = present[i] && x[i].is_finite() && !implausible;
        out[i] = if ok { x[i] } else { f32::NAN };
        invalid |= present[i] && !ok && (implausible || (sensor_present && seen[i]));
        seen[i] |= ok;
    }
    (out, invalid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_axes_one_test_path_answers_as_the_axis_by_axis_test() {
        const EDGES: [f32; 10] = [
            0.0,
            -0.0,
            2.0,
            -2.0,
            7.0,
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        let bits3 = |b: u8| [b & 1 != 0, b & 2 != 0, b & 4 != 0];
        let mut fast = 0;
        for a in EDGES {
            for b in EDGES {
                for c in EDGES {
                    let x = [a, b, c];
                    for present in (0..8).map(bits3) {
                        for seen0 in (0..8).map(bits3) {
                            for abs_max in [2.0, 7.0, f32::INFINITY, f32::NAN, -1.0] {
                                let (mut seen, mut seen_each) = (seen0, seen0);
                                let (v, inv) = valid_axes(x, present, abs_max, &mut seen);
                                let (w, inv_each) =
                                    valid_axes_each(x, present, abs_max, &mut seen_each);
                                let what = format!(
                                    "x {x:?} present {present:?} seen {seen0:?} max {abs_max}"
                                );
                                assert_eq!(v.map(f32::is_nan), w.map(f32::is_nan), "{what}");
                                for (v, w) in v.iter().zip(&w).filter(|(v, _)| !v.is_nan()) {
                                    assert_eq!(v.to_bits(), w.to_bits(), "{what}");
                                }
                                assert_eq!((inv, seen), (inv_each, seen_each), "{what}");
                                fast += usize::from(
                                    (0..3).all(|i| !present[i] || f32::abs(x[i]) <= abs_max),
                                );
                            }
                        }
                    }
                }
            }
        }
        assert!(
            fast > 1000,
            "the grid reaches the one-test path ({fast} times)"
        );
    }

    #[test]
    fn unwrapper_handles_wrap_and_late_sample() {
        let mut u = TimeUnwrapper::new();
        assert_eq!(u.unwrap(u32::MAX - 10), u64::from(u32::MAX - 10));
        assert_eq!(u.unwrap(5), (1u64 << 32) + 5);
        assert_eq!(u.unwrap(u32::MAX - 2), u64::from(u32::MAX - 2));
        assert_eq!(u.unwrap(20), (1u64 << 32) + 20);
    }

    #[test]
    fn thesis_angles_off_changes_no_output_sample() {
        let mut on = ModulePipeline::new(PipelineConfig::default());
        let mut off = ModulePipeline::new(PipelineConfig {
            thesis_angles: false,
            ..PipelineConfig::default()
        });
        for k in 0..3000u64 {
            let t = k as f32 * 1e-3;
            let mut s = ImuSample::empty(1000 + k * 1000);
            s.acc_m_s2 = [0.3 * libm::sinf(t), 0.1, 9.81];
            s.gyr_rad_s = [0.2 + 0.5 * libm::sinf(2.0 * t), -0.02, 0.3 * libm::cosf(t)];
            // Debug text compares NaN (no magnetometer) as equal, and every bit of the rest.
            let (a, b) = (on.process_sample(&s), off.process_sample(&s));
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "sample {k}");
        }
        assert!(on.gyro_kf_angle_rad()[0].abs() > 0.1, "the thesis KF ran");
        assert!(on.raw_angle_rad()[0].abs() > 0.1, "the raw integration ran");
        assert!(
            off.gyro_kf_angle_rad().iter().all(|a| a.is_nan()),
            "not run: no angle"
        );
    }

    #[test]
    fn magnetometer_correction_applies_and_survives_a_rest_calibration() {
        let w = [[1.1, 0.02, 0.0], [0.02, 0.9, 0.0], [0.0, 0.0, 1.0]];
        let cal = Calibration {
            mag_hard_iron: [10.0, -5.0, 2.0],
            mag_soft_iron: w,
            ..Calibration::NONE
        };
        assert!(cal.corrects_mag() && !Calibration::NONE.corrects_mag());
        let mut p = ModulePipeline::new(PipelineConfig {
            calibration: cal,
            ..PipelineConfig::default()
        });
        let mut s = ImuSample::empty(1000);
        s.acc_m_s2 = [0.0, 0.0, 9.81];
        s.gyr_rad_s = [0.0; 3];
        s.mag = [30.0, 5.0, -40.0];
        let expect = [1.1 * 20.0 + 0.02 * 10.0, 0.02 * 20.0 + 0.9 * 10.0, -42.0];
        let out = p.process_sample(&s).unwrap();
        for i in 0..3 {
            assert!((out.mag[i] - expect[i]).abs() < 1e-4, "{:?}", out.mag);
        }
        // An incomplete reading is passed on as it is (no made-up axes).
        s.t_us += 1000;
        s.mag = [30.0, f32::NAN, -40.0];
        assert_eq!(p.process_sample(&s).unwrap().mag[0], 30.0);
        // A rest calibration measures bias and noise, and keeps the magnetometer fields.
        p.start_calibration();
        for k in 0..2000u64 {
            s.t_us = 10_000 + k * 1000;
            s.gyr_rad_s = [0.01 + 1e-4 * (k % 3) as f32, -0.02, 0.005];
            s.mag = [30.0, 5.0, -40.0];
            p.process_sample(&s).unwrap();
        }
        p.finish_calibration(&CalibrationCriteria::default())
            .unwrap()
            .unwrap();
        let c = p.calibration();
        assert!((c.gyr_bias_rad_s[0] - 0.0101).abs() < 1e-3, "{c:?}");
        assert_eq!((c.mag_hard_iron, c.mag_soft_iron), ([10.0, -5.0, 2.0], w));
    }

    #[test]
    fn time_going_backwards_is_refused_without_state_change() {
        let mut p = ModulePipeline::new(PipelineConfig::default());
        let mut s = ImuSample::empty(1000);
        s.acc_m_s2 = [0.0, 0.0, 9.81];
        s.gyr_rad_s = [0.0; 3];
        p.process_sample(&s).unwrap();
        let before = format!("{p:?}");
        s.t_us = 999;
        assert_eq!(
            p.process_sample(&s),
            Err(PipelineError::TimeWentBackwards {
                prev_t_us: 1000,
                t_us: 999
            })
        );
        assert_eq!(format!("{p:?}"), before);
    }
}
