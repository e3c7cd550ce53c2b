//! Plausibility on real recordings (not distributed with the crate): the knee hinge axis of
//! the Movella DOT logs in `../shared/data`, estimated from arbitrary human motion. Skipped
//! (with a message) when the data directory is absent.

mod kin_common;

use imu_core::calib::hinge::{HingeParams, HingeVerdict, estimate_hinge_axes};
use kin_common::movella::{KNEE_LOGS, gyro_pairs, knee_rows, logs};

#[test]
fn movella_knee_axis_is_found_with_a_reliable_verdict() {
    for (file, path) in logs(&KNEE_LOGS) {
        let pairs = gyro_pairs(&knee_rows(&path));
        let fit = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
        eprintln!(
            "{file}: {} pairs, femur axis {:?}, tibia axis {:?}, rms {:.3} rad/s of {:.3}, \
             excitation {:.2e}, σ {:.2}°/{:.2}°, sign corr {:.2}, {:?}",
            pairs.len(),
            fit.axis_parent,
            fit.axis_child,
            fit.rms_residual_rad_s,
            fit.rms_rate_rad_s,
            fit.excitation_ratio,
            fit.axis_sigma_rad[0].to_degrees(),
            fit.axis_sigma_rad[1].to_degrees(),
            fit.sign_correlation,
            fit.verdict
        );
        // A human knee is nearly a hinge: the fit must explain most of the motion, and the
        // motion (walking, squats) excites every axis direction.
        assert_eq!(fit.verdict, HingeVerdict::Reliable, "{file}: {fit:?}");
    }
}

#[test]
fn movella_knee_calibrated_axes_make_the_planar_method_independent_of_the_start() {
    use imu_core::ImuSample;
    use imu_core::chain::{ChainBuilder, JointDef, JointKind, SegmentDef};
    use imu_core::differential::Integration;
    use imu_core::tracker::{JointAngles, Tracker, TrackerConfig};
    let Some((_, path)) = logs(&KNEE_LOGS[..1]).pop() else {
        return;
    };
    let rows = knee_rows(&path);
    let fit = estimate_hinge_axes(&gyro_pairs(&rows), &HingeParams::default()).unwrap();
    // movella_knee.toml: thigh (femur) → shank (tibia), axis unknown, identity mounts.
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("thigh", "femur")).unwrap();
    b.add_segment(&SegmentDef::new("shank", "tibia")).unwrap();
    // The differential method in both runs (the default `best` fuses it with the constrained
    // estimate for 3-axis gyros, which is checked in kin_fused_real.rs).
    b.add_joint(
        &JointDef::new("knee", "thigh", "shank", JointKind::Hinge { axis: None })
            .method(imu_core::chain::JointMethod::Thesis),
    )
    .unwrap();
    let chain = b.build().unwrap();
    // The thesis preset (identity start, rectangular rule) and the best preset (gravity start
    // with an assumed relative yaw, Heun): with both calibrated axes the hinge rate
    // j_c·ω_c − j_p·ω_p no longer depends on the start relation.
    let run = |cfg: TrackerConfig| {
        let mut tr = Tracker::new(&chain, &cfg).unwrap();
        tr.set_hinge_axes(0, fit.axis_child, Some(fit.axis_parent))
            .unwrap();
        let mut out = Vec::new();
        for (_, pair) in &rows {
            for (i, s) in pair.iter().enumerate() {
                // Gyro and accelerometer only: the magnetometer plays no part here.
                let s = ImuSample {
                    mag: [f32::NAN; 3],
                    ..*s
                };
                tr.update(i, &s).unwrap();
            }
            if let Some(JointAngles::Hinge { angle_rad }) = tr.joint_angles(0) {
                out.push(angle_rad);
            }
        }
        out
    };
    let thesis = run(TrackerConfig::thesis());
    let best = run(TrackerConfig {
        integration: Integration::Thesis,
        ..TrackerConfig::default()
    });
    assert_eq!(thesis.len(), best.len());
    let worst = thesis
        .iter()
        .zip(&best)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    let (lo, hi) = thesis
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &a| {
            (l.min(a), h.max(a))
        });
    eprintln!(
        "knee angle (differential, calibrated axes): {:.1}° .. {:.1}°; identity vs gravity start differ by ≤ {:.3}°",
        lo.to_degrees(),
        hi.to_degrees(),
        worst.to_degrees()
    );
    assert!(worst.to_degrees() < 1.0, "{}°", worst.to_degrees());
}

/// The inclination term of the hinge fit (`HingeParams::gravity_weight`) fixes the direction
/// the gyro-only cost leaves nearly free on a soft hinge. Independent reference: the femur-side
/// axis that VQF's magnetometer-referenced (9D) orientations of the two sensors imply,
/// `R_femurᵀ·R_tibia·j_tibia` averaged over knee1 — [0.110, 0.986, −0.122], printed by
/// `scripts/knee_axis_check.py` (python `vqf` 2.x; its 6D orientations give the same axis to
/// 1.3°). (Our own 9D filter rejects this log's normalised magnetometer as disturbed, so its
/// headings cannot serve.)
#[test]
fn movella_knee1_parent_axis_agrees_with_the_magnetometer_referenced_orientations() {
    use nalgebra::Vector3;
    let Some((_, path)) = logs(&KNEE_LOGS[..1]).pop() else {
        return;
    };
    let pairs = gyro_pairs(&knee_rows(&path));
    let with_gravity = estimate_hinge_axes(&pairs, &HingeParams::default()).unwrap();
    let rates_only = estimate_hinge_axes(
        &pairs,
        &HingeParams {
            gravity_weight: 0.0,
            ..HingeParams::default()
        },
    )
    .unwrap();
    let reference = Vector3::new(0.110f32, 0.986, -0.122).normalize();
    let off_deg = |fit: &imu_core::calib::hinge::HingeAxisFit| {
        let jp = Vector3::from(fit.axis_parent);
        libm::acosf(jp.dot(&reference).abs().min(1.0)).to_degrees()
    };
    let (g, r) = (off_deg(&with_gravity), off_deg(&rates_only));
    eprintln!(
        "knee1 femur-side axis vs VQF-9D's implied one: with the inclination term {:?} {g:.1}°, \
         rates only {:?} {r:.1}°",
        with_gravity.axis_parent, rates_only.axis_parent
    );
    assert!(g < 3.0 && r > 10.0, "with gravity {g}°, rates only {r}°");
    assert_eq!(with_gravity.verdict, HingeVerdict::Reliable);
}
