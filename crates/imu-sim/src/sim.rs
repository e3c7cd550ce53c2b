//! The simulation: modules sampling a moving chain, in master-arrival order.

use imu_core::{ImuSample, SampleFlags};
use imu_proto::{GyroRaw, ModuleId, ModuleRecord, RecordFlags, StatusRaw};
use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

use crate::SimError;
use crate::kinematics::ChainModel;
use crate::scenario::Scenario;
use crate::sensors::{Day, GyroHardware, ModuleErrors, ModuleHardware, to_f32};

/// Earth's magnetic field in the world frame, µT (world x east, y north, z up; 62° dip).
pub const WORLD_FIELD_UT: [f64; 3] = [0.0, 21.0, -40.0];

/// Options of one simulation run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Seed of the sensor errors, noise and timing (same seed → identical output).
    pub seed: u64,
    /// Duration in seconds (`None` = the scenario's default).
    pub duration_s: Option<f64>,
    /// Which day's bias applies.
    pub day: Day,
}

impl SimOptions {
    /// The default options ([`SimOptions::default`]: seed 1, experiment day) for a run of
    /// `duration_s` seconds.
    pub fn seconds(duration_s: f64) -> Self {
        Self {
            duration_s: Some(duration_s),
            ..Self::default()
        }
    }
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            duration_s: None,
            day: Day::Experiment,
        }
    }
}

/// Ground truth of one module-sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleTruth {
    /// True instant of the accelerometer sample, s (simulation clock).
    pub t_s: f64,
    /// True sensor → world rotation at `t_s`, `[w, x, y, z]` (includes the misalignment).
    pub q_world_sensor: [f64; 4],
    /// Nominal segment frame → world rotation of the tracked segment this sensor carries,
    /// `[w, x, y, z]` (identity when the sensor carries no segment).
    pub q_world_segment: [f64; 4],
    /// Exact angular rate in the sensor frame at the gyro's sampling instant, rad/s.
    pub gyr_rad_s: [f64; 3],
    /// Exact specific force in the sensor frame at `t_s`, m/s².
    pub acc_m_s2: [f64; 3],
    /// Every simulated joint's angle at `t_s`, rad (same order as the scenario's chain).
    pub joint_angles_rad: Vec<f64>,
    /// Whether any joint moves at `t_s`.
    pub moving: bool,
}

/// One module-sample: the raw record the master forwards, its SI decoding, and the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSample {
    /// Index of the sensor in [`Scenario::sensors`].
    pub sensor: usize,
    /// The record as the master forwards it.
    pub record: ModuleRecord,
    /// Master arrival time, µs, not wrapped (`record.t_us` is this modulo 2³²).
    pub t_master_us: u64,
    /// The record decoded by the nominal sensor models of `imu_core::sensor` (what a receiver
    /// without calibration sees; `t_us` = `t_master_us`).
    pub si: ImuSample,
    /// Ground truth.
    pub truth: SampleTruth,
}

struct ModuleSim {
    sensor: usize,
    rng: Xoshiro256PlusPlus,
    errors: ModuleErrors,
    period_s: f64,
    phase_s: f64,
    k: u64,
    seq: u8,
    prev_gyro_t_s: Option<f64>,
    next: Option<Pending>,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    t_sample_s: f64,
    t_arrival_s: f64,
}

/// A running simulation: an iterator over [`SimSample`]s in master-arrival order.
#[derive(Debug)]
pub struct Simulation {
    scenario: Scenario,
    options: SimOptions,
    duration_s: f64,
    modules: Vec<ModuleSim>,
    segment_of_sensor: Vec<Option<usize>>,
}

impl core::fmt::Debug for ModuleSim {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ModuleSim")
            .field("sensor", &self.sensor)
            .field("k", &self.k)
            .finish()
    }
}

fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    StandardNormal.sample(rng)
}

impl Simulation {
    /// Starts a simulation of `scenario`.
    pub fn new(scenario: &Scenario, options: SimOptions) -> Result<Self, SimError> {
        scenario.validate()?;
        let duration_s = options.duration_s.unwrap_or(scenario.duration_s);
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(SimError::BadOption {
                what: format!("duration {duration_s} s must be > 0"),
            });
        }
        let timing = &scenario.timing;
        let modules = scenario
            .sensors
            .iter()
            .enumerate()
            .map(|(i, s)| {
                // One generator per module: adding a module never changes the others.
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(
                    options.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
                        ^ (u64::from(s.module_id) << 32 | 0x1d),
                );
                // The constant errors are drawn first, from the same stream whatever the day,
                // so a calibration-day run and an experiment-day run share one set of parts.
                let errors = ModuleErrors::draw(&mut rng, &s.hardware.errors, options.day);
                let clock = 1.0 + timing.odr_error_sd * normal(&mut rng);
                let period_s = 1.0 / (timing.odr_hz * clock);
                let phase_s = rng.random_range(0.0..period_s);
                ModuleSim {
                    sensor: i,
                    rng,
                    errors,
                    period_s,
                    phase_s,
                    k: 0,
                    seq: 0,
                    prev_gyro_t_s: None,
                    next: None,
                }
            })
            .collect();
        let segment_of_sensor = (0..scenario.sensors.len())
            .map(|i| scenario.segments.iter().position(|seg| seg.sensor == i))
            .collect();
        let mut sim = Self {
            scenario: scenario.clone(),
            options,
            duration_s,
            modules,
            segment_of_sensor,
        };
        for m in 0..sim.modules.len() {
            sim.schedule(m);
        }
        Ok(sim)
    }

    /// The scenario being simulated.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The options of this run.
    pub fn options(&self) -> &SimOptions {
        &self.options
    }

    /// Duration of the run, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The constant errors module `sensor` drew (for tests and reports).
    pub fn module_errors(&self, sensor: usize) -> Option<&ModuleErrors> {
        self.modules.get(sensor).map(|m| &m.errors)
    }

    /// Draws the next sampling instant of module `m` (skipping dropped samples).
    fn schedule(&mut self, m: usize) {
        let timing = self.scenario.timing;
        let module = &mut self.modules[m];
        loop {
            let t_sample_s = module.phase_s
                + module.k as f64 * module.period_s
                + timing.sample_jitter_sd_s * normal(&mut module.rng);
            module.k += 1;
            if t_sample_s > self.duration_s {
                module.next = None;
                return;
            }
            let dropped = timing.drop_probability > 0.0
                && module.rng.random_bool(timing.drop_probability.min(1.0));
            if dropped {
                module.seq = module.seq.wrapping_add(1);
                continue;
            }
            let jitter = if timing.arrival_jitter_s > 0.0 {
                module.rng.random_range(0.0..timing.arrival_jitter_s)
            } else {
                0.0
            };
            module.next = Some(Pending {
                t_sample_s: t_sample_s.max(0.0),
                t_arrival_s: t_sample_s.max(0.0) + timing.latency_s + jitter,
            });
            return;
        }
    }

    fn produce(&mut self, m: usize, p: Pending) -> SimSample {
        let scenario = &self.scenario;
        let chain: &ChainModel = &scenario.chain;
        let module = &mut self.modules[m];
        let sensor = &scenario.sensors[module.sensor];
        let hw: ModuleHardware = sensor.hardware;
        let spec = hw.errors;
        let timing = scenario.timing;

        let states = chain.joint_states(p.t_sample_s);
        let links = chain.link_states_for(&states);
        let acc_k = ChainModel::sensor_from_links(&links, &sensor.placement);
        let t_gyro = p.t_sample_s + timing.gyro_lag_s;
        let gyr_k = chain.sensor_at(&sensor.placement, t_gyro);
        let moving = chain.is_moving(p.t_sample_s) || chain.is_moving(t_gyro);

        let dt = module
            .prev_gyro_t_s
            .map_or(1.0 / timing.odr_hz, |t| t_gyro - t);
        module.prev_gyro_t_s = Some(t_gyro);
        let at_rest = gyr_k.gyr_rad_s.norm() < 0.5f64.to_radians();
        let gyr_meas = module
            .errors
            .gyro(&mut module.rng, &spec, &gyr_k.gyr_rad_s, dt, at_rest);
        let acc_meas = module
            .errors
            .accel(&mut module.rng, &spec, &acc_k.acc_m_s2, timing.odr_hz);

        let acc_model = hw.acc_model();
        let acc_words = acc_model.to_raw(to_f32(&acc_meas));
        let gyro = match hw.gyro {
            GyroHardware::Lpr503al(_) => {
                let model = hw.lpr_model().expect("LPR503AL hardware");
                let clip = hw.gyro_clip_dps().unwrap_or(f64::INFINITY).to_radians();
                let clipped = gyr_meas.map(|w| w.clamp(-clip, clip));
                GyroRaw::Adc2(model.to_raw(to_f32(&clipped)))
            }
            GyroHardware::Digital3 { .. } => {
                let model = hw.digital_gyro_model().expect("digital gyro hardware");
                GyroRaw::Digital3(model.to_raw(to_f32(&gyr_meas)))
            }
        };
        let mag_words = hw.mag_model().map(|model| {
            let b_sensor = acc_k.q_world_sensor.inverse() * Vector3::from(WORLD_FIELD_UT);
            model.to_raw(to_f32(&module.errors.mag(
                &mut module.rng,
                &spec,
                &b_sensor,
            )))
        });

        let t_master_us = u64::from(timing.master_start_us) + (p.t_arrival_s * 1e6).round() as u64;
        let seq = module.seq;
        module.seq = module.seq.wrapping_add(1);
        let status = (timing.status_every > 0
            && u64::from(seq) % u64::from(timing.status_every) == 0)
            .then(|| {
                let temp_c = match self.options.day {
                    Day::Calibration => 24.0,
                    Day::Experiment => 27.0,
                } + 0.002 * p.t_sample_s;
                StatusRaw {
                    status: 0,
                    temperature_cdeg_c: (temp_c * 100.0).round() as i16,
                }
            });
        let record = ModuleRecord {
            module: ModuleId::new(sensor.module_id).expect("validated module id"),
            t_us: t_master_us as u32,
            sample_seq: seq,
            flags: RecordFlags(0),
            acc: Some(acc_words),
            gyro: Some(gyro),
            mag: mag_words,
            status,
        };
        let si = decode_record(&hw, &record, t_master_us);
        let q_seg = match self.segment_of_sensor[m] {
            Some(seg) => scenario.segment_rotation(seg, &links),
            None => UnitQuaternion::identity(),
        };
        let truth = SampleTruth {
            t_s: p.t_sample_s,
            q_world_sensor: quat_array(&acc_k.q_world_sensor),
            q_world_segment: quat_array(&q_seg),
            gyr_rad_s: gyr_k.gyr_rad_s.into(),
            acc_m_s2: acc_k.acc_m_s2.into(),
            joint_angles_rad: states.iter().map(|s| s.q_rad).collect(),
            moving,
        };
        SimSample {
            sensor: m,
            record,
            t_master_us,
            si,
            truth,
        }
    }
}

/// `[w, x, y, z]` of a unit quaternion.
pub fn quat_array(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = q.quaternion();
    [q.w, q.i, q.j, q.k]
}

/// Decodes a record with the nominal sensor models of `imu_core::sensor` for the hardware `hw`
/// (LIS331DLH words → m/s², LPR503AL ADC counts or digital words → rad/s, magnetometer → µT).
pub fn decode_record(hw: &ModuleHardware, record: &ModuleRecord, t_us: u64) -> ImuSample {
    let mut s = ImuSample::empty(t_us);
    let mut flags = SampleFlags(0);
    if let Some(words) = record.acc {
        let d = hw.acc_model().to_si(words);
        s.acc_m_s2 = d.value;
        flags.insert(d.flags.0);
    }
    match record.gyro {
        Some(GyroRaw::Adc2(adc)) => {
            if let Some(m) = hw.lpr_model() {
                let d = m.to_si(adc);
                s.gyr_rad_s = d.value;
                flags.insert(d.flags.0);
            }
        }
        Some(GyroRaw::Digital3(words)) => {
            if let Some(m) = hw.digital_gyro_model() {
                let d = m.to_si(words);
                s.gyr_rad_s = d.value;
                flags.insert(d.flags.0);
            }
        }
        None => {}
    }
    if let (Some(words), Some(m)) = (record.mag, hw.mag_model()) {
        let d = m.to_si(words);
        s.mag = d.value;
        flags.insert(d.flags.0);
    }
    s.flags = flags;
    s
}

impl Iterator for Simulation {
    type Item = SimSample;

    fn next(&mut self) -> Option<SimSample> {
        let m = self
            .modules
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.next.map(|p| (i, p.t_arrival_s)))
            .min_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        let p = self.modules[m].next.take()?;
        let out = self.produce(m, p);
        self.schedule(m);
        Some(out)
    }
}
