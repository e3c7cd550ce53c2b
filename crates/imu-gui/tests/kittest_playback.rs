//! Headless: replay a recording at full speed to its end, seek back, pause; calibrate the bias
//! of resting modules and save the calibration file.

mod common;

use std::time::{Duration, Instant};

use common::{
    calibration_result, connect_replay, connect_sim, disconnect, drag_position_to, finish_at_end,
    harness, oldest_t_s, record_for, start_axis_calibration, start_calibration, step_until,
    stop_recording, temp_dir,
};
use egui_kittest::kittest::Queryable;
use imu_gui::backend::CalibrationState;

#[test]
fn recording_replays_at_full_speed_seeks_and_pauses() {
    let dir = temp_dir("playback");
    let rec = dir.join("short.mcap");

    // Make a recording with the simulator first (2 s of stream).
    let mut h = harness();
    connect_sim(&mut h, "fanuc-exp2", 10);
    record_for(&mut h, &rec, 2.0);
    stop_recording(&mut h);
    disconnect(&mut h);

    // Replay it at full speed: it reaches its end quickly.
    connect_replay(&mut h, &rec);
    h.get_by_label("full speed").click();
    step_until(&mut h, 60.0, "end of the recording", true, |a| a.ended);
    let end_t = h.state().store.latest_t_s;
    assert!(end_t > 1.5, "replayed only {end_t} s of a 2 s recording");
    assert!(h.state().store.samples_received > 100);

    let ends = h
        .state()
        .notices
        .iter()
        .filter(|n| n.text.contains("End of the recording"))
        .count();
    assert_eq!(ends, 1, "the end is announced once");

    // Seek back to 0.5 s at real time: history restarts there.
    h.state_mut().set_speed(imu_gui::Speed::Factor(1.0));
    h.state_mut().send_seek(0.5);
    step_until(&mut h, 60.0, "data after the seek", true, |a| {
        a.store
            .modules
            .iter()
            .any(|r| r.iter().next().is_some_and(|f| f.t_s >= 0.5 && f.t_s < 1.0))
    });

    // Pause: stream time stops advancing.
    h.get_by_label("Pause").click();
    h.step();
    std::thread::sleep(Duration::from_millis(300));
    for _ in 0..5 {
        h.step();
    }
    let paused_at = h.state().store.latest_t_s;
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(600) {
        h.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        (h.state().store.latest_t_s - paused_at).abs() < 1e-9,
        "time moved while paused"
    );
    h.get_by_label("Resume").click();
    step_until(&mut h, 30.0, "time to move again", true, |a| {
        a.store.latest_t_s > paused_at + 0.1
    });
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bias_calibration_at_rest_is_guided_and_saved() {
    let dir = temp_dir("calib");
    let out = dir.join("cal.toml");
    let mut h = harness();
    connect_sim(&mut h, "rest", 20);
    h.state_mut().set_speed(imu_gui::Speed::Max);
    h.state_mut().calibration.rest_s = 2.0;
    h.state_mut().calibration.save_path = out.display().to_string();
    h.step();
    h.get_by_label("Start calibration").click();
    let summary = calibration_result(&mut h);
    assert!(summary.iter().any(|l| l.contains("bias")), "{summary:?}");
    h.step();
    assert!(h.query_by_label_contains("Calibration applied").is_some());
    let (file, _) =
        imu_io::calibration::CalibrationFile::load(&out).expect("calibration file readable");
    assert!(!file.sensor.is_empty(), "no sensor calibrated");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn axis_calibration_from_a_single_axis_move_is_guided_and_saved() {
    let dir = temp_dir("axis-calib");
    let out = dir.join("axis.toml");
    let mut h = harness();
    // Thesis experiment 1: joint 5 turns 0 → −90 → 0°; module 2 sits on the wrist beyond it.
    connect_sim(&mut h, "fanuc-exp1", 0);
    step_until(&mut h, 60.0, "module 2", true, |a| {
        a.store.active_modules().contains(&2)
    });
    start_axis_calibration(&mut h, 2, 90.0, &out);
    // The guidance names the module and the angle.
    h.step();
    assert!(h.query_by_label_contains("Rotate module 2").is_some());
    finish_at_end(&mut h);
    let summary = calibration_result(&mut h);
    assert!(
        summary.iter().any(|l| l.contains("rotation axis")),
        "{summary:?}"
    );
    assert!(summary.iter().any(|l| l.contains("k = ")), "{summary:?}");
    println!("{}", summary.join("\n"));
    let (file, _) =
        imu_io::calibration::CalibrationFile::load(&out).expect("calibration file readable");
    let axis = file
        .sensor
        .values()
        .find_map(|s| s.move_axis)
        .expect("move_axis saved");
    let norm = axis.iter().map(|v| v * v).sum::<f32>().sqrt();
    assert!((norm - 1.0).abs() < 1e-3, "axis {axis:?} is not unit");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The simulated 9-axis gimbal (`imu9-random`, seed 5: readings spread 0.34, seed 1 only 0.24,
/// below the 0.25 a hard-iron fit needs) turns its module every way: the guided
/// magnetometer calibration fits the simulated hard iron (2 µT per axis), applies it to the
/// running session and saves it; a stream without motion is refused with the reason.
#[test]
fn magnetometer_calibration_is_guided_applied_and_saved() {
    let dir = temp_dir("mag-calib");
    let out = dir.join("mag.toml");
    let mut h = harness();
    h.state_mut().form.seed = 5;
    connect_sim(&mut h, "imu9-random", 1);
    h.state_mut().calibration.save_path = out.display().to_string();
    h.step();
    h.get_by_label("Magnetometer").click();
    h.step();
    start_calibration(&mut h);
    h.step();
    assert!(h.query_by_label_contains("figure eights").is_some());
    finish_at_end(&mut h);
    let summary = calibration_result(&mut h);
    println!("{}", summary.join("\n"));
    assert!(
        summary.iter().any(|l| l.contains("magnetometer hard")),
        "{summary:?}"
    );
    let (file, _) =
        imu_io::calibration::CalibrationFile::load(&out).expect("calibration file readable");
    let b = file
        .sensor
        .values()
        .find_map(|s| s.mag_hard_iron)
        .expect("mag_hard_iron saved");
    assert!(b.iter().all(|v| v.abs() < 8.0), "offset {b:?} µT");
    h.step();
    assert!(
        h.query_by_label_contains("iron (offset").is_some(),
        "the active-calibration list names it"
    );
    disconnect(&mut h);

    // At rest the readings do not move: refused, with the reason. (In real time: left at full
    // speed from the first part, the 60 s stream could end before the calibration starts.)
    h.state_mut().set_speed(imu_gui::Speed::Factor(1.0));
    connect_sim(&mut h, "rest", 1);
    h.get_by_label("Magnetometer").click();
    h.step();
    start_calibration(&mut h);
    finish_at_end(&mut h);
    step_until(&mut h, 60.0, "the refusal", true, |a| {
        matches!(a.calibration.state, CalibrationState::Failed { .. })
    });
    let CalibrationState::Failed { reason } = h.state().calibration.state.clone() else {
        unreachable!()
    };
    assert!(
        reason.contains("magnetometer") || reason.contains("Magnetometer"),
        "{reason}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A live source calibrates its magnetometers from the motion so far, as `imu-cli record` does
/// (`imu9-tumble`: a consumer-grade magnetometer turned every way; hard iron within 10–20 s,
/// refined after): the fit is listed with the active calibrations and, like one made in the
/// app, kept when a backward seek re-opens the simulator.
#[test]
fn live_source_calibrates_its_magnetometer_from_the_motion_so_far() {
    let mut h = harness();
    connect_sim(&mut h, "imu9-tumble", 1);
    h.state_mut().set_speed(imu_gui::Speed::Max);
    let live = |a: &imu_gui::GuiApp| {
        a.calibration
            .active
            .iter()
            .any(|l| l.contains("magnetometer of 'imu'") && l.contains("from the motion so far"))
    };
    step_until(
        &mut h,
        120.0,
        "the live magnetometer calibration",
        true,
        live,
    );
    println!("{}", h.state().calibration.active.join("\n"));
    step_until(&mut h, 120.0, "the end of the stream", true, |a| a.ended);
    h.step();
    // Seek back to 2 s: the simulator starts over, before any live fit could be made. (In
    // real time: at full speed the stream after the seek can run past 5 s and fill the
    // history before this thread looks, when other tests share the cores — 2 runs in 3 of
    // this test binary timed out that way.)
    h.state_mut().set_speed(imu_gui::Speed::Factor(1.0));
    h.state_mut().send_seek(2.0);
    step_until(&mut h, 60.0, "data after the seek", true, |a| {
        a.store
            .modules
            .iter()
            .any(|r| r.iter().next().is_some_and(|f| f.t_s >= 2.0 && f.t_s < 5.0))
    });
    for _ in 0..20 {
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        live(h.state()),
        "kept across the seek: {:?}",
        h.state().calibration.active
    );
    disconnect(&mut h);
}

/// Live axis calibration test: collection starts just before j5 starts to turn (6.6 s), so the
/// residual gyro bias integrates over little more than the move ...
const MOVE_START_S: f64 = 6.4;
/// ... and ends just after its −90° peak (8.06 s).
const PEAK_S: f64 = 8.1;

/// Runs thesis experiment 1 (joint j5 turns 0 → −90° from 6.6 to 8.06 s and back to 0 by 9.6 s;
/// module 2 on the wrist) paused: seeks to [`MOVE_START_S`], optionally starts an axis
/// calibration of module 2 there, seeks to [`PEAK_S`], finishes the calibration, then plays to
/// the end at full speed. Returns the app's active-calibration lines and j5's estimated change
/// from [`PEAK_S`] to the end (the return move, truly +90°), degrees.
fn exp1_with_axis_calibration(calibrate: bool, save_to: &std::path::Path) -> (Vec<String>, f64) {
    let mut h = harness();
    // Seed 4: module 2's simulated gyro scale is off by about 0.4 %, a correction the return
    // move shows (seed 1's k measures 0.9995 since the bias is the start rest's mean: too
    // close to 1 to tell an applied correction from none).
    h.state_mut().form.seed = 4;
    connect_sim(&mut h, "fanuc-exp1", 0);
    step_until(&mut h, 60.0, "module 2", true, |a| {
        a.store.active_modules().contains(&2)
    });
    h.get_by_label("Pause").click();
    h.step();
    drag_position_to(&mut h, MOVE_START_S);
    step_until(&mut h, 60.0, "the seek to the move", true, |a| {
        oldest_t_s(a).is_some_and(|t| (t - MOVE_START_S).abs() < 0.1)
    });
    if calibrate {
        start_axis_calibration(&mut h, 2, 90.0, save_to);
    }
    drag_position_to(&mut h, PEAK_S);
    step_until(&mut h, 60.0, "the seek to the peak", true, |a| {
        oldest_t_s(a).is_some_and(|t| (t - PEAK_S).abs() < 0.1)
            && a.store.joints.iter().all(|j| !j.samples.is_empty())
    });
    let j5_at = |app: &imu_gui::GuiApp, last: bool| {
        let j = app
            .store
            .joints
            .iter()
            .find(|j| j.name == "j5")
            .expect("joint j5");
        let (t, a) = if last {
            *j.samples.last().expect("j5 angles")
        } else {
            *j.samples.iter().next().expect("j5 angles")
        };
        (t, f64::from(a[0].to_degrees()))
    };
    let (t_peak, peak_deg) = j5_at(h.state(), false);
    if calibrate {
        h.get_by_label("Finish").click();
        let summary = calibration_result(&mut h);
        println!("{}", summary.join("\n"));
        assert!(
            summary
                .iter()
                .any(|l| l.contains("applied to the running session")),
            "{summary:?}"
        );
        step_until(&mut h, 30.0, "the active calibration", true, |a| {
            !a.calibration.active.is_empty()
        });
        // The panel shows it.
        h.step();
        assert!(
            h.query_by_label_contains("Active in this session:")
                .is_some()
        );
        assert!(h.query_by_label_contains("corrected by k·M").is_some());
    }
    h.get_by_label("full speed").click();
    h.get_by_label("Resume").click();
    step_until(&mut h, 120.0, "the end of the run", true, |a| a.ended);
    let (t_end, end_deg) = j5_at(h.state(), true);
    println!(
        "calibrated {calibrate}: j5 {peak_deg:.3}° at {t_peak:.2} s -> {end_deg:.3}° at {t_end:.2} s"
    );
    (h.state().calibration.active.clone(), end_deg - peak_deg)
}

#[test]
fn axis_calibration_is_applied_to_the_running_session() {
    let dir = temp_dir("axis-live");
    let out = dir.join("axis.toml");
    let (active_plain, plain_deg) = exp1_with_axis_calibration(false, &out);
    let (active, calibrated_deg) = exp1_with_axis_calibration(true, &out);
    println!("return move of j5 (truly +90°): {plain_deg:.3}° without, {calibrated_deg:.3}° with");
    assert!(active_plain.is_empty(), "{active_plain:?}");
    assert!(
        active
            .iter()
            .any(|l| l.starts_with("s2: gyro x/y corrected by k·M")),
        "{active:?}"
    );
    // The same data and processing up to the peak; from there the tracker integrates module
    // 2's rates about x scaled by k·cos β ≈ k, so the return move grows by about (k − 1)·90°.
    let k: f64 = active
        .iter()
        .find_map(|l| l.split("k = ").nth(1))
        .and_then(|r| r.split(')').next())
        .and_then(|k| k.parse().ok())
        .expect("k in the active calibration line");
    let expected = (k - 1.0) * plain_deg;
    let change = calibrated_deg - plain_deg;
    println!("k = {k}: the return move changed by {change:.3}°, (k - 1)·move = {expected:.3}°");
    assert!(
        (k - 1.0).abs() > 1e-3,
        "k = {k}: a correction too small to see"
    );
    assert!(
        (change - expected).abs() < 0.3 * expected.abs() + 0.05,
        "the correction changed the return move by {change}°, expected about {expected}° (k = {k})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
