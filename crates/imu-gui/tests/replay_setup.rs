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

/// Records `stream_s` of the simulator's human arm from the GUI's own feed into `rec`.
fn record_human_arm(rec: &std::path::Path, stream_s: f64) {
    let mut sim = open(
        SourceSpec::Sim {
            scenario: "human-arm".into(),
            seed: 1,
        },
        None,
    );
    sim.start_recording(rec)
        .unwrap_or_else(|e| panic!("{}", e.message));
    play(sim.as_mut(), stream_s);
    sim.stop_recording().unwrap();
}

#[test]
fn a_gui_recording_of_the_simulator_plays_back_with_its_hardware_and_chain() {
    let dir = temp_dir("replay-setup");
    let rec = dir.join("g.mcap");
    record_human_arm(&rec, 3.0);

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

/// The human-arm fixture's chain with every `axis` line removed, written into `dir`.
fn human_arm_chain_without_axes(dir: &std::path::Path) -> std::path::PathBuf {
    let chain = std::fs::read_to_string(fixture("sim-human-arm.chain.toml")).unwrap();
    assert!(chain.contains("axis ="));
    let path = dir.join("no-axes.toml");
    let text: String = chain
        .lines()
        .filter(|l| !l.trim_start().starts_with("axis"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&path, text).unwrap();
    path
}

/// The elbow's angle (rad) in every joint frame of `feed` from now until the end.
fn elbow_angles(feed: &mut dyn Feed) -> Vec<(f64, f32)> {
    let elbow = feed
        .info()
        .joints
        .iter()
        .position(|j| j.name == "elbow")
        .expect("an elbow joint");
    let mut out = Vec::new();
    for _ in 0..100_000 {
        let mut batch = Batch::default();
        let status = feed
            .poll(f64::INFINITY, 2_000, Duration::from_millis(20), &mut batch)
            .unwrap_or_else(|e| panic!("{}", e.message));
        out.extend(
            batch
                .joints
                .iter()
                .filter(|j| j.joint == elbow)
                .map(|j| (j.t_s, j.angles_rad[0])),
        );
        if status == imu_gui::backend::PollStatus::End {
            return out;
        }
    }
    panic!("the stream did not end");
}

/// A recording whose chain leaves the hinge axes open gets them from its whole motion before
/// playback starts, as `imu-cli replay` does (`imu_io::hinge_first_pass`), instead of the live
/// sources' online estimate, which waits for 10 s of motion: the elbow's angle is there from
/// the start and follows the one the declared axes give, the fit is listed with the
/// calibrations, and a backward seek keeps it without another pass. Measured when written
/// (human-arm, 20 s recorded, 2496 elbow frames): all finite with the declared axis and all
/// without, 0.23° RMS apart; before (online estimate), 1264 finite without the axis, none of
/// them in the first 10 s.
#[test]
fn playback_fits_the_open_hinge_axes_before_it_starts() {
    let dir = temp_dir("replay-setup-hinges");
    let rec = dir.join("arm.mcap");
    record_human_arm(&rec, 20.0);
    let declared = fixture("sim-human-arm.chain.toml");
    let open_chain = human_arm_chain_without_axes(&dir);

    let mut with = open(SourceSpec::Replay { path: rec.clone() }, Some(declared));
    let want = elbow_angles(with.as_mut());
    drop(with);
    let req = ConnectRequest {
        source: SourceSpec::Replay { path: rec.clone() },
        chain: Some(open_chain),
        calibration: None,
        mag_heading: false,
    };
    let mut phases = Vec::new();
    let mut without = imu_gui::sources::open(&req, &mut |o| {
        if phases.last() != Some(&o.what) {
            phases.push(o.what.clone());
        }
        true
    })
    .unwrap_or_else(|e| panic!("{}", e.message));
    assert!(
        phases
            .iter()
            .any(|p| p.starts_with("estimating the hinge axes of")),
        "{phases:?}"
    );
    let lines = without.active_calibration();
    for joint in ["elbow", "wrist"] {
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with(&format!("hinge {joint}: estimated"))),
            "{joint}: {lines:?}"
        );
    }
    let got = elbow_angles(without.as_mut());
    let finite = |v: &[(f64, f32)]| v.iter().filter(|(_, a)| a.is_finite()).count();
    let early = got
        .iter()
        .filter(|(t, a)| *t < 10.0 && a.is_finite())
        .count();
    eprintln!(
        "{} finite elbow frames of {} with the declared axis, {} of {} without ({early} before 10 s)",
        finite(&want),
        want.len(),
        finite(&got),
        got.len()
    );
    assert!(finite(&want) > 1000);
    assert!(finite(&got) as f64 >= 0.95 * finite(&want) as f64);
    assert!(early > 500, "{early} finite elbow frames before 10 s");
    // Same times in both plays (same file, same decimation): compare frame by frame.
    let (mut sq, mut n) = (0.0f64, 0usize);
    for ((tw, w), (tg, g)) in want.iter().zip(&got) {
        assert!((tw - tg).abs() < 1e-9, "frame times differ: {tw} vs {tg}");
        if w.is_finite() && g.is_finite() {
            sq += f64::from(w - g).powi(2);
            n += 1;
        }
    }
    let rms_deg = (sq / n as f64).sqrt().to_degrees();
    eprintln!("elbow {rms_deg:.2}° RMS from the declared axis's over {n} frames");
    assert!(
        rms_deg < 3.0,
        "elbow {rms_deg:.2}° RMS from the declared axis's"
    );

    // A backward seek re-opens the session with the same axes, without a new pass.
    without
        .seek(0.0)
        .unwrap_or_else(|e| panic!("{}", e.message));
    let again = elbow_angles(without.as_mut());
    let early_again = again
        .iter()
        .filter(|(t, a)| *t < 10.0 && a.is_finite())
        .count();
    assert!(
        early_again > 500,
        "after the seek: {early_again} finite elbow frames before 10 s"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recording too short to determine its open hinge axes (the committed 2 s human-arm
/// fixture: the arm barely moves) still plays with the fitted axes, and says so: each weak fit
/// is a warning notice, once.
#[test]
fn playback_warns_about_hinge_axes_its_recording_does_not_determine() {
    let dir = temp_dir("replay-setup-weak-hinges");
    let open_chain = human_arm_chain_without_axes(&dir);
    let mut feed = open(
        SourceSpec::Replay {
            path: fixture("sim-human-arm.csv"),
        },
        Some(open_chain),
    );
    let warnings = feed.take_warnings();
    for joint in ["elbow", "wrist"] {
        assert!(
            warnings.iter().any(|w| w.starts_with(&format!(
                "Hinge {joint}: the estimated axis is NOT reliable (WeakExcitation) but is used"
            ))),
            "{joint}: {warnings:?}"
        );
    }
    assert!(feed.take_warnings().iter().all(|w| !w.starts_with("Hinge")));
    let _ = std::fs::remove_dir_all(&dir);
}
