//! Hinge axes from `imu-cli calibrate`, end to end with the real binary: their sign (a move
//! that turns the joint negative must not flip the axis or turn the mount by 180°) and their
//! parent side (an axis known on the child side only must not leave the knee angle to the start
//! relation's assumed relative heading).

mod real_common;

use std::path::{Path, PathBuf};

use real_common::{fixture, ok_output, tmp};

/// The RMSE (degrees) of `quantity` in the error table `replay -q` printed to `stdout`.
fn table_rmse(stdout: &str, quantity: &str) -> f64 {
    stdout
        .lines()
        .find_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.len() == 4 && f[0] == quantity && f[1] == "angle")
                .then(|| f[3].parse().ok())
                .flatten()
        })
        .unwrap_or_else(|| panic!("no '{quantity}' row in the error table:\n{stdout}"))
}

/// `imu-cli replay INPUT --chain CHAIN -q [--calibration CAL]`: the error table (stdout).
fn replay_table(input: &Path, chain: &Path, cal: Option<&Path>) -> String {
    let mut args = vec![
        "replay".as_ref(),
        input.as_os_str(),
        "--chain".as_ref(),
        chain.as_os_str(),
        "-q".as_ref(),
    ];
    if let Some(c) = cal {
        args.extend(["--calibration".as_ref(), c.as_os_str()]);
    }
    ok_output(&args).0
}

/// Thesis experiment 1 (seed 1): J5 turns 0 → −90 → 0°, the wrist module beyond it. The move
/// segment 4–12 s turns J5 alone, negative. Before the sign came from a convention,
/// `principal_axis` signed the measured axis by the move's direction: with the chain's axis
/// [1, 0, 0] the mount fit turned the wrist sensor 180° about z (J5 RMSE 110.5° with the
/// calibration, 0.073° without); with no axis in the chain, the written axis [−1, 0.006, 0]
/// gave the same 110.5°. Measured after: 0.070° both ways.
#[test]
fn a_negative_move_keeps_the_hinge_axis_sign() {
    let dir = tmp("axis-sign");
    let (csv, chain, no_axis) = real_common::simulate_without_axes(&dir, "fanuc-exp1", None);
    let text = std::fs::read_to_string(&chain).unwrap();
    assert!(text.contains("axis = [1.0"), "{text}");
    let plain = table_rmse(&replay_table(&csv, &chain, None), "j5");
    for (what, c) in [("declared axis", &chain), ("no axis", &no_axis)] {
        let cal = dir.join(format!("{}.cal.toml", what.replace(' ', "_")));
        ok_output(&[
            "calibrate".as_ref(),
            csv.as_os_str(),
            "--chain".as_ref(),
            c.as_os_str(),
            "--rest".as_ref(),
            "0:3".as_ref(),
            "--move".as_ref(),
            "4:12".as_ref(),
            "--out".as_ref(),
            cal.as_os_str(),
        ]);
        let (file, written) = imu_io::calibration::CalibrationFile::load(&cal).unwrap();
        let s2 = &file.sensor["s2"];
        let m = s2.move_axis.expect("move_axis of the wrist sensor");
        assert!(
            m[0] > 0.99,
            "{what}: move_axis {m:?} points against +x:\n{written}"
        );
        if c == &chain {
            let q = s2.mount.expect("mount from the move");
            let turn = 2.0 * f64::from(q[0].abs().min(1.0)).acos().to_degrees();
            assert!(turn < 5.0, "{what}: mount turns {turn:.1}°:\n{written}");
        } else {
            let axis = file.joint["j5"].axis;
            assert!(axis[0] > 0.99, "{what}: axis {axis:?}:\n{written}");
        }
        let rmse = table_rmse(&replay_table(&csv, c, Some(&cal)), "j5");
        eprintln!("{what}: J5 RMSE {rmse:.3}° with the calibration, {plain:.3}° without");
        assert!(
            rmse < 0.3,
            "{what}: J5 RMSE {rmse:.3}° with the calibration:\n{written}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The knee angles (degrees) of `imu-cli replay INPUT --chain CHAIN EXTRA… --out DIR/NAME.csv`,
/// and stderr.
fn knee(dir: &Path, name: &str, input: &Path, chain: &Path, extra: &[&str]) -> (Vec<f64>, String) {
    let out = dir.join(format!("{name}.csv"));
    let (t, err) = real_common::replay_with_chain(input, chain, &out, extra);
    let deg = t
        .column("knee.angle")
        .iter()
        .map(|a| a.to_degrees())
        .collect();
    (deg, err)
}

/// Largest |a − b| (degrees) over the rows; a row with NaN on either side counts as infinite.
fn largest_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            if x.is_finite() && y.is_finite() {
                (x - y).abs()
            } else {
                f64::INFINITY
            }
        })
        .fold(0.0, f64::max)
}

/// Smallest and largest value.
fn range(a: &[f64]) -> (f64, f64) {
    a.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(*v), hi.max(*v))
        })
}

/// The three-number vector after `label` in `text` (`[a, b, c]`).
fn vector_after(text: &str, label: &str) -> [f64; 3] {
    let at = text
        .find(label)
        .unwrap_or_else(|| panic!("no '{label}' in {text}"));
    let rest = &text[at + label.len()..];
    let (open, close) = (rest.find('[').unwrap(), rest.find(']').unwrap());
    let v: Vec<f64> = rest[open + 1..close]
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

/// `chain` with `axis` declared for its hinge, written to `dir/declared.toml`.
fn chain_with_axis(dir: &Path, chain: &Path, axis: [f64; 3]) -> PathBuf {
    let text = std::fs::read_to_string(chain).unwrap();
    let declared = text.replace(
        "kind = \"hinge\"",
        &format!(
            "axis = [{}, {}, {}]\nkind = \"hinge\"",
            axis[0], axis[1], axis[2]
        ),
    );
    assert_ne!(declared, text);
    let path = dir.join("declared.toml");
    std::fs::write(&path, declared).unwrap();
    path
}

/// A calibration file with only `[joint.knee]` and `joint_lines` in it.
fn write_calibration(dir: &Path, name: &str, joint_lines: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!("format = \"imu-chain-calibration\"\nversion = 1\n\n[joint.knee]\n{joint_lines}"),
    )
    .unwrap();
    path
}

/// The knee excerpt (Movella DOT, 24 s; fixture): replay estimates both sides of the knee axis
/// and gives a plausible flexion (measured −15…94°). The same child axis given alone — in the
/// chain, or in a calibration file as `calibrate` wrote it before `axis_parent` — left the
/// parent side to the start relation, whose relative heading is assumed: −151…16°, drifting.
/// Now replay's first pass fits the parent side for it; and a calibration file with both sides
/// is used as given. Each must match the plain replay within a fraction of a degree (the axes
/// here are read back from stderr with 4 decimals).
#[test]
fn a_child_side_hinge_axis_gets_its_parent_side() {
    let dir = tmp("axis-parent");
    let input = fixture("real_movella_knee1.csv.gz");
    let chain = fixture("real_movella_knee.toml");
    let (plain, err) = knee(&dir, "plain", &input, &chain, &[]);
    let child = vector_after(&err, "axis (child segment frame)");
    let parent = vector_after(&err, "parent side");
    let (lo, hi) = range(&plain);
    eprintln!("plain replay: knee {lo:.1}…{hi:.1}°, axis {child:?} / {parent:?}");
    let v = |a: [f64; 3]| format!("[{}, {}, {}]", a[0], a[1], a[2]);
    let both = write_calibration(
        &dir,
        "both.toml",
        &format!("axis = {}\naxis_parent = {}\n", v(child), v(parent)),
    );
    let child_only = write_calibration(&dir, "child.toml", &format!("axis = {}\n", v(child)));
    let declared = chain_with_axis(&dir, &chain, child);
    let cases: [(&str, &Path, Vec<&str>); 3] = [
        (
            "calibration with both sides",
            &chain,
            vec!["--calibration", both.to_str().unwrap()],
        ),
        (
            "calibration with the child side",
            &chain,
            vec!["--calibration", child_only.to_str().unwrap()],
        ),
        ("axis declared in the chain", &declared, vec![]),
    ];
    for (what, c, extra) in cases {
        let (angles, err) = knee(&dir, what.replace(' ', "_").as_str(), &input, c, &extra);
        let d = largest_difference(&angles, &plain);
        let (lo, hi) = range(&angles);
        eprintln!("{what}: knee {lo:.1}…{hi:.1}°, at most {d:.3}° from the plain replay");
        assert!(
            d < 0.5,
            "{what}: knee {lo:.1}…{hi:.1}°, up to {d:.1}° from the plain replay's\n{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The brief's repro on the whole knee1 log (`/work/shared/data`; skipped without it):
/// `calibrate --rest none --mag 0:50` writes the knee axis it fits from the motion on both
/// sides, and replaying with that file gives the plain replay's knee angle (before: the file
/// had the child side only, −297…13.6° against −22…103°).
#[test]
fn calibrated_knee_axis_replays_as_the_plain_replay() {
    let Some(data) = real_common::shared_data() else {
        return;
    };
    let input = data.join("movella_dot_knee1.csv.gz");
    let chain = data.join("movella_knee.toml");
    if !input.exists() || !chain.exists() {
        eprintln!(
            "skipping: {} or {} not found",
            input.display(),
            chain.display()
        );
        return;
    }
    let dir = tmp("axis-parent-shared");
    let cal = dir.join("kc.toml");
    ok_output(&[
        "calibrate".as_ref(),
        input.as_os_str(),
        "--chain".as_ref(),
        chain.as_os_str(),
        "--rest".as_ref(),
        "none".as_ref(),
        "--mag".as_ref(),
        "0:50".as_ref(),
        "--out".as_ref(),
        cal.as_os_str(),
    ]);
    let (file, text) = imu_io::calibration::CalibrationFile::load(&cal).unwrap();
    assert!(file.joint["knee"].axis_parent.is_some(), "{text}");
    let (plain, _) = knee(&dir, "plain", &input, &chain, &[]);
    let (calibrated, err) = knee(
        &dir,
        "cal",
        &input,
        &chain,
        &["--calibration", cal.to_str().unwrap()],
    );
    let d = largest_difference(&calibrated, &plain);
    let ((lo, hi), (plo, phi)) = (range(&calibrated), range(&plain));
    eprintln!(
        "knee {lo:.1}…{hi:.1}° with the calibration, {plo:.1}…{phi:.1}° without; at most {d:.3}° apart"
    );
    assert!(
        d < 0.5,
        "knee {lo:.1}…{hi:.1}° with the calibration, {plo:.1}…{phi:.1}° without\n{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
