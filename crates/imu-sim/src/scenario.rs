//! Named scenarios: a chain, its motion, the modules on it, and what an evaluation compares.
//!
//! The seven FANUC experiments of the thesis (SEED §7) are `fanuc-exp1` … `fanuc-exp7`; the
//! others are our own (see [`SCENARIOS`]). The robot geometry and sensor placement are documented
//! in the crate README.

use imu_core::chain::{ChainBuilder, ChainError, ChainSpec, JointDef, JointKind, SegmentDef};
use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::SimError;
use crate::kinematics::{ChainModel, JointModel, SensorPlacement};
use crate::sensors::{GyroHardware, ModuleHardware};
use crate::trajectory::{JointMotion, Profile, Sinusoid, WaypointTable};

const DEG: f64 = core::f64::consts::PI / 180.0;

/// Timing of the module network (SEED §1: the accelerometer's data-ready sets the sample rate;
/// the gyro is converted after the accelerometer's CAN message has gone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingSpec {
    /// Nominal output data rate of every module, Hz.
    pub odr_hz: f64,
    /// Standard deviation of each module's relative clock error (0.005 = 0.5 %).
    pub odr_error_sd: f64,
    /// Standard deviation of the sampling instant's jitter, s.
    pub sample_jitter_sd_s: f64,
    /// Delay from the accelerometer sample to the master's time stamp (I²C read + CAN frame), s.
    pub latency_s: f64,
    /// Extra arrival delay, uniform in `[0, arrival_jitter_s]` (bus arbitration), s.
    pub arrival_jitter_s: f64,
    /// How long after the accelerometer sample the gyro is sampled, s.
    pub gyro_lag_s: f64,
    /// Probability that a module-sample never reaches the master.
    pub drop_probability: f64,
    /// Master clock (µs) at simulation time 0 (wraps at 2³²).
    pub master_start_us: u32,
    /// A status block (temperature) is attached every this many samples (0 = never).
    pub status_every: u32,
}

impl TimingSpec {
    /// The thesis network at `odr_hz`: 0.5 % clock spread, 360 µs latency (I²C read at 400 kHz
    /// plus one CAN frame at 1 Mbit/s), up to 200 µs arbitration jitter, one drop in 2000.
    pub const fn thesis(odr_hz: f64) -> Self {
        Self {
            odr_hz,
            odr_error_sd: 0.005,
            sample_jitter_sd_s: 20e-6,
            latency_s: 360e-6,
            arrival_jitter_s: 200e-6,
            gyro_lag_s: 360e-6,
            drop_probability: 5e-4,
            master_start_us: 1_000_000,
            status_every: 100,
        }
    }

    /// Perfect timing: no clock error, jitter, latency or drops.
    pub const fn ideal(odr_hz: f64) -> Self {
        Self {
            odr_hz,
            odr_error_sd: 0.0,
            sample_jitter_sd_s: 0.0,
            latency_s: 0.0,
            arrival_jitter_s: 0.0,
            gyro_lag_s: 0.0,
            drop_probability: 0.0,
            master_start_us: 0,
            status_every: 0,
        }
    }
}

/// One module on the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSensor {
    /// Sensor name (column prefix in imu-csv, `sensor` in the chain file).
    pub name: String,
    /// Module address on the network, 0..=31.
    pub module_id: u8,
    /// Where it sits and how it is mounted.
    pub placement: SensorPlacement,
    /// What it carries and how it errs.
    pub hardware: ModuleHardware,
}

/// A segment as the tracker sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedSegment {
    /// Segment name.
    pub name: String,
    /// Index into [`Scenario::sensors`] of the sensor that carries it.
    pub sensor: usize,
    /// Nominal sensor → segment rotation written into the chain (the true mount differs by the
    /// misalignment).
    pub mount: UnitQuaternion<f64>,
}

/// A joint as the tracker sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedJoint {
    /// Joint name.
    pub name: String,
    /// Parent segment index.
    pub parent: usize,
    /// Child segment index.
    pub child: usize,
    /// Hinge axis in the child segment frame (unit), or `None` for a spherical joint.
    pub hinge_axis: Option<Vector3<f64>>,
}

/// A Z-Y-X Euler component (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EulerAxis {
    /// Rotation about z (φ).
    Yaw,
    /// Rotation about y (θ).
    Pitch,
    /// Rotation about x (ψ).
    Roll,
}

/// How an evaluated quantity is read from the tracker's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Estimate {
    /// A hinge joint's angle (tracked joint index).
    HingeAngle {
        /// Tracked joint index.
        joint: usize,
    },
    /// One Z-Y-X component of a spherical joint's rotation (tracked joint index).
    SphericalEuler {
        /// Tracked joint index.
        joint: usize,
        /// Which component.
        axis: EulerAxis,
    },
    /// One Z-Y-X component of a segment's rotation relative to its own start pose,
    /// `R(0)ᵀ·R(t)` (the thesis's convention with `R_00 = I`); the evaluation takes the start
    /// pose at the last sample before the motion begins ([`Scenario::rest_s`]).
    SegmentFromStart {
        /// Tracked segment index.
        segment: usize,
        /// Which component.
        axis: EulerAxis,
    },
}

/// Where the truth of an evaluated quantity comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Truth {
    /// A simulated joint's angle times `sign`.
    Joint {
        /// Index into the simulated chain's joints.
        joint: usize,
        /// +1 or −1.
        sign: f64,
    },
    /// A Z-Y-X component of the nominal segment frame's rotation from its start pose.
    SegmentFromStart {
        /// Tracked segment index (its nominal frame = link frame · nominal mount⁻¹ ...).
        segment: usize,
        /// Which component.
        axis: EulerAxis,
    },
}

/// One quantity the evaluation compares, with its row of the thesis's tables.
#[derive(Debug, Clone, PartialEq)]
pub struct Quantity {
    /// Row label, e.g. `"Joint 5"` or `"Φ (yaw)"`.
    pub label: String,
    /// True value.
    pub truth: Truth,
    /// Estimated value.
    pub estimate: Estimate,
    /// The thesis's sensor-derived values at the table's time stamps, degrees (empty when the
    /// scenario is not from the thesis).
    pub thesis_deg: Vec<f64>,
    /// The commanded (linear reference) values at the table's time stamps, degrees.
    pub commanded_deg: Vec<f64>,
}

/// A named scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name (`fanuc-exp1`, …).
    pub name: String,
    /// One-line description.
    pub description: String,
    /// The simulated chain and its motion.
    pub chain: ModelChain,
    /// Modules on the chain.
    pub sensors: Vec<SimSensor>,
    /// Default duration, s.
    pub duration_s: f64,
    /// Length of the rest period at the start (for calibration), s.
    pub rest_s: f64,
    /// Network timing.
    pub timing: TimingSpec,
    /// Segments for the tracker.
    pub segments: Vec<TrackedSegment>,
    /// Joints for the tracker.
    pub joints: Vec<TrackedJoint>,
    /// Groups of tracked segments that are one rigid body (their sensors' rates are fused, e.g.
    /// the two 2-axis wrist modules of exp. 6–7); see `Tracker::set_rigid_group`.
    pub rigid_groups: Vec<Vec<usize>>,
    /// Time stamps of the thesis's table (or of our own table), s, on the simulation clock.
    pub table_times_s: Vec<f64>,
    /// Offset of the simulation clock against the thesis's table times, s (the calibration rest
    /// prepended to a thesis experiment): thesis time = simulation time − this.
    pub table_offset_s: f64,
    /// What the evaluation compares.
    pub quantities: Vec<Quantity>,
    /// A move with known rotations of every sensor about its own axes, for the axis calibration
    /// that the thesis ran before every monitoring session (SEED §6); run as a separate recording
    /// by [`Scenario::calibration_moves`].
    pub calibration_joints: Vec<CalibrationMove>,
}

/// One move of the axis-calibration session: `joint` turns 0 → +90° → 0 while the joints of
/// `hold` are held at the given angles (rad), reached before and left after the move.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationMove {
    /// Simulated joint that turns.
    pub joint: usize,
    /// `(joint, angle_rad)` pairs held during the move.
    pub hold: Vec<(usize, f64)>,
}

impl CalibrationMove {
    /// A move from the start pose.
    pub fn of(joint: usize) -> Self {
        Self {
            joint,
            hold: Vec::new(),
        }
    }
}

/// Alias kept short in signatures: the simulated chain.
pub type ModelChain = ChainModel;

/// Name and one-line description of every scenario, in `--list` order.
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "fanuc-exp1",
        "thesis exp. 1: joint 5 0→−90→0°, joint 3 still (sensors between J4/J5 and on the wrist)",
    ),
    (
        "fanuc-exp2",
        "thesis exp. 2: joint 5 to −90°, joint 3 0→80→0°, both back",
    ),
    (
        "fanuc-exp3",
        "thesis exp. 3: joint 3 to 90°, joint 1 to −90°, joint 3 back (both upstream of sensor 3)",
    ),
    (
        "fanuc-exp4",
        "thesis exp. 4: joints 3 and 5, short jerky moves of ±30°",
    ),
    (
        "fanuc-exp5",
        "thesis exp. 5: joints 3 and 5 alternating ±20° / ±30°",
    ),
    (
        "fanuc-exp6",
        "thesis exp. 6: both sensors on the wrist, joints 3 and 4 together 0→90→0°, other day's bias",
    ),
    (
        "fanuc-exp7",
        "thesis exp. 7: as exp. 6 with joint 1 too, other day's bias",
    ),
    (
        "fanuc-fast",
        "FANUC arm, joints 3 and 5 swinging fast: peaks beyond the LPR503AL 1x range (±120 °/s)",
    ),
    (
        "chain5",
        "5-link chain, hinges about z, y, x, y, x, random smooth motion, 3-axis gyros",
    ),
    (
        "chain32",
        "32-link snake, hinges about z, y, x in turn, 32 3-axis modules at 1 kHz, random smooth motion",
    ),
    (
        "human-arm",
        "torso, 3-DOF shoulder, elbow and wrist hinges; 9-axis modules; random smooth motion",
    ),
    (
        "imu9-random",
        "one 9-axis module on a 3-axis gimbal, random smooth motion",
    ),
    (
        "imu9-tumble",
        "one 9-axis module with a consumer-grade magnetometer (hard iron ~25 µT, soft iron ~5 %) turned every way on a 3-axis gimbal for 60 s: magnetometer calibration",
    ),
    (
        "rest",
        "the two thesis modules lying still for 60 s (calibration and noise)",
    ),
];

/// Names of every scenario.
pub fn scenario_names() -> impl Iterator<Item = &'static str> {
    SCENARIOS.iter().map(|s| s.0)
}

impl Scenario {
    /// Builds the scenario `name`. `seed` draws the random parts that belong to the scenario
    /// itself (random motion, mounting misalignment directions); sensor noise is drawn by the
    /// simulation from its own seed.
    pub fn by_name(name: &str, seed: u64) -> Result<Self, SimError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5ce4_a210_0000_0000);
        let s = match name {
            "fanuc-exp1" => fanuc_exp(1, &mut rng),
            "fanuc-exp2" => fanuc_exp(2, &mut rng),
            "fanuc-exp3" => fanuc_exp(3, &mut rng),
            "fanuc-exp4" => fanuc_exp(4, &mut rng),
            "fanuc-exp5" => fanuc_exp(5, &mut rng),
            "fanuc-exp6" => fanuc_exp(6, &mut rng),
            "fanuc-exp7" => fanuc_exp(7, &mut rng),
            "fanuc-fast" => fanuc_fast(&mut rng),
            "chain5" => chain5(&mut rng),
            "chain32" => chain32(&mut rng),
            "human-arm" => human_arm(&mut rng),
            "imu9-random" => imu9_random(&mut rng),
            "imu9-tumble" => imu9_tumble(&mut rng),
            "rest" => rest(&mut rng),
            _ => {
                return Err(SimError::UnknownScenario {
                    name: name.to_string(),
                });
            }
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks the internal consistency of the scenario (link and sensor indices, module ids).
    pub fn validate(&self) -> Result<(), SimError> {
        let links = self.chain.joints.len() + 1;
        for (i, s) in self.sensors.iter().enumerate() {
            if s.placement.link >= links {
                return Err(SimError::BadScenario {
                    scenario: self.name.clone(),
                    what: format!(
                        "sensor {i} ({}) on link {} of {links}",
                        s.name, s.placement.link
                    ),
                });
            }
            if s.module_id > imu_proto::ModuleId::MAX
                || self.sensors[..i]
                    .iter()
                    .any(|o| o.module_id == s.module_id || o.name == s.name)
            {
                return Err(SimError::BadScenario {
                    scenario: self.name.clone(),
                    what: format!(
                        "sensor {i} ({}): module id {} invalid or duplicated",
                        s.name, s.module_id
                    ),
                });
            }
        }
        for seg in &self.segments {
            if seg.sensor >= self.sensors.len() {
                return Err(SimError::BadScenario {
                    scenario: self.name.clone(),
                    what: format!("segment {} names sensor {}", seg.name, seg.sensor),
                });
            }
        }
        Ok(())
    }

    /// The chain description the tracker needs (segments carried by the sensors, joints with
    /// their hinge axes in the child segment frame).
    pub fn chain_spec(&self) -> Result<ChainSpec, SimError> {
        self.build_chain_spec().map_err(|e| SimError::BadScenario {
            scenario: self.name.clone(),
            what: format!("chain: {e}"),
        })
    }

    fn build_chain_spec(&self) -> Result<ChainSpec, Box<ChainError>> {
        let mut b = ChainBuilder::new();
        for seg in &self.segments {
            let q = seg.mount.quaternion();
            let def = SegmentDef::new(&seg.name, &self.sensors[seg.sensor].name)
                .mount([q.w as f32, q.i as f32, q.j as f32, q.k as f32]);
            b.add_segment(&def).map_err(Box::new)?;
        }
        for j in &self.joints {
            let kind = match j.hinge_axis {
                Some(a) => JointKind::Hinge {
                    axis: Some([a.x as f32, a.y as f32, a.z as f32]),
                },
                None => JointKind::Spherical,
            };
            b.add_joint(&JointDef::new(
                &j.name,
                &self.segments[j.parent].name,
                &self.segments[j.child].name,
                kind,
            ))
            .map_err(Box::new)?;
        }
        b.build().map_err(Box::new)
    }

    /// The chain in the TOML layout of FORMATS.md §3 (for `--chain` files next to a recording).
    pub fn chain_toml(&self) -> String {
        let mut s = format!("# chain of scenario {} (written by imu-sim)\n", self.name);
        for (i, seg) in self.segments.iter().enumerate() {
            let q = seg.mount.quaternion();
            s += &format!(
                "\n[[segment]]\nname = \"{}\"\nsensor = \"{}\"\nmodule = {}\nmount = [{:.9}, {:.9}, {:.9}, {:.9}]\n",
                seg.name,
                self.sensors[seg.sensor].name,
                self.sensors[seg.sensor].module_id,
                q.w,
                q.i,
                q.j,
                q.k
            );
            // A segment rigid with an earlier one names it (chain_toml's `rigid_with`).
            if let Some(first) = self
                .rigid_groups
                .iter()
                .find(|g| g.contains(&i))
                .and_then(|g| g.iter().min())
                .filter(|&&f| f != i)
            {
                s += &format!("rigid_with = \"{}\"\n", self.segments[*first].name);
            }
        }
        for j in &self.joints {
            s += &format!(
                "\n[[joint]]\nname = \"{}\"\nparent = \"{}\"\nchild = \"{}\"\n",
                j.name, self.segments[j.parent].name, self.segments[j.child].name
            );
            match j.hinge_axis {
                Some(a) => {
                    s += &format!(
                        "kind = \"hinge\"\naxis = [{:.9}, {:.9}, {:.9}]\n",
                        a.x, a.y, a.z
                    )
                }
                None => s += "kind = \"spherical\"\n",
            }
        }
        s
    }

    /// The nominal segment frame of tracked segment `seg` → world at `t_s`
    /// (link rotation · nominal sensor mount · segment mount⁻¹).
    pub fn segment_rotation(
        &self,
        seg: usize,
        links: &[crate::kinematics::LinkState],
    ) -> UnitQuaternion<f64> {
        let s = &self.segments[seg];
        let p = &self.sensors[s.sensor].placement;
        links[p.link].rot * p.nominal_mount * s.mount.inverse()
    }

    /// A calibration session for this scenario: the same chain and modules, a rest of `rest_s`,
    /// then each move of [`Scenario::calibration_joints`] in turn — its held joints go to their
    /// angles (2 s, then 1 s still), the joint turns 0 → +90° → 0 (2 s each way, 1 s at 90°, 1 s
    /// still), the held joints return (2 s + 1 s) — all minimum jerk; every other joint stays at
    /// its start angle. The thesis ran such single-axis rotations before each session to calibrate
    /// the axes (SEED §6). Returns the session and, per move, the time its turn starts, s.
    pub fn calibration_moves(&self) -> (Scenario, Vec<f64>) {
        let mut s = self.clone();
        s.name = format!("{}-calibration", self.name);
        s.description = format!("axis-calibration moves for {}", self.name);
        let mut t = self.rest_s;
        let starts: Vec<f64> = self
            .chain
            .joints
            .iter()
            .map(|j| j.motion.eval(0.0).q_rad)
            .collect();
        let mut tables: Vec<Vec<(f64, f64)>> = starts.iter().map(|&q| vec![(0.0, q)]).collect();
        let mut move_starts = Vec::new();
        for m in &self.calibration_joints {
            for &(h, q) in &m.hold {
                tables[h].push((t, starts[h]));
                tables[h].push((t + 2.0, q));
            }
            if !m.hold.is_empty() {
                t += 3.0;
            }
            let j = m.joint;
            let q0 = tables[j].last().map_or(starts[j], |p| p.1);
            move_starts.push(t);
            tables[j].push((t, q0));
            tables[j].push((t + 2.0, q0 + 90.0 * DEG));
            tables[j].push((t + 3.0, q0 + 90.0 * DEG));
            tables[j].push((t + 5.0, q0));
            t += 6.0;
            for &(h, q) in &m.hold {
                tables[h].push((t, q));
                tables[h].push((t + 2.0, starts[h]));
            }
            if !m.hold.is_empty() {
                t += 3.0;
            }
        }
        for (joint, table) in s.chain.joints.iter_mut().zip(tables) {
            joint.motion = match WaypointTable::new(&table, Profile::MinimumJerk) {
                Some(w) if table.len() > 1 => JointMotion::Waypoints(w),
                _ => JointMotion::Fixed(table[0].1),
            };
        }
        s.duration_s = t + 1.0;
        s.table_times_s.clear();
        s.quantities.clear();
        (s, move_starts)
    }
}

/// Rotation from a matrix whose columns are the sensor axes in the link frame.
fn rot_from_columns(x: [f64; 3], y: [f64; 3], z: [f64; 3]) -> UnitQuaternion<f64> {
    let m = Matrix3::new(x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// A rotation of exactly `angle_deg` about a random axis.
fn misalignment(rng: &mut Xoshiro256PlusPlus, angle_deg: f64) -> UnitQuaternion<f64> {
    use rand_distr::{Distribution, StandardNormal};
    let v = Vector3::from_fn(|_, _| {
        let z: f64 = StandardNormal.sample(rng);
        z
    });
    let axis = Unit::try_new(v, 1e-9).unwrap_or(Vector3::x_axis());
    UnitQuaternion::from_axis_angle(&axis, angle_deg * DEG)
}

fn joint(name: &str, origin: [f64; 3], axis: Vector3<f64>, motion: JointMotion) -> JointModel {
    JointModel {
        name: name.to_string(),
        origin_m: Vector3::from(origin),
        pre_rotation: UnitQuaternion::identity(),
        axis: Unit::new_normalize(axis),
        motion,
    }
}

/// The FANUC-like arm. Link frames are parallel to the base frame (x forward, y left, z up) in
/// the zero pose: upper arm vertical, forearm horizontal pointing forward.
fn fanuc_arm(motions: [JointMotion; 6]) -> ChainModel {
    let [m1, m2, m3, m4, m5, m6] = motions;
    ChainModel {
        joints: vec![
            joint("j1", [0.0, 0.0, 0.0], Vector3::z(), m1),
            joint("j2", [0.150, 0.0, 0.450], Vector3::y(), m2),
            joint("j3", [0.0, 0.0, 0.600], -Vector3::y(), m3),
            joint("j4", [0.0, 0.0, 0.130], Vector3::x(), m4),
            joint("j5", [0.520, 0.0, 0.0], -Vector3::y(), m5),
            joint("j6", [0.100, 0.0, 0.0], Vector3::x(), m6),
        ],
    }
}

/// Sensor frame A (thesis sensors 2 and 3 in exp. 1–5, sensor 2 in 6–7): x to the robot's
/// right (the J3/J5 axis), y backwards (−J4 axis), z down.
fn mount_a() -> UnitQuaternion<f64> {
    rot_from_columns([0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0])
}

/// Sensor frame B (sensor 3 on the wrist in exp. 6–7): frame A turned 90° about its y axis, so
/// B's x axis is A's z axis and the two share y.
fn mount_b() -> UnitQuaternion<f64> {
    rot_from_columns([0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
}

fn thesis_sensor(
    name: &str,
    module_id: u8,
    link: usize,
    position: [f64; 3],
    mount: UnitQuaternion<f64>,
    hardware: ModuleHardware,
    rng: &mut Xoshiro256PlusPlus,
) -> SimSensor {
    SimSensor {
        name: name.to_string(),
        module_id,
        placement: SensorPlacement {
            link,
            position_m: Vector3::from(position),
            nominal_mount: mount,
            misalignment: misalignment(rng, 2.0),
        },
        hardware,
    }
}

/// The commanded tables of SEED §7: (times, [(joint index, values deg)], thesis sensor rows).
struct ThesisExp {
    times: &'static [f64],
    joints: &'static [(usize, &'static [f64])],
    /// Rows of the sensor-derived table (joint rows for exp. 1–5, Φ Θ Ψ for 6–7).
    sensor_rows: &'static [&'static [f64]],
    /// FK rows (Φ Θ Ψ) for exp. 6–7.
    fk_rows: &'static [&'static [f64]],
}

const EXP: [ThesisExp; 7] = [
    ThesisExp {
        times: &[0.0, 2.6, 4.06, 5.6, 12.28],
        joints: &[
            (2, &[0.0, 0.0, 0.0, 0.0, 0.0]),
            (4, &[0.0, 0.0, -90.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, -0.07, -0.06, -0.28, -0.31],
            &[0.0, 0.04, -90.34, -0.02, 0.32],
        ],
        fk_rows: &[],
    },
    ThesisExp {
        times: &[0.0, 1.95, 3.5, 5.5, 7.4, 15.28],
        joints: &[
            (2, &[0.0, 0.0, 0.0, 80.0, 0.0, 0.0]),
            (4, &[0.0, 0.0, -90.0, -90.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, -0.13, -0.06, 79.46, -1.25, -1.56],
            &[0.0, 0.07, -89.99, -89.51, 0.87, 0.91],
        ],
        fk_rows: &[],
    },
    ThesisExp {
        times: &[0.0, 1.8, 4.1, 6.0, 8.1, 19.3],
        joints: &[
            (0, &[0.0, 0.0, 0.0, -90.0, -90.0, -90.0]),
            (2, &[0.0, 0.0, 90.0, 90.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, 0.12, 0.32, -89.64, -90.53, -90.68],
            &[0.0, 0.02, 90.45, 90.3, -0.60, -0.34],
        ],
        fk_rows: &[],
    },
    ThesisExp {
        times: &[0.0, 2.06, 2.88, 3.66, 4.44, 5.26, 10.02],
        joints: &[
            (2, &[0.0, 0.0, 30.0, 60.0, 30.0, 0.0, 0.0]),
            (4, &[0.0, 0.0, 30.0, 0.0, -30.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, 0.11, 29.87, 61.95, 31.73, 0.97, 0.73],
            &[0.0, -0.13, 29.18, -3.05, -32.86, -2.39, -2.13],
        ],
        fk_rows: &[],
    },
    ThesisExp {
        times: &[0.0, 2.25, 3.03, 4.09, 5.12, 5.91, 12.56],
        joints: &[
            (2, &[0.0, 0.0, -20.0, 20.0, -20.0, 0.0, 0.0]),
            (4, &[0.0, 0.0, 30.0, -30.0, 30.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, -0.06, -20.1, 20.39, -19.7, 0.37, -0.15],
            &[0.0, 0.01, 29.8, -30.11, 29.54, -0.43, -0.37],
        ],
        fk_rows: &[],
    },
    ThesisExp {
        times: &[0.0, 1.46, 3.62, 6.0, 14.36],
        joints: &[
            (2, &[0.0, 0.0, 90.0, 0.0, 0.0]),
            (3, &[0.0, 0.0, 90.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, -0.10, -96.88, -3.45, -2.52],
            &[0.0, -0.17, -0.66, 5.76, 8.62],
            &[0.0, 0.41, 86.11, -4.52, -6.58],
        ],
        fk_rows: &[
            &[0.0, 0.0, -90.0, 0.0, 0.0],
            &[0.0; 5],
            &[0.0, 0.0, 90.0, 0.0, 0.0],
        ],
    },
    ThesisExp {
        times: &[0.0, 1.28, 4.4, 7.42, 18.12],
        joints: &[
            (0, &[0.0, 0.0, 90.0, 0.0, 0.0]),
            (2, &[0.0, 0.0, 90.0, 0.0, 0.0]),
            (3, &[0.0, 0.0, 90.0, 0.0, 0.0]),
        ],
        sensor_rows: &[
            &[0.0, 0.07, -189.7, -6.12, -4.62],
            &[0.0, 0.20, 1.24, 5.9, 8.20],
            &[0.0, -0.19, 88.99, -1.26, -4.65],
        ],
        fk_rows: &[
            &[0.0, 0.0, -180.0, 0.0, 0.0],
            &[0.0; 5],
            &[0.0, 0.0, 90.0, 0.0, 0.0],
        ],
    },
];

/// Ramp fraction of the smooth point-to-point profile used for the robot (a real controller
/// accelerates for roughly the first and last 30 % of a move).
pub const ROBOT_RAMP_FRACTION: f64 = 0.3;

/// Rest before the first waypoint's time stamp is shifted to, so that every run begins with a
/// calibration rest of at least this long, s.
pub const FANUC_REST_S: f64 = 4.0;

/// The Z-Y-X Euler components in table order (Φ yaw, Θ pitch, Ψ roll).
const ZYX: [EulerAxis; 3] = [EulerAxis::Yaw, EulerAxis::Pitch, EulerAxis::Roll];

/// The one-line description of scenario `name` in [`SCENARIOS`] (empty for a name not there).
fn description(name: &str) -> String {
    SCENARIOS
        .iter()
        .find(|s| s.0 == name)
        .map_or_else(String::new, |s| s.1.to_string())
}

/// A tracked segment carried by sensor `sensor` with the identity mount.
fn segment(name: impl Into<String>, sensor: usize) -> TrackedSegment {
    TrackedSegment {
        name: name.into(),
        sensor,
        mount: UnitQuaternion::identity(),
    }
}

/// Truth: simulated joint `joint`'s angle, sign +1.
fn joint_truth(joint: usize) -> Truth {
    Truth::Joint { joint, sign: 1.0 }
}

/// A quantity without thesis or commanded rows (our own scenarios).
fn quantity(label: impl Into<String>, truth: Truth, estimate: Estimate) -> Quantity {
    Quantity {
        label: label.into(),
        truth,
        estimate,
        thesis_deg: vec![],
        commanded_deg: vec![],
    }
}

/// A Z-Y-X component of tracked segment `segment`'s rotation from its start pose, estimated and
/// true.
fn euler_from_start(label: &str, segment: usize, axis: EulerAxis) -> Quantity {
    quantity(
        label,
        Truth::SegmentFromStart { segment, axis },
        Estimate::SegmentFromStart { segment, axis },
    )
}

impl Scenario {
    /// What every scenario starts from: `joints` carrying `sensors`, the description from
    /// [`SCENARIOS`], the thesis network at 100 Hz, and nothing tracked, fused, scored or
    /// calibrated yet (the scenario functions fill those in).
    fn base(
        name: &str,
        joints: Vec<JointModel>,
        sensors: Vec<SimSensor>,
        rest_s: f64,
        duration_s: f64,
    ) -> Self {
        Self {
            name: name.to_string(),
            description: description(name),
            chain: ChainModel { joints },
            sensors,
            duration_s,
            rest_s,
            timing: TimingSpec::thesis(100.0),
            segments: vec![],
            joints: vec![],
            rigid_groups: vec![],
            table_times_s: vec![],
            table_offset_s: 0.0,
            quantities: vec![],
            calibration_joints: vec![],
        }
    }

    /// One of our own scenarios: [`Scenario::base`] with sensor `i` carrying tracked segment `i`
    /// (named `segment_names[i]`, identity mount) and a table of seven evenly spaced stamps from
    /// the end of the rest to the end of the run.
    fn own(
        name: &str,
        joints: Vec<JointModel>,
        sensors: Vec<SimSensor>,
        segment_names: impl IntoIterator<Item = String>,
        rest_s: f64,
        duration_s: f64,
    ) -> Self {
        Self {
            segments: segment_names
                .into_iter()
                .enumerate()
                .map(|(i, name)| segment(name, i))
                .collect(),
            table_times_s: own_table(duration_s, rest_s),
            ..Self::base(name, joints, sensors, rest_s, duration_s)
        }
    }
}

fn fanuc_exp(n: usize, rng: &mut Xoshiro256PlusPlus) -> Scenario {
    let e = &EXP[n - 1];
    // The thesis's tables start moving after 1.3–2.6 s; we prepend a rest so that the static
    // calibration has FANUC_REST_S seconds. All table times shift by `shift`.
    let shift = FANUC_REST_S;
    let profile = Profile::SmoothTrapezoid {
        ramp_fraction: ROBOT_RAMP_FRACTION,
    };
    let mut motions: [JointMotion; 6] = core::array::from_fn(|_| JointMotion::Fixed(0.0));
    for &(j, vals) in e.joints {
        let pts: Vec<(f64, f64)> = e
            .times
            .iter()
            .zip(vals)
            .map(|(&t, &v)| (t + shift, v * DEG))
            .collect();
        motions[j] = JointMotion::Waypoints(
            WaypointTable::new(&pts, profile).expect("thesis tables are strictly increasing"),
        );
    }
    let other_day = n >= 6;
    // Same-day experiments: the bias has moved little since calibration (the thesis's same-day
    // drift ≤ 0.08 °/s); other day: 0.1–0.35 °/s (SEED §7).
    let hw = ModuleHardware::thesis(if other_day { 0.25 } else { 0.05 });
    let times: Vec<f64> = e.times.iter().map(|t| t + shift).collect();
    let duration_s = times.last().copied().unwrap_or(10.0) + 1.0;
    let sensors = if other_day {
        vec![
            thesis_sensor("s2", 2, 6, [0.04, 0.0, -0.05], mount_a(), hw, rng),
            thesis_sensor("s3", 3, 6, [0.04, 0.05, 0.0], mount_b(), hw, rng),
        ]
    } else {
        vec![
            thesis_sensor("s3", 3, 4, [0.30, 0.0, -0.06], mount_a(), hw, rng),
            thesis_sensor("s2", 2, 6, [0.04, 0.0, -0.05], mount_a(), hw, rng),
        ]
    };
    let base = Scenario {
        table_times_s: times,
        table_offset_s: shift,
        ..Scenario::base(
            &format!("fanuc-exp{n}"),
            fanuc_arm(motions).joints,
            sensors,
            FANUC_REST_S,
            duration_s,
        )
    };
    if other_day {
        // One wrist body carried by both modules; the chain has no joints between them.
        let labels = ["Φ (yaw)", "Θ (pitch)", "Ψ (roll)"];
        return Scenario {
            segments: vec![
                segment("wrist", 0),
                TrackedSegment {
                    mount: mount_a().inverse() * mount_b(),
                    ..segment("wrist_b", 1)
                },
            ],
            // The wrist carries both modules: the tracker fuses their four gyro axes into one
            // rate.
            rigid_groups: vec![vec![0, 1]],
            quantities: (0..3)
                .map(|i| Quantity {
                    thesis_deg: e.sensor_rows[i].to_vec(),
                    commanded_deg: e.fk_rows[i].to_vec(),
                    ..euler_from_start(labels[i], 0, ZYX[i])
                })
                .collect(),
            calibration_joints: vec![
                CalibrationMove::of(2),
                CalibrationMove::of(3),
                CalibrationMove {
                    joint: 0,
                    hold: vec![(2, 90.0 * DEG)],
                },
            ],
            ..base
        };
    }
    let quantities = e
        .joints
        .iter()
        .enumerate()
        .map(|(row, &(j, vals))| {
            let (truth, estimate) = match j {
                // J3 about +x of the forearm sensor frame: roll of the forearm from its start.
                2 => (
                    joint_truth(2),
                    Estimate::SegmentFromStart {
                        segment: 0,
                        axis: EulerAxis::Roll,
                    },
                ),
                // J1 about +z of the base = −z of frame A: minus the forearm's yaw.
                0 => (
                    Truth::Joint {
                        joint: 0,
                        sign: -1.0,
                    },
                    Estimate::SegmentFromStart {
                        segment: 0,
                        axis: EulerAxis::Yaw,
                    },
                ),
                _ => (joint_truth(4), Estimate::HingeAngle { joint: 0 }),
            };
            // For exp 3 the joint-1 row is shown as yaw of origin 1 (= −J1), as the thesis's
            // table does; the label says so ("-Joint 1": yaw of origin 1).
            let sign = if j == 0 { -1.0 } else { 1.0 };
            let label = if j == 0 {
                "-Joint 1".to_string()
            } else {
                format!("Joint {}", j + 1)
            };
            Quantity {
                thesis_deg: e.sensor_rows[row].iter().map(|v| v * sign).collect(),
                commanded_deg: vals.iter().map(|v| v * sign).collect(),
                ..quantity(label, truth, estimate)
            }
        })
        .collect();
    Scenario {
        segments: vec![segment("forearm", 0), segment("wrist", 1)],
        // J5 is about −y of the base in the zero pose = +x of sensor frame A.
        joints: vec![TrackedJoint {
            name: "j5".into(),
            parent: 0,
            child: 1,
            hinge_axis: Some(Vector3::x()),
        }],
        quantities,
        // J3 and J5 turn about the sensors' x axes; J1 is turned with J3 at 90°, where it turns
        // about the forearm sensor's y axis (from the start pose it would be about z, which the
        // LPR503AL does not measure).
        calibration_joints: vec![
            CalibrationMove::of(2),
            CalibrationMove::of(4),
            CalibrationMove {
                joint: 0,
                hold: vec![(2, 90.0 * DEG)],
            },
        ],
        ..base
    }
}

fn fanuc_fast(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    // Minimum-jerk swings (peak rate 1.875 × mean): joint 3 peaks at 125, 131, 125 and 94 °/s,
    // joint 5 at 117, 131, 117 and 94 °/s — around the LPR503AL 1x rated ±120 °/s. The wrist
    // sensor sees the sum of both joints' rates (both about its x axis) and clips well beyond.
    let rest = FANUC_REST_S;
    let p = Profile::MinimumJerk;
    let t = |dt: f64| rest + dt;
    let j3 = WaypointTable::new(
        &[
            (t(0.0), 0.0),
            (t(0.6), 40.0 * DEG),
            (t(1.6), -30.0 * DEG),
            (t(2.5), 30.0 * DEG),
            (t(3.1), 0.0),
        ],
        p,
    )
    .expect("increasing");
    let j5 = WaypointTable::new(
        &[
            (t(0.3), 0.0),
            (t(1.1), -50.0 * DEG),
            (t(2.1), 20.0 * DEG),
            (t(2.9), -30.0 * DEG),
            (t(3.5), 0.0),
        ],
        p,
    )
    .expect("increasing");
    let mut s = fanuc_exp(1, rng);
    s.name = "fanuc-fast".into();
    s.description = description(&s.name);
    s.chain.joints[2].motion = JointMotion::Waypoints(j3);
    s.chain.joints[4].motion = JointMotion::Waypoints(j5);
    s.table_times_s = vec![t(0.0), t(0.6), t(1.6), t(2.5), t(3.1), t(6.0)];
    s.duration_s = t(6.0) + 0.5;
    s.quantities = vec![
        quantity(
            "Joint 3",
            joint_truth(2),
            Estimate::SegmentFromStart {
                segment: 0,
                axis: EulerAxis::Roll,
            },
        ),
        quantity("Joint 5", joint_truth(4), Estimate::HingeAngle { joint: 0 }),
    ];
    s
}

fn digital_hw() -> ModuleHardware {
    ModuleHardware {
        gyro: GyroHardware::Digital3 { lsb_dps: 0.0175 },
        ..ModuleHardware::thesis(0.1)
    }
}

fn nine_axis_hw() -> ModuleHardware {
    ModuleHardware {
        mag_lsb_ut: Some(0.1),
        ..digital_hw()
    }
}

fn random(
    rng: &mut Xoshiro256PlusPlus,
    amp_deg: f64,
    rate_dps: f64,
    start: f64,
    end: f64,
) -> JointMotion {
    JointMotion::random_smooth(
        rng,
        0.0,
        amp_deg * DEG,
        rate_dps * DEG,
        0.1,
        0.5,
        3,
        start,
        end,
    )
}

fn own_table(duration_s: f64, rest_s: f64) -> Vec<f64> {
    let n = 6;
    (0..=n)
        .map(|i| rest_s + (duration_s - rest_s) * i as f64 / n as f64)
        .collect()
}

/// A serial chain of hinges standing up from the base (every link frame parallel to the base's
/// in the zero pose), one module with a 3-axis digital gyro on every link, every joint in random
/// smooth motion after the rest; tracked: every link, and the hinge between consecutive links.
struct HingeChain {
    /// Scenario name.
    name: &'static str,
    /// Hinge axis of joint `i` (in its parent's and child's frame): one per link.
    axes: Vec<Vector3<f64>>,
    /// Label of link `i` in the sensor (`link_…`) and segment (`seg_…`) names.
    link_label: fn(usize) -> String,
    /// Label of joint `i` in the joint name (`h…`).
    joint_label: fn(usize) -> String,
    /// Origin of the first joint in the base frame, m.
    base_origin_m: [f64; 3],
    /// Origin of every further joint in its parent link's frame, m.
    link_origin_m: [f64; 3],
    /// Module position in its link's frame, m.
    sensor_position_m: [f64; 3],
    /// Largest angle of each joint's motion, °.
    amplitude_deg: f64,
    /// Largest rate of each joint's motion, °/s.
    rate_dps: f64,
    /// Rest at the start, s.
    rest_s: f64,
    /// Length of the run, s (the motion fades out 1 s before).
    duration_s: f64,
    /// Sample rate, Hz.
    odr_hz: f64,
}

impl HingeChain {
    fn build(self, rng: &mut Xoshiro256PlusPlus) -> Scenario {
        let n = self.axes.len();
        let hinge = |i: usize| format!("h{}", (self.joint_label)(i));
        let mut joints_m = Vec::with_capacity(n);
        let mut sensors = Vec::with_capacity(n);
        // Motion and misalignment drawn link by link (the order fixes each seed's output).
        for (i, &axis) in self.axes.iter().enumerate() {
            let origin = if i == 0 {
                self.base_origin_m
            } else {
                self.link_origin_m
            };
            let motion = random(
                rng,
                self.amplitude_deg,
                self.rate_dps,
                self.rest_s,
                self.duration_s - 1.0,
            );
            joints_m.push(joint(&hinge(i), origin, axis, motion));
            sensors.push(SimSensor {
                name: format!("link_{}", (self.link_label)(i)),
                module_id: i as u8,
                placement: SensorPlacement {
                    link: i + 1,
                    position_m: Vector3::from(self.sensor_position_m),
                    nominal_mount: UnitQuaternion::identity(),
                    misalignment: misalignment(rng, 2.0),
                },
                hardware: digital_hw(),
            });
        }
        let own = Scenario::own(
            self.name,
            joints_m,
            sensors,
            (0..n).map(|i| format!("seg_{}", (self.link_label)(i))),
            self.rest_s,
            self.duration_s,
        );
        Scenario {
            timing: TimingSpec::thesis(self.odr_hz),
            joints: (1..n)
                .map(|i| TrackedJoint {
                    name: hinge(i),
                    parent: i - 1,
                    child: i,
                    hinge_axis: Some(self.axes[i]),
                })
                .collect(),
            quantities: (1..n)
                .map(|i| {
                    quantity(
                        hinge(i),
                        joint_truth(i),
                        Estimate::HingeAngle { joint: i - 1 },
                    )
                })
                .collect(),
            ..own
        }
    }
}

fn chain5(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    HingeChain {
        name: "chain5",
        axes: vec![
            Vector3::z(),
            Vector3::y(),
            Vector3::x(),
            Vector3::y(),
            Vector3::x(),
        ],
        link_label: |i| ["a", "b", "c", "d", "e"][i].to_string(),
        joint_label: |i| (i + 1).to_string(),
        base_origin_m: [0.0, 0.0, 0.1],
        link_origin_m: [0.0, 0.0, 0.25],
        sensor_position_m: [0.03, 0.0, 0.12],
        amplitude_deg: 50.0,
        rate_dps: 80.0,
        rest_s: 3.0,
        duration_s: 23.0,
        odr_hz: 100.0,
    }
    .build(rng)
}

/// Number of modules (and links) of `chain32`: every address the network has (0..=31).
pub const CHAIN32_MODULES: usize = 32;

/// Sample rate of `chain32`, Hz.
pub const CHAIN32_ODR_HZ: f64 = 1000.0;

/// A long chain for load tests: [`CHAIN32_MODULES`] links of 8 cm standing up from the base (a
/// snake robot or continuum arm), hinge `i` about z, y, x for `i` mod 3 = 0, 1, 2, one module
/// with a 3-axis digital gyro on every link, every joint in random smooth motion (≤ 20°, ≤ 30 °/s
/// each, so the tip's rate stays inside the gyro's ±573 °/s), sampled at [`CHAIN32_ODR_HZ`] with
/// the thesis network's jitter and latency. (One 1 Mbit/s CAN bus could not carry 32 modules at
/// 1 kHz; the timing model has no bus load, so this is the chain the GUI and the tracker must keep
/// up with, not a bus design.)
fn chain32(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    let axes = [Vector3::z(), Vector3::y(), Vector3::x()];
    HingeChain {
        name: "chain32",
        axes: (0..CHAIN32_MODULES).map(|i| axes[i % 3]).collect(),
        link_label: |i| format!("{:02}", i + 1),
        joint_label: |i| format!("{:02}", i + 1),
        base_origin_m: [0.0, 0.0, 0.05],
        link_origin_m: [0.0, 0.0, 0.08],
        sensor_position_m: [0.02, 0.0, 0.04],
        amplitude_deg: 20.0,
        rate_dps: 30.0,
        rest_s: 3.0,
        duration_s: 30.0,
        odr_hz: CHAIN32_ODR_HZ,
    }
    .build(rng)
}

fn human_arm(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    let rest_s = 3.0;
    let duration_s = 25.0;
    let end = duration_s - 1.0;
    // Torso: small sway about z and y; shoulder z-y-x at one point; elbow and wrist hinges.
    // (name, origin in the parent link, axis, largest angle °, largest rate °/s)
    let dofs = [
        ("torso_z", [0.0, 0.0, 1.0], Vector3::z(), 10.0, 20.0),
        ("torso_y", [0.0, 0.0, 0.0], Vector3::y(), 8.0, 15.0),
        ("shoulder_z", [0.0, -0.18, 0.45], Vector3::z(), 40.0, 90.0),
        ("shoulder_y", [0.0, 0.0, 0.0], Vector3::y(), 40.0, 90.0),
        ("shoulder_x", [0.0, 0.0, 0.0], Vector3::x(), 30.0, 70.0),
        ("elbow", [0.0, 0.0, -0.30], Vector3::y(), 50.0, 120.0),
        ("wrist", [0.0, 0.0, -0.26], Vector3::x(), 30.0, 90.0),
    ];
    let joints_m = dofs
        .iter()
        .map(|&(name, origin, axis, amp_deg, rate_dps)| {
            joint(
                name,
                origin,
                axis,
                random(rng, amp_deg, rate_dps, rest_s, end),
            )
        })
        .collect();
    let specs = [
        ("torso", 2, [0.08, 0.0, 0.30]),
        ("upper_arm", 5, [0.04, -0.03, -0.15]),
        ("forearm", 6, [0.03, 0.0, -0.18]),
        ("hand", 7, [0.0, 0.0, -0.08]),
    ];
    let sensors = specs
        .iter()
        .enumerate()
        .map(|(i, &(name, link, pos))| SimSensor {
            name: format!("imu_{name}"),
            module_id: i as u8,
            placement: SensorPlacement {
                link,
                position_m: Vector3::from(pos),
                nominal_mount: UnitQuaternion::identity(),
                misalignment: misalignment(rng, 2.0),
            },
            hardware: nine_axis_hw(),
        })
        .collect();
    let tracked_joint = |name: &str, parent: usize, hinge_axis| TrackedJoint {
        name: name.into(),
        parent,
        child: parent + 1,
        hinge_axis,
    };
    let shoulder = |label: &str, joint: usize, axis| {
        quantity(
            label,
            joint_truth(joint),
            Estimate::SphericalEuler { joint: 0, axis },
        )
    };
    Scenario {
        joints: vec![
            tracked_joint("shoulder", 0, None),
            tracked_joint("elbow", 1, Some(Vector3::y())),
            tracked_joint("wrist", 2, Some(Vector3::x())),
        ],
        quantities: vec![
            shoulder("shoulder yaw", 2, EulerAxis::Yaw),
            shoulder("shoulder pitch", 3, EulerAxis::Pitch),
            shoulder("shoulder roll", 4, EulerAxis::Roll),
            quantity("elbow", joint_truth(5), Estimate::HingeAngle { joint: 1 }),
            quantity("wrist", joint_truth(6), Estimate::HingeAngle { joint: 2 }),
        ],
        ..Scenario::own(
            "human-arm",
            joints_m,
            sensors,
            specs.iter().map(|s| s.0.to_string()),
            rest_s,
            duration_s,
        )
    }
}

/// One module (`imu`) on the end of a yaw–pitch–roll gimbal (`joints_m`), scored by its Z-Y-X
/// Euler angles from the start.
fn gimbal_scenario(
    name: &str,
    joints_m: Vec<JointModel>,
    hardware: ModuleHardware,
    rest_s: f64,
    duration_s: f64,
) -> Scenario {
    let sensors = vec![SimSensor {
        name: "imu".into(),
        module_id: 0,
        placement: SensorPlacement {
            link: 3,
            position_m: Vector3::new(0.02, 0.01, 0.03),
            nominal_mount: UnitQuaternion::identity(),
            misalignment: UnitQuaternion::identity(),
        },
        hardware,
    }];
    let labels = ["yaw", "pitch", "roll"];
    Scenario {
        quantities: (0..3)
            .map(|i| euler_from_start(labels[i], 0, ZYX[i]))
            .collect(),
        ..Scenario::own(
            name,
            joints_m,
            sensors,
            ["body".to_string()],
            rest_s,
            duration_s,
        )
    }
}

fn imu9_random(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    let rest_s = 3.0;
    let duration_s = 33.0;
    let end = duration_s - 2.0;
    let joints_m = vec![
        joint(
            "yaw",
            [0.0, 0.0, 0.0],
            Vector3::z(),
            random(rng, 120.0, 120.0, rest_s, end),
        ),
        joint(
            "pitch",
            [0.0, 0.0, 0.0],
            Vector3::y(),
            random(rng, 60.0, 90.0, rest_s, end),
        ),
        joint(
            "roll",
            [0.0, 0.0, 0.0],
            Vector3::x(),
            random(rng, 80.0, 120.0, rest_s, end),
        ),
    ];
    gimbal_scenario("imu9-random", joints_m, nine_axis_hw(), rest_s, duration_s)
}

/// `imu9-random`'s gimbal turned through (nearly) every orientation for a minute, carrying a
/// module whose magnetometer is as a consumer part's can be inside a device: hard-iron offsets
/// of 25 µT per axis (standard deviation; the field is 45 µT) and 5 % soft iron. Uncorrected,
/// its heading is useless; calibrated from the motion (live after some seconds, or from the
/// whole recording), it is as good as a clean part's.
fn imu9_tumble(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    let rest_s = 3.0;
    let duration_s = 60.0;
    let end = duration_s - 2.0;
    // Slow sweeps of incommensurate periods (random phases) through every heading, ±75° of
    // pitch and ±150° of roll, as a person turning a device every way would (peak rates 56, 15
    // and 40 °/s): the readings cover the sphere of field directions within half a minute.
    let mut sweep = |amp_deg: f64, freq_hz: f64| JointMotion::Sines {
        parts: vec![Sinusoid {
            offset_rad: 0.0,
            amplitude_rad: amp_deg * DEG,
            freq_hz,
            phase_rad: rng.random_range(0.0..core::f64::consts::TAU),
        }],
        start_s: rest_s,
        end_s: end,
        fade_s: 1.0,
    };
    let motions = [sweep(180.0, 0.05), sweep(75.0, 0.031), sweep(150.0, 0.043)];
    let [m_yaw, m_pitch, m_roll] = motions;
    let joints_m = vec![
        joint("yaw", [0.0, 0.0, 0.0], Vector3::z(), m_yaw),
        joint("pitch", [0.0, 0.0, 0.0], Vector3::y(), m_pitch),
        joint("roll", [0.0, 0.0, 0.0], Vector3::x(), m_roll),
    ];
    let mut hardware = nine_axis_hw();
    hardware.errors.mag_offset_sd_ut = 25.0;
    hardware.errors.mag_soft_iron_sd = 0.05;
    gimbal_scenario("imu9-tumble", joints_m, hardware, rest_s, duration_s)
}

fn rest(rng: &mut Xoshiro256PlusPlus) -> Scenario {
    let mut s = fanuc_exp(1, rng);
    for j in &mut s.chain.joints {
        j.motion = JointMotion::Fixed(0.0);
    }
    s.name = "rest".into();
    s.description = description(&s.name);
    s.duration_s = 60.0;
    s.rest_s = 60.0;
    s.table_times_s.clear();
    s.quantities.clear();
    s.calibration_joints.clear();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scenario_builds_and_has_a_chain() {
        for name in scenario_names() {
            let s = Scenario::by_name(name, 1).unwrap();
            assert_eq!(s.name, name);
            assert_eq!(
                Some(s.description.as_str()),
                SCENARIOS.iter().find(|d| d.0 == name).map(|d| d.1)
            );
            let spec = s.chain_spec().unwrap();
            assert_eq!(spec.segment_count(), s.segments.len());
            assert!(s.chain_toml().contains("[[segment]]"));
        }
        assert!(matches!(
            Scenario::by_name("nope", 0),
            Err(SimError::UnknownScenario { .. })
        ));
    }

    #[test]
    fn thesis_fk_signs_match_tables() {
        // Exp. 6 at the 90° waypoint: Φ = −90, Θ = 0, Ψ = 90 (Table 5.12); exp. 7: Φ = −180.
        for (n, yaw) in [(6, -90.0), (7, -180.0)] {
            let s = Scenario::by_name(&format!("fanuc-exp{n}"), 0).unwrap();
            let t = s.table_times_s[2];
            let r0 = s.segment_rotation(0, &s.chain.link_states(0.0));
            let r = s.segment_rotation(0, &s.chain.link_states(t));
            let (roll, pitch, yaw_est) = (r0.inverse() * r).euler_angles();
            let wrap = |a: f64| {
                (a - yaw * DEG + core::f64::consts::PI).rem_euclid(core::f64::consts::TAU)
                    - core::f64::consts::PI
            };
            assert!(wrap(yaw_est).abs() < 1e-9, "exp {n} yaw {}", yaw_est / DEG);
            assert!(pitch.abs() < 1e-9 && (roll - 90.0 * DEG).abs() < 1e-9);
        }
    }
}
