//! Hinge axes estimated when the chain file omits them (FORMATS §3 "estimated when absent"):
//! `replay` runs a first pass with `imu_core::calib::hinge` and presets both axes, `record`
//! (live) sets them once the estimator's verdict is reliable. Real binary, no `/work/shared`.

mod real_common;

use std::path::{Path, PathBuf};

use real_common::{Table, assert_same_rows, fixture, ok_output as run_ok, percentile, tmp};

/// Simulates `scenario` for `seconds` into `dir/NAME.csv`; returns the recording, its chain and
/// the chain with every `axis =` line removed.
fn simulate(dir: &Path, scenario: &str, seconds: f64) -> (PathBuf, PathBuf, PathBuf) {
    real_common::simulate_without_axes(dir, scenario, Some(seconds))
}

fn replay(input: &Path, chain: &Path, out: &Path) -> (Table, String) {
    real_common::replay_with_chain(input, chain, out, &[])
}

/// Errors (degrees) of `est` against `gt` over rows where both are finite: the plain RMSE,
/// the RMSE after removing the mean difference with the same sign and with the opposite sign,
/// the mean difference (same sign), and the rows used.
struct Fit {
    plain: f64,
    same_sign: f64,
    opposite_sign: f64,
    offset: f64,
    n: usize,
}

fn compare(est: &[f64], gt: &[f64]) -> Fit {
    let pairs: Vec<(f64, f64)> = est
        .iter()
        .zip(gt)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .collect();
    let n = pairs.len().max(1) as f64;
    let plain = (pairs.iter().map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n).sqrt();
    let free = |s: f64| {
        let mean = pairs.iter().map(|(a, b)| a - s * b).sum::<f64>() / n;
        let r = (pairs
            .iter()
            .map(|(a, b)| (a - s * b - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        (r, mean)
    };
    let ((same, offset), (opposite, _)) = (free(1.0), free(-1.0));
    Fit {
        plain: plain.to_degrees(),
        same_sign: same.to_degrees(),
        opposite_sign: opposite.to_degrees(),
        offset: offset.to_degrees(),
        n: pairs.len(),
    }
}

/// human-arm (elbow and wrist hinges, 9-axis modules, random motion), 30 s: without axes the
/// replay estimates them (verdict Reliable) and the hinge angles follow the ground truth almost
/// as well as with the declared axes, with the simulator's sign (the convention: child axis
/// largest component positive) and zero. Measured when written (seed 1, all rows): declared
/// elbow 2.70° / wrist 1.44°, estimated elbow 2.70° / wrist 3.19° (offset-free 2.41° /
/// 2.57°, mean offsets within 2°). Bounds: declared + 3°, |offset| < 4°, and the opposite sign
/// fits far worse.
#[test]
fn human_arm_without_axes_matches_ground_truth() {
    let dir = tmp("axes-arm");
    let (csv, chain, no_axis) = simulate(&dir, "human-arm", 30.0);
    let input = Table::read(&csv);
    let (with, _) = replay(&csv, &chain, &dir.join("with.csv"));
    let (without, err) = replay(&csv, &no_axis, &dir.join("without.csv"));
    assert_same_rows(&input, &without);
    for joint in ["elbow", "wrist"] {
        assert!(
            err.contains(&format!("hinge {joint}: estimated axis")) && err.contains("Reliable"),
            "stderr names the estimated axis and its verdict: {err}"
        );
        let gt = input.column(&format!("gt.{joint}.angle"));
        let declared = compare(&with.column(&format!("{joint}.angle")), &gt).plain;
        let est = without.column(&format!("{joint}.angle"));
        assert!(
            est.iter().all(|v| v.is_finite()),
            "{joint}: every angle finite"
        );
        let f = compare(&est, &gt);
        eprintln!(
            "{joint}: declared axis {declared:.3}°, estimated axis {:.3}° (offset-free {:.3}°, offset {:.3}°, opposite sign {:.3}°) over {} rows",
            f.plain, f.same_sign, f.offset, f.opposite_sign, f.n
        );
        assert!(f.n > input.rows.len() / 2, "{joint}: scored rows {}", f.n);
        assert!(
            f.plain <= declared + 3.0,
            "{joint}: estimated-axis RMSE {:.3}° vs declared {declared:.3}° + 3°",
            f.plain
        );
        assert!(
            f.offset.abs() < 4.0,
            "{joint}: zero offset {:.3}°",
            f.offset
        );
        assert!(
            f.opposite_sign > 3.0 * f.same_sign,
            "{joint}: sign undetermined ({:.3}° vs {:.3}°)",
            f.same_sign,
            f.opposite_sign
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// chain5 (four hinges): the base hinge's parent hardly leaves its axis, so the estimator says
/// WeakExcitation; replay warns clearly and still uses the axis. Measured when written
/// (seed 1, 30 s, plain RMSE over all rows): declared h2..h5 2.72 / 6.10 / 3.57 / 2.93°,
/// estimated 3.14 / 5.95 / 3.07 / 3.35°. Bound: declared + 3°.
#[test]
fn chain5_without_axes_warns_on_weak_excitation() {
    let dir = tmp("axes-chain5");
    let (csv, chain, no_axis) = simulate(&dir, "chain5", 30.0);
    let input = Table::read(&csv);
    let (with, _) = replay(&csv, &chain, &dir.join("with.csv"));
    let (without, err) = replay(&csv, &no_axis, &dir.join("without.csv"));
    assert!(
        err.contains("warning: hinge h2: the estimated axis is NOT reliable (WeakExcitation)"),
        "{err}"
    );
    for joint in ["h2", "h3", "h4", "h5"] {
        let gt = input.column(&format!("gt.{joint}.angle"));
        let declared = compare(&with.column(&format!("{joint}.angle")), &gt).plain;
        let f = compare(&without.column(&format!("{joint}.angle")), &gt);
        let (plain, n) = (f.plain, f.n);
        // The joint's flags column: the first row waits for its sensors (NOT_READY), the start
        // relation's yaw comes from gravity (YAW_ASSUMED), and with 3-axis gyros the fused
        // method corrects the differential angle (FUSION_CORRECTED) almost all the time.
        use imu_core::tracker::JointFlags;
        for table in [&with, &without] {
            let flags: Vec<u16> = table
                .column(&format!("{joint}.flags"))
                .iter()
                .map(|f| *f as u16)
                .collect();
            assert_eq!(flags.len(), input.rows.len());
            assert!(
                flags[0] & JointFlags::NOT_READY != 0,
                "{joint}: {}",
                flags[0]
            );
            let share = |bit: u16| {
                flags.iter().filter(|f| **f & bit != 0).count() as f64 / flags.len() as f64
            };
            assert!(share(JointFlags::NOT_READY) < 0.01, "{joint}");
            assert!(share(JointFlags::YAW_ASSUMED) > 0.99, "{joint}");
            assert!(share(JointFlags::FUSION_CORRECTED) > 0.9, "{joint}");
            assert_eq!(share(JointFlags::AXIS_UNKNOWN), 0.0, "{joint}");
        }
        eprintln!("{joint}: declared {declared:.3}°, estimated {plain:.3}° over {n} rows");
        assert!(n > input.rows.len() / 2);
        assert!(
            plain <= declared + 3.0,
            "{joint}: {plain:.3}° vs {declared:.3}°"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// chain5 cut to its first 4 s: the segments start moving while every hinge turns by less
/// than 3° (ground truth), so no axis is determined. Before the joint-rate criterion
/// (`HingeParams::min_joint_rate_rad_s`) replay called h2–h4 `Reliable` with axes 56–83° from
/// the simulator's and σ below 2°; measured after: every hinge's RMS joint rate 0.045–0.091 rad/s
/// and every one warned about.
#[test]
fn short_chain5_warns_on_every_barely_turning_hinge() {
    let dir = tmp("axes-chain5-short");
    let (csv, _, no_axis) = simulate(&dir, "chain5", 4.0);
    let input = Table::read(&csv);
    for joint in ["h2", "h3", "h4", "h5"] {
        let gt = input.column(&format!("gt.{joint}.angle"));
        let range = gt.iter().fold(0f64, |m, v| m.max(v.abs())).to_degrees();
        assert!(
            range < 3.0,
            "{joint} turns {range:.1}° in 4 s: not the case tested"
        );
    }
    let (_, err) = replay(&csv, &no_axis, &dir.join("without.csv"));
    for joint in ["h2", "h3", "h4", "h5"] {
        assert!(
            err.contains(&format!(
                "warning: hinge {joint}: the estimated axis is NOT reliable (WeakExcitation)"
            )),
            "{joint}:\n{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The Movella DOT knee log (chain without axis): finite angles in every row, within a
/// physiological knee range (−30°…150°, generous for soft tissue and the start pose) and with
/// a real flexion movement (5–95 % spread > 40°). Measured when written: −16.9…91.5°, spread 101°.
#[test]
fn movella_knee_gets_finite_physiological_angles() {
    let dir = tmp("axes-knee");
    let input_path = fixture("real_movella_knee1.csv.gz");
    let input = Table::read(&input_path);
    let (est, err) = replay(
        &input_path,
        &fixture("real_movella_knee.toml"),
        &dir.join("knee.csv"),
    );
    assert_same_rows(&input, &est);
    assert!(err.contains("hinge knee: estimated axis"), "{err}");
    let knee: Vec<f64> = est
        .column("knee.angle")
        .iter()
        .map(|a| a.to_degrees())
        .collect();
    assert!(
        knee.iter().all(|a| a.is_finite()),
        "every knee angle finite"
    );
    let (lo, hi) = (percentile(&knee, 0.0), percentile(&knee, 100.0));
    let spread = percentile(&knee, 95.0) - percentile(&knee, 5.0);
    eprintln!("knee {lo:.1}…{hi:.1}°, 5–95 % spread {spread:.1}°");
    assert!(lo >= -30.0 && hi <= 150.0, "knee range {lo:.1}…{hi:.1}°");
    assert!(spread > 40.0, "knee flexion spread {spread:.1}°");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Live (record from the simulator, chain without axes): the session estimates online and
/// announces each axis once reliable (measured when written: wrist at 11.0 s, elbow at 12.0 s
/// of 30 s, with the default 10 s of motion before the first attempt).
#[test]
fn record_estimates_axes_online() {
    let dir = tmp("axes-live");
    let (_, _, no_axis) = simulate(&dir, "human-arm", 1.0);
    let out = dir.join("live.mcap");
    let (_, err) = run_ok(&[
        "record".as_ref(),
        "--sim".as_ref(),
        "human-arm".as_ref(),
        "--fast".as_ref(),
        "--duration".as_ref(),
        "30".as_ref(),
        "--chain".as_ref(),
        no_axis.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    for joint in ["elbow", "wrist"] {
        let line = err
            .lines()
            .find(|l| l.contains(&format!("hinge {joint}: axis estimated at")))
            .unwrap_or_else(|| panic!("no online estimate for {joint}: {err}"));
        let t: f64 = line
            .split("estimated at ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("time in {line}"));
        assert!((10.0..=25.0).contains(&t), "{joint} estimated at {t} s");
        assert!(line.contains("Reliable"), "{line}");
    }
    // The axes are in the MCAP metadata (`hinge-axes`, one record per joint).
    let (info, _) = run_ok(&["info".as_ref(), out.as_os_str()]);
    for joint in ["elbow", "wrist"] {
        assert!(
            info.lines().any(|l| l.contains("metadata hinge-axes")
                && l.contains(&format!("joint={joint}"))
                && l.contains("verdict=Reliable")),
            "{info}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `calibrate` writes the axes of hinges the chain leaves without one, from the motion of the
/// whole recording (chain5, 30 s, rest 0–1.02 s): only `Reliable` fits (h3, h4, h5; h2 is
/// weakly excited and is reported, not written), each within 5° of the simulator's declared
/// axis (measured when written: 0.9 / 3.8 / 2.6°), and `replay --calibration` then needs no
/// estimate for them.
#[test]
fn calibrate_writes_hinge_axes_from_motion() {
    let dir = tmp("axes-calibrate");
    let (csv, chain, no_axis) = simulate(&dir, "chain5", 30.0);
    let cal = dir.join("cal.toml");
    let (_, err) = run_ok(&[
        "calibrate".as_ref(),
        csv.as_os_str(),
        "--chain".as_ref(),
        no_axis.as_os_str(),
        "--rest".as_ref(),
        "0:1.02".as_ref(),
        "--out".as_ref(),
        cal.as_os_str(),
    ]);
    assert!(
        err.contains("joint 'h2': no axis written: the motion does not determine it"),
        "{err}"
    );
    let written: toml::Table = std::fs::read_to_string(&cal).unwrap().parse().unwrap();
    let declared: toml::Table = std::fs::read_to_string(&chain).unwrap().parse().unwrap();
    let joints = written["joint"].as_table().expect("[joint] tables");
    assert_eq!(
        joints.keys().map(String::as_str).collect::<Vec<_>>(),
        ["h3", "h4", "h5"]
    );
    let axis = |v: &toml::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_float().unwrap())
            .collect()
    };
    for (name, entry) in joints {
        let est = axis(&entry["axis"]);
        let truth = declared["joint"]
            .as_array()
            .unwrap()
            .iter()
            .find(|j| j["name"].as_str() == Some(name.as_str()))
            .map(|j| axis(&j["axis"]))
            .unwrap();
        let dot: f64 = est.iter().zip(&truth).map(|(a, b)| a * b).sum();
        let angle = dot.abs().min(1.0).acos().to_degrees();
        eprintln!("{name}: {angle:.2}° from the declared axis");
        assert!(angle < 5.0, "{name}: {est:?} vs {truth:?} ({angle:.2}°)");
    }
    let (_, err) = run_ok(&[
        "replay".as_ref(),
        csv.as_os_str(),
        "--chain".as_ref(),
        no_axis.as_os_str(),
        "--calibration".as_ref(),
        cal.as_os_str(),
        "--out".as_ref(),
        dir.join("est.csv").as_os_str(),
    ]);
    for j in ["h3", "h4", "h5"] {
        assert!(!err.contains(&format!("hinge {j}: estimated")), "{err}");
    }
    assert!(
        err.contains("hinge h2"),
        "h2 is still estimated by replay: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The thesis modules' 2-axis gyros give the hinge fit nothing: the warning says why and what
/// to do instead, rather than only "0 usable samples".
#[test]
fn a_hinge_between_two_axis_gyros_says_why_it_has_no_axis() {
    let d = tmp("axes-two-axis");
    let (rec, _, no_axis) = simulate(&d, "fanuc-exp1", 8.0);
    let (_, stderr) = run_ok(&[
        "replay",
        rec.to_str().unwrap(),
        "--chain",
        no_axis.to_str().unwrap(),
        "-q",
    ]);
    assert!(
        stderr.contains("hinge j5: no axis could be estimated")
            && stderr.contains("a 2-axis gyro")
            && stderr.contains("declare the hinge's `axis` in the chain"),
        "{stderr}"
    );
}
