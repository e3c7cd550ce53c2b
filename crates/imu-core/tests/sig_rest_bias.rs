//! Rest detection with an unknown gyro bias: a still sensor with a bias larger than the rest
//! threshold is found at rest and its bias is learnt; a slowly, constantly rotating sensor (a
//! stationary gyro signal, like a bias) and a moving one are never at rest.

#![allow(clippy::needless_range_loop)] // per-axis index arithmetic

mod sig_common;

use imu_core::pipeline::{BiasTracking, ModulePipeline, PipelineConfig};
use imu_core::rest::{RestConfig, RestDetector, RestViolation};
use imu_core::{ImuSample, SampleFlags};
use sig_common::{Rng, sample};

const DEG: f32 = core::f32::consts::PI / 180.0;
const G: f32 = 9.806_65;
/// 5 °/s on x and y (norm 7.1 °/s, well over the 2 °/s rest threshold), −1 °/s on z.
const BIAS_RAD_S: [f32; 3] = [5.0 * DEG, -5.0 * DEG, -DEG];
/// LPR503AL-like white noise per axis at 100 Hz, rad/s.
const GYR_STD: f32 = 0.25 * DEG;
/// LIS331DLH-like noise per axis, m/s².
const ACC_STD: f32 = 0.015;
const DT_S: f32 = 0.01;

/// Still sensor (level, z up) with bias, noise and an isolated ±100 °/s spike on x every
/// 0.37 s.
fn still_sample(rng: &mut Rng, k: u64) -> ImuSample {
    let mut g = rng.noisy(BIAS_RAD_S, GYR_STD);
    if k % 37 == 5 {
        g[0] += if k % 74 == 5 { 100.0 } else { -100.0 } * DEG;
    }
    let a = [
        ACC_STD * rng.normal(),
        ACC_STD * rng.normal(),
        G + ACC_STD * rng.normal(),
    ];
    sample(k * 10_000, g, a)
}

#[test]
fn still_sensor_with_large_unknown_bias_is_at_rest_and_bias_converges() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut rng = Rng(7);
    let mut first_rest_s = None;
    let n = 4000u64; // 40 s
    for k in 0..n {
        let out = p.process_sample(&still_sample(&mut rng, k)).unwrap();
        if out.flags.contains(SampleFlags::AT_REST) && first_rest_s.is_none() {
            first_rest_s = Some(k as f32 * DT_S);
        }
    }
    // Documented: rest after RestConfig::min_duration_s (1.5 s) of still signals; the first
    // sample only starts the running means.
    let t = first_rest_s.expect("never at rest");
    assert!(t <= 1.5 + 0.05, "rest declared only at {t} s");
    assert!(p.at_rest());
    // LowPass τ = 5 s: after ≥ 38 s at rest the residual of the 7 °/s step is e^{-7.6}·7 °/s
    // ≈ 0.004 °/s; noise after the median and the low-pass is of the same order.
    let b = p.bias_rad_s();
    for i in 0..3 {
        let err_dps = (b[i] - BIAS_RAD_S[i]) / DEG;
        assert!(err_dps.abs() < 0.05, "axis {i}: bias error {err_dps} °/s");
    }
    assert!(p.bias_known(), "bias learnt for 38 s ≥ 3τ");
    // The clean output is now bias-free.
    let out = p.process_sample(&still_sample(&mut rng, n)).unwrap();
    assert!(out.flags.contains(SampleFlags::AT_REST));
}

#[test]
fn kalman_bias_tracking_learns_unknown_bias() {
    let cfg = PipelineConfig {
        bias_tracking: BiasTracking::Kalman(Default::default()),
        ..PipelineConfig::default()
    };
    let mut p = ModulePipeline::new(cfg);
    let mut rng = Rng(11);
    let mut rest_samples = 0;
    for k in 0..6000u64 {
        let out = p.process_sample(&still_sample(&mut rng, k)).unwrap();
        if out.flags.contains(SampleFlags::AT_REST) {
            rest_samples += 1;
        }
    }
    assert!(
        rest_samples > 5500,
        "at rest for {rest_samples} of 6000 samples"
    );
    let b = p.bias_rad_s();
    for i in 0..3 {
        let err_dps = (b[i] - BIAS_RAD_S[i]) / DEG;
        assert!(err_dps.abs() < 0.05, "axis {i}: bias error {err_dps} °/s");
    }
}

#[test]
fn detector_holds_isolated_spikes_without_a_median() {
    // The detector alone (no median in front): isolated spikes neither reset the count nor
    // enter the mean.
    let mut d = RestDetector::new(RestConfig::default());
    let mut rng = Rng(3);
    let mut first = None;
    for k in 0..400u64 {
        let s = still_sample(&mut rng, k);
        if d.update_with_bias(DT_S, s.gyr_rad_s, None, s.acc_m_s2, true) && first.is_none() {
            first = Some(k);
        }
    }
    let k = first.expect("never at rest");
    // 150 counted samples plus the first and the spike samples held before it.
    assert!(k <= 160, "rest at sample {k}");
    assert!(d.at_rest());
    let m = d.gyr_mean_rad_s();
    for i in 0..3 {
        assert!(
            (m[i] - BIAS_RAD_S[i]).abs() < 0.3 * DEG,
            "mean {i}: {}",
            m[i]
        );
    }
}

/// Sensor turning at a constant `rate_rad_s` about the horizontal y axis (gravity turns in
/// the sensor frame), with the same bias and noise, no spikes.
/// Returns the samples at rest, those at rest after the first 3 s, and the last violation.
fn run_rotation(
    axis_vertical: bool,
    rate_rad_s: f32,
    seconds: f32,
) -> (u32, u32, Option<RestViolation>) {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut rng = Rng(5);
    let n = (seconds / DT_S) as u64;
    let mut rest = 0;
    let mut rest_late = 0;
    for k in 0..n {
        let t = k as f32 * DT_S;
        let ang = rate_rad_s * t;
        let (w, a) = if axis_vertical {
            ([0.0, 0.0, rate_rad_s], [0.0, 0.0, G])
        } else {
            // Rotation about sensor y: gravity in the sensor frame turns in the x-z plane.
            (
                [0.0, rate_rad_s, 0.0],
                [-G * libm::sinf(ang), 0.0, G * libm::cosf(ang)],
            )
        };
        let g = core::array::from_fn(|i| w[i] + BIAS_RAD_S[i] + GYR_STD * rng.normal());
        let acc = core::array::from_fn(|i| a[i] + ACC_STD * rng.normal());
        let out = p.process_sample(&sample(k * 10_000, g, acc)).unwrap();
        if out.flags.contains(SampleFlags::AT_REST) {
            rest += 1;
            if t >= 3.0 {
                rest_late += 1;
            }
        }
    }
    (rest, rest_late, p.rest_detector().last_violation())
}

#[test]
fn slow_constant_tilt_rotation_is_never_at_rest() {
    // 3 °/s about a horizontal axis: the gyro signal is as stationary as a bias, but gravity
    // turns by 1° every 0.33 s, before the 1.5 s minimum.
    let (rest, _, v) = run_rotation(false, 3.0 * DEG, 60.0);
    assert_eq!(rest, 0, "at rest for {rest} samples");
    assert_eq!(v, Some(RestViolation::AccDirection));
    // Documented limits: the still period breaks after about 1° / rate, so a steady tilt at
    // 0.8 °/s (1.25 s per degree, under the 1.5 s minimum) is refused once the running mean
    // has settled; from the very start of a stream (mean settling, τ = 0.5 s) above 1 °/s.
    let (_, late, _) = run_rotation(false, 0.8 * DEG, 60.0);
    assert_eq!(late, 0, "0.8 °/s tilt at rest for {late} samples after 3 s");
    let (rest, _, _) = run_rotation(false, 1.2 * DEG, 60.0);
    assert_eq!(rest, 0, "1.2 °/s tilt at rest for {rest} samples");
}

#[test]
fn yaw_rotation_above_the_bias_limit_is_never_at_rest() {
    // About the vertical the accelerometer cannot see the turn: only the bias plausibility
    // limit (10 °/s) separates it from a bias. 15 °/s (plus the 1 °/s z bias) is refused.
    let (rest, _, v) = run_rotation(true, 15.0 * DEG, 30.0);
    assert_eq!(rest, 0, "at rest for {rest} samples");
    assert_eq!(v, Some(RestViolation::GyroBias));
}

#[test]
fn moving_sensor_is_never_at_rest() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut rng = Rng(13);
    for k in 0..3000u64 {
        let t = k as f32 * DT_S;
        // Swinging ±20° at 0.5 Hz about y.
        let amp = 20.0 * DEG;
        let w_hz = core::f32::consts::TAU * 0.5;
        let ang = amp * libm::sinf(w_hz * t);
        let rate = amp * w_hz * libm::cosf(w_hz * t);
        let g = [
            BIAS_RAD_S[0] + GYR_STD * rng.normal(),
            rate + BIAS_RAD_S[1] + GYR_STD * rng.normal(),
            BIAS_RAD_S[2] + GYR_STD * rng.normal(),
        ];
        let a = [
            -G * libm::sinf(ang) + ACC_STD * rng.normal(),
            ACC_STD * rng.normal(),
            G * libm::cosf(ang) + ACC_STD * rng.normal(),
        ];
        let out = p.process_sample(&sample(k * 10_000, g, a)).unwrap();
        assert!(
            !out.flags.contains(SampleFlags::AT_REST),
            "at rest at {t} s"
        );
    }
    assert_eq!(p.bias_rad_s(), [0.0; 3], "no bias learnt while moving");
}

#[test]
fn known_bias_bounds_the_rate_around_it() {
    // After a measured calibration the bias is known: a constant 5 °/s yaw (under the 10 °/s
    // plausibility limit, invisible to the accelerometer) is then refused.
    let mut p = ModulePipeline::new(PipelineConfig::default());
    p.start_calibration();
    let mut rng = Rng(17);
    for k in 0..300u64 {
        let mut s = still_sample(&mut rng, k);
        s.gyr_rad_s[0] = BIAS_RAD_S[0] + GYR_STD * rng.normal(); // no spikes in the calibration
        p.process_sample(&s).unwrap();
    }
    p.finish_calibration(&Default::default())
        .expect("started")
        .expect("accepted");
    assert!(p.bias_known());
    let mut rest = 0;
    for k in 300..1300u64 {
        let g = core::array::from_fn(|i| {
            BIAS_RAD_S[i] + if i == 2 { 5.0 * DEG } else { 0.0 } + GYR_STD * rng.normal()
        });
        let a = [0.0, 0.0, G];
        let out = p.process_sample(&sample(k * 10_000, g, a)).unwrap();
        if out.flags.contains(SampleFlags::AT_REST) {
            rest += 1;
        }
    }
    // The first samples of the change are held as a possible spike (RestConfig::spike_max_s
    // = 0.02 s) without being at rest themselves.
    assert_eq!(rest, 0, "at rest for {rest} samples");
    assert_eq!(
        p.rest_detector().last_violation(),
        Some(RestViolation::GyroNorm)
    );
}

#[test]
fn an_unknown_bias_is_the_mean_of_a_short_start_rest() {
    // A 3 s start rest (rest recognised after 1.5 s): with no calibration the bias starts as
    // the running mean of the rest readings, so 1.5 s of them give it to within the noise
    // (σ/√150 ≈ 0.02 °/s per axis). A low-pass from zero (τ = 5 s) would still miss
    // 1 − e^{−0.3} ≈ 74 % of it.
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut rng = Rng(11);
    for k in 0..300u64 {
        p.process_sample(&still_sample(&mut rng, k)).unwrap();
    }
    assert!(p.at_rest());
    let b = p.bias_rad_s();
    for i in 0..3 {
        let err_dps = (b[i] - BIAS_RAD_S[i]) / DEG;
        assert!(err_dps.abs() < 0.1, "axis {i}: {err_dps} °/s off after 3 s");
    }
}

#[test]
fn first_rest_tracking_learns_once_and_removes_only_the_excess() {
    // BiasTracking::FirstRest: the bias (here 5, −5, −1 °/s) is learnt in the first rest and
    // held after it; the output keeps up to leave_rad_s (2 °/s) of it per axis for the
    // orientation filter behind, so x and y come out at ±2 °/s and z (within reach) keeps all
    // of its −1 °/s.
    let leave = 2.0 * DEG;
    let mut p = ModulePipeline::new(PipelineConfig {
        bias_tracking: BiasTracking::FirstRest {
            tau_s: 5.0,
            leave_rad_s: leave,
        },
        ..PipelineConfig::default()
    });
    let mut rng = Rng(5);
    let mut k = 0u64;
    for _ in 0..400 {
        p.process_sample(&still_sample(&mut rng, k)).unwrap();
        k += 1;
    }
    let learnt = p.bias_rad_s();
    for i in 0..3 {
        let err_dps = (learnt[i] - BIAS_RAD_S[i]) / DEG;
        assert!(
            err_dps.abs() < 0.1,
            "axis {i}: {err_dps} °/s off after the first rest"
        );
    }
    // Mean output over a further second at rest: the bias less what is removed.
    let mut mean = [0.0f32; 3];
    let n = 100;
    for _ in 0..n {
        let out = p.process_sample(&still_sample(&mut rng, k)).unwrap();
        k += 1;
        for i in 0..3 {
            mean[i] += out.gyr_rad_s[i] / n as f32;
        }
    }
    let expected = [leave, -leave, -DEG];
    for i in 0..3 {
        let err_dps = (mean[i] - expected[i]) / DEG;
        assert!(
            err_dps.abs() < 0.1,
            "axis {i}: output {} °/s",
            mean[i] / DEG
        );
    }
    // A motion ends the first rest; a second rest with another bias learns nothing.
    let learnt = p.bias_rad_s();
    for j in 0..300u64 {
        let w = 0.5 * (j as f32 * 0.05).sin();
        p.process_sample(&sample(k * 10_000, [w, w, 0.0], [0.0, 0.0, G]))
            .unwrap();
        k += 1;
    }
    for _ in 0..500 {
        let mut s = still_sample(&mut rng, k);
        s.gyr_rad_s[0] += 1.0 * DEG;
        p.process_sample(&s).unwrap();
        k += 1;
    }
    assert!(p.at_rest(), "the second rest is recognised");
    assert_eq!(p.bias_rad_s(), learnt, "held after the first rest");
}

#[test]
fn a_bias_calibrated_in_this_run_is_not_pulled_toward_a_slow_yaw() {
    // 3 s still (calibrated over, the bias then measured in this run), then 12 s of a steady
    // 1 °/s turn about the vertical, which neither the gyro's deviation nor the accelerometer
    // can tell from a bias. A bias from elsewhere (a file) lets the tracker take the turn for
    // rest and learn it; a measured one bounds the rest mean to 0.2 °/s around it.
    let run = |measured: bool| {
        let mut p = ModulePipeline::new(PipelineConfig {
            gyr_axes_present: [true; 3],
            ..PipelineConfig::default()
        });
        let mut rng = Rng(11);
        let mut k = 0u64;
        if measured {
            p.start_calibration();
        } else {
            let mut c = imu_core::pipeline::Calibration::NONE;
            c.gyr_bias_rad_s = BIAS_RAD_S;
            p.set_calibration(&c);
        }
        while k < 300 {
            let mut s = still_sample(&mut rng, k);
            s.gyr_rad_s = rng.noisy(BIAS_RAD_S, GYR_STD);
            p.process_sample(&s).unwrap();
            k += 1;
        }
        if measured {
            p.finish_calibration(&Default::default()).unwrap().unwrap();
        }
        let mut rest_samples = 0;
        while k < 1500 {
            let mut s = still_sample(&mut rng, k);
            s.gyr_rad_s = rng.noisy(BIAS_RAD_S, GYR_STD);
            s.gyr_rad_s[2] += DEG;
            let out = p.process_sample(&s).unwrap();
            rest_samples += usize::from(out.flags.contains(SampleFlags::AT_REST));
            k += 1;
        }
        ((p.bias_rad_s()[2] - BIAS_RAD_S[2]) / DEG, rest_samples)
    };
    let (learnt_deg_s, rest) = run(false);
    assert!(
        rest > 800 && learnt_deg_s > 0.5,
        "from a file: {learnt_deg_s} °/s, {rest} at rest"
    );
    // (The rest of the calibration goes on until the running mean, τ = 0.5 s, is 0.2 °/s off:
    // 0.11 s into the turn.)
    let (learnt_deg_s, rest) = run(true);
    assert!(
        rest < 15 && learnt_deg_s.abs() < 0.05,
        "measured: {learnt_deg_s} °/s learnt, {rest} samples at rest"
    );
}
