//! Paced playback never runs ahead of the wall-clock target, also across a gap in the recording.

mod common;

use std::fmt::Write as _;
use std::time::Duration;

use common::temp_dir;
use imu_gui::backend::{Batch, ConnectRequest, PollStatus, SourceSpec};

/// An imu-csv of one resting sensor at 100 Hz: rows at 0–2 s, then at 30–32 s.
fn csv_with_gap() -> String {
    let mut text = String::from("t,s.acc_x,s.acc_y,s.acc_z,s.gyr_x,s.gyr_y,s.gyr_z\n");
    for k in (0..=200).chain(3000..=3200) {
        let _ = writeln!(
            text,
            "{:.2},0,0,9.81,0.001,-0.002,0.0005",
            f64::from(k) * 0.01
        );
    }
    text
}

#[test]
fn a_gap_in_a_recording_is_waited_out() {
    let dir = temp_dir("pacing-gap");
    let path = dir.join("gap.csv");
    std::fs::write(&path, csv_with_gap()).unwrap();
    let req = ConnectRequest {
        source: SourceSpec::Replay { path },
        chain: None,
        calibration: None,
        mag_heading: false,
    };
    let mut feed =
        imu_gui::sources::open(&req, &mut |_| true).unwrap_or_else(|e| panic!("{}", e.message));
    // The worker's target after 5 s of wall time at 1×: everything up to 5 s, nothing after.
    let target = 5.0;
    let mut latest = f64::NEG_INFINITY;
    for _ in 0..1_000 {
        let mut batch = Batch::default();
        let status = feed
            .poll(target, 10_000, Duration::from_millis(50), &mut batch)
            .unwrap_or_else(|e| panic!("{}", e.message));
        latest = batch.modules.iter().map(|m| m.t_s).fold(latest, f64::max);
        assert!(
            feed.now_s() <= target,
            "stream time {} s ran ahead of the target {target} s",
            feed.now_s()
        );
        if status == PollStatus::Waiting {
            break;
        }
        assert_ne!(status, PollStatus::End, "the recording ended early");
    }
    assert!(
        (1.9..=2.0).contains(&latest),
        "the samples before the gap are shown (latest at {latest} s)"
    );
    // Once the target passes the gap, the rest plays.
    let mut batch = Batch::default();
    for _ in 0..1_000 {
        if feed
            .poll(31.0, 10_000, Duration::from_millis(50), &mut batch)
            .unwrap()
            == PollStatus::Waiting
        {
            break;
        }
    }
    assert!(
        feed.now_s() > 30.0 && feed.now_s() <= 31.0,
        "{} s",
        feed.now_s()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
