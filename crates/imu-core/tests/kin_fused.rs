//! The fused hinge method (`ActiveMethod::Fused`, what `best` runs for hinges with 3-axis
//! gyros): precise like the differential method, drift-free like the constrained estimator.
//!
//! A synthetic two-segment hinge chain (closed-form motion, f64), 3-axis gyros with biases of
//! ≈ 0.5 °/s per axis that also drift (random walk), accelerometers that see gravity plus the
//! segments' real linear accelerations (lever arms, a translating base), 100 Hz, four minutes.
//! The biases are unknown to the tracker (no calibration rest is used), so the differential
//! method integrates their difference without bound; the fused method must stay bounded.

use std::f64::consts::PI;

use imu_core::ImuSample;
use imu_core::chain::{ChainBuilder, ChainSpec, JointDef, JointKind, JointMethod, SegmentDef};
use imu_core::tracker::{ActiveMethod, JointAngles, JointFlags, Tracker, TrackerConfig};
use nalgebra::{UnitQuaternion, Vector3};

const RATE_HZ: f64 = 100.0;
const G: f64 = 9.81;

/// xorshift64* with Box–Muller normals (deterministic, no dependency).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
}

/// 0 before `t0`, smooth step to 1 over `len` seconds (the recording starts at rest).
fn ramp(t: f64) -> f64 {
    let (t0, len) = (2.0, 2.0);
    let x = ((t - t0) / len).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Rich, human/robot-like motion: the upper segment swings in all three directions, the knee
/// flexes through ±50°, with slow and fast components (closed form, f64).
struct Scene {
    axis: Vector3<f64>,
    theta0: f64,
    /// Both sensors mounted z-down (the thesis's frame A): turned by π about x.
    z_down: bool,
    /// A 3-DOF joint (hip- or shoulder-like) instead of the hinge: [`Scene::joint`] turns about
    /// all three axes, and `axis`/`theta0` are unused.
    spherical: bool,
    /// The sensors also carry magnetometers in a homogeneous field (else their `mag` is NaN).
    magnetometers: bool,
}

impl Scene {
    fn parent(&self, t: f64) -> UnitQuaternion<f64> {
        let r = ramp(t);
        let roll = 0.2 + r * (0.5 * (0.37 * t).sin() + 0.25 * (1.3 * t + 0.5).sin());
        let pitch = -0.15 + r * (0.45 * (0.29 * t + 1.0).sin() + 0.2 * (1.7 * t).sin());
        let yaw = r * (1.2 * (0.11 * t).sin() + 0.4 * (0.9 * t + 2.0).sin());
        let flip = if self.z_down { PI } else { 0.0 };
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
            * UnitQuaternion::from_euler_angles(flip, 0.0, 0.0)
    }
    fn theta(&self, t: f64) -> f64 {
        let r = ramp(t);
        self.theta0
            + r * (0.6 * (0.8 * t).sin()
                + 0.25 * (2.3 * t + 0.4).sin()
                + 0.15 * (0.07 * t + 1.0).sin())
    }
    /// The joint rotation (child → parent).
    fn joint(&self, t: f64) -> UnitQuaternion<f64> {
        if !self.spherical {
            return UnitQuaternion::from_scaled_axis(self.axis * self.theta(t));
        }
        let r = ramp(t);
        let roll = 0.1 + r * (0.5 * (0.8 * t).sin() + 0.2 * (2.1 * t + 0.3).sin());
        let pitch = -0.3 + r * (0.6 * (0.6 * t + 1.0).sin() + 0.15 * (1.9 * t).sin());
        let yaw = 0.2 + r * (0.5 * (0.5 * t + 2.0).sin() + 0.2 * (1.7 * t).sin());
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
    }
    fn child(&self, t: f64) -> UnitQuaternion<f64> {
        self.parent(t) * self.joint(t)
    }
    /// Sensor positions (world, m): the base translates, the parent sensor sits 0.15 m from
    /// the base's pivot, the child sensor 0.2 m below the hinge, which is 0.4 m from the pivot.
    fn positions(&self, t: f64) -> [Vector3<f64>; 2] {
        let r = ramp(t);
        let base = Vector3::new(
            r * 0.3 * (0.6 * t).sin(),
            r * 0.2 * (0.45 * t + 1.0).sin(),
            r * 0.1 * (0.8 * t).sin(),
        );
        let qp = self.parent(t);
        let hinge = base + qp * Vector3::new(0.0, 0.0, -0.4);
        [
            base + qp * Vector3::new(0.05, 0.0, -0.15),
            hinge + self.child(t) * Vector3::new(0.03, 0.0, -0.2),
        ]
    }
}

/// Body rate (own frame) by central difference of the closed-form orientation.
fn body_rate(q: impl Fn(f64) -> UnitQuaternion<f64>, t: f64) -> Vector3<f64> {
    let h = 1e-4;
    (q(t - h).inverse() * q(t + h)).scaled_axis() / (2.0 * h)
}

/// Specific force (own frame): acceleration by central difference of the positions.
fn specific_force(
    q: &UnitQuaternion<f64>,
    pos: impl Fn(f64) -> Vector3<f64>,
    t: f64,
) -> Vector3<f64> {
    let h = 1e-3;
    let a = (pos(t + h) - 2.0 * pos(t) + pos(t - h)) / (h * h);
    q.inverse_transform_vector(&(a + Vector3::new(0.0, 0.0, G)))
}

struct Recording {
    samples: Vec<[ImuSample; 2]>,
    /// Hinge: the angle since the start.
    truth_rad: Vec<f64>,
    /// The joint rotation since the start, in the child frame (`J(0)⁻¹·J(t)`): what a spherical
    /// joint reports after a gravity start.
    truth_rot: Vec<UnitQuaternion<f64>>,
    /// World up in the parent and child frames (`P(t)ᵀ·z`, `C(t)ᵀ·z`): the part of the joint
    /// rotation gravity can observe is how it carries the child's up onto the parent's.
    ups: Vec<[Vector3<f64>; 2]>,
}

/// `two_axis`: the gyros have no z axis (NaN), like the thesis's LPR503AL.
/// `bias_deg_s`: standard deviation of the initial gyro biases (°/s); they also drift by a
/// random walk of about half that over four minutes.
fn record(scene: &Scene, duration_s: f64, seed: u64, two_axis: bool, bias_deg_s: f64) -> Recording {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let bias_sigma = bias_deg_s.to_radians();
    let bias_rw = (0.032 * bias_deg_s).to_radians();
    let mut bias = [[0.0f64; 3]; 2];
    for b in bias.iter_mut().flatten() {
        *b = bias_sigma * rng.normal();
    }
    let n = (duration_s * RATE_HZ) as usize;
    let dt = 1.0 / RATE_HZ;
    let mut out = Recording {
        samples: Vec::with_capacity(n),
        truth_rad: Vec::with_capacity(n),
        truth_rot: Vec::with_capacity(n),
        ups: Vec::with_capacity(n),
    };
    let joint0 = scene.joint(0.0);
    for k in 0..n {
        let t = k as f64 * dt;
        let quats = [scene.parent(t), scene.child(t)];
        let rates = [
            body_rate(|s| scene.parent(s), t),
            body_rate(|s| scene.child(s), t),
        ];
        let mut pair = [ImuSample::empty(k as u64 * 10_000); 2];
        for i in 0..2 {
            let f = specific_force(&quats[i], |s| scene.positions(s)[i], t);
            for a in 0..3 {
                bias[i][a] += bias_rw * dt.sqrt() * rng.normal();
                let g = rates[i][a] + bias[i][a] + 0.004 * rng.normal();
                pair[i].gyr_rad_s[a] = if two_axis && a == 2 {
                    f32::NAN
                } else {
                    g as f32
                };
                pair[i].acc_m_s2[a] = (f[a] + 0.03 * rng.normal()) as f32;
            }
            if scene.magnetometers {
                // North-east-up field of 50 µT dipping 60° (arbitrary units are fine).
                let m = quats[i].inverse_transform_vector(&Vector3::new(0.0, 0.25, -0.433));
                for a in 0..3 {
                    pair[i].mag[a] = (m[a] + 0.002 * rng.normal()) as f32;
                }
            }
        }
        out.samples.push(pair);
        out.truth_rad.push(scene.theta(t) - scene.theta0);
        out.truth_rot.push(joint0.inverse() * scene.joint(t));
        let z = Vector3::z();
        out.ups.push([
            quats[0].inverse_transform_vector(&z),
            quats[1].inverse_transform_vector(&z),
        ]);
    }
    out
}

/// Two segments (one sensor each) joined by one joint of `kind`.
fn two_segment_chain(kind: JointKind, method: Option<JointMethod>) -> ChainSpec {
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("upper", "s0").length_m(0.4))
        .unwrap();
    b.add_segment(&SegmentDef::new("lower", "s1").length_m(0.3))
        .unwrap();
    let mut j = JointDef::new("joint", "upper", "lower", kind);
    if let Some(m) = method {
        j = j.method(m);
    }
    b.add_joint(&j).unwrap();
    b.build().unwrap()
}

fn chain(axis: [f32; 3], method: Option<JointMethod>) -> ChainSpec {
    two_segment_chain(JointKind::Hinge { axis: Some(axis) }, method)
}

/// Whether joint 0's latest step corrected toward the filters.
fn fusion_corrected(tr: &Tracker) -> bool {
    tr.joint_flags(0)
        .unwrap()
        .contains(JointFlags::FUSION_CORRECTED)
}

struct Run {
    angle_rad: Vec<f64>,
    method: ActiveMethod,
    corrected_share: f64,
}

/// Runs the default tracker (gravity start) with the calibrated axis on both sides, as a user
/// with `calib::hinge` would.
fn run(rec: &Recording, axis: [f32; 3], method: Option<JointMethod>, cfg: &TrackerConfig) -> Run {
    let mut tr = Tracker::new(&chain(axis, method), cfg).unwrap();
    tr.set_hinge_axes(0, axis, Some(axis)).unwrap();
    let mut angle_rad = Vec::with_capacity(rec.samples.len());
    let mut corrected = 0usize;
    for pair in &rec.samples {
        tr.update(0, &pair[0]).unwrap();
        tr.update(1, &pair[1]).unwrap();
        let Some(JointAngles::Hinge { angle_rad: a }) = tr.joint_angles(0) else {
            panic!("hinge expected");
        };
        angle_rad.push(f64::from(a));
        corrected += usize::from(fusion_corrected(&tr));
    }
    Run {
        angle_rad,
        method: tr.joint_method(0).unwrap(),
        corrected_share: corrected as f64 / rec.samples.len() as f64,
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// RMSE (degrees) over the samples with time in `[t0_s, t1_s)`.
fn rmse_deg(rec: &Recording, est: &[f64], t0_s: f64, t1_s: f64) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (k, (e, g)) in est.iter().zip(&rec.truth_rad).enumerate() {
        let t = k as f64 / RATE_HZ;
        if t >= t0_s && t < t1_s {
            sum += wrap(e - g).powi(2);
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt().to_degrees()
}

fn scene() -> Scene {
    let a = Vector3::new(0.25, 0.95, 0.2).normalize();
    Scene {
        axis: a,
        theta0: 0.5,
        z_down: false,
        spherical: false,
        magnetometers: false,
    }
}

fn axis_f32(s: &Scene) -> [f32; 3] {
    [s.axis.x as f32, s.axis.y as f32, s.axis.z as f32]
}

#[test]
fn fused_hinge_stays_drift_free_where_the_differential_method_drifts() {
    let duration_s = 240.0;
    let scene = scene();
    let axis = axis_f32(&scene);
    let cfg = TrackerConfig::default();
    for seed in [1u64, 2] {
        let rec = record(&scene, duration_s, seed, false, 0.5);
        let best = run(&rec, axis, None, &cfg);
        let fused = run(&rec, axis, Some(JointMethod::Fused), &cfg);
        let thesis = run(&rec, axis, Some(JointMethod::Thesis), &cfg);
        let constrained = run(&rec, axis, Some(JointMethod::Constrained), &cfg);
        assert_eq!(
            best.method,
            ActiveMethod::Fused,
            "best runs fused with 3-axis gyros"
        );
        assert_eq!(fused.angle_rad, best.angle_rad);
        let last = duration_s - 60.0;
        let f_last = rmse_deg(&rec, &fused.angle_rad, last, duration_s);
        let d_last = rmse_deg(&rec, &thesis.angle_rad, last, duration_s);
        let c_last = rmse_deg(&rec, &constrained.angle_rad, last, duration_s);
        let f_all = rmse_deg(&rec, &fused.angle_rad, 0.0, duration_s);
        let f_first = rmse_deg(&rec, &fused.angle_rad, 0.0, 20.0);
        let d_first = rmse_deg(&rec, &thesis.angle_rad, 0.0, 20.0);
        println!(
            "seed {seed}: last minute RMSE fused {f_last:.2}°, differential {d_last:.1}°, \
             constrained {c_last:.2}°; whole run fused {f_all:.2}°; first 20 s fused \
             {f_first:.2}° vs differential {d_first:.2}°; correcting {:.0} % of the steps",
            100.0 * fused.corrected_share
        );
        assert!(
            f_last < 2.0,
            "seed {seed}: fused last-minute RMSE {f_last}°"
        );
        assert!(
            d_last > 3.0 * f_last.max(1.0),
            "seed {seed}: the differential method should drift here ({d_last}° vs fused {f_last}°)"
        );
        assert!(fused.corrected_share > 0.5, "{}", fused.corrected_share);
    }
}

#[test]
fn fused_hinge_with_two_axis_gyros_is_the_pure_differential_method() {
    // No z axis: the 6D filters cannot run properly, so the fused method must not correct.
    let scene = scene();
    let axis = [0.0, 1.0, 0.0];
    let scene = Scene {
        axis: Vector3::y(),
        ..scene
    };
    let rec = record(&scene, 30.0, 3, true, 0.5);
    let cfg = TrackerConfig::default();
    let fused = run(&rec, axis, None, &cfg);
    let thesis = run(&rec, axis, Some(JointMethod::Thesis), &cfg);
    assert_eq!(fused.method, ActiveMethod::Fused);
    assert_eq!(fused.corrected_share, 0.0);
    assert_eq!(fused.angle_rad, thesis.angle_rad);
}

#[test]
fn fusion_config_is_validated() {
    let c = chain([1.0, 0.0, 0.0], None);
    for cfg in [
        TrackerConfig {
            fusion_tau_s: 0.0,
            ..TrackerConfig::default()
        },
        TrackerConfig {
            fusion_tau_s: f32::NAN,
            ..TrackerConfig::default()
        },
        TrackerConfig {
            fusion_max_sigma_rad: -1.0,
            ..TrackerConfig::default()
        },
    ] {
        let err = Tracker::new(&c, &cfg).unwrap_err().to_string();
        assert!(err.contains("fusion_"), "{err}");
    }
}

#[test]
fn gravity_start_of_z_down_sensors_does_not_use_an_unconverged_filter() {
    // Both sensors upside down: their filters start at the identity, 180° off. The joint's start
    // relation must come from the gravity-levelled sensors, or the hinge axis on the parent side
    // is wrong from the start and every method's angle is off. (No gyro bias here: this is
    // about the start, not drift.)
    // Start in the zero pose (θ = 0), so the levelled relation is exact and the parent-side axis
    // follows from the child-side one.
    let scene = Scene {
        z_down: true,
        theta0: 0.0,
        ..scene()
    };
    let axis = axis_f32(&scene);
    let rec = record(&scene, 30.0, 4, false, 0.0);
    let cfg = TrackerConfig::default();
    for method in [JointMethod::Thesis, JointMethod::Fused] {
        let mut tr = Tracker::new(&chain(axis, Some(method)), &cfg).unwrap();
        // The axis only in the child frame: the parent side follows from the start relation.
        let mut est = Vec::new();
        for pair in &rec.samples {
            tr.update(0, &pair[0]).unwrap();
            tr.update(1, &pair[1]).unwrap();
            let Some(JointAngles::Hinge { angle_rad }) = tr.joint_angles(0) else {
                panic!("hinge expected");
            };
            est.push(f64::from(angle_rad));
        }
        let e = rmse_deg(&rec, &est, 0.0, 30.0);
        println!("z-down sensors, {method:?}: RMSE {e:.2}° over 30 s");
        assert!(e < 3.0, "{method:?}: {e}°");
    }
}

struct SphericalRun {
    /// Rotation error of the reported angles against the truth (degrees, per sample).
    err_deg: Vec<f64>,
    /// Inclination error: the angle between the parent's up and the child's up carried into the
    /// parent frame by the estimated joint rotation (degrees, per sample).
    incl_err_deg: Vec<f64>,
    corrected_share: f64,
    method: ActiveMethod,
}

fn run_spherical(
    rec: &Recording,
    method: Option<JointMethod>,
    cfg: &TrackerConfig,
) -> SphericalRun {
    let mut tr = Tracker::new(&two_segment_chain(JointKind::Spherical, method), cfg).unwrap();
    let mut err_deg = Vec::with_capacity(rec.samples.len());
    let mut incl_err_deg = Vec::with_capacity(rec.samples.len());
    let mut corrected = 0usize;
    for ((pair, truth), [up_p, up_c]) in rec.samples.iter().zip(&rec.truth_rot).zip(&rec.ups) {
        tr.update(0, &pair[0]).unwrap();
        tr.update(1, &pair[1]).unwrap();
        let Some(JointAngles::Spherical {
            roll_rad,
            pitch_rad,
            yaw_rad,
        }) = tr.joint_angles(0)
        else {
            panic!("spherical joint expected");
        };
        let est = imu_core::differential::from_euler_zyx(roll_rad, pitch_rad, yaw_rad);
        let est = UnitQuaternion::from_quaternion(est.quaternion().cast::<f64>());
        err_deg.push(truth.angle_to(&est).to_degrees());
        // The joint rotation itself (R_pc, not the angles since the start, whose start relation
        // assumed the relative yaw).
        let r_pc = tr.joint_rotation(0).unwrap();
        let r_pc = UnitQuaternion::from_quaternion(r_pc.quaternion().cast::<f64>());
        incl_err_deg.push((r_pc * up_c).angle(up_p).to_degrees());
        corrected += usize::from(fusion_corrected(&tr));
    }
    SphericalRun {
        err_deg,
        incl_err_deg,
        corrected_share: corrected as f64 / rec.samples.len() as f64,
        method: tr.joint_method(0).unwrap(),
    }
}

/// RMS (degrees) of per-sample errors over `[t0_s, t1_s)`.
fn rms_between(err_deg: &[f64], t0_s: f64, t1_s: f64) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (k, e) in err_deg.iter().enumerate() {
        let t = k as f64 / RATE_HZ;
        if t >= t0_s && t < t1_s {
            sum += e * e;
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

#[test]
fn fused_spherical_joint_keeps_its_inclination_where_the_differential_method_drifts() {
    // Unknown biases of ≈ 0.5 °/s and no calibration rest: the differential method's relative
    // rotation drifts without bound. The fused one corrects what gravity observes (how the
    // joint carries the child's up onto the parent's); rotation about the vertical stays
    // unobservable without magnetometers and still drifts, more slowly.
    let duration_s = 240.0;
    let scene = Scene {
        spherical: true,
        ..scene()
    };
    for seed in [1u64, 2] {
        let rec = record(&scene, duration_s, seed, false, 0.5);
        let best = run_spherical(&rec, None, &TrackerConfig::default());
        let thesis = run_spherical(&rec, Some(JointMethod::Thesis), &TrackerConfig::default());
        assert_eq!(best.method, ActiveMethod::FusedSpatial);
        assert_eq!(thesis.method, ActiveMethod::ThesisSpatial);
        let last = duration_s - 60.0;
        let rms = |v: &[f64], a, b| rms_between(v, a, b);
        let (bi_last, di_last) = (
            rms(&best.incl_err_deg, last, duration_s),
            rms(&thesis.incl_err_deg, last, duration_s),
        );
        let (b_last, d_last) = (
            rms(&best.err_deg, last, duration_s),
            rms(&thesis.err_deg, last, duration_s),
        );
        let (b_first, d_first) = (
            rms(&best.err_deg, 0.0, 20.0),
            rms(&thesis.err_deg, 0.0, 20.0),
        );
        println!(
            "spherical, seed {seed}: last minute inclination RMSE fused {bi_last:.2}°, \
             differential {di_last:.1}°; rotation RMSE fused {b_last:.1}°, differential \
             {d_last:.1}°; first 20 s rotation fused {b_first:.2}° vs differential \
             {d_first:.2}°; correcting {:.0} % of the steps",
            100.0 * best.corrected_share
        );
        assert!(
            bi_last < 2.0,
            "seed {seed}: fused inclination RMSE {bi_last}°"
        );
        assert!(
            di_last > 5.0 * bi_last.max(1.0),
            "seed {seed}: the differential inclination should drift ({di_last}°)"
        );
        assert!(b_last < d_last, "seed {seed}: {b_last}° vs {d_last}°");
        assert!(b_first < d_first, "seed {seed}: {b_first}° vs {d_first}°");
        assert!(best.corrected_share > 0.9, "{}", best.corrected_share);
    }
}

#[test]
fn fused_spherical_joint_with_magnetometer_heading_stays_drift_free() {
    // As above, with a magnetometer on each sensor in a homogeneous field and
    // `fusion_mag_heading` on: the two fields make the rotation about the vertical observable
    // too (and the start's relative yaw, 11° here, is measured instead of assumed), so the whole
    // joint rotation stays bounded. Off (the default), the magnetometers change nothing.
    let duration_s = 240.0;
    let scene = Scene {
        spherical: true,
        magnetometers: true,
        ..scene()
    };
    let mag_on = TrackerConfig {
        fusion_mag_heading: true,
        ..TrackerConfig::default()
    };
    for seed in [1u64, 2] {
        let rec = record(&scene, duration_s, seed, false, 0.5);
        let on = run_spherical(&rec, None, &mag_on);
        let off = run_spherical(&rec, None, &TrackerConfig::default());
        let last = duration_s - 60.0;
        let (on_last, off_last) = (
            rms_between(&on.err_deg, last, duration_s),
            rms_between(&off.err_deg, last, duration_s),
        );
        let on_all = rms_between(&on.err_deg, 0.0, duration_s);
        println!(
            "spherical with magnetometers, seed {seed}: last minute rotation RMSE with the \
             magnetometer heading {on_last:.2}°, without {off_last:.1}°; whole run with \
             {on_all:.2}°"
        );
        assert!(on_last < 3.0, "seed {seed}: rotation RMSE {on_last}°");
        assert!(
            off_last > 10.0 * on_last,
            "seed {seed}: {off_last}° vs {on_last}°"
        );
        // Without the option the joint does not read the fields: the same recording with the
        // magnetometers removed gives the same angles, bit for bit.
        let mut stripped = Recording {
            samples: rec.samples.clone(),
            truth_rad: rec.truth_rad.clone(),
            truth_rot: rec.truth_rot.clone(),
            ups: rec.ups.clone(),
        };
        for s in stripped.samples.iter_mut().flatten() {
            s.mag = [f32::NAN; 3];
        }
        let stripped = run_spherical(&stripped, None, &TrackerConfig::default());
        assert_eq!(stripped.err_deg, off.err_deg, "seed {seed}");
    }
}

#[test]
fn fused_spherical_joint_with_two_axis_gyros_is_the_pure_differential_method() {
    let scene = Scene {
        spherical: true,
        ..scene()
    };
    let rec = record(&scene, 30.0, 3, true, 0.5);
    let best = run_spherical(&rec, None, &TrackerConfig::default());
    let thesis = run_spherical(&rec, Some(JointMethod::Thesis), &TrackerConfig::default());
    assert_eq!(best.method, ActiveMethod::FusedSpatial);
    assert_eq!(best.corrected_share, 0.0);
    assert_eq!(best.err_deg, thesis.err_deg);
}

/// Joint 0's hinge angles over `rec` of a gravity-start tracker whose chain declares `known`,
/// after `setup` (the axes).
fn hinge_angles(rec: &Recording, known: [f32; 3], setup: &dyn Fn(&mut Tracker)) -> Vec<f64> {
    let mut tr = Tracker::new(&chain(known, None), &TrackerConfig::default()).unwrap();
    setup(&mut tr);
    rec.samples
        .iter()
        .map(|pair| {
            tr.update(0, &pair[0]).unwrap();
            tr.update(1, &pair[1]).unwrap();
            let Some(JointAngles::Hinge { angle_rad }) = tr.joint_angles(0) else {
                panic!("hinge expected");
            };
            f64::from(angle_rad)
        })
        .collect()
}

/// `set_hinge_axes_fitted`: with the fit's child axis equal to the joint's it is
/// `set_hinge_axes`; with a known child axis 2° off the fitted pair (a declared axis and a
/// sensor mounted 2° off, as the simulator's modules are), the fitted pair fixes the zero pose
/// and the known axis follows, where pairing the known axis with the fitted parent side
/// directly swings the zero pose by the 2°. Measured (60 s, seed 1): RMSE 0.778° with the
/// fitted pair, 1.335° paired directly, 0.607° with the exact axis.
#[test]
fn a_fitted_parent_side_keeps_the_known_child_axis() {
    let scene = scene();
    let axis = axis_f32(&scene);
    let rec = record(&scene, 60.0, 1, false, 0.5);
    let same = hinge_angles(&rec, axis, &|tr| {
        tr.set_hinge_axes(0, axis, Some(axis)).unwrap()
    });
    let fitted = hinge_angles(&rec, axis, &|tr| {
        tr.set_hinge_axes_fitted(0, axis, axis, axis).unwrap()
    });
    let apart = same
        .iter()
        .zip(&fitted)
        .map(|(a, b)| wrap(a - b).abs().to_degrees())
        .fold(0.0, f64::max);
    assert!(apart < 1e-3, "{apart}°");
    let off = UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::from(axis).cross(&Vector3::z())),
        2.0f32.to_radians(),
    );
    let known: [f32; 3] = (off * Vector3::from(axis)).into();
    let direct = hinge_angles(&rec, known, &|tr| {
        tr.set_hinge_axes(0, known, Some(axis)).unwrap()
    });
    let fitted = hinge_angles(&rec, known, &|tr| {
        tr.set_hinge_axes_fitted(0, known, axis, axis).unwrap()
    });
    let end = rec.samples.len() as f64 / RATE_HZ;
    let (direct, fitted, exact) = (
        rmse_deg(&rec, &direct, 0.0, end),
        rmse_deg(&rec, &fitted, 0.0, end),
        rmse_deg(&rec, &same, 0.0, end),
    );
    eprintln!(
        "known axis 2° off: RMSE {fitted:.3}° (fitted pair) / {direct:.3}° (paired directly); exact axis {exact:.3}°"
    );
    assert!(fitted < direct, "{fitted:.3}° vs {direct:.3}°");
}
