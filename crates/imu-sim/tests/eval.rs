//! The evaluation harness: every scenario runs through the pipeline and tracker, numbers are
//! reproducible for a fixed seed, and the thesis experiments come out in the thesis's range.

use imu_sim::eval::{Method, evaluate};
use imu_sim::{Scenario, scenario_names};

#[test]
fn every_scenario_evaluates_reproducibly() {
    for name in scenario_names() {
        let sc = Scenario::by_name(name, 1).unwrap();
        if sc.quantities.is_empty() {
            continue;
        }
        for m in [Method::Thesis, Method::Best] {
            let a = evaluate(&sc, 1, m).unwrap();
            assert!(
                a.rmse_deg.is_finite() && a.max_deg >= a.rmse_deg,
                "{name} {m:?}: {a:?}"
            );
            for q in &a.quantities {
                assert!(q.samples > 100, "{name} {}: {} samples", q.label, q.samples);
                assert_eq!(q.est_deg.len(), sc.table_times_s.len());
            }
            if name == "fanuc-exp1" {
                let b = evaluate(&sc, 1, m).unwrap();
                assert_eq!(a, b, "same seed, same numbers");
                let c = evaluate(&sc, 2, m).unwrap();
                assert_ne!(a.rmse_deg, c.rmse_deg, "another seed, other noise");
            }
        }
    }
}

#[test]
fn planar_thesis_experiments_track_within_a_few_degrees() {
    // The thesis reports errors up to about 3° in exp. 1–5; the simulated hardware has the same
    // noise, so the thesis's procedure must stay inside that at every table time stamp. (The
    // "best" method's accuracy is what `imu-cli eval` reports; here it only has to stay sane.)
    for n in 1..=5 {
        let sc = Scenario::by_name(&format!("fanuc-exp{n}"), 1).unwrap();
        let best = evaluate(&sc, 1, Method::Best).unwrap();
        assert!(best.max_deg < 20.0, "exp {n} best: max {}", best.max_deg);
        for m in [Method::Thesis] {
            let r = evaluate(&sc, 1, m).unwrap();
            assert!(r.max_deg < 3.0, "exp {n} {m:?}: max {}", r.max_deg);
            for q in &r.quantities {
                for (e, t) in q.est_deg.iter().zip(&q.true_deg) {
                    assert!((e - t).abs() < 2.0, "exp {n} {m:?} {}: {e} vs {t}", q.label);
                }
            }
        }
    }
}

#[test]
fn best_method_stays_near_the_accuracy_targets() {
    // Issue 5's targets (seed 1): joint RMSE ≤ 0.3° in exp. 1–5, Euler RMSE ≤ 1° in exp. 6–7.
    // `imu-cli eval` reports the exact numbers; this guard has a margin so that small changes in
    // the core do not trip it, while a broken method (errors of degrees) does.
    for n in 1..=7 {
        let sc = Scenario::by_name(&format!("fanuc-exp{n}"), 1).unwrap();
        let r = evaluate(&sc, 1, Method::Best).unwrap();
        let limit = if n <= 5 { 0.5 } else { 1.5 };
        assert!(
            r.rmse_deg < limit,
            "exp {n}: best RMSE {:.3}° (limit {limit}°)",
            r.rmse_deg
        );
    }
}

#[test]
fn a_start_rest_with_a_spike_pair_still_calibrates() {
    // chain5 seed 8: link_e's start rest holds two ±100 °/s spikes that its median cannot
    // remove (the calibration's y standard deviation was 0.11 rad/s, over the 0.05 limit, and
    // the whole evaluation stopped). The calibrator leaves such isolated readings out.
    let sc = Scenario::by_name("chain5", 8).unwrap();
    for m in [Method::Thesis, Method::Best] {
        let r = evaluate(&sc, 8, m).unwrap_or_else(|e| panic!("{m:?}: {e}"));
        assert!(r.rmse_deg < 3.0, "{m:?}: {r:?}");
    }
}

#[test]
fn the_slow_start_of_a_motion_is_not_learnt_as_bias() {
    // imu9-random seed 6: the gimbal starts from rest at under 1.5 °/s for about a second. The
    // orientation filter's own rest test took that for rest, and its rest bias update moved the
    // bias by 0.3 °/s in one block (best 2.25° RMSE, worse than the thesis's 1.60°); behind the
    // pipeline the filter rests only when the pipeline's detector agrees (0.72°).
    let sc = Scenario::by_name("imu9-random", 6).unwrap();
    let best = evaluate(&sc, 6, Method::Best).unwrap();
    let thesis = evaluate(&sc, 6, Method::Thesis).unwrap();
    assert!(
        best.rmse_deg < 1.2 && best.rmse_deg < thesis.rmse_deg,
        "best {:.3}°, thesis {:.3}°",
        best.rmse_deg,
        thesis.rmse_deg
    );
}

#[test]
fn a_rotation_from_start_is_taken_from_the_pose_before_the_motion() {
    // The 9-axis gimbal: the filter's heading starts from one magnetometer reading and settles
    // over the start rest. Taken from the estimate's first output, the start pose put that
    // reading's noise into every later yaw (imu9-tumble seed 4: 1.29° of yaw at the end of the
    // rest; imu9-random seed 8: best 1.14° RMSE). From the pose before the motion, both
    // methods read zero when the motion begins.
    let sc = Scenario::by_name("imu9-tumble", 4).unwrap();
    assert!((sc.table_times_s[0] - sc.rest_s).abs() < 1e-9);
    for method in [Method::Best, Method::Thesis] {
        let r = evaluate(&sc, 4, method).unwrap();
        for q in &r.quantities {
            assert!(
                q.est_deg[0].abs() < 0.05,
                "{method:?} {} at the motion's start: {:.3}°",
                q.label,
                q.est_deg[0]
            );
        }
    }
    let sc = Scenario::by_name("imu9-random", 8).unwrap();
    let best = evaluate(&sc, 8, Method::Best).unwrap();
    assert!(
        best.rmse_deg < 0.6,
        "imu9-random seed 8: best {:.3}°",
        best.rmse_deg
    );
}
