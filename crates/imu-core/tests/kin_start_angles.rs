//! Declared start angles (`Tracker::set_start_angles`): a chain that does not start in its
//! zero pose reads its angles from the declared origin, and nothing else changes.

mod kin_common;

use imu_core::ImuSample;
use imu_core::SampleFlags;
use imu_core::chain::{ChainBuilder, ChainSpec, JointDef, JointKind, SegmentDef};
use imu_core::tracker::{JointAngles, Tracker, TrackerConfig, TrackerError};
use kin_common::{Motion, Sine, Traj, to_f64, zyx};
use nalgebra::{UnitQuaternion, Vector3};

const G: f64 = 9.806_65;

fn chain(kind: JointKind) -> ChainSpec {
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("upper", "s0").length_m(0.3))
        .unwrap();
    b.add_segment(&SegmentDef::new("lower", "s1").length_m(0.3))
        .unwrap();
    b.add_joint(&JointDef::new("elbow", "upper", "lower", kind))
        .unwrap();
    b.build().unwrap()
}

/// The root sways, the joint moves (after a 2.5 s rest, flagged at rest from 1 s on, so the
/// tracker's restart in the start rest runs too).
fn motion(joint: Traj) -> Motion {
    Motion {
        root: Traj::Spherical {
            roll: Sine::new(0.0, 0.2, 0.15, 0.0),
            pitch: Sine::new(0.0, 0.15, 0.1, 0.0),
            yaw: Sine::new(0.0, 0.4, 0.08, 0.0),
        },
        joints: vec![joint],
    }
}

/// Feeds 8 s of `m` at 200 Hz (exact rates and gravity, still for the first 2.5 s) and
/// returns each step's joint angles, child orientation and parent orientation.
fn run(
    tr: &mut Tracker,
    m: &Motion,
    mut at_step: impl FnMut(&mut Tracker, u64),
) -> Vec<(JointAngles, [f32; 4])> {
    let mut out = Vec::new();
    for k in 0..1600u64 {
        let t_us = 1_000 + k * 5_000;
        let t = (t_us as f64 * 1e-6 - 2.5).max(0.0);
        let abs = m.absolute(t);
        let rates = if t > 0.0 {
            m.body_rates(t)
        } else {
            vec![Vector3::zeros(); 2]
        };
        for i in 0..2 {
            let f = abs[i].inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
            let mut s = ImuSample::empty(t_us);
            s.gyr_rad_s = [rates[i].x as f32, rates[i].y as f32, rates[i].z as f32];
            s.acc_m_s2 = [f.x as f32, f.y as f32, f.z as f32];
            if (1_000_000..2_500_000).contains(&t_us) {
                s.flags = SampleFlags(SampleFlags::AT_REST);
            }
            tr.update(i, &s).unwrap();
        }
        at_step(tr, t_us);
        out.push((tr.joint_angles(0).unwrap(), tr.sensor_quat(1).unwrap()));
    }
    out
}

/// Two trackers of `spec`, the second with `start` declared for joint 0.
fn plain_and_declared(spec: &ChainSpec, start: JointAngles) -> (Tracker, Tracker) {
    let plain = Tracker::new(spec, &TrackerConfig::default()).unwrap();
    let mut declared = plain.clone();
    declared.set_start_angles(0, start).unwrap();
    (plain, declared)
}

fn hinge(a: JointAngles) -> f64 {
    match a {
        JointAngles::Hinge { angle_rad } => f64::from(angle_rad),
        other => panic!("not a hinge: {other:?}"),
    }
}

fn quat(q: [f32; 4]) -> UnitQuaternion<f64> {
    to_f64(&UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[0], q[1], q[2], q[3],
    )))
}

#[test]
fn a_declared_hinge_start_angle_moves_only_the_origin() {
    let spec = chain(JointKind::Hinge {
        axis: Some([0.0, 1.0, 0.0]),
    });
    let m = motion(Traj::Hinge {
        axis: Vector3::y(),
        angle: Sine::new(0.0, 0.7, 0.3, 0.0),
    });
    let start = 35.0f64.to_radians();
    let (mut plain, mut declared) = plain_and_declared(
        &spec,
        JointAngles::Hinge {
            angle_rad: start as f32,
        },
    );
    // Before it starts the joint holds its start value, the declared one.
    assert!((hinge(declared.joint_angles(0).unwrap()) - start).abs() < 1e-6);
    let a = run(&mut plain, &m, |_, _| {});
    let b = run(&mut declared, &m, |_, _| {});
    let mut worst = 0.0f64;
    let mut worst_quat = 0.0f64;
    for ((ja, qa), (jb, qb)) in a.iter().zip(&b) {
        worst = worst.max((hinge(*jb) - hinge(*ja) - start).abs());
        worst_quat = worst_quat.max(quat(*qa).angle_to(&quat(*qb)));
    }
    assert!(
        worst < 2e-5,
        "angles differ from the origin shift by {worst} rad"
    );
    assert!(worst_quat < 1e-5, "orientations differ by {worst_quat} rad");
    // The plain run does track the motion from 0, so the shift is the whole difference.
    let last = hinge(a.last().unwrap().0);
    let truth = Sine::new(0.0, 0.7, 0.3, 0.0).at(7.996 - 2.5);
    assert!((last - truth).abs() < 0.02, "{last} vs {truth}");
}

#[test]
fn a_declared_spherical_start_rotation_precedes_the_rotation_since() {
    let spec = chain(JointKind::Spherical);
    let m = motion(Traj::Spherical {
        roll: Sine::new(0.0, 0.3, 0.2, 0.0),
        pitch: Sine::new(0.0, 0.4, 0.15, 0.0),
        yaw: Sine::new(0.0, 0.5, 0.1, 0.0),
    });
    let (r0, p0, y0) = (10f64.to_radians(), -20f64.to_radians(), 30f64.to_radians());
    let (mut plain, mut declared) = plain_and_declared(
        &spec,
        JointAngles::Spherical {
            roll_rad: r0 as f32,
            pitch_rad: p0 as f32,
            yaw_rad: y0 as f32,
        },
    );
    let rot = |a: JointAngles| match a {
        JointAngles::Spherical {
            roll_rad,
            pitch_rad,
            yaw_rad,
        } => zyx(
            f64::from(roll_rad),
            f64::from(pitch_rad),
            f64::from(yaw_rad),
        ),
        other => panic!("not spherical: {other:?}"),
    };
    let start = zyx(r0, p0, y0);
    assert!(rot(declared.joint_angles(0).unwrap()).angle_to(&start) < 1e-6);
    let a = run(&mut plain, &m, |_, _| {});
    let b = run(&mut declared, &m, |_, _| {});
    let mut worst = 0.0f64;
    let mut worst_quat = 0.0f64;
    for ((ja, qa), (jb, qb)) in a.iter().zip(&b) {
        worst = worst.max((start * rot(*ja)).angle_to(&rot(*jb)));
        worst_quat = worst_quat.max(quat(*qa).angle_to(&quat(*qb)));
    }
    assert!(worst < 1e-4, "R_start·R_since differs by {worst} rad");
    assert!(worst_quat < 1e-5, "orientations differ by {worst_quat} rad");
}

#[test]
fn a_hinge_axis_set_later_reads_from_the_declared_origin() {
    // The axis is unknown at the start (estimated later, as record and the GUI do online).
    let spec = chain(JointKind::Hinge { axis: None });
    let m = motion(Traj::Hinge {
        axis: Vector3::y(),
        angle: Sine::new(0.0, 0.7, 0.3, 0.0),
    });
    let start = -50.0f64.to_radians();
    let set_axis = |tr: &mut Tracker, t_us: u64| {
        if t_us == 4_001_000 {
            tr.set_hinge_axis(0, [0.0, 1.0, 0.0]).unwrap();
        }
    };
    let (mut plain, mut declared) = plain_and_declared(
        &spec,
        JointAngles::Hinge {
            angle_rad: start as f32,
        },
    );
    let a = run(&mut plain, &m, set_axis);
    let b = run(&mut declared, &m, set_axis);
    let known: Vec<_> = a
        .iter()
        .zip(&b)
        .filter(|((ja, _), _)| hinge(*ja).is_finite())
        .collect();
    assert!(known.len() > 700, "{} steps with the axis", known.len());
    for ((ja, _), (jb, _)) in known {
        let d = hinge(*jb) - hinge(*ja) - start;
        assert!(d.abs() < 2e-5, "{d}");
    }
}

#[test]
fn start_angles_are_refused_when_they_do_not_fit_or_come_late() {
    let spec = chain(JointKind::Hinge {
        axis: Some([0.0, 1.0, 0.0]),
    });
    let mut tr = Tracker::new(&spec, &TrackerConfig::default()).unwrap();
    let wrong_kind = JointAngles::Spherical {
        roll_rad: 0.1,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
    };
    assert_eq!(
        tr.set_start_angles(0, wrong_kind),
        Err(TrackerError::AnglesDoNotFit { joint: 0 })
    );
    assert_eq!(
        tr.set_start_angles(
            0,
            JointAngles::Hinge {
                angle_rad: f32::NAN
            }
        ),
        Err(TrackerError::AnglesDoNotFit { joint: 0 })
    );
    assert!(matches!(
        tr.set_start_angles(3, JointAngles::Hinge { angle_rad: 0.1 }),
        Err(TrackerError::UnknownJoint { index: 3, .. })
    ));
    let m = motion(Traj::Hinge {
        axis: Vector3::y(),
        angle: Sine::new(0.0, 0.7, 0.3, 0.0),
    });
    let mut late = None;
    run(&mut tr, &m, |tr, t_us| {
        if t_us == 3_001_000 {
            late = Some(tr.set_start_angles(0, JointAngles::Hinge { angle_rad: 0.1 }));
        }
    });
    let e = late.unwrap().unwrap_err();
    assert_eq!(e, TrackerError::JointStarted { joint: 0 });
    assert!(e.to_string().contains("already started"), "{e}");
}
