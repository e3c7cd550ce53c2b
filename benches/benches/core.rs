//! imu-core benchmarks next to peer crates, all in one criterion run:
//! - `core/pipeline/*`: H2's per-module pipeline, ns per module-sample (throughput = samples).
//! - `core/filter/*`: each stage of it alone (sensor models, median, gyro KF, acc KF, bias KF,
//!   rest detector).
//! - `core/orientation6d/*`, `core/orientation9d/*`: H4's filter vs vqf-rs 0.3 (f64, its
//!   default), uf-ahrs 0.2 VQF (f32) and ahrs 0.8 Madgwick (f32), ns per update.
//! - `core/hinge_fit/12000_pairs`: the hinge-axis fit (`estimate_hinge_axes`) over the most
//!   pairs the replay's first pass keeps per hinge; ns per fit.
//! - `core/joint/ours`: H4's hinge joint estimator, ns per update.
//! - `core/chain_step/N_links` (`TrackerConfig::default()`, "best") and
//!   `core/chain_step/thesis_N_links` (`TrackerConfig::thesis()`): H3's Tracker on an N-segment
//!   hinge chain; one step = all N sensors updated, then all N − 1 joint angles read; ns per step.
//!
//! - `core/mag_fit/trimmed_20000`: one magnetometer fit (`calib::magnetic::fit_trimmed`, auto
//!   model) over 20 000 readings, what a live calibration attempt costs per sensor at
//!   `imu_io::session::MAG_ONLINE_READINGS_MAX`; time per fit.
//!
//! Data: `imu_benches::moving_samples` (1 kHz, motion + noise + spikes), generated before timing.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use imu_benches::{hinge_chain, moving_samples, raw_records};
use imu_core::ImuSample;
use imu_core::joint::{JointEstimator, JointKind as EstJointKind, JointParams};
use imu_core::kalman::{AccKf, AccKfParams, GyroBiasKf, GyroBiasKfParams, GyroKf, GyroKfParams};
use imu_core::median::Median3Axis;
use imu_core::orientation::{OriFilter, OriParams};
use imu_core::pipeline::{BiasTracking, ModulePipeline, PipelineConfig};
use imu_core::rest::{RestConfig, RestDetector};
use imu_core::sensor::{Lis331dlh, Lpr503al};
use imu_core::tracker::{Tracker, TrackerConfig};
use imu_proto::GyroRaw;

const RATE_HZ: f32 = 1000.0;
const N: usize = 1000;
const DT_S: f32 = 1.0 / RATE_HZ;

fn full_config() -> PipelineConfig {
    PipelineConfig {
        bias_tracking: BiasTracking::Kalman(GyroBiasKfParams::default()),
        acc_kf: Some(AccKfParams::default()),
        ..PipelineConfig::default()
    }
}

fn pipeline(c: &mut Criterion) {
    let samples = moving_samples(N, RATE_HZ, 0.0);
    let records = raw_records(&samples, 0);
    let mut g = c.benchmark_group("core/pipeline");
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function("1_module", |b| {
        b.iter_batched_ref(
            || ModulePipeline::new(PipelineConfig::default()),
            |p| {
                for s in &samples {
                    let _ = black_box(p.process_sample(black_box(s)));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("record", |b| {
        b.iter_batched_ref(
            || ModulePipeline::new(PipelineConfig::default()),
            |p| {
                for r in &records {
                    let _ = black_box(p.process_record(black_box(r), u64::from(r.t_us)));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("sample_full", |b| {
        b.iter_batched_ref(
            || ModulePipeline::new(full_config()),
            |p| {
                for s in &samples {
                    let _ = black_box(p.process_sample(black_box(s)));
                }
            },
            BatchSize::SmallInput,
        )
    });
    // 32 modules, one record each per time step (throughput: module-samples).
    let per_module = N / 32;
    let modules: Vec<Vec<ImuSample>> = (0..32)
        .map(|m| moving_samples(per_module, RATE_HZ, m as f32 * 0.37))
        .collect();
    g.throughput(Throughput::Elements((per_module * 32) as u64));
    g.bench_function("32_modules", |b| {
        b.iter_batched_ref(
            || vec![ModulePipeline::new(PipelineConfig::default()); 32],
            |ps| {
                for k in 0..per_module {
                    for (p, m) in ps.iter_mut().zip(&modules) {
                        let _ = black_box(p.process_sample(black_box(&m[k])));
                    }
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

fn filters(c: &mut Criterion) {
    let samples = moving_samples(N, RATE_HZ, 0.0);
    let mut g = c.benchmark_group("core/filter");
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function("median3_3axis", |b| {
        b.iter_batched_ref(
            Median3Axis::<3>::new,
            |m| {
                for s in &samples {
                    black_box(m.push(black_box(s.gyr_rad_s)));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("gyro_kf_1axis", |b| {
        b.iter_batched_ref(
            || GyroKf::new(GyroKfParams::default()),
            |kf| {
                for s in &samples {
                    black_box(kf.step(DT_S, black_box(s.gyr_rad_s[0])));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("acc_kf_1axis", |b| {
        b.iter_batched_ref(
            || AccKf::new(AccKfParams::default()),
            |kf| {
                for s in &samples {
                    black_box(kf.step(DT_S, black_box(s.acc_m_s2[0])));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("gyro_bias_kf_1axis", |b| {
        b.iter_batched_ref(
            || GyroBiasKf::new(GyroBiasKfParams::default()),
            |kf| {
                for (k, s) in samples.iter().enumerate() {
                    black_box(kf.step(DT_S, black_box(s.gyr_rad_s[0]), k % 2 == 0));
                }
            },
            BatchSize::SmallInput,
        )
    });
    let records = raw_records(&samples, 0);
    let words: Vec<[i16; 3]> = records.iter().filter_map(|r| r.acc).collect();
    let adc: Vec<[u16; 2]> = records
        .iter()
        .filter_map(|r| match r.gyro {
            Some(GyroRaw::Adc2(c)) => Some(c),
            _ => None,
        })
        .collect();
    let acc_model = Lis331dlh::default();
    g.bench_function("lis331dlh_to_si", |b| {
        b.iter(|| {
            for w in &words {
                black_box(acc_model.to_si(black_box(*w)));
            }
        })
    });
    let gyro_model = Lpr503al::default();
    g.throughput(Throughput::Elements(adc.len() as u64));
    g.bench_function("lpr503al_to_si", |b| {
        b.iter(|| {
            for c in &adc {
                black_box(gyro_model.to_si(black_box(*c)));
            }
        })
    });
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function("rest_detector", |b| {
        b.iter_batched_ref(
            || RestDetector::new(RestConfig::default()),
            |r| {
                for s in &samples {
                    black_box(r.update(DT_S, black_box(s.gyr_rad_s), s.acc_m_s2, true));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

fn orientation(c: &mut Criterion) {
    let samples = moving_samples(N, RATE_HZ, 0.0);
    let no_mag: Vec<ImuSample> = samples
        .iter()
        .map(|s| ImuSample {
            mag: [f32::NAN; 3],
            ..*s
        })
        .collect();
    let f64x3 = |v: [f32; 3]| v.map(f64::from);
    for (group, nine) in [("core/orientation6d", false), ("core/orientation9d", true)] {
        let mut g = c.benchmark_group(group);
        g.throughput(Throughput::Elements(N as u64));
        let params = if nine {
            OriParams::default()
        } else {
            OriParams::six_d()
        };
        let input = if nine { &samples } else { &no_mag };
        g.bench_function("ours", |b| {
            b.iter_batched_ref(
                || OriFilter::new(params),
                |f| {
                    for s in input {
                        black_box(f.update(black_box(s)));
                    }
                },
                BatchSize::SmallInput,
            )
        });
        g.bench_function("vqf-rs", |b| {
            b.iter_batched_ref(
                || vqf_rs::VQF::new(f64::from(DT_S), None, None, None),
                |f| {
                    for s in &samples {
                        let mag = nine.then(|| f64x3(s.mag));
                        f.update(f64x3(s.gyr_rad_s), f64x3(s.acc_m_s2), mag);
                        black_box(f.quat_6d());
                    }
                },
                BatchSize::SmallInput,
            )
        });
        g.bench_function("uf-ahrs-vqf", |b| {
            use uf_ahrs::Ahrs;
            b.iter_batched_ref(
                || {
                    uf_ahrs::Vqf::new(
                        std::time::Duration::from_micros(1000),
                        uf_ahrs::VqfParams::default(),
                    )
                },
                |f| {
                    for s in &samples {
                        let (gy, ac) = (s.gyr_rad_s.into(), s.acc_m_s2.into());
                        if nine {
                            black_box(f.update(gy, ac, s.mag.into()));
                        } else {
                            black_box(f.update_imu(gy, ac));
                        }
                    }
                },
                BatchSize::SmallInput,
            )
        });
        g.bench_function("ahrs-madgwick", |b| {
            use ahrs::Ahrs;
            b.iter_batched_ref(
                || ahrs::Madgwick::new(DT_S, 0.1f32),
                |f| {
                    for s in &samples {
                        let gy = nalgebra034::Vector3::from(s.gyr_rad_s);
                        let ac = nalgebra034::Vector3::from(s.acc_m_s2);
                        if nine {
                            let _ =
                                black_box(f.update(&gy, &ac, &nalgebra034::Vector3::from(s.mag)));
                        } else {
                            let _ = black_box(f.update_imu(&gy, &ac));
                        }
                    }
                },
                BatchSize::SmallInput,
            )
        });
        g.finish();
    }
}

fn joint(c: &mut Criterion) {
    // Two sensors' 6D orientations from our filter, then the joint estimator on them.
    let parent = moving_samples(N, RATE_HZ, 0.0);
    let child = moving_samples(N, RATE_HZ, 0.9);
    let mut fp = OriFilter::new(OriParams::six_d());
    let mut fc = OriFilter::new(OriParams::six_d());
    let quats: Vec<(u64, [f32; 4], [f32; 4])> = parent
        .iter()
        .zip(&child)
        .map(|(p, c)| (p.t_us, fp.update(p).quat_6d, fc.update(c).quat_6d))
        .collect();
    let params = JointParams::new(EstJointKind::Hinge {
        axis_parent: [0.0, 1.0, 0.0],
        axis_child: [0.0, 1.0, 0.0],
    });
    let mut g = c.benchmark_group("core/joint");
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function("ours", |b| {
        b.iter_batched_ref(
            || JointEstimator::new(params),
            |e| {
                for (t_us, qp, qc) in &quats {
                    black_box(e.update(*t_us, black_box(qp), qc));
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

fn chain_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("core/chain_step");
    for (prefix, cfg) in [
        ("", TrackerConfig::default()),
        ("thesis_", TrackerConfig::thesis()),
    ] {
        for links in [2usize, 6, 32] {
            let steps = if links == 32 { 200 } else { 500 };
            let spec = hinge_chain(links).expect("benchmark chain is valid");
            let data: Vec<Vec<ImuSample>> = (0..links)
                .map(|i| moving_samples(steps, RATE_HZ, i as f32 * 0.37))
                .collect();
            g.throughput(Throughput::Elements(steps as u64));
            g.bench_function(format!("{prefix}{links}_links"), |b| {
                b.iter_batched_ref(
                    || Tracker::new(&spec, &cfg).expect("tracker for the chain"),
                    |t| {
                        for k in 0..steps {
                            for (i, d) in data.iter().enumerate() {
                                let _ = black_box(t.update(i, black_box(&d[k])));
                            }
                            for j in 0..t.joint_count() {
                                black_box(t.joint_angles(j));
                            }
                        }
                    },
                    BatchSize::SmallInput,
                )
            });
        }
    }
    g.finish();
}

fn mag_fit(c: &mut Criterion) {
    use imu_core::calib::magnetic::{MagCriteria, MagModel, fit_trimmed};
    // A field of 45 µT seen from directions spread over the sphere (a golden-angle spiral),
    // through 20 µT / −15 µT / 10 µT of hard iron and a few per cent of soft iron, with noise.
    const READINGS: usize = 20_000;
    let mut noise = 0x2545_f491_u32;
    let mut next = move || {
        noise ^= noise << 13;
        noise ^= noise >> 17;
        noise ^= noise << 5;
        (noise as f32 / u32::MAX as f32 - 0.5) * 0.6
    };
    let readings: Vec<[f32; 3]> = (0..READINGS)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f32 + 0.5) / READINGS as f32;
            let r = (1.0 - z * z).sqrt();
            let phi = k as f32 * 2.399_963;
            let d = [r * phi.cos(), r * phi.sin(), z];
            [
                45.0 * (1.05 * d[0] + 0.02 * d[1]) + 20.0 + next(),
                45.0 * (0.02 * d[0] + 0.96 * d[1]) - 15.0 + next(),
                45.0 * d[2] + 10.0 + next(),
            ]
        })
        .collect();
    let criteria = MagCriteria::default();
    assert!(fit_trimmed(&readings, MagModel::Auto, &criteria).is_ok());
    let mut g = c.benchmark_group("core/mag_fit");
    g.bench_function("trimmed_20000", |b| {
        b.iter(|| black_box(fit_trimmed(black_box(&readings), MagModel::Auto, &criteria)))
    });
    g.finish();
}

fn hinge_fit(c: &mut Criterion) {
    use imu_core::calib::hinge::{GyroPair, HingeParams, HingeVerdict, estimate_hinge_axes};
    use nalgebra::{UnitQuaternion, Vector3};
    // The most pairs the replay's first pass keeps per hinge (imu-io's cap), from a hinge
    // about the parent's z: the parent moves as `moving_samples` (its rates and specific
    // forces), the joint turns θ(t) = 0.8·sin(1.3 t), the child sensor sits at a fixed rotation
    // to the joint's frame. Rates and specific forces in each sensor's own frame.
    const PAIRS: usize = 12_000;
    let parent = moving_samples(PAIRS, 100.0, 0.4);
    let axis = Vector3::z_axis();
    let mount = UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1);
    let pairs: Vec<GyroPair> = parent
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let t_s = k as f32 / 100.0;
            let (theta, theta_dot) = (0.8 * (1.3 * t_s).sin(), 0.8 * 1.3 * (1.3 * t_s).cos());
            // Child sensor → parent sensor.
            let r = UnitQuaternion::from_axis_angle(&axis, theta) * mount;
            let w1 = Vector3::from(p.gyr_rad_s);
            let w2 = r.inverse() * (w1 + axis.into_inner() * theta_dot);
            let a2 = r.inverse() * Vector3::from(p.acc_m_s2);
            GyroPair::rates(p.gyr_rad_s, w2.into()).with_acc(p.acc_m_s2, a2.into())
        })
        .collect();
    let params = HingeParams::default();
    let fit = estimate_hinge_axes(&pairs, &params).expect("hinge fit");
    let off_deg = Vector3::from(fit.axis_parent).angle(&axis).to_degrees();
    assert!(
        fit.verdict == HingeVerdict::Reliable && off_deg.min(180.0 - off_deg) < 1.0,
        "the benchmark's hinge is found: {fit:?}"
    );
    let mut g = c.benchmark_group("core/hinge_fit");
    g.bench_function("12000_pairs", |b| {
        b.iter(|| black_box(estimate_hinge_axes(black_box(&pairs), &params)))
    });
    g.finish();
}

criterion_group!(
    benches,
    pipeline,
    filters,
    orientation,
    joint,
    chain_step,
    mag_fit,
    hinge_fit
);
criterion_main!(benches);
