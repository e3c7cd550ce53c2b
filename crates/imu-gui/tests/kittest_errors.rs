//! The real world, headless: a corrupt recording, a chain that does not match the data and a
//! serial port that vanishes mid-recording. Each must show a clear message, keep the app running
//! and leave what was recorded in a readable file.

mod common;

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{
    connect_replay, connect_sim, errors, harness, record_for, require_external, step_until,
    temp_dir,
};
use egui_kittest::kittest::Queryable;
use imu_gui::app::SourceKind;
use imu_gui::backend::RecordingState;
use imu_io::sources::{Source, SourceEvent};

#[test]
fn corrupt_recording_is_reported_and_the_app_keeps_running() {
    let dir = temp_dir("corrupt");
    let bad = dir.join("broken.mcap");
    // MCAP magic followed by garbage: a file that claims to be MCAP but is not.
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.extend((0..4000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
    std::fs::write(&bad, &bytes).unwrap();

    let mut h = harness();
    h.state_mut().form.kind = SourceKind::Replay;
    h.state_mut().form.replay_path = bad.display().to_string();
    h.step();
    h.get_by_label("Connect").click();
    step_until(
        &mut h,
        30.0,
        "an error about the corrupt file",
        false,
        |a| !errors(a).is_empty(),
    );
    let errs = errors(h.state());
    assert!(
        errs.iter().any(|e| e.contains("broken.mcap")),
        "message names the file: {errs:?}"
    );
    assert!(h.state().connected.is_none());
    assert!(h.state().worker_alive(), "the worker survived");
    // The message is on screen.
    h.step();
    assert!(h.query_by_label_contains("broken.mcap").is_some());

    // The app still works: the simulator connects afterwards.
    h.state_mut().notices.clear();
    connect_sim(&mut h, "rest", 10);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn chain_that_does_not_match_the_data_is_reported() {
    let dir = temp_dir("chain-mismatch");
    let chain = dir.join("wrong.toml");
    std::fs::write(
        &chain,
        "[[segment]]\nname = \"thigh\"\nsensor = \"no_such_sensor\"\n\n[[segment]]\nname = \"shank\"\nsensor = \"other_missing\"\n\n\
         [[joint]]\nname = \"knee\"\nparent = \"thigh\"\nchild = \"shank\"\nkind = \"hinge\"\n",
    )
    .unwrap();
    let mut h = harness();
    h.state_mut().form.kind = SourceKind::Sim;
    h.state_mut().form.scenario = "fanuc-exp1".into();
    h.state_mut().form.chain_path = chain.display().to_string();
    h.step();
    h.get_by_label("Connect").click();
    step_until(&mut h, 60.0, "an error about the chain", false, |a| {
        !errors(a).is_empty()
    });
    let errs = errors(h.state());
    assert!(
        errs.iter()
            .any(|e| e.contains("no_such_sensor") || e.contains("wrong.toml")),
        "message names the chain or the sensor: {errs:?}"
    );
    assert!(h.state().worker_alive());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Feeds a simulated master's serial stream into one end of a socat pty pair.
fn feed_pty(path: &Path, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    let mut sim =
        imu_io::sim_source::SimSource::new("fanuc-exp1", 3, Some(60.0), true).expect("simulator");
    let Ok(mut pty) = std::fs::OpenOptions::new().write(true).open(path) else {
        return;
    };
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        match sim.next_event(Duration::from_millis(20)) {
            Ok(Some(SourceEvent::SerialBytes { bytes, .. })) => {
                if pty.write_all(&bytes).is_err() {
                    return;
                }
            }
            Ok(Some(_)) => {}
            Ok(None) | Err(_) => return,
        }
    }
}

/// A child process killed when dropped (also when the test fails).
struct Killed(std::process::Child);

impl Killed {
    fn kill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Killed {
    fn drop(&mut self) {
        self.kill();
    }
}

#[test]
fn serial_port_that_vanishes_mid_recording_keeps_the_file() {
    if Command::new("socat")
        .arg("-V")
        .stdout(Stdio::null())
        .status()
        .is_err()
    {
        assert!(
            !require_external(),
            "socat is required (IMU_REQUIRE_EXTERNAL=1) but missing"
        );
        println!("skipping: socat not found (apt-get install socat)");
        return;
    }
    let dir = temp_dir("vanish");
    let (a, b) = (dir.join("master"), dir.join("gui"));
    let mut socat = Killed(
        Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start socat"),
    );
    let start = Instant::now();
    while !(a.exists() && b.exists()) {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "socat made no ptys"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let feeder = {
        let (a, stop) = (a.clone(), stop.clone());
        std::thread::spawn(move || feed_pty(&a, stop))
    };

    let out = dir.join("partial.mcap");
    let mut h = harness();
    h.state_mut().form.kind = SourceKind::Serial;
    h.state_mut().form.serial_path = b.display().to_string();
    h.state_mut().form.baud = 115_200;
    h.step();
    h.get_by_label("Connect").click();
    step_until(&mut h, 60.0, "samples from the serial port", true, |a| {
        a.store.samples_received > 50
    });
    record_for(&mut h, &out, 1.5);

    // Pull the plug.
    socat.kill();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    step_until(&mut h, 30.0, "the port loss to be noticed", false, |a| {
        a.connected.is_none()
    });
    let errs = errors(h.state());
    assert!(
        errs.iter().any(|e| e.contains("gui")),
        "message names the port: {errs:?}"
    );
    assert!(
        matches!(h.state().recording, RecordingState::Finished { .. }),
        "recording closed: {:?}",
        h.state().recording
    );
    assert!(h.state().worker_alive());
    let _ = feeder.join();

    // What was recorded is a complete, readable MCAP file.
    let bytes = std::fs::read(&out).expect("the partial recording exists");
    let summary = mcap::Summary::read(&bytes)
        .expect("valid MCAP")
        .expect("summary written");
    assert!(!summary.channels.is_empty());
    let mut n = 0usize;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        m.expect("readable message");
        n += 1;
    }
    assert!(n > 10, "only {n} messages kept");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A raw capture of modules the thesis hardware model does not describe (3-axis digital gyros):
/// every sample is refused, and the UI says which module, why, and what to open instead,
/// instead of an empty plot and "end of the recording".
#[test]
fn refused_samples_of_a_raw_capture_are_explained() {
    use imu_proto::{GyroRaw, ModuleId, ModuleRecord};
    let dir = temp_dir("kittest-refused");
    let path = dir.join("digital.bin");
    let mut bytes = Vec::new();
    let mut buf = [0u8; imu_proto::serial::MAX_WIRE_LEN];
    for k in 0..400u32 {
        let t_us = 10_000 * k;
        let mut rec = ModuleRecord::empty(ModuleId::new(4).unwrap(), t_us);
        rec.sample_seq = k as u8;
        rec.acc = Some([0, 0, 16_000]);
        rec.gyro = Some(GyroRaw::Digital3([3, -2, 1]));
        let n = imu_proto::serial::encode_frame(k as u16, t_us, &[rec], &mut buf).unwrap();
        bytes.extend_from_slice(&buf[..n]);
    }
    std::fs::write(&path, bytes).unwrap();
    let mut h = harness();
    connect_replay(&mut h, &path);
    step_until(
        &mut h,
        30.0,
        "a warning about refused samples",
        false,
        |a| {
            a.notices
                .iter()
                .any(|n| n.text.contains("refuses its samples"))
        },
    );
    let text = h
        .state()
        .notices
        .iter()
        .find(|n| n.text.contains("refuses its samples"))
        .map(|n| n.text.clone())
        .unwrap();
    assert!(
        text.contains("Module m4") && text.contains("model mismatch") && text.contains(".mcap"),
        "{text}"
    );
    assert_eq!(
        h.state()
            .notices
            .iter()
            .filter(|n| n.text.contains("refuses its samples"))
            .count(),
        1,
        "reported once"
    );
}

/// Recording into the file being played back would truncate it under the reader: refused with a
/// message, the file intact, the playback going on.
#[test]
fn recording_into_the_file_being_played_is_refused() {
    let dir = temp_dir("record-over-input");
    let rec = dir.join("run.mcap");
    std::fs::copy(common::fixture("sim-fanuc-exp2.mcap"), &rec).unwrap();
    let before = std::fs::read(&rec).unwrap();
    let mut h = harness();
    connect_replay(&mut h, &rec);
    step_until(&mut h, 30.0, "samples", true, |a| {
        a.store.samples_received > 10
    });
    h.state_mut().record_path = rec.display().to_string();
    h.step();
    h.get_by_label("Start recording").click();
    step_until(&mut h, 30.0, "the refusal", true, |a| {
        a.notices
            .iter()
            .any(|n| n.text.contains("it is the recording being played"))
    });
    assert!(matches!(h.state().recording, RecordingState::Idle));
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        before,
        "the recording is intact"
    );
    let n = h.state().store.samples_received;
    // (The refusal is an error notice; the stream goes on.)
    step_until(&mut h, 30.0, "more samples", false, |a| {
        a.store.samples_received > n
    });
    assert!(h.state().connected.is_some());
    // Another file that exists is not replaced either.
    let other = dir.join("yesterday.mcap");
    std::fs::write(&other, b"an earlier recording").unwrap();
    h.state_mut().record_path = other.display().to_string();
    h.step();
    h.get_by_label("Start recording").click();
    step_until(&mut h, 30.0, "the second refusal", false, |a| {
        a.notices.iter().any(|n| n.text.contains("the file exists"))
    });
    assert!(matches!(h.state().recording, RecordingState::Idle));
    assert_eq!(std::fs::read(&other).unwrap(), b"an earlier recording");
    let _ = std::fs::remove_dir_all(&dir);
}
