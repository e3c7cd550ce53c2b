//! End-to-end recording: a pseudo-terminal pair (socat) fed with a simulated serial capture,
//! Ctrl-C, a killed recorder, busy and missing ports, the simulator source.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// A socat pty pair: bytes written to `input` come out of `output`.
struct PtyPair {
    child: Child,
    input: PathBuf,
    output: PathBuf,
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn pty_pair(dir: &Path) -> Option<PtyPair> {
    let input = dir.join("tty-in");
    let output = dir.join("tty-out");
    let spawned = Command::new("socat")
        .arg(format!("pty,raw,echo=0,link={}", input.display()))
        .arg(format!("pty,raw,echo=0,link={}", output.display()))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    let Ok(child) = spawned else {
        skip("socat is not installed (apt-get install socat)");
        return None;
    };
    let pair = PtyPair {
        child,
        input,
        output,
    };
    let t0 = Instant::now();
    while !(pair.input.exists() && pair.output.exists()) {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "socat made no pty pair"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    Some(pair)
}

/// Waits until the recorder holds the port and its file has the MCAP header.
fn wait_for_header(rec: &Path) {
    let t0 = Instant::now();
    while std::fs::metadata(rec).map_or(0, |m| m.len()) == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "recorder did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn signal(child: &Child, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

#[test]
fn record_from_a_pty_equals_replaying_the_capture() {
    let d = tmp("pty");
    let cap = d.join("cap.bin");
    let chain = simulate("fanuc-exp2", 8.0, &cap);
    let chain = chain.to_str().unwrap();
    let Some(pty) = pty_pair(&d) else { return };
    let rec = d.join("rec.mcap");
    let port = pty.output.to_str().unwrap().to_string();
    let mut recorder = Command::new(bin())
        .args([
            "record",
            "--serial",
            &port,
            "--baud",
            "115200",
            "--out",
            rec.to_str().unwrap(),
        ])
        .args(["--chain", chain, "--scenario", "fanuc-exp2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the recorder holds the port (the file gets its header), then check that a
    // second recorder finds the port busy.
    wait_for_header(&rec);
    let e = fails(&[
        "record",
        "--serial",
        &port,
        "--out",
        d.join("second.mcap").to_str().unwrap(),
    ]);
    assert!(
        e.contains(&format!("serial port {port}: port is busy")),
        "{e}"
    );
    // Feed the capture in uneven chunks, a little faster than real time.
    let bytes = std::fs::read(&cap).unwrap();
    let mut tty = std::fs::OpenOptions::new()
        .write(true)
        .open(&pty.input)
        .unwrap();
    let mut at = 0;
    let mut k = 0usize;
    while at < bytes.len() {
        let n = [1, 7, 64, 300, 1024][k % 5].min(bytes.len() - at);
        tty.write_all(&bytes[at..at + n]).unwrap();
        at += n;
        k += 1;
        if k % 5 == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    tty.flush().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    signal(&recorder, "-INT"); // Ctrl-C
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = recorder.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "recorder ignored Ctrl-C"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = recorder.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "{err}");
    assert!(err.contains("interrupted: closing"), "{err}");
    assert!(err.contains("CRC errors"), "live statistics: {err}");
    // The MCAP is complete (footer) and replays exactly like the capture.
    let info = ok(&["info", rec.to_str().unwrap()]);
    assert!(!info.contains("TRUNCATED"), "{info}");
    assert!(info.contains("0 decode errors"), "{info}");
    assert!(
        info.contains("baud=115200") || info.contains("source.baud=115200"),
        "{info}"
    );
    let a = d.join("a.csv");
    let b = d.join("b.csv");
    replay_to(&cap, &a, &["--chain", chain, "--scenario", "fanuc-exp2"]);
    replay_to(&rec, &b, &[]);
    let (ra, rb) = (lines(&a), lines(&b));
    assert!(ra.len() > 700, "{}", ra.len());
    assert_same(
        &ra,
        &rb,
        "recording through the pty loses or changes nothing",
    );
    if let Some(report) = validate_mcap(&rec, false) {
        assert_eq!(report["problems"].as_array().unwrap().len(), 0, "{report}");
        assert!(
            report["topics"]["/raw/serial"].as_u64().unwrap() > 0,
            "{report}"
        );
        assert!(
            report["topics"]["/joints"].as_u64().unwrap() > 700,
            "{report}"
        );
    }
}

#[test]
fn killed_recorder_loses_at_most_the_last_second() {
    let d = tmp("kill");
    let rec = d.join("killed.mcap");
    let mut child = Command::new(bin())
        .args([
            "record",
            "--sim",
            "fanuc-exp1",
            "--quiet",
            "--out",
            rec.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(3500));
    signal(&child, "-KILL");
    let _ = child.wait();
    let info = ok(&["info", rec.to_str().unwrap()]);
    assert!(info.contains("TRUNCATED"), "{info}");
    // Recorded ~3.5 s of wall clock; flushed at least every second: ≥ 1.5 s of samples survive.
    let line = info
        .lines()
        .find(|l| l.starts_with("s3 "))
        .unwrap_or_else(|| panic!("{info}"));
    let dur: f64 = line.split_whitespace().nth(3).unwrap().parse().unwrap();
    assert!(dur >= 1.4, "only {dur} s survived: {info}");
    let est = d.join("est.csv");
    replay_to(&rec, &est, &[]);
    assert!(lines(&est).len() > 100);
    if let Some(report) = validate_mcap(&rec, true) {
        assert!(
            report["topics"]["/raw/serial"].as_u64().unwrap() >= 140,
            "{report}"
        );
        assert_eq!(report["problems"].as_array().unwrap().len(), 0, "{report}");
    }
}

#[test]
fn record_from_the_simulator_with_duration() {
    let d = tmp("sim");
    let rec = d.join("sim.mcap");
    let t0 = Instant::now();
    let o = run(&[
        "record",
        "--sim",
        "chain5",
        "--duration",
        "1.5",
        "--out",
        rec.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        t0.elapsed() >= Duration::from_millis(1400),
        "paced in real time"
    );
    assert!(err.contains("recorded 1."), "{err}");
    let info = ok(&["info", rec.to_str().unwrap()]);
    assert!(info.contains("/tf") && info.contains("/joints"), "{info}");
    if let Some(report) = validate_mcap(&rec, false) {
        assert_eq!(report["problems"].as_array().unwrap().len(), 0, "{report}");
        assert!(
            report["official_checked"].as_u64().unwrap_or(0) > 0
                || foxglove_node_modules().is_none(),
            "{report}"
        );
    }
    // A second recording to the same name keeps the first unless told to replace it.
    let first = std::fs::read(&rec).unwrap();
    let again = |extra: &[&str]| {
        let mut args = vec!["record", "--sim", "rest", "--fast", "--duration", "0.5"];
        args.extend_from_slice(extra);
        args.extend(["--out", rec.to_str().unwrap()]);
        run(&args)
    };
    let o = again(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("exists") && err.contains("--overwrite"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        first,
        "the first recording is kept"
    );
    let o = again(&["--overwrite"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_ne!(std::fs::read(&rec).unwrap(), first, "replaced when asked");
}

/// `imu-cli record FLAG SOURCE --out OUT`, asserted to fail with one clear error; returns stderr.
fn record_fails(flag: &str, source: &str, out: &Path) -> String {
    fails(&["record", flag, source, "--out", out.to_str().unwrap()])
}

#[test]
fn port_errors_are_clear() {
    let e = record_fails(
        "--serial",
        "/dev/imu-cli-no-such-port",
        Path::new("/tmp/imu-cli-never.mcap"),
    );
    assert!(
        e.contains("serial port /dev/imu-cli-no-such-port: no such port"),
        "{e}"
    );
    assert!(
        !Path::new("/tmp/imu-cli-never.mcap").exists(),
        "no output file for a port that never opened"
    );
    let e = record_fails(
        "--serial",
        "/dev/null",
        Path::new("/tmp/imu-cli-never2.mcap"),
    );
    assert!(e.contains("serial port /dev/null"), "{e}");
    // Forbidden: a port the user may not open. Root may open any device, so as root the
    // binary runs as `nobody` (setpriv, util-linux) against a root-owned 0600 pty.
    let d = tmp("forbidden");
    let uid = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    let as_root = uid.as_ref().is_ok_and(|u| u == "0");
    if let Some(pty) = pty_pair(&d) {
        use std::os::unix::fs::PermissionsExt;
        let real = std::fs::canonicalize(&pty.output).unwrap();
        let mode = if as_root { 0o600 } else { 0o000 };
        std::fs::set_permissions(&real, std::fs::Permissions::from_mode(mode)).unwrap();
        let port = pty.output.to_str().unwrap();
        let out = d.join("f.mcap");
        if !as_root {
            let e = record_fails("--serial", port, &out);
            assert!(e.contains("permission denied"), "{e}");
        } else {
            let o = Command::new("setpriv")
                .args(["--reuid=65534", "--regid=65534", "--clear-groups", bin()])
                .args(["record", "--serial", port, "--out", out.to_str().unwrap()])
                .output();
            match o {
                Err(e) => skip(&format!("forbidden-port check: cannot run setpriv ({e})")),
                Ok(o) => {
                    let e = String::from_utf8_lossy(&o.stderr);
                    assert!(!o.status.success(), "a forbidden port must fail: {e}");
                    assert!(!e.contains("panicked"), "{e}");
                    assert!(
                        e.contains(&format!("serial port {port}"))
                            && e.contains("permission denied"),
                        "{e}"
                    );
                    assert!(!out.exists(), "no output file for a port that never opened");
                }
            }
        }
    }
    let e = record_fails("--can", "imu-cli-no-such-if0", &d.join("x.mcap"));
    assert!(e.contains("CAN interface imu-cli-no-such-if0"), "{e}");
    let e = record_fails("--sim", "no-such-scenario", &d.join("x.mcap"));
    assert!(e.contains("unknown scenario `no-such-scenario`"), "{e}");
    let e = record_fails("--sim", "chain5", &d.join("x.csv"));
    assert!(e.contains("must end in .mcap"), "{e}");
}

/// A live source is only known once its modules are heard: a chain naming a sensor they lack
/// fails then. What was recorded until then stays readable, and `info` still describes it
/// (without the wrong chain it recorded).
#[test]
fn a_live_recording_with_a_wrong_chain_fails_and_stays_readable() {
    let d = tmp("pty-wrong-chain");
    let cap = d.join("cap.bin");
    simulate("fanuc-exp2", 4.0, &cap);
    let wrong = d.join("knee.toml");
    std::fs::write(
        &wrong,
        "[[segment]]\nname = \"thigh\"\nsensor = \"femur\"\n\n[[segment]]\nname = \"shank\"\nsensor = \"tibia\"\n\n[[joint]]\nname = \"knee\"\nparent = \"thigh\"\nchild = \"shank\"\nkind = \"hinge\"\n",
    )
    .unwrap();
    let Some(pty) = pty_pair(&d) else { return };
    let rec = d.join("rec.mcap");
    let port = pty.output.to_str().unwrap().to_string();
    let recorder = Command::new(bin())
        .args(["record", "--serial", &port, "--out", rec.to_str().unwrap()])
        .args([
            "--chain",
            wrong.to_str().unwrap(),
            "--scenario",
            "fanuc-exp2",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_header(&rec);
    let bytes = std::fs::read(&cap).unwrap();
    let mut tty = std::fs::OpenOptions::new()
        .write(true)
        .open(&pty.input)
        .unwrap();
    // Written while the recorder runs; it stops reading at the error.
    let _ = tty.write_all(&bytes);
    let _ = tty.flush();
    let out = recorder.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("segment 'thigh' uses sensor 'femur', which the recording lacks")
            && stderr.contains("what was recorded until then stays readable in"),
        "{stderr}"
    );
    let (info, info_err) = ok_output(&["info", rec.to_str().unwrap()]);
    assert!(
        info_err.contains("note: ignoring the recorded chain"),
        "{info_err}"
    );
    assert!(
        info.contains("/raw/serial") && info.contains("m2"),
        "{info}"
    );
}
