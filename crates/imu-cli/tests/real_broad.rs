//! Accuracy of `imu-cli replay` on real BROAD recordings (excerpts in `fixtures/real_broad_*`,
//! CC BY 4.0, Laidig et al. 2021; see `fixtures/REAL-DATA.md`).
//!
//! The errors are computed here, independently of the CLI, from the estimates CSV and the
//! fixture's `gt.*` columns, BROAD's way: `q_err = q_est ⊗ q_gt⁻¹`, total = 2·acos|w|,
//! heading = 2·atan|z/w|, inclination = 2·acos √(w² + z²), RMSE in degrees over the rows with
//! `gt.movement == 1` (rows without ground truth skipped). The CLI's own error table must agree.
//!
//! 9D: the recording as it is. 6D: the same recording with the magnetometer columns removed
//! (the CLI then runs the magnetometer-free filter); its heading is arbitrary, so it is scored by
//! the inclination and by the total error after removing the constant heading offset (circular
//! mean of the signed heading error), like BROAD's 6D evaluation.
//!
//! Bounds: the values measured through the CLI (dev profile, default `best` processing) when
//! the test was written — the best measurement the project has delivered — × 1.5 + 0.5°. A
//! failure means the accuracy on real data got worse.

mod real_common;

use nalgebra::{UnitQuaternion, Vector3};
use real_common::{Table, assert_same_rows, fixture, replay, rms_deg, strip_mag, tmp};

/// Errors of one run, degrees.
#[derive(Debug, Clone, Copy)]
struct Scores {
    samples: usize,
    total_deg: f64,
    heading_deg: f64,
    inclination_deg: f64,
    /// Total error after removing the constant heading offset.
    aligned_total_deg: f64,
}

fn score(input: &Table, est: &Table) -> Scores {
    assert_same_rows(input, est);
    let mv = input.col("gt.movement");
    let mut errs: Vec<UnitQuaternion<f64>> = Vec::new();
    for i in 0..input.rows.len() {
        if input.rows[i][mv] != 1.0 {
            continue;
        }
        let Some(gt) = input.quat("gt.imu", i) else {
            continue;
        };
        // No estimate only while the filter starts (an excerpt may start in motion).
        let Some(q) = est.quat("imu", i) else {
            let since_start_s = est.rows[i][0] - est.rows[0][0];
            assert!(
                since_start_s < 0.5,
                "{}: row {i} (t = {}): no estimate during movement",
                est.path.display(),
                est.rows[i][0]
            );
            continue;
        };
        errs.push(q * gt.inverse());
    }
    assert!(errs.len() > 1000, "only {} scored rows", errs.len());
    let total: Vec<f64> = errs
        .iter()
        .map(|e| 2.0 * e.w.abs().min(1.0).acos())
        .collect();
    let heading: Vec<f64> = errs
        .iter()
        .map(|e| 2.0 * (e.k / e.w).abs().atan())
        .collect();
    let incl: Vec<f64> = errs
        .iter()
        .map(|e| 2.0 * (e.w * e.w + e.k * e.k).sqrt().min(1.0).acos())
        .collect();
    let (s, c) = errs.iter().fold((0.0, 0.0), |(s, c), e| {
        let h = 2.0 * e.k.atan2(e.w);
        (s + h.sin(), c + h.cos())
    });
    let offset = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -f64::atan2(s, c));
    let aligned: Vec<f64> = errs
        .iter()
        .map(|e| 2.0 * (offset * e).w.abs().min(1.0).acos())
        .collect();
    Scores {
        samples: errs.len(),
        total_deg: rms_deg(&total),
        heading_deg: rms_deg(&heading),
        inclination_deg: rms_deg(&incl),
        aligned_total_deg: rms_deg(&aligned),
    }
}

/// The CLI's printed error table for sensor `imu`: (samples, total, heading, inclination).
fn cli_table(stdout: &str) -> (usize, f64, f64, f64) {
    assert!(
        stdout.contains("over gt.movement == 1"),
        "no movement-masked error table in:\n{stdout}"
    );
    let row = |q: &str| -> (usize, f64) {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(&format!("imu {q} ")))
            .unwrap_or_else(|| panic!("no 'imu {q}' row in:\n{stdout}"));
        let f: Vec<&str> = line.split_whitespace().collect();
        (f[2].parse().unwrap(), f[3].parse().unwrap())
    };
    let (n, t) = row("total");
    let (nh, h) = row("heading");
    let (ni, i) = row("inclination");
    assert!(n == nh && n == ni, "{stdout}");
    (n, t, h, i)
}

/// Measured values (degrees) of one fixture: 9D total, heading, inclination; 6D inclination,
/// heading-aligned total.
struct Measured {
    file: &'static str,
    total_9d: f64,
    heading_9d: f64,
    incl_9d: f64,
    incl_6d: f64,
    aligned_total_6d: f64,
}

fn bound(measured: f64) -> f64 {
    measured * 1.5 + 0.5
}

fn check(m: &Measured) {
    let input_path = fixture(m.file);
    let input = Table::read(&input_path);
    let dir = tmp(m.file.trim_end_matches(".csv.gz"));

    // 9D: the recording as it is.
    let (est, stdout) = replay(&input_path, &dir, "est9d", &["--quiet"]);
    let s9 = score(&input, &est);
    let (n, t, h, i) = cli_table(&stdout);
    eprintln!(
        "{} 9D: {} rows scored; total {:.3}° heading {:.3}° inclination {:.3}° (CLI table: {n} rows, {t:.3} / {h:.3} / {i:.3})",
        m.file, s9.samples, s9.total_deg, s9.heading_deg, s9.inclination_deg
    );
    assert_eq!(
        n, s9.samples,
        "CLI table scores other rows than BROAD's mask"
    );
    for (name, cli, ours) in [
        ("total", t, s9.total_deg),
        ("heading", h, s9.heading_deg),
        ("inclination", i, s9.inclination_deg),
    ] {
        assert!(
            (cli - ours).abs() < 0.01,
            "{}: CLI {name} RMSE {cli:.3}° but the estimates give {ours:.3}°",
            m.file
        );
    }

    // 6D: the same recording without magnetometer.
    let stripped = dir.join("no_mag.csv");
    strip_mag(&input_path, &stripped);
    let (est6, _) = replay(&stripped, &dir, "est6d", &["--quiet"]);
    let s6 = score(&input, &est6);
    eprintln!(
        "{} 6D: inclination {:.3}°, total after heading offset {:.3}° (raw total {:.3}°)",
        m.file, s6.inclination_deg, s6.aligned_total_deg, s6.total_deg
    );

    for (what, got, measured) in [
        ("9D total", s9.total_deg, m.total_9d),
        ("9D heading", s9.heading_deg, m.heading_9d),
        ("9D inclination", s9.inclination_deg, m.incl_9d),
        ("6D inclination", s6.inclination_deg, m.incl_6d),
        (
            "6D total (heading offset removed)",
            s6.aligned_total_deg,
            m.aligned_total_6d,
        ),
    ] {
        assert!(
            got <= bound(measured),
            "{}: {what} RMSE {got:.3}° exceeds {:.3}° (measured {measured:.3}° when written)",
            m.file,
            bound(measured)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn broad_06_fast_rotation_accuracy() {
    // Measured at commit 99c31fd (plain gyro median). From e067ce5 on (the pipeline's gyro
    // median behind a 0.35 rad/s spike gate by default) the CLI gives 6.520 / 5.801 / 2.979 /
    // 2.979 / 3.610 here (8.62° instead of 4.60° on the whole trial; HEAD 2166f79 built with and
    // without the gate, nothing else changed): a regression on fast rotation, reported; the
    // bounds stayed at the better measurement (3.953 / 3.325 / 2.139 / 2.139 / 3.413) until
    // later changes beat it. Re-measured when replay started calibrating the magnetometer from
    // the recording's own motion (`--mag-calibration auto`; 9D total 3.44° before it).
    check(&Measured {
        file: "real_broad_06_fast_rotation.csv.gz",
        total_9d: 2.819,
        heading_9d: 2.600,
        incl_9d: 1.092,
        incl_6d: 1.092,
        aligned_total_6d: 2.820,
    });
}

#[test]
fn broad_24_tapping_accuracy() {
    // Re-measured when the spike gate started keeping the rotation of a jump that proves to be
    // motion (it was 1.468 / 1.239 / 0.787 / 0.787 / 0.816 when the test was written; 0.846 /
    // 0.587 / 0.609 / 0.609 / 0.629 just before that change). Replay's own magnetometer
    // calibration (hard iron from these 24 s) gives 0.846 / 0.615 / 0.581 in 9D: the bounds
    // stay at the better measurement.
    check(&Measured {
        file: "real_broad_24_tapping.csv.gz",
        total_9d: 0.784,
        heading_9d: 0.526,
        incl_9d: 0.581,
        incl_6d: 0.581,
        aligned_total_6d: 0.603,
    });
}

#[test]
fn broad_28_magnet_accuracy() {
    // Re-measured 2026-12-17 (it was 2.737 / 2.529 / 1.047 / 1.047 / 1.703 when the test was
    // written). Replay's own magnetometer calibration refuses this excerpt (the magnet spreads
    // the corrected magnitude by 23 %), so it replays uncalibrated.
    check(&Measured {
        file: "real_broad_28_magnet.csv.gz",
        total_9d: 1.003,
        heading_9d: 0.741,
        incl_9d: 0.675,
        incl_6d: 0.675,
        aligned_total_6d: 0.798,
    });
}
