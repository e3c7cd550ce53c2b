//! The runner: THE one processing path used by `record`, `replay` and the GUI.
//!
//! ```text
//! Source ─ SourceEvent ─► decode (imu-proto FrameDecoder / CAN Assembler)
//!        ─► per-sensor ModulePipeline (sensor model → SI, median, bias, rest)
//!        ─► Tracker (orientations, joint angles, poses)
//!        ─► sinks: estimates CSV (FORMATS §2), MCAP, Tick values for a GUI
//! ```
//!
//! [`Session::feed`] takes one [`SourceEvent`]; [`Session::finish`] flushes. A session is
//! `Send`, holds no thread and never blocks, so a GUI runs it on a worker thread and sends the
//! [`Tick`]s (enable with [`SessionConfig::collect_ticks`], take them with
//! [`Session::drain_ticks`]) through a channel.
//!
//! Sensors: an imu-csv file names them in its header. Raw network data names module `N`
//! `m<N>` unless the chain's segment says `module = N`. Without a chain, every sensor seen in
//! the first [`SessionConfig::discovery_s`] seconds is tracked independently (orientation of
//! each, no joints). A chain that names a sensor the recording lacks is an
//! [`Error::MissingSensor`].
//!
//! Hinges without `axis` (FORMATS §3: "estimated when absent"): see [`AxisEstimation`]. The
//! session pairs the two sensors' clean samples (gyro for `imu_core::calib::hinge`, acc for
//! the relative sign) in bounded memory. Live (the default, [`AxisEstimation::Online`]): angle
//! `NaN` + `JointFlags::AXIS_UNKNOWN` until the estimate is reliable (after ≥ 10 s of motion),
//! then angles; front ends print [`Session::drain_notes`]. Files (`imu-cli replay`): a first
//! [`AxisEstimation::CollectOnly`] pass, [`Session::estimate_hinge_axes`], then the real pass
//! with [`SessionConfig::hinge_axes`] set before the first sample (angles in every row). The
//! axes used go to the MCAP as `hinge-axes` metadata records. A hinge whose child axis is known
//! but not its parent side gets that side from the first pass too (see [`AxisEstimation`]); a
//! calibration file's `axis_parent` gives it directly.
//!
//! Magnetometers: a file's are calibrated by a first pass over it
//! ([`crate::mag_self_calibration`]); a live stream's, with [`SessionConfig::mag_online`], from
//! the motion so far ([`MagOnline`]: the fit is retried until it is accepted, then the
//! sensor's readings are corrected from the next sample on and its filter's heading restarts
//! from the corrected field, and later fits refine it as the readings cover more of the
//! sphere; a note and a `mag-calibration` MCAP metadata record say so each time).
//!
//! Times: samples carry `t_us` on the recording's clock (imu-csv: since the first row; raw:
//! the master clock, unwrapped; CAN: the receive clock, unwrapped). MCAP log times are that
//! clock in ns; raw bytes and frames are logged at the time of the latest record they carried.

use std::collections::{BTreeMap, VecDeque};
use std::io::Write;

use imu_core::calib::CalibError;
use imu_core::calib::hinge::{
    GyroPair, HingeAxisFit, HingeParams, HingeVerdict, estimate_hinge_axes,
};
use imu_core::calib::magnetic::{MagCriteria, MagFit, MagModel, fit_trimmed};
use imu_core::chain::Kind;
use imu_core::fk::Pose;
use imu_core::orientation::MagReference;
use imu_core::pipeline::{ModulePipeline, PipelineConfig, TimeUnwrapper};
use imu_core::tracker::{JointAngles, Tracker, TrackerConfig};
use imu_core::{ImuSample, SampleFlags};
use imu_proto::{Feed, FrameDecoder, ModuleRecord};

use crate::calibration::CalibrationFile;
use crate::chain_toml::{LoadedChain, module_name};
use crate::error::{Error, Result};
use crate::estimates::{EstimateRow, EstimatesWriter, JointColumns};
use crate::imu_csv::{CsvLayout, CsvRow};
use crate::mcap_io::{JointMsg, LinkStatsMsg, McapSink, ModuleStatsMsg, Transform};
use crate::sources::{GroundTruth, Source, SourceEvent, SourceInfo};

/// Session settings.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    /// The chain; `None` = independent sensors.
    pub chain: Option<LoadedChain>,
    /// Calibration (bias, noise, mount, axes; a hinge axis with `axis_parent` is set on the
    /// tracker on both sides).
    pub calibration: Option<CalibrationFile>,
    /// Pipeline configuration for every sensor (raw models: the thesis module by default).
    pub pipeline: PipelineConfig,
    /// Per-module overrides (e.g. the simulator's hardware).
    pub module_pipelines: BTreeMap<u8, PipelineConfig>,
    /// Tracker configuration.
    pub tracker: TrackerConfig,
    /// Seconds of data (on the recording clock) to look at before the sensor set is fixed.
    pub discovery_s: f64,
    /// Keep a [`Tick`] per output row for [`Session::drain_ticks`].
    pub collect_ticks: bool,
    /// Write per-sample raw/filtered MCAP channels (`/imu/*/raw`, `/imu/*/filtered`).
    pub mcap_samples: bool,
    /// Extra entries for the MCAP `imu-chain` metadata record (e.g. `scenario`, `method`).
    pub metadata: BTreeMap<String, String>,
    /// How a hinge whose chain entry has no `axis` gets one (see [`AxisEstimation`]).
    pub axis_estimation: AxisEstimation,
    /// Independent sensors (no joints, no rigid groups) with three gyro axes leave the bias to
    /// their orientation filter as far as it reaches: their pipeline's `LowPass` tracking
    /// becomes [`BiasTracking::FirstRest`](imu_core::pipeline::BiasTracking::FirstRest) with
    /// half the filter's `bias_clip_rad_s` left in the signal (any other tracking is switched
    /// off). Two trackers of one bias fight over it (BROAD 01: 2.43° → 1.95° total RMSE with
    /// the filter alone; BROAD's biases stay within reach, so its replays are unchanged), but a
    /// consumer gyro's bias beyond the filter's clip is never learnt by the filter alone
    /// (`imu9-random` seed 6: 28.5° → 6.4° total RMSE). A rigid group's root integrates its
    /// fused rate and a 2-axis part's filter has no bias estimate in motion, so their tracking
    /// stays as configured. What `imu-cli` does under the `best` method, and the GUI.
    pub lone_bias_from_filter: bool,
    /// Hinge axes known before the stream (by joint name), e.g. from a first pass
    /// ([`AxisEstimation::CollectOnly`] + [`Session::estimate_hinge_axes`]): set on the tracker
    /// before the first sample (both sides, `Tracker::set_hinge_axes`; for a hinge with an
    /// axis, the estimate's `axis_child` replaces it: a parent-side estimate keeps the known
    /// one). Takes precedence over the calibration file's `axis_parent`.
    pub hinge_axes: BTreeMap<String, HingeAxisEstimate>,
    /// Keep every sensor's clean magnetometer readings ([`Session::mag_readings`]) for a
    /// magnetometer calibration over the whole recording (at most [`MAG_READINGS_MAX`] per
    /// sensor, evenly thinned).
    pub collect_mag: bool,
    /// Calibrate magnetometers live, from the readings so far (see [`MagOnline`]); `None`: only
    /// the calibration file's correction applies. What `imu-cli record` and the GUI's live
    /// sources do; a file's replay calibrates from the whole file first instead.
    pub mag_online: Option<MagOnline>,
    /// The program that writes the session's recording: the `tool` entry of the MCAP
    /// `imu-chain` metadata record (`imu-cli`, `imu-gui`; `imu-io` unless a front end names
    /// itself).
    pub tool: String,
}

/// Live magnetometer calibration ([`SessionConfig::mag_online`]): every sensor whose
/// calibration does not correct its magnetometer keeps its clean readings (at most
/// [`MAG_ONLINE_READINGS_MAX`], evenly thinned; as they came from the sensor) and, once it has
/// `min_s` seconds of them, fits hard and soft iron every `retry_s` seconds (the sensors'
/// attempts spread over that interval, so that no one sample pays for all of them)
/// ([`imu_core::calib::magnetic::fit_trimmed`], [`MagModel::Auto`], `criteria`, as
/// `imu-cli replay` does over a whole file). A fit is used only when it also at least halves the
/// relative spread of the field magnitude (`max_residual_ratio`): BROAD's calibrated
/// magnetometers gave fits the criteria accept and that still made the heading worse (9D
/// total RMSE on trials 01 / 06 / 21 / 24 / 28: 2.04 / 3.20 / 3.46 / 1.42 / 4.63° against
/// 1.82 / 3.99 / 4.06 / 1.56 / 2.08° uncorrected), so those are left alone. The first fit used
/// corrects the sensor's readings from its next sample on
/// ([`ModulePipeline::set_mag_calibration`]) and its orientation filter takes the heading
/// from the corrected field ([`Tracker::restart_mag_reference`]): from the mean heading, norm
/// and dip the fit makes of the last [`MAG_HANDOVER_S`] of readings, each rotated with the
/// filter's 6D orientation of its time, so the heading jumps once, to the better one (averaged
/// afresh from the readings after the fit, while the sensor may be turning fast, the distorted
/// BROAD 06 excerpt's first 2 s after the fit had 4.86° RMSE instead of 3.47°). Later fits replace it when they fit the ellipsoid where it fitted
/// the sphere, or when the readings' spread has grown by 0.05 (without a restart: the field
/// moves a little), until an ellipsoid fit to a spread of 0.6 (most of the sphere) ends the
/// calibration. Each fit used goes to [`Session::drain_notes`], to the MCAP output as a
/// `mag-calibration` metadata record, and to [`Session::mag_online_fits`]; until the first,
/// one note per new reason the fit is refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagOnline {
    /// Seconds of a sensor's magnetometer readings before the first attempt.
    pub min_s: f64,
    /// Seconds of readings between attempts.
    pub retry_s: f64,
    /// When a fit is accepted.
    pub criteria: MagCriteria,
    /// An accepted fit is applied only when it takes the relative spread of the field
    /// magnitude to at most this fraction of the uncorrected readings' (`residual_rel /
    /// residual_rel_before`): the readings then show a distortion the fit removes. A
    /// magnetometer that is nearly calibrated already is left as it is, because a fit to the
    /// part of the sphere covered so far, or to a field disturbed somewhere in it, can be worse
    /// than no correction (BROAD: see [`MagOnline`]).
    pub max_residual_ratio: f32,
}

impl Default for MagOnline {
    fn default() -> Self {
        Self {
            min_s: 10.0,
            retry_s: 5.0,
            criteria: MagCriteria::default(),
            max_residual_ratio: 0.5,
        }
    }
}

/// Most readings [`MagOnline`] keeps per sensor (240 kB), so that an attempt costs a few
/// milliseconds however long the stream has run.
pub const MAG_ONLINE_READINGS_MAX: usize = 20_000;

/// A magnetometer calibration [`MagOnline`] made during the stream.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineMagFit {
    /// Sensor name.
    pub sensor: String,
    /// Time of the sample after which the fit applies, s (recording clock).
    pub t_s: f64,
    /// Readings the fit was made from.
    pub readings: usize,
    /// The fit.
    pub fit: MagFit,
    /// It replaced an earlier live fit (readings covering more of the sphere).
    pub refinement: bool,
}

impl OnlineMagFit {
    /// One line for a user.
    pub fn describe(&self) -> String {
        if self.refinement {
            format!(
                "magnetometer of '{}': calibration refined at {:.1} s, {} from the motion so far ({})",
                self.sensor,
                self.t_s,
                crate::mag_self_calibration::fit_model_words(&self.fit),
                crate::mag_self_calibration::fit_summary(&self.fit, self.readings)
            )
        } else {
            format!(
                "magnetometer of '{}': {} at {:.1} s from the motion so far ({}); its heading restarts from the corrected field",
                self.sensor,
                crate::mag_self_calibration::fit_model_words(&self.fit),
                self.t_s,
                crate::mag_self_calibration::fit_summary(&self.fit, self.readings)
            )
        }
    }
}

/// Per sensor, with [`SessionConfig::mag_online`].
#[derive(Debug, Clone, Default)]
struct MagOnlineState {
    readings: MagReadings,
    /// Readings are being collected (the first one set the first attempt's time).
    started: bool,
    next_try_us: u64,
    /// Calibrated (or the calibration file already corrects it): nothing more to do.
    done: bool,
    /// The kind of the last refusal noted (`None` inside: the fit removed too little).
    last_refusal: Option<Option<std::mem::Discriminant<CalibError>>>,
    /// The live fit in use and the inverse of its soft-iron matrix.
    current: Option<(MagFit, [[f32; 3]; 3])>,
    /// Until the first fit: the last [`MAG_HANDOVER_S`] of readings (as from the sensor) with
    /// the filter's 6D orientation then, `(t_us, reading, q6)`, one per
    /// [`MAG_HANDOVER_EVERY_US`] at most — what the fit's corrected field looked like just
    /// before it, so the heading starts from their mean (`MagReference`).
    recent: std::collections::VecDeque<(u64, [f32; 3], [f32; 4])>,
}

/// Seconds of readings (with the orientation) before a first live fit that give its filter
/// the corrected field's heading, norm and dip at once. On the distorted BROAD 06 excerpt
/// (fit at 10 s) 2 / 4 / 10 s gave 4.57 / 4.35 / 3.47° over the 2 s after the fit; on
/// `imu9-random` (fit at 30 s) 20 s gave no more than 10.
pub const MAG_HANDOVER_S: f64 = 10.0;

/// Least time between two of those readings (50 Hz at most: 500 per sensor).
const MAG_HANDOVER_EVERY_US: u64 = 20_000;

/// A refit replaces the live fit in use when it fits the ellipsoid where that one fitted only
/// the sphere, or when the readings' spread has grown by this much.
const MAG_ONLINE_SPREAD_STEP: f32 = 0.05;

/// A live ellipsoid fit to readings of this spread (most of the sphere) is final.
const MAG_ONLINE_COMPLETE_SPREAD: f32 = 0.6;

fn mat3_vec(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f32; 3] {
    core::array::from_fn(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
}

/// The inverse of `m`, if it has a finite one.
fn mat3_inverse(m: &[[f32; 3]; 3]) -> Option<[[f32; 3]; 3]> {
    let a = nalgebra::Matrix3::from_fn(|r, c| f64::from(m[r][c]));
    let inv = a.try_inverse()?;
    let out: [[f32; 3]; 3] = core::array::from_fn(|r| core::array::from_fn(|c| inv[(r, c)] as f32));
    out.iter().flatten().all(|v| v.is_finite()).then_some(out)
}

/// Most magnetometer readings [`SessionConfig::collect_mag`] keeps per sensor (1.2 MB): beyond
/// it every other one is dropped and only every second one after is kept, and so on.
pub const MAG_READINGS_MAX: usize = 100_000;

/// Values of a stream kept evenly thinned to stay within a limit: every one at first, then
/// every second, fourth, … (first and last kept).
#[derive(Debug, Clone, PartialEq)]
struct Thinned<T> {
    values: Vec<T>,
    /// Most values kept (0: [`MAG_READINGS_MAX`]).
    max: usize,
    /// Keep one reading in `stride`.
    stride: u32,
    /// Readings seen since the last one kept.
    skipped: u32,
}

impl<T> Default for Thinned<T> {
    fn default() -> Self {
        Self {
            values: Vec::new(),
            max: 0,
            stride: 0,
            skipped: 0,
        }
    }
}

/// Readings kept by [`SessionConfig::collect_mag`], thinned to stay within
/// [`MAG_READINGS_MAX`].
type MagReadings = Thinned<[f32; 3]>;

impl<T> Thinned<T> {
    fn push(&mut self, m: T) {
        self.stride = self.stride.max(1);
        self.skipped += 1;
        if self.skipped < self.stride {
            return;
        }
        self.skipped = 0;
        let max = if self.max == 0 {
            MAG_READINGS_MAX
        } else {
            self.max
        };
        if self.values.len() >= max {
            let mut k = 0;
            self.values.retain(|_| {
                k += 1;
                k % 2 == 1
            });
            self.stride *= 2;
        }
        self.values.push(m);
    }
}

impl SessionConfig {
    /// This configuration for a pass that reads a whole recording ahead of its processing
    /// ([`crate::hinge_first_pass`], [`crate::mag_self_calibration`]): the pipelines only, in
    /// [`AxisEstimation::CollectOnly`] (no tracker, no rows, hinge rate pairs collected), no
    /// ticks, no MCAP samples, no live magnetometer calibration; magnetometer readings
    /// collected when `collect_mag`.
    pub fn first_pass(&self, collect_mag: bool) -> Self {
        let mut first = self.clone();
        first.axis_estimation = AxisEstimation::CollectOnly;
        first.collect_ticks = false;
        first.mcap_samples = false;
        first.collect_mag = collect_mag;
        first.mag_online = None;
        first
    }
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            chain: None,
            calibration: None,
            pipeline: PipelineConfig::default(),
            module_pipelines: BTreeMap::new(),
            tracker: TrackerConfig::default(),
            discovery_s: 1.0,
            collect_ticks: false,
            mcap_samples: true,
            metadata: BTreeMap::new(),
            axis_estimation: AxisEstimation::default(),
            hinge_axes: BTreeMap::new(),
            lone_bias_from_filter: false,
            collect_mag: false,
            mag_online: None,
            tool: "imu-io".to_string(),
        }
    }
}

/// The gyro axes a sensor's samples carry: the sensor model's for a module's raw records, the
/// recording's columns for SI samples (imu-csv), as `pc` says.
fn sensor_gyro_axes(pc: &PipelineConfig, module: Option<u8>) -> [bool; 3] {
    match module {
        Some(_) => pc.record_gyro_axes(),
        None => pc.gyr_axes_present,
    }
}

/// How the session estimates the axis of a hinge the chain declares without `axis`
/// (FORMATS §3: "estimated when absent"), with [`imu_core::calib::hinge`] (Seel's constraint
/// on the two sensors' clean gyro rates and the axis's inclination from their accelerometers,
/// which also help decide the relative sign).
///
/// Until an axis is set the joint reports angle `NaN` with [`JointFlags::AXIS_UNKNOWN`](imu_core::tracker::JointFlags::AXIS_UNKNOWN)
/// (`imu_core::tracker::JointFlags`). **Sign convention**: both axes are flipped together so
/// that the child axis (child segment frame) has its largest-magnitude component positive; the
/// hinge angle is then the right-handed rotation of the child about that axis, zero at the
/// tracker's start pose.
///
/// **Known child axis, unknown parent side.** A hinge whose child axis is declared in the chain
/// (or given by a calibration file without `axis_parent`) has its parent side derived from the
/// start relation, whose relative heading is only assumed under a gravity start (a thigh's and
/// a shank's sensors do not share a heading: on the Movella DOT knee1 log that made the knee
/// angle drift to −297°, against −22…103° with both sides fitted). In a
/// [`AxisEstimation::CollectOnly`] pass such hinges are fitted too: the estimate keeps the
/// known child axis and carries the fit's pair, signed so that its child axis points the known
/// axis's way ([`HingeAxisEstimate::fit_axis_child`]); preset, the pair fixes the start relation
/// and the known axis follows (`Tracker::set_hinge_axes_fitted`). The caller presets it only
/// with a reliable verdict. `Online` estimation leaves such hinges alone (changing the parent
/// side in the middle of a stream would move the angles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxisEstimation {
    /// No estimation: such a hinge reports `NaN`.
    Off,
    /// Live: rate pairs are accumulated (bounded memory, decimated as the buffer fills); once
    /// `min_motion_s` seconds of motion (paired samples with a rate ≥ 0.05 rad/s) are in, the
    /// estimator runs after every further `retry_s` seconds of motion until its verdict is
    /// [`HingeVerdict::Reliable`]; the axes are then set on the tracker and angles are reported
    /// from that sample on (a note goes to [`Session::drain_notes`] and, when writing MCAP, a
    /// `hinge-axes` metadata record).
    Online {
        /// Seconds of motion before the first attempt.
        min_motion_s: f64,
        /// Seconds of motion between attempts.
        retry_s: f64,
    },
    /// First pass of a two-pass replay: accumulate the pairs only (the tracker is not run and
    /// no rows are produced); call [`Session::estimate_hinge_axes`] after [`Session::finish`].
    CollectOnly,
}

impl Default for AxisEstimation {
    fn default() -> Self {
        Self::Online {
            min_motion_s: 10.0,
            retry_s: 5.0,
        }
    }
}

/// An estimated hinge axis pair, in the chain's segment frames, with the estimator's quality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeAxisEstimate {
    /// Unit axis, child segment frame (what the chain's `axis` means).
    pub axis_child: [f32; 3],
    /// Unit axis, parent segment frame.
    pub axis_parent: [f32; 3],
    /// The fit in the sensor frames (verdict, residual, excitation, σ, sign correlation).
    pub fit: HingeAxisFit,
    /// Recording time the estimate was made at, s (end of the data used).
    pub t_s: f64,
    /// `Some`: the hinge's child axis was known (declared in the chain, or from a calibration
    /// file without `axis_parent`) and is kept as `axis_child`; only the parent side is the
    /// fit's, and this is the fit's child axis it pairs with (child segment frame, unit,
    /// signed like the known one; the tracker takes the relation from this pair,
    /// `Tracker::set_hinge_axes_fitted`). `None`: both sides are the fit's.
    pub fit_axis_child: Option<[f32; 3]>,
}

impl HingeAxisEstimate {
    /// With a known child axis ([`fit_axis_child`](Self::fit_axis_child)): the angle between it
    /// and the fit's child axis, degrees.
    pub fn known_child_deviation_deg(&self) -> Option<f32> {
        let f = nalgebra::Vector3::from(self.fit_axis_child?);
        Some(
            f.angle(&nalgebra::Vector3::from(self.axis_child))
                .to_degrees(),
        )
    }

    /// One line for logs: axes, verdict and quality figures.
    pub fn describe(&self) -> String {
        let f = &self.fit;
        let child = match self.known_child_deviation_deg() {
            Some(d) => {
                format!("axis (child segment frame, as given; the fit's is {d:.2} deg from it)")
            }
            None => "axis (child segment frame)".to_string(),
        };
        format!(
            "{child} [{:.4}, {:.4}, {:.4}], parent side [{:.4}, {:.4}, {:.4}]; verdict {:?}: residual {:.3} rad/s of rms rate {:.3} rad/s ({:.1} %), joint rate {:.3} rad/s rms, excitation ratio {:.2e}, axis sigma {:.2}/{:.2} deg, sign correlation gyro {:.2} acc {:.2}, {} pairs",
            self.axis_child[0],
            self.axis_child[1],
            self.axis_child[2],
            self.axis_parent[0],
            self.axis_parent[1],
            self.axis_parent[2],
            f.verdict,
            f.rms_residual_rad_s,
            f.rms_rate_rad_s,
            100.0 * f.rms_residual_rad_s / f.rms_rate_rad_s.max(1e-9),
            f.rms_joint_rate_rad_s,
            f.excitation_ratio,
            f.axis_sigma_rad[0].to_degrees(),
            f.axis_sigma_rad[1].to_degrees(),
            f.sign_correlation,
            f.gravity_sign_correlation,
            f.samples_used,
        )
    }
}

/// Rate pairs of one axis-less hinge (bounded: decimated by 2 whenever full).
#[derive(Debug, Clone)]
struct AxisCollector {
    joint: usize,
    name: String,
    parent_seg: usize,
    child_seg: usize,
    parent_sensor: usize,
    child_sensor: usize,
    /// The hinge's child axis when it is known (child segment frame, unit): only the parent
    /// side is estimated ([`HingeAxisEstimate::fit_axis_child`]).
    known_child: Option<[f32; 3]>,
    pairs: Vec<GyroPair>,
    /// Pairs left out because a gyro axis had no value (2-axis parts have no z).
    incomplete: u64,
    stride: u64,
    seen: u64,
    motion_us: u64,
    last_pair_t_us: Option<u64>,
    next_try_us: u64,
    done: bool,
}

/// Most pairs an [`AxisCollector`] keeps (the estimator's cost is linear in it).
const AXIS_PAIRS_CAP: usize = 12_000;
/// Sensors' samples closer than this (or than half the sample interval) are paired (µs).
const AXIS_PAIR_TOL_US: u64 = 2_000;

impl AxisCollector {
    fn push(&mut self, p: GyroPair, dt_us: u64) {
        let all_finite = p
            .parent_rad_s
            .iter()
            .chain(&p.child_rad_s)
            .all(|v| v.is_finite());
        if !all_finite {
            self.incomplete += 1;
            return;
        }
        let n2 = |v: &[f32; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        let min = HingeParams::default().min_rate_rad_s;
        if n2(&p.parent_rad_s).max(n2(&p.child_rad_s)) < min * min {
            return;
        }
        self.motion_us += dt_us.min(100_000);
        self.seen += 1;
        if self.seen % self.stride != 0 {
            return;
        }
        self.pairs.push(p);
        if self.pairs.len() >= AXIS_PAIRS_CAP {
            let mut i = 0;
            self.pairs.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.stride *= 2;
        }
    }

    fn estimate(
        &self,
        chain: &imu_core::chain::ChainSpec,
        t_s: f64,
    ) -> std::result::Result<HingeAxisEstimate, String> {
        let fit = estimate_hinge_axes(&self.pairs, &HingeParams::default()).map_err(|e| {
            let why = if self.pairs.is_empty() && self.incomplete > 0 {
                // Every pair lacked an axis: a 2-axis gyro on one side or both.
                "; every sample pair lacks a gyro axis (a 2-axis gyro, like the thesis's LPR503AL): the fit needs 3-axis rates on both sides; declare the hinge's `axis` in the chain instead"
            } else {
                ""
            };
            format!("{e} (usable pairs with motion: {}{why})", self.pairs.len())
        })?;
        let mount = |seg: usize| {
            chain
                .segment(seg)
                .map_or(nalgebra::UnitQuaternion::identity(), |s| s.mount)
        };
        let mut ac = mount(self.child_seg) * nalgebra::Vector3::from(fit.axis_child);
        let mut ap = mount(self.parent_seg) * nalgebra::Vector3::from(fit.axis_parent);
        let known = self.known_child.map(nalgebra::Vector3::from);
        // The sign convention (see `AxisEstimation`), or the known child axis's sign.
        let flip = match &known {
            Some(k) => ac.dot(k) < 0.0,
            None => ac[ac.iamax()] < 0.0,
        };
        if flip {
            ac = -ac;
            ap = -ap;
        }
        Ok(HingeAxisEstimate {
            axis_child: known.unwrap_or(ac).into(),
            axis_parent: ap.into(),
            fit,
            t_s,
            fit_axis_child: known.is_some().then(|| ac.into()),
        })
    }
}

/// One sensor's state in a [`Tick`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorTick {
    /// Index into [`Session::sensor_names`].
    pub sensor: usize,
    /// Whether this sensor had a new sample in the tick.
    pub updated: bool,
    /// Latest decoded sample, SI, before filtering.
    pub raw: ImuSample,
    /// Latest pipeline output (median, bias removed; flags incl. `AT_REST`).
    pub clean: ImuSample,
    /// The pipeline's current gyro bias estimate, rad/s.
    pub gyr_bias_rad_s: [f32; 3],
    /// Orientation `[w, x, y, z]`, sensor → world (NaN when untracked).
    pub quat: [f32; 4],
}

/// One joint's state in a [`Tick`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTick {
    /// Joint index in the chain.
    pub joint: usize,
    /// Angles.
    pub angles: JointAngles,
    /// Joint flag bits.
    pub flags: u16,
}

/// Everything known after one output row (channel-friendly: `Clone + Send`).
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Time of the row, s (recording clock).
    pub t_s: f64,
    /// Every sensor.
    pub sensors: Vec<SensorTick>,
    /// Every joint.
    pub joints: Vec<JointTick>,
    /// Segment poses (segment → world; origin in metres), in chain segment order.
    pub poses: Vec<Pose>,
}

/// Per-module link statistics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorStats {
    /// Samples processed.
    pub samples: u64,
    /// Samples lost (sequence gaps and overruns).
    pub drops: u64,
    /// Samples the pipeline or tracker refused (time going backwards, model mismatch).
    pub rejected: u64,
    /// First and last sample time, µs.
    pub t_first_us: Option<u64>,
    /// Last sample time, µs.
    pub t_last_us: Option<u64>,
    /// Largest gap between samples, µs.
    pub max_gap_us: u64,
    /// Gaps: sample intervals longer than twice the running mean interval.
    pub gaps: u64,
    /// Running mean sample interval, µs (exponential, 1/64 per sample).
    pub mean_interval_us: f64,
    /// Why the latest refused sample was refused (the pipeline's or tracker's message).
    pub last_rejection: Option<String>,
}

/// Link statistics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStats {
    /// Serial bytes received.
    pub bytes: u64,
    /// Master frames decoded.
    pub frames: u64,
    /// Frames with a bad CRC.
    pub crc_errors: u64,
    /// All serial decode errors (CRC included).
    pub decode_errors: u64,
    /// CAN frames received.
    pub can_frames: u64,
    /// CAN frames that were not ours or malformed.
    pub can_errors: u64,
    /// The latest decode error, with its byte offset.
    pub last_error: Option<String>,
}

/// The serial link's counters as of one decoded frame: what `/stats` reports with the samples of
/// that frame (a read delivers a chunk of frames, decoded before any of their samples is
/// processed, so the running totals are ahead of the samples).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct LinkCounts {
    bytes: u64,
    frames: u64,
    crc_errors: u64,
    decode_errors: u64,
}

impl LinkCounts {
    fn of(stats: &LinkStats) -> Self {
        Self {
            bytes: stats.bytes,
            frames: stats.frames,
            crc_errors: stats.crc_errors,
            decode_errors: stats.decode_errors,
        }
    }
}

/// How far a pass over a recording has got, for a progress bar ([`Session::feed_all`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassProgress {
    /// Bytes of the recording's file read so far (the file's own bytes, compressed ones for
    /// gzip; [`Source::progress`]).
    pub bytes_read: u64,
    /// The file's length, when known (not for live sources).
    pub total_bytes: Option<u64>,
    /// Stream time reached, seconds from the start of the recording.
    pub stream_s: f64,
}

impl PassProgress {
    /// Where a pass of `session` over `source` stands.
    pub fn of(source: &dyn Source, session: &Session) -> Self {
        let (bytes_read, total_bytes) = source.progress();
        Self {
            bytes_read,
            total_bytes,
            stream_s: session.elapsed_s(),
        }
    }

    /// The fraction of the file done, in [0, 1], when the total is known.
    pub fn fraction(&self) -> Option<f64> {
        self.total_bytes
            .filter(|t| *t > 0)
            .map(|t| (self.bytes_read as f64 / t as f64).clamp(0.0, 1.0))
    }
}

/// Source events between two calls of [`Session::feed_all`]'s progress callback.
pub const PROGRESS_EVERY_EVENTS: u64 = 256;

/// Accumulated BROAD-style orientation errors and joint-angle errors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ErrorTable {
    /// One entry per ground-truth sensor the chain has.
    pub orientation: Vec<OrientationScore>,
    /// One entry per ground-truth joint angle the chain has.
    pub joints: Vec<JointScore>,
    /// Whether `gt.movement` restricted the scoring.
    pub movement_mask: bool,
}

/// One sensor's accumulated orientation errors against its `gt.<sensor>.quat_*` columns.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationScore {
    /// The ground truth's sensor name.
    pub name: String,
    /// Samples scored.
    pub samples: u64,
    /// Σ total², Σ heading², Σ inclination² (rad²) of the BROAD error angles.
    pub sq_sums_rad2: [f64; 3],
    /// Whether the sensor has had no magnetometer reading (no `mag` column, or no value in it
    /// so far), so that its heading has no reference (6D): [`ErrorTable::rows`] scores its
    /// total and heading after removing one constant heading offset, BROAD's 6D definition.
    pub six_d: bool,
    /// The recording's sensor (imu-csv layout index) when it has `mag` columns, whose first
    /// reading ends the 6D scoring.
    mag_sensor: Option<usize>,
    /// While 6D: the error quaternions `q_est ⊗ q_gt⁻¹`, evenly thinned to at most
    /// [`ERROR_SAMPLES_6D_MAX`] (the offset is their mean heading error).
    six_d_errors: Thinned<[f32; 4]>,
}

/// One joint angle's accumulated error against its `gt.<joint>.angle` column.
#[derive(Debug, Clone, PartialEq)]
pub struct JointScore {
    /// The ground truth's column name (`<joint>`, or `<joint>_z` etc. for a spherical joint's
    /// component).
    pub name: String,
    /// Samples scored.
    pub samples: u64,
    /// Σ err² (rad²), each error wrapped to ±π.
    pub sq_sum_rad2: f64,
}

/// Error quaternions kept per 6D sensor for the heading-offset removal of [`ErrorTable`]
/// (evenly thinned beyond: its total and heading RMSE are then over that even subset).
pub const ERROR_SAMPLES_6D_MAX: usize = 50_000;

impl OrientationScore {
    /// An empty score of sensor `name`, 6D until the recording's sensor `mag_sensor` (if any)
    /// gives a magnetometer reading.
    fn new(name: String, mag_sensor: Option<usize>) -> Self {
        Self {
            name,
            samples: 0,
            sq_sums_rad2: [0.0; 3],
            six_d: true,
            mag_sensor,
            six_d_errors: Thinned {
                max: ERROR_SAMPLES_6D_MAX,
                ..Thinned::default()
            },
        }
    }

    /// The sensor's first magnetometer reading: its heading has a reference, so it is scored as
    /// 9D from here on (what was scored before, with no heading reference, is dropped).
    fn mag_seen(&mut self) {
        if self.six_d {
            self.six_d = false;
            self.samples = 0;
            self.sq_sums_rad2 = [0.0; 3];
            self.six_d_errors = Thinned::default();
        }
    }

    /// Scores the estimate `est` against the ground truth `gt` (both `[w, x, y, z]`).
    fn add(&mut self, est: [f32; 4], gt: [f32; 4]) {
        let (t, h, i) = broad_errors(est, gt);
        if self.six_d {
            self.six_d_errors
                .push(error_quat(est, gt).map(|v| v as f32));
        }
        self.samples += 1;
        for (sum, e) in self.sq_sums_rad2.iter_mut().zip([t, h, i]) {
            *sum += e * e;
        }
    }

    /// The 6D (heading-free) total and heading errors: RMS over the kept error quaternions
    /// after removing their circular-mean heading error, in radians.
    fn six_d_rms(&self) -> Option<(f64, f64)> {
        let errs = &self.six_d_errors.values;
        if errs.is_empty() {
            return None;
        }
        // Mean heading error: each as 2·atan2(z, w) with w ≥ 0, averaged on the circle.
        let (mut ss, mut cs) = (0.0f64, 0.0f64);
        for q in errs {
            let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
            let h = 2.0 * (sign * f64::from(q[3])).atan2(sign * f64::from(q[0]));
            ss += h.sin();
            cs += h.cos();
        }
        let half = 0.5 * ss.atan2(cs);
        let (c, s) = (half.cos(), half.sin());
        let (mut t2, mut h2) = (0.0f64, 0.0f64);
        for q in errs {
            let [w, _, _, z] = q.map(f64::from);
            // w and z of Rz(−offset) ⊗ q_err (its x and y hold the inclination, unchanged).
            let (t, h) = total_and_heading(c * w + s * z, c * z - s * w);
            t2 += t * t;
            h2 += h * h;
        }
        let n = errs.len() as f64;
        Some(((t2 / n).sqrt(), (h2 / n).sqrt()))
    }
}

impl JointScore {
    /// Scores the estimate against the ground truth (rad; the difference wrapped to ±π: a yaw
    /// or roll near ±180° is one angle on either side).
    fn add(&mut self, est_rad: f32, gt_rad: f32) {
        let d = (f64::from(est_rad) - f64::from(gt_rad) + std::f64::consts::PI)
            .rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        self.samples += 1;
        self.sq_sum_rad2 += d * d;
    }
}

/// RMS in degrees of `n` squares summing to `sum` (rad²); NaN for none.
fn rms_deg(sum: f64, n: u64) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt().to_degrees()
    }
}

impl ErrorTable {
    /// The 6D entries' names (sensors without magnetometer).
    pub fn six_d_names(&self) -> Vec<&str> {
        self.orientation
            .iter()
            .filter(|o| o.six_d)
            .map(|o| o.name.as_str())
            .collect()
    }

    /// Rows for printing: (quantity, samples, RMSE in degrees). A 6D sensor's total and heading
    /// are after removing one constant heading offset ([`OrientationScore::six_d`]).
    pub fn rows(&self) -> Vec<(String, u64, f64)> {
        let mut out = Vec::new();
        for o in &self.orientation {
            let (n, [t, h, i]) = (o.samples, o.sq_sums_rad2);
            let (total, heading) = if o.six_d {
                o.six_d_rms().map_or((f64::NAN, f64::NAN), |(t, h)| {
                    (t.to_degrees(), h.to_degrees())
                })
            } else {
                (rms_deg(t, n), rms_deg(h, n))
            };
            out.push((format!("{} total", o.name), n, total));
            out.push((format!("{} heading", o.name), n, heading));
            out.push((format!("{} inclination", o.name), n, rms_deg(i, n)));
        }
        for j in &self.joints {
            out.push((
                format!("{} angle", j.name),
                j.samples,
                rms_deg(j.sq_sum_rad2, j.samples),
            ));
        }
        out
    }
}

/// Most ground-truth messages of one queue of [`PendingGroundTruth`] waiting for their samples
/// (normally a frame's worth, ~10 ms; the bound only matters for a sensor no sample of which
/// is processed).
const GT_PENDING_MAX: usize = 4096;

/// An MCAP recording's ground truth ([`SourceEvent::GroundTruth`]) not scored yet. A message
/// is scored once the samples it belongs to are processed: an orientation when its sensor's
/// latest sample has reached its time, joint angles when the first sensor's has, with the
/// sensors not there yet carried forward to it as a CSV row's estimates are (the raw channels
/// of a recording are logged when the master forwards them, after the ground truth of the
/// samples they carry). (Waiting for every sensor instead scored the simulated human arm's
/// joints 0.002–0.004° further from the same run's CSV: the sensors past the time are not
/// carried back.) A message that says it is outside a movement phase is not scored,
/// as an imu-csv row with `gt.movement` 0 is not.
#[derive(Debug, Default)]
struct PendingGroundTruth {
    // (Each queue holds at most `GT_PENDING_MAX` messages.)
    /// By sensor name: `(t_us, [w, x, y, z])`, in time order.
    orientation: BTreeMap<String, VecDeque<(u64, [f32; 4])>>,
    /// `(t_us, [(name, angle_rad)])`, in time order.
    joints: VecDeque<(u64, Vec<(String, f32)>)>,
    /// Whether any ground truth has arrived (then every processed sample looks here).
    any: bool,
}

/// The value a `gt.<name>.angle` column scores ([`gt_joint_target`]): hinge `j`'s angle, or
/// component `component` (0 roll, 1 pitch, 2 yaw) of spherical joint `j`, at `t_us`.
fn joint_value_at(tr: &Tracker, j: usize, component: Option<u8>, t_us: u64) -> Option<f32> {
    match (tr.joint_angles_at(j, t_us)?, component) {
        (JointAngles::Hinge { angle_rad }, None) => Some(angle_rad),
        (
            JointAngles::Spherical {
                roll_rad,
                pitch_rad,
                yaw_rad,
            },
            Some(c),
        ) => [roll_rad, pitch_rad, yaw_rad].get(usize::from(c)).copied(),
        _ => None,
    }
}

/// What a `gt.<name>.angle` column scores: the hinge `name`, or, for `<joint>_x`, `_y` or `_z`
/// of a spherical joint (the simulator's names for its Z-Y-X components), that joint's roll,
/// pitch or yaw (component 0, 1, 2).
fn gt_joint_target(chain: &imu_core::chain::ChainSpec, name: &str) -> Option<(usize, Option<u8>)> {
    if let Some(j) = chain.joint_index(name) {
        return matches!(chain.joints()[j].kind, Kind::Hinge { .. }).then_some((j, None));
    }
    let (base, axis) = name.rsplit_once('_')?;
    let component = match axis {
        "x" => 0,
        "y" => 1,
        "z" => 2,
        _ => return None,
    };
    let j = chain.joint_index(base)?;
    matches!(chain.joints()[j].kind, Kind::Spherical).then_some((j, Some(component)))
}

/// BROAD error angles (rad) of an estimate against ground truth, both `[w, x, y, z]`:
/// `q_err = q_est ⊗ q_gt⁻¹`; total = 2·acos|w|, heading = 2·atan|z/w|,
/// inclination = 2·acos √(w² + z²).
pub fn broad_errors(q_est: [f32; 4], q_gt: [f32; 4]) -> (f64, f64, f64) {
    let [w, _, _, z] = error_quat(q_est, q_gt);
    let (total, heading) = total_and_heading(w, z);
    let inclination = 2.0 * (w * w + z * z).sqrt().min(1.0).acos();
    (total, heading, inclination)
}

/// `q_err = q_est ⊗ q_gt⁻¹` of the two quaternions `[w, x, y, z]`, each normalised first.
fn error_quat(q_est: [f32; 4], q_gt: [f32; 4]) -> [f64; 4] {
    let e = q_est.map(f64::from);
    let g = q_gt.map(f64::from);
    let ng = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + g[3] * g[3]).sqrt();
    let ne = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]).sqrt();
    let (a, b) = (
        e.map(|x| x / ne),
        [g[0] / ng, -g[1] / ng, -g[2] / ng, -g[3] / ng],
    );
    // Hamilton product a ⊗ b.
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// BROAD's total (`2·acos|w|`) and heading (`2·atan|z/w|`) error angles of an error quaternion
/// with scalar `w` and vertical part `z` (rad).
fn total_and_heading(w: f64, z: f64) -> (f64, f64) {
    (2.0 * w.abs().min(1.0).acos(), 2.0 * (z / w).abs().atan())
}

#[derive(Debug, Clone)]
struct SensorState {
    name: String,
    module: Option<u8>,
    pipeline: ModulePipeline,
    pipeline_cfg: PipelineConfig,
    tracker_index: Option<usize>,
    last_raw: ImuSample,
    last_clean: ImuSample,
    last_seq: Option<u8>,
    stats: SensorStats,
    window_samples: u64,
}

/// A decoded unit of input for one sensor.
#[derive(Debug, Clone, Copy)]
enum Input {
    Record(ModuleRecord, u64),
    Si(ImuSample),
}

/// Inputs of one group, whether the group ends a tick, the row time, and the link counters as
/// of the group's frame.
type Group = (Vec<(usize, Input)>, bool, Option<f64>, LinkCounts);

#[derive(Debug)]
enum Phase {
    /// Collecting decoded inputs until the sensor set is known.
    Discovering {
        buffer: VecDeque<Group>,
        t_first_us: Option<u64>,
    },
    Running,
}

/// The runner; see the module doc.
pub struct Session {
    cfg: SessionConfig,
    chain: LoadedChain,
    has_chain: bool,
    source: SourceInfo,
    sensors: Vec<SensorState>,
    by_module: [Option<usize>; 32],
    by_name: BTreeMap<String, usize>,
    tracker: Option<Tracker>,
    /// Chain segment index → sensor index.
    segment_sensor: Vec<usize>,
    phase: Phase,
    decoder: FrameDecoder,
    assembler: imu_proto::can::Assembler,
    serial_clock: TimeUnwrapper,
    can_clock: TimeUnwrapper,
    stats: LinkStats,
    csv: Option<EstimatesWriter<Box<dyn Write + Send>>>,
    pending_csv: Option<Box<dyn Write + Send>>,
    mcap: Option<McapSink>,
    ticks: Vec<Tick>,
    in_tick: Vec<bool>,
    tick_t_us: Option<u64>,
    rows: u64,
    last_t_ns: u64,
    raw_t_ns: u64,
    pending_raw: Vec<Vec<u8>>,
    /// Scratch of [`Session::feed`] for serial bytes, kept to reuse its allocations: the
    /// records of the frames decoded from one event, each frame's end in it, and the
    /// per-sensor inputs made from them.
    serial_records: Vec<ModuleRecord>,
    /// Per decoded frame of the event: the end of its records in `serial_records`, and the link
    /// counters as of that frame.
    serial_frame_ends: Vec<(usize, LinkCounts)>,
    /// The link counters of the frame whose samples are being processed (`/stats`).
    link_at_frame: LinkCounts,
    serial_inputs: Vec<(usize, Input)>,
    first_t_ns: Option<u64>,
    errors: ErrorTable,
    gt_quat_sensor: Vec<Option<usize>>,
    /// Per `gt.<name>.angle` column: the joint it scores and, for a component of a spherical
    /// joint (`<joint>_x`, `_y`, `_z`), which one (0 roll, 1 pitch, 2 yaw).
    gt_joint_index: Vec<Option<(usize, Option<u8>)>>,
    /// An MCAP recording's ground truth waiting for the samples it belongs to.
    gt_pending: PendingGroundTruth,
    csv_layout: Option<CsvLayout>,
    quats: Vec<[f32; 4]>,
    quats_6d: Vec<[f32; 4]>,
    joint_vals: Vec<[f32; 3]>,
    joint_flags: Vec<u16>,
    flags: Vec<u16>,
    poses: Vec<Pose>,
    last_stats_t_ns: u64,
    axis_collectors: Vec<AxisCollector>,
    axis_estimates: Vec<(String, HingeAxisEstimate)>,
    /// Per sensor, with [`SessionConfig::collect_mag`].
    mag_readings: Vec<MagReadings>,
    /// Per sensor, with [`SessionConfig::mag_online`].
    mag_online: Vec<MagOnlineState>,
    mag_online_fits: Vec<OnlineMagFit>,
    notes: Vec<String>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("source", &self.source)
            .field("sensors", &self.sensor_names())
            .field("rows", &self.rows)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// A session for data from `source`. For imu-csv, pass the header layout: the sensor set
    /// is then known at once (and a chain naming a missing sensor fails here).
    pub fn new(
        cfg: SessionConfig,
        source: SourceInfo,
        csv_layout: Option<&CsvLayout>,
    ) -> Result<Self> {
        let has_chain = cfg.chain.is_some();
        // Without a chain file the chain is built from the sensors once they are known
        // (`start`); until then it holds a one-segment chain named `(pending)`.
        let mut chain = match cfg.chain.clone() {
            Some(c) => c,
            None => LoadedChain::independent(&["(pending)".to_string()])?,
        };
        if let (Some(cal), true) = (&cfg.calibration, has_chain) {
            chain = apply_calibration(&chain, cal)?;
        }
        let mut s = Self {
            chain,
            has_chain,
            source,
            sensors: Vec::new(),
            by_module: [None; 32],
            by_name: BTreeMap::new(),
            tracker: None,
            segment_sensor: Vec::new(),
            phase: Phase::Discovering {
                buffer: VecDeque::new(),
                t_first_us: None,
            },
            decoder: FrameDecoder::new(),
            assembler: imu_proto::can::Assembler::default(),
            serial_clock: TimeUnwrapper::new(),
            can_clock: TimeUnwrapper::new(),
            stats: LinkStats::default(),
            csv: None,
            pending_csv: None,
            mcap: None,
            ticks: Vec::new(),
            in_tick: Vec::new(),
            tick_t_us: None,
            rows: 0,
            last_t_ns: 0,
            raw_t_ns: 0,
            pending_raw: Vec::new(),
            serial_records: Vec::new(),
            serial_frame_ends: Vec::new(),
            link_at_frame: LinkCounts::default(),
            serial_inputs: Vec::new(),
            first_t_ns: None,
            errors: ErrorTable::default(),
            gt_quat_sensor: Vec::new(),
            gt_joint_index: Vec::new(),
            gt_pending: PendingGroundTruth::default(),
            csv_layout: csv_layout.cloned(),
            quats: Vec::new(),
            quats_6d: Vec::new(),
            joint_vals: Vec::new(),
            joint_flags: Vec::new(),
            flags: Vec::new(),
            poses: Vec::new(),
            last_stats_t_ns: 0,
            axis_collectors: Vec::new(),
            axis_estimates: Vec::new(),
            mag_readings: Vec::new(),
            mag_online: Vec::new(),
            mag_online_fits: Vec::new(),
            notes: Vec::new(),
            cfg,
        };
        if let Some(layout) = csv_layout {
            for (i, sc) in layout.sensors.iter().enumerate() {
                let mut pc = s.cfg.pipeline;
                pc.gyr_axes_present = sc.gyr.map(|c| c.is_some());
                let idx = s.add_sensor(sc.name.clone(), None, pc);
                debug_assert_eq!(idx, i);
            }
            s.start()?;
        }
        Ok(s)
    }

    /// Writes estimates (FORMATS §2) to `out` from now on. Call before the first row is written
    /// (the header needs the sensor set; it is written when the sensor set is known).
    pub fn set_csv_output(&mut self, out: Box<dyn Write + Send>) -> Result<()> {
        if self.csv.is_some() {
            return Ok(());
        }
        if matches!(self.phase, Phase::Running) {
            self.csv = Some(self.make_csv_writer(out)?);
        } else {
            self.pending_csv = Some(out);
        }
        Ok(())
    }

    /// Writes the recording to `sink` from now on (metadata first). Any earlier sink is
    /// returned (finish it to close that file).
    pub fn set_mcap_output(&mut self, mut sink: McapSink) -> Result<Option<McapSink>> {
        let mut meta = BTreeMap::from([
            ("tool".to_string(), self.cfg.tool.clone()),
            (
                "tool_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
            ("source_kind".to_string(), self.source.kind.to_string()),
            ("source".to_string(), self.source.name.clone()),
        ]);
        for (k, v) in &self.source.settings {
            meta.insert(format!("source.{k}"), v.clone());
        }
        meta.extend(self.cfg.metadata.clone());
        sink.write_metadata("imu-chain", meta)?;
        if self.has_chain {
            let mut m = BTreeMap::from([("toml".to_string(), self.chain.text.clone())]);
            m.insert("path".into(), self.chain.path.display().to_string());
            sink.write_metadata("chain", m)?;
        }
        if let Some(c) = &self.cfg.calibration {
            sink.write_metadata(
                "calibration",
                BTreeMap::from([("toml".to_string(), c.to_toml())]),
            )?;
        }
        for (name, est) in &self.axis_estimates {
            sink.write_metadata("hinge-axes", axes_metadata(name, est))?;
        }
        match self.source.kind {
            "serial" | "serial-capture" | "sim" => {
                sink.declare_serial(self.source.settings.clone())?
            }
            "can" | "candump" => sink.declare_can(self.source.settings.clone())?,
            _ => {}
        }
        Ok(self.mcap.replace(sink))
    }

    /// Stops writing MCAP and hands the sink back (call [`McapSink::finish`] on it).
    pub fn take_mcap_output(&mut self) -> Option<McapSink> {
        if let Some(m) = &mut self.mcap {
            for early in self.pending_raw.drain(..) {
                // Best effort: the sink is being closed (often after an error).
                let _ = m.write_serial_bytes(self.raw_t_ns, &early);
            }
        }
        self.mcap.take()
    }

    /// Sensor names, in sensor index order.
    pub fn sensor_names(&self) -> Vec<String> {
        self.sensors.iter().map(|s| s.name.clone()).collect()
    }

    /// The network module address of sensor `i` (raw sources), if any.
    pub fn sensor_module(&self, i: usize) -> Option<u8> {
        self.sensors.get(i).and_then(|s| s.module)
    }

    /// The chain in use (independent sensors when none was given).
    pub fn chain(&self) -> &LoadedChain {
        &self.chain
    }

    /// The tracker, once the sensor set is known.
    pub fn tracker(&self) -> Option<&Tracker> {
        self.tracker.as_ref()
    }

    /// The tracker, mutable, once the sensor set is known: calibrations a front end applies to
    /// a running session (gyro correction, hinge axis).
    pub fn tracker_mut(&mut self) -> Option<&mut Tracker> {
        self.tracker.as_mut()
    }

    /// Link statistics.
    pub fn link_stats(&self) -> &LinkStats {
        &self.stats
    }

    /// Per-sensor statistics, in sensor index order.
    pub fn sensor_stats(&self) -> Vec<(String, SensorStats)> {
        self.sensors
            .iter()
            .map(|s| (s.name.clone(), s.stats.clone()))
            .collect()
    }

    /// A sensor's pipeline (calibration, bias), by sensor index.
    pub fn pipeline(&self, sensor: usize) -> Option<&ModulePipeline> {
        self.sensors.get(sensor).map(|s| &s.pipeline)
    }

    /// A sensor's pipeline, mutable (start/finish a calibration).
    pub fn pipeline_mut(&mut self, sensor: usize) -> Option<&mut ModulePipeline> {
        self.sensors.get_mut(sensor).map(|s| &mut s.pipeline)
    }

    /// Seconds of recording processed so far (latest sample time − first sample time).
    pub fn elapsed_s(&self) -> f64 {
        match self.first_t_ns {
            Some(f) => self.last_t_ns.saturating_sub(f) as f64 * 1e-9,
            None => 0.0,
        }
    }

    /// Output rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The ground-truth error table (imu-csv with `gt.*` columns).
    pub fn error_table(&self) -> Option<&ErrorTable> {
        (!self.errors.orientation.is_empty() || !self.errors.joints.is_empty())
            .then_some(&self.errors)
    }

    /// Ticks collected since the last call (see [`SessionConfig::collect_ticks`]).
    pub fn drain_ticks(&mut self) -> std::vec::Drain<'_, Tick> {
        self.ticks.drain(..)
    }

    fn add_sensor(&mut self, name: String, module: Option<u8>, pc: PipelineConfig) -> usize {
        let mut pc = pc;
        // Nothing a session outputs reads the thesis's per-axis KF angles.
        pc.thesis_angles = false;
        if self.cfg.lone_bias_from_filter {
            let lone = self
                .cfg
                .chain
                .as_ref()
                .is_none_or(|c| c.spec.joint_count() == 0 && c.rigid_groups.is_empty());
            if lone && sensor_gyro_axes(&pc, module) == [true; 3] {
                pc.bias_tracking = match pc.bias_tracking {
                    imu_core::pipeline::BiasTracking::LowPass { tau_s } => {
                        imu_core::pipeline::BiasTracking::FirstRest {
                            tau_s,
                            // (Half: a residual at the filter's clip also sits at the edge
                            // of its rest check, measured worse: imu9-random seed 2 18.3°
                            // total RMSE with the whole clip, 8.2° with half.)
                            leave_rad_s: 0.5 * self.cfg.tracker.filter.bias_clip_rad_s,
                        }
                    }
                    _ => imu_core::pipeline::BiasTracking::Off,
                };
            }
        }
        if let Some(cal) = self
            .cfg
            .calibration
            .as_ref()
            .and_then(|c| c.sensor.get(&name))
        {
            pc.calibration = cal.pipeline();
        }
        let idx = self.sensors.len();
        self.sensors.push(SensorState {
            name: name.clone(),
            module,
            pipeline: ModulePipeline::new(pc),
            pipeline_cfg: pc,
            tracker_index: None,
            last_raw: ImuSample::empty(0),
            last_clean: ImuSample::empty(0),
            last_seq: None,
            stats: SensorStats::default(),
            window_samples: 0,
        });
        self.by_name.insert(name, idx);
        if let Some(m) = module {
            self.by_module[usize::from(m & 31)] = Some(idx);
        }
        self.in_tick.push(false);
        idx
    }

    fn sensor_for_module(&mut self, id: u8) -> usize {
        if let Some(i) = self.by_module[usize::from(id & 31)] {
            return i;
        }
        let name = self.chain.module_sensor_name(id);
        let pc = self
            .cfg
            .module_pipelines
            .get(&id)
            .copied()
            .unwrap_or(self.cfg.pipeline);
        self.add_sensor(name, Some(id), pc)
    }

    fn sensor_for_name(&mut self, name: &str) -> usize {
        if let Some(i) = self.by_name.get(name) {
            return *i;
        }
        self.add_sensor(name.to_string(), None, self.cfg.pipeline)
    }

    /// Fixes the sensor set: builds the tracker, maps the ground truth, writes headers.
    fn start(&mut self) -> Result<()> {
        let names = self.sensor_names();
        if !self.has_chain {
            self.chain = LoadedChain::independent(&names)?;
            if let Some(cal) = &self.cfg.calibration {
                self.chain = apply_calibration(&self.chain, cal)?;
            }
        }
        self.segment_sensor = self.chain.match_sensors(&names)?;
        if let Some(cal) = &self.cfg.calibration {
            // Entries for what the recording or the chain lacks are not applied; say so (a
            // calibration of another rig, or a renamed sensor, would otherwise go unnoticed).
            for name in cal.sensor.keys().filter(|n| !names.contains(n)) {
                self.notes.push(format!(
                    "note: the calibration's sensor '{name}' is not in the recording (it has: {}); its calibration is not applied",
                    names.join(", ")
                ));
            }
            for name in cal
                .joint
                .keys()
                .filter(|n| self.chain.spec.joint_index(n).is_none())
            {
                self.notes.push(format!(
                    "note: the calibration's joint '{name}' is not in the chain; its axis is not applied"
                ));
            }
        }
        let mut tracker =
            Tracker::new(&self.chain.spec, &self.cfg.tracker).map_err(|e| Error::Core {
                origin: self.chain.path.display().to_string(),
                message: e.to_string(),
            })?;
        for group in &self.chain.rigid_groups {
            tracker.set_rigid_group(group).map_err(|e| Error::Core {
                origin: format!("{}: rigid_with", self.chain.path.display()),
                message: e.to_string(),
            })?;
        }
        for (j, start) in self.chain.start_angles.iter().enumerate() {
            if let Some(angles) = start {
                tracker
                    .set_start_angles(j, *angles)
                    .map_err(|e| Error::Core {
                        origin: format!("{}: joint[{j}].start_deg", self.chain.path.display()),
                        message: e.to_string(),
                    })?;
            }
        }
        for (seg, &sensor) in self.segment_sensor.iter().enumerate() {
            self.sensors[sensor].tracker_index = Some(seg);
            // A part's absent gyro axis (the LPR503AL's z) is no dropout for its filter.
            let st = &self.sensors[sensor];
            let axes = sensor_gyro_axes(&st.pipeline_cfg, st.module);
            tracker.set_gyro_axes(seg, axes).map_err(|e| Error::Core {
                origin: self.chain.path.display().to_string(),
                message: e.to_string(),
            })?;
        }
        self.tracker = Some(tracker);
        self.setup_axes()?;
        let n_seg = self.chain.spec.segment_count();
        self.quats = vec![[f32::NAN; 4]; n_seg];
        self.quats_6d = vec![[f32::NAN; 4]; n_seg];
        self.flags = vec![0; n_seg];
        self.joint_vals = vec![[f32::NAN; 3]; self.chain.spec.joint_count()];
        self.joint_flags = vec![0; self.chain.spec.joint_count()];
        self.poses = vec![Pose::identity(); n_seg];
        if let Some(layout) = &self.csv_layout {
            self.gt_quat_sensor = layout
                .gt_quats
                .iter()
                .map(|(name, _)| {
                    self.chain
                        .spec
                        .sensor_index(name)
                        .or_else(|| self.chain.spec.segment_index(name))
                })
                .collect();
            self.gt_joint_index = layout
                .gt_joints
                .iter()
                .map(|(name, _)| gt_joint_target(&self.chain.spec, name))
                .collect();
            self.errors.movement_mask = layout.movement.is_some();
            for (i, (name, _)) in layout.gt_quats.iter().enumerate() {
                if let Some(seg) = self.gt_quat_sensor[i] {
                    let sensor = self.chain.spec.segments()[seg].sensor.as_str();
                    let mag_sensor = layout
                        .sensors
                        .iter()
                        .position(|s| s.name == sensor && s.has_mag());
                    self.errors
                        .orientation
                        .push(OrientationScore::new(name.clone(), mag_sensor));
                }
            }
            for (i, (name, _)) in layout.gt_joints.iter().enumerate() {
                if self.gt_joint_index[i].is_some() {
                    self.errors.joints.push(JointScore {
                        name: name.clone(),
                        samples: 0,
                        sq_sum_rad2: 0.0,
                    });
                }
            }
        }
        self.phase = Phase::Running;
        if let Some(out) = self.pending_csv.take() {
            self.csv = Some(self.make_csv_writer(out)?);
        }
        Ok(())
    }

    /// The calibration file's parent-side axis of hinge `name` (`axis_parent`), if it has one.
    fn calibrated_parent_axis(&self, name: &str) -> Option<[f32; 3]> {
        self.cfg.calibration.as_ref()?.joint.get(name)?.axis_parent
    }

    /// Every hinge's axes, before the first sample. A preset ([`SessionConfig::hinge_axes`])
    /// goes to the tracker; else a hinge with both sides in the calibration file gets both;
    /// else an axis-less hinge gets a collector (unless estimation is off), and so does, in a
    /// [`AxisEstimation::CollectOnly`] pass, a hinge whose child axis alone is known (see
    /// [`AxisEstimation`]).
    fn setup_axes(&mut self) -> Result<()> {
        self.axis_collectors.clear();
        // (index, name, parent segment, child segment, child axis if known)
        type HingeRow = (usize, String, usize, usize, Option<[f32; 3]>);
        let joints: Vec<HingeRow> = self
            .chain
            .spec
            .joints()
            .iter()
            .enumerate()
            .filter_map(|(i, j)| match j.kind {
                Kind::Hinge { axis } => Some((
                    i,
                    j.name.as_str().to_string(),
                    j.parent,
                    j.child,
                    axis.map(Into::into),
                )),
                Kind::Spherical => None,
            })
            .collect();
        for (j, name, p, c, axis) in joints {
            if let Some(est) = self.cfg.hinge_axes.get(&name).copied() {
                self.apply_axes(j, &name, est)?;
                continue;
            }
            if let (Some(axis), Some(axis_parent)) = (axis, self.calibrated_parent_axis(&name)) {
                // The parent side otherwise follows from the start relation, with its assumed
                // relative heading.
                if let Some(tr) = self.tracker.as_mut() {
                    tr.set_hinge_axes(j, axis, Some(axis_parent))
                        .map_err(|e| Error::Core {
                            origin: format!("calibration file: joint.{name}.axis_parent"),
                            message: e.to_string(),
                        })?;
                }
                continue;
            }
            let collect = match (axis, self.cfg.axis_estimation) {
                (_, AxisEstimation::Off) => false,
                (None, _) => true,
                (Some(_), mode) => mode == AxisEstimation::CollectOnly,
            };
            if !collect {
                continue;
            }
            let (Some(&ps), Some(&cs)) = (self.segment_sensor.get(p), self.segment_sensor.get(c))
            else {
                continue;
            };
            let first_try_us = match self.cfg.axis_estimation {
                AxisEstimation::Online { min_motion_s, .. } => (min_motion_s * 1e6) as u64,
                _ => u64::MAX,
            };
            self.axis_collectors.push(AxisCollector {
                joint: j,
                name,
                parent_seg: p,
                child_seg: c,
                parent_sensor: ps,
                child_sensor: cs,
                known_child: axis,
                pairs: Vec::new(),
                incomplete: 0,
                stride: 1,
                seen: 0,
                motion_us: 0,
                last_pair_t_us: None,
                next_try_us: first_try_us,
                done: false,
            });
        }
        Ok(())
    }

    fn apply_axes(&mut self, joint: usize, name: &str, est: HingeAxisEstimate) -> Result<()> {
        if let Some(tr) = self.tracker.as_mut() {
            match est.fit_axis_child {
                Some(fit) => tr.set_hinge_axes_fitted(joint, est.axis_child, est.axis_parent, fit),
                None => tr.set_hinge_axes(joint, est.axis_child, Some(est.axis_parent)),
            }
            .map_err(|e| Error::Core {
                origin: format!("estimated axis of hinge {name}"),
                message: e.to_string(),
            })?;
        }
        if let Some(m) = &mut self.mcap {
            m.write_metadata("hinge-axes", axes_metadata(name, &est))?;
        }
        self.axis_estimates.retain(|(n, _)| n != name);
        self.axis_estimates.push((name.to_string(), est));
        Ok(())
    }

    /// Feeds the axis collectors with `sensor`'s new clean sample; in online mode, tries the
    /// estimate when due and applies a reliable one.
    fn collect_axes(&mut self, sensor: usize, clean: &ImuSample) -> Result<()> {
        let t = clean.t_us;
        let mut apply = Vec::new();
        for k in 0..self.axis_collectors.len() {
            let col = &self.axis_collectors[k];
            if col.done || (sensor != col.parent_sensor && sensor != col.child_sensor) {
                continue;
            }
            let other = if sensor == col.parent_sensor {
                col.child_sensor
            } else {
                col.parent_sensor
            };
            let o = self.sensors[other].last_clean;
            // Within 2 ms, or half the other sensor's sample interval (asynchronous sensors).
            let tol_us =
                AXIS_PAIR_TOL_US.max((0.5 * self.sensors[other].stats.mean_interval_us) as u64);
            if self.sensors[other].stats.samples == 0 || o.t_us.abs_diff(t) > tol_us {
                continue;
            }
            let (p, c) = if sensor == col.parent_sensor {
                (clean, &o)
            } else {
                (&o, clean)
            };
            let dt = col.last_pair_t_us.map_or(0, |l| t.saturating_sub(l));
            let col = &mut self.axis_collectors[k];
            col.last_pair_t_us = Some(t);
            col.push(GyroPair::from_samples(p, c), dt);
            if let AxisEstimation::Online { retry_s, .. } = self.cfg.axis_estimation {
                if col.motion_us >= col.next_try_us {
                    col.next_try_us = col.motion_us + (retry_s.max(0.1) * 1e6) as u64;
                    let t_s = t as f64 * 1e-6;
                    match col.estimate(&self.chain.spec, t_s) {
                        Ok(est) if est.fit.verdict == HingeVerdict::Reliable => {
                            col.done = true;
                            apply.push((col.joint, col.name.clone(), est));
                        }
                        Ok(est) => self.notes.push(format!(
                            "hinge {}: at {t_s:.1} s the axis is not reliable yet ({}); still collecting",
                            col.name,
                            est.describe()
                        )),
                        Err(e) => self.notes.push(format!(
                            "hinge {}: at {t_s:.1} s no axis yet: {e}",
                            col.name
                        )),
                    }
                }
            }
        }
        if self.notes.len() > 256 {
            self.notes.drain(..128);
        }
        for (j, name, est) in apply {
            self.notes.push(format!(
                "hinge {name}: axis estimated at {:.1} s, angles reported from now on: {}",
                est.t_s,
                est.describe()
            ));
            self.apply_axes(j, &name, est)?;
        }
        Ok(())
    }

    /// With [`SessionConfig::collect_mag`]: each sensor's clean magnetometer readings so far
    /// (the pipeline's output: corrected if the calibration corrects the magnetometer), by
    /// sensor name; sensors without any are left out.
    pub fn mag_readings(&self) -> Vec<(String, &[[f32; 3]])> {
        self.mag_readings
            .iter()
            .enumerate()
            .filter(|(_, r)| !r.values.is_empty())
            .map(|(i, r)| (self.sensors[i].name.clone(), r.values.as_slice()))
            .collect()
    }

    /// With [`SessionConfig::mag_online`]: the magnetometer calibrations made so far, in the
    /// order they were made.
    pub fn mag_online_fits(&self) -> &[OnlineMagFit] {
        &self.mag_online_fits
    }

    /// Corrects sensor `sensor`'s magnetometer with `fit` from its next sample on (only the
    /// magnetometer part of its calibration changes) and restarts its filter's heading from
    /// the corrected field ([`Tracker::restart_mag_reference`]), for a fit a front end made
    /// while the stream runs (e.g. a guided calibration). [`MagOnline`] then leaves the sensor
    /// alone: the front end's fit stands.
    pub fn apply_mag_fit(&mut self, sensor: usize, fit: &MagFit) {
        let from = self.recent_mag_reference(sensor, fit);
        if let Some(online) = self.mag_online.get_mut(sensor) {
            *online = MagOnlineState {
                done: true,
                ..MagOnlineState::default()
            };
        } else if self.cfg.mag_online.is_some() && sensor < self.sensors.len() {
            self.mag_online
                .resize_with(sensor + 1, MagOnlineState::default);
            self.mag_online[sensor].done = true;
        }
        self.set_sensor_mag(sensor, fit, Some(from));
    }

    /// `sensor`'s magnetometer corrected by `fit` from its next sample on; with `restart`, its
    /// filter's heading restarts from the corrected field: from the given reference of recent
    /// readings when there is one, else from the next readings.
    fn set_sensor_mag(
        &mut self,
        sensor: usize,
        fit: &MagFit,
        restart: Option<Option<MagReference>>,
    ) {
        let Some(st) = self.sensors.get_mut(sensor) else {
            return;
        };
        st.pipeline
            .set_mag_calibration(fit.hard_iron, fit.soft_iron);
        if let (Some(from), Some(ti), Some(tr)) = (restart, st.tracker_index, self.tracker.as_mut())
        {
            tr.restart_mag_reference(ti, from.as_ref());
        }
    }

    /// What `fit` makes of `sensor`'s readings of the last [`MAG_HANDOVER_S`] (live
    /// calibration only): their mean heading offset, norm and dip in the filter's 6D world
    /// frame. `None` with fewer than 10 readings over less than a second.
    fn recent_mag_reference(&self, sensor: usize, fit: &MagFit) -> Option<MagReference> {
        let recent = &self.mag_online.get(sensor)?.recent;
        let (first, last) = (recent.front()?.0, recent.back()?.0);
        if recent.len() < 10 || last - first < 1_000_000 {
            return None;
        }
        MagReference::from_world_fields(
            recent
                .iter()
                .map(|(_, m, q6)| imu_core::orientation::quat::rotate(q6, &fit.apply(*m))),
        )
    }

    /// [`MagOnline`]: keeps `sensor`'s new clean reading (as it came from the sensor, before a
    /// live correction) and, when due, tries the fit; applies the first accepted one and the
    /// refinements after it.
    fn mag_online_step(&mut self, sensor: usize, online: MagOnline) -> Result<()> {
        let clean = &self.sensors[sensor].last_clean;
        if !clean.mag.iter().all(|v| v.is_finite()) || clean.flags.contains(SampleFlags::STALE) {
            return Ok(());
        }
        let (t_us, mag) = (clean.t_us, clean.mag);
        if self.mag_online.len() <= sensor {
            self.mag_online
                .resize_with(sensor + 1, MagOnlineState::default);
        }
        let st = &mut self.mag_online[sensor];
        if st.done {
            return Ok(());
        }
        if !st.started {
            if self.sensors[sensor].pipeline.calibration().corrects_mag() {
                // The calibration file's correction stands.
                st.done = true;
                return Ok(());
            }
            st.started = true;
            // Sensors sampled together would all fit in the same tick (a few ms each at the
            // reading cap: criterion `core/mag_fit/trimmed_20000`), stalling a live stream;
            // their attempts are spread over the retry interval instead.
            let stagger_s = online.retry_s.max(0.1) * (sensor % 32) as f64 / 32.0;
            st.next_try_us =
                t_us.saturating_add(((online.min_s.max(0.0) + stagger_s) * 1e6) as u64);
            st.readings.max = MAG_ONLINE_READINGS_MAX;
        }
        // Once a live fit corrects the readings, undo it: every fit is to the sensor's own.
        let raw = match &st.current {
            Some((fit, w_inv)) => {
                let r = mat3_vec(w_inv, mag);
                core::array::from_fn(|i| r[i] + fit.hard_iron[i])
            }
            None => mag,
        };
        st.readings.push(raw);
        if st.current.is_none() {
            let q6 = self.sensors[sensor]
                .tracker_index
                .and_then(|ti| self.tracker.as_ref()?.filter_output(ti))
                .map(|o| o.quat_6d);
            if let Some(q6) = q6 {
                if st
                    .recent
                    .back()
                    .is_none_or(|(t, ..)| t_us >= t + MAG_HANDOVER_EVERY_US)
                {
                    st.recent.push_back((t_us, raw, q6));
                }
                let keep_from = t_us.saturating_sub((MAG_HANDOVER_S * 1e6) as u64);
                while st.recent.front().is_some_and(|(t, ..)| *t < keep_from) {
                    st.recent.pop_front();
                }
            }
        }
        if t_us < st.next_try_us {
            return Ok(());
        }
        st.next_try_us = t_us.saturating_add((online.retry_s.max(0.1) * 1e6) as u64);
        let t_s = t_us as f64 * 1e-6;
        let name = self.sensors[sensor].name.clone();
        let calibrated = st.current.is_some();
        match fit_trimmed(&st.readings.values, MagModel::Auto, &online.criteria) {
            // (`!(a <= b)`: a NaN spread is not trusted either.)
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            Ok(fit)
                if !(fit.residual_rel <= online.max_residual_ratio * fit.residual_rel_before) =>
            {
                if !calibrated && st.last_refusal != Some(None) {
                    st.last_refusal = Some(None);
                    self.notes.push(format!(
                        "magnetometer of '{name}': at {t_s:.1} s a fit would take the magnitude spread only from {:.2} % to {:.2} %, too little to trust live; readings used as they are (a replay of the recording calibrates from all of it)",
                        100.0 * fit.residual_rel_before,
                        100.0 * fit.residual_rel
                    ));
                }
            }
            Ok(fit) => {
                let better = match &st.current {
                    None => true,
                    Some((cur, _)) => {
                        (fit.model == MagModel::HardAndSoftIron
                            && cur.model != MagModel::HardAndSoftIron)
                            || (fit.model == cur.model
                                && fit.spread >= cur.spread + MAG_ONLINE_SPREAD_STEP)
                    }
                };
                let Some(w_inv) = mat3_inverse(&fit.soft_iron).filter(|_| better) else {
                    return Ok(());
                };
                let readings = st.readings.values.len();
                let from = (!calibrated).then(|| self.recent_mag_reference(sensor, &fit));
                let st = &mut self.mag_online[sensor];
                st.recent.clear();
                st.current = Some((fit, w_inv));
                let complete = fit.model == MagModel::HardAndSoftIron
                    && fit.spread >= MAG_ONLINE_COMPLETE_SPREAD;
                if complete {
                    *st = MagOnlineState {
                        done: true,
                        ..MagOnlineState::default()
                    };
                }
                // The first fit turns the field the filter knows into another one: its
                // heading restarts from the corrected field. A refinement moves it a little,
                // which the filter follows by itself.
                self.set_sensor_mag(sensor, &fit, from);
                let done = OnlineMagFit {
                    sensor: name,
                    t_s,
                    readings,
                    fit,
                    refinement: calibrated,
                };
                self.notes.push(done.describe());
                if let Some(m) = &mut self.mcap {
                    m.write_metadata("mag-calibration", mag_metadata(&done))?;
                }
                self.mag_online_fits.push(done);
            }
            Err(e) => {
                let kind = Some(std::mem::discriminant(&e));
                if !calibrated && st.last_refusal != Some(kind) {
                    st.last_refusal = Some(kind);
                    self.notes.push(format!(
                        "magnetometer of '{name}': at {t_s:.1} s not calibrated yet ({e}){}; still collecting",
                        crate::mag_self_calibration::refusal_hint(&e)
                    ));
                }
            }
        }
        Ok(())
    }

    /// After a [`AxisEstimation::CollectOnly`] (or online) pass: estimates every axis-less
    /// hinge that has no axis yet from the pairs collected, by joint name, and (after a
    /// `CollectOnly` pass) the parent side of every hinge with a known child axis only
    /// ([`HingeAxisEstimate::fit_axis_child`] is `Some` for those). Verdicts other
    /// than [`HingeVerdict::Reliable`] are returned too (the caller decides and warns).
    pub fn estimate_hinge_axes(
        &self,
    ) -> Vec<(String, std::result::Result<HingeAxisEstimate, String>)> {
        let t_s = self.elapsed_s();
        let todo: Vec<&AxisCollector> = self.axis_collectors.iter().filter(|c| !c.done).collect();
        let spec = &self.chain.spec;
        let fit = |c: &AxisCollector| (c.name.clone(), c.estimate(spec, t_s));
        // Each fit is independent (up to 12 000 pairs, tens of ms): on several cores, the
        // hinges are shared among threads, each result in the hinges' order.
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(todo.len());
        if threads <= 1 {
            return todo.into_iter().map(fit).collect();
        }
        let per_thread = todo.len().div_ceil(threads);
        std::thread::scope(|scope| {
            let handles: Vec<_> = todo
                .chunks(per_thread)
                .map(|chunk| scope.spawn(move || chunk.iter().map(|c| fit(c)).collect::<Vec<_>>()))
                .collect();
            handles
                .into_iter()
                .flat_map(|h| match h.join() {
                    Ok(fits) => fits,
                    Err(panic) => std::panic::resume_unwind(panic),
                })
                .collect()
        })
    }

    /// Names of the chain's hinges whose child axis is known (declared or calibrated) but whose
    /// parent side is not (no `axis_parent` in the calibration file, no preset, not estimated
    /// yet): what a [`AxisEstimation::CollectOnly`] pass also fits (see [`AxisEstimation`]).
    pub fn hinges_without_parent_axis(&self) -> Vec<String> {
        self.chain
            .spec
            .joints()
            .iter()
            .filter(|j| matches!(j.kind, Kind::Hinge { axis: Some(_) }))
            .map(|j| j.name.as_str().to_string())
            .filter(|n| {
                self.calibrated_parent_axis(n).is_none()
                    && !self.cfg.hinge_axes.contains_key(n)
                    && !self.axis_estimates.iter().any(|(e, _)| e == n)
            })
            .collect()
    }

    /// Names of the chain's hinges that have no axis (declared, calibrated or estimated) yet.
    pub fn hinges_without_axis(&self) -> Vec<String> {
        self.chain
            .spec
            .joints()
            .iter()
            .filter(|j| matches!(j.kind, Kind::Hinge { axis: None }))
            .map(|j| j.name.as_str().to_string())
            .filter(|n| !self.axis_estimates.iter().any(|(e, _)| e == n))
            .collect()
    }

    /// Hinge axes estimated (or preset) and set on the tracker so far, by joint name.
    pub fn axis_estimates(&self) -> &[(String, HingeAxisEstimate)] {
        &self.axis_estimates
    }

    /// Messages about the axis estimation since the last call (for a log or the console).
    pub fn drain_notes(&mut self) -> std::vec::Drain<'_, String> {
        self.notes.drain(..)
    }

    fn make_csv_writer(
        &self,
        out: Box<dyn Write + Send>,
    ) -> Result<EstimatesWriter<Box<dyn Write + Send>>> {
        let sensors: Vec<String> = self.chain.sensor_names();
        let joints: Vec<(String, JointColumns)> = self
            .chain
            .spec
            .joints()
            .iter()
            .map(|j| {
                let kind = match j.kind {
                    Kind::Hinge { .. } => JointColumns::Hinge,
                    Kind::Spherical => JointColumns::Spherical,
                };
                (j.name.as_str().to_string(), kind)
            })
            .collect();
        EstimatesWriter::new(out, &sensors, &joints).map_err(|e| Error::Input {
            path: "estimates output".into(),
            message: format!("cannot write: {e}"),
        })
    }

    /// Feeds one event.
    pub fn feed(&mut self, event: SourceEvent) -> Result<()> {
        match event {
            SourceEvent::Idle => Ok(()),
            SourceEvent::SerialBytes { t_ns, bytes } => {
                let _ = t_ns; // the recording timeline is the master clock; see the module doc
                let bytes_before = self.stats.bytes;
                self.stats.bytes += bytes.len() as u64;
                // Every frame of the event is decoded first (link stats and the MCAP raw-bytes
                // time come before any of its samples is processed), into buffers reused from
                // one event to the next.
                let mut records = std::mem::take(&mut self.serial_records);
                let mut ends = std::mem::take(&mut self.serial_frame_ends);
                records.clear();
                ends.clear();
                let mut rest: &[u8] = &bytes;
                loop {
                    match self.decoder.feed(rest) {
                        Feed::NeedMore => break,
                        Feed::Frame { frame, rest: r, .. } => {
                            records.extend_from_slice(&frame.records);
                            let ds = self.decoder.stats();
                            let counts = LinkCounts {
                                bytes: bytes_before + (bytes.len() - r.len()) as u64,
                                frames: ds.frames,
                                crc_errors: u64::from(ds.bad_crc),
                                decode_errors: ds.errors(),
                            };
                            ends.push((records.len(), counts));
                            rest = r;
                        }
                        Feed::Error { error, rest: r } => {
                            self.stats.last_error = Some(error.to_string());
                            rest = r;
                        }
                    }
                }
                let ds = self.decoder.stats();
                self.stats.frames = ds.frames;
                self.stats.crc_errors = u64::from(ds.bad_crc);
                self.stats.decode_errors = ds.errors();
                let mut inputs = std::mem::take(&mut self.serial_inputs);
                inputs.clear();
                for r in &records {
                    let t = self.serial_clock.unwrap(r.t_us);
                    self.raw_t_ns = self.raw_t_ns.max(t.saturating_mul(1000));
                    let s = self.sensor_for_module(r.module.get());
                    inputs.push((s, Input::Record(*r, t)));
                }
                // Logged at the time of the latest record they carried (or the previous one's);
                // bytes before the first decoded record wait for its time.
                if let Some(m) = &mut self.mcap {
                    if self.raw_t_ns == 0 {
                        self.pending_raw.push(bytes);
                    } else {
                        for early in self.pending_raw.drain(..) {
                            m.write_serial_bytes(self.raw_t_ns, &early)?;
                        }
                        m.write_serial_bytes(self.raw_t_ns, &bytes)?;
                    }
                }
                let mut start = 0;
                for &(end, counts) in &ends {
                    self.link_at_frame = counts;
                    self.push_group(inputs.get(start..end).unwrap_or(&[]), true, None)?;
                    start = end;
                }
                self.link_at_frame = LinkCounts::of(&self.stats);
                self.serial_records = records;
                self.serial_frame_ends = ends;
                self.serial_inputs = inputs;
                Ok(())
            }
            SourceEvent::Can(f) => {
                self.stats.can_frames += 1;
                self.link_at_frame = LinkCounts::of(&self.stats);
                let rx = f.t_us as u32;
                let mut rx_clock = self.can_clock;
                self.raw_t_ns = self.raw_t_ns.max(rx_clock.unwrap(rx).saturating_mul(1000));
                if let Some(m) = &mut self.mcap {
                    m.write_can_frame(self.raw_t_ns, &f)?;
                }
                let pf = imu_proto::can::StandardId::new(f.id as u16)
                    .filter(|_| !f.extended && !f.rtr && !f.error)
                    .and_then(|id| imu_proto::can::CanFrame::new(id, f.payload()));
                let Some(pf) = pf else {
                    self.stats.can_errors += 1;
                    return Ok(());
                };
                let mut done: Vec<ModuleRecord> = Vec::new();
                match self.assembler.push(&pf, rx) {
                    Ok(recs) => done.extend(recs.iter().copied()),
                    Err(e) => {
                        self.stats.can_errors += 1;
                        self.stats.last_error = Some(e.to_string());
                    }
                }
                self.assembler.poll(rx, |r| done.push(r));
                for r in done {
                    let t = self.can_clock.unwrap(r.t_us);
                    let s = self.sensor_for_module(r.module.get());
                    self.push_group(&[(s, Input::Record(r, t))], false, None)?;
                }
                Ok(())
            }
            SourceEvent::CsvRow(row) => {
                let mut inputs = Vec::with_capacity(row.samples.len());
                for (i, s) in row.samples.iter().enumerate() {
                    if let Some(s) = s {
                        inputs.push((i, Input::Si(*s)));
                    }
                }
                self.push_group(&inputs, true, Some(row.t_s))?;
                self.score_row(&row);
                Ok(())
            }
            SourceEvent::Sample { sensor, sample } => {
                let s = self.sensor_for_name(&sensor);
                self.push_group(&[(s, Input::Si(sample))], false, None)
            }
            SourceEvent::GroundTruth(gt) => {
                let p = &mut self.gt_pending;
                p.any = true;
                let movement = match &gt {
                    GroundTruth::Orientation { movement, .. }
                    | GroundTruth::Joints { movement, .. } => *movement,
                };
                if movement.is_some() {
                    self.errors.movement_mask = true;
                }
                if movement == Some(false) {
                    return Ok(());
                }
                // (A message no processed sample ever reaches — ground truth of a sensor the
                // session does not track — would wait for good: the oldest go beyond the bound.)
                match gt {
                    GroundTruth::Orientation {
                        sensor,
                        t_us,
                        quat_wxyz,
                        ..
                    } => {
                        let q = p.orientation.entry(sensor).or_default();
                        if q.len() >= GT_PENDING_MAX {
                            q.pop_front();
                        }
                        q.push_back((t_us, quat_wxyz));
                    }
                    GroundTruth::Joints {
                        t_us, angles_rad, ..
                    } => {
                        if p.joints.len() >= GT_PENDING_MAX {
                            p.joints.pop_front();
                        }
                        p.joints.push_back((t_us, angles_rad));
                    }
                }
                Ok(())
            }
        }
    }

    /// Scores the pending MCAP ground truth that the samples processed so far reach, after a
    /// sample of session sensor `sensor` (see [`PendingGroundTruth`]). Each message is scored
    /// at its own time (`Tracker::sensor_quat_at`, `Tracker::joint_angles_at`), as a CSV row is.
    fn score_ground_truth(&mut self, sensor: usize) {
        let Some(tr) = self.tracker.as_ref() else {
            return;
        };
        let spec = &self.chain.spec;
        let st = &self.sensors[sensor];
        let t_now = st.last_clean.t_us;
        if let Some(queue) = self.gt_pending.orientation.get_mut(&st.name) {
            let seg = spec
                .sensor_index(&st.name)
                .or_else(|| spec.segment_index(&st.name));
            let entry = match self
                .errors
                .orientation
                .iter()
                .position(|o| o.name == st.name)
            {
                Some(k) => k,
                None => {
                    self.errors
                        .orientation
                        .push(OrientationScore::new(st.name.clone(), None));
                    self.errors.orientation.len() - 1
                }
            };
            // A sensor's first magnetometer reading gives its heading a reference.
            if st.last_clean.mag.iter().all(|v| v.is_finite()) {
                self.errors.orientation[entry].mag_seen();
            }
            while let Some(&(t, gt)) = queue.front() {
                if t > t_now {
                    break;
                }
                queue.pop_front();
                let Some(seg) = seg.filter(|s| tr.sensor_started(*s)) else {
                    continue;
                };
                if let Some(est) = tr
                    .sensor_quat_at(seg, t)
                    .filter(|q| q.iter().all(|v| v.is_finite()))
                {
                    self.errors.orientation[entry].add(est, gt);
                }
            }
        }
        if self.gt_pending.joints.is_empty() {
            return;
        }
        while let Some((t, _)) = self.gt_pending.joints.front() {
            if *t > t_now {
                break;
            }
            let Some((t, angles)) = self.gt_pending.joints.pop_front() else {
                break;
            };
            for (name, gt) in angles {
                let Some((j, component)) = gt_joint_target(spec, &name) else {
                    continue;
                };
                let Some(est) = joint_value_at(tr, j, component, t).filter(|v| v.is_finite())
                else {
                    continue;
                };
                let entry = match self.errors.joints.iter().position(|o| o.name == name) {
                    Some(k) => k,
                    None => {
                        self.errors.joints.push(JointScore {
                            name,
                            samples: 0,
                            sq_sum_rad2: 0.0,
                        });
                        self.errors.joints.len() - 1
                    }
                };
                self.errors.joints[entry].add(est, gt);
            }
        }
    }

    fn push_group(
        &mut self,
        inputs: &[(usize, Input)],
        closes_tick: bool,
        t_s: Option<f64>,
    ) -> Result<()> {
        if let Phase::Discovering { buffer, t_first_us } = &mut self.phase {
            let t_now = inputs.iter().map(|(_, i)| input_t_us(i)).max();
            if let Some(t) = t_now {
                let first = *t_first_us.get_or_insert(t);
                buffer.push_back((inputs.to_vec(), closes_tick, t_s, self.link_at_frame));
                if (t.saturating_sub(first)) as f64 * 1e-6 >= self.cfg.discovery_s {
                    self.end_discovery()?;
                }
            } else {
                buffer.push_back((inputs.to_vec(), closes_tick, t_s, self.link_at_frame));
            }
            return Ok(());
        }
        self.process_group(inputs, closes_tick, t_s)
    }

    fn end_discovery(&mut self) -> Result<()> {
        let Phase::Discovering { buffer, .. } = std::mem::replace(&mut self.phase, Phase::Running)
        else {
            return Ok(());
        };
        self.phase = Phase::Discovering {
            buffer: VecDeque::new(),
            t_first_us: None,
        };
        if self.has_chain {
            // Sensors the chain names but that sent nothing are missing: match_sensors says which.
            let names = self.sensor_names();
            self.chain.match_sensors(&names)?;
        }
        self.start()?;
        let now = self.link_at_frame;
        for (inputs, closes, t_s, link) in buffer {
            self.link_at_frame = link;
            self.process_group(&inputs, closes, t_s)?;
        }
        self.link_at_frame = now;
        Ok(())
    }

    fn process_group(
        &mut self,
        inputs: &[(usize, Input)],
        closes_tick: bool,
        t_s: Option<f64>,
    ) -> Result<()> {
        for (sensor, input) in inputs {
            let sensor = *sensor;
            if self.in_tick.get(sensor).copied().unwrap_or(false) {
                self.close_tick(None)?;
            }
            self.process_one(sensor, input)?;
        }
        if closes_tick {
            self.close_tick(t_s)?;
        }
        Ok(())
    }

    fn process_one(&mut self, sensor: usize, input: &Input) -> Result<()> {
        let st = &mut self.sensors[sensor];
        let (raw, result) = match *input {
            Input::Record(ref rec, t_us) => {
                if let Some(last) = st.last_seq {
                    if !rec.flags.contains(imu_proto::RecordFlags::STALE) {
                        let gap = rec.sample_seq.wrapping_sub(last).wrapping_sub(1);
                        if gap != 0 && gap < 128 {
                            st.stats.drops += u64::from(gap);
                        }
                    }
                }
                if !rec.flags.contains(imu_proto::RecordFlags::STALE) {
                    st.last_seq = Some(rec.sample_seq);
                }
                // The raw SI sample is only looked at by ticks and MCAP samples.
                let raw =
                    if self.cfg.collect_ticks || (self.cfg.mcap_samples && self.mcap.is_some()) {
                        decode_raw(&st.pipeline_cfg, rec, t_us)
                    } else {
                        ImuSample::empty(t_us)
                    };
                // Written in place: the latest sample is kept there anyway, and a copy through
                // the stack stalls on store forwarding.
                (
                    raw,
                    st.pipeline
                        .process_record_into(rec, t_us, &mut st.last_clean),
                )
            }
            Input::Si(s) => (s, st.pipeline.process_sample_into(&s, &mut st.last_clean)),
        };
        if let Err(e) = result {
            st.stats.rejected += 1;
            st.stats.last_rejection = Some(e.to_string());
            return Ok(());
        }
        let t = st.last_clean.t_us;
        if let Some(last) = st.stats.t_last_us {
            let dt = t.saturating_sub(last);
            st.stats.max_gap_us = st.stats.max_gap_us.max(dt);
            let mean = &mut st.stats.mean_interval_us;
            if *mean == 0.0 {
                *mean = dt as f64;
            } else {
                if dt as f64 > 2.0 * *mean {
                    st.stats.gaps += 1;
                }
                *mean += (dt as f64 - *mean) / 64.0;
            }
        }
        st.stats.t_first_us.get_or_insert(t);
        st.stats.t_last_us = Some(t);
        st.stats.samples += 1;
        st.window_samples += 1;
        // Only ticks look at the raw sample (MCAP samples take `raw` below).
        if self.cfg.collect_ticks {
            st.last_raw = raw;
        }
        let tracker_index = st.tracker_index;
        self.in_tick[sensor] = true;
        self.tick_t_us = Some(self.tick_t_us.map_or(t, |x| x.max(t)));
        self.last_t_ns = self.last_t_ns.max(t.saturating_mul(1000));
        self.first_t_ns.get_or_insert(t.saturating_mul(1000));
        if !self.axis_collectors.is_empty() {
            let clean = self.sensors[sensor].last_clean;
            self.collect_axes(sensor, &clean)?;
        }
        if self.cfg.collect_mag {
            let clean = &self.sensors[sensor].last_clean;
            if clean.mag.iter().all(|v| v.is_finite())
                && !clean.flags.contains(imu_core::SampleFlags::STALE)
            {
                if self.mag_readings.len() <= sensor {
                    self.mag_readings
                        .resize_with(sensor + 1, MagReadings::default);
                }
                self.mag_readings[sensor].push(clean.mag);
            }
        }
        let collect_only = self.cfg.axis_estimation == AxisEstimation::CollectOnly;
        if let (Some(ti), Some(tr), false) = (tracker_index, self.tracker.as_mut(), collect_only) {
            if let Err(e) = tr.update(ti, &self.sensors[sensor].last_clean) {
                let st = &mut self.sensors[sensor].stats;
                st.rejected += 1;
                st.last_rejection = Some(e.to_string());
            }
            if self.gt_pending.any {
                self.score_ground_truth(sensor);
            }
        }
        if self.cfg.mcap_samples {
            if let Some(m) = &mut self.mcap {
                let st = &self.sensors[sensor];
                m.write_sample(&st.name, false, t * 1000, &raw)?;
                m.write_sample(&st.name, true, t * 1000, &st.last_clean)?;
            }
        }
        if let Some(online) = self.cfg.mag_online {
            self.mag_online_step(sensor, online)?;
        }
        Ok(())
    }

    fn close_tick(&mut self, t_s: Option<f64>) -> Result<()> {
        let Some(t_us) = self.tick_t_us.take() else {
            return Ok(());
        };
        if self.cfg.axis_estimation == AxisEstimation::CollectOnly {
            self.in_tick.iter_mut().for_each(|x| *x = false);
            return Ok(());
        }
        let t_s = t_s.unwrap_or(t_us as f64 * 1e-6);
        let t_ns = t_us * 1000;
        let Some(tr) = self.tracker.as_ref() else {
            return Ok(());
        };
        // One pass over the segments, asking the tracker once whether each has started. The
        // estimates are the row's, at `t_us`: a sensor whose latest sample is older (modules on
        // their own clocks) is carried forward to it (`Tracker::sensor_quat_at`); a chain's row
        // is composed once (`Tracker::sensor_rows_at`).
        self.quats.fill([f32::NAN; 4]);
        self.quats_6d.fill([f32::NAN; 4]);
        self.flags.fill(0);
        let (quats, quats_6d, flags) = (&mut self.quats, &mut self.quats_6d, &mut self.flags);
        tr.sensor_rows_at(t_us, |seg, r| {
            if let (Some(q), Some(q6)) = (quats.get_mut(seg), quats_6d.get_mut(seg)) {
                *q = r.quat;
                *q6 = r.quat_6d;
            }
            if let Some(f) = flags.get_mut(seg) {
                *f = r.flags.0;
            }
        });
        let mut joint_msgs = Vec::new();
        for (j, (v, jf)) in self
            .joint_vals
            .iter_mut()
            .zip(&mut self.joint_flags)
            .enumerate()
        {
            let a = tr.joint_angles_at(j, t_us);
            let flags = tr.joint_flags(j).map_or(0, |f| f.0);
            *jf = flags;
            *v = match a {
                Some(JointAngles::Hinge { angle_rad }) => [angle_rad, f32::NAN, f32::NAN],
                Some(JointAngles::Spherical {
                    roll_rad,
                    pitch_rad,
                    yaw_rad,
                }) => [roll_rad, pitch_rad, yaw_rad],
                None => [f32::NAN; 3],
            };
            if self.mcap.is_some() || self.cfg.collect_ticks {
                let name = self
                    .chain
                    .spec
                    .joint(j)
                    .map(|x| x.name.as_str().to_string())
                    .unwrap_or_default();
                joint_msgs.push(match a {
                    Some(JointAngles::Spherical {
                        roll_rad,
                        pitch_rad,
                        yaw_rad,
                    }) => JointMsg {
                        name,
                        kind: "spherical",
                        angle_rad: None,
                        roll_rad: roll_rad.is_finite().then_some(roll_rad),
                        pitch_rad: pitch_rad.is_finite().then_some(pitch_rad),
                        yaw_rad: yaw_rad.is_finite().then_some(yaw_rad),
                        flags,
                    },
                    _ => JointMsg {
                        name,
                        kind: "hinge",
                        angle_rad: v[0].is_finite().then_some(v[0]),
                        roll_rad: None,
                        pitch_rad: None,
                        yaw_rad: None,
                        flags,
                    },
                });
            }
        }
        // Poses (forward kinematics) feed only MCAP transforms and ticks.
        let poses_ok = (self.mcap.is_some() || self.cfg.collect_ticks)
            && tr.segment_poses_at(&mut self.poses, t_us).is_ok();
        if let Some(w) = &mut self.csv {
            w.write_row(&EstimateRow {
                t_s,
                quats: &self.quats,
                joints: &self.joint_vals,
                quats_6d: &self.quats_6d,
                flags: &self.flags,
                joint_flags: &self.joint_flags,
            })
            .map_err(|e| Error::Input {
                path: "estimates output".into(),
                message: format!("cannot write: {e}"),
            })?;
        }
        self.rows += 1;
        if let Some(m) = &mut self.mcap {
            for (seg, &sensor) in self.segment_sensor.iter().enumerate() {
                if self.in_tick[sensor] {
                    let name = &self.sensors[sensor].name;
                    m.write_orientation(name, t_ns, t_us, self.quats[seg], self.flags[seg])?;
                }
            }
            if !joint_msgs.is_empty() {
                m.write_joints(t_ns, t_us, &joint_msgs)?;
            }
            if poses_ok {
                let transforms: Vec<Transform> = self
                    .chain
                    .spec
                    .segments()
                    .iter()
                    .zip(&self.poses)
                    .map(|(seg, p)| Transform {
                        parent: "world".into(),
                        child: seg.name.as_str().to_string(),
                        translation_m: [p.translation_m.x, p.translation_m.y, p.translation_m.z],
                        rotation_wxyz: [p.rotation.w, p.rotation.i, p.rotation.j, p.rotation.k],
                    })
                    .collect();
                m.write_transforms(t_ns, &transforms)?;
            }
            if t_ns >= self.last_stats_t_ns + 1_000_000_000 {
                let msg = Self::stats_msg(
                    &mut self.sensors,
                    &mut self.last_stats_t_ns,
                    t_ns,
                    self.link_at_frame,
                );
                m.write_stats(t_ns, &msg)?;
            }
        }
        if self.cfg.collect_ticks {
            let sensors = self
                .sensors
                .iter()
                .enumerate()
                .map(|(i, s)| SensorTick {
                    sensor: i,
                    updated: self.in_tick[i],
                    raw: s.last_raw,
                    clean: s.last_clean,
                    gyr_bias_rad_s: s.pipeline.bias_rad_s(),
                    quat: s.tracker_index.map_or([f32::NAN; 4], |seg| self.quats[seg]),
                })
                .collect();
            let joints = (0..self.joint_vals.len())
                .filter_map(|j| {
                    Some(JointTick {
                        joint: j,
                        angles: tr.joint_angles_at(j, t_us)?,
                        flags: tr.joint_flags(j).map_or(0, |f| f.0),
                    })
                })
                .collect();
            self.ticks.push(Tick {
                t_s,
                sensors,
                joints,
                poses: self.poses.clone(),
            });
        }
        self.in_tick.iter_mut().for_each(|x| *x = false);
        Ok(())
    }

    fn score_row(&mut self, row: &CsvRow) {
        let Some(tr) = self.tracker.as_ref() else {
            return;
        };
        // A sensor's first magnetometer reading gives its heading a reference.
        for o in &mut self.errors.orientation {
            let seen = o
                .mag_sensor
                .and_then(|i| row.samples.get(i)?.as_ref())
                .is_some_and(|s| s.mag.iter().all(|v| v.is_finite()));
            if seen {
                o.mag_seen();
            }
        }
        if self.errors.movement_mask && row.movement != Some(true) {
            return;
        }
        // Scored at the row's time, as its estimates row was written (a row without samples:
        // the estimates as they stand).
        let t_us = row
            .samples
            .iter()
            .flatten()
            .map(|s| s.t_us)
            .max()
            .unwrap_or(0);
        let mut k = 0;
        for (gi, seg) in self.gt_quat_sensor.iter().enumerate() {
            let Some(seg) = *seg else { continue };
            let entry = k;
            k += 1;
            let (Some(gt), true) = (
                row.gt_quats.get(gi).copied().flatten(),
                tr.sensor_started(seg),
            ) else {
                continue;
            };
            let Some(est) = tr.sensor_quat_at(seg, t_us) else {
                continue;
            };
            if est.iter().any(|v| !v.is_finite()) {
                continue;
            }
            self.errors.orientation[entry].add(est, gt);
        }
        let mut k = 0;
        for (gi, j) in self.gt_joint_index.iter().enumerate() {
            let Some(j) = *j else { continue };
            let entry = k;
            k += 1;
            let Some(gt) = row.gt_joint_rad.get(gi).copied().flatten() else {
                continue;
            };
            let (j, component) = j;
            if let Some(est) = joint_value_at(tr, j, component, t_us).filter(|v| v.is_finite()) {
                self.errors.joints[entry].add(est, gt);
            }
        }
    }

    /// Feeds every event of `source` to the session (without [`finish`](Self::finish)ing it),
    /// telling `progress` where it stands every [`PROGRESS_EVERY_EVENTS`] events and once at
    /// the end of the source. Returns `Ok(false)` when `progress` broke off the pass.
    pub fn feed_all(
        &mut self,
        source: &mut dyn Source,
        progress: &mut dyn FnMut(PassProgress) -> std::ops::ControlFlow<()>,
    ) -> Result<bool> {
        let mut n = 0u64;
        while let Some(ev) = source.next_event(std::time::Duration::ZERO)? {
            self.feed(ev)?;
            n += 1;
            if n % PROGRESS_EVERY_EVENTS == 0 && progress(PassProgress::of(source, self)).is_break()
            {
                return Ok(false);
            }
        }
        Ok(progress(PassProgress::of(source, self)).is_continue())
    }

    /// Ends the stream: emits pending CAN samples, fixes the sensor set if still discovering,
    /// flushes the estimates. The MCAP sink is returned for the caller to finish (or `None`).
    pub fn finish(&mut self) -> Result<Option<McapSink>> {
        let mut done = Vec::new();
        self.assembler.flush(|r| done.push(r));
        for r in done {
            let t = self.can_clock.unwrap(r.t_us);
            let s = self.sensor_for_module(r.module.get());
            self.push_group(&[(s, Input::Record(r, t))], false, None)?;
        }
        if matches!(self.phase, Phase::Discovering { .. }) {
            if self.sensors.is_empty() {
                return Err(Error::Input {
                    path: self.source.name.clone().into(),
                    message: "no samples in the input (nothing decoded)".into(),
                });
            }
            self.end_discovery()?;
        }
        self.close_tick(None)?;
        if let Some(w) = self.csv.take() {
            w.finish().map_err(|e| Error::Input {
                path: "estimates output".into(),
                message: format!("cannot write: {e}"),
            })?;
        }
        if let Some(m) = &mut self.mcap {
            for early in self.pending_raw.drain(..) {
                m.write_serial_bytes(self.raw_t_ns, &early)?;
            }
            // The totals at the close, whatever the time since the last per-second message.
            let t_ns = self.last_t_ns.max(self.last_stats_t_ns);
            if t_ns > 0 {
                let msg = Self::stats_msg(
                    &mut self.sensors,
                    &mut self.last_stats_t_ns,
                    t_ns,
                    LinkCounts::of(&self.stats),
                );
                m.write_stats(t_ns, &msg)?;
            }
        }
        Ok(self.mcap.take())
    }
}

impl Session {
    /// The `/stats` message at `t_ns` with the link counters `link`; each module's rate is over
    /// the time since the previous message (`last_t_ns`, updated; 0 at the first).
    fn stats_msg(
        sensors: &mut [SensorState],
        last_t_ns: &mut u64,
        t_ns: u64,
        link: LinkCounts,
    ) -> LinkStatsMsg {
        let first = *last_t_ns == 0;
        let dt_s = t_ns.saturating_sub(*last_t_ns) as f64 * 1e-9;
        *last_t_ns = t_ns;
        LinkStatsMsg {
            bytes: link.bytes,
            frames: link.frames,
            crc_errors: link.crc_errors,
            decode_errors: link.decode_errors,
            modules: sensors
                .iter_mut()
                .map(|s| {
                    let rate_hz = if first || dt_s <= 0.0 {
                        0.0
                    } else {
                        s.window_samples as f64 / dt_s
                    };
                    s.window_samples = 0;
                    ModuleStatsMsg {
                        sensor: s.name.clone(),
                        samples: s.stats.samples,
                        drops: s.stats.drops,
                        rate_hz,
                    }
                })
                .collect(),
        }
    }
}

/// The MCAP `mag-calibration` metadata record of one live magnetometer fit.
fn mag_metadata(done: &OnlineMagFit) -> BTreeMap<String, String> {
    let v = |a: [f32; 3]| format!("[{}, {}, {}]", a[0], a[1], a[2]);
    let f = &done.fit;
    BTreeMap::from([
        ("sensor".to_string(), done.sensor.clone()),
        ("model".to_string(), format!("{:?}", f.model)),
        ("mag_hard_iron".to_string(), v(f.hard_iron)),
        (
            "mag_soft_iron".to_string(),
            format!(
                "[{}, {}, {}]",
                v(f.soft_iron[0]),
                v(f.soft_iron[1]),
                v(f.soft_iron[2])
            ),
        ),
        ("mag_field_norm".to_string(), f.field_norm.to_string()),
        ("mag_residual_rel".to_string(), f.residual_rel.to_string()),
        (
            "mag_residual_rel_before".to_string(),
            f.residual_rel_before.to_string(),
        ),
        ("spread".to_string(), f.spread.to_string()),
        ("readings".to_string(), done.readings.to_string()),
        ("refinement".to_string(), done.refinement.to_string()),
        ("applies_after_s".to_string(), format!("{:.6}", done.t_s)),
        ("description".to_string(), done.describe()),
    ])
}

fn axes_metadata(name: &str, est: &HingeAxisEstimate) -> BTreeMap<String, String> {
    let v = |a: [f32; 3]| format!("[{}, {}, {}]", a[0], a[1], a[2]);
    BTreeMap::from([
        ("joint".to_string(), name.to_string()),
        ("axis".to_string(), v(est.axis_child)),
        ("axis_parent".to_string(), v(est.axis_parent)),
        (
            "child_side".to_string(),
            if est.fit_axis_child.is_some() {
                "given"
            } else {
                "estimated"
            }
            .to_string(),
        ),
        ("verdict".to_string(), format!("{:?}", est.fit.verdict)),
        (
            "rms_residual_rad_s".to_string(),
            est.fit.rms_residual_rad_s.to_string(),
        ),
        (
            "rms_rate_rad_s".to_string(),
            est.fit.rms_rate_rad_s.to_string(),
        ),
        (
            "rms_joint_rate_rad_s".to_string(),
            est.fit.rms_joint_rate_rad_s.to_string(),
        ),
        (
            "excitation_ratio".to_string(),
            est.fit.excitation_ratio.to_string(),
        ),
        ("estimated_at_s".to_string(), est.t_s.to_string()),
        ("description".to_string(), est.describe()),
    ])
}

fn input_t_us(i: &Input) -> u64 {
    match i {
        Input::Record(_, t) => *t,
        Input::Si(s) => s.t_us,
    }
}

/// Decodes a raw record to SI with the configured sensor models (no filtering): what the MCAP
/// `/imu/<sensor>/raw` channel carries.
pub fn decode_raw(cfg: &PipelineConfig, rec: &ModuleRecord, t_us: u64) -> ImuSample {
    let mut s = ImuSample::empty(t_us);
    if let Some(words) = rec.acc {
        let d = cfg.acc_model.to_si(words);
        s.acc_m_s2 = d.value;
        s.flags.insert(d.flags.0);
    }
    if let Some(g) = &rec.gyro {
        if let Ok(d) = cfg.gyro_model.to_si(g) {
            s.gyr_rad_s = d.value;
            s.flags.insert(d.flags.0);
        }
    }
    if let (Some(words), imu_core::pipeline::MagModel::Digital(m)) = (rec.mag, cfg.mag_model) {
        let d = m.to_si(words);
        s.mag = d.value;
        s.flags.insert(d.flags.0);
    }
    if rec.flags.contains(imu_proto::RecordFlags::STALE) {
        s.flags.insert(SampleFlags::STALE);
    }
    s
}

/// The chain with the calibration's mounts and hinge axes applied.
pub fn apply_calibration(chain: &LoadedChain, cal: &CalibrationFile) -> Result<LoadedChain> {
    use imu_core::chain::{ChainBuilder, JointDef, JointKind, SegmentDef};
    let spec = &chain.spec;
    let mut b = ChainBuilder::new();
    let err = |e: imu_core::chain::ChainError| Error::Core {
        origin: "calibration applied to the chain".into(),
        message: e.to_string(),
    };
    for seg in spec.segments() {
        let mount = cal
            .sensor
            .get(seg.sensor.as_str())
            .and_then(|c| c.mount)
            .or(seg.mount_declared.then(|| {
                let q = seg.mount;
                [q.w, q.i, q.j, q.k]
            }));
        let def = SegmentDef {
            name: seg.name.as_str(),
            sensor: seg.sensor.as_str(),
            mount,
            length_m: None,
            offset_m: seg
                .geometry_declared
                .then(|| [seg.offset_m.x, seg.offset_m.y, seg.offset_m.z]),
        };
        b.add_segment(&def).map_err(err)?;
    }
    for j in spec.joints() {
        let kind = match j.kind {
            Kind::Hinge { axis } => JointKind::Hinge {
                axis: cal
                    .joint
                    .get(j.name.as_str())
                    .map(|c| c.axis)
                    .or(axis.map(|a| [a.x, a.y, a.z])),
            },
            Kind::Spherical => JointKind::Spherical,
        };
        let parent = spec
            .segment(j.parent)
            .map(|s| s.name.as_str())
            .unwrap_or_default();
        let child = spec
            .segment(j.child)
            .map(|s| s.name.as_str())
            .unwrap_or_default();
        b.add_joint(&JointDef {
            name: j.name.as_str(),
            parent,
            child,
            kind,
            method: j.method,
        })
        .map_err(err)?;
    }
    let spec = b.build().map_err(err)?;
    Ok(LoadedChain {
        spec,
        path: chain.path.clone(),
        text: chain.text.clone(),
        modules: chain.modules.clone(),
        rigid_groups: chain.rigid_groups.clone(),
        start_angles: chain.start_angles.clone(),
    })
}

/// `m<N>` for module `N` (re-exported for front ends).
pub fn default_module_name(id: u8) -> String {
    module_name(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sensor without magnetometer is scored as BROAD scores 6D: one constant heading offset
    /// (here 179.8° ± 0.5°, across the ±180° wrap) is removed before the total and heading
    /// errors: what remains is the offset's variation (0.5° amplitude, 0.354° RMS) and the
    /// inclination error (±1° about x).
    #[test]
    fn six_d_scoring_removes_one_constant_heading_offset() {
        use nalgebra::{UnitQuaternion, Vector3};
        let entry = |six_d: bool| {
            let mut o = OrientationScore::new("a".into(), None);
            if !six_d {
                o.mag_seen();
            }
            ErrorTable {
                orientation: vec![o],
                ..ErrorTable::default()
            }
        };
        let (mut six, mut nine) = (entry(true), entry(false));
        let wxyz = |q: UnitQuaternion<f64>| [q.w as f32, q.i as f32, q.j as f32, q.k as f32];
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            let gt = UnitQuaternion::from_euler_angles(0.3 * t.sin(), 0.2 * t.cos(), 0.5 * t);
            let offset = (179.8 + 0.5 * (0.7 * t).sin()).to_radians();
            let tilt = if k % 2 == 0 { 1f64 } else { -1.0 }.to_radians();
            let est = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), offset)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt)
                * gt;
            let (est, gt) = (wxyz(est), wxyz(gt));
            for table in [&mut six, &mut nine] {
                table.orientation[0].add(est, gt);
            }
        }
        let rows = |t: &ErrorTable| -> Vec<f64> { t.rows().iter().map(|r| r.2).collect() };
        let (r6, r9) = (rows(&six), rows(&nine));
        // total, heading, inclination
        assert!(
            (r6[2] - 1.0).abs() < 0.01 && (r9[2] - 1.0).abs() < 0.01,
            "{r6:?} {r9:?}"
        );
        let varying = 0.5 / 2f64.sqrt();
        assert!((r6[1] - varying).abs() < 0.01, "heading {}", r6[1]);
        let total = (1.0 + varying * varying).sqrt();
        assert!((r6[0] - total).abs() < 0.01, "total {} vs {total}", r6[0]);
        assert!(r9[1] > 170.0 && r9[0] > 170.0, "raw {r9:?}");
        assert_eq!(six.six_d_names(), vec!["a"]);
        assert!(nine.six_d_names().is_empty());
    }

    /// Every `/stats` message counts the link up to the frame whose samples it counts (the bytes
    /// arrive in chunks of ~100 frames, decoded before their samples are processed), so frames
    /// and each module's samples agree in every message; the last one, at the close, has the
    /// totals.
    #[test]
    fn stats_messages_count_the_link_with_the_samples_and_end_with_the_totals() {
        use crate::sim_source::SimSource;
        use crate::sources::Source;
        let path = std::env::temp_dir().join(format!("imu-io-stats-{}.mcap", std::process::id()));
        let mut src = SimSource::new("fanuc-exp2", 1, Some(4.5), false).unwrap();
        let mut cfg = SessionConfig {
            module_pipelines: src.module_pipelines(),
            ..SessionConfig::default()
        };
        cfg.chain = Some(
            crate::chain_toml::parse_chain(std::path::Path::new("sim.toml"), &src.chain_toml())
                .unwrap(),
        );
        let mut session = Session::new(cfg, src.info(), None).unwrap();
        session
            .set_mcap_output(
                McapSink::create(&path, crate::mcap_io::McapOptions::default()).unwrap(),
            )
            .unwrap();
        // The link's bytes as a file or a port delivers them: in chunks of many frames.
        let mut wire = Vec::new();
        while let Some(ev) = src.next_event(std::time::Duration::ZERO).unwrap() {
            if let SourceEvent::SerialBytes { bytes, .. } = ev {
                wire.extend_from_slice(&bytes);
            }
        }
        for chunk in wire.chunks(4096) {
            session
                .feed(SourceEvent::SerialBytes {
                    t_ns: None,
                    bytes: chunk.to_vec(),
                })
                .unwrap();
        }
        session.finish().unwrap().unwrap().finish().unwrap();
        let link = session.link_stats().clone();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let mut stats = Vec::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic == "/stats" {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                stats.push(v);
            }
        }
        assert!(stats.len() >= 5, "{}", stats.len());
        for v in &stats {
            let frames = v["frames"].as_u64().unwrap();
            // (The thesis network's modules sample on their own clocks: a frame carries 0–2
            // records of a module, so the counts differ by a few; a chunk ahead is ~100.)
            for module in v["modules"].as_array().unwrap() {
                let samples = module["samples"].as_u64().unwrap();
                assert!(frames.abs_diff(samples) <= 5, "{v}");
            }
        }
        let last = stats.last().unwrap();
        assert_eq!(last["bytes"].as_u64().unwrap(), link.bytes, "{last}");
        assert_eq!(last["frames"].as_u64().unwrap(), link.frames, "{last}");
    }

    /// A sensor's first magnetometer reading ends its 6D scoring: from then on it is scored as
    /// 9D, and what was scored before (with no heading reference) no longer counts.
    #[test]
    fn a_first_magnetometer_reading_scores_the_sensor_as_9d_from_then_on() {
        let mut o = OrientationScore::new("a".into(), Some(0));
        let gt = [1.0, 0.0, 0.0, 0.0];
        // 90° off in heading, then exact.
        let off = [0.5f32.sqrt(), 0.0, 0.0, 0.5f32.sqrt()];
        for _ in 0..10 {
            o.add(off, gt);
        }
        assert!(o.six_d && o.samples == 10 && o.six_d_errors.values.len() == 10);
        o.mag_seen();
        for _ in 0..5 {
            o.add(gt, gt);
        }
        assert!(!o.six_d && o.six_d_errors.values.is_empty());
        let table = ErrorTable {
            orientation: vec![o],
            ..ErrorTable::default()
        };
        let rows = table.rows();
        assert_eq!(rows[0].1, 5, "{rows:?}");
        assert!(rows.iter().all(|r| r.2.abs() < 1e-6), "{rows:?}");
        assert!(table.six_d_names().is_empty());
    }

    /// Ground truth that no processed sample ever reaches (a sensor the session does not track,
    /// or no samples at all) waits in bounded queues: the newest `GT_PENDING_MAX` of each are
    /// kept, in order; a message outside a movement phase is not queued.
    #[test]
    fn ground_truth_no_sample_reaches_stays_within_its_bound() {
        use crate::sources::GroundTruth;
        let info = SourceInfo {
            kind: "test",
            name: "gt".into(),
            settings: Default::default(),
        };
        let mut session = Session::new(SessionConfig::default(), info, None).unwrap();
        let n = GT_PENDING_MAX as u64 + 1000;
        for k in 0..n {
            for ev in [
                GroundTruth::Orientation {
                    sensor: "ghost".into(),
                    t_us: k,
                    quat_wxyz: [1.0, 0.0, 0.0, 0.0],
                    movement: None,
                },
                GroundTruth::Joints {
                    t_us: k,
                    angles_rad: vec![("knee".into(), 0.1)],
                    movement: Some(true),
                },
                GroundTruth::Joints {
                    t_us: k,
                    angles_rad: vec![("knee".into(), 0.2)],
                    movement: Some(false),
                },
            ] {
                session.feed(SourceEvent::GroundTruth(ev)).unwrap();
            }
        }
        let p = &session.gt_pending;
        let ghost = &p.orientation["ghost"];
        assert_eq!(ghost.len(), GT_PENDING_MAX);
        assert_eq!(ghost.front().map(|m| m.0), Some(n - GT_PENDING_MAX as u64));
        assert_eq!(ghost.back().map(|m| m.0), Some(n - 1));
        assert_eq!(p.joints.len(), GT_PENDING_MAX);
        assert!(p.joints.iter().all(|(_, a)| a[0].1 == 0.1));
        assert_eq!(p.joints.back().map(|m| m.0), Some(n - 1));
        assert!(session.error_table().is_none());
    }

    /// Beyond the limit the kept readings are thinned evenly: every one of the first, every
    /// second or fourth of the later ones, first and last kept, never more than the limit.
    #[test]
    fn mag_readings_thin_evenly_within_the_limit() {
        let mut r = MagReadings::default();
        let n = 2 * MAG_READINGS_MAX + MAG_READINGS_MAX / 2;
        for k in 0..n {
            r.push([k as f32, 0.0, 0.0]);
        }
        assert!(r.values.len() <= MAG_READINGS_MAX, "{}", r.values.len());
        assert!(r.values.len() > MAG_READINGS_MAX / 2, "{}", r.values.len());
        assert_eq!(r.values[0][0], 0.0);
        let step = r.values[1][0] - r.values[0][0];
        assert!(
            r.values.windows(2).all(|w| w[1][0] - w[0][0] == step),
            "even spacing"
        );
        assert!(
            n as f32 - r.values.last().unwrap()[0] <= step,
            "reaches the end"
        );
    }
}
