//! Rest detection and static calibration: accepts a still period with the right statistics,
//! refuses a moving one with the evidence, works with irregular dt.

#![allow(clippy::needless_range_loop)] // per-axis index arithmetic

mod sig_common;

use imu_core::rest::{
    CalSensor, CalStatistic, CalibrationCriteria, CalibrationError, RestConfig, RestDetector,
    RestViolation, StaticCalibrator,
};
use sig_common::Rng;

const BIAS: [f32; 3] = [0.012, -0.034, 0.005];
const GYR_STD: f32 = 0.004;
const ACC_STD: f32 = 0.03;
const F_REST: [f32; 3] = [0.3, -0.2, 9.80];

fn still(rng: &mut Rng) -> ([f32; 3], [f32; 3]) {
    let g = rng.noisy(BIAS, GYR_STD);
    (g, rng.noisy(F_REST, ACC_STD))
}

#[test]
fn calibration_of_still_period_recovers_bias_and_variance() {
    let mut rng = Rng(42);
    let mut cal = StaticCalibrator::new();
    let mut t_us = 1_000_000u64;
    for k in 0..20_000 {
        // Irregular sampling: 5–15 ms.
        t_us += 5_000 + (k * 7919 % 10_000) as u64;
        let (g, a) = still(&mut rng);
        cal.push(t_us, g, a);
    }
    let c = cal.finish(&CalibrationCriteria::default()).unwrap();
    assert_eq!(c.samples, 20_000);
    assert!(c.duration_s > 150.0);
    for i in 0..3 {
        assert!(
            (c.gyr_bias_rad_s[i] - BIAS[i]).abs() < 3e-4,
            "bias {i}: {}",
            c.gyr_bias_rad_s[i]
        );
        let v = GYR_STD * GYR_STD;
        assert!(
            (c.gyr_var_rad2_s2[i] / v - 1.0).abs() < 0.05,
            "gyr var {i}: {}",
            c.gyr_var_rad2_s2[i]
        );
        let va = ACC_STD * ACC_STD;
        assert!(
            (c.acc_var_m2_s4[i] / va - 1.0).abs() < 0.05,
            "acc var {i}: {}",
            c.acc_var_m2_s4[i]
        );
        assert!((c.acc_mean_m_s2[i] - F_REST[i]).abs() < 2e-3);
        assert!(c.gyr_spread_rad_s[i] > 6.0 * GYR_STD && c.gyr_spread_rad_s[i] < 14.0 * GYR_STD);
    }
}

#[test]
fn calibration_refuses_a_moving_segment_with_evidence() {
    let mut rng = Rng(1);
    let mut cal = StaticCalibrator::new();
    // 5 s still, then a slow 0.3 rad/s rotation about x for 2 s (tilts gravity in y-z).
    let mut angle = 0.0f32;
    for k in 0..700u64 {
        let t_us = k * 10_000;
        let (mut g, mut a) = still(&mut rng);
        if k >= 500 {
            g[0] += 0.3;
            angle += 0.3 * 0.01;
            a[1] = 9.8 * angle.sin();
            a[2] = 9.8 * angle.cos();
        }
        cal.push(t_us, g, a);
    }
    let e = cal.finish(&CalibrationCriteria::default()).unwrap_err();
    match e {
        CalibrationError::NotAtRest {
            sensor,
            axis,
            statistic,
            value,
            limit,
        } => {
            assert!(value > 2.0 * limit, "{e}");
            // The worst offender by ratio: the accelerometer y axis tilts by ~0.6 rad·g
            // (drift ≈ 4 m/s² vs 0.2), ahead of the gyro x std (≈ 0.13 vs 0.05 rad/s).
            assert_eq!((sensor, axis), (CalSensor::Accelerometer, 1), "{e}");
            assert_eq!(statistic, CalStatistic::Drift);
        }
        other => panic!("expected NotAtRest, got {other:?}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains("accelerometer y axis drift") && msg.contains("exceeds"),
        "{msg}"
    );
    // With the accelerometer checks relaxed, the gyro's motion is still caught.
    let relaxed = CalibrationCriteria {
        acc_drift_max_m_s2: 100.0,
        acc_std_max_m_s2: 100.0,
        gravity_m_s2: None,
        ..CalibrationCriteria::default()
    };
    match cal.finish(&relaxed).unwrap_err() {
        CalibrationError::NotAtRest { sensor, axis, .. } => {
            assert_eq!((sensor, axis), (CalSensor::Gyroscope, 0));
        }
        other => panic!("expected NotAtRest, got {other:?}"),
    }
}

/// A one-second window holds `rate_hz` samples plus one (both ends), and its samples stand for
/// one second although their stamps span one interval less: `calibrate --rest 0:1` of a
/// 285.714 Hz recording was refused at "0.998 s" before the duration counted that interval.
#[test]
fn duration_counts_one_interval_per_sample() {
    let mut rng = Rng(5);
    let period_us = 3_500u64; // 285.714 Hz
    let fill = |n: u64, rng: &mut Rng| {
        let mut cal = StaticCalibrator::new();
        for k in 0..n {
            let (g, a) = still(rng);
            cal.push(k * period_us, g, a);
        }
        cal
    };
    // The stamps 0..=1 s: 286 samples, covering 286 × 3.5 ms = 1.001 s.
    let cal = fill(286, &mut rng);
    assert!(
        (cal.duration_s() - 1.001).abs() < 1e-4,
        "{}",
        cal.duration_s()
    );
    let c = cal.finish(&CalibrationCriteria::default());
    assert!(c.is_ok(), "{c:?}");
    assert!((c.unwrap().duration_s - 1.001).abs() < 1e-4);
    // One sample less covers 0.9975 s: refused, and the message says so.
    let e = fill(285, &mut rng)
        .finish(&CalibrationCriteria::default())
        .unwrap_err();
    assert!(matches!(e, CalibrationError::TooShort { .. }), "{e}");
    assert!(e.to_string().contains("0.998 s"), "{e}");
    // A single sample stands for no duration.
    assert_eq!(fill(1, &mut rng).duration_s(), 0.0);
}

#[test]
fn calibration_refuses_too_short_and_wrong_gravity() {
    let mut rng = Rng(3);
    let mut cal = StaticCalibrator::new();
    for k in 0..60u64 {
        let (g, a) = still(&mut rng);
        cal.push(k * 10_000, g, a);
    }
    assert!(matches!(
        cal.finish(&CalibrationCriteria::default()),
        Err(CalibrationError::TooShort { .. })
    ));
    let mut cal = StaticCalibrator::new();
    for k in 0..300u64 {
        let (g, a) = still(&mut rng);
        cal.push(k * 10_000, g, a.map(|x| x * 0.5));
    }
    let e = cal.finish(&CalibrationCriteria::default()).unwrap_err();
    assert!(matches!(e, CalibrationError::GravityMismatch { .. }), "{e}");
    assert!(matches!(
        StaticCalibrator::new().finish(&CalibrationCriteria::default()),
        Err(CalibrationError::TooFewSamples { got: 0, .. })
    ));
}

#[test]
fn detector_refuses_motion_and_accepts_rest_irregular_dt() {
    let mut rng = Rng(9);
    let mut d = RestDetector::new(RestConfig::default());
    // Moving: 0.5 rad/s.
    for _ in 0..300 {
        let (mut g, a) = still(&mut rng);
        g[1] += 0.5;
        assert!(!d.update(0.01, g.map(|x| x - 0.01), a, true));
    }
    // 0.5 rad/s is stationary but far from the known (zero: `update` takes bias-free rates)
    // bias.
    assert_eq!(d.last_violation(), Some(RestViolation::GyroNorm));
    // Still, with bias removed, irregular dt: rest after min_duration_s (1.5 s), not before.
    let mut t = 0.0;
    let mut first_rest = None;
    for k in 0..400 {
        let dt = if k % 2 == 0 { 0.004 } else { 0.012 };
        t += dt;
        let (g, a) = still(&mut rng);
        let g = core::array::from_fn(|i| g[i] - BIAS[i]);
        if d.update(dt, g, a, true) && first_rest.is_none() {
            first_rest = Some(t);
        }
    }
    let tr = first_rest.expect("rest detected");
    assert!((1.5..1.53).contains(&tr), "rest declared at {tr} s");
    // Shaking the accelerometer (taps) breaks rest even with a still gyro.
    let (g, mut a) = still(&mut rng);
    a[0] += 3.0;
    assert!(!d.update(0.01, g.map(|_| 0.0), a, true));
    assert_eq!(d.last_violation(), Some(RestViolation::AccDeviation));
    // A gap restarts the count.
    for _ in 0..200 {
        d.update(0.01, [0.0; 3], F_REST, true);
    }
    assert!(d.at_rest());
    assert!(!d.update(1.0, [0.0; 3], F_REST, true));
    assert_eq!(d.last_violation(), Some(RestViolation::Gap));
}

/// 10 s at 100 Hz of a steady yaw of `rate` rad/s on top of `BIAS` (gravity unchanged: the
/// accelerometer cannot see a turn about the vertical), fed with `bias` and `age`; returns
/// whether rest was declared at the end.
fn slow_yaw_at_rest(rate: f32, bias: Option<[f32; 3]>, age_s: Option<f32>) -> bool {
    let mut rng = Rng(7);
    let mut d = RestDetector::new(RestConfig::default());
    let mut rest = false;
    for k in 0..1000 {
        let (mut g, a) = still(&mut rng);
        g[2] += rate;
        let dt = if k == 0 { 0.0 } else { 0.01 };
        rest = d.update_with_fresh_bias(dt, g, bias, age_s, a, true);
    }
    rest
}

#[test]
fn a_bias_measured_in_this_run_tells_a_slow_yaw_from_rest() {
    let deg = core::f32::consts::PI / 180.0;
    // Still at the measured bias: rest, fresh or not.
    assert!(slow_yaw_at_rest(0.0, Some(BIAS), Some(0.0)));
    assert!(slow_yaw_at_rest(0.0, Some(BIAS), None));
    // 1 °/s about the vertical: within the 2 °/s of a known bias, so rest unless the bias was
    // measured in this run (its running mean is then 1 °/s off the 0.2 °/s bound).
    assert!(slow_yaw_at_rest(1.0 * deg, Some(BIAS), None));
    assert!(
        slow_yaw_at_rest(1.0 * deg, None, Some(0.0)),
        "no bias: nothing to compare"
    );
    assert!(!slow_yaw_at_rest(1.0 * deg, Some(BIAS), Some(0.0)));
    assert!(
        !slow_yaw_at_rest(0.3 * deg, Some(BIAS), Some(5.0)),
        "bound 0.25 °/s after 5 s"
    );
    // The bound grows by 0.01 °/s per second since the measurement: after 100 s, 1.2 °/s.
    assert!(slow_yaw_at_rest(1.0 * deg, Some(BIAS), Some(100.0)));
    let mut d = RestDetector::new(RestConfig::default());
    let mut rng = Rng(7);
    for k in 0..300 {
        let (mut g, a) = still(&mut rng);
        g[2] += 1.0 * deg;
        d.update_with_fresh_bias(
            if k == 0 { 0.0 } else { 0.01 },
            g,
            Some(BIAS),
            Some(0.0),
            a,
            true,
        );
    }
    assert_eq!(d.last_violation(), Some(RestViolation::GyroMeanOffBias));
}
