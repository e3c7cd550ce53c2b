//! Shared helpers for the headless UI tests.

#![allow(dead_code)]

use std::path::Path;
use std::time::{Duration, Instant};

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use imu_gui::GuiApp;
use imu_gui::app::{CalibrationChoice, SourceKind};
use imu_gui::backend::{CalibrationState, Level, RecordingState};

/// A harness around a fresh app, large enough for every panel.
pub fn harness() -> Harness<'static, GuiApp> {
    Harness::builder()
        .with_size(egui::vec2(1600.0, 1000.0))
        .with_max_steps(10_000)
        .build_ui_state(|ui, app: &mut GuiApp| app.ui(ui, None), GuiApp::default())
}

/// Steps the UI (sleeping a little so the worker runs) until `done`, failing after `secs`
/// seconds. With `fail_on_error`, an error notice fails at once with its text.
pub fn step_until(
    h: &mut Harness<'static, GuiApp>,
    secs: f64,
    what: &str,
    fail_on_error: bool,
    done: impl Fn(&GuiApp) -> bool,
) {
    let start = Instant::now();
    while !done(h.state()) {
        if fail_on_error {
            if let Some(n) = h.state().notices.iter().find(|n| n.level == Level::Error) {
                panic!("error while waiting for {what}: {}", n.text);
            }
        }
        assert!(
            start.elapsed().as_secs_f64() < secs,
            "timed out after {secs} s waiting for {what}; notices: {:?}",
            h.state().notices
        );
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A committed fixture (`fixtures/`, see its README.md).
pub fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(name)
}

/// A fresh temporary directory for one test.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("imu-gui-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create temp dir");
    dir
}

/// Whether tests that need an outside tool must fail instead of skipping.
pub fn require_external() -> bool {
    std::env::var("IMU_REQUIRE_EXTERNAL").is_ok_and(|v| v == "1")
}

/// The error notices' texts.
pub fn errors(app: &GuiApp) -> Vec<String> {
    app.notices
        .iter()
        .filter(|n| n.level == Level::Error)
        .map(|n| n.text.clone())
        .collect()
}

/// Chooses simulator scenario `scenario` in the connect form, clicks Connect and waits until
/// more than `min_samples` display samples have arrived.
pub fn connect_sim(h: &mut Harness<'static, GuiApp>, scenario: &str, min_samples: u64) {
    h.state_mut().form.kind = SourceKind::Sim;
    h.state_mut().form.scenario = scenario.into();
    h.step();
    h.get_by_label("Connect").click();
    // Connected first: the sample count is the previous source's until the new one connects
    // (the store starts over then), and a form clicked before that finds its buttons disabled.
    step_until(h, 60.0, "simulated samples", true, |a| {
        a.connected.is_some() && a.store.samples_received > min_samples
    });
}

/// Chooses the recording `path` in the connect form, clicks Connect and waits for the
/// connection.
pub fn connect_replay(h: &mut Harness<'static, GuiApp>, path: &Path) {
    h.state_mut().form.kind = SourceKind::Replay;
    h.state_mut().form.replay_path = path.display().to_string();
    h.step();
    h.get_by_label("Connect").click();
    step_until(h, 30.0, "the recording to open", true, |a| {
        a.connected.is_some()
    });
}

/// Types `path` into the recording form, clicks Start recording, waits until it runs and then
/// until `stream_s` more seconds of stream have been recorded.
pub fn record_for(h: &mut Harness<'static, GuiApp>, path: &Path, stream_s: f64) {
    h.state_mut().record_path = path.display().to_string();
    h.step();
    h.get_by_label("Start recording").click();
    step_until(h, 30.0, "the recording to start", true, |a| {
        matches!(a.recording, RecordingState::Recording { .. })
    });
    let t = h.state().store.latest_t_s;
    step_until(h, 60.0, "stream to be recorded", true, |a| {
        a.store.latest_t_s > t + stream_s
    });
}

/// Clicks Stop recording and waits until the file is finished.
pub fn stop_recording(h: &mut Harness<'static, GuiApp>) {
    h.get_by_label("Stop recording").click();
    step_until(h, 30.0, "the recording to finish", true, |a| {
        matches!(a.recording, RecordingState::Finished { .. })
    });
}

/// Clicks Disconnect and waits until the source is closed.
pub fn disconnect(h: &mut Harness<'static, GuiApp>) {
    h.get_by_label("Disconnect").click();
    step_until(h, 30.0, "disconnect", true, |a| a.connected.is_none());
}

/// The oldest display sample still held by any module (the history restarts at a seek).
pub fn oldest_t_s(app: &GuiApp) -> Option<f64> {
    app.store
        .modules
        .iter()
        .filter_map(|r| r.iter().next().map(|f| f.t_s))
        .reduce(f64::min)
}

/// Moves the playback position slider to `t_s` the way assistive technology does (a SetValue
/// request), which seeks.
pub fn drag_position_to(h: &mut Harness<'static, GuiApp>, t_s: f64) {
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "position s")
        .set_value_accesskit(t_s);
    h.step();
}

/// Sets the calibration form to an axis calibration of `module` by `angle_deg`, saved to
/// `save_to`, clicks Start calibration and waits until collection runs.
pub fn start_axis_calibration(
    h: &mut Harness<'static, GuiApp>,
    module: u8,
    angle_deg: f64,
    save_to: &Path,
) {
    h.state_mut().calibration.choice = CalibrationChoice::Axis;
    h.state_mut().calibration.module = module;
    h.state_mut().calibration.angle_deg = angle_deg;
    h.state_mut().calibration.save_path = save_to.display().to_string();
    h.step();
    start_calibration(h);
}

/// Clicks Start calibration (the form as it is) and waits until collection runs.
pub fn start_calibration(h: &mut Harness<'static, GuiApp>) {
    h.get_by_label("Start calibration").click();
    step_until(h, 30.0, "collection to start", true, |a| {
        matches!(a.calibration.state, CalibrationState::Collecting { .. })
    });
}

/// Plays the source to its end at full speed, then clicks Finish (of a running calibration).
pub fn finish_at_end(h: &mut Harness<'static, GuiApp>) {
    h.state_mut().set_speed(imu_gui::Speed::Max);
    step_until(h, 120.0, "the end of the stream", true, |a| a.ended);
    h.step();
    h.get_by_label("Finish").click();
}

/// Waits for the running calibration's result; returns its summary lines (fails when it
/// failed).
pub fn calibration_result(h: &mut Harness<'static, GuiApp>) -> Vec<String> {
    step_until(h, 60.0, "the calibration result", true, |a| {
        matches!(
            a.calibration.state,
            CalibrationState::Done { .. } | CalibrationState::Failed { .. }
        )
    });
    match h.state().calibration.state.clone() {
        CalibrationState::Done { summary, .. } => summary,
        state => panic!("calibration failed: {state:?}"),
    }
}
