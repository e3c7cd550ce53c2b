//! Behaviour of the per-sensor orientation filter on synthetic motion with known truth.

#![allow(clippy::needless_range_loop)] // index loops over x/y/z read clearer in these checks

mod ori_common;

use imu_core::SampleFlags;
use imu_core::orientation::{MagReference, OriFilter, OriOutput, OriParams};
use ori_common::*;

fn run(params: OriParams, steps: &[Step]) -> Vec<OriOutput> {
    let mut f = OriFilter::new(params);
    steps.iter().map(|s| f.update(&s.sample)).collect()
}

fn incl_errors(steps: &[Step], outs: &[OriOutput]) -> Vec<f64> {
    steps
        .iter()
        .zip(outs)
        .map(|(s, o)| errors_deg(&o.quat_6d, &s.truth).2)
        .collect()
}

fn total_errors_9d(steps: &[Step], outs: &[OriOutput]) -> Vec<f64> {
    steps
        .iter()
        .zip(outs)
        .map(|(s, o)| errors_deg(&o.quat, &s.truth).0)
        .collect()
}

fn t_of(s: &Step) -> f64 {
    s.sample.t_us as f64 * 1e-6
}

#[test]
fn converges_from_a_wrong_start() {
    // Truth starts tilted by 70° and turned by 135° in heading; the filter starts at identity.
    let q0 = qmul(
        &axis_angle(&[0.0, 0.0, 1.0], 135f64.to_radians()),
        &axis_angle(&[1.0, 0.0, 0.0], 70f64.to_radians()),
    );
    let sim = Sim {
        q0,
        ..Sim::default()
    };
    let steps = simulate(&sim, 40.0, rich_motion(0.6), none, none);
    let outs = run(OriParams::default(), &steps);
    let tot = total_errors_9d(&steps, &outs);
    let incl = incl_errors(&steps, &outs);
    // Inclination is right from the first samples on, heading within seconds.
    assert!(
        max_over(&steps, &incl, 0.5, 40.0) < 1.5,
        "incl {}",
        max_over(&steps, &incl, 0.5, 40.0)
    );
    let late = max_over(&steps, &tot, 5.0, 40.0);
    assert!(late < 2.0, "9D total error after 5 s: {late}");
    // The filter's initial state (identity) really is far from the truth.
    assert!(errors_deg(&[1.0, 0.0, 0.0, 0.0], &steps[0].truth).0 > 60.0);
}

#[test]
fn estimates_a_constant_bias_at_rest() {
    let bias = [0.012, -0.02, 0.016]; // rad/s (0.7, -1.1, 0.9 °/s)
    let sim = Sim {
        gyr_bias: bias,
        with_mag: false,
        ..Sim::default()
    };
    let steps = simulate(&sim, 20.0, none, none, none);
    let outs = run(OriParams::default(), &steps);
    let last = outs.last().unwrap();
    assert!(last.at_rest && last.flags.contains(SampleFlags::AT_REST));
    for k in 0..3 {
        let err = (last.bias_rad_s[k] as f64 - bias[k]).abs().to_degrees();
        assert!(err < 0.02, "axis {k}: bias error {err} °/s");
    }
    // Heading does not drift at rest once the bias is known.
    let h: Vec<f64> = steps
        .iter()
        .zip(&outs)
        .map(|(s, o)| errors_deg(&o.quat_6d, &s.truth).1)
        .collect();
    let drift = (h[h.len() - 1] - h[h.len() - 1 - 500]).abs();
    assert!(
        drift < 0.05,
        "heading drift over the last 5 s at rest: {drift}°"
    );
}

/// Five minutes of rich motion, never at rest, with a constant gyro bias (rad/s), no
/// magnetometer.
fn biased_motion() -> ([f64; 3], Vec<Step>) {
    let bias = [0.012, -0.02, 0.016];
    let sim = Sim {
        gyr_bias: bias,
        with_mag: false,
        seed: 7,
        ..Sim::default()
    };
    (bias, simulate(&sim, 300.0, rich_motion(0.4), none, none))
}

#[test]
fn estimates_a_constant_bias_in_motion() {
    let (bias, steps) = biased_motion();
    let outs = run(OriParams::default(), &steps);
    // Never at rest in this run: the estimate comes from the inclination corrections alone.
    assert!(outs.iter().skip(200).all(|o| !o.at_rest));
    let last = outs.last().unwrap();
    for k in 0..3 {
        let err = (last.bias_rad_s[k] as f64 - bias[k]).abs().to_degrees();
        assert!(
            err < 0.1,
            "axis {k}: bias error {err} °/s (bias {:?})",
            last.bias_rad_s
        );
    }
    let incl = incl_errors(&steps, &outs);
    let worst = max_over(&steps, &incl, 60.0, 300.0);
    assert!(worst < 1.5, "inclination error {worst}°");
}

#[test]
fn motion_bias_estimation_resumes_after_a_long_gyro_dropout() {
    // While a gyro axis is missing for longer than max_dt_s the filter stops keeping its
    // motion-bias statistics; when the axis comes back they restart. A 5 s dropout of z at
    // 60 s must leave the in-motion bias estimate at the end as good as without it.
    let (bias, steps) = biased_motion();
    let (_, mut holed) = biased_motion();
    for st in holed.iter_mut() {
        let t = st.sample.t_us as f64 * 1e-6;
        if (60.0..65.0).contains(&t) {
            st.sample.gyr_rad_s[2] = f32::NAN;
        }
    }
    let plain = run(OriParams::default(), &steps);
    let outs = run(OriParams::default(), &holed);
    let (a, b) = (plain.last().unwrap(), outs.last().unwrap());
    for k in 0..3 {
        let err = (b.bias_rad_s[k] as f64 - bias[k]).abs().to_degrees();
        assert!(
            err < 0.1,
            "axis {k}: bias error {err} °/s after the dropout"
        );
        let d = (b.bias_rad_s[k] - a.bias_rad_s[k]).abs().to_degrees();
        assert!(d < 0.05, "axis {k}: {d} °/s from the run without dropout");
    }
    // Bias updates resume once the statistics have refilled (tau_acc_s = 3 s).
    let resumed = outs
        .iter()
        .zip(&holed)
        .any(|(o, st)| st.sample.t_us > 70_000_000 && o.flags.contains(SampleFlags::BIAS_UPDATED));
    assert!(resumed, "no bias update after the dropout");
}

#[test]
fn rejects_a_transient_external_acceleration() {
    // Slow motion with a 1 s horizontal shove at t = 20 s: the sensor is moved by 0.5 m and
    // stops again; the acceleration peaks at 3.1 m/s² (an 18° false tilt if taken as gravity).
    let push = |t: f64| {
        if (20.0..21.0).contains(&t) {
            let a =
                2.0 * std::f64::consts::PI * 0.5 * (2.0 * std::f64::consts::PI * (t - 20.0)).sin();
            [0.8 * a, 0.6 * a, 0.0]
        } else {
            [0.0; 3]
        }
    };
    let sim = Sim {
        with_mag: false,
        seed: 3,
        ..Sim::default()
    };
    let steps = simulate(&sim, 30.0, rich_motion(0.3), push, none);
    let outs = run(OriParams::default(), &steps);
    let incl = incl_errors(&steps, &outs);
    let during = max_over(&steps, &incl, 19.0, 30.0);
    assert!(during < 1.5, "inclination error with the push: {during}°");
    assert!(
        steps
            .iter()
            .zip(&outs)
            .any(|(s, o)| (20.0..21.0).contains(&t_of(s)) && o.acc_disturbed),
        "the push is flagged"
    );
    // The same push with a short accelerometer time constant (a filter that trusts the
    // accelerometer quickly, like a complementary filter with a high gain) tilts far more.
    let quick = OriParams {
        tau_acc_s: 0.2,
        ..OriParams::default()
    };
    let naive = incl_errors(&steps, &run(quick, &steps));
    assert!(max_over(&steps, &naive, 19.0, 30.0) > 4.0 * during.max(0.5));
}

#[test]
fn rejects_a_magnetic_disturbance() {
    // From 30 s to 45 s a magnet adds a field of 60 % of the Earth's, fixed in the world.
    let dist = |t: f64| {
        if (30.0..45.0).contains(&t) {
            [25.0, -10.0, 8.0]
        } else {
            [0.0; 3]
        }
    };
    let sim = Sim {
        seed: 5,
        ..Sim::default()
    };
    let steps = simulate(&sim, 70.0, rich_motion(0.5), none, dist);
    let outs = run(OriParams::default(), &steps);
    let tot = total_errors_9d(&steps, &outs);
    let worst = max_over(&steps, &tot, 10.0, 70.0);
    assert!(worst < 2.5, "9D error with the disturbance: {worst}°");
    let flagged = steps
        .iter()
        .zip(&outs)
        .filter(|(s, o)| {
            (31.0..45.0).contains(&t_of(s))
                && o.mag_disturbed
                && o.flags.contains(SampleFlags::MAG_DISTURBED)
        })
        .count();
    assert!(
        flagged as f64 > 0.9 * 14.0 * 100.0,
        "disturbance flagged on {flagged} samples"
    );
    // Without rejection the same data pulls the heading far off.
    let params = OriParams {
        mag_dist_rejection: false,
        ..OriParams::default()
    };
    let naive = total_errors_9d(&steps, &run(params, &steps));
    assert!(max_over(&steps, &naive, 10.0, 70.0) > 3.0 * worst.max(1.0));
}

/// A magnetometer whose correction changes mid-stream (a live calibration): restarting the
/// magnetic reference from what recent corrected readings said of the field gives the heading
/// at once and counts the field as undisturbed; without it the heading is averaged afresh from
/// the next readings, while the field's reference is learnt again (disturbed meanwhile).
#[test]
fn a_restarted_magnetic_reference_takes_the_recent_fields_heading_at_once() {
    let sim = Sim {
        seed: 9,
        ..Sim::default()
    };
    let steps = simulate(&sim, 40.0, rich_motion(0.5), none, none);
    let mut f = OriFilter::new(OriParams::default());
    let mut outs: Vec<OriOutput> = steps[..2000].iter().map(|s| f.update(&s.sample)).collect();
    let converged = outs.last().unwrap().heading_offset_rad;
    let tot = total_errors_9d(&steps[..2000], &outs);
    assert!(max_over(&steps, &tot, 15.0, 20.0) < 2.0);
    // The fields of the last second in the 6D world frame, as a live calibration sees them.
    let fields: Vec<[f32; 3]> = steps[1900..2000]
        .iter()
        .zip(&outs[1900..2000])
        .map(|(s, o)| {
            let q: [f64; 4] = core::array::from_fn(|i| f64::from(o.quat_6d[i]));
            let m: [f64; 3] = core::array::from_fn(|i| f64::from(s.sample.mag[i]));
            let w = rotate(&q, &m);
            core::array::from_fn(|i| w[i] as f32)
        })
        .collect();
    let reference = MagReference::from_world_fields(fields).expect("a field");
    let d = (reference.heading_offset_rad - converged).abs();
    assert!(
        d < 0.02,
        "the fields' heading {} vs the filter's {converged}",
        reference.heading_offset_rad
    );

    let mut restarted = f;
    restarted.restart_mag_reference(Some(&reference));
    let mut afresh = f;
    afresh.restart_mag_reference(None);
    let next = &steps[2000].sample;
    let (a, b) = (restarted.update(next), afresh.update(next));
    assert!(a.mag_seen && !a.mag_disturbed, "{a:?}");
    assert!((a.heading_offset_rad - reference.heading_offset_rad).abs() < 1e-3);
    assert!(
        b.mag_disturbed,
        "afresh, the field is new to the filter: {b:?}"
    );
    // Both end where the filter was: the restart changes how, not where, it converges.
    for s in &steps[2001..] {
        outs.push(restarted.update(&s.sample));
    }
    let tot = total_errors_9d(&steps, &outs);
    assert!(max_over(&steps, &tot, 20.0, 40.0) < 2.0);

    // The circular mean: headings either side of ±180° average to 180°, not 0.
    let r = MagReference::from_world_fields([[0.01, -0.2, -0.4], [-0.01, -0.2, -0.4]]).unwrap();
    assert!(
        (r.heading_offset_rad.abs() - core::f32::consts::PI).abs() < 1e-5,
        "{r:?}"
    );
    assert!((r.dip_rad - (0.4f32).atan2((0.2f32 * 0.2 + 0.0001).sqrt())).abs() < 1e-5);
    assert!(MagReference::from_world_fields([]).is_none());
    assert!(MagReference::from_world_fields([[0.0, 0.0, -0.4]]).is_none());
}

#[test]
fn invalid_values_are_skipped_and_flagged() {
    let sim = Sim {
        seed: 11,
        ..Sim::default()
    };
    let mut steps = simulate(&sim, 30.0, rich_motion(0.5), none, none);
    let clean = run(OriParams::default(), &steps);
    for (k, s) in steps.iter_mut().enumerate() {
        match k % 97 {
            5 => s.sample.gyr_rad_s[1] = f32::NAN,
            17 => s.sample.acc_m_s2 = [f32::INFINITY, 0.0, 1.0],
            29 => s.sample.mag[2] = f32::NEG_INFINITY,
            41 => s.sample.gyr_rad_s = [f32::NAN; 3],
            53 => s.sample.acc_m_s2[0] = f32::NAN,
            _ => {}
        }
    }
    let outs = run(OriParams::default(), &steps);
    for (k, o) in outs.iter().enumerate() {
        assert!(
            o.quat
                .iter()
                .chain(&o.quat_6d)
                .chain(&o.bias_rad_s)
                .all(|x| x.is_finite()),
            "sample {k}"
        );
        if [5, 17, 29, 41, 53].contains(&(k % 97)) {
            assert!(
                o.flags.contains(SampleFlags::INVALID_VALUE),
                "sample {k} not flagged"
            );
        }
    }
    let a = total_errors_9d(&steps, &outs);
    let b = total_errors_9d(&steps, &clean);
    let (wa, wb) = (
        max_over(&steps, &a, 5.0, 30.0),
        max_over(&steps, &b, 5.0, 30.0),
    );
    assert!(wa < wb + 0.5, "corrupted {wa}° vs clean {wb}°");
    // Saturation flagged by the front end: the sample is not used for bias or rest.
    let mut s = steps[100].sample;
    s.flags.insert(SampleFlags::ACC_SATURATED);
    let mut f = OriFilter::new(OriParams::default());
    let o = f.update(&s);
    assert!(o.flags.contains(SampleFlags::ACC_SATURATED));
}

#[test]
fn recovers_from_gyro_saturation() {
    // A 0.3 s whip at 12 rad/s about x on top of the motion, with a 6 rad/s gyro range:
    // the clipped readings lose ~100° of rotation.
    let base = rich_motion(0.3);
    let whip = move |t: f64| {
        let mut w = base(t);
        if (20.0..20.3).contains(&t) {
            w[0] += 12.0;
        }
        w
    };
    let sim = Sim {
        with_mag: false,
        seed: 13,
        ..Sim::default()
    };
    let mut steps = simulate(&sim, 30.0, whip, none, none);
    let range = 6.0_f32;
    for s in &mut steps {
        for g in &mut s.sample.gyr_rad_s {
            *g = g.clamp(-range, range);
        }
    }
    let params = OriParams {
        gyr_range_rad_s: range,
        ..OriParams::default()
    };
    let outs = run(params, &steps);
    assert!(
        steps
            .iter()
            .zip(&outs)
            .any(|(s, o)| (20.0..20.3).contains(&t_of(s))
                && o.flags.contains(SampleFlags::GYR_SATURATED))
    );
    let incl = incl_errors(&steps, &outs);
    let worst = max_over(&steps, &incl, 20.0, 20.4);
    assert!(
        worst > 20.0,
        "the saturation really corrupts the integration: {worst}°"
    );
    // Documented recovery: inclination error below 2° within 0.5 s after the saturation ends.
    let recovered_at = steps
        .iter()
        .zip(&incl)
        .filter(|(s, _)| t_of(s) >= 20.3)
        .find(|(s, _)| max_over(&steps, &incl, t_of(s), 30.0) < 2.0)
        .map(|(s, _)| t_of(s) - 20.3);
    println!(
        "saturation: worst inclination error {worst:.1}°, below 2° for good {recovered_at:?} s after it ended"
    );
    let after = max_over(&steps, &incl, 20.8, 30.0);
    assert!(
        after < 2.0,
        "inclination error from 0.5 s after the saturation: {after}°"
    );
    // Without the recovery (a huge range, so nothing counts as saturated) it takes far longer.
    let slow = incl_errors(&steps, &run(OriParams::default(), &steps));
    assert!(max_over(&steps, &slow, 20.8, 22.0) > 5.0);
}

#[test]
fn irregular_sample_times_and_gaps() {
    // 60–140 Hz jitter and one 0.6 s gap at t = 15 s.
    let mut rng = Rng::new(99);
    let mut times = Vec::new();
    let mut t = 0.0;
    while t < 40.0 {
        times.push(t);
        t += 0.007 + 0.01 * rng.uniform();
        if (15.0..15.02).contains(&t) {
            t += 0.6;
        }
    }
    let sim = Sim {
        seed: 17,
        gyr_bias: [0.005, -0.004, 0.006],
        ..Sim::default()
    };
    let steps = simulate_at(&sim, &times, rich_motion(0.5), none, none);
    let outs = run(OriParams::default(), &steps);
    let gaps = outs
        .iter()
        .filter(|o| o.flags.contains(SampleFlags::GAP_BEFORE))
        .count();
    assert_eq!(gaps, 1, "exactly the one gap is flagged");
    let tot = total_errors_9d(&steps, &outs);
    let worst = max_over(&steps, &tot, 5.0, 15.0).max(max_over(&steps, &tot, 17.0, 40.0));
    assert!(worst < 2.0, "9D error with irregular dt: {worst}°");
    // Repeated time stamps are flagged and do not integrate.
    let mut f = OriFilter::new(OriParams::default());
    let a = f.update(&steps[0].sample);
    let mut dup = steps[1].sample;
    dup.t_us = steps[0].sample.t_us;
    let b = f.update(&dup);
    assert!(b.flags.contains(SampleFlags::INVALID_VALUE));
    assert!(errors_deg(&a.quat_6d, &to_f64(&b.quat_6d)).0 < 0.5);
}

/// A sample lost in motion (the module's counter skipped: `GAP_BEFORE` from the pipeline, the
/// next sample 20 ms after the last at 100 Hz) is integrated over the real step like any other:
/// the flag is passed on and nothing restarts. Before, it restarted the inclination from the
/// accelerometer, which under an external acceleration put it off by degrees (the simulated
/// 5-link chain's outer hinge: 0.33° → 1.1° RMS over a run with one lost sample).
#[test]
fn a_lost_sample_is_no_gap_to_recover_from() {
    let sim = Sim::default();
    let ext = |t: f64| [2.0 * (3.0 * t).sin(), 1.5 * (2.0 * t).cos(), 0.0];
    let mut steps = simulate(&sim, 20.0, rich_motion(0.5), ext, none);
    let lost = 1200; // 12 s: in motion, under the external acceleration
    steps.remove(lost);
    let plain = run(OriParams::default(), &steps);
    steps[lost].sample.flags.insert(SampleFlags::GAP_BEFORE);
    let flagged = run(OriParams::default(), &steps);
    assert!(flagged[lost].flags.contains(SampleFlags::GAP_BEFORE));
    for (k, (a, b)) in plain.iter().zip(&flagged).enumerate() {
        assert_eq!(a.quat, b.quat, "sample {k}");
        assert_eq!(a.bias_rad_s, b.bias_rad_s, "sample {k}");
    }
    // A real gap (0.6 s without samples) is still one.
    steps.drain(lost..lost + 60);
    let outs = run(OriParams::default(), &steps);
    assert!(outs[lost].flags.contains(SampleFlags::GAP_BEFORE));
}

#[test]
fn block_correction_schedule_matches_per_sample_correction_at_1khz() {
    // The default corrects once per 5 ms block (every fifth sample at 1 kHz); `0` corrects at
    // every sample, as VQF does. With a gyro bias to learn and external accelerations to
    // reject, the two must agree closely and be equally accurate.
    let sim = Sim {
        rate_hz: 1000.0,
        gyr_bias: [0.01, -0.015, 0.012],
        with_mag: true,
        seed: 11,
        ..Sim::default()
    };
    let ext = |t: f64| {
        let on = (20.0..22.0).contains(&t) || (70.0..71.0).contains(&t);
        if on {
            [3.0 * (9.0 * t).sin(), 2.0, 0.0]
        } else {
            [0.0; 3]
        }
    };
    let steps = simulate(&sim, 120.0, rich_motion(0.6), ext, none);
    let block = run(OriParams::default(), &steps);
    let every = run(
        OriParams {
            correction_period_s: 0.0,
            ..OriParams::default()
        },
        &steps,
    );
    assert_eq!(OriParams::default().correction_period_s, 0.005);
    // After the first second: at the start the gravity reference is a running mean that moves
    // fast, and a block holds each correction for 5 ms (up to 0.5° apart for a few samples).
    let mut max_apart_deg = 0.0f64;
    for (a, b) in block.iter().zip(&every).skip(1000) {
        max_apart_deg = max_apart_deg.max(errors_deg(&a.quat, &to_f64(&b.quat)).0);
    }
    let (eb, ee) = (
        total_errors_9d(&steps, &block),
        total_errors_9d(&steps, &every),
    );
    let rms = |e: &[f64]| {
        (e[10_000..].iter().map(|x| x * x).sum::<f64>() / (e.len() - 10_000) as f64).sqrt()
    };
    let (rb, re) = (rms(&eb), rms(&ee));
    assert!(max_apart_deg < 0.05, "schedules {max_apart_deg}° apart");
    assert!(
        rb < 2.5 && (rb - re).abs() < 0.02,
        "RMSE block {rb}°, every sample {re}°"
    );
    for k in 0..3 {
        let d = (block.last().unwrap().bias_rad_s[k] - every.last().unwrap().bias_rad_s[k]).abs();
        assert!(
            d.to_degrees() < 0.01,
            "bias axis {k} differs by {} °/s",
            d.to_degrees()
        );
    }
}

/// Removes the z axis from every gyro reading (the thesis module's 2-axis LPR503AL).
fn without_gyro_z(steps: &mut [Step]) {
    for st in steps {
        st.sample.gyr_rad_s[2] = f32::NAN;
    }
}

#[test]
fn a_declared_absent_gyro_axis_is_no_dropout() {
    // A 2-axis gyro at rest with a bias on x and y: declared, its missing z is neither flagged
    // nor blocks rest detection and the rest bias estimate; the z bias stays exactly zero.
    let bias = [0.012, -0.02, 0.016];
    let sim = Sim {
        gyr_bias: bias,
        with_mag: false,
        ..Sim::default()
    };
    let mut steps = simulate(&sim, 20.0, none, none, none);
    without_gyro_z(&mut steps);
    let two_axis = OriParams {
        gyr_axes_present: [true, true, false],
        ..OriParams::default()
    };
    let outs = run(two_axis, &steps);
    assert!(
        outs.iter()
            .all(|o| !o.flags.contains(SampleFlags::INVALID_VALUE)),
        "an absent axis was flagged invalid"
    );
    let last = outs.last().unwrap();
    assert!(last.at_rest && last.flags.contains(SampleFlags::AT_REST));
    for k in 0..2 {
        let err = (last.bias_rad_s[k] as f64 - bias[k]).abs().to_degrees();
        assert!(err < 0.02, "axis {k}: bias error {err} °/s");
    }
    assert_eq!(last.bias_rad_s[2], 0.0, "the absent axis has no bias");
    assert!(last.bias_sigma_rad_s.is_finite() && last.bias_sigma_rad_s > 0.0);
    // Undeclared, the same readings are a permanent dropout: flagged, never at rest.
    let undeclared = run(OriParams::default(), &steps);
    let last = undeclared.last().unwrap();
    assert!(last.flags.contains(SampleFlags::INVALID_VALUE) && !last.at_rest);
}

#[test]
fn a_two_axis_gyro_keeps_the_inclination_in_motion() {
    // Rotation about the two measured axes only, with a gyro bias the rest phase at the start
    // estimates: the inclination stays right, no sample is flagged, and the bias estimate in
    // motion (which needs three axes) does not move the z bias off zero.
    let bias = [0.012, -0.02, 0.0];
    let sim = Sim {
        gyr_bias: bias,
        with_mag: false,
        seed: 3,
        ..Sim::default()
    };
    let motion = |t: f64| {
        if t < 10.0 {
            [0.0; 3]
        } else {
            [0.5 * (0.7 * t).sin(), 0.4 * (0.5 * t + 1.0).cos(), 0.0]
        }
    };
    let mut steps = simulate(&sim, 70.0, motion, none, none);
    without_gyro_z(&mut steps);
    let outs = run(
        OriParams {
            gyr_axes_present: [true, true, false],
            ..OriParams::default()
        },
        &steps,
    );
    assert!(
        outs.iter()
            .all(|o| !o.flags.contains(SampleFlags::INVALID_VALUE))
    );
    assert!(outs.iter().all(|o| o.bias_rad_s[2] == 0.0));
    let incl = incl_errors(&steps, &outs);
    let worst = max_over(&steps, &incl, 10.0, 70.0);
    assert!(worst < 1.0, "inclination error in motion {worst}°");
}

#[test]
fn behind_the_pipeline_a_slow_start_of_motion_is_not_rest() {
    // 4 s still, then a turn about a tilted axis whose rate ramps up over 3 s to 1.5 °/s, then
    // faster. The pipeline's detector ends its rest when gravity's direction has turned by 1°
    // (about 1.1 s into the ramp); the filter's own test (each reading within 2 °/s of its
    // low-pass) still takes the ramp for rest, and its rest update pulls the bias toward the
    // low-passed rate.
    let ramp = |t: f64| -> [f64; 3] {
        let r = if t < 4.0 {
            0.0
        } else if t < 7.0 {
            1.5f64.to_radians() * (t - 4.0) / 3.0
        } else {
            0.3 * (t - 7.0).min(1.0)
        };
        [0.8 * r, 0.6 * r, 0.0]
    };
    let sim = Sim {
        with_mag: false,
        ..Sim::default()
    };
    let mut steps = simulate(&sim, 9.0, ramp, none, none);
    // The flag as the pipeline's detector sets it: after 1.5 s of stillness, until 4.0 s + the
    // time the tilt takes to reach 1° (0.5 · 1.5 °/s / 3 s · t² = 1° at t ≈ 2 s; 1.1 s for a
    // margin on the side of the filter's own test).
    for s in &mut steps {
        let t = t_of(s);
        if (1.5..5.1).contains(&t) {
            s.sample.flags.insert(SampleFlags::AT_REST);
        }
    }
    let bias_at_8s = |needs_flag: bool| -> (f64, bool) {
        let params = OriParams {
            rest_follows_input_flag: needs_flag,
            ..OriParams::six_d()
        };
        let outs = run(params, &steps);
        let k = steps.iter().position(|s| t_of(s) >= 8.0).unwrap();
        let b = outs[k].bias_rad_s;
        let norm = (b.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>()).sqrt();
        let rested_in_ramp = steps
            .iter()
            .zip(&outs)
            .any(|(s, o)| (5.2..7.0).contains(&t_of(s)) && o.at_rest);
        (norm.to_degrees(), rested_in_ramp)
    };
    let (own, own_rested) = bias_at_8s(false);
    let (both, both_rested) = bias_at_8s(true);
    eprintln!("bias at 8 s: own test {own:.3} °/s, with the flag {both:.3} °/s");
    assert!(
        own > 0.2 && own_rested,
        "the filter's own test alone should take the ramp for rest: bias {own:.3} °/s (with the flag {both:.3})"
    );
    assert!(
        both < 0.1 && both < own / 4.0 && !both_rested,
        "with the pipeline's flag: bias {both:.3} °/s, rest in the ramp: {both_rested}"
    );
}

#[test]
fn a_filter_that_follows_the_flag_keeps_its_own_test_until_a_flag_arrives() {
    let sim = Sim {
        with_mag: false,
        gyr_bias: [0.01, 0.0, 0.0],
        ..Sim::default()
    };
    let mut steps = simulate(&sim, 6.0, none, none, none);
    let follow = OriParams {
        rest_follows_input_flag: true,
        ..OriParams::six_d()
    };
    // Samples that never carry the flag (no rest detector upstream): exactly the filter
    // without the option, which rests by its own test.
    let with = run(follow, &steps);
    let without = run(OriParams::six_d(), &steps);
    for (a, b) in with.iter().zip(&without) {
        assert_eq!(
            (a.quat, a.bias_rad_s, a.at_rest),
            (b.quat, b.bias_rad_s, b.at_rest)
        );
    }
    assert!(with.last().unwrap().at_rest);
    // The flag from 2 s to 4 s: from its first appearance the filter follows it, and ends its
    // rest with it although its own test would go on.
    for s in &mut steps {
        if (2.0..4.0).contains(&t_of(s)) {
            s.sample.flags.insert(SampleFlags::AT_REST);
        }
    }
    let outs = run(follow, &steps);
    let at = |t: f64| &outs[steps.iter().position(|s| t_of(s) >= t).unwrap()];
    assert!(at(1.9).at_rest, "before any flag: the own test");
    assert!(at(3.9).at_rest, "with the flag");
    assert!(!at(5.0).at_rest && without[500].at_rest, "after the flag");
    assert!(
        (f64::from(at(3.9).bias_rad_s[0]) - 0.01).abs().to_degrees() < 0.03,
        "the bias learnt at rest: {:?}",
        at(3.9).bias_rad_s
    );
}

#[test]
fn behind_the_pipeline_the_filter_rests_as_soon_as_the_pipeline_does() {
    // A 3 s start rest as a pipeline without a calibration delivers it: for the first 1.5 s the
    // whole bias, 2.8 °/s on x (beyond the filter's clip, so its own test says "moving"); from
    // then on, with `AT_REST`, the part the pipeline leaves to the filter, 0.6 °/s; motion
    // from 3 s. Counting its own 1.5 s after the rate came under the clip, the filter would
    // not have rested before the motion and would learn the residual in motion only.
    let sim = Sim {
        with_mag: false,
        ..Sim::default()
    };
    let mut steps = simulate(
        &sim,
        6.0,
        |t| {
            if t < 3.0 {
                [0.0; 3]
            } else {
                rich_motion(0.4)(t)
            }
        },
        none,
        none,
    );
    for s in &mut steps {
        let t = t_of(s);
        let bias = if t < 1.5 { 2.8f32 } else { 0.6 };
        s.sample.gyr_rad_s[0] += bias.to_radians();
        if (1.5..3.0).contains(&t) {
            s.sample.flags.insert(SampleFlags::AT_REST);
        }
    }
    let params = OriParams {
        rest_follows_input_flag: true,
        ..OriParams::six_d()
    };
    let outs = run(params, &steps);
    let k = steps.iter().position(|s| t_of(s) >= 3.0).unwrap();
    assert!(
        outs[k - 1].at_rest,
        "at rest by the end of the pipeline's rest"
    );
    let b_dps: Vec<f64> = outs[k]
        .bias_rad_s
        .iter()
        .map(|b| f64::from(*b).to_degrees())
        .collect();
    assert!(
        (b_dps[0] - 0.6).abs() < 0.05 && b_dps[1].abs() < 0.05 && b_dps[2].abs() < 0.05,
        "bias at the end of the rest: {b_dps:?} °/s (0.6, 0, 0 wanted)"
    );
}
