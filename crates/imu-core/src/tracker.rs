//! [`Tracker`]: the sans-io system object every front end (CLI record/replay/eval, GUI,
//! firmware) uses to turn clean per-sensor samples into sensor orientations, joint angles and
//! segment poses. It is the one place where the estimation methods are composed; a new method
//! plugs in here, selected by configuration.
//!
//! # Use
//! ```
//! use imu_core::chain::{ChainBuilder, JointDef, JointKind, SegmentDef};
//! use imu_core::tracker::{JointAngles, Tracker, TrackerConfig};
//! use imu_core::ImuSample;
//!
//! let mut b = ChainBuilder::new();
//! b.add_segment(&SegmentDef::new("upper_arm", "s0").length_m(0.3))?;
//! b.add_segment(&SegmentDef::new("forearm", "s1").length_m(0.25))?;
//! b.add_joint(&JointDef::new("elbow", "upper_arm", "forearm",
//!     JointKind::Hinge { axis: Some([1.0, 0.0, 0.0]) }))?;
//! let chain = b.build()?;
//! // The thesis's differential method (TrackerConfig::default() runs the "best" methods).
//! let mut tracker = Tracker::new(&chain, &TrackerConfig::thesis())?;
//!
//! // The forearm turns at 0.5 rad/s about x for one second; the upper arm is still.
//! for k in 0..=1000u64 {
//!     let mut s = ImuSample::empty(k * 1000);
//!     s.acc_m_s2 = [0.0, 0.0, 9.81];
//!     s.gyr_rad_s = [0.0; 3];
//!     tracker.update(0, &s)?;
//!     s.gyr_rad_s = [0.5, 0.0, 0.0];
//!     tracker.update(1, &s)?;
//! }
//! let JointAngles::Hinge { angle_rad } = tracker.joint_angles(0).unwrap() else { panic!() };
//! assert!((angle_rad - 0.5).abs() < 1e-3);
//! let q = tracker.sensor_quat(1).unwrap(); // sensor → world, [w, x, y, z]
//! assert!((q[0] - 0.25f32.cos()).abs() < 1e-3);
//! # Ok::<(), Box<dyn core::error::Error>>(())
//! ```
//!
//! # Model
//! - Sensor index = segment index of the [`ChainSpec`] (each segment is carried by one sensor;
//!   look it up by column prefix with [`ChainSpec::sensor_index`]).
//! - [`Tracker::update`] takes one sensor's clean sample (SI, bias removed, as H2's
//!   `ModulePipeline` produces). Sensors are asynchronous: each sample advances that sensor's
//!   state and the joints that touch it; a joint uses the *latest* state of the other sensor (the
//!   differential method steps on the child's samples, with the child's sample times and the
//!   parent's rate at that time: linear between the parent's last two samples, extrapolated by
//!   at most one parent period; with synchronous sensors it is simply the parent's sample). The step `dt` comes from the sample times (`t_us`) and may vary. A
//!   step longer than [`TrackerConfig::max_gap_s`] is not integrated (the state is held and the
//!   sample flagged [`SampleFlags::GAP_BEFORE`]).
//! - Every sensor keeps its own gyro-integrated orientation (segment → world) from its start
//!   pose, and — where a method or the root needs it — an orientation filter
//!   ([`crate::orientation::OriFilter`], gravity-corrected inclination, magnetometer heading when
//!   enabled and present).
//! - A root segment (no parent joint) takes its world orientation from
//!   [`TrackerConfig::root_source`]. Every other segment's world orientation is its parent's
//!   composed with the joint rotation, `R_0n = R_0,n−1·R_n−1,n`.
//! - Gyro axes that are NaN (2-axis gyros) count as 0 rad/s; the sample is flagged
//!   [`SampleFlags::INVALID_VALUE`] only when an axis is non-finite for another reason
//!   (±inf), and joints that needed a missing axis carry [`JointFlags::MISSING_GYRO_AXIS`].
//!
//! # Methods per joint ([`JointMethod`], chain entry or [`TrackerConfig::default_method`])
//! - `thesis` → [`ActiveMethod::ThesisPlanar`] for a hinge with an axis (planar rate difference
//!   about the axis, integrated) or [`ActiveMethod::ThesisSpatial`] for a spherical joint or a
//!   hinge whose axis is unknown (relative rotation integrated on SO(3)); see
//!   [`crate::differential`].
//! - `orientation` → [`ActiveMethod::Orientation`]: the relative rotation of the two sensors'
//!   filter orientations (`R_pc = R_pᵀ·Rz(δ)·R_c`, with the relative heading δ fixed at the start
//!   so the start relation holds; with magnetometers on both sensors δ stays ≈ 0 by itself).
//! - `constrained` → [`ActiveMethod::Constrained`] for a hinge with an axis: the hinge
//!   constraint corrects the relative heading of the two 6D filters continuously
//!   ([`crate::joint::JointEstimator`]); a spherical joint has no constraint and runs
//!   `orientation`; a hinge without axis is an error ([`ChainError::MethodUnavailable`]).
//! - `fused` → [`ActiveMethod::Fused`] for a hinge with an axis: the planar differential angle
//!   (rates minus the two filters' gyro-bias estimates — precise, low-noise, insensitive to
//!   accelerations) corrected slowly toward the drift-free `constrained` angle by a critically
//!   damped second-order complementary filter, `θ̇ = ω_diff − b̂ + (2/τ)·e`, `b̂̇ = −e/τ²`,
//!   `e = wrap(θ_constrained − θ)` into (−π, π] (the reported angle stays continuous over turns;
//!   `b̂` learns a residual hinge-rate bias), τ = [`TrackerConfig::fusion_tau_s`]. The correction
//!   runs only while the constrained estimator's relative-heading σ is below
//!   [`TrackerConfig::fusion_max_sigma_rad`] — converged, axis not near vertical
//!   ([`JointFlags::FUSION_CORRECTED`] tells); otherwise the bias-compensated differential angle
//!   runs on. **2-axis gyros** (a sensor of the joint has ever reported a missing axis, like the
//!   thesis's LPR503AL): the 6D filters cannot run properly, so the joint is exactly the pure
//!   differential method (`tests/kin_fused.rs` checks bit equality).
//! - `fused` for a spherical joint, or a hinge until its axis is known →
//!   [`ActiveMethod::FusedSpatial`]: the differential relative rotation on SO(3), corrected
//!   slowly toward what gravity observes of it. With `u_p`, `u_c` world up in the two segment
//!   frames from the 6D filters, the error `e = (R_pc·u_c) × u_p` (parent frame) turns
//!   `R_pc ← Exp((2/τ)·e·dt)·R_pc`, and each sensor's gyro bias, constant in its own frame,
//!   integrates its share and leaves its rate: `b̂_c ← b̂_c − R_pcᵀ·e·dt/τ²`,
//!   `b̂_p ← b̂_p + e·dt/τ²` (each axis within ±0.05 rad/s). Rotation about the vertical is
//!   unobservable from gravity: it still drifts, more slowly. The filters' own bias estimates
//!   are not used: a slowly turning parent (a swaying torso) passes their rest test, and on the
//!   simulated human arm they learnt 0.5 °/s about the torso's vertical, which took the
//!   shoulder's yaw from 1.0° to 6.9° RMSE. Measured (τ = 10 s): long run, `tests/kin_fused.rs`
//!   with a spherical joint (biases ≈ 0.5 °/s unknown, 4 min, seeds 1 / 2): over the last
//!   minute the inclination error (how `R_pc` carries the child's up onto the parent's) is
//!   1.70° / 1.32° against the differential method's 58.1° / 79.4°, the whole rotation 71.8° /
//!   123.4° against 146.0° / 159.4°; `imu-cli eval --scenario human-arm`, best, seeds 1 / 2 / 3:
//!   all quantities 1.103 / 1.043 / 1.424 → 0.976 / 0.640 / 1.349° RMSE (shoulder pitch
//!   1.24 → 0.50° with seed 1, shoulder yaw 1.00 → 1.06°). 2-axis gyros: exactly
//!   `ThesisSpatial` (checked bit for bit).
//!   [`TrackerConfig::fusion_mag_heading`] (off by default; `imu-cli --mag-heading`) adds the
//!   rotation about the vertical from the two sensors' magnetic fields, which one homogeneous
//!   field makes equal: ψ, the angle about the parent's up from `R_pc·m_c` to `m_p`, joins `e`
//!   as `ψ·u_p` while both filters call their fields undisturbed and the two fields agree
//!   (norms within 10 %, dips within 5°). At the first step where both have a field it
//!   replaces the gravity start's assumed relative yaw (`R_pc` and the zero pose turn by ψ
//!   together). Measured: the long run with magnetometers, last minute 1.26° / 1.97° against
//!   45.2° / 101.2° without; but on the simulated human arm, whose modules carry uncalibrated
//!   hard-iron offsets (2 µT per axis), 0.976 / 0.640 / 1.349° → 0.995 / 0.720 / 1.487°
//!   (`cargo run --release -p imu-sim --example tracker_study SEED`, "gravity start" vs "mag
//!   heading"): an uncalibrated field's heading is worse than the assumed yaw on a short run.
//!   Hence off unless the magnetometers are calibrated and the field is clean.
//! - `best` (the default) → `fused` for hinges with an axis and for spherical joints
//!   (`FusedSpatial`); roots from their filters (3-axis gyros), gravity start. For the thesis
//!   hardware (2-axis gyros) this is the differential method, which won H5's simulator study
//!   (short runs, bias calibrated at the start: FANUC exp. 1–5, seed 1, RMSE 0.033 / 0.071 /
//!   0.134 / 0.058 / 0.122° with `imu-sim --example tracker_study`, unchanged by the fusion; the filter-based methods alone suffer from the limbs' accelerations and lack
//!   the z axis). With 3-axis gyros the differential method drifts without bound on long
//!   recordings (H3: the 54 s Movella knee log's angle wandered −89°…84°), which the fusion
//!   removes while keeping its short-term precision. Measured (τ = 10 s):
//!   - long run, `tests/kin_fused.rs`: 2-segment hinge chain, 4 min of rich motion with lever-arm
//!     and base accelerations, 3-axis gyro biases ≈ 0.5 °/s per axis drifting by a random walk,
//!     unknown to the tracker; RMSE over the last minute, seeds 1 / 2: fused 0.67° / 0.46°,
//!     differential 121° / 111°, constrained 0.69° / 0.45°; first 20 s: fused 0.57° / 0.33°,
//!     differential 10.1° / 6.2°.
//!   - simulator, 3-axis scenarios, seeds 1 / 2 / 3, RMSE ° (`imu_sim::eval::evaluate_configured`,
//!     same pipeline, only the joint method changed): chain5 (4 hinges) differential
//!     0.97 / 0.66 / 0.62 → fused 0.89 / 0.71 / 0.55; human-arm (spherical shoulder unchanged,
//!     elbow and wrist hinges) 3.37 / 3.73 / 2.36 → 2.96 / 3.74 / 1.81. FANUC exp. 1 / 2 / 4 / 5
//!     with 3-axis digital gyros (the short, bias-calibrated runs where the differential method
//!     has nothing to lose), seeds 1–3, differential → fused: 0.046 / 0.108 / 0.076 →
//!     0.035 / 0.108 / 0.125; 0.147 / 0.241 / 0.203 → 0.241 / 0.183 / 0.135;
//!     0.736 / 0.316 / 0.295 → 0.741 / 0.353 / 0.296; 0.138 / 0.400 / 0.106 →
//!     0.190 / 0.353 / 0.150 — a wash within ±0.1°. (Before the gravity start took the parent's
//!     own levelled orientation, a z-down root whose filter had not converged gave 5–46° here
//!     for every method on seeds 2–3.)
//!   - `imu-cli eval --scenario all` (seed 1, best RMSE/max °) after the switch: FANUC exp. 1–5
//!     0.033/0.11, 0.071/0.14, 0.134/0.31, 0.058/0.12, 0.122/0.23 (unchanged: 2-axis gyros),
//!     chain5 0.887/2.97 (was 0.919/2.20), human-arm 1.93/4.19.
//!   - real Movella DOT knee logs (no ground truth, axes from [`crate::calib::hinge`] with its
//!     inclination term, `tests/kin_fused_real.rs`): knee1 fused −21.6…103.1° (constrained
//!     −23.6…95.4°, differential −14.8…163.1°), RMS distance from the constrained angle 4.7° vs
//!     the differential's 36.1° (last 10 s: 7.2° vs 69.1°); knee2 fused −25.5…112.8°
//!     (constrained −15.2…106.1°, differential −5.0…130.2°), 7.7° vs 28.5° (8.8° vs 28.0°).
//!     With the gyro-only axes (before the inclination term) they were 12.4° and 9.2°. Against an
//!     outside filter (`scripts/knee_axis_check.py`, VQF on both sensors, on the CLI's replays):
//!     knee1's fused angle is 6.1° RMS from the twist of VQF-9D's relative rotation and 4.6°
//!     from VQF-6D's (gyro-only axes: 12.7° and 13.9°); knee2's 8.0° from VQF-6D's (9.8°; its
//!     magnetometers disagree, VQF-6D vs 9D 24°). Our own 6D filters agree with VQF-6D's twist
//!     to 0.5° / 0.9°. (Until the gyro spike gate kept the rotation of motion onsets, which at
//!     60 Hz it took for spikes, those were 5.3 / 3.7 / 7.7° and 1.1°; with the gyro median off,
//!     VQF's own input, 6.3 / 4.9 / 8.3° and 0.4 / 1.0°.)
//!   - τ: the simulated robot chains prefer 20–40 s by a few hundredths of a degree. On the
//!     human knee (a soft, imperfect hinge on which the differential rate drifts fast) the RMS
//!     distance from the constrained angle for τ = 2 / 5 / 10 / 20 / 40 s is 1.6 / 2.8 / 4.7 /
//!     7.9 / 12.0° (knee1) and 2.6 / 4.8 / 7.7 / 10.5 / 13.0° (knee2) with the axes of the
//!     inclination-aware fit (`cargo test -p imu-core --test kin_fused_real -- --ignored
//!     --nocapture`; with the gyro-only axes knee1 gave 6.2 / 10.4 / 12.4 / 14.9 / 20.2°). That
//!     distance shrinks with τ by construction (τ → 0 is the constrained angle), so it does not
//!     pick τ without ground truth; 10 s is the default. Gating the correction off while a
//!     filter reports an accelerometer disturbance was tried and rejected (it starved the
//!     correction on the knee).
//!
//!   Cost: `fused` runs the orientation filter on both sensors of every hinge plus the joint
//!   estimator (about 1 900 instructions per 6D filter update on a Cortex-M4F).
//!   Select `thesis` per joint to reproduce the thesis.
//!
//! A hinge angle is the twist of `R_zeroᵀ·R_pc` about the axis (child frame), whatever the
//! method; `NAN` while the axis is unknown ([`JointFlags::AXIS_UNKNOWN`]; set one with
//! [`Tracker::set_hinge_axis`], e.g. from [`crate::calib::hinge`]).
//!
//! # Start pose
//! At the start every joint is in its zero pose: the relative rotation at that moment defines
//! hinge angle 0 (the thesis starts from a known pose). [`StartPose::Identity`]: every joint
//! starts at the identity (segments aligned) and each sensor starts at its composed pose (roots
//! at the identity). [`StartPose::Gravity`]: each sensor is levelled from its first accepted
//! accelerometer reading ([`crate::gravity::tilt_from_gravity`]: roll, pitch; yaw 0) and the
//! start relations follow as `R_pc(0) = R_p(0)ᵀ·R_c(0)` (SEED §5) — their relative yaw is
//! assumed, flagged [`JointFlags::YAW_ASSUMED`]. The start pose is still the zero pose of every
//! joint: a spherical joint's angles are those of `R_pc(0)ᵀ·R_pc`, its rotation since the start
//! (the levelled relation also holds the modules' unknown mounting tilts, which would otherwise
//! offset the angles for good: 2° modules on the simulated human arm put 1.7° RMS into the
//! shoulder's pitch and roll). `R_pc` itself, the segment orientations and the poses keep the
//! levelled relation; declared start relations are reported as declared. A hinge with calibrated axes on both sides
//! ([`Tracker::set_hinge_axes`]) needs no such assumption: its zero pose maps the child axis onto
//! the parent axis and the child's gravity direction as well as possible onto the parent's
//! (unless the axis is near vertical), so the constrained estimate and the differential angle
//! share one zero ([`Tracker::set_hinge_axes_fitted`]: the same for a hinge that keeps a known
//! child axis while its parent side was fitted with another). [`Tracker::set_start_angles`] declares the angles of the start pose, for a
//! chain that does not start in its zero pose (the rotations stay; only the angles' origin
//! moves). [`Tracker::set_sensor_orientation`] and
//! [`Tracker::set_joint_angles`] declare a start pose instead.
//!
//! # Calibration and rigid bodies
//! - [`Tracker::set_gyro_correction`]: a per-sensor 3×3 matrix applied to the gyro before
//!   everything else (the thesis's single-axis `k·M`, a scale, or a general fit from
//!   [`crate::calib`]); a fitted sensor → segment rotation belongs in the chain's `mount`.
//! - [`Tracker::set_hinge_axis`]: a hinge axis estimated by [`crate::calib::hinge`].
//! - [`Tracker::set_rigid_group`]: sensors on one rigid body (e.g. two 2-axis modules on one
//!   wrist) have their gyro axes fused by least squares into one body rate.
//!
//! # Cost
//! [`Tracker::update`] is O(1) in the chain size: it advances the sensor's own state and the
//! joints that touch it. World orientations are composed when queried (O(depth) per segment,
//! O(n) for [`Tracker::segment_poses`]). No heap; the state is a fixed-size struct (about
//! 50 KB with the 32 per-sensor filters, 49 944 B on the Cortex-M4F in BENCHMARKS.md — keep it
//! in a `static` on a microcontroller).
//!
//! # Outputs
//! [`Tracker::sensor_quat`] (sensor → world, `[w, x, y, z]`), [`Tracker::segment_quat`],
//! [`Tracker::joint_rotation`] (child → parent segment frame), [`Tracker::joint_angles`] (hinge:
//! rad; spherical: Z-Y-X roll, pitch, yaw in rad — singular at pitch ±90°, flagged
//! [`JointFlags::EULER_SINGULAR`]; the rotation itself stays exact), [`Tracker::segment_poses`]
//! and [`Tracker::end_point_m`] (forward kinematics, [`crate::fk`]), [`Tracker::joint_flags`],
//! [`Tracker::sensor_flags`], [`Tracker::joint_method`].

use core::fmt;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::chain::{ChainError, ChainSpec, JointMethod, Kind, MAX_LINKS};
use crate::differential::{
    Integration, PlanarJoint, SpatialJoint, axis_angle, euler_zyx, exp_map, from_euler_zyx,
    twist_angle,
};
use crate::fk::{self, FkError, Pose};
use crate::gravity::{GravityGate, tilt_from_gravity};
use crate::joint::{self, JointEstimator, JointParams};
use crate::orientation::{MagReference, OriFilter, OriOutput, OriParams};
use crate::types::{ImuSample, STANDARD_GRAVITY_M_S2, SampleFlags, positive_finite};

/// How the tracker sets each sensor's orientation before integrating.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum StartPose {
    /// Every joint starts at the identity (segments aligned), roots at the world identity,
    /// unless declared with [`Tracker::set_sensor_orientation`] / [`Tracker::set_joint_angles`].
    #[default]
    Identity,
    /// Each sensor's roll and pitch come from its first sample whose specific force has a norm
    /// within `gate` (relative) of standard gravity; yaw is 0 (unobservable). Samples before that
    /// one are not integrated.
    Gravity {
        /// Accepted relative deviation of `|f|` from g (dimensionless, e.g. 0.05).
        gate: f32,
    },
}

/// Bits of the axes absent from `present` (bit i = axis i).
fn absent_bits(present: [bool; 3]) -> u8 {
    (0..3)
        .filter(|&k| !present[k])
        .fold(0, |bits, k| bits | (1 << k))
}

/// Where a root segment's world orientation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RootSource {
    /// [`RootSource::Gyro`] when the default method is `thesis`, when the root's gyro has lost
    /// an axis it has (a dropout: the filter then integrates less than the gyro gives), or when
    /// its part lacks an axis ([`Tracker::set_gyro_axes`]) and the root carries joints or a
    /// rigid group; else [`RootSource::Filter`]. A lone sensor with a 2-axis gyro thus reports
    /// its filter's orientation, which ignores the absent axis as the integration does and
    /// corrects the inclination from gravity besides. A chain's root keeps its integration:
    /// without the bias estimate in motion (which needs three axes) the filter's
    /// gravity-corrected inclination was the worse reference for the joints upstream of the
    /// first sensor on the simulated FANUC runs (`imu-cli eval`, e.g. exp. 4 joint 3 RMSE
    /// 0.07° → 1.04°).
    #[default]
    Auto,
    /// The thesis: gyro integration from the start pose (the base frame is fixed).
    Gyro,
    /// The sensor's orientation filter (gravity-corrected inclination; magnetometer heading when
    /// enabled in [`TrackerConfig::filter`] and present).
    Filter,
}

/// Immutable tracker configuration. Every field names its unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Method for joints whose chain entry has none.
    pub default_method: JointMethod,
    /// Integration rule of the differential method and of the gyro integration.
    pub integration: Integration,
    /// Start pose.
    pub start: StartPose,
    /// Source of root segments' world orientation.
    pub root_source: RootSource,
    /// Parameters of every sensor's orientation filter (used where a method or root needs it).
    /// The default is [`OriParams::default`] with
    /// [`rest_follows_input_flag`](OriParams::rest_follows_input_flag) on: once the samples
    /// carry [`SampleFlags::AT_REST`] (from [`crate::pipeline`]'s rest detector), a filter rests
    /// with that detector; samples that never carry it leave the filters their own rest test.
    pub filter: OriParams,
    /// A sample step longer than this (s) is a gap: not integrated, flagged.
    pub max_gap_s: f32,
    /// A spherical joint within this angle (rad) of pitch ±90° is flagged Euler-singular.
    pub euler_singular_margin_rad: f32,
    /// Gravity start: a sensor whose readings fail the gate for this long (s) after its first
    /// sample starts anyway — from its filter's inclination if it runs one, else from the
    /// latest reading — flagged [`JointFlags::START_NOT_AT_REST`].
    pub start_timeout_s: f32,
    /// [`ActiveMethod::Fused`]: time constant (s) of the complementary correction of the
    /// differential angle toward the constrained estimate (critically damped second order: the
    /// angle error decays as `(1 + t/τ)·e^(−t/τ)`, a constant residual rate bias is learned with
    /// the same time constant). Default 10 s (measured, see the module docs).
    pub fusion_tau_s: f32,
    /// [`ActiveMethod::Fused`]: the correction runs only while the constrained estimator's
    /// heading-offset standard deviation is below this (rad): converged, axis not near vertical.
    /// Default 2°.
    pub fusion_max_sigma_rad: f32,
    /// [`ActiveMethod::FusedSpatial`] with magnetometers on both sensors: also correct the
    /// rotation about the vertical, which gravity cannot see, from the two magnetic fields (one
    /// homogeneous field seen from both segments), and take the start's relative yaw from them
    /// instead of assuming it. Needs calibrated magnetometers (hard iron) in an undisturbed
    /// field; off by default (measured in the module docs).
    pub fusion_mag_heading: bool,
    /// Gravity start: a sensor whose first sample flagged [`SampleFlags::AT_REST`] (by the
    /// pipeline's rest detector, after `min_duration_s` of stillness) comes within this long
    /// (s) of its first sample has lain still since it started; it is started again from
    /// gravity at that sample, and every joint to a sensor that has not moved since its own
    /// start takes its start relation again. What the gyro integrated before the rest was
    /// recognised — mostly the bias, not yet learned — is dropped instead of carried into
    /// every later orientation and angle. Once only: a rest's later samples are integrated
    /// (a slow start of a motion can look like rest for a while). Should exceed the rest
    /// detector's `min_duration_s` (1.5 s by default); `0` turns it off. Default 2 s.
    pub settle_window_s: f32,
}

impl Default for TrackerConfig {
    /// The "best" methods: `best` per joint, filters at the roots (3-axis gyros), Heun
    /// integration, gravity start (gate 5 %).
    fn default() -> Self {
        Self {
            default_method: JointMethod::Best,
            integration: Integration::Heun,
            start: StartPose::Gravity { gate: 0.05 },
            root_source: RootSource::Auto,
            filter: OriParams {
                rest_follows_input_flag: true,
                ..OriParams::default()
            },
            max_gap_s: 0.25,
            euler_singular_margin_rad: 1.0_f32.to_radians(),
            start_timeout_s: 1.0,
            fusion_tau_s: 10.0,
            fusion_max_sigma_rad: 2.0_f32.to_radians(),
            fusion_mag_heading: false,
            settle_window_s: 2.0,
        }
    }
}

impl TrackerConfig {
    /// The thesis as published: differential method, gyro-integrated roots, rectangular rule,
    /// start in the declared (identity) pose.
    pub fn thesis() -> Self {
        Self {
            default_method: JointMethod::Thesis,
            integration: Integration::Thesis,
            start: StartPose::Identity,
            root_source: RootSource::Gyro,
            ..Self::default()
        }
    }

    /// Same as [`Default`]: the best methods this build has.
    pub fn best() -> Self {
        Self::default()
    }

    fn roots_from_filter(&self) -> bool {
        match self.root_source {
            RootSource::Gyro => false,
            RootSource::Filter => true,
            RootSource::Auto => self.default_method != JointMethod::Thesis,
        }
    }
}

/// Per-joint status bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct JointFlags(pub u16);

impl JointFlags {
    /// The parent or child sensor has not started yet: the joint holds its start value.
    pub const NOT_READY: u16 = 1 << 0;
    /// Hinge whose axis is unknown (to be estimated): no angle is reported.
    pub const AXIS_UNKNOWN: u16 = 1 << 1;
    /// Spherical joint near pitch ±90°: roll and yaw are not separately defined.
    pub const EULER_SINGULAR: u16 = 1 << 2;
    /// The relative yaw at the start was assumed (gravity start), not measured.
    pub const YAW_ASSUMED: u16 = 1 << 3;
    /// The last step of the child sensor spanned a gap and was not integrated.
    pub const GAP: u16 = 1 << 4;
    /// A gyro axis the method needs was missing (NaN) and counted as 0 rad/s.
    pub const MISSING_GYRO_AXIS: u16 = 1 << 5;
    /// The hinge constraint corrected the relative heading on the latest update.
    pub const CONSTRAINT_USED: u16 = 1 << 6;
    /// Gravity start: a sensor of this joint never passed the rest gate within
    /// [`TrackerConfig::start_timeout_s`] and started from a moving reading.
    pub const START_NOT_AT_REST: u16 = 1 << 7;
    /// [`ActiveMethod::Fused`]: the latest step corrected the differential angle toward the
    /// constrained estimate (clear: gated off, or a 2-axis gyro — pure differential method).
    /// [`ActiveMethod::FusedSpatial`]: the latest step corrected the relative rotation toward
    /// the two filters' inclinations (clear: a filter has no output yet, or a 2-axis gyro).
    pub const FUSION_CORRECTED: u16 = 1 << 8;

    /// Whether every bit of `mask` is set.
    pub const fn contains(self, mask: u16) -> bool {
        self.0 & mask == mask
    }

    fn set(&mut self, mask: u16, on: bool) {
        if on {
            self.0 |= mask;
        } else {
            self.0 &= !mask;
        }
    }
}

/// A joint's angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointAngles {
    /// Hinge angle in rad about the hinge axis (child frame), 0 at the start pose (or the
    /// declared start angle, [`Tracker::set_start_angles`]). `NAN` while the axis is unknown.
    Hinge {
        /// Angle, rad.
        angle_rad: f32,
    },
    /// Z-Y-X angles of the joint rotation `R_pc = Rz(yaw)·Ry(pitch)·Rx(roll)`, rad, from the
    /// start pose: after a gravity start the rotation since then, `R_pc(0)ᵀ·R_pc` (all 0 at
    /// the start pose); with the identity start or a declared start relation, `R_pc` itself.
    Spherical {
        /// Rotation about x, rad.
        roll_rad: f32,
        /// Rotation about y, rad.
        pitch_rad: f32,
        /// Rotation about z, rad.
        yaw_rad: f32,
    },
}

/// What an output row carries of one sensor at the row's time ([`Tracker::sensor_row_at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorRow {
    /// Orientation sensor → world, `[w, x, y, z]` ([`Tracker::sensor_quat_at`]); NaN until the
    /// sensor has started.
    pub quat: [f32; 4],
    /// Heading-free (6D) filter orientation sensor → world, `[w, x, y, z]`
    /// ([`Tracker::sensor_quat_6d_at`]); NaN until the sensor has started, or without a filter.
    pub quat_6d: [f32; 4],
    /// The flags of the sensor's latest sample ([`Tracker::sensor_flags`]).
    pub flags: SampleFlags,
}

/// The method a joint actually runs (after resolving `best` and the joint kind).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ActiveMethod {
    /// Differential method, planar (hinge with a known axis).
    ThesisPlanar,
    /// Differential method on SO(3).
    ThesisSpatial,
    /// Relative orientation of the two sensors' filters.
    Orientation,
    /// Hinge-constrained relative orientation of the two sensors' 6D filters.
    Constrained,
    /// Hinge: the planar differential angle corrected slowly toward the constrained estimate
    /// (complementary filter, [`TrackerConfig::fusion_tau_s`]); the pure differential method
    /// while a sensor of the joint has a 2-axis gyro.
    Fused,
    /// Spherical joint (or hinge until its axis is known): the differential method on SO(3),
    /// corrected slowly toward the inclinations of the two 6D filters, with the gyro biases that
    /// correction learns leaving the rates (complementary filter,
    /// [`TrackerConfig::fusion_tau_s`]; optionally the magnetometers' heading too,
    /// [`TrackerConfig::fusion_mag_heading`]); exactly [`ActiveMethod::ThesisSpatial`] while a
    /// sensor of the joint has a 2-axis gyro.
    FusedSpatial,
}

impl ActiveMethod {
    /// A short name for logs and CSV metadata.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::ThesisPlanar => "thesis-planar",
            Self::ThesisSpatial => "thesis-spatial",
            Self::Orientation => "orientation",
            Self::Constrained => "constrained",
            Self::Fused => "fused",
            Self::FusedSpatial => "fused-spatial",
        }
    }

    /// Runs a joint estimator on the two filters' outputs.
    const fn uses_filters(self) -> bool {
        matches!(self, Self::Orientation | Self::Constrained | Self::Fused)
    }

    /// Needs both sensors' orientation filters running.
    const fn needs_filters(self) -> bool {
        self.uses_filters() || matches!(self, Self::FusedSpatial)
    }
}

/// Errors of the tracker's per-sample and query API.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum TrackerError {
    /// No sensor with this index.
    UnknownSensor {
        /// The index given.
        index: usize,
        /// Number of sensors.
        count: usize,
    },
    /// No joint with this index.
    UnknownJoint {
        /// The index given.
        index: usize,
        /// Number of joints.
        count: usize,
    },
    /// A sample's time is not after the previous sample of the same sensor; it was ignored.
    TimeNotIncreasing {
        /// Sensor index.
        sensor: usize,
        /// Previous sample time, µs.
        prev_t_us: u64,
        /// This sample's time, µs.
        t_us: u64,
    },
    /// A declared quaternion is not unit length (or not finite).
    NonUnitQuaternion {
        /// Its norm.
        norm: f32,
    },
    /// Declared joint angles of the wrong kind (hinge vs spherical), not finite, or a hinge
    /// whose axis is unknown.
    AnglesDoNotFit {
        /// Joint index.
        joint: usize,
    },
    /// Start angles were declared for a joint that has already started (declare them before
    /// its sensors' first samples; later, [`Tracker::set_joint_angles`] re-labels the angles).
    JointStarted {
        /// Joint index.
        joint: usize,
    },
    /// A hinge axis was given for a spherical joint, or the axis is zero / not finite.
    BadAxis {
        /// Joint index.
        joint: usize,
    },
    /// A gyro correction matrix has a non-finite entry.
    BadCorrection {
        /// Sensor index.
        sensor: usize,
    },
}

impl fmt::Display for TrackerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnknownSensor { index, count } => {
                write!(
                    f,
                    "sensor index {index} out of range (the chain has {count} sensors)"
                )
            }
            Self::UnknownJoint { index, count } => {
                write!(
                    f,
                    "joint index {index} out of range (the chain has {count} joints)"
                )
            }
            Self::TimeNotIncreasing {
                sensor,
                prev_t_us,
                t_us,
            } => write!(
                f,
                "sensor {sensor}: sample time {t_us} µs is not after the previous one ({prev_t_us} µs); sample ignored"
            ),
            Self::NonUnitQuaternion { norm } => {
                write!(f, "declared quaternion has norm {norm}, expected 1")
            }
            Self::AnglesDoNotFit { joint } => write!(
                f,
                "joint {joint}: declared angles do not match the joint kind, are not finite, or the hinge axis is unknown"
            ),
            Self::BadCorrection { sensor } => {
                write!(
                    f,
                    "sensor {sensor}: gyro correction matrix has a non-finite entry"
                )
            }
            Self::BadAxis { joint } => {
                write!(
                    f,
                    "joint {joint}: not a hinge, or the axis is zero or not finite"
                )
            }
            Self::JointStarted { joint } => write!(
                f,
                "joint {joint}: has already started; start angles are declared before its first samples"
            ),
        }
    }
}

impl core::error::Error for TrackerError {}

#[derive(Debug, Clone, Copy)]
struct SensorState {
    /// Gyro integrator: segment → world (world as a fixed parent).
    own: SpatialJoint,
    last_t_us: Option<u64>,
    /// Latest rate in the segment frame, rad/s (missing axes as 0).
    w_seg: Vector3<f32>,
    /// The sample before the latest (time, rate) for interpolating this sensor's rate to
    /// another sensor's sample time.
    prev: Option<(u64, Vector3<f32>)>,
    /// Latest rate in the sensor frame (corrected), rad/s, missing axes as 0.
    w_sensor: Vector3<f32>,
    /// Latest magnetic field in the sensor frame (any unit), NaN when absent.
    mag_sensor: Vector3<f32>,
    /// The sample before the latest in the sensor frame (for rigid-group fusion).
    prev_sensor: Option<(u64, Vector3<f32>)>,
    /// Bit i set = sensor axis i was missing in the latest sample.
    raw_missing: u8,
    /// Missing axes the methods see (none when a rigid group supplied them).
    missing_axes: u8,
    /// Bits of every axis ever missing (a 2-axis gyro).
    ever_missing_axes: u8,
    /// Bits of the axes the sensor's gyro does not have ([`Tracker::set_gyro_axes`]).
    absent_axes: u8,
    started: bool,
    yaw_assumed: bool,
    /// Gravity start timed out (started from a reading that failed the gate).
    start_ungated: bool,
    /// Time of the first sample, µs.
    first_t_us: Option<u64>,
    flags: SampleFlags,
    /// Whether this sensor runs its orientation filter.
    filtered: bool,
    /// Gyro correction `ω ← A·ω` in the sensor frame (calibration), if set.
    correction: Option<Matrix3<f32>>,
    filter: OriFilter,
    /// Latest filter output.
    ori: Option<OriOutput>,
    /// `own` has not been integrated since the sensor started: nothing read it (a lone root
    /// on its filter); it is re-seeded from the filter the moment something needs it.
    own_stale: bool,
    /// Gravity start: where the sensor is in the rest it started in
    /// ([`TrackerConfig::settle_window_s`]).
    settle: Settle,
}

/// [`TrackerConfig::settle_window_s`]: a sensor's progress through the rest it started in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Settle {
    /// Within the window, no sample flagged at rest yet.
    Pending,
    /// Started again at its first sample flagged at rest, and at rest ever since.
    Resting,
    /// Moved, or the window passed without rest (or no gravity start).
    Done,
}

#[derive(Debug, Clone, Copy)]
struct JointState {
    active: ActiveMethod,
    planar: PlanarJoint,
    spatial: SpatialJoint,
    /// Zero pose: `R_pc = q_zero·Rot(axis, angle)` for a hinge; the start relation otherwise.
    q_zero: UnitQuaternion<f32>,
    /// Latest joint rotation from a filter-based method (segment frames).
    filtered_rel: UnitQuaternion<f32>,
    /// The joint rotation `R_pc` of the current state (kept current by every state change).
    rel: UnitQuaternion<f32>,
    estimator: Option<JointEstimator>,
    ready: bool,
    /// The relation was declared (not derived from the start pose).
    declared: bool,
    /// Declared angles of the start pose ([`Tracker::set_start_angles`]): a hinge's angle there
    /// (rad) and a spherical joint's rotation there, both applied where the start pose is
    /// taken as the zero pose (0 and the identity when none were declared).
    start_angle_rad: f32,
    start_rot: UnitQuaternion<f32>,
    /// Calibrated parent-side hinge axis (parent segment frame), kept over re-initialisations.
    axis_parent: Option<Vector3<f32>>,
    /// The child axis `axis_parent` was fitted with (child segment frame), where the joint
    /// keeps another one ([`Tracker::set_hinge_axes_fitted`]), until the gravity start has fixed
    /// the zero pose with it (`axis_parent` then becomes the image of the joint's axis);
    /// `None`: `axis_parent` pairs with the joint's own axis.
    axis_child_fit: Option<Vector3<f32>>,
    /// Fused: the constrained estimator's latest hinge angle (rad, same zero as the
    /// differential angle) and whether it may correct (converged, axis not vertical).
    constrained_angle_rad: f32,
    constrained_ok: bool,
    /// Fused: learned residual rate bias of the differential hinge rate (rad/s).
    fused_bias_rad_s: f32,
    /// FusedSpatial: the gyro biases the correction learned, `[parent, child]`, each in its
    /// segment frame (rad/s).
    fused_bias_spatial_rad_s: [Vector3<f32>; 2],
    /// FusedSpatial with `fusion_mag_heading`: the reference of the fields' heading ψ (rad; 0
    /// once the start's assumed yaw was replaced, ψ at that step for a declared relation);
    /// `None` before both sensors had fields, and after a new relation is set.
    fused_heading_ref_rad: Option<f32>,
    flags: JointFlags,
}

/// The system object: chain + per-sensor and per-joint state. See the module docs.
#[derive(Debug, Clone)]
pub struct Tracker {
    chain: ChainSpec,
    cfg: TrackerConfig,
    sensors: [SensorState; MAX_LINKS],
    joints: [JointState; MAX_LINKS],
    /// Bit j set in `child_joints[i]` = joint j has segment i as its parent.
    child_joints: [u32; MAX_LINKS],
    /// Rigid-body groups: `rigid[i]` = bit mask of the segments rigidly joined with `i`
    /// (including `i`), 0 = alone.
    rigid: [u32; MAX_LINKS],
    /// Bit i set = segment i's `mount` is exactly the identity (its rotations are skipped).
    mount_identity: u32,
}

fn resolve_method(method: JointMethod, kind: Kind) -> Option<ActiveMethod> {
    let has_axis = matches!(kind, Kind::Hinge { axis: Some(_) });
    let is_hinge = matches!(kind, Kind::Hinge { .. });
    Some(match method {
        JointMethod::Thesis if has_axis => ActiveMethod::ThesisPlanar,
        JointMethod::Thesis => ActiveMethod::ThesisSpatial,
        JointMethod::Orientation => ActiveMethod::Orientation,
        JointMethod::Constrained if has_axis => ActiveMethod::Constrained,
        JointMethod::Constrained if is_hinge => return None,
        JointMethod::Constrained => ActiveMethod::Orientation,
        JointMethod::Fused | JointMethod::Best if has_axis => ActiveMethod::Fused,
        // Spherical joints (and hinges until their axis is known): the differential method,
        // which won H5's simulator study, with the filters' inclinations bounding its drift
        // (see the module docs).
        JointMethod::Fused | JointMethod::Best => ActiveMethod::FusedSpatial,
    })
}

fn unit_from_array(q: [f32; 4]) -> Result<UnitQuaternion<f32>, TrackerError> {
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = quat.norm();
    if !norm.is_finite() || (norm - 1.0).abs() > crate::chain::UNIT_QUAT_TOLERANCE {
        return Err(TrackerError::NonUnitQuaternion { norm });
    }
    Ok(UnitQuaternion::from_quaternion(quat))
}

fn to_array(q: &UnitQuaternion<f32>) -> [f32; 4] {
    [q.w, q.i, q.j, q.k]
}

/// A `[w, x, y, z]` array as a unit quaternion (normalised; identity if degenerate).
/// Whether two sensors see one homogeneous field: norms within 10 % and dip angles (below the
/// horizontal of each sensor's own up) within 5°.
fn fields_agree(
    m_a: &Vector3<f32>,
    up_a: &Vector3<f32>,
    m_b: &Vector3<f32>,
    up_b: &Vector3<f32>,
) -> bool {
    let (na, nb) = (m_a.norm(), m_b.norm());
    if !(na > 0.0 && nb > 0.0) || (na - nb).abs() > 0.1 * na.max(nb) {
        return false;
    }
    let dip = |m: &Vector3<f32>, up: &Vector3<f32>, n: f32| {
        libm::asinf((-up.dot(m) / n).clamp(-1.0, 1.0))
    };
    (dip(m_a, up_a, na) - dip(m_b, up_b, nb)).abs() < 5.0_f32.to_radians()
}

/// The angle (rad) about the unit axis `up` from `from` to `to`, both projected onto the plane
/// perpendicular to it; `None` when either has almost no part in that plane.
fn field_heading(from: &Vector3<f32>, to: &Vector3<f32>, up: &Vector3<f32>) -> Option<f32> {
    let (a, b) = (from - up * up.dot(from), to - up * up.dot(to));
    if a.norm_squared() < 1e-6 * from.norm_squared() || b.norm_squared() < 1e-6 * to.norm_squared()
    {
        return None;
    }
    Some(libm::atan2f(up.dot(&a.cross(&b)), a.dot(&b)))
}

/// World up (+z) in the sensor frame of a unit sensor → world quaternion `[w, x, y, z]`: the
/// third row of its rotation matrix.
fn up_in_sensor(q: &[f32; 4]) -> Vector3<f32> {
    let [w, x, y, z] = *q;
    Vector3::new(
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

fn from_array(q: &[f32; 4]) -> UnitQuaternion<f32> {
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    if quat.norm() > 1e-6 && quat.coords.iter().all(|v| v.is_finite()) {
        UnitQuaternion::from_quaternion(quat)
    } else {
        UnitQuaternion::identity()
    }
}

/// `latest` (at `t1`) moved to `t_us`: linear with the sample before (`prev`), extrapolated
/// by at most one sample period past `t1`, held beyond that.
fn interpolate(
    t1: Option<u64>,
    latest: Vector3<f32>,
    prev: Option<(u64, Vector3<f32>)>,
    t_us: u64,
) -> Vector3<f32> {
    let (Some(t1), Some((t0, w0))) = (t1, prev) else {
        return latest;
    };
    if t1 <= t0 || t_us == t1 {
        return latest;
    }
    let span = (t1 - t0) as f32;
    let d = if t_us >= t1 {
        (t_us - t1) as f32
    } else {
        -((t1 - t_us) as f32)
    };
    let frac = (d / span).clamp(-1.0, 1.0);
    latest + (latest - w0) * frac
}

/// A sample's gyro reading as the tracker uses it: missing (non-finite) axes as 0, their bits
/// (x = 1), and whether one of them is infinite rather than NaN (an invalid value, flagged).
#[cfg_attr(not(target_os = "none"), inline(always))]
fn gyro_rate(gyr: &[f32; 3]) -> ([f32; 3], u8, bool) {
    let mut w = [0.0f32; 3];
    let mut missing = 0u8;
    let mut infinite = false;
    for (i, (dst, &src)) in w.iter_mut().zip(gyr.iter()).enumerate() {
        let a = f32::abs(src);
        let finite = a < f32::INFINITY;
        *dst = if finite { src } else { 0.0 };
        missing |= u8::from(!finite) << i;
        infinite |= a == f32::INFINITY;
    }
    (w, missing, infinite)
}

/// Whether a sensor's settling window is over at `t_us` (see `TrackerConfig::settle_window_s`):
/// no gravity start, or the window has passed since its first sample `first_t_us`.
#[cfg_attr(not(target_os = "none"), inline(always))]
fn settle_window_over(cfg: &TrackerConfig, first_t_us: Option<u64>, t_us: u64) -> bool {
    !matches!(cfg.start, StartPose::Gravity { .. })
        || first_t_us.is_some_and(|f| (t_us - f) as f32 * 1e-6 > cfg.settle_window_s)
}

impl SensorState {
    /// This sensor's rate (segment frame) at `t_us` (see [`interpolate`]).
    fn rate_at(&self, t_us: u64) -> Vector3<f32> {
        interpolate(self.last_t_us, self.w_seg, self.prev, t_us)
    }

    /// This sensor's own reading (sensor frame, missing axes 0) at `t_us`.
    fn sensor_rate_at(&self, t_us: u64) -> Vector3<f32> {
        interpolate(self.last_t_us, self.w_sensor, self.prev_sensor, t_us)
    }

    /// Keeps what later steps and rows read of a sample at `t_us`: its rates (`w_seg` in the
    /// segment frame, `w_sensor` as read), the previous ones unless a gap came before it, the
    /// field, the missing axes (as read, and after fusion) and the flags.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn keep_sample(
        &mut self,
        t_us: u64,
        w_seg: Vector3<f32>,
        w_sensor: Vector3<f32>,
        sample: &ImuSample,
        missing: u8,
        missing_eff: u8,
        flags: SampleFlags,
        gap: bool,
    ) {
        (self.prev, self.prev_sensor) = match (self.last_t_us, gap) {
            (Some(t), false) => (Some((t, self.w_seg)), Some((t, self.w_sensor))),
            _ => (None, None),
        };
        self.last_t_us = Some(t_us);
        self.w_seg = w_seg;
        self.w_sensor = w_sensor;
        self.mag_sensor = sample.mag.into();
        self.raw_missing = missing;
        self.missing_axes = missing_eff;
        self.ever_missing_axes |= missing;
        self.flags = flags;
    }
}

impl Tracker {
    /// A tracker for `chain` in its start pose. Fails when a joint asks for a method that cannot
    /// run for its kind, or when a configuration field is out of range (the error names it).
    pub fn new(chain: &ChainSpec, cfg: &TrackerConfig) -> Result<Self, ChainError> {
        if cfg.max_gap_s.is_nan() || cfg.max_gap_s <= 0.0 {
            return Err(ChainError::InvalidConfig { field: "max_gap_s" });
        }
        if !positive_finite(cfg.fusion_tau_s) {
            return Err(ChainError::InvalidConfig {
                field: "fusion_tau_s",
            });
        }
        if !(cfg.settle_window_s.is_finite() && cfg.settle_window_s >= 0.0) {
            return Err(ChainError::InvalidConfig {
                field: "settle_window_s",
            });
        }
        if cfg.fusion_max_sigma_rad.is_nan() || cfg.fusion_max_sigma_rad <= 0.0 {
            return Err(ChainError::InvalidConfig {
                field: "fusion_max_sigma_rad",
            });
        }
        if let StartPose::Gravity { gate } = cfg.start
            && (gate.is_nan() || gate <= 0.0 || gate.is_infinite())
        {
            return Err(ChainError::InvalidConfig {
                field: "start.gate",
            });
        }
        let sensor = SensorState {
            own: SpatialJoint::new(UnitQuaternion::identity()),
            last_t_us: None,
            w_seg: Vector3::zeros(),
            prev: None,
            w_sensor: Vector3::zeros(),
            mag_sensor: Vector3::repeat(f32::NAN),
            prev_sensor: None,
            raw_missing: 0,
            missing_axes: 0,
            ever_missing_axes: 0,
            absent_axes: absent_bits(cfg.filter.gyr_axes_present),
            started: false,
            yaw_assumed: false,
            start_ungated: false,
            first_t_us: None,
            flags: SampleFlags(0),
            filtered: false,
            correction: None,
            filter: OriFilter::new(cfg.filter),
            ori: None,
            own_stale: false,
            settle: Settle::Pending,
        };
        let x = Vector3::x();
        let mut joints = [JointState {
            active: ActiveMethod::ThesisSpatial,
            planar: PlanarJoint::new(x, x, 0.0),
            spatial: SpatialJoint::new(UnitQuaternion::identity()),
            q_zero: UnitQuaternion::identity(),
            filtered_rel: UnitQuaternion::identity(),
            rel: UnitQuaternion::identity(),
            estimator: None,
            ready: false,
            declared: false,
            start_angle_rad: 0.0,
            start_rot: UnitQuaternion::identity(),
            axis_parent: None,
            axis_child_fit: None,
            constrained_angle_rad: f32::NAN,
            constrained_ok: false,
            fused_bias_rad_s: 0.0,
            fused_bias_spatial_rad_s: [Vector3::zeros(); 2],
            fused_heading_ref_rad: None,
            flags: JointFlags(JointFlags::NOT_READY),
        }; MAX_LINKS];
        let mut sensors = [sensor; MAX_LINKS];
        for (j, joint) in chain.joints().iter().enumerate() {
            let method = joint.method.unwrap_or(cfg.default_method);
            let active = resolve_method(method, joint.kind).ok_or_else(|| {
                ChainError::MethodUnavailable {
                    joint: joint.name.clone(),
                    method: method.as_str(),
                }
            })?;
            let state = &mut joints[j];
            state.active = active;
            if active.needs_filters() {
                sensors[joint.parent].filtered = true;
                sensors[joint.child].filtered = true;
            }
            if let Kind::Hinge { axis } = joint.kind {
                match axis {
                    Some(a) => state.planar = PlanarJoint::new(a, a, 0.0),
                    None => state.flags.set(JointFlags::AXIS_UNKNOWN, true),
                }
            }
        }
        if cfg.roots_from_filter() {
            for (i, s) in sensors.iter_mut().enumerate().take(chain.segment_count()) {
                if chain.is_root(i) {
                    s.filtered = true;
                }
            }
        }
        let mut t = Self {
            chain: chain.clone(),
            cfg: *cfg,
            sensors,
            joints,
            child_joints: [0; MAX_LINKS],
            rigid: [0; MAX_LINKS],
            mount_identity: 0,
        };
        for (i, seg) in chain.segments().iter().enumerate() {
            let q = seg.mount.quaternion();
            if q.w == 1.0 && q.i == 0.0 && q.j == 0.0 && q.k == 0.0 {
                t.mount_identity |= 1 << i;
            }
        }
        for (j, joint) in chain.joints().iter().enumerate() {
            t.child_joints[joint.parent] |= 1 << j;
        }
        Ok(t)
    }

    /// The chain this tracker runs (with any axes set by [`set_hinge_axis`](Self::set_hinge_axis)).
    pub fn chain(&self) -> &ChainSpec {
        &self.chain
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Number of sensors (= segments).
    pub fn sensor_count(&self) -> usize {
        self.chain.segment_count()
    }

    /// Number of joints.
    pub fn joint_count(&self) -> usize {
        self.chain.joint_count()
    }

    fn check_sensor(&self, index: usize) -> Result<(), TrackerError> {
        let count = self.sensor_count();
        if index >= count {
            Err(TrackerError::UnknownSensor { index, count })
        } else {
            Ok(())
        }
    }

    fn check_joint(&self, index: usize) -> Result<(), TrackerError> {
        let count = self.joint_count();
        if index >= count {
            Err(TrackerError::UnknownJoint { index, count })
        } else {
            Ok(())
        }
    }

    /// Feeds one clean sample of sensor `sensor` (its segment index). Returns the sample's flags
    /// plus what the tracker and the sensor's filter added (`GAP_BEFORE`, `INVALID_VALUE`,
    /// `AT_REST`, `ACC_DISTURBED`, ...). A sample whose time is not after the sensor's previous
    /// one is rejected with [`TrackerError::TimeNotIncreasing`] and changes nothing.
    pub fn update(
        &mut self,
        sensor: usize,
        sample: &ImuSample,
    ) -> Result<SampleFlags, TrackerError> {
        self.check_sensor(sensor)?;
        if let Some(flags) = self.update_lone_filter_root(sensor, sample) {
            return Ok(flags);
        }
        self.update_general(sensor, sample)
    }

    /// [`update`](Self::update) for every case (out of line: the shortcut then does not pay
    /// this function's stack frame).
    #[inline(never)]
    fn update_general(
        &mut self,
        sensor: usize,
        sample: &ImuSample,
    ) -> Result<SampleFlags, TrackerError> {
        let mut flags = sample.flags;
        let dt_s = match self.sensors[sensor].last_t_us {
            Some(prev) if sample.t_us <= prev => {
                return Err(TrackerError::TimeNotIncreasing {
                    sensor,
                    prev_t_us: prev,
                    t_us: sample.t_us,
                });
            }
            Some(prev) => Some((sample.t_us - prev) as f32 * 1e-6),
            None => None,
        };
        // Rate in the segment frame; missing (NaN) axes count as 0.
        let (mut w, missing, infinite) = gyro_rate(&sample.gyr_rad_s);
        if infinite {
            flags.insert(SampleFlags::INVALID_VALUE);
        }
        // Calibrated gyro correction (sensor frame); absent axes stay absent for the filter.
        let mut corrected;
        let sample = if let Some(a) = self.sensors[sensor].correction {
            corrected = *sample;
            let wc = a * Vector3::from(w);
            w = wc.into();
            for (k, v) in corrected.gyr_rad_s.iter_mut().enumerate() {
                if v.is_finite() {
                    *v = w[k];
                }
            }
            &corrected
        } else {
            sample
        };
        let mount = self.chain.segments()[sensor].mount;
        let mut w_seg = if self.mount_identity & (1 << sensor) != 0 {
            Vector3::from(w)
        } else {
            mount * Vector3::from(w)
        };
        let mut missing_eff = missing;
        let members = self.rigid[sensor];
        if members != 0
            && let Some(fused) = self.fuse_rigid(members, sensor, sample.t_us, &w.into(), missing)
        {
            w_seg = fused;
            missing_eff = 0;
        }
        let gap = dt_s.is_some_and(|dt| dt > self.cfg.max_gap_s);
        if gap {
            flags.insert(SampleFlags::GAP_BEFORE);
        }

        // The held pose, needed only to start this sensor's own integration.
        let abs_now = if self.sensors[sensor].started {
            UnitQuaternion::identity()
        } else {
            self.segment_abs(sensor)
        };
        let cfg = self.cfg;
        // A lone root on its filter: nothing reads its own gyro integration (its orientation is
        // the filter's), so that is skipped until the filter stops being its source (an axis
        // goes missing) — then it restarts from the filter's orientation.
        let lone_filter_root = self.rigid[sensor] == 0
            && self.child_joints[sensor] == 0
            && self.chain.parent_joint(sensor).is_none()
            && self.sensors[sensor].filtered
            // (`ever_missing_axes` as it will be after this sample.)
            && self.filter_is_root_source(sensor, missing);
        let state = &mut self.sensors[sensor];
        // The rest it started in recognised: start again from gravity (`settle_window_s`).
        let mut resettled = false;
        let at_rest = sample.flags.contains(SampleFlags::AT_REST);
        state.settle = match state.settle {
            Settle::Pending if settle_window_over(&cfg, state.first_t_us, sample.t_us) => {
                Settle::Done
            }
            Settle::Pending if at_rest => {
                if state.started {
                    state.started = false;
                    resettled = true;
                }
                Settle::Resting
            }
            Settle::Resting if !at_rest => Settle::Done,
            other => other,
        };
        if state.filtered {
            let out = state.ori.get_or_insert(OriOutput::EMPTY);
            state.filter.update_into(sample, out);
            flags.insert(out.flags.0);
        }
        state.keep_sample(
            sample.t_us,
            w_seg,
            w.into(),
            sample,
            missing,
            missing_eff,
            flags,
            gap,
        );
        let zero = Vector3::zeros();
        if !state.started {
            match cfg.start {
                StartPose::Identity => {
                    // Start in the held pose: the composition of the start relations.
                    state.own = SpatialJoint::new(abs_now);
                    state.started = true;
                }
                StartPose::Gravity { gate } => {
                    let g = GravityGate {
                        tolerance_m_s2: gate * STANDARD_GRAVITY_M_S2,
                        ..GravityGate::default()
                    };
                    let first = *state.first_t_us.get_or_insert(sample.t_us);
                    let waited_s = (sample.t_us - first) as f32 * 1e-6;
                    if let Ok(tilt) = tilt_from_gravity(sample.acc_m_s2, &g) {
                        let level = from_euler_zyx(tilt.roll_rad, tilt.pitch_rad, 0.0);
                        state.own = SpatialJoint::new(level * mount.inverse());
                        state.started = true;
                        state.yaw_assumed = true;
                    } else if waited_s >= cfg.start_timeout_s {
                        // Never at rest: the filter's inclination, else this reading levelled
                        // without the gate, else the held pose.
                        let ungated = GravityGate {
                            tolerance_m_s2: f32::INFINITY,
                            ..g
                        };
                        let start = match (state.ori, tilt_from_gravity(sample.acc_m_s2, &ungated))
                        {
                            (Some(o), _) => {
                                let (roll, pitch, _) = euler_zyx(&from_array(&o.quat_6d));
                                from_euler_zyx(roll, pitch, 0.0) * mount.inverse()
                            }
                            (None, Ok(t)) => {
                                from_euler_zyx(t.roll_rad, t.pitch_rad, 0.0) * mount.inverse()
                            }
                            (None, Err(_)) => abs_now,
                        };
                        state.own = SpatialJoint::new(start);
                        state.started = true;
                        state.yaw_assumed = true;
                        state.start_ungated = true;
                    }
                }
            }
            if state.started {
                state.own.restart(&w_seg, &zero);
            }
        } else if lone_filter_root {
            state.own_stale = true;
        } else if state.own_stale {
            let q = state
                .ori
                .map_or(state.own.q_pc, |o| from_array(&o.quat) * mount.inverse());
            state.own = SpatialJoint::new(q);
            state.own.restart(&w_seg, &zero);
            state.own_stale = false;
        } else {
            match dt_s {
                Some(dt) if !gap => {
                    state.own.step_fixed_parent(&w_seg, dt, cfg.integration);
                }
                _ => state.own.restart(&w_seg, &zero),
            }
        }

        // The joint whose child this sensor carries: the differential step.
        if let Some(j) = self.chain.parent_joint(sensor) {
            self.step_joint(j, dt_s, gap);
        }
        // Filter-based joints also follow their parent's samples; joints may become ready.
        let mut children = self.child_joints[sensor];
        while children != 0 {
            let j = children.trailing_zeros() as usize;
            children &= children - 1;
            if !self.joints[j].ready {
                self.try_make_ready(j);
            } else if self.joints[j].active.uses_filters() {
                self.step_filtered(j, sample.t_us);
            }
        }
        if resettled {
            self.resettle_joints(sensor);
        }
        Ok(flags)
    }

    /// [`update`](Self::update)'s most common case on its own: a started, settled sensor alone
    /// on its segment (a root without joints, not in a rigid group, identity mount, no gyro
    /// correction) whose orientation is its filter's, with a complete gyro reading after a step
    /// shorter than `max_gap_s`. Only the filter runs, and the state `update` keeps for such a
    /// sensor is written the same way (the general path spends most of its time deciding that
    /// nothing else applies: with it out of line, the `io/replay` workload's 32 independent
    /// sensors cost 112 instructions per module-sample less, callgrind). `None`: not that case
    /// (nothing changed), take the general path.
    /// (`a_lone_roots_shortcut_keeps_what_the_general_path_keeps` holds the two equal.)
    #[inline(always)]
    fn update_lone_filter_root(
        &mut self,
        sensor: usize,
        sample: &ImuSample,
    ) -> Option<SampleFlags> {
        // A segment with joints or rigid partners (a chain's, on a firmware too) fails here first.
        if self.child_joints[sensor] != 0
            || self.rigid[sensor] != 0
            || (self.mount_identity >> sensor) & 1 == 0
            || self.chain.parent_joint(sensor).is_some()
        {
            return None;
        }
        let s = &self.sensors[sensor];
        let prev = s.last_t_us?;
        if !(sample.t_us > prev
            && s.started
            && s.filtered
            && s.ori.is_some()
            && s.correction.is_none()
            && ((sample.t_us - prev) as f32 * 1e-6) <= self.cfg.max_gap_s)
        {
            return None;
        }
        // The settling window's transitions without a rest (see `update`).
        let settle = match s.settle {
            Settle::Done => Settle::Done,
            Settle::Pending if !sample.flags.contains(SampleFlags::AT_REST) => {
                if settle_window_over(&self.cfg, s.first_t_us, sample.t_us) {
                    Settle::Done
                } else {
                    Settle::Pending
                }
            }
            _ => return None,
        };
        // (An infinite axis, flagged by the general path, is left to it.)
        let (w, missing, infinite) = gyro_rate(&sample.gyr_rad_s);
        if infinite || !self.filter_is_root_source(sensor, missing) {
            return None;
        }
        let state = &mut self.sensors[sensor];
        state.settle = settle;
        let out = state.ori.as_mut()?;
        state.filter.update_into(sample, out);
        let flags = SampleFlags(sample.flags.0 | out.flags.0);
        let w = Vector3::from(w);
        state.keep_sample(sample.t_us, w, w, sample, missing, missing, flags, false);
        state.own_stale = true;
        Some(flags)
    }

    /// Sensor `sensor` was started again in its start rest: every ready joint between it and
    /// a sensor that has not moved since its start takes its start relation again, from the
    /// two levelled orientations (as [`try_make_ready`](Self::try_make_ready) derived it).
    fn resettle_joints(&mut self, sensor: usize) {
        let mut bits = self.child_joints[sensor];
        if let Some(j) = self.chain.parent_joint(sensor) {
            bits |= 1 << j;
        }
        while bits != 0 {
            let j = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let joint = &self.chain.joints()[j];
            let (p, c) = (joint.parent, joint.child);
            let (sp, sc) = (&self.sensors[p], &self.sensors[c]);
            if !self.joints[j].ready
                || self.joints[j].declared
                || !(sp.started && sc.started)
                || sp.settle == Settle::Done
                || sc.settle == Settle::Done
            {
                continue;
            }
            self.take_start_relation(j);
            if self.joints[j].active.uses_filters() {
                self.build_estimator(j);
            }
            let (w_c, w_p) = (self.sensors[c].w_seg, self.sensors[p].w_seg);
            let st = &mut self.joints[j];
            st.planar.restart(&w_c, &w_p);
            st.spatial.restart(&w_c, &w_p);
        }
    }

    /// The body rate (segment frame) of a rigid group at `t_us` by least squares over every
    /// available gyro axis of its members (each axis `k` of member `m` measures
    /// `(M_m·e_k)·ω`); `None` when the axes do not span 3-D.
    fn fuse_rigid(
        &self,
        members: u32,
        me: usize,
        t_us: u64,
        w_me: &Vector3<f32>,
        missing_me: u8,
    ) -> Option<Vector3<f32>> {
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        let mut bits = members;
        while bits != 0 {
            let m = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let (w, miss) = if m == me {
                (*w_me, missing_me)
            } else {
                let s = &self.sensors[m];
                if s.last_t_us.is_none() {
                    continue;
                }
                (s.sensor_rate_at(t_us), s.raw_missing)
            };
            let mount = self.chain.segments()[m].mount;
            for k in 0..3 {
                if miss & (1 << k) == 0 {
                    let mut e = Vector3::zeros();
                    e[k] = 1.0;
                    let row = mount * e;
                    ata += row * row.transpose();
                    atb += row * w[k];
                }
            }
        }
        // Well conditioned: every direction seen by at least about a fifth of an axis.
        if ata.determinant() < 1e-2 {
            return None;
        }
        ata.try_inverse().map(|inv| inv * atb)
    }

    /// Declares that `segments` are one rigid body: their segment frames coincide (each
    /// sensor's `mount` says how it sits on the body) and their gyro readings are fused by
    /// least squares into one body rate, which every member then integrates. This is how two
    /// 2-axis modules on one link give a 3-D rate (the thesis's experiments 6–7). The other
    /// members' readings are interpolated to each sample's time (extrapolated by at most one
    /// period when they are older): an O(Δt²) error, about 4e-3 rad after 20 s of ~1 rad/s
    /// 3-D motion at 100 Hz (`tests/kin_tracker.rs`). A segment leaves any previous group;
    /// fewer than two segments dissolves the group of those given.
    pub fn set_rigid_group(&mut self, segments: &[usize]) -> Result<(), TrackerError> {
        let mut mask = 0u32;
        for &i in segments {
            self.check_sensor(i)?;
            mask |= 1 << i;
        }
        for i in 0..self.sensor_count() {
            if mask & (1 << i) != 0 {
                // Leave the old group.
                let old = self.rigid[i];
                for k in 0..self.sensor_count() {
                    if old & (1 << k) != 0 {
                        self.rigid[k] &= !(1 << i);
                        if self.rigid[k].count_ones() < 2 {
                            self.rigid[k] = 0;
                        }
                    }
                }
            }
        }
        let value = if mask.count_ones() >= 2 { mask } else { 0 };
        for &i in segments {
            self.rigid[i] = value;
        }
        Ok(())
    }

    /// Makes joint `j` ready if both its sensors have started (and have filter output where
    /// the method needs it).
    fn try_make_ready(&mut self, j: usize) -> bool {
        let joint = &self.chain.joints()[j];
        let (p, c) = (joint.parent, joint.child);
        let (sp, sc) = (&self.sensors[p], &self.sensors[c]);
        if !(sp.started && sc.started) {
            return false;
        }
        if self.joints[j].active.uses_filters() && (sp.ori.is_none() || sc.ori.is_none()) {
            return false;
        }
        if !self.joints[j].declared && matches!(self.cfg.start, StartPose::Gravity { .. }) {
            self.take_start_relation(j);
        }
        self.make_ready(j);
        true
    }

    /// The gravity start of joint `j`: `R_pc(0) = R_p(0)ᵀ·R_c(0)` from the levelled sensors
    /// (their own gravity-levelled orientations: a root's filter may not have converged yet — a
    /// z-down module's filter starts 180° off) is the zero pose, or, for a hinge whose start
    /// angle was declared, the pose at that angle (the rotation stays; only the angle's origin
    /// moves, as in [`Tracker::set_joint_angles`]).
    fn take_start_relation(&mut self, j: usize) {
        let (p, c) = {
            let joint = &self.chain.joints()[j];
            (joint.parent, joint.child)
        };
        let q_pc = self.sensors[p].own.q_pc.inverse() * self.sensors[c].own.q_pc;
        let up_child = self.sensors[c]
            .own
            .q_pc
            .inverse_transform_vector(&Vector3::z());
        self.set_relation(j, q_pc, 0.0);
        self.align_zero_with_gravity(j, &q_pc, &up_child);
        let st = &mut self.joints[j];
        if st.axis_child_fit.take().is_some() {
            // The fitted pair has fixed the zero pose: from now on (a declared start angle
            // below, a later restart) the joint's axis pairs with its image, as calibrated.
            st.axis_parent = Some(st.planar.axis_parent);
        }
        let start = self.joints[j].start_angle_rad;
        if start != 0.0 && matches!(self.chain.joints()[j].kind, Kind::Hinge { axis: Some(_) }) {
            let rel = self.joints[j].rel;
            self.set_relation(j, rel, start);
        }
    }

    /// Gravity start of a hinge with calibrated axes on both sides: the zero pose maps the child
    /// axis onto the parent axis, and among those rotations the one that also maps the child's
    /// up direction (`up_child`, child segment frame) best onto the parent's (`q_pc·up_child`)
    /// is the measured start relation — no relative yaw needs to be assumed. The minimal swing
    /// of [`set_relation`](Self::set_relation) is turned about the parent axis accordingly
    /// (skipped when the axis is within ≈ 6° of vertical, where gravity cannot fix the turn).
    fn align_zero_with_gravity(
        &mut self,
        j: usize,
        q_pc: &UnitQuaternion<f32>,
        up_child: &Vector3<f32>,
    ) {
        let st = &mut self.joints[j];
        let Some(cal) = st.axis_parent else {
            return;
        };
        let u = st.q_zero * up_child;
        let v = q_pc * up_child;
        let u_perp = u - cal * cal.dot(&u);
        let v_perp = v - cal * cal.dot(&v);
        if u_perp.norm() * v_perp.norm() < 0.01 {
            return;
        }
        let turn = libm::atan2f(cal.dot(&u_perp.cross(&v_perp)), u_perp.dot(&v_perp));
        st.q_zero = axis_angle(&cal, turn) * st.q_zero;
        if st.axis_child_fit.is_some() {
            // The turn is about the fitted pair's axis: the joint's own axis turns with it.
            st.planar.axis_parent = st.q_zero * st.planar.axis_child;
        }
        let rel = st.q_zero * st.planar.rotation();
        st.spatial = SpatialJoint::new(rel);
        st.filtered_rel = rel;
        st.rel = rel;
    }

    /// Sets joint `j`'s relation (rotation `q_pc`, hinge angle) without touching readiness.
    fn set_relation(&mut self, j: usize, q_pc: UnitQuaternion<f32>, hinge_angle_rad: f32) {
        let joint = &self.chain.joints()[j];
        let st = &mut self.joints[j];
        if let Kind::Hinge { axis: Some(a) } = joint.kind {
            st.q_zero = q_pc * axis_angle(&a, -hinge_angle_rad);
            let mut ap = st.q_zero * a;
            if let Some(cal) = st.axis_parent {
                // The calibrated parent-side axis wins (sign as given); turn the zero pose
                // minimally onto it. Fitted with another child axis than the joint's: the zero
                // pose maps the fitted child axis onto it, and the joint's axis follows.
                let fit = st.axis_child_fit.map(|f| st.q_zero * f);
                let swing = UnitQuaternion::rotation_between(fit.as_ref().unwrap_or(&ap), &cal)
                    .unwrap_or_else(UnitQuaternion::identity);
                st.q_zero = swing * st.q_zero;
                ap = if fit.is_some() { st.q_zero * a } else { cal };
            }
            st.planar = PlanarJoint::new(a, ap, hinge_angle_rad);
        } else {
            st.q_zero = q_pc;
        }
        let q_pc = match joint.kind {
            Kind::Hinge { axis: Some(_) } => st.q_zero * st.planar.rotation(),
            _ => q_pc,
        };
        st.spatial = SpatialJoint::new(q_pc);
        st.filtered_rel = q_pc;
        st.rel = q_pc;
        // A filter-based joint rebuilds its estimator from the new relation.
        st.estimator = None;
        st.constrained_angle_rad = f32::NAN;
        st.constrained_ok = false;
        st.fused_heading_ref_rad = None;
    }

    /// Starts integrating joint `j` from its current relation.
    fn make_ready(&mut self, j: usize) {
        let joint = &self.chain.joints()[j];
        let (p, c) = (joint.parent, joint.child);
        let w_c = self.sensors[c].w_seg;
        let w_p = self.sensors[p].w_seg;
        let yaw_assumed = !self.joints[j].declared
            && (self.sensors[p].yaw_assumed || self.sensors[c].yaw_assumed);
        let ungated = !self.joints[j].declared
            && (self.sensors[p].start_ungated || self.sensors[c].start_ungated);
        if self.joints[j].active.uses_filters() {
            self.build_estimator(j);
        }
        let st = &mut self.joints[j];
        st.planar.restart(&w_c, &w_p);
        st.spatial.restart(&w_c, &w_p);
        st.ready = true;
        st.flags.set(JointFlags::NOT_READY, false);
        st.flags.set(JointFlags::YAW_ASSUMED, yaw_assumed);
        st.flags.set(JointFlags::START_NOT_AT_REST, ungated);
    }

    /// The quaternions a filter-based joint feeds its estimator: 6D for the hinge constraint,
    /// the full filter output for the relative orientation.
    fn filter_quats(&self, j: usize) -> Option<([f32; 4], [f32; 4])> {
        let joint = &self.chain.joints()[j];
        let (op, oc) = (
            self.sensors[joint.parent].ori?,
            self.sensors[joint.child].ori?,
        );
        Some(match self.joints[j].active {
            ActiveMethod::Constrained | ActiveMethod::Fused => (op.quat_6d, oc.quat_6d),
            _ => (op.quat, oc.quat),
        })
    }

    /// Builds joint `j`'s estimator so that its current relation (`filtered_rel`) holds now:
    /// the zero pose and the hinge axes in sensor frames from the chain, the relative heading
    /// δ between the two filters' world frames from the relation.
    fn build_estimator(&mut self, j: usize) {
        let Some((qp, qc)) = self.filter_quats(j) else {
            return;
        };
        let joint = &self.chain.joints()[j];
        let mp = self.chain.segments()[joint.parent].mount;
        let mc = self.chain.segments()[joint.child].mount;
        let st = &self.joints[j];
        // Child sensor → parent sensor.
        let zero_sensor = mp.inverse() * st.q_zero * mc;
        let rel_sensor = mp.inverse() * st.filtered_rel * mc;
        let kind = match (st.active, joint.kind) {
            (ActiveMethod::Constrained | ActiveMethod::Fused, Kind::Hinge { axis: Some(a) }) => {
                let a_child = mc.inverse_transform_vector(&a);
                let a_parent = zero_sensor * a_child;
                joint::JointKind::Hinge {
                    axis_parent: a_parent.into(),
                    axis_child: a_child.into(),
                }
            }
            _ => joint::JointKind::Free,
        };
        let mut params = JointParams::new(kind);
        params.zero_rel = to_array(&zero_sensor);
        params.max_dt_s = self.cfg.max_gap_s;
        // Rz(δ) = q_p·rel·q_c⁻¹ makes q_p⁻¹·Rz(δ)·q_c equal the relation now.
        let heading = from_array(&qp) * rel_sensor * from_array(&qc).inverse();
        let delta = twist_angle(&heading, &Vector3::z());
        let sigma = if self.joints[j].flags.contains(JointFlags::YAW_ASSUMED) {
            0.5
        } else {
            0.05
        };
        let mut est = JointEstimator::new(params);
        est.set_heading_offset(delta, sigma);
        self.joints[j].estimator = Some(est);
    }

    /// Updates a filter-based joint from the two filters' latest outputs.
    fn step_filtered(&mut self, j: usize, t_us: u64) {
        if self.joints[j].estimator.is_none() {
            self.build_estimator(j);
        }
        let Some((qp, qc)) = self.filter_quats(j) else {
            return;
        };
        let joint = &self.chain.joints()[j];
        let mp = self.chain.segments()[joint.parent].mount;
        let mc = self.chain.segments()[joint.child].mount;
        let st = &mut self.joints[j];
        let Some(est) = st.estimator.as_mut() else {
            return;
        };
        let out = est.update(t_us, &qp, &qc);
        if !out.invalid_input {
            st.filtered_rel = mp * from_array(&out.rel_quat) * mc.inverse();
            if st.active == ActiveMethod::Fused {
                // The constrained angle is the reference; the joint's rotation stays the fused one.
                if let Kind::Hinge { axis: Some(a) } = joint.kind {
                    st.constrained_angle_rad =
                        twist_angle(&(st.q_zero.inverse() * st.filtered_rel), &a);
                }
                st.constrained_ok = out.heading_sigma_rad <= self.cfg.fusion_max_sigma_rad;
            } else {
                st.rel = st.filtered_rel;
            }
        }
        st.flags
            .set(JointFlags::CONSTRAINT_USED, out.constraint_used);
    }

    /// A declared relation: set it, and start integrating if both sensors run.
    fn declare_relation(&mut self, j: usize, q_pc: UnitQuaternion<f32>, hinge_angle_rad: f32) {
        self.set_relation(j, q_pc, hinge_angle_rad);
        self.joints[j].declared = true;
        let joint = &self.chain.joints()[j];
        if self.sensors[joint.parent].started && self.sensors[joint.child].started {
            self.make_ready(j);
        }
    }

    fn step_joint(&mut self, j: usize, dt_s: Option<f32>, gap: bool) {
        if !self.joints[j].ready && !self.try_make_ready(j) {
            return;
        }
        let joint = &self.chain.joints()[j];
        let (p, c) = (joint.parent, joint.child);
        // Fused: the 6D filters need 3-axis gyros on both sides (a rigid group's fused rate
        // does not reach the filters); otherwise the pure differential method runs.
        let fusion_on = matches!(
            self.joints[j].active,
            ActiveMethod::Fused | ActiveMethod::FusedSpatial
        ) && self.sensors[p].ever_missing_axes == 0
            && self.sensors[c].ever_missing_axes == 0;
        if fusion_on && self.joints[j].active == ActiveMethod::Fused {
            self.step_filtered(j, self.sensors[c].last_t_us.unwrap_or(0));
        }
        let tau_s = self.cfg.fusion_tau_s;
        let (sc, sp) = (&self.sensors[c], &self.sensors[p]);
        // FusedSpatial: world up in the two segment frames from the 6D filters and, with
        // `fusion_mag_heading`, the two latest magnetic fields in the segment frames once both
        // filters have had fields, with whether both fields are undisturbed now.
        let spatial_fusion = fusion_on && self.joints[j].active == ActiveMethod::FusedSpatial;
        let mut mags = None;
        let ups = match (sp.ori, sc.ori) {
            (Some(op), Some(oc)) if spatial_fusion => {
                let (mp, mc) = (
                    self.chain.segments()[p].mount,
                    self.chain.segments()[c].mount,
                );
                let (m_p, m_c) = (mp * sp.mag_sensor, mc * sc.mag_sensor);
                if self.cfg.fusion_mag_heading
                    && op.mag_seen
                    && oc.mag_seen
                    && m_p.iter().chain(&m_c).all(|v| v.is_finite())
                {
                    mags = Some((m_p, m_c, !op.mag_disturbed && !oc.mag_disturbed));
                }
                Some((
                    mp * up_in_sensor(&op.quat_6d),
                    mc * up_in_sensor(&oc.quat_6d),
                ))
            }
            _ => None,
        };
        let t_us = sc.last_t_us.unwrap_or(0);
        let (mut w_c, mut w_p) = (sc.w_seg, sp.rate_at(t_us));
        let integration = self.cfg.integration;
        let mount_c = self.chain.segments()[c].mount;
        let mount_p = self.chain.segments()[p].mount;
        if fusion_on && self.joints[j].active == ActiveMethod::Fused {
            // The filters' gyro bias estimates (sensor frames) leave the differential rates.
            // (Not FusedSpatial's: a slowly turning parent, like a swaying torso, passes the
            // filters' rest test and they learn its rate as bias — on the simulated human arm
            // 0.5 °/s about the torso's vertical, whose drift no inclination corrects: shoulder
            // yaw 1.0° → 6.9° RMSE. The hinge's constrained reference corrects such an error.)
            if let (Some(oc), Some(op)) = (sc.ori, sp.ori) {
                w_c -= mount_c * Vector3::from(oc.bias_rad_s);
                w_p -= mount_p * Vector3::from(op.bias_rad_s);
            }
        }
        let st = &mut self.joints[j];
        if fusion_on && st.active == ActiveMethod::FusedSpatial {
            // The biases the inclination correction learned (zero until it has run).
            w_p -= st.fused_bias_spatial_rad_s[0];
            w_c -= st.fused_bias_spatial_rad_s[1];
        }
        st.flags.set(JointFlags::GAP, gap);
        let needed_missing = match st.active {
            ActiveMethod::ThesisPlanar | ActiveMethod::Fused => {
                axis_needs(
                    &mount_c.inverse_transform_vector(&st.planar.axis_child),
                    sc.missing_axes,
                ) || axis_needs(
                    &mount_p.inverse_transform_vector(&st.planar.axis_parent),
                    sp.missing_axes,
                )
            }
            _ => sc.missing_axes != 0 || sp.missing_axes != 0,
        };
        st.flags.set(JointFlags::MISSING_GYRO_AXIS, needed_missing);
        match (st.active, dt_s) {
            (ActiveMethod::ThesisPlanar, Some(dt)) if !gap => {
                st.planar.step(&w_c, &w_p, dt, integration);
                st.rel = st.q_zero * st.planar.rotation();
            }
            (ActiveMethod::ThesisPlanar, _) => st.planar.restart(&w_c, &w_p),
            (ActiveMethod::Fused, Some(dt)) if !gap => {
                st.planar.step(&w_c, &w_p, dt, integration);
                let correct =
                    fusion_on && st.constrained_ok && st.constrained_angle_rad.is_finite();
                if correct {
                    // Critically damped complementary filter: θ̇ = ω − b̂ + (2/τ)·e,
                    // b̂̇ = −e/τ², e = wrap(θ_c − θ).
                    let e = wrap_pi(st.constrained_angle_rad - st.planar.angle_rad);
                    st.fused_bias_rad_s =
                        (st.fused_bias_rad_s - e * dt / (tau_s * tau_s)).clamp(-0.05, 0.05);
                    st.planar.angle_rad += (2.0 * e / tau_s - st.fused_bias_rad_s) * dt;
                } else if fusion_on {
                    st.planar.angle_rad -= st.fused_bias_rad_s * dt;
                }
                st.flags.set(JointFlags::FUSION_CORRECTED, correct);
                st.rel = st.q_zero * st.planar.rotation();
            }
            (ActiveMethod::Fused, _) => st.planar.restart(&w_c, &w_p),
            (ActiveMethod::ThesisSpatial, Some(dt)) if !gap => {
                st.spatial.step(&w_c, &w_p, dt, integration);
                st.rel = st.spatial.q_pc;
            }
            (ActiveMethod::FusedSpatial, Some(dt)) if !gap => {
                st.spatial.step(&w_c, &w_p, dt, integration);
                if let Some((up_p, up_c)) = ups {
                    // Complementary filter on SO(3): the error e (parent frame) turns the
                    // child's up, carried into the parent frame, onto the parent's up;
                    // R_pc ← Exp((2/τ)·e·dt)·R_pc, and each sensor's gyro bias (constant in its
                    // own frame, unlike their difference in either) integrates its share:
                    // b̂_ċ = −R_pcᵀ·e/τ², b̂_ṗ = e/τ². e has no part about the vertical, which
                    // gravity cannot see.
                    let mut e = (st.spatial.q_pc * up_c).cross(&up_p);
                    // With magnetometers, ψ: the rotation about the parent's up that takes the
                    // child's field, carried by R_pc, onto the parent's (one homogeneous field
                    // seen from both segments). At the first step both filters have a field
                    // (a 9-axis module's first sample) it replaces the gravity start's assumed
                    // relative yaw: R_pc and the zero pose turn by ψ together, so the angles
                    // since the start keep their zero. A declared relation keeps its heading:
                    // ψ then is the reference. Afterwards ψ corrects R_pc while both fields are
                    // undisturbed.
                    let psi = mags.and_then(|(m_p, m_c, undisturbed)| {
                        if !fields_agree(&m_p, &up_p, &m_c, &up_c) {
                            return None;
                        }
                        let psi = field_heading(&(st.spatial.q_pc * m_c), &m_p, &up_p)?;
                        Some((psi, undisturbed))
                    });
                    if let Some((psi, undisturbed)) = psi {
                        let psi0 = match st.fused_heading_ref_rad {
                            Some(r) => r,
                            None if !st.declared => {
                                let turn = axis_angle(&up_p, psi);
                                st.spatial.q_pc = turn * st.spatial.q_pc;
                                st.q_zero = turn * st.q_zero;
                                st.flags.set(JointFlags::YAW_ASSUMED, false);
                                0.0
                            }
                            None => psi,
                        };
                        st.fused_heading_ref_rad = Some(psi0);
                        if undisturbed {
                            e += up_p * wrap_pi(psi - psi0);
                        }
                    }
                    let k_i = dt / (tau_s * tau_s);
                    let [b_p, b_c] = &mut st.fused_bias_spatial_rad_s;
                    *b_c = (*b_c - st.spatial.q_pc.inverse_transform_vector(&e) * k_i)
                        .map(|v| v.clamp(-0.05, 0.05));
                    *b_p = (*b_p + e * k_i).map(|v| v.clamp(-0.05, 0.05));
                    st.spatial.q_pc = exp_map(&(e * (2.0 * dt / tau_s))) * st.spatial.q_pc;
                    st.spatial.q_pc.renormalize_fast();
                }
                st.flags.set(JointFlags::FUSION_CORRECTED, ups.is_some());
                st.rel = st.spatial.q_pc;
            }
            (ActiveMethod::ThesisSpatial | ActiveMethod::FusedSpatial, _) => {
                st.spatial.restart(&w_c, &w_p)
            }
            (ActiveMethod::Orientation | ActiveMethod::Constrained, _) => {
                self.step_filtered(j, t_us);
            }
        }
    }

    /// Joint rotation of joint `j` from its state; `abs_parent` = composed parent orientation.
    fn joint_rotation_from_state(
        &self,
        j: usize,
        abs_parent: &UnitQuaternion<f32>,
    ) -> UnitQuaternion<f32> {
        let st = &self.joints[j];
        let joint = &self.chain.joints()[j];
        // Not running yet under a gravity start: a levelled child shows its own orientation.
        if !st.ready
            && !st.declared
            && matches!(self.cfg.start, StartPose::Gravity { .. })
            && self.sensors[joint.child].started
        {
            return abs_parent.inverse() * self.sensors[joint.child].own.q_pc;
        }
        st.rel
    }

    /// World orientation of root segment `i` from its source.
    fn root_rotation(&self, i: usize) -> UnitQuaternion<f32> {
        let s = &self.sensors[i];
        match &s.ori {
            Some(o) if self.root_uses_filter(i) => {
                if self.mount_identity & (1 << i) != 0 {
                    from_array(&o.quat)
                } else {
                    from_array(&o.quat) * self.chain.segments()[i].mount.inverse()
                }
            }
            _ => s.own.q_pc,
        }
    }

    /// Whether root segment `i` takes its world orientation from its filter (when it has an
    /// output) rather than from its own gyro integration.
    #[inline]
    fn root_uses_filter(&self, i: usize) -> bool {
        self.filter_is_root_source(i, 0)
    }

    /// Whether root `i` takes its orientation from its filter once its gyro has also missed
    /// the axes `missing` (bits; the current sample's).
    // (Forced inline on hosts: out of line it cost the replay 18 instructions per module-sample.)
    #[cfg_attr(not(target_os = "none"), inline(always))]
    fn filter_is_root_source(&self, i: usize, missing: u8) -> bool {
        match self.cfg.root_source {
            RootSource::Filter => true,
            RootSource::Gyro => false,
            RootSource::Auto => {
                let s = &self.sensors[i];
                let dropped = (s.ever_missing_axes | missing) & !s.absent_axes;
                self.cfg.roots_from_filter()
                    && dropped == 0
                    && (s.absent_axes == 0 || (self.rigid[i] == 0 && self.child_joints[i] == 0))
            }
        }
    }

    /// Composed world orientation of segment `i` (segment → world): the root's orientation
    /// composed down the path with the joint rotations, O(depth).
    fn segment_abs(&self, i: usize) -> UnitQuaternion<f32> {
        self.segment_abs_at(i, None)
    }

    /// [`segment_abs`](Self::segment_abs) with every part carried forward to `t_us` (see
    /// [`Tracker::sensor_quat_at`]); `None`: as of the parts' own latest samples.
    fn segment_abs_at(&self, i: usize, t_us: Option<u64>) -> UnitQuaternion<f32> {
        if self.chain.parent_joint(i).is_none() {
            return self.root_rotation_at(i, t_us);
        }
        let mut path = [0u8; MAX_LINKS];
        let mut len = 0;
        let mut seg = i;
        while let Some(j) = self.chain.parent_joint(seg) {
            if len == MAX_LINKS {
                break;
            }
            // j < MAX_LINKS fits in u8.
            path[len] = j as u8;
            len += 1;
            seg = self.chain.joints()[j].parent;
        }
        let mut q = self.root_rotation_at(seg, t_us);
        for &j in path[..len].iter().rev() {
            let j = usize::from(j);
            q *= if self.joints[j].ready {
                self.joint_rotation_at(j, t_us)
            } else {
                self.joint_rotation_from_state(j, &q)
            };
        }
        q
    }

    /// How far (s) the state of `sensor`'s latest sample may be carried forward to `t_us`: the
    /// time since that sample when it is within 1.5 of the sensor's latest sample interval (the
    /// offset between modules sampling on their own clocks), else 0 (no time, a gap, or a
    /// sensor that stopped: its state is held).
    fn carry_s(&self, sensor: usize, t_us: Option<u64>) -> f32 {
        let s = &self.sensors[sensor];
        match (t_us, s.last_t_us, s.prev) {
            (Some(t), Some(last), Some((prev, _))) if t > last && last > prev => {
                let dt = (t - last) as f32 * 1e-6;
                if dt <= 1.5 * ((last - prev) as f32 * 1e-6) {
                    dt
                } else {
                    0.0
                }
            }
            _ => 0.0,
        }
    }

    /// [`root_rotation`](Self::root_rotation) carried forward to `t_us` with the root's latest
    /// rate (segment frame; a filter's bias estimate removed when the filter is the source).
    fn root_rotation_at(&self, i: usize, t_us: Option<u64>) -> UnitQuaternion<f32> {
        let q = self.root_rotation(i);
        let dt = self.carry_s(i, t_us);
        if dt == 0.0 {
            return q;
        }
        let s = &self.sensors[i];
        let mut w = s.w_seg;
        if let (Some(o), true) = (&s.ori, self.root_uses_filter(i)) {
            w -= self.chain.segments()[i].mount * Vector3::from(o.bias_rad_s);
        }
        q * exp_map(&(w * dt))
    }

    /// Joint `j`'s rotation carried forward from its child's latest sample to `t_us` with the
    /// latest relative rate of the differential methods (planar, fused, spatial); the
    /// filter-based methods are not carried.
    fn joint_rotation_at(&self, j: usize, t_us: Option<u64>) -> UnitQuaternion<f32> {
        let base = self.joint_rotation_now(j);
        let st = &self.joints[j];
        let dt = self.carry_s(self.chain.joints()[j].child, t_us);
        if !st.ready || dt == 0.0 {
            return base;
        }
        match st.active {
            ActiveMethod::ThesisPlanar | ActiveMethod::Fused => match st.planar.latest_rate_rad_s()
            {
                Some(r) => base * axis_angle(&st.planar.axis_child, r * dt),
                None => base,
            },
            ActiveMethod::ThesisSpatial | ActiveMethod::FusedSpatial => {
                match st.spatial.latest_relative_rate_rad_s() {
                    Some(w) => base * exp_map(&(w * dt)),
                    None => base,
                }
            }
            ActiveMethod::Orientation | ActiveMethod::Constrained => base,
        }
    }

    /// World orientation of every segment and rotation of every joint, O(n).
    fn all_rotations(
        &self,
    ) -> (
        [UnitQuaternion<f32>; MAX_LINKS],
        [UnitQuaternion<f32>; MAX_LINKS],
    ) {
        self.all_rotations_at(None)
    }

    /// [`all_rotations`](Self::all_rotations) with every part carried forward to `t_us` (see
    /// [`Tracker::sensor_quat_at`]).
    fn all_rotations_at(
        &self,
        t_us: Option<u64>,
    ) -> (
        [UnitQuaternion<f32>; MAX_LINKS],
        [UnitQuaternion<f32>; MAX_LINKS],
    ) {
        let mut abs = [UnitQuaternion::identity(); MAX_LINKS];
        let mut rel = [UnitQuaternion::identity(); MAX_LINKS];
        for (i, a) in abs.iter_mut().enumerate().take(self.chain.segment_count()) {
            if self.chain.is_root(i) {
                *a = self.root_rotation_at(i, t_us);
            }
        }
        for j in self.chain.joint_order() {
            let joint = &self.chain.joints()[j];
            rel[j] = if self.joints[j].ready {
                self.joint_rotation_at(j, t_us)
            } else {
                self.joint_rotation_from_state(j, &abs[joint.parent])
            };
            abs[joint.child] = abs[joint.parent] * rel[j];
        }
        (abs, rel)
    }

    /// Declares sensor `sensor`'s orientation now (sensor → world, `[w, x, y, z]`). The sensor
    /// counts as started; joints touching it restart from `R_pc = R_pᵀ·R_c` with hinge angle 0.
    /// (A root whose orientation comes from its filter keeps following the filter.)
    pub fn set_sensor_orientation(
        &mut self,
        sensor: usize,
        q_ws: [f32; 4],
    ) -> Result<(), TrackerError> {
        self.check_sensor(sensor)?;
        let q = unit_from_array(q_ws)?;
        let mount = self.chain.segments()[sensor].mount;
        let st = &mut self.sensors[sensor];
        st.own = SpatialJoint::new(q * mount.inverse());
        st.own.restart(&st.w_seg, &Vector3::zeros());
        st.own_stale = false;
        st.started = true;
        st.yaw_assumed = false;
        for j in 0..self.chain.joint_count() {
            let joint = &self.chain.joints()[j];
            if joint.parent == sensor || joint.child == sensor {
                let (p, c) = (joint.parent, joint.child);
                if self.sensors[p].started && self.sensors[c].started {
                    let q_pc = self.sensors[p].own.q_pc.inverse() * self.sensors[c].own.q_pc;
                    self.declare_relation(j, q_pc, 0.0);
                }
            }
        }
        Ok(())
    }

    /// Declares joint `joint`'s angles now.
    ///
    /// - Hinge (known axis): the joint keeps its current rotation and its zero pose moves so
    ///   that the angle reads `angle_rad` (the rotation comes from the sensors, the angle's
    ///   origin only from a declaration). A hinge whose axis is unknown has no angle to declare:
    ///   [`TrackerError::AnglesDoNotFit`].
    /// - Spherical: the joint rotation becomes `Rz(yaw)·Ry(pitch)·Rx(roll)`, and the child
    ///   sensor's own orientation is re-based on its parent so the declared relation holds.
    pub fn set_joint_angles(
        &mut self,
        joint: usize,
        angles: JointAngles,
    ) -> Result<(), TrackerError> {
        self.check_joint(joint)?;
        let spec = &self.chain.joints()[joint];
        let bad = TrackerError::AnglesDoNotFit { joint };
        let (p, c) = (spec.parent, spec.child);
        let q_pc = match (spec.kind, angles) {
            (Kind::Hinge { axis: Some(_) }, JointAngles::Hinge { angle_rad }) => {
                if !angle_rad.is_finite() {
                    return Err(bad);
                }
                // Re-label: the rotation stays, the zero pose moves.
                let cur = self.joint_rotation_now(joint);
                self.declare_relation(joint, cur, angle_rad);
                return Ok(());
            }
            (
                Kind::Spherical,
                JointAngles::Spherical {
                    roll_rad,
                    pitch_rad,
                    yaw_rad,
                },
            ) => {
                if !(roll_rad.is_finite() && pitch_rad.is_finite() && yaw_rad.is_finite()) {
                    return Err(bad);
                }
                from_euler_zyx(roll_rad, pitch_rad, yaw_rad)
            }
            _ => return Err(bad),
        };
        self.declare_relation(joint, q_pc, 0.0);
        // Keep a running child's own integrator consistent with the declared relation (a child
        // that has not started will start from the composed pose).
        if self.sensors[c].started {
            let w = self.sensors[c].w_seg;
            self.sensors[c].own = SpatialJoint::new(self.segment_abs(p) * q_pc);
            self.sensors[c].own.restart(&w, &Vector3::zeros());
        }
        Ok(())
    }

    /// Declares joint `joint`'s angles at the start pose, where a gravity start
    /// ([`StartPose::Gravity`]) otherwise puts the zero (a robot arm that starts in a home pose
    /// other than its zero pose, a knee that starts flexed): a hinge's angle then reads
    /// `angle_rad` there, and a spherical joint's rotation `Rz(yaw)·Ry(pitch)·Rx(roll)` there,
    /// its angles those of that rotation followed by the rotation since. Only the angles'
    /// origin moves, not the estimated rotations (sensor orientations and poses are unchanged).
    /// Kept across the restart in the start rest (`settle_window_s`); a hinge whose axis is
    /// set later reads its angle from the same origin. Declare it before the joint starts
    /// (before its sensors' first samples): [`TrackerError::JointStarted`] after. No effect
    /// with [`StartPose::Identity`] or a declared relation, whose angles are those of `R_pc`
    /// itself.
    pub fn set_start_angles(
        &mut self,
        joint: usize,
        angles: JointAngles,
    ) -> Result<(), TrackerError> {
        self.check_joint(joint)?;
        let bad = TrackerError::AnglesDoNotFit { joint };
        let kind = self.chain.joints()[joint].kind;
        let st = &mut self.joints[joint];
        if st.ready {
            return Err(TrackerError::JointStarted { joint });
        }
        match (kind, angles) {
            (Kind::Hinge { axis }, JointAngles::Hinge { angle_rad }) if angle_rad.is_finite() => {
                st.start_angle_rad = angle_rad;
                if axis.is_some() && matches!(self.cfg.start, StartPose::Gravity { .. }) {
                    // Until it starts, the joint holds its start value: the declared one.
                    self.set_relation(joint, UnitQuaternion::identity(), angle_rad);
                }
            }
            (
                Kind::Spherical,
                JointAngles::Spherical {
                    roll_rad,
                    pitch_rad,
                    yaw_rad,
                },
            ) if roll_rad.is_finite() && pitch_rad.is_finite() && yaw_rad.is_finite() => {
                st.start_rot = from_euler_zyx(roll_rad, pitch_rad, yaw_rad);
            }
            _ => return Err(bad),
        }
        Ok(())
    }

    /// Sets (or replaces) hinge `joint`'s axis, unit or not, in the child segment frame — e.g.
    /// from [`crate::calib::hinge`] (`mount_child · axis_child_sensor`). The joint keeps its
    /// current rotation and zero pose; the angle becomes the twist about the new axis, and the
    /// joint's method is resolved again for a hinge with an axis. The parent-side axis follows
    /// from the zero pose (`R_zero·axis`); when the zero pose's relative yaw is only assumed (a
    /// gravity start), prefer [`set_hinge_axes`](Self::set_hinge_axes) with both sides.
    pub fn set_hinge_axis(&mut self, joint: usize, axis: [f32; 3]) -> Result<(), TrackerError> {
        self.set_hinge_axes(joint, axis, None)
    }

    /// [`set_hinge_axis`](Self::set_hinge_axis) with the parent-side axis too (parent segment
    /// frame, `mount_parent · axis_parent_sensor` from [`crate::calib::hinge`]). The planar
    /// differential method then uses the calibrated axis on both sides, whatever the start
    /// relation; the zero pose is turned minimally so that `R_zero·axis_child = axis_parent`.
    /// The pair is used as given: its relative sign must be right (the calibration's
    /// axial-rate correlation, or [`crate::calib::hinge::HingeAxisFit::resolve_sign_with_rotation`]
    /// with a trusted relative orientation) — a wrong sign makes the planar rate a sum.
    pub fn set_hinge_axes(
        &mut self,
        joint: usize,
        axis: [f32; 3],
        axis_parent: Option<[f32; 3]>,
    ) -> Result<(), TrackerError> {
        self.set_hinge_axes_with(joint, axis, axis_parent, None)
    }

    /// [`set_hinge_axes`](Self::set_hinge_axes) for a hinge that keeps its known child axis
    /// `axis` (child segment frame, e.g. declared in the chain) while its parent side
    /// `axis_parent` (parent segment frame) was fitted together with another child axis,
    /// `fit_child` (child segment frame, signed like `axis`; [`crate::calib::hinge`] gives both
    /// sides of one fit). Pairing `axis` with `axis_parent` directly would swing the zero pose by
    /// the angle between `axis` and `fit_child`; instead the zero pose is turned minimally so
    /// that it maps `fit_child` onto `axis_parent` (the fitted pair fixes the relation the start
    /// pose only assumed, such as the relative heading), and the parent-side axis of the joint
    /// is the zero pose's image of `axis`. That is done where the gravity start takes the start
    /// relation; from then on (a declared start angle, a later restart) the joint keeps that
    /// image as its calibrated parent side. With `fit_child == axis` this is `set_hinge_axes`.
    pub fn set_hinge_axes_fitted(
        &mut self,
        joint: usize,
        axis: [f32; 3],
        axis_parent: [f32; 3],
        fit_child: [f32; 3],
    ) -> Result<(), TrackerError> {
        self.set_hinge_axes_with(joint, axis, Some(axis_parent), Some(fit_child))
    }

    fn set_hinge_axes_with(
        &mut self,
        joint: usize,
        axis: [f32; 3],
        axis_parent: Option<[f32; 3]>,
        fit_child: Option<[f32; 3]>,
    ) -> Result<(), TrackerError> {
        self.check_joint(joint)?;
        let unit = |v: Option<[f32; 3]>| match v {
            None => Ok(None),
            Some(v) => {
                let v = Vector3::from(v);
                let n = v.norm();
                if !n.is_finite() || n < crate::chain::MIN_AXIS_NORM {
                    return Err(TrackerError::BadAxis { joint });
                }
                Ok(Some(v / n))
            }
        };
        let ap = unit(axis_parent)?;
        let fit_child = unit(fit_child)?;
        let bad = TrackerError::BadAxis { joint };
        let axis_was_unknown =
            matches!(self.chain.joints()[joint].kind, Kind::Hinge { axis: None });
        self.chain.set_hinge_axis(joint, axis).map_err(|_| bad)?;
        let spec = &self.chain.joints()[joint];
        let Kind::Hinge { axis: Some(a) } = spec.kind else {
            return Err(bad);
        };
        let method = spec.method.unwrap_or(self.cfg.default_method);
        let Some(active) = resolve_method(method, spec.kind) else {
            return Err(bad);
        };
        let (p, c) = (spec.parent, spec.child);
        let cur = self.joint_rotation_now(joint);
        let st = &self.joints[joint];
        let mut angle = twist_angle(&(st.q_zero.inverse() * cur), &a);
        if axis_was_unknown && !st.declared && matches!(self.cfg.start, StartPose::Gravity { .. }) {
            // The zero pose was the start pose, which has the declared start angle.
            angle += st.start_angle_rad;
        }
        let was_ready = st.ready;
        if active.needs_filters() {
            self.sensors[p].filtered = true;
            self.sensors[c].filtered = true;
        }
        let st = &mut self.joints[joint];
        st.active = active;
        st.flags.set(JointFlags::AXIS_UNKNOWN, false);
        self.joints[joint].axis_parent = ap;
        self.joints[joint].axis_child_fit = fit_child;
        self.set_relation(joint, cur, angle);
        if was_ready {
            self.make_ready(joint);
        }
        Ok(())
    }

    /// Sets sensor `sensor`'s gyro correction, rows of a 3×3 matrix `A` applied as `ω ← A·ω`
    /// in the sensor frame before anything else (the filter included): the thesis's single-axis
    /// `k·M` ([`crate::calib::single_axis::SingleAxisCorrection::matrix3`]), a gyro scale
    /// (`c·I` from [`crate::calib::alignment::RotationFit::scale`], whose rotation belongs in the
    /// chain's `mount`), or a general fit. `None` removes it.
    pub fn set_gyro_correction(
        &mut self,
        sensor: usize,
        rows: Option<[[f32; 3]; 3]>,
    ) -> Result<(), TrackerError> {
        self.check_sensor(sensor)?;
        let m = match rows {
            None => None,
            Some(r) => {
                if r.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(TrackerError::BadCorrection { sensor });
                }
                Some(Matrix3::from_row_slice(&[
                    r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
                ]))
            }
        };
        self.sensors[sensor].correction = m;
        Ok(())
    }

    /// Declares which gyro axes sensor `sensor` has, `[x, y, z]` (default all three; the thesis
    /// module's LPR503AL has no z). Its orientation filter then treats an absent axis as
    /// [`OriParams::gyr_axes_present`] describes (no dropout, rate and bias 0), and a root with
    /// such a part can take its orientation from the filter ([`RootSource::Auto`]). Methods that
    /// need a full 3-D orientation on both sides of a joint still need three axes. Rebuilds the
    /// sensor's filter: declare the axes before its first sample.
    pub fn set_gyro_axes(&mut self, sensor: usize, present: [bool; 3]) -> Result<(), TrackerError> {
        self.check_sensor(sensor)?;
        let params = OriParams {
            gyr_axes_present: present,
            ..self.cfg.filter
        };
        let s = &mut self.sensors[sensor];
        s.absent_axes = absent_bits(present);
        s.filter = OriFilter::new(params);
        s.ori = None;
        Ok(())
    }

    /// Joint `j`'s rotation now (`j` must exist).
    fn joint_rotation_now(&self, j: usize) -> UnitQuaternion<f32> {
        let st = &self.joints[j];
        if st.ready || st.declared || !matches!(self.cfg.start, StartPose::Gravity { .. }) {
            return st.rel;
        }
        let p = self.chain.joints()[j].parent;
        self.joint_rotation_from_state(j, &self.segment_abs(p))
    }

    fn hinge_angle(&self, j: usize, t_us: Option<u64>) -> Option<f32> {
        let joint = self.chain.joint(j)?;
        let st = &self.joints[j];
        match joint.kind {
            Kind::Hinge { axis: Some(a) } => Some(match st.active {
                ActiveMethod::ThesisPlanar | ActiveMethod::Fused => {
                    let dt = self.carry_s(joint.child, t_us);
                    match st.planar.latest_rate_rad_s() {
                        Some(r) if st.ready && dt > 0.0 => st.planar.angle_rad + r * dt,
                        _ => st.planar.angle_rad,
                    }
                }
                _ => twist_angle(&(st.q_zero.inverse() * self.joint_rotation_now(j)), &a),
            }),
            Kind::Hinge { axis: None } => Some(f32::NAN),
            Kind::Spherical => None,
        }
    }

    /// Sensor `i`'s orientation at `t_us`, sensor → world, `[w, x, y, z]`.
    ///
    /// [`sensor_quat`](Self::sensor_quat) is as of the latest samples of the sensors it is built
    /// from; on a network whose modules sample on their own clocks, an output row's time is
    /// another module's sample time, up to one period later. Here every part is carried forward
    /// from its own latest sample to `t_us` with its latest rate: a root with its own rate, a
    /// joint of the differential methods (planar, fused, spatial) with its relative rate, each
    /// only within 1.5 of its sensor's latest sample interval (after a gap, or for a sensor that
    /// stopped, the state is held). The filter-based joint methods are not carried. At a time
    /// no later than the samples involved it is `sensor_quat`.
    pub fn sensor_quat_at(&self, i: usize, t_us: u64) -> Option<[f32; 4]> {
        // A root sampled at `t_us` (or later) has nothing to carry: the common case, first.
        let current = self
            .sensors
            .get(i)
            .is_some_and(|s| s.last_t_us.is_some_and(|l| l >= t_us));
        if current && self.chain.is_root(i) {
            return self.sensor_quat(i);
        }
        let seg = self.chain.segment(i)?;
        Some(to_array(&(self.segment_abs_at(i, Some(t_us)) * seg.mount)))
    }

    /// Sensor `i`'s part of an output row at `t_us`: [`sensor_quat_at`](Self::sensor_quat_at),
    /// [`sensor_quat_6d_at`](Self::sensor_quat_6d_at) (both NaN until the sensor has started)
    /// and [`sensor_flags`](Self::sensor_flags) in one call, the row writer's per-sensor
    /// question (one lookup instead of four). `None` for an unknown sensor.
    #[inline]
    pub fn sensor_row_at(&self, i: usize, t_us: u64) -> Option<SensorRow> {
        // The common case first, inlined into the row writer: a root with the identity mount
        // on its filter, sampled at `t_us` (or later). Its row is the filter's two
        // orientations, as the general path below gives them (`sensor_quat`'s identity-mount
        // shortcut, `sensor_quat_6d_at` at `dt = 0`).
        if let Some(row) = self.sensor_row_current_root(i, t_us) {
            return Some(row);
        }
        self.sensor_row_at_general(i, t_us, None)
    }

    /// [`sensor_row_at`](Self::sensor_row_at) for a started root `i` with the identity mount
    /// whose orientation is its filter's (unit within `sensor_quat`'s tolerance), sampled at
    /// `t_us` or later; `None` for every other case.
    #[inline]
    fn sensor_row_current_root(&self, i: usize, t_us: u64) -> Option<SensorRow> {
        let s = self.sensors.get(i)?;
        let o = s.ori.as_ref()?;
        // (`is_root` also says `i` is a segment.)
        let fast = s.started
            && (self.mount_identity >> i) & 1 != 0
            && s.last_t_us.is_some_and(|l| l >= t_us)
            && self.chain.is_root(i)
            && self.root_uses_filter(i);
        if !fast {
            return None;
        }
        let n2 = o.quat.iter().map(|v| v * v).sum::<f32>();
        (f32::abs(n2 - 1.0) < 1e-3).then_some(SensorRow {
            quat: o.quat,
            quat_6d: o.quat_6d,
            flags: s.flags,
        })
    }

    /// [`sensor_row_at`](Self::sensor_row_at) of every sensor `i` in order, handed to
    /// `f(i, row)`: the row writer's question for a whole row. On a chain with joints the
    /// segments' orientations at `t_us` are composed once, down the chain (O(n)), instead of
    /// from the root for each sensor (O(n·depth)); the rows are the same.
    #[inline]
    pub fn sensor_rows_at(&self, t_us: u64, mut f: impl FnMut(usize, SensorRow)) {
        let n = self.sensor_count();
        if self.chain.joint_count() == 0 {
            for i in 0..n {
                if let Some(row) = self.sensor_row_at(i, t_us) {
                    f(i, row);
                }
            }
            return;
        }
        let mut abs = None;
        for i in 0..n {
            let row = match self.sensor_row_current_root(i, t_us) {
                Some(row) => Some(row),
                None => {
                    let abs = abs.get_or_insert_with(|| self.all_rotations_at(Some(t_us)).0);
                    self.sensor_row_at_general(i, t_us, Some(&abs[..]))
                }
            };
            if let Some(row) = row {
                f(i, row);
            }
        }
    }

    /// [`sensor_row_at`](Self::sensor_row_at), every case; `abs`: the segments' orientations
    /// at `t_us` when the caller has them (`all_rotations_at`), else composed here.
    fn sensor_row_at_general(
        &self,
        i: usize,
        t_us: u64,
        abs: Option<&[UnitQuaternion<f32>]>,
    ) -> Option<SensorRow> {
        if i >= self.sensor_count() {
            return None;
        }
        let s = self.sensors.get(i)?;
        const NAN4: [f32; 4] = [f32::NAN; 4];
        if !s.started {
            return Some(SensorRow {
                quat: NAN4,
                quat_6d: NAN4,
                flags: s.flags,
            });
        }
        // (The accessors' own "sampled at t_us" fast paths, decided once here: calling
        // `sensor_quat_at` and `sensor_quat_6d_at` instead costs 49 instructions more per
        // module-sample of the replay, callgrind.)
        let current = s.last_t_us.is_some_and(|l| l >= t_us);
        let quat = if current && self.chain.is_root(i) {
            self.sensor_quat(i)
        } else if let Some(abs) = abs {
            // `sensor_quat_at`'s composition, taken from the table.
            self.chain
                .segment(i)
                .map(|seg| to_array(&(abs[i] * seg.mount)))
        } else {
            self.sensor_quat_at(i, t_us)
        };
        let quat_6d = match (&s.ori, current) {
            (Some(o), true) => Some(o.quat_6d),
            (Some(_), false) => self.sensor_quat_6d_at(i, t_us),
            (None, _) => None,
        };
        Some(SensorRow {
            quat: quat.unwrap_or(NAN4),
            quat_6d: quat_6d.unwrap_or(NAN4),
            flags: s.flags,
        })
    }

    /// Sensor `i`'s heading-free (6D) filter orientation at `t_us`, sensor → world: the filter's
    /// `quat_6d` carried forward with the sensor's latest rate, as in
    /// [`sensor_quat_at`](Self::sensor_quat_at). `None` without a filter output.
    pub fn sensor_quat_6d_at(&self, i: usize, t_us: u64) -> Option<[f32; 4]> {
        let o = self.filter_output(i)?;
        let dt = match self.sensors[i].last_t_us {
            Some(l) if l >= t_us => 0.0,
            _ => self.carry_s(i, Some(t_us)),
        };
        if dt == 0.0 {
            return Some(o.quat_6d);
        }
        let w = self.sensors[i].w_sensor - Vector3::from(o.bias_rad_s);
        Some(to_array(&(from_array(&o.quat_6d) * exp_map(&(w * dt)))))
    }

    /// Sensor `i`'s orientation, sensor → world, `[w, x, y, z]`.
    pub fn sensor_quat(&self, i: usize) -> Option<[f32; 4]> {
        let seg = self.chain.segment(i)?;
        if self.mount_identity & (1 << i) != 0 {
            if let (true, Some(o)) = (self.chain.is_root(i), &self.sensors[i].ori) {
                if self.root_uses_filter(i) {
                    // A root on its filter with the identity mount: the filter's orientation,
                    // as `segment_abs · mount` gives it, without the identity products. The
                    // filter keeps it unit (within 1e-4: its first-order renormalisation), so
                    // only a degenerate one goes through `from_array`'s exact normalisation.
                    let n2 = o.quat.iter().map(|v| v * v).sum::<f32>();
                    if f32::abs(n2 - 1.0) < 1e-3 {
                        return Some(o.quat);
                    }
                    return Some(to_array(&from_array(&o.quat)));
                }
            }
            return Some(to_array(&self.segment_abs(i)));
        }
        Some(to_array(&(self.segment_abs(i) * seg.mount)))
    }

    /// Segment `i`'s orientation, segment → world.
    pub fn segment_rotation(&self, i: usize) -> Option<UnitQuaternion<f32>> {
        (i < self.sensor_count()).then(|| self.segment_abs(i))
    }

    /// Segment `i`'s orientation, segment → world, `[w, x, y, z]`.
    pub fn segment_quat(&self, i: usize) -> Option<[f32; 4]> {
        self.segment_rotation(i).map(|q| to_array(&q))
    }

    /// Joint `j`'s rotation `R_pc` (child → parent segment frame).
    pub fn joint_rotation(&self, j: usize) -> Option<UnitQuaternion<f32>> {
        (j < self.joint_count()).then(|| self.joint_rotation_now(j))
    }

    /// Joint `j`'s angles (hinge: rad, `NAN` while the axis is unknown; spherical: Z-Y-X rad).
    pub fn joint_angles(&self, j: usize) -> Option<JointAngles> {
        self.joint_angles_carried(j, None)
    }

    /// Joint `j`'s angles at `t_us`: carried forward from the child's latest sample with the
    /// latest relative rate, as [`sensor_quat_at`](Self::sensor_quat_at) describes.
    pub fn joint_angles_at(&self, j: usize, t_us: u64) -> Option<JointAngles> {
        self.joint_angles_carried(j, Some(t_us))
    }

    fn joint_angles_carried(&self, j: usize, t_us: Option<u64>) -> Option<JointAngles> {
        let joint = self.chain.joint(j)?;
        Some(match joint.kind {
            Kind::Hinge { .. } => JointAngles::Hinge {
                angle_rad: self.hinge_angle(j, t_us)?,
            },
            Kind::Spherical => {
                let r = self.spherical_from_zero(j, &self.joint_rotation_at(j, t_us));
                let (roll_rad, pitch_rad, yaw_rad) = euler_zyx(&r);
                JointAngles::Spherical {
                    roll_rad,
                    pitch_rad,
                    yaw_rad,
                }
            }
        })
    }

    /// The rotation a spherical joint's angles describe: `R_pc` itself when the start relation
    /// was declared or is the identity start, `R_zeroᵀ·R_pc` after a gravity start — the start
    /// pose is the zero pose, as for hinges (the levelled start relation also holds the
    /// sensors' unknown mounting tilts, which would otherwise offset the angles for good).
    fn spherical_from_zero(&self, j: usize, r: &UnitQuaternion<f32>) -> UnitQuaternion<f32> {
        let st = &self.joints[j];
        if st.declared || !matches!(self.cfg.start, StartPose::Gravity { .. }) {
            *r
        } else {
            st.start_rot * st.q_zero.inverse() * r
        }
    }

    /// Joint `j`'s status flags.
    pub fn joint_flags(&self, j: usize) -> Option<JointFlags> {
        let joint = self.chain.joint(j)?;
        let mut f = self.joints[j].flags;
        if let Kind::Spherical = joint.kind {
            let (_, pitch, _) =
                euler_zyx(&self.spherical_from_zero(j, &self.joint_rotation_now(j)));
            let near =
                core::f32::consts::FRAC_PI_2 - pitch.abs() < self.cfg.euler_singular_margin_rad;
            f.set(JointFlags::EULER_SINGULAR, near);
        }
        Some(f)
    }

    /// The method joint `j` runs.
    pub fn joint_method(&self, j: usize) -> Option<ActiveMethod> {
        (j < self.joint_count()).then(|| self.joints[j].active)
    }

    /// Flags of sensor `i`'s latest sample (as returned by [`update`](Self::update)).
    pub fn sensor_flags(&self, i: usize) -> Option<SampleFlags> {
        (i < self.sensor_count()).then(|| self.sensors[i].flags)
    }

    /// Sensor `i`'s latest orientation-filter output, if it runs a filter.
    pub fn filter_output(&self, i: usize) -> Option<&OriOutput> {
        self.sensors
            .get(i)
            .filter(|_| i < self.sensor_count())
            .and_then(|s| s.ori.as_ref())
    }

    /// Sensor `i`'s magnetometer calibration changed (its samples from now on are corrected
    /// differently): its orientation filter forgets the magnetic reference learnt on the old
    /// correction and takes its heading from the next reading
    /// ([`OriFilter::restart_mag_reference`]), or from `from`, what recent corrected readings
    /// said of the field. The 6D orientation, the bias and the joints keep their state. Returns
    /// whether the sensor runs a filter.
    pub fn restart_mag_reference(&mut self, i: usize, from: Option<&MagReference>) -> bool {
        if i >= self.sensor_count() || !self.sensors[i].filtered {
            return false;
        }
        self.sensors[i].filter.restart_mag_reference(from);
        true
    }

    /// Whether sensor `i` has started (has its start orientation and integrates).
    pub fn sensor_started(&self, i: usize) -> bool {
        i < self.sensor_count() && self.sensors[i].started
    }

    /// Time of sensor `i`'s latest sample, µs.
    pub fn sensor_time_us(&self, i: usize) -> Option<u64> {
        self.sensors.get(i).and_then(|s| s.last_t_us)
    }

    /// Pose of every segment origin (segment → world, metres) into `poses[..segment_count]`
    /// (forward kinematics; roots at the world origin).
    pub fn segment_poses(&self, poses: &mut [Pose]) -> Result<(), FkError> {
        let (abs, rel) = self.all_rotations();
        fk::forward(&self.chain, &abs, &rel, poses)
    }

    /// [`segment_poses`](Self::segment_poses) at `t_us`: every root and joint carried forward
    /// from its own latest sample, as [`sensor_quat_at`](Self::sensor_quat_at) describes.
    pub fn segment_poses_at(&self, poses: &mut [Pose], t_us: u64) -> Result<(), FkError> {
        let (abs, rel) = self.all_rotations_at(Some(t_us));
        fk::forward(&self.chain, &abs, &rel, poses)
    }

    /// World position (metres) of segment `i`'s distal end point.
    pub fn end_point_m(&self, i: usize) -> Option<Vector3<f32>> {
        let mut poses = [Pose::identity(); MAX_LINKS];
        let (abs, rel) = self.all_rotations();
        fk::forward(&self.chain, &abs, &rel, &mut poses).ok()?;
        fk::end_point(&self.chain, i, &poses[i])
    }
}

/// `a` wrapped into (−π, π].
fn wrap_pi(a: f32) -> f32 {
    use core::f32::consts::{PI, TAU};
    if !a.is_finite() {
        return 0.0;
    }
    let mut x = libm::fmodf(a, TAU);
    if x > PI {
        x -= TAU;
    } else if x <= -PI {
        x += TAU;
    }
    x
}

/// Whether a sensor-frame axis needs a component that is missing (bit set in `missing`).
fn axis_needs(axis_sensor: &Vector3<f32>, missing: u8) -> bool {
    (0..3).any(|i| missing & (1 << i) != 0 && axis_sensor[i].abs() > 1e-6)
}
