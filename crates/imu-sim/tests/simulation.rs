//! The simulation as a whole: reproducible, decodes back to the truth within the sensor's
//! resolution when errors are off, and shows the modelled defects when they are on.

use imu_core::sensor::Lpr503Output;
use imu_proto::GyroRaw;
use imu_sim::scenario::TimingSpec;
use imu_sim::sensors::{ErrorSpec, GyroHardware};
use imu_sim::{Day, Scenario, SimOptions, Simulation};
use nalgebra::UnitQuaternion;

fn ideal(mut sc: Scenario) -> Scenario {
    sc.timing = TimingSpec::ideal(sc.timing.odr_hz);
    for s in &mut sc.sensors {
        s.hardware.errors = ErrorSpec::ideal();
        s.placement.misalignment = UnitQuaternion::identity();
    }
    sc
}

#[test]
fn same_seed_same_output_other_seed_other_output() {
    let sc = Scenario::by_name("fanuc-exp4", 5).unwrap();
    let opts = SimOptions {
        seed: 11,
        duration_s: Some(3.0),
        day: Day::Experiment,
    };
    // Records and truth (the SI samples hold NaN for the absent z axis, which never compares
    // equal, so they are compared bit for bit).
    let key = |s: imu_sim::SimSample| {
        let bits: Vec<u32> =
            s.si.acc_m_s2
                .iter()
                .chain(&s.si.gyr_rad_s)
                .map(|v| v.to_bits())
                .collect();
        (s.record, s.truth, bits)
    };
    let a: Vec<_> = Simulation::new(&sc, opts).unwrap().map(key).collect();
    let b: Vec<_> = Simulation::new(&sc, opts).unwrap().map(key).collect();
    assert_eq!(a, b);
    let c: Vec<_> = Simulation::new(&sc, SimOptions { seed: 12, ..opts })
        .unwrap()
        .map(key)
        .collect();
    assert_ne!(a, c);
    assert!(a.len() > 500);
}

#[test]
fn ideal_sensors_decode_to_the_truth_within_one_lsb() {
    let sc = ideal(Scenario::by_name("fanuc-exp2", 0).unwrap());
    let lsb_gyr = 3.3 / 1024.0 / 8.3e-3 * core::f64::consts::PI / 180.0;
    let lsb_acc = 1e-3 * 9.80665;
    let mut n: usize = 0;
    for s in Simulation::new(&sc, SimOptions::default()).unwrap() {
        for i in 0..3 {
            assert!(
                (f64::from(s.si.acc_m_s2[i]) - s.truth.acc_m_s2[i]).abs() <= lsb_acc * 0.51 + 1e-6
            );
        }
        for i in 0..2 {
            assert!(
                (f64::from(s.si.gyr_rad_s[i]) - s.truth.gyr_rad_s[i]).abs()
                    <= lsb_gyr * 0.51 + 1e-6
            );
        }
        assert!(s.si.gyr_rad_s[2].is_nan(), "LPR503AL has no z axis");
        assert_eq!(s.t_master_us as f64, (s.truth.t_s * 1e6).round());
        n += 1;
    }
    // Ideal timing: exactly one sample per module per period.
    let expect = (sc.duration_s * sc.timing.odr_hz) as usize * sc.sensors.len();
    assert!(
        n.abs_diff(expect) <= sc.sensors.len() * 2,
        "{n} vs {expect}"
    );
}

#[test]
fn records_arrive_in_time_order_with_sequence_gaps_for_drops() {
    let mut sc = Scenario::by_name("fanuc-exp1", 0).unwrap();
    sc.timing.drop_probability = 0.05;
    let samples: Vec<_> = Simulation::new(&sc, SimOptions::default())
        .unwrap()
        .collect();
    assert!(
        samples
            .windows(2)
            .all(|w| w[0].t_master_us <= w[1].t_master_us)
    );
    let mut gaps = 0;
    for m in 0..sc.sensors.len() {
        let seqs: Vec<u8> = samples
            .iter()
            .filter(|s| s.sensor == m)
            .map(|s| s.record.sample_seq)
            .collect();
        gaps += seqs
            .windows(2)
            .filter(|w| w[1] != w[0].wrapping_add(1))
            .count();
    }
    let n = samples.len() as f64;
    assert!(
        gaps as f64 > n * 0.02 && (gaps as f64) < n * 0.09,
        "{gaps} gaps in {n} samples"
    );
}

#[test]
fn spikes_at_rest_and_day_offset() {
    let sc = Scenario::by_name("rest", 2).unwrap();
    let opts = SimOptions {
        seed: 4,
        duration_s: Some(30.0),
        day: Day::Calibration,
    };
    let cal: Vec<_> = Simulation::new(&sc, opts).unwrap().collect();
    let exp: Vec<_> = Simulation::new(
        &sc,
        SimOptions {
            day: Day::Experiment,
            ..opts
        },
    )
    .unwrap()
    .collect();
    // Spikes: readings ≈ 100 °/s away from the median.
    let spikes = cal
        .iter()
        .filter(|s| {
            s.si.gyr_rad_s[..2]
                .iter()
                .any(|w| w.abs().to_degrees() > 60.0)
        })
        .count();
    let n = cal.len();
    assert!(
        spikes > n / 500 && spikes < n / 100,
        "{spikes} spikes in {n}"
    );
    // Mean rate per axis, spikes excluded: the experiment day differs by the day offset.
    let mean = |v: &[imu_sim::SimSample], s: usize, a: usize| {
        let xs: Vec<f64> = v
            .iter()
            .filter(|x| x.sensor == s && x.si.gyr_rad_s[a].abs().to_degrees() < 30.0)
            .map(|x| f64::from(x.si.gyr_rad_s[a]))
            .collect();
        xs.iter().sum::<f64>() / xs.len() as f64
    };
    let sim = Simulation::new(&sc, opts).unwrap();
    for s in 0..2 {
        let off = sim.module_errors(s).unwrap().gyr_day_offset_rad_s;
        for a in 0..2 {
            let d = mean(&exp, s, a) - mean(&cal, s, a);
            // Random walk and noise on the mean of 3000 samples: < 0.02 °/s.
            assert!(
                (d - off[a]).abs().to_degrees() < 0.03,
                "sensor {s} axis {a}: {d} vs {}",
                off[a]
            );
        }
    }
}

#[test]
fn fast_motion_saturates_the_one_x_output() {
    let sc = Scenario::by_name("fanuc-fast", 0).unwrap();
    assert!(matches!(
        sc.sensors[0].hardware.gyro,
        GyroHardware::Lpr503al(Lpr503Output::X1)
    ));
    let sat = Simulation::new(&sc, SimOptions::default())
        .unwrap()
        .filter(|s| s.si.flags.contains(imu_core::SampleFlags::GYR_SATURATED))
        .count();
    assert!(sat > 5, "only {sat} saturated samples");
}

#[test]
fn nine_axis_modules_carry_a_magnetometer_and_three_gyro_axes() {
    let sc = Scenario::by_name("imu9-random", 0).unwrap();
    let s = Simulation::new(&sc, SimOptions::seconds(1.0))
        .unwrap()
        .next()
        .unwrap();
    assert!(matches!(s.record.gyro, Some(GyroRaw::Digital3(_))));
    assert!(s.record.mag.is_some());
    assert!(s.si.mag.iter().all(|m| m.is_finite()));
    assert!(s.si.gyr_rad_s.iter().all(|w| w.is_finite()));
}

#[test]
fn misalignment_is_two_degrees_and_in_the_truth() {
    let sc = Scenario::by_name("fanuc-exp1", 9).unwrap();
    let s = Simulation::new(&sc, SimOptions::seconds(0.1))
        .unwrap()
        .next()
        .unwrap();
    let p = &sc.sensors[s.sensor].placement;
    assert!((p.misalignment.angle().to_degrees() - 2.0).abs() < 1e-9);
    // The truth is the misaligned sensor; the segment frame is the nominal one.
    let quat = |q: [f64; 4]| {
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
    };
    let (q, seg) = (quat(s.truth.q_world_sensor), quat(s.truth.q_world_segment));
    assert!(((seg.inverse() * q).angle().to_degrees() - 2.0).abs() < 1e-6);
}

#[test]
fn high_pass_defect_makes_a_held_rate_decay() {
    // Defect A (SEED §2): with capacitor C1 in place the rate decays while the joint turns at a
    // constant rate; without it the rate holds.
    let mut sc = ideal(Scenario::by_name("fanuc-exp1", 0).unwrap());
    let table = imu_sim::trajectory::WaypointTable::new(
        &[(1.0, 0.0), (11.0, 5.0)],
        imu_sim::trajectory::Profile::Linear,
    )
    .unwrap();
    sc.chain.joints[4].motion = imu_sim::trajectory::JointMotion::Waypoints(table);
    sc.duration_s = 10.0;
    let rate_at = |sc: &Scenario, t: f64| {
        Simulation::new(sc, SimOptions::default())
            .unwrap()
            .filter(|s| s.sensor == 1 && s.truth.t_s > t)
            .map(|s| f64::from(s.si.gyr_rad_s[0]))
            .next()
            .unwrap()
    };
    let held = rate_at(&sc, 9.0);
    assert!((held - 0.5).abs() < 0.01, "no defect: {held} rad/s");
    for s in &mut sc.sensors {
        s.hardware.errors.gyr_high_pass_tau_s = Some(1.0);
    }
    let decayed = rate_at(&sc, 9.0);
    assert!(
        decayed.abs() < 0.01,
        "with the defect the 0.5 rad/s rate decays: {decayed}"
    );
}

#[test]
fn chain32_carries_32_modules_sampled_at_1_khz() {
    use imu_sim::scenario::{CHAIN32_MODULES, CHAIN32_ODR_HZ};
    let sc = Scenario::by_name("chain32", 1).unwrap();
    assert_eq!((CHAIN32_MODULES, CHAIN32_ODR_HZ), (32, 1000.0));
    assert_eq!(sc.sensors.len(), 32);
    assert_eq!(sc.timing.odr_hz, 1000.0);
    let mut ids: Vec<u8> = sc.sensors.iter().map(|s| s.module_id).collect();
    ids.sort_unstable();
    assert_eq!(
        ids,
        (0..32).collect::<Vec<u8>>(),
        "every network address once"
    );
    let spec = sc.chain_spec().unwrap();
    assert_eq!((spec.segment_count(), sc.joints.len()), (32, 31));
    assert!(sc.duration_s >= 10.0 && sc.duration_s <= 60.0);
    // Half a second: ~500 samples from every module, 1 ms apart on its own clock (0.5 % clock
    // spread, 1 in 2000 dropped), each with three gyro axes.
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); 32];
    for s in Simulation::new(&sc, SimOptions::seconds(0.5)).unwrap() {
        assert!(matches!(s.record.gyro, Some(GyroRaw::Digital3(_))));
        assert_eq!(usize::from(s.record.module.get()), s.sensor);
        times[s.sensor].push(s.truth.t_s);
    }
    for (m, t) in times.iter().enumerate() {
        assert!(
            (485..=515).contains(&t.len()),
            "module {m}: {} samples",
            t.len()
        );
        let mut dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        dt.sort_by(f64::total_cmp);
        let median = dt[dt.len() / 2];
        assert!(
            (median - 1e-3).abs() < 3e-5,
            "module {m}: median period {median} s"
        );
    }
    // After the rest every joint moves, and the tip turns faster than the base.
    let t = sc.rest_s + 5.0;
    assert!(!sc.chain.is_moving(sc.rest_s - 0.5) && sc.chain.is_moving(t));
    let peak = |sensor: usize| {
        (0..200)
            .map(|k| {
                let t = sc.rest_s + (sc.duration_s - sc.rest_s - 1.0) * f64::from(k) / 200.0;
                sc.chain
                    .sensor_at(&sc.sensors[sensor].placement, t)
                    .gyr_rad_s
                    .norm()
            })
            .fold(0.0, f64::max)
            .to_degrees()
    };
    let (base, tip) = (peak(0), peak(31));
    assert!(
        base > 5.0 && tip > base && tip < 500.0,
        "base {base} °/s, tip {tip} °/s"
    );
}
