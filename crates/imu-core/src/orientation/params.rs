//! Immutable configuration of the orientation filter.

/// Degrees → radians.
const DEG: f32 = core::f32::consts::PI / 180.0;

/// Configuration of [`OriFilter`](super::OriFilter). Immutable once the filter is built; every
/// field names its unit. [`OriParams::default`] is tuned on physical grounds (sensor noise,
/// typical bias instability of MEMS gyros, human and robot motion time scales), not on a
/// particular recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OriParams {
    /// Time constant (s) of the low-pass filter applied to the accelerometer in the almost-inertial
    /// frame. Longer = more rejection of external accelerations, slower inclination correction.
    pub tau_acc_s: f32,
    /// Time constant (s) of the heading correction from the magnetometer.
    pub tau_mag_s: f32,
    /// Whether to estimate the gyro bias while the sensor moves (from the inclination correction).
    pub motion_bias_est: bool,
    /// Whether to estimate the gyro bias while the sensor rests.
    pub rest_bias_est: bool,
    /// Whether the magnetometer is used at all (`false` = 6D filter even if a mag is present).
    pub use_mag: bool,
    /// Whether magnetic disturbances are detected and rejected.
    pub mag_dist_rejection: bool,
    /// Standard deviation (rad/s) of the initial bias uncertainty.
    pub bias_sigma_init_rad_s: f32,
    /// Time (s) in which the bias uncertainty grows from the steady motion level back to the
    /// initial one without information (bias instability model).
    pub bias_forgetting_time_s: f32,
    /// Largest bias magnitude (rad/s) per axis that the estimator may reach; larger rates are motion.
    pub bias_clip_rad_s: f32,
    /// Standard deviation (rad/s) of the bias measurement from the inclination correction in motion.
    pub bias_sigma_motion_rad_s: f32,
    /// Relative weight (dimensionless, 0..1) of the bias component along world z in motion, which
    /// the accelerometer cannot observe (it only slowly forgets towards zero).
    pub bias_vertical_forgetting_factor: f32,
    /// Relative uncertainty (dimensionless) of the gyro scale factors and axis alignment. In
    /// motion, such errors make the inclination corrections look like a bias proportional to
    /// the rotation rate, so the motion bias measurement's standard deviation grows to
    /// `sqrt(σ_motion² + (gyr_scale_sigma·|ω|)²)`, with `|ω|²` low-passed over `tau_acc_s`.
    pub gyr_scale_sigma: f32,
    /// Standard deviation (rad/s) of the bias measurement at rest.
    pub bias_sigma_rest_rad_s: f32,
    /// Rest detection: largest deviation (rad/s) of the gyro from its low-pass.
    pub rest_th_gyr_rad_s: f32,
    /// Rest detection: largest deviation (m/s²) of the accelerometer from its low-pass.
    pub rest_th_acc_m_s2: f32,
    /// Rest detection: time constant (s) of the low-pass filters used for the deviations.
    pub rest_filter_tau_s: f32,
    /// Rest detection: the conditions must hold this long (s) before rest is declared.
    pub rest_min_s: f32,
    /// Once an input sample has carried [`SampleFlags::AT_REST`](crate::SampleFlags::AT_REST)
    /// (a rest detector upstream: until then, and for inputs that never carry it, the filter's
    /// own test decides alone), rest is that flag —
    /// for a filter behind [`crate::pipeline`], whose [`RestDetector`](crate::rest::RestDetector)
    /// also bounds the turn of gravity's direction over the still period and the distance of
    /// the mean rate from a bias measured in this run — with this sample's own test (reading
    /// near its low-pass, low-pass within `bias_clip_rad_s`) as a veto, and without counting
    /// `rest_min_s` again (the pipeline's detector has its own minimum). The rate's low-pass
    /// starts again when the input's rest begins (the pipeline starts removing its bias
    /// estimate then, a step in this filter's input) and the rest bias update waits one
    /// `rest_filter_tau_s` for it.
    ///
    /// Why: the filter's own test takes the slow first second of a motion for rest, and its
    /// rest bias update trusts the low-passed rate to `bias_sigma_rest_rad_s`: one such block,
    /// at rates of 1 °/s, moved the bias by 0.3 °/s for the rest of the run (`imu-cli eval
    /// --scenario imu9-random --seed 6`: 2.25° RMSE with the filter's test alone, 0.72° with
    /// the pipeline's flag). And counting its own 1.5 s after the pipeline's, the filter never
    /// rested in a 3 s start rest whose bias the pipeline removes only once it declares rest:
    /// a replay of `imu9-tumble` seed 4 learnt its 1 °/s residual bias in motion over a minute
    /// (orientation RMSE 2.9°, 0.86° now). Off by default (the filter alone is VQF's design);
    /// [`TrackerConfig::default`](crate::tracker::TrackerConfig) turns it on, since the
    /// tracker's samples are normally the pipeline's.
    pub rest_follows_input_flag: bool,
    /// Flag an external acceleration when the specific force rotated into the world frame differs
    /// from gravity by more than this (m/s²). Informational: the low-pass in the almost-inertial
    /// frame is what rejects external accelerations.
    pub acc_dist_th_m_s2: f32,
    /// Magnetometer: time constant (s) of the low-pass on the field norm and dip for detection.
    pub mag_current_tau_s: f32,
    /// Magnetometer: time constant (s) with which the reference norm and dip adapt.
    pub mag_ref_tau_s: f32,
    /// Magnetometer: largest relative deviation (dimensionless) of the field norm from the reference.
    pub mag_norm_th: f32,
    /// Magnetometer: largest deviation (rad) of the dip angle from the reference.
    pub mag_dip_th_rad: f32,
    /// Magnetometer: a new, consistent field is accepted as reference after this long (s) of motion.
    pub mag_new_time_s: f32,
    /// Magnetometer: the very first reference is accepted after this long (s).
    pub mag_new_first_time_s: f32,
    /// Magnetometer: a new field only counts while the rotation rate exceeds this (rad/s).
    pub mag_new_min_gyr_rad_s: f32,
    /// Magnetometer: the field must match the reference this long (s) to end a disturbance.
    pub mag_min_undisturbed_s: f32,
    /// Magnetometer: longest time (s) the heading correction is switched off in a disturbance;
    /// after that it continues at a reduced gain.
    pub mag_max_rejection_s: f32,
    /// Magnetometer: gain reduction factor (dimensionless, ≥ 1) after the longest rejection time.
    pub mag_rejection_factor: f32,
    /// A sample time step above this (s) is a gap: flagged, integrated over at most this long, and
    /// followed by a fast re-initialisation of the inclination.
    pub max_dt_s: f32,
    /// Gyro readings with an axis at or above this magnitude (rad/s) are treated as saturated
    /// (`INFINITY` = only the `GYR_SATURATED` input flag counts).
    pub gyr_range_rad_s: f32,
    /// Accelerometer readings with an axis at or above this magnitude (m/s²) are treated as
    /// saturated (`INFINITY` = only the `ACC_SATURATED` input flag counts).
    pub acc_range_m_s2: f32,
    /// After a gyro saturation or gap the inclination reference is rebuilt from fresh samples; for
    /// this long (s) the bias estimation pauses.
    pub recovery_s: f32,
    /// Step (s) of the inclination correction and the bias estimation. The gyro is integrated
    /// and the outputs are produced at every sample; the accelerometer, rotated at every sample
    /// (into the 6D world frame, which within a block is the almost-inertial frame turned by
    /// the block's fixed inclination correction), is averaged over blocks of at least this length
    /// (a box-car anti-alias in front of the `tau_acc_s` low-pass, whose cutoff is about
    /// 0.075 Hz at the default 3 s), and the correction and the bias Kalman update run once per
    /// block. At 1 kHz the default 5 ms makes blocks of 5 samples and costs a fifth of the
    /// per-sample correction; at or below 200 Hz every sample is its own block. `0` corrects at
    /// every sample (the plain VQF schedule).
    pub correction_period_s: f32,
    /// Which gyro axes the sensor has, `[x, y, z]` (default all three). An absent axis — the z
    /// of the thesis module's 2-axis LPR503AL — is not a dropout: its reading is ignored and
    /// never flagged, it contributes no rotation and its bias is held at zero. Rest detection
    /// and the rest bias estimate use the present axes. The bias estimate in motion needs all
    /// three (an unmeasured rotation tilts the estimate too, so the inclination corrections are
    /// then no bias measurement) and is off otherwise.
    pub gyr_axes_present: [bool; 3],
}

impl Default for OriParams {
    fn default() -> Self {
        Self {
            tau_acc_s: 3.0,
            tau_mag_s: 9.0,
            motion_bias_est: true,
            rest_bias_est: true,
            use_mag: true,
            mag_dist_rejection: true,
            bias_sigma_init_rad_s: 0.5 * DEG,
            bias_forgetting_time_s: 100.0,
            bias_clip_rad_s: 2.0 * DEG,
            bias_sigma_motion_rad_s: 0.1 * DEG,
            bias_vertical_forgetting_factor: 1e-4,
            gyr_scale_sigma: 0.002,
            bias_sigma_rest_rad_s: 0.03 * DEG,
            rest_th_gyr_rad_s: 2.0 * DEG,
            rest_th_acc_m_s2: 0.5,
            rest_filter_tau_s: 0.5,
            rest_min_s: 1.5,
            rest_follows_input_flag: false,
            acc_dist_th_m_s2: 1.5,
            mag_current_tau_s: 0.05,
            mag_ref_tau_s: 20.0,
            mag_norm_th: 0.1,
            mag_dip_th_rad: 10.0 * DEG,
            mag_new_time_s: 20.0,
            mag_new_first_time_s: 5.0,
            mag_new_min_gyr_rad_s: 20.0 * DEG,
            mag_min_undisturbed_s: 0.5,
            mag_max_rejection_s: 60.0,
            mag_rejection_factor: 2.0,
            max_dt_s: 0.1,
            gyr_range_rad_s: f32::INFINITY,
            acc_range_m_s2: f32::INFINITY,
            recovery_s: 1.0,
            correction_period_s: 0.005,
            gyr_axes_present: [true; 3],
        }
    }
}

impl OriParams {
    /// The default parameters without the magnetometer (a 6D, heading-drifting filter).
    pub fn six_d() -> Self {
        Self {
            use_mag: false,
            ..Self::default()
        }
    }
}
