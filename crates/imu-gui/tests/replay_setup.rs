//! Playback of an MCAP uses what the file records (chain, calibration, simulator hardware), as
//! `imu-cli replay` does, and the GUI's own recordings name the GUI as their tool.

mod common;

use std::time::Duration;

use common::{fixture, temp_dir};
use imu_gui::backend::{Batch, ConnectRequest, Feed, SourceSpec};

fn open(source: SourceSpec, chain: Option<std::path::PathBuf>) -> Box<dyn Feed> {
    let req = ConnectRequest {
        source,
        chain,
        calibration: None,
        mag_heading: false,
    };
    imu_gui::sources::open(&req, &mut |_| true)
        .unwrap_or_else(|e| panic!("cannot open {:?}: {}", req.source, e.message))
}

/// Polls at full speed until `stream_s` of stream or the end; the joint frames seen.
fn play(feed: &mut dyn Feed, stream_s: f64) -> usize {
    let mut joints = 0;
    for _ in 0..100_000 {
        let mut batch = Batch::default();
        let status = feed
            .poll(f64::INFINITY, 2_000, Duration::from_millis(20), &mut batch)
            .unwrap_or_else(|e| panic!("{}", e.message));
        joints += batch
            .joints
            .iter()
            .filter(|j| j.angles_rad[0].is_finite())
            .count();
        if status == imu_gui::backend::PollStatus::End || feed.now_s() >= stream_s {
            return joints;
        }
    }
    panic!("the stream did not reach {stream_s} s");
}

fn refusals(feed: &mut dyn Feed) -> Vec<String> {
    feed.take_warnings()
        .into_iter()
        .filter(|w| w.contains("refuses"))
        .collect()
}

#[test]
fn a_gui_recording_of_the_simulator_plays_back_with_its_hardware_and_chain() {
    let dir = temp_dir("replay-setup");
    let rec = dir.join("g.mcap");
    let mut sim = open(
        SourceSpec::Sim {
            scenario: "human-arm".into(),
            seed: 1,
        },
        None,
    );
    sim.start_recording(&rec)
        .unwrap_or_else(|e| panic!("{}", e.message));
    play(sim.as_mut(), 3.0);
    sim.stop_recording().unwrap();
    drop(sim);

    let mut replay = open(SourceSpec::Replay { path: rec.clone() }, None);
    let info = replay.info();
    assert!(
        !info.joints.is_empty(),
        "the recorded chain was not used: no joints"
    );
    let joints = play(replay.as_mut(), 2.5);
    assert_eq!(refusals(replay.as_mut()), Vec::<String>::new());
    assert!(joints > 0, "no joint angle was estimated");
    drop(replay);

    let source = imu_io::sources::open_file(&rec).unwrap();
    let tool = source
        .metadata()
        .iter()
        .find(|(name, _)| name == "imu-chain")
        .and_then(|(_, m)| m.get("tool").cloned());
    assert_eq!(tool.as_deref(), Some("imu-gui"), "the recording's tool");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_committed_simulator_mcap_shows_its_joints() {
    let mut replay = open(
        SourceSpec::Replay {
            path: fixture("sim-fanuc-exp2.mcap"),
        },
        None,
    );
    assert!(!replay.info().joints.is_empty(), "no joints");
    let joints = play(replay.as_mut(), 2.0);
    assert_eq!(refusals(replay.as_mut()), Vec::<String>::new());
    assert!(joints > 0, "no joint angle was estimated");
}

#[test]
fn a_chain_given_by_the_user_wins_over_the_recorded_one() {
    // The recorded chain's segments, joined by a joint of another name.
    let dir = temp_dir("replay-setup-chain");
    let recorded = std::fs::read_to_string(fixture("sim-fanuc-exp2.chain.toml")).unwrap();
    assert!(recorded.contains("name = \"j5\""));
    let chain = dir.join("user.toml");
    std::fs::write(&chain, recorded.replace("name = \"j5\"", "name = \"mine\"")).unwrap();
    let replay = open(
        SourceSpec::Replay {
            path: fixture("sim-fanuc-exp2.mcap"),
        },
        Some(chain),
    );
    let names: Vec<String> = replay.info().joints.into_iter().map(|j| j.name).collect();
    assert_eq!(names, ["mine"]);
    let _ = std::fs::remove_dir_all(&dir);
}
