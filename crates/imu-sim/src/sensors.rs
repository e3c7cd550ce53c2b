//! What a module measures: the error model between the exact kinematics and the output words.
//!
//! The conversion from SI to output words (ranges, quantisation, clipping) is the sensor model of
//! `imu_core::sensor` run backwards ([`imu_core::sensor::Lis331dlh::to_raw`],
//! [`imu_core::sensor::Lpr503al::to_raw`], [`imu_core::sensor::Digital3::to_raw`]), so the
//! simulator and the decoder agree on every constant. This module adds what the part does
//! before its output: scale error, bias (constant part, in-run random walk, and a day-to-day
//! offset against the calibration day), white noise from the datasheet noise densities, the
//! thesis's ±100 °/s spikes at rest (SEED §2, defect B), optionally the pre-fix high-pass defect
//! (defect A), and the analog output's clipping just beyond full scale.
//!
//! Units: specific force m/s², rate rad/s, magnetic field µT, time s, all in the sensor frame.

use imu_core::sensor::{Digital3, Lis331dlh, Lis331dlhRange, Lpr503Output, Lpr503al, SensorKind};
use nalgebra::{Matrix3, Vector3};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

/// Degrees per radian.
const DEG: f64 = 180.0 / core::f64::consts::PI;

/// Which gyroscope a module carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GyroHardware {
    /// The thesis's LPR503AL (x and y only) read by a 10-bit ADC at 3.3 V.
    Lpr503al(Lpr503Output),
    /// A 3-axis digital gyroscope with `lsb_dps` °/s per count and a full 16-bit range
    /// (for example 0.0175 °/s per count = ±573 °/s, an L3GD20 at ±500 °/s).
    Digital3 {
        /// °/s per count.
        lsb_dps: f64,
    },
}

/// Noise and error magnitudes of one sensor type. Each module draws its own constant errors from
/// these at the start of a simulation (seeded), so two modules of a scenario differ the way two
/// real parts do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorSpec {
    /// Gyro white-noise density, °/s/√Hz (LPR503AL typ. 0.014).
    pub gyr_noise_dps_sqrt_hz: f64,
    /// Gyro noise bandwidth in Hz (LPR503AL internal low-pass: 140 Hz; times π/2 for a
    /// first-order roll-off).
    pub gyr_noise_bw_hz: f64,
    /// Standard deviation of the constant gyro bias (zero-rate offset) per axis, °/s.
    pub gyr_bias_sd_dps: f64,
    /// Standard deviation of the day-to-day gyro bias change per axis, °/s: the bias on the
    /// experiment day minus the bias on the calibration day.
    pub gyr_day_offset_sd_dps: f64,
    /// Gyro bias random walk, °/s/√s (in-run bias instability).
    pub gyr_bias_rw_dps_sqrt_s: f64,
    /// Standard deviation of the gyro scale error per axis (0.003 = 0.3 %).
    pub gyr_scale_sd: f64,
    /// Probability per sample and axis of a ±`spike_dps` outlier while the sensor is at rest.
    pub spike_probability: f64,
    /// Size of a spike, °/s (thesis: about 100).
    pub spike_dps: f64,
    /// Time constant of the pre-fix high-pass defect (capacitor C1, SEED §2 defect A), s;
    /// `None` = the fixed hardware.
    pub gyr_high_pass_tau_s: Option<f64>,
    /// Accelerometer white-noise density, µg/√Hz (LIS331DLH typ. 218).
    pub acc_noise_ug_sqrt_hz: f64,
    /// Standard deviation of the accelerometer zero-g offset per axis, mg (datasheet ±20 mg).
    pub acc_bias_sd_mg: f64,
    /// Standard deviation of the accelerometer scale error per axis.
    pub acc_scale_sd: f64,
    /// Magnetometer white noise per axis, µT.
    pub mag_noise_ut: f64,
    /// Standard deviation of the magnetometer hard-iron offset per axis, µT.
    pub mag_offset_sd_ut: f64,
    /// Standard deviation of the magnetometer soft-iron matrix's departure from the identity:
    /// the measured field is `S·b + offset`, `S` symmetric with diagonal `1 + N(0, sd)` and
    /// off-diagonal `N(0, sd / 2)` (0: no soft iron, and nothing drawn for it).
    pub mag_soft_iron_sd: f64,
}

impl ErrorSpec {
    /// The thesis hardware with datasheet noise, a 0.3 % gyro scale spread, ±100 °/s spikes at
    /// rest, and a day-to-day gyro bias change of `day_offset_sd_dps` per axis.
    pub const fn thesis(day_offset_sd_dps: f64) -> Self {
        Self {
            gyr_noise_dps_sqrt_hz: 0.014,
            gyr_noise_bw_hz: 140.0 * core::f64::consts::FRAC_PI_2,
            gyr_bias_sd_dps: 2.0,
            gyr_day_offset_sd_dps: day_offset_sd_dps,
            gyr_bias_rw_dps_sqrt_s: 0.004,
            gyr_scale_sd: 0.003,
            spike_probability: 0.002,
            spike_dps: 100.0,
            gyr_high_pass_tau_s: None,
            acc_noise_ug_sqrt_hz: 218.0,
            acc_bias_sd_mg: 10.0,
            acc_scale_sd: 0.005,
            mag_noise_ut: 0.3,
            mag_offset_sd_ut: 2.0,
            mag_soft_iron_sd: 0.0,
        }
    }

    /// No errors at all: only the range and quantisation of the parts remain.
    pub const fn ideal() -> Self {
        Self {
            gyr_noise_dps_sqrt_hz: 0.0,
            gyr_noise_bw_hz: 0.0,
            gyr_bias_sd_dps: 0.0,
            gyr_day_offset_sd_dps: 0.0,
            gyr_bias_rw_dps_sqrt_s: 0.0,
            gyr_scale_sd: 0.0,
            spike_probability: 0.0,
            spike_dps: 0.0,
            gyr_high_pass_tau_s: None,
            acc_noise_ug_sqrt_hz: 0.0,
            acc_bias_sd_mg: 0.0,
            acc_scale_sd: 0.0,
            mag_noise_ut: 0.0,
            mag_offset_sd_ut: 0.0,
            mag_soft_iron_sd: 0.0,
        }
    }
}

/// Which day is simulated: the day the bias was calibrated, or a later experiment day whose gyro
/// bias differs by the drawn day offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Day {
    /// The calibration day (no day offset).
    Calibration,
    /// The experiment day (bias = calibration-day bias + day offset).
    #[default]
    Experiment,
}

/// The hardware of one module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleHardware {
    /// Accelerometer range (LIS331DLH).
    pub acc_range: Lis331dlhRange,
    /// Gyroscope.
    pub gyro: GyroHardware,
    /// Magnetometer with this many µT per count, if fitted.
    pub mag_lsb_ut: Option<f64>,
    /// Error magnitudes.
    pub errors: ErrorSpec,
}

impl ModuleHardware {
    /// The thesis module: LIS331DLH at ±2 g, LPR503AL 1x output, no magnetometer.
    pub const fn thesis(day_offset_sd_dps: f64) -> Self {
        Self {
            acc_range: Lis331dlhRange::G2,
            gyro: GyroHardware::Lpr503al(Lpr503Output::X1),
            mag_lsb_ut: None,
            errors: ErrorSpec::thesis(day_offset_sd_dps),
        }
    }

    /// Number of gyro axes (2 for the LPR503AL, 3 for a digital gyro).
    pub const fn gyro_axes(&self) -> usize {
        match self.gyro {
            GyroHardware::Lpr503al(_) => 2,
            GyroHardware::Digital3 { .. } => 3,
        }
    }

    /// The decoder a receiver uses for this module's accelerometer.
    pub const fn acc_model(&self) -> Lis331dlh {
        Lis331dlh::new(self.acc_range)
    }

    /// The decoder for this module's gyroscope when it is an LPR503AL.
    pub const fn lpr_model(&self) -> Option<Lpr503al> {
        match self.gyro {
            GyroHardware::Lpr503al(out) => Some(Lpr503al::new(out)),
            GyroHardware::Digital3 { .. } => None,
        }
    }

    /// The decoder for this module's gyroscope when it is a digital 3-axis part.
    pub fn digital_gyro_model(&self) -> Option<Digital3> {
        match self.gyro {
            GyroHardware::Digital3 { lsb_dps } => {
                Some(Digital3::new(SensorKind::Gyroscope, (lsb_dps / DEG) as f32))
            }
            GyroHardware::Lpr503al(_) => None,
        }
    }

    /// The decoder for this module's magnetometer (µT per count), if fitted.
    pub fn mag_model(&self) -> Option<Digital3> {
        self.mag_lsb_ut
            .map(|lsb| Digital3::new(SensorKind::Magnetometer, lsb as f32))
    }

    /// The analog output's clipping level in °/s (the LPR503AL output swings a little beyond its
    /// rated full scale; assumed 8 % here), or `None` for a digital part.
    pub fn gyro_clip_dps(&self) -> Option<f64> {
        self.lpr_model().map(|m| f64::from(m.full_scale_dps) * 1.08)
    }
}

/// The constant errors one module drew, plus its evolving error state.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleErrors {
    /// Gyro bias on the calibration day, rad/s per axis.
    pub gyr_bias_cal_rad_s: Vector3<f64>,
    /// Day offset of the gyro bias, rad/s per axis (added on the experiment day).
    pub gyr_day_offset_rad_s: Vector3<f64>,
    /// Current random-walk part of the gyro bias, rad/s.
    pub gyr_bias_walk_rad_s: Vector3<f64>,
    /// Gyro scale factors (1 + error) per axis.
    pub gyr_scale: Vector3<f64>,
    /// Accelerometer offset, m/s² per axis.
    pub acc_bias_m_s2: Vector3<f64>,
    /// Accelerometer scale factors per axis.
    pub acc_scale: Vector3<f64>,
    /// Magnetometer hard-iron offset, µT.
    pub mag_offset_ut: Vector3<f64>,
    /// Magnetometer soft-iron matrix `S` (symmetric; the identity without soft iron).
    pub mag_soft_iron: Matrix3<f64>,
    /// Which day is simulated.
    pub day: Day,
    high_pass_state: Option<(Vector3<f64>, Vector3<f64>)>,
}

fn normal3<R: rand::Rng>(rng: &mut R, sd: f64) -> Vector3<f64> {
    Vector3::from_fn(|_, _| {
        let z: f64 = StandardNormal.sample(rng);
        z * sd
    })
}

impl ModuleErrors {
    /// Draws a module's constant errors.
    pub fn draw<R: rand::Rng>(rng: &mut R, spec: &ErrorSpec, day: Day) -> Self {
        let g = crate::kinematics::GRAVITY_M_S2;
        Self {
            gyr_bias_cal_rad_s: normal3(rng, spec.gyr_bias_sd_dps / DEG),
            gyr_day_offset_rad_s: normal3(rng, spec.gyr_day_offset_sd_dps / DEG),
            gyr_bias_walk_rad_s: Vector3::zeros(),
            gyr_scale: normal3(rng, spec.gyr_scale_sd).add_scalar(1.0),
            acc_bias_m_s2: normal3(rng, spec.acc_bias_sd_mg * 1e-3 * g),
            acc_scale: normal3(rng, spec.acc_scale_sd).add_scalar(1.0),
            mag_offset_ut: normal3(rng, spec.mag_offset_sd_ut),
            // Drawn last and only when asked for, so that modules without soft iron draw
            // exactly what they drew before it existed.
            mag_soft_iron: if spec.mag_soft_iron_sd > 0.0 {
                let d = normal3(rng, spec.mag_soft_iron_sd);
                let o = normal3(rng, 0.5 * spec.mag_soft_iron_sd);
                Matrix3::new(
                    1.0 + d[0],
                    o[0],
                    o[1],
                    o[0],
                    1.0 + d[1],
                    o[2],
                    o[1],
                    o[2],
                    1.0 + d[2],
                )
            } else {
                Matrix3::identity()
            },
            day,
            high_pass_state: None,
        }
    }

    /// The gyro bias in effect now, rad/s.
    pub fn gyr_bias_rad_s(&self) -> Vector3<f64> {
        let day = match self.day {
            Day::Calibration => Vector3::zeros(),
            Day::Experiment => self.gyr_day_offset_rad_s,
        };
        self.gyr_bias_cal_rad_s + day + self.gyr_bias_walk_rad_s
    }

    /// Measured gyro rate (before the output stage) for the true rate `w_rad_s`, advancing the
    /// random walk and high-pass state by `dt_s`. `at_rest` enables the spike defect.
    pub fn gyro<R: rand::Rng>(
        &mut self,
        rng: &mut R,
        spec: &ErrorSpec,
        w_rad_s: &Vector3<f64>,
        dt_s: f64,
        at_rest: bool,
    ) -> Vector3<f64> {
        let dt = dt_s.max(0.0);
        self.gyr_bias_walk_rad_s += normal3(rng, spec.gyr_bias_rw_dps_sqrt_s / DEG * dt.sqrt());
        let sigma = spec.gyr_noise_dps_sqrt_hz * spec.gyr_noise_bw_hz.sqrt() / DEG;
        let mut m = self.gyr_scale.component_mul(w_rad_s);
        if let Some(tau) = spec.gyr_high_pass_tau_s {
            // First-order high-pass y_k = a (y_{k−1} + x_k − x_{k−1}) on the rate signal.
            let a = tau / (tau + dt);
            let (prev_x, prev_y) = self.high_pass_state.unwrap_or((m, Vector3::zeros()));
            let y = (prev_y + m - prev_x) * a;
            self.high_pass_state = Some((m, y));
            m = y;
        }
        m += self.gyr_bias_rad_s() + normal3(rng, sigma);
        if at_rest && spec.spike_probability > 0.0 {
            for i in 0..3 {
                if rng.random_bool(spec.spike_probability.min(1.0)) {
                    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    m[i] += sign * spec.spike_dps / DEG;
                }
            }
        }
        m
    }

    /// Measured specific force (before quantisation) for the true value `f_m_s2`; `odr_hz` sets
    /// the noise bandwidth (ODR / 2).
    pub fn accel<R: rand::Rng>(
        &self,
        rng: &mut R,
        spec: &ErrorSpec,
        f_m_s2: &Vector3<f64>,
        odr_hz: f64,
    ) -> Vector3<f64> {
        let g = crate::kinematics::GRAVITY_M_S2;
        let sigma = spec.acc_noise_ug_sqrt_hz * 1e-6 * g * (odr_hz * 0.5).sqrt();
        self.acc_scale.component_mul(f_m_s2) + self.acc_bias_m_s2 + normal3(rng, sigma)
    }

    /// Measured magnetic field for the true field `b_ut` (sensor frame).
    pub fn mag<R: rand::Rng>(
        &self,
        rng: &mut R,
        spec: &ErrorSpec,
        b_ut: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.mag_soft_iron * b_ut + self.mag_offset_ut + normal3(rng, spec.mag_noise_ut)
    }
}

/// Converts an `f64` vector to the `f32` array the core's sensor models take.
pub(crate) fn to_f32(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}
