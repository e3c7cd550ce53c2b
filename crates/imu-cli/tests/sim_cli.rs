//! End-to-end tests of `imu-cli simulate` and `imu-cli eval`, running the real binary.

mod common;

use common::{ok, run, tmp};

#[test]
fn list_names_every_scenario() {
    let out = ok(&["simulate", "--list"]);
    for name in imu_sim::scenario_names() {
        assert!(
            out.lines().any(|l| l.starts_with(name)),
            "{name} missing from:\n{out}"
        );
    }
}

#[test]
fn simulate_writes_every_format_and_they_read_back() {
    let dir = tmp("formats");
    let p = |ext: &str| dir.join(format!("exp1.{ext}"));
    for ext in ["bin", "log", "csv", "csv.gz", "mcap"] {
        let out = p(ext);
        ok(&[
            "simulate",
            "--scenario",
            "fanuc-exp1",
            "--seconds",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            std::fs::metadata(&out).unwrap().len() > 1000,
            "{ext} too small"
        );
    }
    // .bin: master frames that imu-proto decodes without error into ~400 records.
    let bytes = std::fs::read(p("bin")).unwrap();
    let mut dec: Box<imu_proto::FrameDecoder> = Box::default();
    let (mut records, mut errors) = (0, 0);
    dec.feed_all(&bytes, |f| records += f.records.len(), |_| errors += 1);
    assert_eq!(errors, 0);
    assert!(
        (380..=402).contains(&records),
        "{records} records in 2 s of two 100 Hz modules"
    );
    // .log: candump lines, acc and gyro frame per record at least.
    let mut can = imu_io::candump::CandumpReader::open(p("log")).unwrap();
    let mut frames = 0;
    while can.next_frame().unwrap().is_some() {
        frames += 1;
    }
    assert!(
        frames >= 2 * records,
        "{frames} CAN frames for {records} records"
    );
    // .csv: imu-csv with ground truth, time strictly increasing.
    let mut csv = imu_io::imu_csv::ImuCsvReader::open(p("csv")).unwrap();
    assert_eq!(
        csv.layout().sensor_names(),
        vec!["s3".to_string(), "s2".to_string()]
    );
    assert!(csv.layout().has_ground_truth());
    assert_eq!(csv.metadata().get("scenario"), Some("fanuc-exp1"));
    let mut row = csv.new_row();
    let (mut rows, mut last_t) = (0, f64::NEG_INFINITY);
    while csv.read_row(&mut row).unwrap() {
        assert!(row.t_s > last_t);
        last_t = row.t_s;
        rows += 1;
    }
    assert!(
        rows >= records - 5 && rows <= records,
        "{rows} rows for {records} records"
    );
    // .csv.gz: the same rows, compressed.
    let mut gz = imu_io::imu_csv::ImuCsvReader::open(p("csv.gz")).unwrap();
    let mut row = gz.new_row();
    let mut gz_rows = 0;
    while gz.read_row(&mut row).unwrap() {
        gz_rows += 1;
    }
    assert_eq!(gz_rows, rows);
    assert!(
        std::fs::metadata(p("csv.gz")).unwrap().len()
            < std::fs::metadata(p("csv")).unwrap().len() / 2
    );
    // .mcap: readable, with the raw serial channel and decoded samples.
    let mut mcap = imu_io::mcap_io::McapReader::open(p("mcap")).unwrap();
    let mut messages = 0;
    while let Some(item) = mcap.next_item().unwrap() {
        if matches!(item, imu_io::mcap_io::McapItem::Message { .. }) {
            messages += 1;
        }
    }
    assert!(!mcap.truncated());
    assert!(
        mcap.channels().count() >= 3,
        "serial + two sensors' samples"
    );
    assert!(messages > records, "{messages} messages");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn simulate_is_reproducible_by_seed() {
    let dir = tmp("seed");
    let run = |seed: &str, name: &str| {
        let out = dir.join(name);
        ok(&[
            "simulate",
            "--scenario",
            "chain5",
            "--seconds",
            "1",
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
        ]);
        std::fs::read(out).unwrap()
    };
    let a = run("7", "a.bin");
    assert_eq!(a, run("7", "b.bin"));
    assert_ne!(a, run("8", "c.bin"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn simulate_refuses_bad_input_with_a_clear_message() {
    let out = run(&[
        "simulate",
        "--scenario",
        "no-such-robot",
        "--out",
        "/tmp/x.bin",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no-such-robot") && err.contains("fanuc-exp1"),
        "{err}"
    );
    let out = run(&["simulate", "--scenario", "rest", "--out", "/tmp/x.xyz"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("x.xyz"));
    let out = run(&[
        "simulate",
        "--scenario",
        "rest",
        "--seconds",
        "-1",
        "--out",
        "/tmp/x.bin",
    ]);
    assert!(!out.status.success());
}

#[test]
fn eval_json_is_reproducible_and_well_formed() {
    let a = ok(&["eval", "--scenario", "fanuc-exp1", "--json"]);
    assert_eq!(
        a,
        ok(&["eval", "--scenario", "fanuc-exp1", "--json"]),
        "fixed seed, fixed numbers"
    );
    let v: serde_json::Value = serde_json::from_str(&a).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(methods, ["thesis", "best"]);
    for r in rows {
        assert_eq!(r["scenario"], "fanuc-exp1");
        let rmse = r["rmse_deg"].as_f64().unwrap();
        let max = r["max_deg"].as_f64().unwrap();
        assert!(rmse > 0.0 && rmse <= max && max < 10.0, "{r}");
    }
}

#[test]
fn eval_prints_a_thesis_shaped_table() {
    let out = ok(&["eval", "--scenario", "fanuc-exp4"]);
    for needle in [
        "t (s)",
        "Joint 3 commanded",
        "Joint 5 thesis (2011)",
        "Joint 5 est. best",
        "RMSE / max",
    ] {
        assert!(out.contains(needle), "{needle} missing:\n{out}");
    }
    // The thesis's time stamps of Table 5.7.
    assert!(out.contains("2.06") && out.contains("10.02"), "{out}");
}

#[test]
fn chain32_simulates_at_1_khz_and_a_short_piece_replays() {
    let dir = tmp("chain32");
    let (bin, chain, est) = (
        dir.join("c32.bin"),
        dir.join("c32.chain.toml"),
        dir.join("est.csv"),
    );
    let (bin_s, chain_s, est_s) = (
        bin.to_str().unwrap(),
        chain.to_str().unwrap(),
        est.to_str().unwrap(),
    );
    let sim = run(&[
        "simulate",
        "--scenario",
        "chain32",
        "--seconds",
        "1",
        "--out",
        bin_s,
        "--chain-out",
        chain_s,
    ]);
    let err = String::from_utf8_lossy(&sim.stderr);
    assert!(sim.status.success(), "{err}");
    // 32 modules × 1000 Hz × 1 s, less the odd dropped sample and the clock spread.
    let n: usize = err
        .rsplit(": ")
        .next()
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no sample count in {err}"));
    assert!((31_000..=33_000).contains(&n), "{err}");
    assert!(err.contains("from 32 modules"), "{err}");
    ok(&[
        "replay",
        bin_s,
        "--chain",
        chain_s,
        "--scenario",
        "chain32",
        "--out",
        est_s,
    ]);
    let text = std::fs::read_to_string(&est).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for i in 1..=32 {
        assert!(
            header.contains(&format!("link_{i:02}.quat_w").as_str()),
            "{header:?}"
        );
    }
    for i in 2..=32 {
        assert!(
            header.contains(&format!("h{i:02}.angle").as_str()),
            "{header:?}"
        );
    }
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() > 1000, "{} rows", rows.len());
    // Still at rest in the first second: every sensor's quaternion is a unit quaternion, and
    // every hinge angle is within the drift that an uncalibrated gyro bias (2 °/s sd per axis,
    // before the rest detector has learnt it) gives in 1 s.
    let last: Vec<&str> = rows.last().unwrap().split(',').collect();
    assert_eq!(last.len(), header.len());
    let value = |i: usize| -> f64 {
        last[i]
            .parse()
            .unwrap_or_else(|_| panic!("{} = {:?}", header[i], last[i]))
    };
    for (i, h) in header.iter().enumerate() {
        if h.ends_with(".angle") {
            let a = value(i);
            assert!(a.abs() < 15f64.to_radians(), "{h} = {a} rad at rest");
        }
        if h.ends_with(".quat_w") {
            let norm: f64 = (i..i + 4).map(|k| value(k).powi(2)).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-4, "{h}: |q| = {norm}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lone_two_axis_modules_report_their_gravity_corrected_filter() {
    // The thesis modules' LPR503AL has no z gyro. Replayed without a chain, each module is a
    // lone root: its `quat` is its orientation filter's (the missing z is a property of the
    // part, not a dropout), so the inclination follows gravity instead of drifting with the
    // integrated 2-axis gyro, and no sample is flagged invalid. Its pipeline keeps tracking the
    // bias at rest (the 2-axis filter has no bias estimate in motion, and no estimate beyond
    // 2 °/s at all). Measured on this recording: 16.1° and 12.4° inclination RMSE with the
    // bare integration; 7.4° and 0.6° from the filter with the pipeline's bias tracking off,
    // as it then was for every independent sensor; 0.47° and 0.62° now.
    let dir = tmp("two-axis-lone");
    let (csv, est) = (dir.join("e1.csv"), dir.join("est.csv"));
    common::simulate("fanuc-exp1", 8.0, &csv);
    let stdout = common::replay_to(&csv, &est, &[]);
    for sensor in ["s2", "s3"] {
        let rmse: f64 = stdout
            .lines()
            .find(|l| l.starts_with(&format!("{sensor} inclination")))
            .and_then(|l| l.split_whitespace().last())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {sensor} inclination row in:\n{stdout}"));
        assert!(rmse < 1.5, "{sensor} inclination RMSE {rmse}°:\n{stdout}");
    }
    let rows = common::lines(&est);
    let header: Vec<&str> = rows[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for sensor in ["s2", "s3"] {
        let flags = col(&format!("{sensor}.flags"));
        let (q, q6) = (
            col(&format!("{sensor}.quat_w")),
            col(&format!("{sensor}.quat6d_w")),
        );
        for row in &rows[1..] {
            let v: Vec<&str> = row.split(',').collect();
            let f: u16 = v[flags].parse().unwrap();
            assert_eq!(
                f & imu_core::SampleFlags::INVALID_VALUE,
                0,
                "{sensor}: {row}"
            );
            for k in 0..4 {
                let (a, b): (f32, f32) = (v[q + k].parse().unwrap(), v[q6 + k].parse().unwrap());
                let same = (a - b).abs() < 1e-6 || (a.is_nan() && b.is_nan());
                assert!(same, "{sensor}: quat is the filter's: {row}");
            }
        }
    }
}

/// The `rmse_deg` of every row of a replay's error table, by quantity (`"h2 angle"`).
fn error_rows(stdout: &str) -> Vec<(String, f64)> {
    stdout
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            match f.as_slice() {
                [name, what, _, rmse] => Some((format!("{name} {what}"), rmse.parse().ok()?)),
                _ => None,
            }
        })
        .collect()
}

#[test]
fn replayed_chains_start_from_their_rest_and_track_their_joints() {
    // What a user gets from `imu-cli replay --chain` on a recording that starts at rest with
    // the gyro biases unknown (no calibration file): the bias is the mean of the start rest,
    // and what was integrated before the rest was recognised is dropped. Measured (seed 1):
    // fanuc-exp4 (thesis modules, 2-axis gyros) j5 0.17°, inclinations 0.31° / 0.65°, where
    // the release before gave 0.97° and 11.2° / 11.8°; chain5 (3-axis) hinges 0.5–1.3°,
    // inclinations 0.2–1.9°, before 3.2–7.3° and up to 12.9° (0.3–1.3° and 0.2–2.1° since
    // replay fits the hinges' parent side); fanuc-exp6 (a rigid group of two
    // 2-axis modules on the wrist, no joint) 1.7° / 2.0°, before 4.0° / 6.1° (its pipelines
    // did not track the bias: the chain has no joint, so it counted as independent sensors).
    let dir = tmp("chain-accuracy");
    for (scenario, joint_max, incl_max) in [
        ("fanuc-exp4", 0.5, 1.5),
        ("chain5", 2.0, 3.0),
        ("fanuc-exp6", 0.0, 3.0),
    ] {
        let csv = dir.join(format!("{scenario}.csv"));
        let est = dir.join(format!("{scenario}-est.csv"));
        let chain = dir.join(format!("{scenario}.chain.toml"));
        ok(&[
            "simulate",
            "--scenario",
            scenario,
            "--out",
            csv.to_str().unwrap(),
            "--chain-out",
            chain.to_str().unwrap(),
        ]);
        let stdout = common::replay_to(&csv, &est, &["--chain", chain.to_str().unwrap()]);
        let rows = error_rows(&stdout);
        let joints: Vec<_> = rows.iter().filter(|(q, _)| q.ends_with(" angle")).collect();
        let incl: Vec<_> = rows
            .iter()
            .filter(|(q, _)| q.ends_with(" inclination"))
            .collect();
        assert!(
            joints.is_empty() == (joint_max == 0.0) && !incl.is_empty(),
            "{stdout}"
        );
        for (q, rmse) in joints {
            assert!(*rmse < joint_max, "{scenario}: {q} RMSE {rmse}°\n{stdout}");
        }
        for (q, rmse) in incl {
            assert!(*rmse < incl_max, "{scenario}: {q} RMSE {rmse}°\n{stdout}");
        }
        // 6-axis modules: the heading has no reference, so the table removes one constant
        // heading offset from their totals (BROAD's 6D) and says so; the raw heading of a
        // simulated world was 89–117° on fanuc-exp6.
        assert!(
            stdout.contains("no magnetometer readings, so no heading reference"),
            "{scenario}: {stdout}"
        );
        for (q, rmse) in rows.iter().filter(|(q, _)| q.ends_with(" total")) {
            assert!(
                *rmse < incl_max + 1.5,
                "{scenario}: {q} RMSE {rmse}°\n{stdout}"
            );
        }
    }
}

#[test]
fn a_lone_sensor_with_a_large_gyro_bias_is_tracked() {
    // imu9-random seed 6: one 9-axis module whose simulated gyro bias exceeds what the
    // orientation filter learns by itself (2 °/s per axis). Its pipeline learns the bias in the
    // start rest and removes the part beyond 1 °/s (BiasTracking::FirstRest); the filter learns
    // the rest. Measured: 6.4° total RMSE, 28.5° with the pipeline's tracking off (as it was).
    let (total, stdout) = replayed_lone_total("large-bias", "imu9-random", 6);
    assert!(total < 10.0, "total RMSE {total}°\n{stdout}");
    // A 9-axis module is scored as it is: its heading has the magnetometer's reference.
    assert!(!stdout.contains("no magnetometer"), "{stdout}");
}

/// The simulated arm's spherical shoulder has ground truth per Z-Y-X component
/// (`gt.shoulder_z.angle`, `_y`, `_x`): the error table scores them against the shoulder's yaw,
/// pitch and roll. Measured (seed 1): 0.82 / 0.98 / 1.41°, elbow 0.64°, wrist 1.42° (0.67° and
/// 1.44° before replay fitted the hinges' parent side).
#[test]
fn a_spherical_joints_components_are_scored_against_their_ground_truth() {
    let dir = tmp("shoulder");
    let (csv, est) = (dir.join("arm.csv"), dir.join("est.csv"));
    // (Its whole length: 25 s.)
    let chain = common::simulate("human-arm", 25.0, &csv);
    let stdout = common::replay_to(&csv, &est, &["--chain", chain.to_str().unwrap()]);
    let rows = error_rows(&stdout);
    for (q, max) in [
        ("shoulder_z angle", 2.0),
        ("shoulder_y angle", 2.0),
        ("shoulder_x angle", 2.5),
        ("elbow angle", 1.5),
        ("wrist angle", 2.5),
    ] {
        let rmse = rows
            .iter()
            .find(|(name, _)| name == q)
            .map(|(_, v)| *v)
            .unwrap_or_else(|| panic!("no '{q}' row in:\n{stdout}"));
        assert!(rmse < max, "{q} RMSE {rmse}°\n{stdout}");
    }
    // The torso's own sway (`gt.torso_z/_y.angle`) belongs to no joint of the chain.
    assert!(!stdout.contains("torso_z"), "{stdout}");
}

/// The error table replay prints (stdout of `replay -q`): quantity → (samples, RMSE °).
fn error_table(stdout: &str) -> std::collections::BTreeMap<String, (u64, f64)> {
    let mut rows = std::collections::BTreeMap::new();
    for line in stdout.lines().skip_while(|l| !l.starts_with("error table")) {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() == 4 {
            if let (Ok(n), Ok(rmse)) = (f[2].parse(), f[3].parse()) {
                rows.insert(format!("{} {}", f[0], f[1]), (n, rmse));
            }
        }
    }
    rows
}

/// A simulated MCAP carries its ground truth (`/orientation/ground_truth/<sensor>`,
/// `/joints/ground_truth`, each with the movement phase) and replay scores it as it scores the
/// same run's imu-csv `gt.*` columns: the raw frames decode to the CSV's samples, so every
/// orientation row is the same (samples and RMSE) and each joint is scored at its child's
/// samples (the CSV at every row) to within 0.01°. Measured 2026-12-24 (human-arm, seed 1,
/// `-- --nocapture` prints both tables): elbow 0.712° / 0.713°, wrist 1.578° / 1.579°, every
/// orientation row equal. Before, replay of an MCAP printed no table at all.
#[test]
fn replay_scores_a_simulated_mcaps_ground_truth_as_the_csvs() {
    let dir = tmp("mcap-ground-truth");
    let mcap = dir.join("arm.mcap");
    let csv = dir.join("arm.csv");
    let chain = common::simulate("human-arm", 20.0, &mcap);
    common::simulate("human-arm", 20.0, &csv);
    let table = |input: &std::path::Path| {
        let stdout = ok(&[
            "replay",
            input.to_str().unwrap(),
            "--chain",
            chain.to_str().unwrap(),
            "--out",
            dir.join("est.csv").to_str().unwrap(),
            "-q",
        ]);
        assert!(
            stdout.contains("error table (RMSE, degrees, over gt.movement == 1)"),
            "{stdout}"
        );
        error_table(&stdout)
    };
    let (from_mcap, from_csv) = (table(&mcap), table(&csv));
    eprintln!("mcap {from_mcap:?}\ncsv {from_csv:?}");
    assert_eq!(
        from_mcap.keys().collect::<Vec<_>>(),
        from_csv.keys().collect::<Vec<_>>()
    );
    for (q, (n, rmse)) in &from_mcap {
        let (n_csv, rmse_csv) = from_csv[q];
        assert!(*n > 500, "{q}: {n} samples");
        if q.ends_with(" angle") {
            assert!((rmse - rmse_csv).abs() < 0.01, "{q}: {rmse} vs {rmse_csv}");
        } else {
            assert_eq!((*n, *rmse), (n_csv, rmse_csv), "{q}");
        }
    }
    // The ground-truth messages keep to the schemas the file declares.
    if let Some(report) = common::validate_mcap(&mcap, false) {
        eprintln!("validate_mcap: {report}");
    } else {
        common::skip("python mcap/jsonschema not installed: the MCAP is not validated here");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_replayed_lone_module_learns_its_residual_bias_in_a_short_start_rest() {
    // imu9-tumble seed 4, no calibration: a 3 s start rest, then a minute of tumbling. The
    // pipeline removes the bias beyond 1 °/s once its detector declares rest (after 1.5 s) and
    // leaves the rest to the module's orientation filter; counting its own 1.5 s after that,
    // the filter never rested and learnt its ~1 °/s per axis in motion over the minute
    // (orientation total RMSE 2.92°, inclination 1.85°). Resting with the pipeline: 0.86°.
    let (total, stdout) = replayed_lone_total("lone-short-rest", "imu9-tumble", 4);
    assert!(total < 1.5, "imu total RMSE {total}°\n{stdout}");
}

/// Simulates `scenario` (one module, `imu`) with `seed` as imu-csv in a fresh `tmp(dir)`,
/// replays it without a chain or calibration and returns the error table's `imu total` RMSE (°)
/// with replay's stdout.
fn replayed_lone_total(dir: &str, scenario: &str, seed: u32) -> (f64, String) {
    let dir = tmp(dir);
    let (csv, est) = (dir.join("sim.csv"), dir.join("est.csv"));
    let seed = seed.to_string();
    ok(&[
        "simulate",
        "--scenario",
        scenario,
        "--seed",
        &seed,
        "--out",
        csv.to_str().unwrap(),
    ]);
    let stdout = common::replay_to(&csv, &est, &[]);
    let total = error_rows(&stdout)
        .iter()
        .find(|(q, _)| q == "imu total")
        .map(|(_, v)| *v)
        .unwrap_or_else(|| panic!("no total row in:\n{stdout}"));
    (total, stdout)
}
