//! The Tracker as a system: the filter-based methods on exact synthetic motion, the gravity
//! start, hinge-axis calibration feeding the tracker, asynchronous sensors, gaps and errors.

mod kin_common;

use imu_core::calib::hinge::{GyroPair, HingeParams, HingeVerdict, estimate_hinge_axes};
use imu_core::chain::{ChainBuilder, ChainSpec, JointDef, JointKind, JointMethod, SegmentDef};
use imu_core::differential::Integration;
use imu_core::tracker::{
    ActiveMethod, JointAngles, JointFlags, StartPose, Tracker, TrackerConfig, TrackerError,
};
use imu_core::{ImuSample, SampleFlags};
use kin_common::{Motion, Rng, Sine, Traj, to_f64};
use nalgebra::{UnitQuaternion, Vector3};

const G: f64 = 9.806_65;

fn hinge_chain(axis: Option<[f32; 3]>, method: Option<JointMethod>) -> ChainSpec {
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("thigh", "femur").length_m(0.4))
        .unwrap();
    b.add_segment(&SegmentDef::new("shank", "tibia").length_m(0.4))
        .unwrap();
    let mut j = JointDef::new("knee", "thigh", "shank", JointKind::Hinge { axis });
    if let Some(m) = method {
        j = j.method(m);
    }
    b.add_joint(&j).unwrap();
    b.build().unwrap()
}

/// One sample per sensor of `m` at `t`: exact rates, and specific force = gravity only
/// (sensors at their rotation centres), both in the sensor frame (`mounts`: sensor → segment).
fn samples(m: &Motion, mounts: &[UnitQuaternion<f64>], t_us: u64) -> Vec<ImuSample> {
    let t = t_us as f64 * 1e-6;
    let abs = m.absolute(t);
    let rates = m.body_rates(t);
    (0..m.segments())
        .map(|i| {
            let w = mounts[i].inverse_transform_vector(&rates[i]);
            let q_ws = abs[i] * mounts[i];
            let f = q_ws.inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
            let mut s = ImuSample::empty(t_us);
            s.gyr_rad_s = [w.x as f32, w.y as f32, w.z as f32];
            s.acc_m_s2 = [f.x as f32, f.y as f32, f.z as f32];
            s
        })
        .collect()
}

fn knee_motion(rng: &mut Rng) -> Motion {
    Motion {
        root: Traj::Spherical {
            roll: Sine::new(0.0, 0.3, rng.range(0.1, 0.3), rng.range(0.0, 6.0)),
            pitch: Sine::new(0.0, 0.3, rng.range(0.1, 0.3), rng.range(0.0, 6.0)),
            yaw: Sine::new(0.0, 0.8, rng.range(0.05, 0.2), rng.range(0.0, 6.0)),
        },
        joints: vec![Traj::Hinge {
            axis: Vector3::y(),
            angle: Sine::new(0.0, 0.8, 0.4, 0.0),
        }],
    }
}

fn hinge_angle(tr: &Tracker, j: usize) -> f32 {
    match tr.joint_angles(j).unwrap() {
        JointAngles::Hinge { angle_rad } => angle_rad,
        a => panic!("not a hinge: {a:?}"),
    }
}

#[test]
fn best_methods_track_a_hinge_from_filters() {
    // Motion starts with every angle zero (the Identity start pose).
    let mut rng = Rng(1);
    let mut m = knee_motion(&mut rng);
    if let Traj::Spherical { roll, pitch, yaw } = &mut m.root {
        roll.phase = 0.0;
        pitch.phase = 0.0;
        yaw.phase = 0.0;
    }
    let mounts = [UnitQuaternion::identity(); 2];
    for method in [
        JointMethod::Best,
        JointMethod::Fused,
        JointMethod::Orientation,
        JointMethod::Thesis,
    ] {
        let chain = hinge_chain(Some([0.0, 1.0, 0.0]), Some(method));
        let mut tr = Tracker::new(&chain, &TrackerConfig::default()).unwrap();
        let expected = match method {
            JointMethod::Best | JointMethod::Fused => ActiveMethod::Fused,
            JointMethod::Constrained => ActiveMethod::Constrained,
            JointMethod::Orientation => ActiveMethod::Orientation,
            _ => ActiveMethod::ThesisPlanar,
        };
        assert_eq!(tr.joint_method(0), Some(expected));
        let mut worst = 0.0f64;
        let mut worst_root = 0.0f64;
        for k in 0..2000u64 {
            let t_us = k * 10_000; // 100 Hz, 20 s
            for (i, s) in samples(&m, &mounts, t_us).iter().enumerate() {
                tr.update(i, s).unwrap();
            }
            let t = t_us as f64 * 1e-6;
            let truth = if let Traj::Hinge { angle, .. } = &m.joints[0] {
                angle.at(t)
            } else {
                0.0
            };
            worst = worst.max((f64::from(hinge_angle(&tr, 0)) - truth).abs());
            let q = tr.sensor_quat(0).unwrap();
            let q = to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q[0], q[1], q[2], q[3],
            )));
            worst_root = worst_root.max(q.angle_to(&m.absolute(t)[0]));
        }
        eprintln!("{method:?}: worst hinge error {worst:.2e} rad, root {worst_root:.2e} rad");
        // The thesis method integrates exactly (Heun); the filter-based methods inherit the
        // per-sensor filters' accuracy on this motion (about 0.3° at 100 Hz).
        let tol = if method == JointMethod::Thesis {
            1e-4
        } else {
            2e-2
        };
        assert!(worst < tol, "{method:?}: {worst}");
        assert!(worst_root < 1e-2, "{method:?}: root {worst_root}");
    }
}

#[test]
fn gravity_start_derives_the_relative_start_rotation() {
    // Both sensors at rest, tilted differently (no relative yaw): the start relation is exact.
    let chain = {
        let mut b = ChainBuilder::new();
        b.add_segment(&SegmentDef::new("a", "sa")).unwrap();
        b.add_segment(&SegmentDef::new("b", "sb")).unwrap();
        b.add_joint(&JointDef::new("ab", "a", "b", JointKind::Spherical))
            .unwrap();
        b.build().unwrap()
    };
    let cfg = TrackerConfig {
        start: StartPose::Gravity { gate: 0.05 },
        ..TrackerConfig::thesis()
    };
    let mut tr = Tracker::new(&chain, &cfg).unwrap();
    let qa = UnitQuaternion::from_euler_angles(0.3f64, -0.2, 0.0);
    let qb = UnitQuaternion::from_euler_angles(-0.5f64, 0.6, 0.0);
    let f = |q: &UnitQuaternion<f64>| {
        let f = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
        [f.x as f32, f.y as f32, f.z as f32]
    };
    // A first sample that fails the gate (moving) is not used.
    let mut s = ImuSample::empty(0);
    s.gyr_rad_s = [0.0; 3];
    s.acc_m_s2 = [0.0, 0.0, 12.0];
    tr.update(0, &s).unwrap();
    assert!(!tr.sensor_started(0));
    assert!(tr.joint_flags(0).unwrap().contains(JointFlags::NOT_READY));
    for k in 1..10u64 {
        let mut s = ImuSample::empty(k * 10_000);
        s.gyr_rad_s = [0.0; 3];
        s.acc_m_s2 = f(&qa);
        tr.update(0, &s).unwrap();
        s.acc_m_s2 = f(&qb);
        tr.update(1, &s).unwrap();
    }
    let rel = to_f64(&tr.joint_rotation(0).unwrap());
    let truth = qa.inverse() * qb;
    assert!(rel.angle_to(&truth) < 1e-5, "{}", rel.angle_to(&truth));
    let flags = tr.joint_flags(0).unwrap();
    assert!(flags.contains(JointFlags::YAW_ASSUMED) && !flags.contains(JointFlags::NOT_READY));
    let q0 = tr.sensor_quat(0).unwrap();
    let q0 = to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q0[0], q0[1], q0[2], q0[3],
    )));
    assert!(q0.angle_to(&qa) < 1e-5);

    // The start pose is the zero pose (as for hinges): the angles are 0 there, although the
    // relation holds the sensors' different tilts (with identity mounts, what an unknown
    // mounting tilt looks like) ...
    let angles = |tr: &Tracker| match tr.joint_angles(0).unwrap() {
        JointAngles::Spherical {
            roll_rad,
            pitch_rad,
            yaw_rad,
        } => [
            f64::from(roll_rad),
            f64::from(pitch_rad),
            f64::from(yaw_rad),
        ],
        a => panic!("not spherical: {a:?}"),
    };
    let a0 = angles(&tr);
    assert!(a0.iter().all(|a| a.abs() < 1e-5), "start angles {a0:?}");
    // ... and then describe the child's rotation since the start, `R_zeroᵀ·R_pc`.
    let w = [0.2f32, -0.1, 0.3];
    for k in 10..110u64 {
        let mut s = ImuSample::empty(k * 10_000);
        s.gyr_rad_s = [0.0; 3];
        s.acc_m_s2 = f(&qa);
        tr.update(0, &s).unwrap();
        s.gyr_rad_s = w;
        s.acc_m_s2 = f(&qb);
        tr.update(1, &s).unwrap();
    }
    let since = truth.inverse() * to_f64(&tr.joint_rotation(0).unwrap());
    let (roll, pitch, yaw) = since.euler_angles();
    let a1 = angles(&tr);
    for (got, want) in a1.iter().zip([roll, pitch, yaw]) {
        assert!(
            (got - want).abs() < 1e-4,
            "angles {a1:?} vs {:?}",
            [roll, pitch, yaw]
        );
    }
    // (1 s of w, give or take the first step.)
    let expect = UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.1, 0.3));
    assert!(
        since.angle_to(&expect) < 4e-3,
        "{}",
        since.angle_to(&expect)
    );
}

#[test]
fn the_start_rest_recognised_drops_what_the_unlearnt_bias_integrated() {
    // Two sensors joined by a hinge about x lie still for 3 s, then the joint turns by 0.5 rad.
    // Until the rest detector recognises the rest (1.5 s, flag AT_REST) the child's gyro still
    // carries its bias, 0.03 rad/s about x; from then on the bias is learnt (rates 0). The
    // re-start at the first AT_REST sample drops the 0.045 rad integrated before; with it
    // switched off (settle_window_s = 0) that error stays in the child's orientation and in the
    // joint angle.
    let chain = {
        let mut b = ChainBuilder::new();
        b.add_segment(&SegmentDef::new("a", "sa")).unwrap();
        b.add_segment(&SegmentDef::new("b", "sb")).unwrap();
        b.add_joint(&JointDef::new(
            "ab",
            "a",
            "b",
            JointKind::Hinge {
                axis: Some([1.0, 0.0, 0.0]),
            },
        ))
        .unwrap();
        b.build().unwrap()
    };
    let run = |settle_window_s: f32| {
        let cfg = TrackerConfig {
            settle_window_s,
            ..TrackerConfig::default()
        };
        let mut tr = Tracker::new(&chain, &cfg).unwrap();
        let mut angle = 0.0f64;
        for k in 0..5000u64 {
            let t_s = k as f64 * 1e-3;
            let rate = if (3.0..4.0).contains(&t_s) { 0.5 } else { 0.0 };
            let mut s = ImuSample::empty(1_000 + k * 1_000);
            s.acc_m_s2 = [0.0, 0.0, G as f32];
            if (1.5..3.0).contains(&t_s) {
                s.flags = SampleFlags(SampleFlags::AT_REST);
            }
            tr.update(0, &s).unwrap();
            // The child turns about x with the joint; gravity seen from it turns too.
            let (sn, cs) = angle.sin_cos();
            s.acc_m_s2 = [0.0, (G * sn) as f32, (G * cs) as f32];
            let bias = if t_s < 1.5 { 0.03 } else { 0.0 };
            s.gyr_rad_s = [(rate + bias) as f32, 0.0, 0.0];
            tr.update(1, &s).unwrap();
            angle += rate * 1e-3;
        }
        let est = match tr.joint_angles(0).unwrap() {
            JointAngles::Hinge { angle_rad } => f64::from(angle_rad),
            other => panic!("{other:?}"),
        };
        (est - angle).abs()
    };
    let (with, without) = (run(2.0), run(0.0));
    assert!(with < 2e-3, "joint angle {with} rad off with the re-start");
    assert!(
        (without - 0.045).abs() < 5e-3,
        "without it the bias integral stays: {without} rad"
    );
}

#[test]
fn estimated_hinge_axis_feeds_the_tracker() {
    // Unknown axis: the angle is NaN and flagged; after calibration it tracks the truth.
    let mut rng = Rng(77);
    let m = knee_motion(&mut rng);
    let mounts = [
        UnitQuaternion::from_euler_angles(0.2, 0.1, 1.0),
        UnitQuaternion::from_euler_angles(-0.3, 0.4, -2.0),
    ];
    let chain = hinge_chain(None, None);
    let mut b = ChainBuilder::new();
    for s in chain.segments() {
        let q = mounts[chain.segment_index(&s.name).unwrap()];
        b.add_segment(
            &SegmentDef::new(&s.name, &s.sensor)
                .mount([q.w as f32, q.i as f32, q.j as f32, q.k as f32]),
        )
        .unwrap();
    }
    b.add_joint(&JointDef::new(
        "knee",
        "thigh",
        "shank",
        JointKind::Hinge { axis: None },
    ))
    .unwrap();
    let chain = b.build().unwrap();
    let mut tr = Tracker::new(&chain, &TrackerConfig::thesis()).unwrap();
    assert_eq!(tr.joint_method(0), Some(ActiveMethod::ThesisSpatial));
    // Declared start pose = the truth at t = 0.
    let abs0 = m.absolute(0.0);
    for i in 0..2 {
        let q = abs0[i] * mounts[i];
        tr.set_sensor_orientation(i, [q.w as f32, q.i as f32, q.j as f32, q.k as f32])
            .unwrap();
    }
    let mut pairs = Vec::new();
    for k in 0..3000u64 {
        let s = samples(&m, &mounts, k * 10_000);
        pairs.push(GyroPair::from_samples(&s[0], &s[1]));
        tr.update(0, &s[0]).unwrap();
        tr.update(1, &s[1]).unwrap();
    }
    assert!(hinge_angle(&tr, 0).is_nan());
    assert!(
        tr.joint_flags(0)
            .unwrap()
            .contains(JointFlags::AXIS_UNKNOWN)
    );
    let fit = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
    assert_eq!(fit.verdict, HingeVerdict::Reliable, "{fit:?}");
    // Child sensor frame → child segment frame.
    let mc = tr.chain().segments()[1].mount;
    let axis_seg = mc * Vector3::from(fit.axis_child);
    tr.set_hinge_axis(0, axis_seg.into()).unwrap();
    assert!(
        !tr.joint_flags(0)
            .unwrap()
            .contains(JointFlags::AXIS_UNKNOWN)
    );
    // The angle since the zero pose (start) about the estimated axis; the axis sign is a
    // convention, so compare magnitudes of the change with the truth's.
    let t = 2999.0 * 0.01;
    let truth = if let Traj::Hinge { angle, .. } = &m.joints[0] {
        angle.at(t) - angle.at(0.0)
    } else {
        0.0
    };
    let est = f64::from(hinge_angle(&tr, 0));
    assert!((est.abs() - truth.abs()).abs() < 5e-3, "{est} vs {truth}");
    assert!(matches!(
        tr.set_hinge_axis(0, [0.0; 3]),
        Err(TrackerError::BadAxis { joint: 0 })
    ));
}

/// The knee motion of seed 3 with identity mounts, and a thesis tracker (Heun integration) of
/// the y hinge whose root starts at the true orientation.
fn thesis_knee() -> (Motion, [UnitQuaternion<f64>; 2], Tracker) {
    let m = knee_motion(&mut Rng(3));
    let chain = hinge_chain(Some([0.0, 1.0, 0.0]), None);
    let cfg = TrackerConfig {
        integration: Integration::Heun,
        ..TrackerConfig::thesis()
    };
    let mut tr = Tracker::new(&chain, &cfg).unwrap();
    let q = m.absolute(0.0)[0];
    tr.set_sensor_orientation(0, [q.w as f32, q.i as f32, q.j as f32, q.k as f32])
        .unwrap();
    (m, [UnitQuaternion::identity(); 2], tr)
}

#[test]
fn asynchronous_sensors_use_the_latest_parent_state() {
    let sync = async_run(0, 10_000);
    let skewed = async_run(3_000, 10_000);
    let other_rate = async_run(3_000, 7_299);
    eprintln!(
        "worst hinge error: synchronous {sync:.2e}, skewed {skewed:.2e}, 137 Hz {other_rate:.2e}"
    );
    assert!(
        sync < 1e-4 && skewed < 2e-4 && other_rate < 2e-4,
        "{sync} {skewed} {other_rate}"
    );
}

/// Two modules on their own clocks (both 100 Hz, the child 5 ms after the parent): at the
/// parent's sample times the hinge angle of the child's latest sample is 5 ms old. Carried
/// forward to the row's time (`joint_angles_at`, `sensor_quat_at`) it is the angle and the
/// orientation at that time; past 1.5 sample intervals nothing is carried (held).
#[test]
fn outputs_carried_to_a_later_time_match_the_motion_there() {
    let (m, mounts, mut tr) = thesis_knee();
    let off = 5_000u64;
    let angle_at = |t_us: u64| {
        let Traj::Hinge { angle, .. } = &m.joints[0] else {
            unreachable!()
        };
        angle.at(t_us as f64 * 1e-6) - angle.at(off as f64 * 1e-6)
    };
    let hinge = |a: Option<JointAngles>| match a {
        Some(JointAngles::Hinge { angle_rad }) => f64::from(angle_rad),
        other => panic!("{other:?}"),
    };
    let quat_err = |q: [f32; 4], t_us: u64| {
        let truth = m.absolute(t_us as f64 * 1e-6)[0];
        let est = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f64::from(q[0]),
            f64::from(q[1]),
            f64::from(q[2]),
            f64::from(q[3]),
        ));
        est.angle_to(&truth)
    };
    let (mut held_joint, mut carried_joint) = (0.0f64, 0.0f64);
    let (mut held_root, mut carried_root) = (0.0f64, 0.0f64);
    for k in 0..1000u64 {
        let tp = k * 10_000;
        tr.update(0, &samples(&m, &mounts, tp)[0]).unwrap();
        let tc = tp + off;
        if k > 10 {
            // The parent's row: the child's state is 5 ms old.
            let truth = angle_at(tp);
            held_joint = held_joint.max((hinge(tr.joint_angles(0)) - truth).abs());
            carried_joint = carried_joint.max((hinge(tr.joint_angles_at(0, tp)) - truth).abs());
        }
        tr.update(1, &samples(&m, &mounts, tc)[1]).unwrap();
        if k > 10 {
            // The child's row: the root's state is 5 ms old.
            held_root = held_root.max(quat_err(tr.sensor_quat(0).unwrap(), tc));
            carried_root = carried_root.max(quat_err(tr.sensor_quat_at(0, tc).unwrap(), tc));
            // At the sensor's own time nothing changes; beyond 1.5 intervals nothing is carried.
            // The poses at that time are the carried orientations (identity mounts).
            let mut poses = [imu_core::fk::Pose::identity(); 2];
            tr.segment_poses_at(&mut poses, tc).unwrap();
            for (i, pose) in poses.iter().enumerate() {
                let q = tr.sensor_quat_at(i, tc).unwrap();
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[0], q[1], q[2], q[3],
                ));
                assert!(pose.rotation.angle_to(&q) < 1e-5, "segment {i}");
            }
            // (The child's own orientation at its own time still carries the root part.)
            assert_eq!(tr.joint_angles_at(0, tc), tr.joint_angles(0));
            assert_eq!(tr.sensor_quat_at(0, tp + 16_000), tr.sensor_quat(0));
            assert_eq!(tr.joint_angles_at(0, tc + 16_000), tr.joint_angles(0));
            // The row writer's one-call view is the same answers, carried or not.
            for (i, t) in [(0, tc), (1, tc), (0, tp), (1, tp), (0, tp + 16_000)] {
                let row = tr.sensor_row_at(i, t).unwrap();
                assert_eq!(Some(row.quat), tr.sensor_quat_at(i, t), "sensor {i} at {t}");
                let q6 = tr.sensor_quat_6d_at(i, t).unwrap_or([f32::NAN; 4]);
                assert_eq!(row.quat_6d.map(f32::to_bits), q6.map(f32::to_bits));
                assert_eq!(Some(row.flags), tr.sensor_flags(i));
            }
            assert_eq!(tr.sensor_row_at(2, tc), None);
        }
    }
    eprintln!(
        "worst over 10 s: hinge held {held_joint:.2e} carried {carried_joint:.2e} rad; \
         root held {held_root:.2e} carried {carried_root:.2e} rad"
    );
    assert!(held_joint > 5e-3, "the held angle lags: {held_joint}");
    assert!(
        carried_joint < 0.05 * held_joint,
        "{carried_joint} vs {held_joint}"
    );
    assert!(held_root > 2e-3, "the held root lags: {held_root}");
    assert!(
        carried_root < 0.05 * held_root,
        "{carried_root} vs {held_root}"
    );
}

/// The whole-row view (`sensor_rows_at`: the chain composed once, down from the root) is every
/// sensor's own row (`sensor_row_at`: composed from the root for each) to the bit: a 5-link
/// hinge chain (default methods) with mounted sensors on their own clocks, the last one
/// starting late, rows asked at each sample's time, between samples and after a sensor's
/// carry limit.
#[test]
fn a_whole_row_is_each_sensors_row() {
    const N: usize = 5;
    let names: Vec<(String, String, String)> = (0..N)
        .map(|i| (format!("seg{i}"), format!("s{i}"), format!("j{i}")))
        .collect();
    let mounts: Vec<UnitQuaternion<f64>> = (0..N)
        .map(|i| UnitQuaternion::from_euler_angles(0.3 * i as f64, -0.2, 0.1 * i as f64))
        .collect();
    let axes = [Vector3::y(), Vector3::z(), Vector3::x(), Vector3::y()];
    let mut b = ChainBuilder::new();
    for (i, (seg, sensor, _)) in names.iter().enumerate() {
        let q = mounts[i];
        let q = [q.w as f32, q.i as f32, q.j as f32, q.k as f32];
        b.add_segment(&SegmentDef::new(seg, sensor).mount(q))
            .unwrap();
    }
    for i in 1..N {
        let a = axes[i - 1];
        let axis = Some([a.x as f32, a.y as f32, a.z as f32]);
        b.add_joint(&JointDef::new(
            &names[i].2,
            &names[i - 1].0,
            &names[i].0,
            JointKind::Hinge { axis },
        ))
        .unwrap();
    }
    let chain = b.build().unwrap();
    let mut rng = Rng(7);
    let m = Motion {
        root: knee_motion(&mut rng).root,
        joints: (0..N - 1)
            .map(|k| Traj::Hinge {
                axis: axes[k],
                angle: Sine::new(0.0, 0.5, 0.3 + 0.1 * k as f64, 0.0),
            })
            .collect(),
    };
    let mut tr = Tracker::new(&chain, &TrackerConfig::default()).unwrap();
    let mut compared = 0;
    for k in 0..400u64 {
        for i in 0..N {
            if i == N - 1 && k < 150 {
                continue;
            }
            let t = k * 10_000 + i as u64 * 1_700;
            tr.update(i, &samples(&m, &mounts, t)[i]).unwrap();
            for t_row in [t, t + 1_000, t + 9_000, t + 40_000] {
                let mut rows = Vec::new();
                tr.sensor_rows_at(t_row, |s, row| rows.push((s, row)));
                assert_eq!(rows.len(), N, "at {t_row}");
                for (s, row) in rows {
                    let own = tr.sensor_row_at(s, t_row).unwrap();
                    let bits = |q: [f32; 4]| q.map(f32::to_bits);
                    assert_eq!(bits(row.quat), bits(own.quat), "sensor {s} at {t_row}");
                    assert_eq!(
                        bits(row.quat_6d),
                        bits(own.quat_6d),
                        "sensor {s} at {t_row}"
                    );
                    assert_eq!(row.flags, own.flags, "sensor {s} at {t_row}");
                    compared += usize::from(row.quat[0].is_finite());
                }
            }
        }
    }
    // (Rows with every sensor started and tracked were compared, not only NaN ones.)
    assert!(compared > 5_000, "{compared} finite rows");
}

fn async_run(off: u64, per: u64) -> f64 {
    // Parent at 100 Hz, child at 137 Hz, offset clocks: the parent's rate is interpolated to
    // the child's sample times.
    let (m, mounts, mut tr) = thesis_knee();
    let (mut tp, mut tc) = (0u64, off);
    let mut worst = 0.0f64;
    while tc < 10_000_000 {
        if tp <= tc {
            tr.update(0, &samples(&m, &mounts, tp)[0]).unwrap();
            tp += 10_000;
        } else {
            tr.update(1, &samples(&m, &mounts, tc)[1]).unwrap();
            let t = tc as f64 * 1e-6;
            // Hinge angle 0 at the child's first sample (the start pose).
            let truth = if let Traj::Hinge { angle, .. } = &m.joints[0] {
                angle.at(t) - angle.at(off as f64 * 1e-6)
            } else {
                0.0
            };
            worst = worst.max((f64::from(hinge_angle(&tr, 0)) - truth).abs());
            tc += per;
        }
    }
    worst
}

#[test]
fn gaps_and_bad_input_are_reported() {
    let chain = hinge_chain(Some([1.0, 0.0, 0.0]), Some(JointMethod::Thesis));
    let mut tr = Tracker::new(&chain, &TrackerConfig::thesis()).unwrap();
    let mut s = ImuSample::empty(1_000);
    s.gyr_rad_s = [0.1, 0.0, 0.0];
    tr.update(0, &s).unwrap();
    tr.update(1, &s).unwrap();
    assert!(matches!(
        tr.update(2, &s),
        Err(TrackerError::UnknownSensor { index: 2, count: 2 })
    ));
    let e = tr.update(1, &s).unwrap_err();
    assert!(matches!(
        e,
        TrackerError::TimeNotIncreasing {
            sensor: 1,
            prev_t_us: 1000,
            t_us: 1000
        }
    ));
    assert!(e.to_string().contains("sensor 1"));
    // One second later: a gap, not integrated.
    let mut s2 = s;
    s2.t_us = 1_001_000;
    s2.gyr_rad_s = [0.0, 0.0, 0.0];
    tr.update(0, &s2).unwrap();
    s2.gyr_rad_s = [1.0, 0.0, f32::INFINITY];
    let f = tr.update(1, &s2).unwrap();
    assert!(f.contains(SampleFlags::GAP_BEFORE) && f.contains(SampleFlags::INVALID_VALUE));
    assert!(tr.joint_flags(0).unwrap().contains(JointFlags::GAP));
    assert!(hinge_angle(&tr, 0).abs() < 1e-6);
    assert!(tr.joint_angles(5).is_none() && tr.sensor_quat(9).is_none());
    assert!(matches!(
        tr.set_sensor_orientation(0, [2.0, 0.0, 0.0, 0.0]),
        Err(TrackerError::NonUnitQuaternion { .. })
    ));
    assert!(matches!(
        tr.set_joint_angles(
            0,
            JointAngles::Spherical {
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: 0.0
            }
        ),
        Err(TrackerError::AnglesDoNotFit { joint: 0 })
    ));
}

#[test]
fn independent_sensors_report_their_filter_orientation() {
    let chain = ChainSpec::independent(&["imu"]).unwrap();
    let mut tr = Tracker::new(&chain, &TrackerConfig::default()).unwrap();
    // Tilted by 0.4 rad about x and at rest: the filter levels it.
    let q = UnitQuaternion::from_euler_angles(0.4f64, 0.0, 0.0);
    let f = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
    for k in 0..500u64 {
        let mut s = ImuSample::empty(k * 10_000);
        s.gyr_rad_s = [0.0; 3];
        s.acc_m_s2 = [f.x as f32, f.y as f32, f.z as f32];
        tr.update(0, &s).unwrap();
    }
    let e = tr.sensor_quat(0).unwrap();
    let e = to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        e[0], e[1], e[2], e[3],
    )));
    let (r, p, _) = e.euler_angles();
    assert!((r - 0.4).abs() < 1e-3 && p.abs() < 1e-3, "{r} {p}");
    assert!(tr.filter_output(0).is_some());
}

#[test]
fn lone_root_losing_a_gyro_axis_continues_from_its_filter() {
    // A lone root on its filter does not integrate its own gyro copy; when an axis goes
    // missing the orientation source switches to that integration, which must start from the
    // filter's orientation (no jump) and then follow the gyro.
    let chain = ChainSpec::independent(&["imu"]).unwrap();
    let mut tr = Tracker::new(&chain, &TrackerConfig::default()).unwrap();
    let w_x = 0.3f32; // rad/s about sensor x, for 2 s, then the z axis drops out
    let mut q_true = UnitQuaternion::<f64>::identity();
    let mut before = None;
    for k in 0..4000u64 {
        let t_us = 1_000 + k * 1_000;
        if k > 0 {
            q_true *=
                UnitQuaternion::from_scaled_axis(Vector3::new(f64::from(w_x) * 1e-3, 0.0, 0.0));
        }
        let f = q_true.inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
        let mut s = ImuSample::empty(t_us);
        s.gyr_rad_s = [w_x, 0.0, if k < 2000 { 0.0 } else { f32::NAN }];
        s.acc_m_s2 = [f.x as f32, f.y as f32, f.z as f32];
        tr.update(0, &s).unwrap();
        let e = tr.sensor_quat(0).unwrap();
        let e = to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            e[0], e[1], e[2], e[3],
        )));
        if k == 1999 {
            before = Some(e);
        }
        if k == 2000 {
            let step = before.unwrap().angle_to(&e);
            assert!(step < 2e-3, "jump at the switch: {step} rad");
        }
        if k == 3999 {
            let err = q_true.angle_to(&e);
            assert!(
                err < 0.01,
                "gyro integration after the switch: {err} rad off"
            );
        }
    }
    assert_eq!(tr.filter_output(0).map(|o| o.quat.len()), Some(4));
}

#[test]
fn lone_root_with_a_declared_two_axis_gyro_takes_the_filter() {
    // A 2-axis gyro (no z, like the thesis module's) whose x reads 0.02 rad/s too high, turning
    // about x for 10 s. Declared with set_gyro_axes, the root's orientation is its filter's:
    // gravity corrects the inclination the bias tilts, and no sample is flagged. Undeclared,
    // the missing z is a dropout and the root integrates its gyro, bias and all.
    let run = |declare: bool| {
        let chain = ChainSpec::independent(&["imu"]).unwrap();
        let mut tr = Tracker::new(&chain, &TrackerConfig::default()).unwrap();
        if declare {
            tr.set_gyro_axes(0, [true, true, false]).unwrap();
        }
        let w_x = 0.3f32;
        let mut q_true = UnitQuaternion::<f64>::identity();
        let mut invalid = 0;
        let mut err = 0.0;
        for k in 0..10_000u64 {
            if k > 0 {
                q_true *=
                    UnitQuaternion::from_scaled_axis(Vector3::new(f64::from(w_x) * 1e-3, 0.0, 0.0));
            }
            let f = q_true.inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
            let mut s = ImuSample::empty(1_000 + k * 1_000);
            s.gyr_rad_s = [w_x + 0.02, 0.0, f32::NAN];
            s.acc_m_s2 = [f.x as f32, f.y as f32, f.z as f32];
            let flags = tr.update(0, &s).unwrap();
            invalid += usize::from(flags.contains(SampleFlags::INVALID_VALUE));
            let e = tr.sensor_quat(0).unwrap();
            let e = to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                e[0], e[1], e[2], e[3],
            )));
            err = q_true.angle_to(&e);
        }
        let from_filter = tr.sensor_quat(0) == tr.filter_output(0).map(|o| o.quat);
        (err, invalid, from_filter)
    };
    let (err, invalid, from_filter) = run(true);
    assert!(
        from_filter,
        "declared: the root reports its filter's orientation"
    );
    assert_eq!(invalid, 0, "declared: an absent axis is not flagged");
    // (The filter lags a constant bias by about bias × tau_acc_s = 0.06 rad: the bias estimate
    // in motion needs three axes.)
    assert!(err < 0.08, "declared: {err} rad off after 10 s");
    let (err, invalid, from_filter) = run(false);
    assert!(!from_filter && invalid == 10_000);
    assert!(
        err > 0.18,
        "undeclared: the gyro integration drifts ({err} rad)"
    );
}

#[test]
fn thesis_single_axis_correction_restores_a_coupled_gyro() {
    use imu_core::calib::single_axis::PeakIntegrator;
    // The child's gyro has a symmetric x/y cross-coupling of 2° and a 0.98 scale — the
    // non-orthogonality the thesis's k·M inverts.
    let beta = 2.0f64.to_radians();
    let c = 0.98;
    let couple = |w: [f64; 3]| {
        [
            c * (beta.cos() * w[0] + beta.sin() * w[1]),
            c * (beta.sin() * w[0] + beta.cos() * w[1]),
            w[2],
        ]
    };
    // Calibration: 0 → 90° → 0 about the joint (x) axis in 3 s, integrated at 100 Hz.
    let mut peaks = PeakIntegrator::new();
    // Peak angle ∫₀^1.5 A·sin(2πt/3) dt = 3A/π = π/2.
    let rate =
        |t: f64| (std::f64::consts::PI.powi(2) / 6.0) * (std::f64::consts::TAU * t / 3.0).sin();
    for k in 0..300 {
        let w = couple([rate(k as f64 * 0.01), 0.0, 0.0]);
        peaks.update(w[0] as f32, w[1] as f32, 0.01);
    }
    let corr = peaks.finish(core::f32::consts::FRAC_PI_2).unwrap();
    assert!((f64::from(corr.beta_rad) - beta).abs() < 1e-3);

    let run = |correct: bool| {
        let chain = hinge_chain(Some([1.0, 0.0, 0.0]), Some(JointMethod::Thesis));
        let cfg = TrackerConfig {
            integration: Integration::Heun,
            ..TrackerConfig::thesis()
        };
        let mut tr = Tracker::new(&chain, &cfg).unwrap();
        if correct {
            tr.set_gyro_correction(1, Some(corr.matrix3())).unwrap();
        }
        let angle = Sine::new(0.0, 1.4, 0.2, 0.0);
        let mut worst = 0.0f64;
        for k in 0..1000u64 {
            let t = k as f64 * 0.01;
            let mut s = ImuSample::empty(k * 10_000);
            s.gyr_rad_s = [0.0; 3];
            tr.update(0, &s).unwrap();
            let w = couple([angle.rate(t), 0.0, 0.0]);
            s.gyr_rad_s = [w[0] as f32, w[1] as f32, w[2] as f32];
            tr.update(1, &s).unwrap();
            worst = worst.max((f64::from(hinge_angle(&tr, 0)) - angle.at(t)).abs());
        }
        worst
    };
    let (raw, corrected) = (run(false), run(true));
    eprintln!("coupled gyro: worst hinge error {raw:.2e} raw, {corrected:.2e} corrected");
    assert!(raw > 1e-2 && corrected < 5e-4, "{raw} {corrected}");
    let chain = hinge_chain(Some([1.0, 0.0, 0.0]), None);
    let mut tr = Tracker::new(&chain, &TrackerConfig::thesis()).unwrap();
    assert!(matches!(
        tr.set_gyro_correction(0, Some([[f32::NAN; 3]; 3])),
        Err(TrackerError::BadCorrection { sensor: 0 })
    ));
}

#[test]
fn two_2_axis_modules_on_one_body_give_its_3d_rotation() {
    // The thesis's experiments 6–7: two modules with x/y gyros only on one wrist, the second
    // turned 90° about the shared y axis, so together they sense all three body axes.
    let m = Motion {
        root: Traj::Spherical {
            roll: Sine::new(0.0, 0.9, 0.2, 0.0),
            pitch: Sine::new(0.0, 0.7, 0.15, 0.0),
            yaw: Sine::new(0.0, 1.2, 0.1, 0.0),
        },
        joints: vec![],
    };
    let m_a = UnitQuaternion::identity();
    let m_b = UnitQuaternion::from_scaled_axis(Vector3::y() * std::f64::consts::FRAC_PI_2);
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("wrist", "s2")).unwrap();
    let q = m_b;
    b.add_segment(
        &SegmentDef::new("wrist_b", "s3").mount([q.w as f32, q.i as f32, q.j as f32, q.k as f32]),
    )
    .unwrap();
    let chain = b.build().unwrap();
    let run = |rigid: bool| {
        let cfg = TrackerConfig {
            integration: Integration::Heun,
            ..TrackerConfig::thesis()
        };
        let mut tr = Tracker::new(&chain, &cfg).unwrap();
        if rigid {
            tr.set_rigid_group(&[0, 1]).unwrap();
        }
        let mut worst = 0.0f64;
        for k in 0..2000u64 {
            // The modules sample 3 ms apart.
            for (i, mount) in [m_a, m_b].iter().enumerate() {
                let t_us = k * 10_000 + 3_000 * i as u64;
                let t = t_us as f64 * 1e-6;
                let w = mount.inverse_transform_vector(&m.body_rates(t)[0]);
                let mut s = ImuSample::empty(t_us);
                s.gyr_rad_s = [w.x as f32, w.y as f32, f32::NAN];
                tr.update(i, &s).unwrap();
                let truth = m.absolute(t)[0] * mount;
                let q = tr.sensor_quat(i).unwrap();
                let q = to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[0], q[1], q[2], q[3],
                )));
                worst = worst.max(q.angle_to(&truth));
            }
        }
        worst
    };
    let (alone, fused) = (run(false), run(true));
    eprintln!("two 2-axis modules: worst orientation error {alone:.2e} alone, {fused:.2e} fused");
    // The member sampled first extrapolates the other's rate by up to one period: an O(Δt²)
    // error (about 4e-3 rad after 20 s of this ~1 rad/s motion at 100 Hz).
    assert!(alone > 0.5 && fused < 1e-2, "{alone} {fused}");
}

#[test]
fn gravity_start_times_out_when_never_at_rest() {
    let chain = hinge_chain(Some([1.0, 0.0, 0.0]), None);
    let cfg = TrackerConfig::default(); // gravity start, 1 s timeout
    let mut tr = Tracker::new(&chain, &cfg).unwrap();
    let mut started_at = None;
    for k in 0..200u64 {
        let mut s = ImuSample::empty(k * 10_000);
        s.gyr_rad_s = [0.0; 3];
        s.acc_m_s2 = [0.0, 3.0, 11.5]; // |f| = 11.9 m/s²: never passes the 5 % gate
        tr.update(0, &s).unwrap();
        tr.update(1, &s).unwrap();
        if started_at.is_none() && tr.sensor_started(0) {
            started_at = Some(k);
        }
        // Before its start a sensor's row is NaN; after it, its estimates.
        let row = tr.sensor_row_at(0, k * 10_000).unwrap();
        assert_eq!(
            row.quat.iter().all(|v| v.is_nan()),
            started_at.is_none(),
            "k = {k}"
        );
        assert_eq!(row.quat_6d.iter().all(|v| v.is_nan()), started_at.is_none());
    }
    assert_eq!(started_at, Some(100), "starts after start_timeout_s = 1 s");
    let f = tr.joint_flags(0).unwrap();
    assert!(f.contains(JointFlags::START_NOT_AT_REST) && !f.contains(JointFlags::NOT_READY));
    assert!(hinge_angle(&tr, 0).abs() < 1e-6);
}

#[test]
fn a_lone_roots_shortcut_keeps_what_the_general_path_keeps() {
    // `Tracker::update` has a shortcut for a started lone root on its filter; an identity gyro
    // correction sends the same samples through the general path instead. The two must agree
    // bit for bit, at every sample and carried forward, also around what leaves the shortcut:
    // the start rest (the settling window), a gap, a lost axis, an infinite reading.
    let bits = |q: Option<[f32; 4]>| q.map(|q| q.map(f32::to_bits));
    for two_axes in [false, true] {
        let chain = ChainSpec::independent(&["imu"]).unwrap();
        let make = |identity_correction: bool| {
            let mut tr = Tracker::new(&chain, &TrackerConfig::default()).unwrap();
            if two_axes {
                tr.set_gyro_axes(0, [true, true, false]).unwrap();
            }
            if identity_correction {
                let i3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
                tr.set_gyro_correction(0, Some(i3)).unwrap();
            }
            tr
        };
        let (mut shortcut, mut general) = (make(false), make(true));
        let mut rng = Rng(11);
        let mut t_us = 1_000u64;
        for k in 0..6_000u64 {
            // A 0.4 s gap (over `max_gap_s`) at k = 3000.
            t_us += if k == 3_000 { 400_000 } else { 1_000 };
            let t = t_us as f64 * 1e-6;
            let moving = k >= 2_500;
            let mut s = ImuSample::empty(t_us);
            let n = |rng: &mut Rng, sd: f64| (sd * rng.normal()) as f32;
            let amp = if moving { 1.0 } else { 0.0 };
            s.gyr_rad_s = [
                (amp * 0.3 * (0.7 * t).sin()) as f32 + 0.004 + n(&mut rng, 0.002),
                (amp * 0.2 * (0.5 * t).cos()) as f32 - 0.003 + n(&mut rng, 0.002),
                (amp * 0.25) as f32 + 0.002 + n(&mut rng, 0.002),
            ];
            let (roll, pitch) = (amp * 0.3 * (0.4 * t).sin(), amp * 0.2 * (0.3 * t).sin());
            s.acc_m_s2 = [
                (-G * pitch.sin()) as f32 + n(&mut rng, 0.03),
                (G * roll.sin() * pitch.cos()) as f32 + n(&mut rng, 0.03),
                (G * roll.cos() * pitch.cos()) as f32 + n(&mut rng, 0.03),
            ];
            if two_axes {
                s.gyr_rad_s[2] = f32::NAN;
            }
            if (4_000..4_100).contains(&k) {
                s.gyr_rad_s[0] = f32::NAN;
            }
            if k == 4_500 {
                s.gyr_rad_s[1] = f32::INFINITY;
            }
            // The start rest as the pipeline flags it (after its 1.5 s of stillness).
            if (1_500..2_500).contains(&k) {
                s.flags = SampleFlags(SampleFlags::AT_REST);
            }
            let (a, b) = (shortcut.update(0, &s), general.update(0, &s));
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "flags, sample {k}");
            assert_eq!(
                bits(shortcut.sensor_quat(0)),
                bits(general.sensor_quat(0)),
                "orientation, sample {k} (two axes: {two_axes})"
            );
            assert_eq!(
                format!("{:?}", shortcut.sensor_row_at(0, t_us + 1_200)),
                format!("{:?}", general.sensor_row_at(0, t_us + 1_200)),
                "row carried 1.2 ms forward, sample {k}"
            );
        }
        assert_eq!(
            format!("{:?}", shortcut.filter_output(0)),
            format!("{:?}", general.filter_output(0))
        );
    }
}
