//! ModulePipeline end to end: raw and SI paths, calibration, spikes, saturation, invalid
//! values, bias tracking, stale/gap handling, time unwrapping.

#![allow(clippy::needless_range_loop)] // per-axis index arithmetic

mod sig_common;

use imu_core::SampleFlags;
use imu_core::kalman::GyroBiasKfParams;
use imu_core::pipeline::{
    BiasTracking, GyroModel, ModulePipeline, PipelineConfig, PipelineError, TimeUnwrapper,
};
use imu_core::rest::CalibrationCriteria;
use imu_core::sensor::{Lis331dlh, Lpr503al};
use imu_proto::{GyroRaw, ModuleId, ModuleRecord, RecordFlags};
use sig_common::{Rng, sample as si};

const F_REST: [f32; 3] = [0.0, 0.0, 9.806_65];

/// A raw record the thesis module would send for the given SI truth.
fn record(t_us: u32, seq: u8, gyr: [f32; 3], acc: [f32; 3]) -> ModuleRecord {
    let mut r = ModuleRecord::empty(ModuleId::new(3).unwrap(), t_us);
    r.sample_seq = seq;
    r.acc = Some(Lis331dlh::default().to_raw(acc));
    r.gyro = Some(GyroRaw::Adc2(Lpr503al::default().to_raw(gyr)));
    r
}

#[test]
fn raw_path_calibrates_and_removes_bias() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut rng = Rng(11);
    let bias = [0.02f32, -0.015, 0.0];
    let lsb = Lpr503al::default().lsb_rad_s();
    let mut unwrap = TimeUnwrapper::new();
    p.start_calibration();
    // Sample k of the still module: noise of about one ADC count dithers the quantisation so
    // the mean resolves the bias.
    let mut seq = 0u8;
    let mut still = |k: u32| {
        let g = [
            bias[0] + lsb * rng.normal(),
            bias[1] + lsb * rng.normal(),
            0.0,
        ];
        let rec = record(k * 10_000, seq, g, F_REST);
        seq = seq.wrapping_add(1);
        rec
    };
    for k in 0..500u32 {
        let rec = still(k);
        let out = p.process_record(&rec, unwrap.unwrap(rec.t_us)).unwrap();
        assert!(out.gyr_rad_s[2].is_nan(), "LPR503AL has no z");
        assert!(!out.flags.contains(SampleFlags::INVALID_VALUE));
        // Noise of a count or so is not a spike, even where the median replaces the sample.
        assert!(!out.flags.contains(SampleFlags::SPIKE_REMOVED));
    }
    let cal = p
        .finish_calibration(&CalibrationCriteria::default())
        .expect("collection was started")
        .expect("still period accepted");
    assert_eq!(cal.samples, 500);
    for i in 0..2 {
        assert!(
            (cal.gyr_bias_rad_s[i] - bias[i]).abs() < 0.2 * lsb,
            "axis {i}: {} vs {}",
            cal.gyr_bias_rad_s[i],
            bias[i]
        );
    }
    assert_eq!(p.calibration().gyr_bias_rad_s[0], cal.gyr_bias_rad_s[0]);
    // After calibration, the clean rate at rest averages ~0.
    let mut sum = [0.0f32; 2];
    for k in 500..700u32 {
        let rec = still(k);
        let out = p.process_record(&rec, unwrap.unwrap(rec.t_us)).unwrap();
        sum[0] += out.gyr_rad_s[0];
        sum[1] += out.gyr_rad_s[1];
    }
    assert!((sum[0] / 200.0).abs() < 0.2 * lsb && (sum[1] / 200.0).abs() < 0.2 * lsb);
    assert!(p.at_rest());
}

#[test]
fn spike_is_removed_and_flagged() {
    spike_removed_with(PipelineConfig::default());
    spike_removed_with(PipelineConfig::thesis());
    spike_removed_with(PipelineConfig {
        gyro_spike_gate_rad_s: Some(0.35),
        ..PipelineConfig::thesis()
    });
}

fn spike_removed_with(config: PipelineConfig) {
    let mut p = ModulePipeline::new(config);
    let mut last = None;
    for k in 0..200u64 {
        let mut g = [0.001, -0.002, 0.0005];
        if k == 150 {
            g[0] = 100f32.to_radians();
        }
        let out = p.process_sample(&si(k * 10_000, g, F_REST)).unwrap();
        if k == 150 {
            assert!(out.flags.contains(SampleFlags::SPIKE_REMOVED));
            assert!((out.gyr_rad_s[0] - 0.001).abs() < 1e-6);
        }
        last = Some(out);
    }
    let last = last.unwrap();
    assert!(!last.flags.contains(SampleFlags::SPIKE_REMOVED));
    if config.gyro_spike_gate_rad_s.is_some() && config.bias_tracking == BiasTracking::Off {
        // With the gate, ordinary samples pass unchanged (no median lag).
        assert_eq!(last.gyr_rad_s[0], 0.001);
    }
    // The KF never saw the spike: the angle is ~0.001 rad/s × 2 s.
    assert!(p.gyro_kf_angle_rad()[0].abs() < 0.005);
}

#[test]
fn saturation_is_flagged_and_breaks_rest() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    for k in 0..300u32 {
        p.process_record(
            &record(k * 10_000, k as u8, [0.0; 3], F_REST),
            u64::from(k) * 10_000,
        )
        .unwrap();
    }
    assert!(p.at_rest());
    // +3 g on x saturates the ±2 g accelerometer; 200 °/s saturates the 1x gyro.
    let rec = record(
        3_000_000,
        44,
        [200f32.to_radians(), 0.0, 0.0],
        [30.0, 0.0, 9.8],
    );
    let out = p.process_record(&rec, 3_000_000).unwrap();
    assert!(out.flags.contains(SampleFlags::ACC_SATURATED));
    assert!(out.flags.contains(SampleFlags::GYR_SATURATED));
    assert!(!out.flags.contains(SampleFlags::AT_REST));
}

#[test]
fn nan_and_inf_inputs_are_flagged_and_do_not_corrupt_state() {
    let config = PipelineConfig {
        bias_tracking: BiasTracking::Off,
        median_gyro: false,
        ..PipelineConfig::default()
    };
    let mut a = ModulePipeline::new(config);
    let mut b = ModulePipeline::new(config);
    let mut rng = Rng(5);
    for k in 0..400u64 {
        let g = [0.3 + 0.01 * rng.normal(), -0.1, 0.05];
        let acc = [0.1, 0.2, 9.8 + 0.02 * rng.normal()];
        let t = k * 10_000;
        if k % 37 == 5 {
            // Bad values on some axes: flagged, axis NaN, nothing else disturbed.
            let bad = si(
                t,
                [f32::NAN, -0.1, f32::INFINITY],
                [0.1, f32::NEG_INFINITY, 9.8],
            );
            let out = a.process_sample(&bad).unwrap();
            assert!(out.flags.contains(SampleFlags::INVALID_VALUE));
            assert!(out.gyr_rad_s[0].is_nan() && out.gyr_rad_s[2].is_nan());
            assert!(out.acc_m_s2[1].is_nan());
            assert_eq!(out.gyr_rad_s[1], -0.1);
            continue;
        }
        let oa = a.process_sample(&si(t, g, acc)).unwrap();
        let ob = b.process_sample(&si(t, g, acc)).unwrap();
        assert_eq!(oa.gyr_rad_s, ob.gyr_rad_s);
        assert!(!oa.flags.contains(SampleFlags::INVALID_VALUE));
    }
    // The KF state only differs by the skipped updates (a few in 400), never becomes NaN.
    let (ta, tb) = (a.gyro_kf_angle_rad(), b.gyro_kf_angle_rad());
    for i in 0..3 {
        assert!(ta[i].is_finite() && a.gyro_kf_rate_rad_s()[i].is_finite());
        assert!(
            (ta[i] - tb[i]).abs() < 0.01,
            "axis {i}: {} vs {}",
            ta[i],
            tb[i]
        );
    }
    // An entirely absent gyro (all NaN, e.g. an accelerometer-only row) is not "invalid".
    let out = a
        .process_sample(&si(4_000_000, [f32::NAN; 3], F_REST))
        .unwrap();
    assert!(!out.flags.contains(SampleFlags::INVALID_VALUE));
}

#[test]
fn constant_rate_gives_kf_angle_ramp() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    for k in 0..=1000u64 {
        p.process_sample(&si(k * 10_000, [0.5, -0.25, 0.0], F_REST))
            .unwrap();
    }
    // 10 s; with P0 = 0 the rate estimate needs a few tens of samples to reach the input.
    let angle = p.gyro_kf_angle_rad();
    assert!((angle[0] - 5.0).abs() < 0.1, "{angle:?}");
    assert!((angle[1] + 2.5).abs() < 0.05, "{angle:?}");
    assert!((p.gyro_kf_rate_rad_s()[0] - 0.5).abs() < 1e-3);
    // The raw rectangular baseline integrates the (median-delayed) rate exactly.
    let raw = p.raw_angle_rad();
    assert!((raw[0] - 5.0).abs() < 1e-3, "{raw:?}");
    assert!(raw[2].abs() < 1e-6);
}

fn run_bias_step(tracking: BiasTracking, settle_s: f32) -> (ModulePipeline, u64) {
    let mut p = ModulePipeline::new(PipelineConfig {
        bias_tracking: tracking,
        ..PipelineConfig::default()
    });
    let mut k = 0u64;
    // At rest with zero bias until the tracker has settled.
    while (k as f32) * 0.01 < settle_s {
        p.process_sample(&si(k * 10_000, [0.0; 3], F_REST)).unwrap();
        k += 1;
    }
    assert!(p.at_rest());
    (p, k)
}

#[test]
fn low_pass_bias_step_tracked_within_three_tau() {
    let tau_s = 2.0;
    let (mut p, mut k) = run_bias_step(BiasTracking::LowPass { tau_s }, 3.0);
    let step = 0.01f32; // below the rest threshold (2 °/s), so rest is kept
    let n = (3.0 * tau_s / 0.01) as u64 + 1;
    let mut updated = 0;
    for _ in 0..n {
        let out = p
            .process_sample(&si(k * 10_000, [step, 0.0, -step], F_REST))
            .unwrap();
        if out.flags.contains(SampleFlags::BIAS_UPDATED) {
            updated += 1;
        }
        k += 1;
    }
    assert_eq!(updated, n);
    let b = p.bias_rad_s();
    assert!((step - b[0]) / step < 0.05, "bias {b:?} after 3τ");
    assert!((step + b[2]) / step < 0.05, "bias {b:?} after 3τ");
    assert!((step - b[0]) / step > 0.03, "a low-pass, not a jump: {b:?}");
}

#[test]
fn kalman_bias_step_tracked_within_documented_time() {
    let params = GyroBiasKfParams::default();
    let tau_s = params.bias_time_constant_s(0.01);
    let (mut p, mut k) = run_bias_step(BiasTracking::Kalman(params), 10.0 * tau_s + 2.0);
    let step = 0.01f32;
    let n = (3.5 * tau_s / 0.01).ceil() as u64;
    for _ in 0..n {
        p.process_sample(&si(k * 10_000, [step, 0.0, 0.0], F_REST))
            .unwrap();
        k += 1;
    }
    let b = p.bias_rad_s();
    assert!(
        ((step - b[0]) / step).abs() < 0.05,
        "bias {b:?} after 3.5τ = {} s",
        3.5 * tau_s
    );
    // The clean output is back near zero.
    let out = p
        .process_sample(&si(k * 10_000, [step, 0.0, 0.0], F_REST))
        .unwrap();
    assert!(out.gyr_rad_s[0].abs() < 0.05 * step);
}

#[test]
fn stale_and_gaps_are_flagged() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let first = p
        .process_record(&record(0, 0, [0.1, 0.0, 0.0], F_REST), 0)
        .unwrap();
    let second = p
        .process_record(&record(10_000, 1, [0.1, 0.0, 0.0], F_REST), 10_000)
        .unwrap();
    assert!(!second.flags.contains(SampleFlags::GAP_BEFORE));
    let before = format!("{:?}", p.gyro_kf());
    let mut stale = record(20_000, 1, [5.0, 5.0, 0.0], F_REST);
    stale.flags = RecordFlags(RecordFlags::STALE);
    let out = p.process_record(&stale, 20_000).unwrap();
    assert!(out.flags.contains(SampleFlags::STALE));
    assert_eq!(out.t_us, 20_000);
    assert_eq!(
        format!("{:?}", out.gyr_rad_s),
        format!("{:?}", second.gyr_rad_s)
    );
    assert_eq!(
        format!("{:?}", p.gyro_kf()),
        before,
        "stale samples change no state"
    );
    // Sequence 1 → 5: samples were lost.
    let out = p
        .process_record(&record(30_000, 5, [0.1, 0.0, 0.0], F_REST), 30_000)
        .unwrap();
    assert!(out.flags.contains(SampleFlags::GAP_BEFORE));
    let mut over = record(40_000, 6, [0.1, 0.0, 0.0], F_REST);
    over.flags = RecordFlags(RecordFlags::OVERRUN);
    assert!(
        p.process_record(&over, 40_000)
            .unwrap()
            .flags
            .contains(SampleFlags::GAP_BEFORE)
    );
    let _ = first;
}

#[test]
fn gyro_model_mismatch_is_an_error() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut rec = record(0, 0, [0.0; 3], F_REST);
    rec.gyro = Some(GyroRaw::Digital3([1, 2, 3]));
    let e = p.process_record(&rec, 0).unwrap_err();
    assert!(matches!(e, PipelineError::GyroModelMismatch { .. }));
    assert!(e.to_string().contains("Digital3"));
    assert!(matches!(p.config().gyro_model, GyroModel::Lpr503al(_)));
}

#[test]
fn master_clock_wrap_keeps_dt() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    let mut u = TimeUnwrapper::new();
    let start = u32::MAX - 50_000;
    for k in 0..20u32 {
        let t = start.wrapping_add(k * 10_000);
        let t64 = u.unwrap(t);
        assert_eq!(t64, u64::from(start) + u64::from(k) * 10_000);
        p.process_record(&record(t, k as u8, [1.0, 0.0, 0.0], F_REST), t64)
            .unwrap();
    }
    // 19 steps of 10 ms at 1 rad/s (minus the P0 = 0 start-up lag): under 0.19 rad, not huge.
    let a = p.gyro_kf_angle_rad()[0];
    assert!(a > 0.0 && a < 0.19, "{a}");
}

#[test]
fn two_axis_gyro_csv_is_not_flagged_but_a_later_dropout_is() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    for k in 0..50u64 {
        let out = p
            .process_sample(&si(k * 10_000, [0.1, 0.2, f32::NAN], F_REST))
            .unwrap();
        assert!(!out.flags.contains(SampleFlags::INVALID_VALUE), "k {k}");
        assert!(out.gyr_rad_s[2].is_nan());
    }
    assert!(
        p.gyro_kf_angle_rad()[2].is_nan(),
        "z never measured: unknown"
    );
    // y has delivered values; a NaN on it now is a dropout.
    let out = p
        .process_sample(&si(500_000, [0.1, f32::NAN, f32::NAN], F_REST))
        .unwrap();
    assert!(out.flags.contains(SampleFlags::INVALID_VALUE));
    assert!(out.gyr_rad_s[1].is_nan() && out.gyr_rad_s[0].is_finite());
}

#[test]
fn config_validation_names_the_field() {
    assert!(PipelineConfig::default().validate().is_ok());
    assert!(PipelineConfig::thesis().validate().is_ok());
    let lpr = Lpr503al {
        adc_bits: 0,
        ..Lpr503al::default()
    };
    let c = PipelineConfig {
        gyro_model: GyroModel::Lpr503al(lpr),
        ..PipelineConfig::default()
    };
    let e = ModulePipeline::try_new(c).unwrap_err();
    assert_eq!(e.field, "gyro_model.Lpr503al.adc_bits");
    assert!(e.to_string().contains("1..=16"), "{e}");
    let c = PipelineConfig {
        bias_tracking: BiasTracking::LowPass { tau_s: f32::NAN },
        ..PipelineConfig::default()
    };
    assert_eq!(
        c.validate().unwrap_err().field,
        "bias_tracking.LowPass.tau_s"
    );
    // new() still never panics on it, and samples stay finite.
    let mut p = ModulePipeline::new(c);
    for k in 0..300u64 {
        let out = p
            .process_sample(&si(k * 10_000, [0.01, 0.0, 0.0], F_REST))
            .unwrap();
        assert!(out.gyr_rad_s[0].is_finite());
    }
}

mod never_panics {
    use super::*;
    use proptest::prelude::*;

    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            4 => -50f32..50.0,
            1 => Just(f32::NAN),
            1 => Just(f32::INFINITY),
            1 => Just(f32::NEG_INFINITY),
            1 => Just(f32::MAX),
            1 => any::<f32>(),
        ]
    }

    fn any_config() -> impl Strategy<Value = PipelineConfig> {
        (
            any::<bool>(),
            any::<bool>(),
            prop_oneof![Just(None), Just(Some(0.35f32)), Just(Some(-1.0))],
            0u8..4,
        )
            .prop_map(|(median_gyro, acc_kf, gate, tracking)| PipelineConfig {
                median_gyro,
                gyro_spike_gate_rad_s: gate,
                acc_kf: acc_kf.then(Default::default),
                bias_tracking: match tracking {
                    0 => BiasTracking::Off,
                    1 => BiasTracking::LowPass { tau_s: 1.0 },
                    2 => BiasTracking::LowPass { tau_s: -3.0 },
                    _ => BiasTracking::Kalman(GyroBiasKfParams::default()),
                },
                ..PipelineConfig::default()
            })
    }

    proptest! {
        /// Arbitrary SI samples (NaN, ±inf, huge values, repeated and jumping times) never
        /// panic, never put an infinity in the output, and leave the filter state finite.
        #[test]
        fn arbitrary_samples(
            config in any_config(),
            steps in prop::collection::vec(
                (0u64..200_000, prop::array::uniform3(any_f32()), prop::array::uniform3(any_f32())),
                1..80,
            ),
        ) {
            let mut p = ModulePipeline::new(config);
            let mut t = 0u64;
            for (dt_us, g, a) in steps {
                t += dt_us;
                let out = p.process_sample(&si(t, g, a)).unwrap();
                prop_assert!(out.gyr_rad_s.iter().all(|v| !v.is_infinite()));
                prop_assert!(out.acc_m_s2.iter().all(|v| !v.is_infinite()));
                for i in 0..3 {
                    let kf = &p.gyro_kf()[i];
                    prop_assert!(kf.angle_rad().is_finite() && kf.rate_rad_s().is_finite());
                    prop_assert!(p.bias_rad_s()[i].is_finite());
                }
            }
            // Going back in time is an error, not a panic.
            if t > 0 {
                prop_assert!(p.process_sample(&si(t - 1, [0.0; 3], F_REST)).is_err());
            }
        }

        /// Arbitrary raw records never panic.
        #[test]
        fn arbitrary_records(
            words in prop::collection::vec((any::<[i16; 3]>(), any::<[u16; 2]>(), any::<u8>(), any::<u8>()), 1..60),
        ) {
            let mut p = ModulePipeline::new(PipelineConfig::default());
            for (k, (acc, adc, seq, flags)) in words.into_iter().enumerate() {
                let mut r = ModuleRecord::empty(ModuleId::new(0).unwrap(), k as u32 * 5_000);
                r.sample_seq = seq;
                r.flags = RecordFlags(flags);
                r.acc = Some(acc);
                r.gyro = Some(GyroRaw::Adc2(adc));
                let out = p.process_record(&r, k as u64 * 5_000).unwrap();
                prop_assert!(out.gyr_rad_s.iter().all(|v| !v.is_infinite()));
            }
        }
    }
}

#[test]
fn implausibly_large_values_are_invalid() {
    let mut p = ModulePipeline::new(PipelineConfig::default());
    p.process_sample(&si(0, [0.1, 0.0, 0.0], F_REST)).unwrap();
    let out = p
        .process_sample(&si(10_000, [f32::MAX, 0.0, 0.0], [0.0, 1e9, 9.8]))
        .unwrap();
    assert!(out.flags.contains(SampleFlags::INVALID_VALUE));
    assert!(out.gyr_rad_s[0].is_nan() && out.acc_m_s2[1].is_nan());
    for _ in 0..10 {
        p.process_sample(&si(20_000, [0.1, 0.0, 0.0], F_REST))
            .unwrap();
    }
    assert!(p.gyro_kf_angle_rad()[0].is_finite());
}
