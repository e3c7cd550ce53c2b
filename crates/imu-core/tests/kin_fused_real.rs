//! Plausibility of the fused hinge method (what `best` runs for 3-axis hinges) on the real
//! Movella DOT knee logs in `../shared/data` (no ground truth): the knee axis is estimated with
//! `calib::hinge`, then the default tracker's knee angle is compared with the constrained
//! estimate (drift-free, noisier) and the differential method (precise, drifts). Skipped with a
//! message when the data directory is absent.

mod kin_common;

use imu_core::ImuSample;
use imu_core::calib::hinge::{HingeParams, estimate_hinge_axes};
use imu_core::chain::{ChainBuilder, JointDef, JointKind, JointMethod, SegmentDef};
use imu_core::tracker::{ActiveMethod, JointAngles, Tracker, TrackerConfig};
use kin_common::movella::{KNEE_LOGS, gyro_pairs, knee_rows, logs};

fn knee_angles(
    rows: &[(u64, [ImuSample; 2])],
    method: Option<JointMethod>,
) -> (Vec<f32>, ActiveMethod) {
    knee_angles_tau(rows, method, TrackerConfig::default().fusion_tau_s)
}
fn knee_angles_tau(
    rows: &[(u64, [ImuSample; 2])],
    method: Option<JointMethod>,
    tau: f32,
) -> (Vec<f32>, ActiveMethod) {
    let fit = estimate_hinge_axes(&gyro_pairs(rows), &HingeParams::default()).unwrap();
    // movella_knee.toml: thigh (femur) → shank (tibia), hinge with the axis estimated above.
    let mut b = ChainBuilder::new();
    b.add_segment(&SegmentDef::new("thigh", "femur")).unwrap();
    b.add_segment(&SegmentDef::new("shank", "tibia")).unwrap();
    let mut j = JointDef::new(
        "knee",
        "thigh",
        "shank",
        JointKind::Hinge {
            axis: Some(fit.axis_child),
        },
    );
    if let Some(m) = method {
        j = j.method(m);
    }
    b.add_joint(&j).unwrap();
    let mut tr = Tracker::new(
        &b.build().unwrap(),
        &TrackerConfig {
            fusion_tau_s: tau,
            ..TrackerConfig::default()
        },
    )
    .unwrap();
    tr.set_hinge_axes(0, fit.axis_child, Some(fit.axis_parent))
        .unwrap();
    let mut out = Vec::with_capacity(rows.len());
    for (_, s) in rows {
        tr.update(0, &s[0]).unwrap();
        tr.update(1, &s[1]).unwrap();
        if let Some(JointAngles::Hinge { angle_rad }) = tr.joint_angles(0) {
            out.push(angle_rad);
        }
    }
    (out, tr.joint_method(0).unwrap())
}

fn range_deg(a: &[f32]) -> (f32, f32) {
    a.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| {
            (l.min(x.to_degrees()), h.max(x.to_degrees()))
        })
}

fn rms_diff_deg(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len()).max(1);
    let s: f32 = a
        .iter()
        .zip(b)
        .map(|(x, y)| {
            let d = (x - y).to_degrees();
            d * d
        })
        .sum();
    (s / n as f32).sqrt()
}

#[test]
fn movella_knee_fused_angle_is_plausible_and_follows_the_drift_free_estimate() {
    for (file, path) in logs(&KNEE_LOGS) {
        let rows = knee_rows(&path);
        let (best, method) = knee_angles(&rows, None);
        let (constrained, _) = knee_angles(&rows, Some(JointMethod::Constrained));
        let (thesis, _) = knee_angles(&rows, Some(JointMethod::Thesis));
        assert_eq!(method, ActiveMethod::Fused);
        let (lo, hi) = range_deg(&best);
        let (clo, chi) = range_deg(&constrained);
        let (tlo, thi) = range_deg(&thesis);
        let fused_vs_c = rms_diff_deg(&best, &constrained);
        let thesis_vs_c = rms_diff_deg(&thesis, &constrained);
        // The last 10 s: where drift has accumulated.
        let tail = best.len().saturating_sub(600);
        let fused_vs_c_tail = rms_diff_deg(&best[tail..], &constrained[tail..]);
        let thesis_vs_c_tail = rms_diff_deg(&thesis[tail..], &constrained[tail..]);
        println!(
            "{file}: {} rows; knee angle best (fused) {lo:.1}°..{hi:.1}°, constrained \
             {clo:.1}°..{chi:.1}°, differential {tlo:.1}°..{thi:.1}°; RMS vs constrained: fused \
             {fused_vs_c:.2}° (last 10 s {fused_vs_c_tail:.2}°), differential {thesis_vs_c:.2}° \
             (last 10 s {thesis_vs_c_tail:.2}°)",
            rows.len()
        );
        // A knee flexes through well under 180°: the fused angle stays in a physiological span.
        assert!(hi - lo < 160.0, "{file}: fused span {lo}°..{hi}°");
        // With the hinge fit's inclination term the two estimates agree within 9° RMS (the
        // gyro-only axes gave 12.4° on knee1 and 9.2° on knee2).
        assert!(
            fused_vs_c < 9.0,
            "{file}: fused {fused_vs_c}° from the constrained angle"
        );
        // It follows the drift-free estimate much more closely than the differential method,
        // over the run and at its end (where drift has accumulated). (Without ground truth the
        // constrained estimate is a reference, not the truth: the rest of the difference is
        // what the human knee's departures from a rigid hinge do to either method.)
        assert!(
            fused_vs_c < 0.5 * thesis_vs_c,
            "{file}: fused {fused_vs_c}° vs differential {thesis_vs_c}° from the constrained angle"
        );
        assert!(
            fused_vs_c_tail < 0.5 * thesis_vs_c_tail,
            "{file}: fused {fused_vs_c_tail}° vs differential {thesis_vs_c_tail}° in the last 10 s"
        );
    }
}

/// The fusion time constant on the real knee (the τ figures in the tracker's module docs):
/// RMS distance of the fused angle from the constrained one for τ = 2 … 40 s. A measurement,
/// not a check: `cargo test -p imu-core --test kin_fused_real -- --ignored --nocapture`.
#[test]
#[ignore = "measurement: prints the τ sweep of the tracker docs"]
fn movella_knee_fusion_tau_sweep() {
    for (file, path) in logs(&KNEE_LOGS) {
        let rows = knee_rows(&path);
        let (constrained, _) = knee_angles(&rows, Some(JointMethod::Constrained));
        let line: Vec<String> = [2.0, 5.0, 10.0, 20.0, 40.0]
            .iter()
            .map(|&tau| {
                let (fused, _) = knee_angles_tau(&rows, None, tau);
                format!("τ {tau} s: {:.1}°", rms_diff_deg(&fused, &constrained))
            })
            .collect();
        println!("{file}: fused vs constrained RMS, {}", line.join(", "));
    }
}
