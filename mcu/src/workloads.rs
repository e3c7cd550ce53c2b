//! The workloads run on the MCU and on the host: each is fed the same vector file and reports
//! the same outputs, so the two runs can be compared number by number.

use imu_core::calib::CalibError;
use imu_core::calib::magnetic::{MagCalibrator, MagCriteria, MagModel};
use imu_core::chain::{ChainBuilder, ChainError, ChainSpec, JointDef, JointKind, SegmentDef};
use imu_core::kalman::AccKfParams;
use imu_core::orientation::{OriFilter, OriOutput, OriParams};
use imu_core::pipeline::{Calibration, ModulePipeline, PipelineConfig, PipelineError};
use imu_core::tracker::{JointAngles, Tracker, TrackerConfig};
use imu_core::types::STANDARD_GRAVITY_M_S2;
use imu_core::{ImuSample, SampleFlags};
use imu_proto::{GyroRaw, ModuleId, ModuleRecord};

use crate::vectors::{VecSample, Vectors};

/// Where a workload's results go: one line per call, `out <workload> <step> <hex f32>...`.
pub trait Sink {
    /// Reports the values of `workload` after time step `step`.
    fn values(&mut self, workload: &str, step: usize, values: &[f32]);
}

/// Every how many time steps a workload reports its state.
pub const REPORT_EVERY: usize = 50;

/// One algorithm under test, stepped once per time step of the vector file.
pub trait Workload: Sized {
    /// Name in the output and in the benchmark line.
    const NAME: &'static str;
    /// How many "units" one step is (updates of one filter, links of a chain): the cost
    /// per unit is the cost per step divided by this.
    const UNITS_PER_STEP: usize = 1;
    /// Builds the workload for the vectors' rate and sensor count.
    fn new(v: &Vectors<'_>) -> Self;
    /// One time step; `samples` holds every sensor's record of this step (index = sensor).
    fn step(&mut self, samples: &[VecSample]);
    /// Writes the reported state into `out`, returns how many values were written.
    fn report(&self, out: &mut [f32]) -> usize;
}

/// Most sensors a workload step takes.
pub const MAX_SENSORS: usize = 32;

/// Loads the records of time step `step` into `buf`; returns the filled part.
pub fn load_step<'b>(
    v: &Vectors<'_>,
    step: usize,
    buf: &'b mut [VecSample; MAX_SENSORS],
) -> &'b [VecSample] {
    let k = v.sensors.min(MAX_SENSORS);
    for (s, slot) in buf.iter_mut().enumerate().take(k) {
        *slot = v.get(step, s);
    }
    &buf[..k]
}

/// Runs `W` over every time step of `v` and reports its state every [`REPORT_EVERY`] steps
/// and after the last step.
pub fn run_and_report<W: Workload>(v: &Vectors<'_>, sink: &mut dyn Sink) {
    let mut w = W::new(v);
    let mut buf = [VecSample::default(); MAX_SENSORS];
    let mut out = [0.0f32; 64];
    for step in 0..v.steps {
        let samples = load_step(v, step, &mut buf);
        w.step(samples);
        if (step + 1) % REPORT_EVERY == 0 || step + 1 == v.steps {
            let n = w.report(&mut out);
            sink.values(W::NAME, step, &out[..n]);
        }
    }
}

fn quat_out(q: [f32; 4], out: &mut [f32]) -> usize {
    out[..4].copy_from_slice(&q);
    4
}

/// Peer: `ahrs` 0.8 `Madgwick::update_imu` (β = 0.1) on sensor 0.
#[derive(Debug)]
pub struct PeerMadgwick(ahrs::Madgwick<f32>);

impl Workload for PeerMadgwick {
    const NAME: &'static str = "peer_ahrs_madgwick6d";
    fn new(v: &Vectors<'_>) -> Self {
        Self(ahrs::Madgwick::new(v.dt_s(), 0.1))
    }
    fn step(&mut self, samples: &[VecSample]) {
        use ahrs::Ahrs;
        let s = &samples[0];
        let g = nalgebra034::Vector3::from(s.gyr_rad_s);
        let a = nalgebra034::Vector3::from(s.acc_m_s2);
        // A zero accelerometer norm is the only error; the state is then left unchanged.
        let _ = self.0.update_imu(&g, &a);
    }
    fn report(&self, out: &mut [f32]) -> usize {
        let q = self.0.quat;
        quat_out([q.w, q.i, q.j, q.k], out)
    }
}

/// Peer: `uf-ahrs` 0.2 `Vqf::update_imu` (default parameters) on sensor 0.
pub struct PeerUfVqf(uf_ahrs::Vqf);

impl core::fmt::Debug for PeerUfVqf {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("PeerUfVqf")
    }
}

impl Workload for PeerUfVqf {
    const NAME: &'static str = "peer_uf_ahrs_vqf6d";
    fn new(v: &Vectors<'_>) -> Self {
        let dt = core::time::Duration::from_micros(1_000_000 / v.rate_hz as u64);
        Self(uf_ahrs::Vqf::new(dt, uf_ahrs::VqfParams::default()))
    }
    fn step(&mut self, samples: &[VecSample]) {
        use uf_ahrs::Ahrs;
        let s = &samples[0];
        let _ = self.0.update_imu(
            nalgebra::Vector3::from(s.gyr_rad_s),
            nalgebra::Vector3::from(s.acc_m_s2),
        );
    }
    fn report(&self, out: &mut [f32]) -> usize {
        let q = self.0.heading_orientation();
        quat_out([q.w, q.i, q.j, q.k], out)
    }
}

fn sample_of(s: &VecSample) -> ImuSample {
    ImuSample {
        t_us: u64::from(s.t_us),
        acc_m_s2: s.acc_m_s2,
        gyr_rad_s: s.gyr_rad_s,
        mag: s.mag,
        flags: SampleFlags(0),
    }
}

fn sample_out(o: &ImuSample, errors: u32, out: &mut [f32]) -> usize {
    out[..3].copy_from_slice(&o.gyr_rad_s);
    out[3..6].copy_from_slice(&o.acc_m_s2);
    out[6] = f32::from(o.flags.0);
    out[7] = errors as f32;
    8
}

/// A `ModulePipeline` on sensor 0 with its last output and error count (what the pipeline
/// workloads share).
#[derive(Debug)]
struct PipelineRun {
    p: ModulePipeline,
    last: ImuSample,
    errors: u32,
}

// The helpers are inlined so that each workload's counted step stays the code it was when
// written out per workload (out of line: +2 instructions per pipeline update measured).
impl PipelineRun {
    #[inline(always)]
    fn new(config: PipelineConfig) -> Self {
        Self {
            p: ModulePipeline::new(config),
            last: ImuSample::empty(0),
            errors: 0,
        }
    }

    /// Keeps a pipeline result: the clean sample, or one more error.
    #[inline(always)]
    fn keep(&mut self, result: Result<ImuSample, PipelineError>) {
        match result {
            Ok(o) => self.last = o,
            Err(_) => self.errors += 1,
        }
    }

    /// One SI sample through `process_sample`.
    #[inline(always)]
    fn process(&mut self, s: &VecSample) {
        let result = self.p.process_sample(&sample_of(s));
        self.keep(result);
    }

    fn report(&self, out: &mut [f32]) -> usize {
        sample_out(&self.last, self.errors, out)
    }
}

/// Ours: H2's `ModulePipeline::process_sample` (SI entry: median(3) on the gyro, bias removal,
/// rest detection, low-pass bias tracking, thesis gyro KF; `PipelineConfig::default()`) on
/// sensor 0.
#[derive(Debug)]
pub struct Pipeline(PipelineRun);

impl Workload for Pipeline {
    const NAME: &'static str = "pipeline";
    fn new(_: &Vectors<'_>) -> Self {
        Self(PipelineRun::new(PipelineConfig::default()))
    }
    fn step(&mut self, samples: &[VecSample]) {
        self.0.process(&samples[0]);
    }
    fn report(&self, out: &mut [f32]) -> usize {
        self.0.report(out)
    }
}

/// Ours: the same pipeline with the thesis accelerometer KF on as well (gyro KF + acc KF).
#[derive(Debug)]
pub struct PipelineAccKf(PipelineRun);

impl Workload for PipelineAccKf {
    const NAME: &'static str = "pipeline_acc_kf";
    fn new(_: &Vectors<'_>) -> Self {
        let calibration = Calibration {
            acc_rest_mean_m_s2: [0.0, 0.0, STANDARD_GRAVITY_M_S2],
            ..Calibration::NONE
        };
        Self(PipelineRun::new(PipelineConfig {
            acc_kf: Some(AccKfParams::default()),
            calibration,
            ..PipelineConfig::default()
        }))
    }
    fn step(&mut self, samples: &[VecSample]) {
        self.0.process(&samples[0]);
    }
    fn report(&self, out: &mut [f32]) -> usize {
        let n = self.0.report(out);
        match self.0.p.acc_kf() {
            Some(kf) => {
                for (i, k) in kf.iter().enumerate() {
                    out[n + i] = k.velocity_m_s();
                }
                n + 3
            }
            None => n,
        }
    }
}

/// Ours: the pipeline from the raw record (`process_record`: LIS331DLH + LPR503AL sensor models,
/// then as [`Pipeline`]) on sensor 0.
#[derive(Debug)]
pub struct PipelineRaw {
    run: PipelineRun,
    seq: u8,
}

impl Workload for PipelineRaw {
    const NAME: &'static str = "pipeline_raw";
    fn new(_: &Vectors<'_>) -> Self {
        Self {
            run: PipelineRun::new(PipelineConfig::default()),
            seq: 0,
        }
    }
    fn step(&mut self, samples: &[VecSample]) {
        let s = &samples[0];
        let Some(id) = ModuleId::new(0) else { return };
        let mut rec = ModuleRecord::empty(id, s.t_us);
        rec.sample_seq = self.seq;
        rec.acc = Some(s.acc_raw);
        rec.gyro = Some(GyroRaw::Adc2(s.gyr_adc));
        self.seq = self.seq.wrapping_add(1);
        let result = self.run.p.process_record(&rec, u64::from(s.t_us));
        self.run.keep(result);
    }
    fn report(&self, out: &mut [f32]) -> usize {
        self.run.report(out)
    }
}

fn ori_out(o: &OriOutput, out: &mut [f32]) -> usize {
    out[..4].copy_from_slice(&o.quat);
    out[4..8].copy_from_slice(&o.quat_6d);
    out[8..11].copy_from_slice(&o.bias_rad_s);
    out[11] = f32::from(o.flags.0);
    12
}

/// Ours: H4's `OriFilter::update` on sensor 0: with `OriParams::default()` (gyro +
/// accelerometer + magnetometer) when `MAG`, otherwise `OriParams::six_d()` (gyro +
/// accelerometer; the sample's magnetometer is blanked).
#[derive(Debug)]
pub struct Orientation<const MAG: bool> {
    f: OriFilter,
    last: Option<OriOutput>,
}

/// The 6D orientation workload.
pub type Orientation6d = Orientation<false>;
/// The 9D orientation workload.
pub type Orientation9d = Orientation<true>;

impl<const MAG: bool> Workload for Orientation<MAG> {
    const NAME: &'static str = if MAG {
        "orientation9d"
    } else {
        "orientation6d"
    };
    fn new(_: &Vectors<'_>) -> Self {
        Self {
            f: OriFilter::new(if MAG {
                OriParams::default()
            } else {
                OriParams::six_d()
            }),
            last: None,
        }
    }
    fn step(&mut self, samples: &[VecSample]) {
        let mut s = sample_of(&samples[0]);
        if !MAG {
            s.mag = [f32::NAN; 3];
        }
        self.last = Some(self.f.update(&s));
    }
    fn report(&self, out: &mut [f32]) -> usize {
        self.last.as_ref().map_or(0, |o| ori_out(o, out))
    }
}

const SENSOR_NAMES: [&str; 32] = [
    "s0", "s1", "s2", "s3", "s4", "s5", "s6", "s7", "s8", "s9", "s10", "s11", "s12", "s13", "s14",
    "s15", "s16", "s17", "s18", "s19", "s20", "s21", "s22", "s23", "s24", "s25", "s26", "s27",
    "s28", "s29", "s30", "s31",
];
const SEGMENT_NAMES: [&str; 32] = [
    "seg0", "seg1", "seg2", "seg3", "seg4", "seg5", "seg6", "seg7", "seg8", "seg9", "seg10",
    "seg11", "seg12", "seg13", "seg14", "seg15", "seg16", "seg17", "seg18", "seg19", "seg20",
    "seg21", "seg22", "seg23", "seg24", "seg25", "seg26", "seg27", "seg28", "seg29", "seg30",
    "seg31",
];
const JOINT_NAMES: [&str; 32] = [
    "j0", "j1", "j2", "j3", "j4", "j5", "j6", "j7", "j8", "j9", "j10", "j11", "j12", "j13", "j14",
    "j15", "j16", "j17", "j18", "j19", "j20", "j21", "j22", "j23", "j24", "j25", "j26", "j27",
    "j28", "j29", "j30", "j31",
];

/// The serial chain the host generator moves: `links` segments (rigid links, one sensor each)
/// of 0.3 m along x; joint i (segment i−1 → i, i ≥ 1) a hinge about z, y, x for
/// i mod 3 = 0, 1, 2.
#[allow(clippy::result_large_err)] // ChainError (imu-core's) carries the offending names
pub fn build_chain(links: usize) -> Result<ChainSpec, ChainError> {
    const AXES: [[f32; 3]; 3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]];
    let mut b = ChainBuilder::new();
    for i in 0..links {
        b.add_segment(
            &SegmentDef::new(SEGMENT_NAMES[i], SENSOR_NAMES[i]).offset_m([0.3, 0.0, 0.0]),
        )?;
    }
    for i in 1..links {
        b.add_joint(&JointDef::new(
            JOINT_NAMES[i],
            SEGMENT_NAMES[i - 1],
            SEGMENT_NAMES[i],
            JointKind::Hinge {
                axis: Some(AXES[i % 3]),
            },
        ))?;
    }
    b.build()
}

/// Reads every joint angle (what a firmware sends out each step); returns their sum so the
/// reads cannot be optimised away.
pub fn read_joint_angles(t: &Tracker) -> f32 {
    let mut sum = 0.0;
    for j in 0..t.joint_count() {
        sum += match t.joint_angles(j) {
            Some(JointAngles::Hinge { angle_rad }) => angle_rad,
            Some(JointAngles::Spherical {
                roll_rad,
                pitch_rad,
                yaw_rad,
            }) => roll_rad + pitch_rad + yaw_rad,
            None => 0.0,
        };
    }
    sum
}

/// A tracker on the [`build_chain`] chain of `links` links, if the vectors have that many
/// sensors (and the chain builds).
// Inlined: out of line, it changes LTO's inlining around the tracker and with it the counted
// chain steps (+2.5 instructions per link measured).
#[inline(always)]
fn chain_tracker(v: &Vectors<'_>, links: usize, config: &TrackerConfig) -> Option<Tracker> {
    (v.sensors >= links)
        .then(|| build_chain(links).ok())
        .flatten()
        .and_then(|c| Tracker::new(&c, config).ok())
}

/// Reports the tracker's joint angles, the last sensor's quaternion and the error count; a
/// single NaN when there is no tracker.
fn tracker_out(t: Option<&Tracker>, errors: u32, out: &mut [f32]) -> usize {
    let Some(t) = t else {
        out[0] = f32::NAN;
        return 1;
    };
    let mut n = 0;
    for j in 0..t.joint_count() {
        out[n] = match t.joint_angles(j) {
            Some(JointAngles::Hinge { angle_rad }) => angle_rad,
            Some(JointAngles::Spherical { roll_rad, .. }) => roll_rad,
            None => f32::NAN,
        };
        n += 1;
    }
    if let Some(q) = t.sensor_quat(t.sensor_count() - 1) {
        out[n..n + 4].copy_from_slice(&q);
        n += 4;
    }
    out[n] = errors as f32;
    n + 1
}

/// Ours: H3's `Tracker` on a chain of `LINKS` links (segments, one sensor each) joined by
/// `LINKS − 1` hinges; `THESIS` = `TrackerConfig::thesis()` (differential method, gyro roots),
/// otherwise `TrackerConfig::default()` ("best"). One step = every sensor updated once, then
/// every joint angle read. One unit = one link (one sensor update and its joint).
#[derive(Debug)]
pub struct Chain<const LINKS: usize, const THESIS: bool = false> {
    t: Option<Tracker>,
    errors: u32,
}

impl<const LINKS: usize, const THESIS: bool> Workload for Chain<LINKS, THESIS> {
    const NAME: &'static str = match (LINKS, THESIS) {
        (2, false) => "chain_2links",
        (6, false) => "chain_6links",
        (32, false) => "chain_32links",
        (2, true) => "chain_thesis_2links",
        (6, true) => "chain_thesis_6links",
        (32, true) => "chain_thesis_32links",
        _ => "chain",
    };
    const UNITS_PER_STEP: usize = LINKS;
    fn new(v: &Vectors<'_>) -> Self {
        let cfg = if THESIS {
            TrackerConfig::thesis()
        } else {
            TrackerConfig::default()
        };
        Self {
            t: chain_tracker(v, LINKS, &cfg),
            errors: 0,
        }
    }
    fn step(&mut self, samples: &[VecSample]) {
        let Some(t) = self.t.as_mut() else { return };
        for (i, s) in samples.iter().enumerate().take(LINKS) {
            if t.update(i, &sample_of(s)).is_err() {
                self.errors += 1;
            }
        }
        core::hint::black_box(read_joint_angles(t));
    }
    fn report(&self, out: &mut [f32]) -> usize {
        tracker_out(self.t.as_ref(), self.errors, out)
    }
}

/// Links (segments, sensors) of the firmware example.
pub const FIRMWARE_LINKS: usize = 6;

/// The whole firmware path for a 6-link chain (6 sensors, 5 hinges): every sensor's sample goes through its own
/// `ModulePipeline` (SI entry), its own 6D `OriFilter`, then the `Tracker`. Reports joint
/// angles, the last sensor's tracker and filter quaternions.
#[derive(Debug)]
pub struct Firmware {
    pipes: [ModulePipeline; FIRMWARE_LINKS],
    filters: [OriFilter; FIRMWARE_LINKS],
    last_quat: [f32; 4],
    t: Option<Tracker>,
    errors: u32,
}

impl Workload for Firmware {
    const NAME: &'static str = "firmware_6links";
    const UNITS_PER_STEP: usize = FIRMWARE_LINKS;
    fn new(v: &Vectors<'_>) -> Self {
        let t = chain_tracker(v, FIRMWARE_LINKS, &TrackerConfig::default());
        Self {
            pipes: [ModulePipeline::new(PipelineConfig::default()); FIRMWARE_LINKS],
            filters: [OriFilter::new(OriParams::six_d()); FIRMWARE_LINKS],
            last_quat: [f32::NAN; 4],
            t,
            errors: 0,
        }
    }
    fn step(&mut self, samples: &[VecSample]) {
        let Some(t) = self.t.as_mut() else { return };
        for (i, s) in samples.iter().enumerate().take(FIRMWARE_LINKS) {
            let mut raw = sample_of(s);
            raw.mag = [f32::NAN; 3];
            let Ok(clean) = self.pipes[i].process_sample(&raw) else {
                self.errors += 1;
                continue;
            };
            let o = self.filters[i].update(&clean);
            if i == FIRMWARE_LINKS - 1 {
                self.last_quat = o.quat_6d;
            }
            if t.update(i, &clean).is_err() {
                self.errors += 1;
            }
        }
        core::hint::black_box(read_joint_angles(t));
    }
    fn report(&self, out: &mut [f32]) -> usize {
        let n = tracker_out(self.t.as_ref(), self.errors, out);
        if self.t.is_none() {
            return n;
        }
        out[n..n + 4].copy_from_slice(&self.last_quat);
        n + 4
    }
}

/// Magnetometer calibration on the device: each step adds the last sensor's reading (the
/// chain's tip, which turns about every axis) to a [`MagCalibrator`] (its `f64` sums are
/// soft-float on the M4F); a report fits hard and soft iron (`MagModel::Auto`, default criteria):
/// `[model (1 hard, 2 hard + soft), offset x, y, z, field, spread, residual]`, or `[-1, code]`
/// when the fit is refused.
#[derive(Debug)]
pub struct MagCalib(MagCalibrator);

impl Workload for MagCalib {
    const NAME: &'static str = "mag_calib_push";
    fn new(_: &Vectors<'_>) -> Self {
        Self(MagCalibrator::new())
    }
    fn step(&mut self, samples: &[VecSample]) {
        if let Some(s) = samples.last() {
            self.0.push(s.mag);
        }
    }
    fn report(&self, out: &mut [f32]) -> usize {
        match self.0.fit(MagModel::Auto, &MagCriteria::default()) {
            Ok(f) => {
                out[0] = if f.model == MagModel::HardIron {
                    1.0
                } else {
                    2.0
                };
                out[1..4].copy_from_slice(&f.hard_iron);
                out[4] = f.field_norm;
                out[5] = f.spread;
                out[6] = f.residual_rel;
                7
            }
            Err(e) => {
                out[0] = -1.0;
                out[1] = match e {
                    CalibError::TooFewSamples { got, .. } => got as f32,
                    CalibError::NotExcited { ratio, .. } => 1000.0 + ratio,
                    CalibError::OutOfRange { value, .. } => 2000.0 + value,
                    _ => 3000.0,
                };
                2
            }
        }
    }
}

/// Reference: one `libm::sinf` + one `libm::cosf` (what a rotation-vector → quaternion step
/// calls). On the M4F libm's `sinf`/`cosf` evaluate their kernels in f64, i.e. in soft-float.
#[derive(Debug)]
pub struct LibmSinCos(f32);

impl Workload for LibmSinCos {
    const NAME: &'static str = "ref_libm_sinf_cosf";
    fn new(_: &Vectors<'_>) -> Self {
        Self(0.0)
    }
    fn step(&mut self, samples: &[VecSample]) {
        let x = samples[0].gyr_rad_s[0] * 1e-3;
        self.0 += libm::sinf(x) + libm::cosf(x);
    }
    fn report(&self, out: &mut [f32]) -> usize {
        out[0] = self.0;
        1
    }
}

/// Reference: one `libm::sqrtf` (software on thumbv7em: libm has no `vsqrt.f32` path there).
#[derive(Debug)]
pub struct LibmSqrt(f32);

impl Workload for LibmSqrt {
    const NAME: &'static str = "ref_libm_sqrtf";
    fn new(_: &Vectors<'_>) -> Self {
        Self(0.0)
    }
    fn step(&mut self, samples: &[VecSample]) {
        self.0 += libm::sqrtf(samples[0].acc_m_s2[2].abs());
    }
    fn report(&self, out: &mut [f32]) -> usize {
        out[0] = self.0;
        1
    }
}

/// The empty workload: loads the step's records and does nothing (the counting baseline).
#[derive(Debug)]
pub struct Empty;

impl Workload for Empty {
    const NAME: &'static str = "empty";
    fn new(_: &Vectors<'_>) -> Self {
        Self
    }
    fn step(&mut self, samples: &[VecSample]) {
        core::hint::black_box(samples);
    }
    fn report(&self, _: &mut [f32]) -> usize {
        0
    }
}

/// Calls `$m!(<workload type>, args...)` for every workload, in report order (the firmware
/// and the host use this one list, so both print the same workloads).
#[macro_export]
macro_rules! for_each_workload {
    ($m:ident $(, $args:expr)*) => {
        $m!($crate::workloads::Pipeline $(, $args)*);
        $m!($crate::workloads::PipelineAccKf $(, $args)*);
        $m!($crate::workloads::PipelineRaw $(, $args)*);
        $m!($crate::workloads::Orientation6d $(, $args)*);
        $m!($crate::workloads::Orientation9d $(, $args)*);
        $m!($crate::workloads::Chain<2> $(, $args)*);
        $m!($crate::workloads::Chain<6> $(, $args)*);
        $m!($crate::workloads::Chain<32> $(, $args)*);
        $m!($crate::workloads::Chain<2, true> $(, $args)*);
        $m!($crate::workloads::Chain<6, true> $(, $args)*);
        $m!($crate::workloads::Chain<32, true> $(, $args)*);
        $m!($crate::workloads::Firmware $(, $args)*);
        $m!($crate::workloads::PeerMadgwick $(, $args)*);
        $m!($crate::workloads::PeerUfVqf $(, $args)*);
        $m!($crate::workloads::MagCalib $(, $args)*);
        $m!($crate::workloads::LibmSinCos $(, $args)*);
        $m!($crate::workloads::LibmSqrt $(, $args)*);
    };
}
