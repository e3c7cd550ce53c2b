//! Seeking recordings: the length of every file kind the playback source reads is found by a
//! scan of its timestamps, the position slider appears once it is known, and moving the slider
//! makes the playback time jump forwards and backwards (also while paused).

mod common;

use common::{connect_replay, drag_position_to, fixture, harness, oldest_t_s, step_until};
use egui_kittest::kittest::Queryable;
use imu_gui::sources::recording_duration_s;

#[test]
fn recording_length_is_found_for_every_file_kind() {
    // Lengths from fixtures/README.md: the whole 17.3 s run, the first 8 s, the first 1.5 s,
    // the whole 15 s run.
    for (name, expected_s) in [
        ("sim-fanuc-exp1.bin", 17.3),
        ("sim-fanuc-exp4.log", 8.0),
        ("sim-fanuc-exp2.mcap", 1.5),
        ("sim-fanuc-exp4.csv.gz", 15.0),
        ("sim-human-arm.csv", 2.0),
    ] {
        let d = recording_duration_s(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        println!("{name}: {d:.3} s");
        assert!(
            (d - expected_s).abs() < 0.1,
            "{name}: length {d:.3} s, expected about {expected_s} s"
        );
    }
    // A file without a single timestamp is an error naming it.
    let dir = common::temp_dir("length");
    let empty = dir.join("empty.bin");
    std::fs::write(&empty, [0x13u8, 0x37, 0x00, 0x42]).unwrap();
    let e = recording_duration_s(&empty).unwrap_err().message;
    assert!(e.contains("empty.bin") && e.contains("no timestamp"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Plays `name` at real time and moves the position slider to each of `targets` in turn
/// (forwards and backwards), then to `paused_s` while paused. After each seek the history
/// restarts at the target — nothing between the old and the new position was drawn — and the
/// playback time is there.
fn seek_through(name: &str, targets: &[f64], paused_s: f64) {
    let mut h = harness();
    connect_replay(&mut h, &fixture(name));
    step_until(&mut h, 60.0, "the recording's length", true, |a| {
        a.connected.as_ref().is_some_and(|i| i.duration_s.is_some())
    });
    step_until(&mut h, 60.0, "first samples", true, |a| {
        a.store.samples_received > 0
    });
    h.step();
    // The slider says how a backward seek works.
    assert!(h.query_by_label_contains("Seeking back re-runs").is_some());
    let mut from_t = h.state().store.latest_t_s;
    for &target in targets {
        drag_position_to(&mut h, target);
        step_until(&mut h, 60.0, "the seek", true, |a| {
            oldest_t_s(a).is_some_and(|t| (t - target).abs() < 0.1) && a.store.latest_t_s >= target
        });
        let (oldest, latest) = (oldest_t_s(h.state()).unwrap(), h.state().store.latest_t_s);
        println!("{name}: {from_t:.2} s -> seek to {target} s: history {oldest:.2}..{latest:.2} s");
        assert!(
            oldest >= target - 0.05,
            "{name}: history from {oldest} s after seeking from {from_t} s to {target} s"
        );
        from_t = latest;
    }

    // Paused: the seek still shows its new position, and time stays there (within the one
    // chunk of the file the source reads at a time).
    h.get_by_label("Pause").click();
    h.step();
    drag_position_to(&mut h, paused_s);
    step_until(&mut h, 60.0, "the seek while paused", true, |a| {
        oldest_t_s(a).is_some_and(|t| (t - paused_s).abs() < 0.1)
    });
    let held = h.state().store.latest_t_s;
    for _ in 0..20 {
        h.step();
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(
        h.state().store.latest_t_s,
        held,
        "{name}: time moved while paused"
    );
    assert!(
        (paused_s..paused_s + 0.5).contains(&held),
        "{name}: paused at {held} s after seeking to {paused_s} s"
    );
}

#[test]
fn serial_capture_seeks_forwards_and_backwards() {
    seek_through("sim-fanuc-exp1.bin", &[12.0, 4.0, 15.5], 8.0);
}

#[test]
fn mcap_recording_seeks_forwards_and_backwards() {
    // 1.5 s long, and the first display samples come after the session's 1 s of sensor
    // discovery: back first.
    seek_through("sim-fanuc-exp2.mcap", &[0.2, 1.3, 0.5], 0.9);
}

#[test]
fn candump_log_seeks_forwards_and_backwards() {
    seek_through("sim-fanuc-exp4.log", &[6.0, 2.0, 7.0], 4.0);
}

#[test]
fn gzip_imu_csv_seeks_forwards_and_backwards() {
    seek_through("sim-fanuc-exp4.csv.gz", &[11.0, 3.0, 13.0], 7.0);
}

/// Playing a recording back calibrates its magnetometers from their own motion first, as
/// `imu-cli replay` does: the BROAD 06 excerpt (real data, `fixtures/REAL-DATA.md`) gets the
/// hard and soft iron `replay` fits, the panel lists it as active, and a backward seek keeps it.
#[test]
fn recording_playback_calibrates_its_magnetometer_like_replay() {
    let mut h = harness();
    connect_replay(&mut h, &fixture("real_broad_06_fast_rotation.csv.gz"));
    step_until(&mut h, 30.0, "samples", true, |a| {
        a.store.samples_received > 100
    });
    h.step();
    let active = || "calibrated from the recording's own motion";
    assert!(
        h.state()
            .calibration
            .active
            .iter()
            .any(|l| l.contains(active()) && l.contains("'imu'")),
        "{:?}",
        h.state().calibration.active
    );
    assert!(h.query_by_label_contains(active()).is_some());
    h.state_mut().set_speed(imu_gui::Speed::Factor(10.0));
    step_until(&mut h, 30.0, "3 s of the recording", true, |a| {
        a.store.latest_t_s > 3.0
    });
    drag_position_to(&mut h, 0.5);
    step_until(&mut h, 30.0, "the backward seek", true, |a| {
        a.store.latest_t_s < 2.0
    });
    h.step();
    assert!(
        h.state()
            .calibration
            .active
            .iter()
            .any(|l| l.contains(active())),
        "{:?}",
        h.state().calibration.active
    );
}
