//! End-to-end: what the real `imu-cli` binary does to the files it writes when something goes
//! wrong — an existing output survives a failed replay, the error table stays out of estimates
//! on stdout, a calibration never replaces the chain it reads, empty recordings and segments
//! beyond the end are errors, `record` refuses a chain before creating its output, and a
//! SIGTERM closes the recording cleanly.

mod common;

use std::process::{Command, Stdio};

use common::*;

/// A recording of one sensor at 100 Hz for `seconds`, with a bad value in its last row when
/// `bad_last_row`.
fn csv_recording(seconds: f64, bad_last_row: bool) -> String {
    let mut text = String::from("t,a.gyr_x,a.gyr_y,a.gyr_z,a.acc_x,a.acc_y,a.acc_z\n");
    let n = (seconds * 100.0) as usize;
    for k in 0..n {
        let w = if k > 200 { 0.3 } else { 0.0 };
        text.push_str(&format!("{},{w},0,0,0,0,9.81\n", k as f64 * 0.01));
    }
    if bad_last_row {
        text.push_str(&format!("{},x,0,0,0,0,9.81\n", n as f64 * 0.01));
    }
    text
}

#[test]
fn a_failed_replay_leaves_an_existing_output_as_it_was() {
    let d = tmp("outputs-failed-replay");
    let good = d.join("good.csv");
    let bad = d.join("bad.csv");
    std::fs::write(&good, csv_recording(20.0, false)).unwrap();
    std::fs::write(&bad, csv_recording(20.0, true)).unwrap();
    let est = d.join("est.csv");
    ok(&[
        "replay",
        good.to_str().unwrap(),
        "--out",
        est.to_str().unwrap(),
        "-q",
    ]);
    let before = std::fs::read(&est).unwrap();
    assert!(before.len() > 10_000, "{}", before.len());

    let e = fails(&[
        "replay",
        bad.to_str().unwrap(),
        "--out",
        est.to_str().unwrap(),
    ]);
    let partial = d.join("est.partial.csv");
    assert!(e.contains("bad.csv:2002: column 'a.gyr_x'"), "{e}");
    assert!(
        e.contains("est.csv is left as it was; the output so far is in")
            && e.contains("est.partial.csv"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(&est).unwrap(),
        before,
        "the old output is intact"
    );
    let partial_rows = lines(&partial);
    assert!(partial_rows.len() > 1900, "{}", partial_rows.len());
    assert_eq!(
        partial_rows[0],
        lines(&est)[0],
        "the partial file has the header"
    );

    // A successful replay replaces it (and leaves no partial file behind).
    std::fs::remove_file(&partial).unwrap();
    let short = d.join("short.csv");
    std::fs::write(&short, csv_recording(5.0, false)).unwrap();
    ok(&[
        "replay",
        short.to_str().unwrap(),
        "--out",
        est.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(lines(&est).len(), 501);
    assert!(!partial.exists());

    // A new output of a failed replay keeps what was written, under its own name.
    let fresh = d.join("fresh.csv");
    let e = fails(&[
        "replay",
        bad.to_str().unwrap(),
        "--out",
        fresh.to_str().unwrap(),
    ]);
    assert!(e.contains("the output so far stays readable in"), "{e}");
    assert!(lines(&fresh).len() > 1900);
}

#[test]
fn estimates_on_stdout_carry_no_error_table() {
    let d = tmp("outputs-stdout");
    let rec = d.join("gt.csv");
    // Ground truth (identity; the sensor rests flat) makes replay print an error table.
    let mut text = String::from(
        "t,a.gyr_x,a.gyr_y,a.gyr_z,a.acc_x,a.acc_y,a.acc_z,gt.a.quat_w,gt.a.quat_x,gt.a.quat_y,gt.a.quat_z\n",
    );
    for k in 0..500 {
        text.push_str(&format!("{},0,0,0,0,0,9.81,1,0,0,0\n", k as f64 * 0.01));
    }
    std::fs::write(&rec, text).unwrap();
    let (stdout, stderr) = ok_output(&["replay", rec.to_str().unwrap(), "-q"]);
    assert!(
        stdout.contains("error table"),
        "without --out - it is on stdout: {stdout}"
    );
    assert!(!stderr.contains("error table"), "{stderr}");
    let (stdout, stderr) = ok_output(&["replay", rec.to_str().unwrap(), "--out", "-", "-q"]);
    assert!(
        !stdout.contains("error table") && !stdout.contains("rmse"),
        "{stdout}"
    );
    assert!(stdout.starts_with("t,a.quat_w"), "{}", &stdout[..40]);
    assert_eq!(stdout.lines().count(), 501);
    assert!(
        stderr.contains("error table") && stderr.contains("a total"),
        "{stderr}"
    );
}

#[test]
fn calibrate_refuses_to_write_over_what_it_reads_and_to_calibrate_nothing() {
    let d = tmp("outputs-calibrate");
    let rec = d.join("rec.csv");
    std::fs::write(&rec, csv_recording(10.0, false)).unwrap();
    let chain = d.join("chain.toml");
    let chain_text = "[[segment]]\nname = \"body\"\nsensor = \"a\"\n";
    std::fs::write(&chain, chain_text).unwrap();
    let (r, c) = (rec.to_str().unwrap(), chain.to_str().unwrap());

    let e = fails(&["calibrate", r, "--chain", c, "--rest", "0:1.5", "--out", c]);
    assert!(e.contains("--out is the --chain file itself"), "{e}");
    assert_eq!(std::fs::read_to_string(&chain).unwrap(), chain_text);
    let e = fails(&[
        "calibrate",
        r,
        "--rest",
        "0:1.5",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(e.contains("is a directory"), "{e}");

    // A segment the recording never reaches, and a recording without rows.
    let e = fails(&[
        "calibrate",
        r,
        "--rest",
        "0:1.5",
        "--move",
        "20:30",
        "--out",
        "x.toml",
    ]);
    assert!(
        e.contains("the --move segment starts at 20.000 s, after the recording ends"),
        "{e}"
    );
    let header_only = d.join("header.csv");
    std::fs::write(
        &header_only,
        "t,a.gyr_x,a.gyr_y,a.gyr_z,a.acc_x,a.acc_y,a.acc_z\n",
    )
    .unwrap();
    let h = header_only.to_str().unwrap();
    let e = fails(&["calibrate", h, "--out", d.join("h.toml").to_str().unwrap()]);
    assert!(e.contains("header.csv: no samples in the recording"), "{e}");
    assert!(!d.join("h.toml").exists());
    let e = fails(&["replay", h]);
    assert!(e.contains("header.csv: no samples in the recording"), "{e}");

    // `--out -`: the calibration on stdout, which `replay` then accepts from a file.
    let (toml, _) = ok_output(&["calibrate", r, "--rest", "0:1.5", "--out", "-"]);
    assert!(
        toml.contains("format = \"imu-chain-calibration\""),
        "{toml}"
    );
    let cal = d.join("cal.toml");
    std::fs::write(&cal, &toml).unwrap();
    ok(&["replay", r, "--calibration", cal.to_str().unwrap(), "-q"]);
    // A calibration for a sensor the recording lacks is not applied, and replay says so.
    let other = d.join("other.toml");
    std::fs::write(&other, toml.replace("[sensor.a]", "[sensor.nosuch]")).unwrap();
    let (_, stderr) = ok_output(&["replay", r, "--calibration", other.to_str().unwrap()]);
    assert!(
        stderr.contains("the calibration's sensor 'nosuch' is not in the recording (it has: a)"),
        "{stderr}"
    );
}

#[test]
fn record_refuses_a_wrong_chain_before_creating_its_output() {
    let d = tmp("outputs-record-chain");
    let chain = d.join("knee.toml");
    std::fs::write(
        &chain,
        "[[segment]]\nname = \"thigh\"\nsensor = \"femur\"\n\n[[segment]]\nname = \"shank\"\nsensor = \"tibia\"\n\n[[joint]]\nname = \"knee\"\nparent = \"thigh\"\nchild = \"shank\"\nkind = \"hinge\"\n",
    )
    .unwrap();
    let out = d.join("run.mcap");
    let e = fails(&[
        "record",
        "--sim",
        "fanuc-exp2",
        "--fast",
        "--duration",
        "1",
        "--chain",
        chain.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        e.contains("segment 'thigh' uses sensor 'femur', which the recording lacks"),
        "{e}"
    );
    assert!(!out.exists(), "no stub recording is left behind");
    for bad in ["0", "-5", "NaN"] {
        let e = fails(&[
            "record",
            "--sim",
            "rest",
            &format!("--duration={bad}"),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(e.contains(&format!("--duration {bad}")), "{e}");
    }
    // The extension is recognised whatever its case (as replay's is).
    let upper = d.join("RUN.MCAP");
    ok(&[
        "record",
        "--sim",
        "rest",
        "--fast",
        "--duration",
        "1",
        "-q",
        "--out",
        upper.to_str().unwrap(),
    ]);
    assert!(ok(&["info", upper.to_str().unwrap()]).contains("/raw/serial"));
}

#[test]
fn sigterm_closes_the_recording_like_ctrl_c() {
    let d = tmp("outputs-sigterm");
    let out = d.join("term.mcap");
    let mut child = Command::new(bin())
        .args(["record", "--sim", "rest", "--duration", "60", "-q", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let pid = child.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "record exits cleanly on SIGTERM: {status:?}"
    );
    let info = ok(&["info", out.to_str().unwrap()]);
    assert!(
        !info.contains("TRUNCATED") && info.contains("/raw/serial"),
        "{info}"
    );
}

#[test]
fn an_empty_mcap_and_a_chain_given_as_calibration_say_what_they_are() {
    let d = tmp("outputs-wrong-inputs");
    let empty = d.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    for cmd in ["info", "replay"] {
        let e = fails(&[cmd, empty.to_str().unwrap()]);
        assert!(
            e.contains("empty.mcap") && e.contains("empty file (0 bytes)"),
            "{e}"
        );
    }
    let rec = d.join("rec.csv");
    std::fs::write(&rec, csv_recording(3.0, false)).unwrap();
    let chain = d.join("chain.toml");
    std::fs::write(&chain, "[[segment]]\nname = \"body\"\nsensor = \"a\"\n").unwrap();
    let e = fails(&[
        "replay",
        rec.to_str().unwrap(),
        "--calibration",
        chain.to_str().unwrap(),
    ]);
    assert!(
        e.contains("chain.toml: this is a chain file") && e.contains("give it as --chain"),
        "{e}"
    );
}
