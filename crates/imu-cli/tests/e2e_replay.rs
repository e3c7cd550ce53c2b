//! End-to-end: the real `imu-cli` binary on simulated captures, outside readers and error cases.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::*;

#[test]
fn replay_of_every_format_agrees_and_mcap_is_valid() {
    let d = tmp("formats");
    let bin_path = d.join("cap.bin");
    let chain = simulate("fanuc-exp1", 12.0, &bin_path);
    let chain = chain.to_str().unwrap();
    // .bin → estimates CSV.
    let a = d.join("a.csv");
    replay_to(
        &bin_path,
        &a,
        &["--chain", chain, "--scenario", "fanuc-exp1"],
    );
    let rows_a = lines(&a);
    assert!(rows_a.len() > 1000, "{}", rows_a.len());
    assert!(
        rows_a[0].starts_with("t,s3.quat_w,s3.quat_x,s3.quat_y,s3.quat_z,s2.quat_w"),
        "{}",
        rows_a[0]
    );
    assert!(rows_a[0].contains(",j5.angle"), "{}", rows_a[0]);
    // The thesis module's 2-axis gyros: its hinges run the pure differential method, which the
    // joint's flags column tells (never FUSION_CORRECTED; the gravity start's yaw is assumed).
    let col = rows_a[0].split(',').position(|c| c == "j5.flags").unwrap();
    let j5_flags: Vec<u16> = rows_a[1..]
        .iter()
        .map(|r| r.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    let fused = imu_core::tracker::JointFlags::FUSION_CORRECTED;
    let yaw = imu_core::tracker::JointFlags::YAW_ASSUMED;
    assert!(j5_flags.iter().all(|f| f & fused == 0));
    assert!(j5_flags.iter().filter(|f| **f & yaw != 0).count() > j5_flags.len() * 9 / 10);
    // .bin → MCAP with pipeline outputs, then MCAP → CSV: the same estimates.
    let m = d.join("out.mcap");
    replay_to(
        &bin_path,
        &m,
        &["--chain", chain, "--scenario", "fanuc-exp1"],
    );
    let b = d.join("b.csv");
    replay_to(&m, &b, &[]);
    assert_same(
        &rows_a,
        &lines(&b),
        "replaying the MCAP (its raw bytes) must equal replaying the capture",
    );
    let info = ok(&["info", m.to_str().unwrap()]);
    assert!(
        info.contains("/raw/serial") && info.contains("foxglove.FrameTransforms"),
        "{info}"
    );
    assert!(
        info.contains("rate_hz") && info.contains("gaps") && info.contains("max_gap_ms"),
        "{info}"
    );
    assert!(
        info.contains("s3") && info.contains("0 decode errors"),
        "{info}"
    );
    if let Some(report) = validate_mcap(&m, false) {
        assert_eq!(report["problems"].as_array().unwrap().len(), 0, "{report}");
        assert!(report["topics"]["/tf"].as_u64().unwrap() > 1000, "{report}");
        assert!(
            report["topics"]["/joints"].as_u64().unwrap() > 1000,
            "{report}"
        );
        assert!(
            report["topics"]["/imu/s3/raw"].as_u64().unwrap() > 1000,
            "{report}"
        );
        let meta: Vec<&str> = report["metadata"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        assert!(
            meta.contains(&"imu-chain") && meta.contains(&"chain"),
            "{report}"
        );
    }
    // A truncated copy: our reader and the Python non-seeking reader both read up to the cut.
    let bytes = std::fs::read(&m).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let info = ok(&["info", cut.to_str().unwrap()]);
    assert!(info.contains("TRUNCATED"), "{info}");
    let c = d.join("c.csv");
    replay_to(&cut, &c, &[]);
    let rows_c = lines(&c);
    assert!(
        rows_c.len() > 100 && rows_c.len() < rows_a.len(),
        "{}",
        rows_c.len()
    );
    assert_eq!(
        rows_c[1..50],
        rows_a[1..50],
        "the readable part replays identically"
    );
    if let Some(report) = validate_mcap(&cut, true) {
        assert!(report["messages"].as_u64().unwrap() > 100, "{report}");
        assert_eq!(report["problems"].as_array().unwrap().len(), 0, "{report}");
    }
}

#[test]
fn candump_round_trip_through_python_can() {
    let d = tmp("candump");
    let log = d.join("ours.log");
    let chain = simulate("fanuc-exp2", 6.0, &log);
    let chain = chain.to_str().unwrap();
    let a = d.join("a.csv");
    replay_to(&log, &a, &["--chain", chain, "--scenario", "fanuc-exp2"]);
    assert!(lines(&a).len() > 500);
    let Some(py) = python_with(&["can"]) else {
        return;
    };
    // python-can reads our log and writes its own (an outside client's candump writer).
    let theirs = d.join("theirs.log");
    let script = "import can, sys\n\
        n = 0\n\
        with can.CanutilsLogWriter(sys.argv[2], channel='can0') as w:\n\
        \x20   for msg in can.CanutilsLogReader(sys.argv[1]):\n\
        \x20       w.on_message_received(msg); n += 1\n\
        print(n)\n";
    let o = Command::new(py)
        .args([
            "-c",
            script,
            log.to_str().unwrap(),
            theirs.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let n: usize = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
    let log_lines = lines(&log).iter().filter(|l| !l.trim().is_empty()).count();
    assert_eq!(n, log_lines, "python-can parsed every line of our log");
    let b = d.join("b.csv");
    replay_to(&theirs, &b, &["--chain", chain, "--scenario", "fanuc-exp2"]);
    assert_same(
        &lines(&a),
        &lines(&b),
        "python-can's log replays exactly like ours",
    );
}

#[test]
fn shared_recordings_replay() {
    let Some(data) = shared_data() else { return };
    let d = tmp("shared");
    let mut n = 0;
    for entry in std::fs::read_dir(&data).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if !name.ends_with(".csv.gz") {
            continue;
        }
        let out = d.join(name.replace(".csv.gz", ".est.csv"));
        let mut args = vec![
            "replay",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        let knee = data.join("movella_knee.toml");
        if name.starts_with("movella") {
            args.extend(["--chain", knee.to_str().unwrap()]);
        }
        let stdout = ok(&args);
        let rows = lines(&out);
        let input_rows = {
            let r = flate2::read::GzDecoder::new(std::fs::File::open(&p).unwrap());
            BufReader::new(r)
                .lines()
                .map(Result::unwrap)
                .filter(|l| !l.starts_with('#'))
                .count()
                - 1
        };
        assert_eq!(
            rows.len() - 1,
            input_rows,
            "{name}: one estimate row per input row"
        );
        if name.starts_with("broad") {
            assert!(
                stdout.contains("imu total") && stdout.contains("imu inclination"),
                "{name}: {stdout}"
            );
            let total: f64 = stdout
                .lines()
                .find(|l| l.starts_with("imu total"))
                .and_then(|l| l.split_whitespace().last())
                .and_then(|v| v.parse().ok())
                .unwrap();
            assert!(
                total.is_finite() && total < 90.0,
                "{name}: total RMSE {total}"
            );
            eprintln!(
                "{name}: {}",
                stdout.lines().skip(2).collect::<Vec<_>>().join(" | ")
            );
        }
        if name.starts_with("movella") {
            assert!(rows[0].contains("knee.angle"), "{}", rows[0]);
        }
        n += 1;
    }
    assert!(n >= 3, "expected the shared recordings, found {n}");
}

#[test]
fn bad_inputs_give_one_clear_error() {
    let d = tmp("errors");
    let p = |n: &str| d.join(n);
    std::fs::write(p("nohdr.csv"), "# rate_hz: 10\nx,a.gyr_x\n0,1\n").unwrap();
    let e = fails(&["replay", p("nohdr.csv").to_str().unwrap()]);
    assert!(
        e.contains("nohdr.csv:2: bad header") && e.contains("no 't' column"),
        "{e}"
    );
    std::fs::write(p("nan.csv"), "t,a.gyr_x,a.gyr_y\n0,1,2\n0.1,abc,2\n").unwrap();
    let e = fails(&["replay", p("nan.csv").to_str().unwrap()]);
    assert!(
        e.contains("nan.csv:3: column 'a.gyr_x': value 'abc': not a number"),
        "{e}"
    );
    std::fs::write(p("short.csv"), "t,a.gyr_x,a.gyr_y\n0,1,2\n0.1,2\n").unwrap();
    let e = fails(&["replay", p("short.csv").to_str().unwrap()]);
    assert!(
        e.contains("short.csv:3 (byte ") && e.contains("2 fields, the header has 3"),
        "{e}"
    );
    // An output that is the input itself (or a link to it) would destroy the recording.
    std::fs::write(p("keep.csv"), "t,a.gyr_x,a.gyr_y\n0,1,2\n0.1,2,3\n").unwrap();
    let kept = std::fs::read(p("keep.csv")).unwrap();
    let link = p("keep-link.csv");
    std::fs::hard_link(p("keep.csv"), &link).unwrap();
    for out in [p("keep.csv"), link.clone()] {
        for command in ["replay", "calibrate"] {
            let e = fails(&[
                command,
                p("keep.csv").to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(
                e.contains("--out is the input recording itself") && e.contains("keep"),
                "{command}: {e}"
            );
        }
        assert_eq!(
            std::fs::read(p("keep.csv")).unwrap(),
            kept,
            "the input is intact"
        );
    }
    // An output that cannot be written is refused before the first passes over the input
    // (a 9-axis recording's magnetometer pass says nothing then).
    let nine_axis = root().join("fixtures/sim-imu9-random.csv");
    for (out, why) in [
        (p("no-such-dir").join("est.csv"), "does not exist"),
        (p("est.txt"), "must end in .csv or .mcap"),
    ] {
        let e = fails(&[
            "replay",
            nine_axis.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(e.contains(why) && !e.contains("magnetometer of"), "{e}");
    }
    let e = fails(&[
        "calibrate",
        nine_axis.to_str().unwrap(),
        "--out",
        p("no-such-dir").join("cal.toml").to_str().unwrap(),
    ]);
    assert!(e.contains("does not exist") && !e.contains("note:"), "{e}");
    // Replaying `input` with the chain `toml` (written to `name`) fails; returns stderr.
    let chain_fails = |input: &std::path::Path, name: &str, toml: &str| {
        std::fs::write(p(name), toml).unwrap();
        fails(&[
            "replay",
            input.to_str().unwrap(),
            "--chain",
            p(name).to_str().unwrap(),
        ])
    };
    // A chain that names a sensor the recording lacks.
    std::fs::write(
        p("ok.csv"),
        "t,a.gyr_x,a.gyr_y,a.gyr_z\n0,0,0,0\n0.1,0,0,0\n",
    )
    .unwrap();
    let e = chain_fails(
        &p("ok.csv"),
        "chain.toml",
        "[[segment]]\nname = \"upper\"\nsensor = \"a\"\n\n[[segment]]\nname = \"lower\"\nsensor = \"b\"\n",
    );
    assert!(
        e.contains(
            "chain.toml: segment 'lower' uses sensor 'b', which the recording lacks (it has: a)"
        ),
        "{e}"
    );
    // A chain file with a typo names line and key.
    let e = chain_fails(
        &p("ok.csv"),
        "typo.toml",
        "[[segment]]\nname = \"upper\"\nsnesor = \"a\"\n",
    );
    assert!(e.contains("typo.toml:3: key 'snesor'"), "{e}");
    // Raw data with a chain naming a module that never sends.
    let cap = p("cap.bin");
    simulate("fanuc-exp1", 3.0, &cap);
    let e = chain_fails(
        &cap,
        "raw_chain.toml",
        "[[segment]]\nname = \"x\"\nsensor = \"m9\"\n",
    );
    assert!(
        e.contains("uses sensor 'm9', which the recording lacks (it has: m3, m2)"),
        "{e}"
    );
    // Digital gyros read with the default (thesis) hardware: every sample refused, said so.
    let digital = p("digital.bin");
    simulate("chain5", 2.0, &digital);
    let e = fails(&["replay", digital.to_str().unwrap()]);
    assert!(
        e.contains("every sample was refused")
            && e.contains("gyro model mismatch")
            && e.contains("--scenario"),
        "{e}"
    );
    ok(&[
        "replay",
        digital.to_str().unwrap(),
        "--scenario",
        "chain5",
        "-q",
    ]);
    // Not an MCAP file; a flipped byte in a chunk.
    std::fs::write(
        p("junk.mcap"),
        b"\x89MCAP0\r\nthis is not really an mcap file",
    )
    .unwrap();
    let e = fails(&["info", p("junk.mcap").to_str().unwrap()]);
    assert!(e.contains("junk.mcap: corrupt MCAP near byte"), "{e}");
    let m = p("good.mcap");
    replay_to(&cap, &m, &["-q"]);
    let mut bytes = std::fs::read(&m).unwrap();
    let at = bytes.len() / 3;
    bytes[at] ^= 0x5A;
    std::fs::write(p("flip.mcap"), &bytes).unwrap();
    let e = fails(&["replay", p("flip.mcap").to_str().unwrap()]);
    assert!(e.contains("flip.mcap: corrupt MCAP near byte"), "{e}");
    // Unknown file type, missing file.
    std::fs::write(p("what.xyz"), [0u8, 1, 2, 3]).unwrap();
    let e = fails(&["replay", p("what.xyz").to_str().unwrap()]);
    assert!(e.contains("what.xyz: unknown file type"), "{e}");
    let e = fails(&["info", p("missing.csv").to_str().unwrap()]);
    assert!(e.contains("missing.csv: cannot open"), "{e}");
    // A bad row in the middle: the error names it, and the partial MCAP output stays readable.
    let mut text = String::from("t,a.gyr_x,a.gyr_y,a.gyr_z,a.acc_x,a.acc_y,a.acc_z\n");
    for k in 0..3000 {
        text.push_str(&format!("{},0.01,0,0,0,0,9.81\n", k as f64 * 0.01));
    }
    text.push_str("30.5,x,0,0,0,0,9.81\n");
    std::fs::write(p("late.csv"), &text).unwrap();
    let partial = p("partial.mcap");
    let e = fails(&[
        "replay",
        p("late.csv").to_str().unwrap(),
        "--out",
        partial.to_str().unwrap(),
    ]);
    assert!(e.contains("late.csv:3002: column 'a.gyr_x'"), "{e}");
    let info = ok(&["info", partial.to_str().unwrap()]);
    assert!(
        info.contains("/orientation/a") && !info.contains("TRUNCATED"),
        "{info}"
    );
    if let Some(report) = validate_mcap(&partial, false) {
        assert!(
            report["topics"]["/orientation/a"].as_u64().unwrap() >= 2900,
            "{report}"
        );
    }
    // A gzip recording cut short (a copy that did not finish): the rows before the cut are
    // processed and written, the error names the line and byte where the text ended.
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut gz, text.as_bytes()).unwrap();
    let full = gz.finish().unwrap();
    std::fs::write(p("cut.csv.gz"), &full[..full.len() / 2]).unwrap();
    let est = p("cut_est.csv");
    let e = fails(&[
        "replay",
        p("cut.csv.gz").to_str().unwrap(),
        "--out",
        est.to_str().unwrap(),
    ]);
    assert!(
        e.contains("cut.csv.gz:") && e.contains("read failed") && e.contains("truncated"),
        "{e}"
    );
    let line: usize = e
        .split("cut.csv.gz:")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no line in {e}"));
    assert!(line > 100 && line < 3002, "{e}");
    let written = std::fs::read_to_string(&est).unwrap();
    let rows = written.lines().count() - 1;
    // (Lines 2 .. line − 1 are complete rows; one estimate row per sample.)
    assert!(
        rows <= line - 2 && rows + 10 >= line - 2,
        "{rows} rows for a cut at line {line}"
    );
    // Output of a wrong kind.
    let e = fails(&[
        "replay",
        p("ok.csv").to_str().unwrap(),
        "--out",
        p("x.txt").to_str().unwrap(),
    ]);
    assert!(e.contains("x.txt: output must end in .csv or .mcap"), "{e}");
}

#[test]
fn closed_pipe_is_success() {
    let d = tmp("pipe");
    let mut text = String::from("t,a.gyr_x,a.gyr_y\n");
    // Far more than a pipe buffer (64 KiB) of output, so the writer meets the closed pipe.
    for k in 0..20_000 {
        text.push_str(&format!("{},0,0\n", k as f64 * 0.01));
    }
    std::fs::write(d.join("r.csv"), text).unwrap();
    std::fs::write(
        d.join("c.toml"),
        "[[segment]]\nname = \"s\"\nsensor = \"a\"\n",
    )
    .unwrap();
    // `calibrate` then `replay --out /dev/stdout | head -1`.
    let cal = d.join("cal.toml");
    ok(&[
        "calibrate",
        d.join("r.csv").to_str().unwrap(),
        "--rest",
        "0:1.5",
        "--out",
        cal.to_str().unwrap(),
    ]);
    let mut child = Command::new(bin())
        .args([
            "replay",
            d.join("r.csv").to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "--out",
            "-",
            "-q",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    if !first.starts_with("t,a.quat_w") {
        let out = child.wait_with_output().unwrap();
        panic!(
            "first line {first:?}; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn calibrate_writes_bias_and_axis_that_replay_accepts() {
    let d = tmp("calibrate");
    // 3 s at rest with a constant gyro bias, then 2 s turning about the sensor's y axis. At
    // 1.5 s the gyro x of `s` throws one spike of +100 °/s, as the thesis's modules do: the
    // pipeline's median removes it, so it must not reach the calibration (before, `calibrate`
    // read the raw samples and refused the rest: standard deviation 0.078 rad/s > 0.05).
    let bias = [0.02, -0.01, 0.005];
    let mut text = String::from(
        "# rate_hz: 100\nt,s.acc_x,s.acc_y,s.acc_z,s.gyr_x,s.gyr_y,s.gyr_z,p.acc_x,p.acc_y,p.acc_z,p.gyr_x,p.gyr_y,p.gyr_z\n",
    );
    for k in 0..500 {
        let t = k as f64 * 0.01;
        let w = if t >= 3.0 { 1.0 } else { 0.0 };
        let n = ((k * 7919) % 13) as f64 * 1e-4 - 6e-4;
        // Turning about y by theta: gravity in the sensor frame is [-g sin theta, 0, g cos theta].
        let theta = (t - 3.0).max(0.0) * w;
        let (gx, gz) = (-9.81 * theta.sin(), 9.81 * theta.cos());
        let spike = if k == 150 { 1.745 } else { 0.0 };
        text.push_str(&format!(
            "{t:.2},{gx},0,{gz},{},{},{},0,0,9.81,{},{},{}\n",
            bias[0] + n + spike,
            bias[1] + w - n,
            bias[2] + n,
            n,
            -n,
            n
        ));
    }
    std::fs::write(d.join("cal.csv"), text).unwrap();
    // A hinge between the segments of `p` and `s`, with `axis_line` (if any) in its table.
    let chain = |name: &str, axis_line: &str| {
        let path = d.join(name);
        std::fs::write(
            &path,
            format!(
                "[[segment]]\nname = \"base\"\nsensor = \"p\"\n\n[[segment]]\nname = \"link\"\nsensor = \"s\"\n\n[[joint]]\nname = \"hinge\"\nparent = \"base\"\nchild = \"link\"\nkind = \"hinge\"\n{axis_line}"
            ),
        )
        .unwrap();
        path
    };
    // `calibrate` over the rest and the move with `chain`, into `out`; returns the file's text
    // and its parse.
    let calibrate = |chain: &std::path::Path, out: &std::path::Path| {
        ok(&[
            "calibrate",
            d.join("cal.csv").to_str().unwrap(),
            "--rest",
            "0:2.5",
            "--move",
            "3.1:4.9",
            "--chain",
            chain.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let text = std::fs::read_to_string(out).unwrap();
        let cal = imu_io::calibration::CalibrationFile::parse(out, &text).unwrap();
        (text, cal)
    };
    let c = chain("c.toml", "");
    let out = d.join("cal.toml");
    let (text, cal) = calibrate(&c, &out);
    let s = cal.sensor["s"];
    for (got, want) in s.gyr_bias_rad_s.iter().zip(bias) {
        assert!((got - want as f32).abs() < 1e-3, "{text}");
    }
    let axis = cal.joint["hinge"].axis;
    assert!(axis[1] > 0.999, "{text}");
    let est = d.join("est.csv");
    replay_to(
        &d.join("cal.csv"),
        &est,
        &[
            "--chain",
            c.to_str().unwrap(),
            "--calibration",
            out.to_str().unwrap(),
        ],
    );
    let rows = lines(&est);
    let col = rows[0].split(',').position(|c| c == "hinge.angle").unwrap();
    let angle: f64 = rows
        .last()
        .unwrap()
        .split(',')
        .nth(col)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (angle - 2.0).abs() < 0.1,
        "2 s at 1 rad/s about the calibrated axis: {angle}"
    );
    // With the hinge axis declared (segment x) the move yields the sensor's mount instead:
    // the measured axis (sensor y) must map onto segment x.
    let (text2, cal2) = calibrate(
        &chain("c2.toml", "axis = [1.0, 0.0, 0.0]\n"),
        &d.join("cal2.toml"),
    );
    let m = cal2.sensor["s"].mount.expect("mount from the move");
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        m[0], m[1], m[2], m[3],
    ));
    let mapped = q * nalgebra::Vector3::new(0.0f32, 1.0, 0.0);
    assert!(
        mapped.x > 0.999,
        "sensor y must map to segment x: {mapped:?} {text2}"
    );
    // A rest segment that is not at rest is refused with the reason.
    let e = fails(&[
        "calibrate",
        d.join("cal.csv").to_str().unwrap(),
        "--rest",
        "2.5:4.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("sensor 's'") && e.contains("refused"), "{e}");
}

#[test]
fn calibrate_leaves_a_spike_the_median_lets_through_out_of_the_rest() {
    // 3 s of rest at 100 Hz with two +100 °/s spikes in consecutive samples on gyro x: a
    // 3-sample median cannot remove a pair. Its spike gate, which keeps the integral of what
    // it passes, turns the pair into readings of about +200, +100 and −100 °/s (the first
    // spike held back and added to the second, then the return taken for a spike of its own).
    // Before, those put the x standard deviation at 0.25 rad/s and the rest was refused.
    let d = tmp("calibrate-outlier");
    let bias = [0.02, -0.01, 0.005];
    let mut text =
        String::from("# rate_hz: 100\nt,s.acc_x,s.acc_y,s.acc_z,s.gyr_x,s.gyr_y,s.gyr_z\n");
    for k in 0..300 {
        let n = ((k * 7919) % 13) as f64 * 1e-4 - 6e-4;
        let spike = if k == 150 || k == 151 { 1.745 } else { 0.0 };
        text.push_str(&format!(
            "{:.2},0,0,9.81,{},{},{}\n",
            k as f64 * 0.01,
            bias[0] + n + spike,
            bias[1] - n,
            bias[2] + n
        ));
    }
    std::fs::write(d.join("rest.csv"), text).unwrap();
    let out = d.join("cal.toml");
    let (_, stderr) = ok_output(&[
        "calibrate",
        d.join("rest.csv").to_str().unwrap(),
        "--rest",
        "0:3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        stderr.contains("sensor 's': 3 isolated outlier reading(s) left out of the rest statistics (gyro x y z [3, 0, 0]"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let cal = imu_io::calibration::CalibrationFile::parse(&out, &text).unwrap();
    for (got, want) in cal.sensor["s"].gyr_bias_rad_s.iter().zip(bias) {
        // (The three readings alone would move the mean by 3.5 / 300 = 0.012 rad/s.)
        assert!((got - want as f32).abs() < 1e-3, "{text}");
    }
}

#[test]
fn mag_heading_option_reaches_spherical_joints_only() {
    // The simulated human arm has 9-axis modules, a spherical shoulder and two hinges.
    let dir = tmp("mag_heading");
    let csv = dir.join("arm.csv");
    let chain = simulate("human-arm", 8.0, &csv);
    let (plain, mag) = (dir.join("plain.csv"), dir.join("mag.csv"));
    let c = chain.to_str().unwrap();
    replay_to(&csv, &plain, &["--chain", c, "--quiet"]);
    replay_to(&csv, &mag, &["--chain", c, "--quiet", "--mag-heading"]);
    let (a, b) = (lines(&plain), lines(&mag));
    assert_eq!(a.len(), b.len());
    let header: Vec<&str> = a[0].split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name} in {}", a[0]))
    };
    let differs = |name: &str| {
        let k = col(name);
        a[1..]
            .iter()
            .zip(&b[1..])
            .any(|(x, y)| x.split(',').nth(k) != y.split(',').nth(k))
    };
    // The start's relative yaw now comes from the fields: the shoulder's angles change.
    assert!(differs("shoulder.yaw") || differs("shoulder.roll") || differs("shoulder.pitch"));
    // Hinges with an axis run the fused hinge method, which does not read the fields.
    assert!(!differs("elbow.angle"), "elbow changed");
    assert!(!differs("wrist.angle"), "wrist changed");
}

/// Runs `imu-cli ARGS` with a pseudo-terminal as its stdin, stdout and stderr (Python's `pty`,
/// an outside client) and returns everything it wrote there; `None` (skipped) without Python.
fn on_a_terminal(args: &[&str]) -> Option<String> {
    const RUN: &str = "import os, pty, sys\n\
pid, fd = pty.fork()\n\
if pid == 0:\n    os.execv(sys.argv[1], sys.argv[1:])\n\
out = b''\n\
while True:\n    try:\n        data = os.read(fd, 65536)\n    except OSError:\n        break\n    if not data:\n        break\n    out += data\n\
_, status = os.waitpid(pid, 0)\n\
sys.stdout.buffer.write(out)\n\
sys.exit(os.waitstatus_to_exitcode(status))\n";
    let py = python_with(&["pty"])?;
    let out = Command::new(py)
        .args(["-c", RUN, bin()])
        .args(args)
        .output()
        .expect("run python");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{args:?} on a terminal failed: {text}"
    );
    Some(text)
}

/// On a terminal each pass over the input shows a progress bar named after what it does —
/// the hinge axes, the magnetometer calibration, the replay itself — over the bytes of the
/// file, gzip included; `--quiet` shows none, nor does a stderr that is no terminal.
#[test]
fn each_pass_over_the_input_shows_a_named_progress_bar_on_a_terminal() {
    let d = tmp("progress-bars");
    let input = root().join("fixtures/real_movella_knee1.csv.gz");
    let chain = root().join("fixtures/real_movella_knee.toml");
    let out = d.join("est.csv");
    let args = [
        "replay",
        input.to_str().unwrap(),
        "--chain",
        chain.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let Some(shown) = on_a_terminal(&args) else {
        return;
    };
    let total = format!(
        "/{:.2} KiB",
        std::fs::metadata(&input).unwrap().len() as f64 / 1024.0
    );
    for pass in ["hinge axes: ", "magnetometer calibration: ", "replay: "] {
        let bars: Vec<&str> = shown
            .split(['\r', '\n'])
            .filter(|l| l.contains(pass))
            .collect();
        assert!(!bars.is_empty(), "no bar for {pass:?} in {shown:?}");
        assert!(
            bars.iter().any(|l| l.contains(&total) && l.contains("ETA")),
            "{pass:?}: no bar over the file's {total}: {bars:?}"
        );
    }
    assert!(lines(&out).len() > 1000);
    let mut quiet = args.to_vec();
    quiet.push("--quiet");
    let shown = on_a_terminal(&quiet).unwrap();
    assert!(
        !shown.contains("replay: ") && !shown.contains("ETA"),
        "{shown:?}"
    );
    let (_, stderr) = ok_output(&args);
    assert!(
        !stderr.contains("replay: ") && !stderr.contains("ETA"),
        "{stderr:?}"
    );
}

/// A chain that declares where it starts (`start_deg`, imu-io's chain TOML) reads its joint
/// angles from there: the human arm's elbow 30° more, the shoulder `R_start·R_since`, every
/// orientation as without it.
#[test]
fn declared_start_angles_move_only_the_origin_of_the_joint_angles() {
    let d = tmp("start-angles");
    let input = root().join("fixtures/sim-human-arm.csv");
    let plain_chain = root().join("fixtures/sim-human-arm.chain.toml");
    let text = std::fs::read_to_string(&plain_chain).unwrap();
    let declared = text
        .replace(
            "kind = \"spherical\"",
            "kind = \"spherical\"\nstart_deg = [10.0, -20.0, 30.0]",
        )
        .replace(
            "axis = [0.000000000, 1.000000000, 0.000000000]",
            "axis = [0.000000000, 1.000000000, 0.000000000]\nstart_deg = 30",
        );
    assert_ne!(declared, text);
    let declared_chain = d.join("declared.toml");
    std::fs::write(&declared_chain, declared).unwrap();
    let table = |chain: &std::path::Path, out: &str| {
        let out = d.join(out);
        let stdout = replay_to(&input, &out, &["--chain", chain.to_str().unwrap()]);
        // The excerpt is the scenario's start rest: its ground truth marks no movement, and
        // the table says so instead of printing NaN.
        assert!(
            stdout.contains("error table: nothing to score (no row has gt.movement == 1")
                && !stdout.contains("NaN"),
            "{stdout}"
        );
        let rows = lines(&out);
        let header: Vec<String> = rows[0].split(',').map(str::to_string).collect();
        let values: Vec<Vec<f64>> = rows[1..]
            .iter()
            .map(|r| {
                r.split(',')
                    .map(|v| v.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        (header, values)
    };
    let (header, a) = table(&plain_chain, "plain.csv");
    let (header_b, b) = table(&declared_chain, "declared.csv");
    assert_eq!(header, header_b);
    assert_eq!(a.len(), b.len());
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let zyx = |r: f64, p: f64, y: f64| {
        nalgebra::UnitQuaternion::from_euler_angles(r, p, y) // Rz(y)·Ry(p)·Rx(r)
    };
    let start = zyx(10f64.to_radians(), -20f64.to_radians(), 30f64.to_radians());
    let (elbow, sh) = (
        col("elbow.angle"),
        [
            col("shoulder.roll"),
            col("shoulder.pitch"),
            col("shoulder.yaw"),
        ],
    );
    let mut compared = 0;
    for (ra, rb) in a.iter().zip(&b) {
        if !(ra[elbow].is_finite() && ra[sh[0]].is_finite()) {
            continue;
        }
        compared += 1;
        let d_elbow = rb[elbow] - ra[elbow] - 30f64.to_radians();
        assert!(d_elbow.abs() < 1e-4, "t = {}: elbow {d_elbow}", ra[0]);
        let since = zyx(ra[sh[0]], ra[sh[1]], ra[sh[2]]);
        let got = zyx(rb[sh[0]], rb[sh[1]], rb[sh[2]]);
        let e = (start * since).angle_to(&got);
        assert!(e < 1e-4, "t = {}: shoulder off by {e} rad", ra[0]);
        for (i, h) in header.iter().enumerate() {
            if h.contains(".quat") {
                let same = (ra[i] - rb[i]).abs() < 1e-5 || (ra[i].is_nan() && rb[i].is_nan());
                assert!(same, "t = {}: {h} {} vs {}", ra[0], ra[i], rb[i]);
            }
        }
    }
    assert!(compared > a.len() / 2, "{compared} of {} rows", a.len());
}

/// The error table scores a sensor as 6D (one constant heading offset removed) while it has no
/// magnetometer reading, also when its `mag` columns exist but are empty; with readings, as 9D.
#[test]
fn a_sensor_whose_magnetometer_columns_are_empty_is_scored_as_6d() {
    let d = tmp("six-d-empty-mag");
    let src = root().join("fixtures/sim-imu9-random.csv");
    let text = std::fs::read_to_string(&src).unwrap();
    let mut blanked = String::new();
    let mut mag_cols: Vec<usize> = Vec::new();
    for line in text.lines() {
        if line.starts_with('#') {
            blanked.push_str(line);
        } else if mag_cols.is_empty() {
            mag_cols = line
                .split(',')
                .enumerate()
                .filter(|(_, c)| c.starts_with("imu.mag_"))
                .map(|(i, _)| i)
                .collect();
            assert_eq!(mag_cols.len(), 3, "{line}");
            blanked.push_str(line);
        } else {
            let fields: Vec<&str> = line
                .split(',')
                .enumerate()
                .map(|(i, f)| if mag_cols.contains(&i) { "" } else { f })
                .collect();
            blanked.push_str(&fields.join(","));
        }
        blanked.push('\n');
    }
    let no_mag = d.join("no-mag.csv");
    std::fs::write(&no_mag, blanked).unwrap();
    let table = |input: &std::path::Path, out: &str| {
        let stdout = replay_to(input, &d.join(out), &[]);
        let heading: f64 = stdout
            .lines()
            .find(|l| l.starts_with("imu heading "))
            .and_then(|l| l.split_whitespace().nth(3)?.parse().ok())
            .unwrap_or_else(|| panic!("no heading row in {stdout}"));
        (stdout, heading)
    };
    let (with_mag, h9) = table(&src, "est-mag.csv");
    assert!(!with_mag.contains("no magnetometer readings"), "{with_mag}");
    let (without, h6) = table(&no_mag, "est-no-mag.csv");
    assert!(
        without.contains("no magnetometer readings") && without.contains("of imu are after"),
        "{without}"
    );
    // The simulated world's heading is arbitrary to a 6D filter; with the offset removed what
    // is left is its drift.
    assert!(h6 < 10.0, "6D heading {h6}° (9D: {h9}°)\n{without}");
}
