//! Headless: replay a recording at full speed to its end, seek back, pause; calibrate the bias
//! of resting modules and save the calibration file.

mod common;

use std::time::{Duration, Instant};

use common::{
    connect_replay, connect_sim, disconnect, harness, record_for, step_until, stop_recording,
    temp_dir,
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
    step_until(&mut h, 60.0, "the calibration to finish", true, |a| {
        matches!(
            a.calibration.state,
            CalibrationState::Done { .. } | CalibrationState::Failed { .. }
        )
    });
    let state = h.state().calibration.state.clone();
    let CalibrationState::Done { summary, .. } = state else {
        panic!("calibration failed: {state:?}")
    };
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
    h.state_mut().calibration.axis = true;
    h.state_mut().calibration.module = 2;
    h.state_mut().calibration.angle_deg = 90.0;
    h.state_mut().calibration.save_path = out.display().to_string();
    h.step();
    h.get_by_label("Start calibration").click();
    step_until(&mut h, 30.0, "collection to start", true, |a| {
        matches!(a.calibration.state, CalibrationState::Collecting { .. })
    });
    // The guidance names the module and the angle.
    h.step();
    assert!(h.query_by_label_contains("Rotate module 2").is_some());
    h.state_mut().set_speed(imu_gui::Speed::Max);
    step_until(&mut h, 120.0, "the move to be over", true, |a| a.ended);
    h.step();
    h.get_by_label("Finish").click();
    step_until(&mut h, 30.0, "the result", true, |a| {
        matches!(
            a.calibration.state,
            CalibrationState::Done { .. } | CalibrationState::Failed { .. }
        )
    });
    let state = h.state().calibration.state.clone();
    let CalibrationState::Done { summary, .. } = state else {
        panic!("axis calibration failed: {state:?}")
    };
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
