//! `imu-cli calibrate --mag`: magnetometer hard- and soft-iron calibration from motion, end to
//! end through the real binary, and what it gives the 9D orientation on replay.
//!
//! A known distortion `m' = D·m + b` (`b` = 20 / −15 / 10 in the recording's unit, `D`
//! symmetric with 10 % scale errors and 5 % coupling) is put on the magnetometer columns of a real
//! recording (the BROAD trial 06 excerpt in `fixtures/`, CC BY 4.0, Laidig et al. 2021) and of a
//! simulated one. Uncorrected (`replay --mag-calibration off`), the 9D heading is far off;
//! `calibrate --mag` on the same recording (no ground truth used) must find `b` and bring the
//! error back to what the undistorted recording gives, and so must `replay`'s own first pass
//! (`--mag-calibration auto`, the default) without a calibration file.
//!
//! Measured when written (dev profile), 9D total RMSE, undistorted / distorted / distorted +
//! calibration file / distorted + replay's own calibration: BROAD 06 excerpt 3.44 / 56.1 / 2.62 /
//! 2.62° (hard and soft iron; the excerpt's own small offsets are calibrated too); imu9-random
//! (seed 1) 5.34 / 81.5 / 3.17 / 3.19° (hard iron only: the gimbal's motion spreads the readings
//! less).

mod real_common;

use std::path::Path;

use real_common::{fails, fixture, map_csv, ok_output, replay_to, simulate, tmp};

const D: [[f64; 3]; 3] = [[1.10, 0.05, 0.0], [0.05, 0.92, -0.03], [0.0, -0.03, 1.04]];
const B: [f64; 3] = [20.0, -15.0, 10.0];
/// Replay without its own magnetometer calibration.
const OFF: &[&str] = &["--mag-calibration", "off"];

/// `src` with `D·m + B` on every sensor's magnetometer columns.
fn distort(src: &Path, dst: &Path) {
    let mut cols: Vec<[usize; 3]> = Vec::new();
    map_csv(src, dst, |header, fields| {
        if cols.is_empty() {
            for (i, h) in header.iter().enumerate() {
                if let Some(p) = h.strip_suffix(".mag_x") {
                    let at = |a: &str| header.iter().position(|c| *c == format!("{p}.mag_{a}"));
                    cols.push([i, at("y").unwrap(), at("z").unwrap()]);
                }
            }
            assert!(!cols.is_empty(), "{}: no magnetometer", src.display());
        }
        if fields == header {
            return fields.to_vec();
        }
        let mut out = fields.to_vec();
        for c in &cols {
            let Ok(m) = c
                .map(|i| fields[i].parse::<f64>())
                .into_iter()
                .collect::<Result<Vec<_>, _>>()
            else {
                continue; // an empty field: no reading in this row
            };
            for r in 0..3 {
                let v = D[r][0] * m[0] + D[r][1] * m[1] + D[r][2] * m[2] + B[r];
                out[c[r]] = format!("{v:.5}");
            }
        }
        out
    });
}

/// The 9D total RMSE of `imu-cli replay INPUT --out DIR/… EXTRA…` from its error table.
fn total_deg(input: &Path, dir: &Path, extra: &[&str]) -> f64 {
    let stdout = replay_to(input, &dir.join("estimates.csv"), extra);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("imu total "))
        .unwrap_or_else(|| panic!("no 'imu total' row in:\n{stdout}"));
    line.split_whitespace().nth(3).unwrap().parse().unwrap()
}

/// `calibrate INPUT --rest none --mag WINDOW --out OUT EXTRA…`.
fn mag_args(input: &Path, window: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "calibrate",
        input.to_str().unwrap(),
        "--rest",
        "none",
        "--mag",
        window,
        "--out",
        out.to_str().unwrap(),
    ]
    .map(str::to_string)
    .into();
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

/// Runs `calibrate INPUT --rest none --mag WINDOW EXTRA…`; returns stderr and the file's
/// `[sensor.imu]` table.
fn calibrate(input: &Path, window: &str, extra: &[&str]) -> (String, toml::Table) {
    let cal = input.with_extension("cal.toml");
    let (_, err) = ok_output(&mag_args(input, window, &cal, extra));
    let file: toml::Table = std::fs::read_to_string(&cal).unwrap().parse().unwrap();
    let imu = file["sensor"]["imu"].as_table().unwrap().clone();
    (err, imu)
}

fn floats(v: &toml::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .flat_map(|x| match x.as_array() {
            Some(row) => row.iter().map(|y| y.as_float().unwrap()).collect(),
            None => vec![x.as_float().unwrap()],
        })
        .collect()
}

#[test]
fn real_recording_distorted_magnetometer_is_calibrated_from_its_own_motion() {
    let dir = tmp("mag-real");
    let src = fixture("real_broad_06_fast_rotation.csv.gz");
    let bad = dir.join("distorted.csv");
    distort(&src, &bad);
    let original = total_deg(&src, &dir, OFF);
    let distorted = total_deg(&bad, &dir, OFF);
    assert!(
        distorted > 20.0,
        "the distortion must matter: {distorted:.2}°"
    );

    // `info` says what the readings are like and what a calibration from them gives.
    let info = ok_output(&["info", bad.to_str().unwrap()]).0;
    assert!(
        info.contains("magnetometer imu: 6858 readings")
            && info.contains("calibrates from this motion: hard and soft iron"),
        "{info}"
    );
    let (err, imu) = calibrate(&bad, "0:30", &[]);
    assert!(err.contains("magnetometer hard and soft iron"), "{err}");
    let b = floats(&imu["mag_hard_iron"]);
    for i in 0..3 {
        // The excerpt's own offsets are below 0.4 µT (BROAD's magnetometers are calibrated).
        assert!((b[i] - B[i]).abs() < 1.5, "hard iron {b:?}, put on {B:?}");
    }
    // W·D is close to a scaled identity: W undoes the distortion.
    let w = floats(&imu["mag_soft_iron"]);
    let wd = |r: usize, c: usize| (0..3).map(|k| w[3 * r + k] * D[k][c]).sum::<f64>();
    let s = wd(0, 0);
    for r in 0..3 {
        for c in 0..3 {
            let want = if r == c { s } else { 0.0 };
            assert!(
                (wd(r, c) - want).abs() < 0.03,
                "W·D[{r}][{c}] = {}",
                wd(r, c)
            );
        }
    }
    assert!(
        imu["mag_residual_rel"].as_float().unwrap() < 0.03,
        "{imu:?}"
    );

    let cal = bad.with_extension("cal.toml");
    let calibrated = total_deg(&bad, &dir, &["--calibration", cal.to_str().unwrap()]);
    let own = total_deg(&bad, &dir, &[]);
    eprintln!(
        "BROAD 06 excerpt, 9D total RMSE: original {original:.2}°, distorted {distorted:.2}°, \
         distorted + calibration {calibrated:.2}°, distorted + replay's own {own:.2}°"
    );
    assert!(
        calibrated < original + 0.5,
        "{calibrated:.2}° vs {original:.2}°"
    );
    // The same readings (the whole excerpt), the same fit.
    assert!(
        (own - calibrated).abs() < 0.05,
        "{own:.2}° vs {calibrated:.2}°"
    );
}

#[test]
fn simulated_gimbal_gets_its_offset_and_bad_requests_are_refused() {
    let dir = tmp("mag-sim");
    let clean = dir.join("imu9.csv");
    simulate("imu9-random", 33.0, &clean);
    let bad = dir.join("imu9-distorted.csv");
    distort(&clean, &bad);
    let original = total_deg(&clean, &dir, OFF);
    let distorted = total_deg(&bad, &dir, OFF);
    assert!(distorted > 20.0, "{distorted:.2}°");
    let (err, imu) = calibrate(&bad, "3:31", &[]);
    assert!(err.contains("magnetometer hard iron from"), "{err}");
    let b = floats(&imu["mag_hard_iron"]);
    for i in 0..3 {
        // Plus the simulated module's own hard iron (2 µT standard deviation per axis).
        assert!((b[i] - B[i]).abs() < 7.0, "hard iron {b:?}, put on {B:?}");
    }
    let cal = bad.with_extension("cal.toml");
    let calibrated = total_deg(&bad, &dir, &["--calibration", cal.to_str().unwrap()]);
    let own = total_deg(&bad, &dir, &[]);
    eprintln!(
        "imu9-random, 9D total RMSE: original {original:.2}°, distorted {distorted:.2}°, \
         distorted + calibration {calibrated:.2}°, distorted + replay's own {own:.2}°"
    );
    assert!(
        calibrated < original + 1.0,
        "{calibrated:.2}° vs {original:.2}°"
    );
    assert!(own < original + 1.0, "{own:.2}° vs {original:.2}°");

    // The gimbal's readings cover too little for the soft-iron matrix.
    let out = dir.join("soft.toml");
    let bad_s = bad.to_str().unwrap();
    let out_s = out.to_str().unwrap();
    let refused =
        |input: &Path, window: &str, extra: &[&str]| fails(&mag_args(input, window, &out, extra));
    let e = refused(&bad, "3:31", &["--mag-model", "soft"]);
    assert!(
        e.contains("'imu'") && e.contains("motion not rich enough"),
        "{e}"
    );
    // Only the rest, where the readings do not move.
    let e = refused(&bad, "0:2.5", &[]);
    assert!(
        e.contains("--mag 0.000:2.500") && e.contains("turn the sensor"),
        "{e}"
    );
    // A recording without magnetometers.
    let six = dir.join("six.csv");
    real_common::strip_mag(&clean, &six);
    let e = refused(&six, "3:31", &[]);
    assert!(e.contains("no sensor has magnetometer readings"), "{e}");
    let info = ok_output(&["info", six.to_str().unwrap()]).0;
    assert!(!info.contains("magnetometer"), "{info}");
    let e = fails(&["calibrate", bad_s, "--mag", "9:3", "--out", out_s]);
    assert!(e.contains("--mag '9:3'"), "{e}");
    let e = fails(&["calibrate", bad_s, "--rest", "none", "--out", out_s]);
    assert!(e.contains("nothing to calibrate"), "{e}");
    assert!(!out.exists(), "no file from a refused calibration");
}

/// `replay INPUT --mag-calibration online --out OUT.csv`: the estimates and the stderr.
fn replay_online(input: &Path, out: &Path) -> (real_common::Table, String) {
    let (_, err) = ok_output(&[
        "replay",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--mag-calibration",
        "online",
    ]);
    (real_common::Table::read(out), err)
}

/// The time a live fit applies from, from its note ("… calibrated at 30.0 s from the motion
/// so far …"), relative to the first row.
fn online_fit_at_s(stderr: &str) -> f64 {
    let line = stderr
        .lines()
        .find(|l| l.contains("calibrated at") && l.contains("from the motion so far"))
        .unwrap_or_else(|| panic!("no live calibration in:\n{stderr}"));
    let at = line.split("calibrated at ").nth(1).unwrap();
    at.split(" s").next().unwrap().parse().unwrap()
}

/// 9D total RMSE (degrees) of `est` against `input`'s `gt.imu` over the rows whose `t` is at
/// least `from_s` after the first row's.
fn total_deg_from(input: &real_common::Table, est: &real_common::Table, from_s: f64) -> f64 {
    total_deg_between(input, est, from_s, f64::INFINITY)
}

/// [`total_deg_from`] over the rows from `from_s` up to `to_s` after the first row.
fn total_deg_between(
    input: &real_common::Table,
    est: &real_common::Table,
    from_s: f64,
    to_s: f64,
) -> f64 {
    real_common::assert_same_rows(input, est);
    let t = input.column("t");
    let mut errs = Vec::new();
    for i in 0..t.len() {
        if !(from_s..to_s).contains(&(t[i] - t[0])) {
            continue;
        }
        if let (Some(g), Some(e)) = (input.quat("gt.imu", i), est.quat("imu", i)) {
            errs.push((e * g.inverse()).angle());
        }
    }
    assert!(errs.len() > 100, "{} scored rows", errs.len());
    real_common::rms_deg(&errs)
}

/// Live calibration (what `record` and the GUI's live sources do), through `replay
/// --mag-calibration online`, which runs the same session over a file: the distorted
/// magnetometer is corrected from the moment its fit is accepted, the rows before that are
/// exactly those of `--mag-calibration off`, and an MCAP output carries the fit as a
/// `mag-calibration` metadata record. Measured when written (dev profile): imu9-random
/// (60 s, seed 1) calibrated at 30.0 s, 9D total RMSE from 10 s later 81.8° uncorrected, 2.9°
/// live, 5.8° undistorted (whose own 2 µT offsets stay uncorrected there).
#[test]
fn live_calibration_corrects_a_distorted_stream_from_the_moment_it_is_accepted() {
    let dir = tmp("mag-online");
    let clean = dir.join("imu9.csv");
    simulate("imu9-random", 60.0, &clean);
    let bad = dir.join("imu9-distorted.csv");
    distort(&clean, &bad);
    let input = real_common::Table::read(&bad);

    let (online, err) = replay_online(&bad, &dir.join("online.csv"));
    let at_s = online_fit_at_s(&err);
    assert!(at_s < 45.0, "calibrated only at {at_s} s:\n{err}");
    let off_path = dir.join("off.csv");
    replay_to(&bad, &off_path, OFF);
    let off = real_common::Table::read(&off_path);
    let undistorted_path = dir.join("undistorted.csv");
    replay_to(&clean, &undistorted_path, OFF);
    let undistorted = real_common::Table::read(&undistorted_path);
    let from = at_s + 10.0;
    let (e_off, e_online, e_clean) = (
        total_deg_from(&input, &off, from),
        total_deg_from(&input, &online, from),
        total_deg_from(&real_common::Table::read(&clean), &undistorted, from),
    );
    eprintln!(
        "imu9-random 60 s: calibrated live at {at_s:.1} s; 9D total RMSE from {from:.1} s: \
         uncorrected {e_off:.2}°, live {e_online:.2}°, undistorted {e_clean:.2}°"
    );
    assert!(e_off > 20.0, "{e_off:.2}°");
    assert!(e_online < e_clean + 1.0, "{e_online:.2}° vs {e_clean:.2}°");

    // Until the fit the session is the uncorrected one, row for row.
    let t = input.column("t");
    let q = |tab: &real_common::Table, i: usize| tab.quat_raw("imu", i).map(f64::to_bits);
    let before = (0..t.len()).filter(|&i| t[i] - t[0] < at_s - 0.01);
    for i in before {
        assert_eq!(q(&online, i), q(&off, i), "row {i} (t {:.3} s)", t[i]);
    }

    let mcap = dir.join("online.mcap");
    let (_, err) = ok_output(&[
        "replay",
        bad.to_str().unwrap(),
        "--out",
        mcap.to_str().unwrap(),
        "--mag-calibration",
        "online",
    ]);
    assert!(err.contains("calibrated at"), "{err}");
    if let Some(report) = real_common::validate_mcap(&mcap, false) {
        let names = report["metadata"].as_array().unwrap();
        assert!(
            names.iter().any(|n| n == "mag-calibration"),
            "metadata records: {names:?}"
        );
    }
}

/// A magnetometer that is calibrated already (BROAD's) is left alone live: a fit to part of
/// the sphere, or to a field disturbed somewhere in it, barely lowers the magnitude spread
/// and can cost more than it gives (on the BROAD trials 01, 06, 21, 24, 28 accepting such fits
/// gave 9D total RMSE 2.04 / 3.20 / 3.46 / 1.42 / 4.63° against 1.82 / 3.99 / 4.06 / 1.56 /
/// 2.08° uncorrected). So the excerpt's estimates are those without calibration, to the bit;
/// distorted, it is calibrated within its 24 s and gets close to the undistorted estimates.
/// Measured: distorted, live, from 16 s on: 1.50° (whole-file fit 1.2°, uncorrected 55.5°),
/// and 3.47° over the 2 s after the fit. Before the heading took the fit's last 10 s of
/// corrected readings at once (`MagReference`), it was averaged afresh from the readings after
/// the fit: 2.09° and 4.86°.
#[test]
fn live_calibration_leaves_a_calibrated_magnetometer_alone_and_fixes_a_distorted_one() {
    let dir = tmp("mag-online-real");
    let src = fixture("real_broad_06_fast_rotation.csv.gz");
    let (online, err) = replay_online(&src, &dir.join("online.csv"));
    assert!(err.contains("too little to trust live"), "{err}");
    let off_path = dir.join("off.csv");
    replay_to(&src, &off_path, OFF);
    let off = real_common::Table::read(&off_path);
    assert_eq!(online.rows.len(), off.rows.len());
    for i in 0..off.rows.len() {
        let bits = |tab: &real_common::Table| tab.quat_raw("imu", i).map(f64::to_bits);
        assert_eq!(bits(&online), bits(&off), "row {i}");
    }

    let bad = dir.join("distorted.csv");
    distort(&src, &bad);
    let input = real_common::Table::read(&bad);
    let (online, err) = replay_online(&bad, &dir.join("online-distorted.csv"));
    let at_s = online_fit_at_s(&err);
    assert!(at_s <= 15.0, "calibrated at {at_s} s:\n{err}");
    let e = total_deg_from(&input, &online, 16.0);
    let e_after = total_deg_between(&input, &online, at_s, at_s + 2.0);
    eprintln!(
        "BROAD 06 excerpt distorted, calibrated live at {at_s:.1} s: 9D total RMSE over the 2 s \
         after {e_after:.2}°, from 16 s {e:.2}°"
    );
    assert!(e < 1.8, "{e:.2}°");
    assert!(e_after < 4.0, "{e_after:.2}° over the 2 s after the fit");
}

/// `imu9-tumble` (a consumer-grade magnetometer, 25 µT hard iron and 5 % soft iron, turned every
/// way): uncorrected its heading is far off; calibrated live it is as good, from half a minute
/// on, as calibrated from the whole recording. Measured when written (seed 1), 9D total RMSE
/// from 30 s: uncorrected 10.1°, live 0.71° (hard iron at 10 s, refined to hard and soft iron
/// at 20 and 25 s), whole file 0.72°.
#[test]
fn live_calibration_of_a_consumer_magnetometer_matches_the_whole_file_fit() {
    let dir = tmp("mag-online-tumble");
    let rec = dir.join("tumble.csv");
    simulate("imu9-tumble", 60.0, &rec);
    let input = real_common::Table::read(&rec);
    let (online, err) = replay_online(&rec, &dir.join("online.csv"));
    let at_s = online_fit_at_s(&err);
    assert!(at_s <= 20.0, "calibrated at {at_s} s:\n{err}");
    assert!(
        err.contains("calibration refined at") && err.contains("hard and soft iron"),
        "{err}"
    );
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        replay_to(&rec, &out, extra);
        total_deg_from(&input, &real_common::Table::read(&out), 30.0)
    };
    let (e_off, e_file) = (run("off.csv", OFF), run("auto.csv", &[]));
    let e_live = total_deg_from(&input, &online, 30.0);
    eprintln!(
        "imu9-tumble: 9D total RMSE from 30 s: uncorrected {e_off:.2}°, live {e_live:.2}°, whole file {e_file:.2}°"
    );
    assert!(e_off > 5.0, "{e_off:.2}°");
    assert!(e_live < e_file + 0.5, "{e_live:.2}° vs {e_file:.2}°");
}

/// `record` calibrates live by default, says so and logs the fits to the MCAP;
/// `--mag-calibration off` does not try.
#[test]
fn record_calibrates_magnetometers_live_unless_told_not_to() {
    let dir = tmp("mag-online-record");
    let out = dir.join("rec.mcap");
    let args = |extra: &[&str]| {
        let mut a: Vec<String> = [
            "record",
            "--sim",
            "imu9-tumble",
            "--fast",
            "--overwrite",
            "--out",
            out.to_str().unwrap(),
        ]
        .map(str::to_string)
        .into();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let (_, err) = ok_output(&args(&[]));
    assert!(
        err.contains("magnetometer of 'imu': hard") && err.contains("from the motion so far"),
        "{err}"
    );
    // The recording holds the raw data as received: replaying it the live way makes the same
    // fits at the same times.
    let fits = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| l.contains("from the motion so far"))
            .map(|l| l.trim_start_matches("\r\x1b[K").to_string())
            .collect()
    };
    let (_, replayed) = ok_output(&[
        "replay",
        out.to_str().unwrap(),
        "--mag-calibration",
        "online",
        "--out",
        dir.join("again.csv").to_str().unwrap(),
    ]);
    assert!(fits(&err).len() >= 2, "{err}");
    assert_eq!(fits(&err), fits(&replayed));
    if let Some(report) = real_common::validate_mcap(&out, false) {
        let names = report["metadata"].as_array().unwrap();
        let fits = names.iter().filter(|n| *n == "mag-calibration").count();
        assert!(fits >= 2, "a fit and its refinement: {names:?}");
    }
    let (_, err) = ok_output(&args(&["--mag-calibration", "off"]));
    assert!(!err.contains("magnetometer of"), "{err}");
}
