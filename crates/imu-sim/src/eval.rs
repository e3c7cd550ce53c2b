//! Evaluation harness: runs a scenario through the one pipeline (per-module
//! [`imu_core::pipeline::ModulePipeline`], then [`imu_core::tracker::Tracker`]) and compares the
//! estimates with the exact truth.
//!
//! Nothing here processes a signal: the harness only wires the simulator's records into the
//! core's objects, chooses their configuration per method, and scores the output.
//!
//! Methods:
//! - [`Method::Thesis`]: what the thesis did. The gyro bias comes from a static calibration on
//!   the *calibration day* (a separate rest recording of the same modules, [`Day::Calibration`])
//!   and is held fixed; the tracker runs the thesis's differential method from a known start pose
//!   (`R_00 = I`).
//! - [`Method::Best`]: our best configuration. The bias is calibrated on the rest period at the
//!   start of the run itself and tracked at rest afterwards; the tracker runs its `best` method
//!   per joint from a gravity-levelled start.
//!
//! Before the experiment both run the axis calibration the thesis ran before every monitoring
//! session (SEED §6) on a separate recording of the same modules
//! ([`Scenario::calibration_moves`]: each calibration joint turned 0 → 90° → 0 in turn):
//! - thesis: the single-axis correction `k·M` from the peaks of the integrated x and y rates of
//!   the first move about the sensor's x axis (not in exp. 6–7, where the thesis did not use it);
//! - best: a gyro scale per axis, least-squares fitted (`imu_core::calib::alignment`) from the
//!   moves about that axis (integrated rotation vector against 90° about the known joint axis).
//!
//! Both are handed to the tracker with [`Tracker::set_gyro_correction`].
//!
//! In both, the tracker starts when the calibration rest ends ([`Scenario::rest_s`] − 0.5 s,
//! measured on the recording's own clock), and errors are scored on every later sample of the
//! sensor that carries the quantity, against the exact (smooth) trajectory — not the linear
//! reference. A rotation from the start pose ([`Estimate::SegmentFromStart`]) is taken from the
//! pose at the last sample before the motion begins ([`Scenario::rest_s`]), for the estimate and
//! the truth alike: the estimate's very first output would put the noise of one sample into every
//! later one (a magnetometer's heading starts from one reading: `imu9-tumble` seed 4's `best` yaw
//! was 1.29° off at the end of the rest when its first output was the reference).

use core::fmt;

use imu_core::calib::alignment::{AlignmentAccumulator, DEFAULT_MIN_RATIO};
use imu_core::calib::magnetic::{MagCriteria, MagFit, MagModel as FitModel, fit_trimmed};
use imu_core::calib::single_axis::PeakIntegrator;
use imu_core::pipeline::{
    AccModel, Calibration, GyroModel, MagModel, ModulePipeline, PipelineConfig,
};
use imu_core::rest::CalibrationCriteria;
use imu_core::tracker::{JointAngles, JointFlags, StartPose, Tracker, TrackerConfig};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::scenario::{Estimate, EulerAxis, Scenario, Truth};
use crate::sensors::{GyroHardware, ModuleHardware};
use crate::sim::{SimOptions, Simulation};
use crate::trajectory::JointMotion;
use crate::{Day, SimError};

/// Which configuration of the pipeline and tracker is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// The thesis's procedure (calibration-day bias, differential method).
    Thesis,
    /// Our best configuration.
    Best,
}

impl Method {
    /// `"thesis"` or `"best"`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Thesis => "thesis",
            Self::Best => "best",
        }
    }
}

/// Why an evaluation could not run.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum EvalError {
    /// The scenario or simulation is invalid.
    Sim(SimError),
    /// The tracker refused the scenario's chain.
    Tracker {
        /// Scenario name.
        scenario: String,
        /// The tracker's message.
        message: String,
    },
    /// The static calibration of a module was refused.
    Calibration {
        /// Scenario name.
        scenario: String,
        /// Sensor name.
        sensor: String,
        /// The calibrator's message.
        message: String,
    },
    /// A quantity never received an estimate (for example its sensor delivered nothing).
    NoEstimate {
        /// Scenario name.
        scenario: String,
        /// Quantity label.
        quantity: String,
    },
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim(e) => write!(f, "{e}"),
            Self::Tracker { scenario, message } => {
                write!(f, "scenario `{scenario}`: tracker: {message}")
            }
            Self::Calibration {
                scenario,
                sensor,
                message,
            } => {
                write!(
                    f,
                    "scenario `{scenario}`: calibration of sensor `{sensor}` refused: {message}"
                )
            }
            Self::NoEstimate { scenario, quantity } => {
                write!(
                    f,
                    "scenario `{scenario}`: no estimate of `{quantity}` was produced"
                )
            }
        }
    }
}

impl core::error::Error for EvalError {}

impl From<SimError> for EvalError {
    fn from(e: SimError) -> Self {
        Self::Sim(e)
    }
}

/// Result for one quantity of one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct QuantityResult {
    /// Row label.
    pub label: String,
    /// True value at each table time stamp, degrees.
    pub true_deg: Vec<f64>,
    /// Estimate at each table time stamp (the latest estimate at or before it), degrees,
    /// unwrapped to within 180° of the truth (so −189.7 stays −189.7 next to −180).
    pub est_deg: Vec<f64>,
    /// RMSE over the run, degrees.
    pub rmse_deg: f64,
    /// Largest absolute error over the run, degrees.
    pub max_deg: f64,
    /// When the largest error occurred, s (scenario clock).
    pub max_at_s: f64,
    /// Number of scored samples.
    pub samples: usize,
}

/// Result of one scenario under one method.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    /// Scenario name.
    pub scenario: String,
    /// Method.
    pub method: Method,
    /// Table time stamps, s (scenario clock).
    pub table_times_s: Vec<f64>,
    /// Per quantity.
    pub quantities: Vec<QuantityResult>,
    /// RMSE pooled over every quantity and scored sample, degrees.
    pub rmse_deg: f64,
    /// Largest absolute error of any quantity, degrees.
    pub max_deg: f64,
}

/// Pipeline configuration for a module's hardware.
///
/// - thesis: [`PipelineConfig::thesis`] (plain median of 3, fixed bias);
/// - best: [`PipelineConfig::default`] (bias tracked at rest) with the median gated at
///   [`BEST_SPIKE_GATE_RAD_S`], so a reading passes unchanged unless it is a spike (a plain
///   median of 3 delays a rising rate by one sample, up to 0.9° of angle at the robot's speed).
pub fn pipeline_config(hw: &ModuleHardware, method: Method) -> PipelineConfig {
    let base = match method {
        Method::Thesis => PipelineConfig::thesis(),
        Method::Best => PipelineConfig {
            gyro_spike_gate_rad_s: Some(BEST_SPIKE_GATE_RAD_S),
            ..PipelineConfig::default()
        },
    };
    let mut c = PipelineConfig {
        acc_model: AccModel::Lis331dlh(hw.acc_model()),
        ..base
    };
    c.gyro_model = match hw.gyro {
        GyroHardware::Lpr503al(_) => GyroModel::Lpr503al(hw.lpr_model().expect("LPR503AL")),
        GyroHardware::Digital3 { .. } => {
            GyroModel::Digital(hw.digital_gyro_model().expect("digital"))
        }
    };
    c.mag_model = hw.mag_model().map_or(MagModel::None, MagModel::Digital);
    c
}

/// Spike gate of the best configuration's median: 20 °/s in rad/s (the thesis's spikes are
/// ±100 °/s; the robot's rate changes by at most ~3 °/s per 10 ms sample).
pub const BEST_SPIKE_GATE_RAD_S: f32 = 20.0 * core::f32::consts::PI / 180.0;

/// Tracker configuration per method: the tracker's own [`TrackerConfig::thesis`] (differential
/// method, gyro-integrated roots, rectangular rule, identity start) and [`TrackerConfig::best`]
/// started from gravity.
pub fn tracker_config(method: Method) -> TrackerConfig {
    match method {
        Method::Thesis => TrackerConfig::thesis(),
        // The filters at the roots need a levelled start: the thesis modules are mounted z-down.
        Method::Best => TrackerConfig {
            start: StartPose::Gravity { gate: 0.05 },
            ..TrackerConfig::best()
        },
    }
}

/// Length of the calibration-day rest recording, s.
pub const CALIBRATION_DAY_REST_S: f64 = 20.0;

/// The calibration each module gets on the calibration day: a rest recording of
/// [`CALIBRATION_DAY_REST_S`] with the chain held at its start pose.
pub fn calibration_day(
    scenario: &Scenario,
    seed: u64,
    method: Method,
) -> Result<Vec<Calibration>, EvalError> {
    let mut still = scenario.clone();
    for j in &mut still.chain.joints {
        j.motion = JointMotion::Fixed(j.motion.eval(0.0).q_rad);
    }
    let opts = SimOptions {
        seed,
        duration_s: Some(CALIBRATION_DAY_REST_S),
        day: Day::Calibration,
    };
    let mut pipes: Vec<ModulePipeline> = still
        .sensors
        .iter()
        .map(|s| ModulePipeline::new(pipeline_config(&s.hardware, method)))
        .collect();
    for p in &mut pipes {
        p.start_calibration();
    }
    for s in Simulation::new(&still, opts)? {
        // A refused sample changes nothing; the calibration simply has one sample fewer.
        let _ = pipes[s.sensor].process_record(&s.record, s.t_master_us);
    }
    pipes
        .iter_mut()
        .zip(&still.sensors)
        .map(
            |(p, sensor)| match p.finish_calibration(&CalibrationCriteria::default()) {
                Some(Ok(c)) => Ok(Calibration::from(&c)),
                Some(Err(e)) => Err(EvalError::Calibration {
                    scenario: scenario.name.clone(),
                    sensor: sensor.name.clone(),
                    message: e.to_string(),
                }),
                None => Err(EvalError::Calibration {
                    scenario: scenario.name.clone(),
                    sensor: sensor.name.clone(),
                    message: "no calibration was collected".into(),
                }),
            },
        )
        .collect()
}

/// The whole run of `scenario` on the experiment day.
fn experiment_run(scenario: &Scenario, seed: u64) -> Result<Simulation, EvalError> {
    Ok(Simulation::new(
        scenario,
        SimOptions {
            seed,
            duration_s: None,
            day: Day::Experiment,
        },
    )?)
}

/// Most magnetometer readings [`mag_self_calibration`] keeps per module (as a replay's first
/// pass, `imu_io::session::MAG_READINGS_MAX`), evenly thinned.
const MAG_READINGS_MAX: usize = 100_000;

/// What `imu-cli replay` does by default for magnetometers (`--mag-calibration auto`): one pass
/// over the whole run collects each module's clean magnetometer readings and fits hard and soft
/// iron to them ([`fit_trimmed`], [`FitModel::Auto`], default criteria); per module, the
/// accepted fit or `None` (no magnetometer, or refused).
pub fn mag_self_calibration(
    scenario: &Scenario,
    seed: u64,
    config: &dyn Fn(&ModuleHardware) -> PipelineConfig,
) -> Result<Vec<Option<MagFit>>, EvalError> {
    let mut pipes: Vec<ModulePipeline> = scenario
        .sensors
        .iter()
        .map(|s| ModulePipeline::new(config(&s.hardware)))
        .collect();
    if scenario
        .sensors
        .iter()
        .all(|s| s.hardware.mag_model().is_none())
    {
        return Ok(vec![None; pipes.len()]);
    }
    let sim = experiment_run(scenario, seed)?;
    // (values, keep one in `stride`, seen since the last one kept)
    let mut readings: Vec<(Vec<[f32; 3]>, usize, usize)> = vec![(Vec::new(), 1, 0); pipes.len()];
    for s in sim {
        let Ok(clean) = pipes[s.sensor].process_record(&s.record, s.t_master_us) else {
            continue;
        };
        if !clean.mag.iter().all(|v| v.is_finite()) {
            continue;
        }
        let (values, stride, seen) = &mut readings[s.sensor];
        *seen += 1;
        if *seen < *stride {
            continue;
        }
        *seen = 0;
        if values.len() >= MAG_READINGS_MAX {
            let mut k = 0;
            values.retain(|_| {
                k += 1;
                k % 2 == 1
            });
            *stride *= 2;
        }
        values.push(clean.mag);
    }
    Ok(readings
        .iter()
        .map(|(values, _, _)| {
            (!values.is_empty())
                .then(|| fit_trimmed(values, FitModel::Auto, &MagCriteria::default()).ok())
                .flatten()
        })
        .collect())
}

/// Ends the start-of-run bias calibration of every module that is collecting one (the rest is
/// over); a module whose calibration fails names itself in the error.
fn finish_rest_calibration(
    pipes: &mut [ModulePipeline],
    scenario: &Scenario,
) -> Result<(), EvalError> {
    for (p, sensor) in pipes.iter_mut().zip(&scenario.sensors) {
        if let Some(Err(e)) = p.finish_calibration(&CalibrationCriteria::default()) {
            return Err(EvalError::Calibration {
                scenario: scenario.name.clone(),
                sensor: sensor.name.clone(),
                message: e.to_string(),
            });
        }
    }
    Ok(())
}

fn euler(q: &UnitQuaternion<f64>, axis: EulerAxis) -> f64 {
    let (roll, pitch, yaw) = q.euler_angles();
    match axis {
        EulerAxis::Roll => roll,
        EulerAxis::Pitch => pitch,
        EulerAxis::Yaw => yaw,
    }
}

fn quat64(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn quat_f32(q: &UnitQuaternion<f32>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        f64::from(q.w),
        f64::from(q.i),
        f64::from(q.j),
        f64::from(q.k),
    ))
}

/// Wraps an angle difference to `[−π, π)`.
fn wrap(a: f64) -> f64 {
    (a + core::f64::consts::PI).rem_euclid(core::f64::consts::TAU) - core::f64::consts::PI
}

#[derive(Debug, Default, Clone)]
struct Acc {
    sum_sq: f64,
    max: f64,
    max_at_s: f64,
    n: usize,
    /// (t_s, est_rad, true_rad) of the latest scored sample.
    table: Vec<Option<(f64, f64)>>,
    start_est: Option<UnitQuaternion<f64>>,
    start_true: Option<UnitQuaternion<f64>>,
    /// Whether the start poses are taken (a quantity with no from-start side starts at once).
    started: bool,
    /// A from-start quantity's samples before the motion begins, `(estimate, truth, t_s)`:
    /// scored once the start pose (the last of them) is known.
    pending: Vec<(Side, Side, f64)>,
}

/// One side (estimate or truth) of a scored sample: an angle (rad), or a rotation whose Z-Y-X
/// component is taken from the start pose.
#[derive(Debug, Clone, Copy)]
enum Side {
    Angle(f64),
    Rotation(UnitQuaternion<f64>, EulerAxis),
}

impl Acc {
    /// The angle (rad) of `side`: a rotation's component from `start`.
    fn angle(side: Side, start: Option<UnitQuaternion<f64>>) -> f64 {
        match side {
            Side::Angle(a) => a,
            Side::Rotation(r, axis) => euler(&(start.unwrap_or(r).inverse() * r), axis),
        }
    }

    /// Scores one sample: estimate and truth in rad at truth time `t_true_s`.
    fn score(&mut self, est: f64, truth: f64, t_true_s: f64, table_times_s: &[f64]) {
        if !est.is_finite() {
            return;
        }
        let err = wrap(est - truth);
        self.sum_sq += err * err;
        if err.abs() > self.max {
            self.max = err.abs();
            self.max_at_s = t_true_s;
        }
        self.n += 1;
        // Samples after a time stamp never overwrite it (the latest one at or before wins).
        for (k, &tt) in table_times_s.iter().enumerate() {
            if t_true_s <= tt + 1e-9 {
                self.table[k] = Some((truth + err, truth));
            }
        }
    }

    /// Takes the start poses of a from-start quantity — the last pending sample's (the pose
    /// before the motion), else `(est, truth)`'s — and scores the pending samples against them.
    fn start_from(&mut self, est: Side, truth: Side, table_times_s: &[f64]) {
        let (e, t) = self
            .pending
            .last()
            .map_or((est, truth), |&(e, t, _)| (e, t));
        if let Side::Rotation(r, _) = e {
            self.start_est = Some(r);
        }
        if let Side::Rotation(r, _) = t {
            self.start_true = Some(r);
        }
        self.started = true;
        for (e, t, t_s) in core::mem::take(&mut self.pending) {
            self.score_sides(e, t, t_s, table_times_s);
        }
    }

    /// [`score`](Self::score) of a sample's two sides.
    fn score_sides(&mut self, est: Side, truth: Side, t_s: f64, table_times_s: &[f64]) {
        let est = Self::angle(est, self.start_est);
        let truth = Self::angle(truth, self.start_true);
        self.score(est, truth, t_s, table_times_s);
    }
}

/// Known rotation of one calibration move: its start time and, per sensor, the rotation axis in
/// the sensor's nominal frame (`None` when the move does not turn that sensor).
#[derive(Debug, Clone)]
struct CalMove {
    start_s: f64,
    axes: Vec<Option<Vector3<f64>>>,
}

/// Calibration moves of the session `cal` (see [`Scenario::calibration_moves`]) with their
/// known axes, from the pose at the start of each turn.
fn calibration_move_axes(scenario: &Scenario, cal: &Scenario, starts: &[f64]) -> Vec<CalMove> {
    cal.calibration_joints
        .iter()
        .zip(starts)
        .map(|(m, &start_s)| {
            let j = m.joint;
            let links = cal.chain.link_states(start_s);
            let joint = &cal.chain.joints[j];
            let axis_w = links[j].rot * joint.pre_rotation * joint.axis.into_inner();
            let axes = (0..scenario.sensors.len())
                .map(|i| {
                    let seg = scenario.segments.iter().position(|s| s.sensor == i)?;
                    // The nominal sensor frame: segment frame · chain mount (sensor → segment).
                    let sensor_rot = cal.segment_rotation(seg, &links) * cal.segments[seg].mount;
                    // The sensor turns when it sits downstream of the joint.
                    (scenario.sensors[i].placement.link > j).then(|| sensor_rot.inverse() * axis_w)
                })
                .collect();
            CalMove { start_s, axes }
        })
        .collect()
}

/// Runs the axis-calibration session and returns each sensor's gyro correction (rows of `A`,
/// `ω ← A·ω`), or `None` where the method has none for it.
fn axis_calibration(
    scenario: &Scenario,
    seed: u64,
    method: Method,
    config: &dyn Fn(&ModuleHardware) -> PipelineConfig,
    thesis_bias: Option<&[Calibration]>,
) -> Result<Vec<Option<[[f32; 3]; 3]>>, EvalError> {
    let n = scenario.sensors.len();
    // The thesis did not calibrate the axes of the two wrist modules (exp. 6–7, no joints).
    if scenario.calibration_joints.is_empty()
        || (method == Method::Thesis && scenario.joints.is_empty())
    {
        return Ok(vec![None; n]);
    }
    let (cal, starts) = scenario.calibration_moves();
    let moves = calibration_move_axes(scenario, &cal, &starts);
    let quarter = core::f64::consts::FRAC_PI_2;
    let mut pipes: Vec<ModulePipeline> = cal
        .sensors
        .iter()
        .map(|s| ModulePipeline::new(config(&s.hardware)))
        .collect();
    match thesis_bias {
        Some(b) => pipes
            .iter_mut()
            .zip(b)
            .for_each(|(p, c)| p.set_calibration(c)),
        None => pipes.iter_mut().for_each(ModulePipeline::start_calibration),
    }
    // Thesis: the first move about (±) the sensor's x axis; best: every move that turns it.
    let thesis_move: Vec<Option<usize>> = (0..n)
        .map(|i| {
            moves
                .iter()
                .position(|m| m.axes[i].is_some_and(|a| a.x.abs() > 0.98))
        })
        .collect();
    let mut peaks = vec![PeakIntegrator::new(); n];
    // Integrated rotation vectors of the outward (0 → 90°) and return (90° → 0) halves.
    let mut vecs = vec![vec![[Vector3::<f64>::zeros(); 2]; moves.len()]; n];
    let mut last_t: Vec<Option<u64>> = vec![None; n];
    let t0_us = u64::from(cal.timing.master_start_us);
    let mut calibrating = thesis_bias.is_none();
    let start_s = (cal.rest_s - 0.5).max(0.0);
    let opts = SimOptions {
        seed,
        duration_s: None,
        day: Day::Experiment,
    };
    for s in Simulation::new(&cal, opts)? {
        let t_rec_s = s.t_master_us.saturating_sub(t0_us) as f64 * 1e-6;
        if calibrating && t_rec_s >= start_s {
            calibrating = false;
            finish_rest_calibration(&mut pipes, &cal)?;
        }
        let Ok(clean) = pipes[s.sensor].process_record(&s.record, s.t_master_us) else {
            continue;
        };
        let i = s.sensor;
        let dt_s = last_t[i].map_or(0.0, |t| s.t_master_us.saturating_sub(t) as f64 * 1e-6);
        last_t[i] = Some(s.t_master_us);
        if t_rec_s < start_s {
            continue;
        }
        let w = Vector3::from(
            clean
                .gyr_rad_s
                .map(|v| if v.is_finite() { f64::from(v) } else { 0.0 }),
        );
        for (k, m) in moves.iter().enumerate() {
            let rel = t_rec_s - m.start_s;
            if thesis_move[i] == Some(k) && (-0.3..5.5).contains(&rel) {
                peaks[i].update(w.x as f32, w.y as f32, dt_s as f32);
            }
            // Outward half: +90° about the axis; return half: −90°.
            if (-0.3..2.5).contains(&rel) {
                vecs[i][k][0] += w * dt_s;
            } else if (2.5..5.5).contains(&rel) {
                vecs[i][k][1] += w * dt_s;
            }
        }
    }
    Ok((0..n)
        .map(|i| match method {
            Method::Thesis => {
                let k = thesis_move[i]?;
                let sign = moves[k].axes[i]?.x.signum();
                peaks[i]
                    .finish((sign * quarter) as f32)
                    .ok()
                    .map(|c| c.matrix3())
            }
            Method::Best => {
                // One scale per gyro axis, fitted from the moves about that axis (a 2-axis gyro
                // cannot see a move about its z axis; axes without such a move keep scale 1).
                let axes = scenario.sensors[i].hardware.gyro_axes();
                let mut rows = [[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
                let mut any = false;
                for (a, row) in rows.iter_mut().enumerate().take(axes) {
                    let mut acc = AlignmentAccumulator::new();
                    for (k, m) in moves.iter().enumerate() {
                        if let Some(axis) = m.axes[i].filter(|ax| ax[a].abs() > 0.98) {
                            for (half, sign) in [(0, 1.0), (1, -1.0)] {
                                let measured = vecs[i][k][half].map(|v| v as f32);
                                let reference = (axis * (sign * quarter)).map(|v| v as f32);
                                acc.add(measured.into(), reference.into()).ok()?;
                            }
                        }
                    }
                    if acc.is_empty() {
                        continue;
                    }
                    let c = acc.solve_rotation(DEFAULT_MIN_RATIO).ok()?.scale;
                    if c.is_finite() && (0.9..1.1).contains(&c) {
                        row[a] = c;
                        any = true;
                    }
                }
                if !any {
                    return None;
                }
                // In-plane alignment of a 2-axis gyro: the rotation about its z axis that maps the
                // scale-corrected x-y rotation vectors of every measurable move onto the known
                // axes (Kabsch on the x-y components; tilts out of the plane are unobservable).
                if axes == 2 {
                    let mut acc = AlignmentAccumulator::new();
                    for (k, m) in moves.iter().enumerate() {
                        let Some(axis) = m.axes[i].filter(|ax| ax.z.abs() < 0.1) else {
                            continue;
                        };
                        for (half, sign) in [(0, 1.0), (1, -1.0)] {
                            let v = vecs[i][k][half];
                            let measured =
                                [(v.x as f32) * rows[0][0], (v.y as f32) * rows[1][1], 0.0];
                            let r = axis * (sign * quarter);
                            acc.add(measured, [r.x as f32, r.y as f32, 0.0]).ok()?;
                        }
                    }
                    if let Ok(fit) = acc.solve_rotation(DEFAULT_MIN_RATIO)
                        && fit.observed_axes >= 2
                    {
                        let r = fit.rotation.to_rotation_matrix();
                        let m = r.matrix();
                        let sx = rows[0][0];
                        let sy = rows[1][1];
                        rows = [
                            [m[(0, 0)] * sx, m[(0, 1)] * sy, 0.0],
                            [m[(1, 0)] * sx, m[(1, 1)] * sy, 0.0],
                            [0.0, 0.0, 1.0],
                        ];
                    }
                }
                Some(rows)
            }
        })
        .collect())
}

/// Runs `scenario` with simulation seed `seed` under `method` and scores it.
pub fn evaluate(scenario: &Scenario, seed: u64, method: Method) -> Result<EvalResult, EvalError> {
    evaluate_with(scenario, seed, method, &|_| {})
}

/// [`evaluate`] with the pipeline configuration of every module passed through `tweak` first
/// (for studies of one pipeline option; `imu-cli eval` uses [`evaluate`]).
pub fn evaluate_with(
    scenario: &Scenario,
    seed: u64,
    method: Method,
    tweak: &dyn Fn(&mut PipelineConfig),
) -> Result<EvalResult, EvalError> {
    evaluate_configured(scenario, seed, method, tweak, &tracker_config(method))
}

/// [`evaluate_with`] with an explicit tracker configuration (for studies; `imu-cli eval` uses
/// [`evaluate`]).
pub fn evaluate_configured(
    scenario: &Scenario,
    seed: u64,
    method: Method,
    tweak: &dyn Fn(&mut PipelineConfig),
    tracker_cfg: &TrackerConfig,
) -> Result<EvalResult, EvalError> {
    let config = |hw: &ModuleHardware| {
        let mut c = pipeline_config(hw, method);
        tweak(&mut c);
        c
    };
    let chain = scenario.chain_spec()?;
    let mut tracker = Tracker::new(&chain, tracker_cfg).map_err(|e| EvalError::Tracker {
        scenario: scenario.name.clone(),
        message: e.to_string(),
    })?;
    let mut pipes: Vec<ModulePipeline> = scenario
        .sensors
        .iter()
        .map(|s| ModulePipeline::new(config(&s.hardware)))
        .collect();
    let thesis_bias = match method {
        Method::Thesis => Some(calibration_day(scenario, seed, method)?),
        Method::Best => None,
    };
    match &thesis_bias {
        Some(b) => pipes
            .iter_mut()
            .zip(b)
            .for_each(|(p, c)| p.set_calibration(c)),
        None => pipes.iter_mut().for_each(ModulePipeline::start_calibration),
    }
    let corrections = axis_calibration(scenario, seed, method, &config, thesis_bias.as_deref())?;
    // `best`: magnetometers calibrated from the whole run, as a replay does by default.
    if method == Method::Best {
        for (p, fit) in pipes
            .iter_mut()
            .zip(mag_self_calibration(scenario, seed, &config)?)
        {
            if let Some(f) = fit {
                p.set_mag_calibration(f.hard_iron, f.soft_iron);
            }
        }
    }
    for group in &scenario.rigid_groups {
        tracker
            .set_rigid_group(group)
            .map_err(|e| EvalError::Tracker {
                scenario: scenario.name.clone(),
                message: e.to_string(),
            })?;
    }
    for (i, corr) in corrections.into_iter().enumerate() {
        if let Some(seg) = scenario.segments.iter().position(|s| s.sensor == i) {
            // As a session does: the part's absent gyro axes are no dropouts.
            tracker
                .set_gyro_axes(seg, pipes[i].record_gyro_axes())
                .map_err(|e| EvalError::Tracker {
                    scenario: scenario.name.clone(),
                    message: e.to_string(),
                })?;
            tracker
                .set_gyro_correction(seg, corr)
                .map_err(|e| EvalError::Tracker {
                    scenario: scenario.name.clone(),
                    message: e.to_string(),
                })?;
        }
    }
    let seg_of_sensor: Vec<Option<usize>> = (0..scenario.sensors.len())
        .map(|i| scenario.segments.iter().position(|seg| seg.sensor == i))
        .collect();
    // The sensor whose samples score each quantity.
    let scoring_segment: Vec<usize> = scenario
        .quantities
        .iter()
        .map(|q| match q.estimate {
            Estimate::HingeAngle { joint } | Estimate::SphericalEuler { joint, .. } => {
                scenario.joints[joint].child
            }
            Estimate::SegmentFromStart { segment, .. } => segment,
        })
        .collect();
    let n_table = scenario.table_times_s.len();
    let mut accs: Vec<Acc> = scenario
        .quantities
        .iter()
        .map(|_| Acc {
            table: vec![None; n_table],
            ..Acc::default()
        })
        .collect();

    let sim = experiment_run(scenario, seed)?;
    let t0_us = u64::from(scenario.timing.master_start_us);
    let start_s = (scenario.rest_s - 0.5).max(0.0);
    let mut calibrating = method == Method::Best;
    for s in sim {
        let t_rec_s = s.t_master_us.saturating_sub(t0_us) as f64 * 1e-6;
        if calibrating && t_rec_s >= start_s {
            calibrating = false;
            finish_rest_calibration(&mut pipes, scenario)?;
        }
        let Ok(clean) = pipes[s.sensor].process_record(&s.record, s.t_master_us) else {
            continue;
        };
        if t_rec_s < start_s {
            continue;
        }
        let Some(seg) = seg_of_sensor[s.sensor] else {
            continue;
        };
        if tracker.update(seg, &clean).is_err() {
            continue;
        }
        for (qi, q) in scenario.quantities.iter().enumerate() {
            if scoring_segment[qi] != seg {
                continue;
            }
            let acc = &mut accs[qi];
            // A joint whose other sensor has not started holds its start value: not scored.
            let ready = match q.estimate {
                Estimate::HingeAngle { joint } | Estimate::SphericalEuler { joint, .. } => tracker
                    .joint_flags(joint)
                    .is_some_and(|f| !f.contains(JointFlags::NOT_READY)),
                Estimate::SegmentFromStart { segment, .. } => tracker.sensor_started(segment),
            };
            if !ready {
                continue;
            }
            let est = match q.estimate {
                Estimate::HingeAngle { joint } => match tracker.joint_angles(joint) {
                    Some(JointAngles::Hinge { angle_rad }) => Side::Angle(f64::from(angle_rad)),
                    _ => continue,
                },
                Estimate::SphericalEuler { joint, axis } => match tracker.joint_angles(joint) {
                    Some(JointAngles::Spherical {
                        roll_rad,
                        pitch_rad,
                        yaw_rad,
                    }) => Side::Angle(f64::from(match axis {
                        EulerAxis::Roll => roll_rad,
                        EulerAxis::Pitch => pitch_rad,
                        EulerAxis::Yaw => yaw_rad,
                    })),
                    _ => continue,
                },
                Estimate::SegmentFromStart { segment, axis } => {
                    let Some(r) = tracker.segment_rotation(segment) else {
                        continue;
                    };
                    Side::Rotation(quat_f32(&r), axis)
                }
            };
            let truth = match q.truth {
                Truth::Joint { joint, sign } => Side::Angle(s.truth.joint_angles_rad[joint] * sign),
                Truth::SegmentFromStart { axis, .. } => {
                    Side::Rotation(quat64(s.truth.q_world_segment), axis)
                }
            };
            // A rotation from the start pose: the start is the pose just before the motion
            // begins (see the module docs); the samples until then wait for it.
            if !acc.started {
                let from_start =
                    matches!(est, Side::Rotation(..)) || matches!(truth, Side::Rotation(..));
                if from_start && t_rec_s < scenario.rest_s {
                    acc.pending.push((est, truth, s.truth.t_s));
                    continue;
                }
                acc.start_from(est, truth, &scenario.table_times_s);
            }
            acc.score_sides(est, truth, s.truth.t_s, &scenario.table_times_s);
        }
    }
    // A run that ends before its motion: the last sample is the start pose.
    for acc in &mut accs {
        if let (false, Some(&(e, t, _))) = (acc.started, acc.pending.last()) {
            acc.start_from(e, t, &scenario.table_times_s);
        }
    }
    let mut quantities = Vec::new();
    let (mut sum_sq, mut n, mut max) = (0.0, 0usize, 0.0f64);
    for (q, acc) in scenario.quantities.iter().zip(accs) {
        if acc.n == 0 {
            return Err(EvalError::NoEstimate {
                scenario: scenario.name.clone(),
                quantity: q.label.clone(),
            });
        }
        sum_sq += acc.sum_sq;
        n += acc.n;
        max = max.max(acc.max);
        let deg = |v: Option<(f64, f64)>, i: usize| {
            v.map_or(f64::NAN, |p| if i == 0 { p.0 } else { p.1 }.to_degrees())
        };
        quantities.push(QuantityResult {
            label: q.label.clone(),
            true_deg: acc.table.iter().map(|v| deg(*v, 1)).collect(),
            est_deg: acc.table.iter().map(|v| deg(*v, 0)).collect(),
            rmse_deg: (acc.sum_sq / acc.n as f64).sqrt().to_degrees(),
            max_deg: acc.max.to_degrees(),
            max_at_s: acc.max_at_s,
            samples: acc.n,
        });
    }
    Ok(EvalResult {
        scenario: scenario.name.clone(),
        method,
        table_times_s: scenario.table_times_s.clone(),
        quantities,
        rmse_deg: (sum_sq / n.max(1) as f64).sqrt().to_degrees(),
        max_deg: max.to_degrees(),
    })
}
