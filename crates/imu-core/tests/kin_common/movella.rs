//! The Movella DOT knee logs in `<workspace>/../shared/data` (real recordings, not distributed
//! with the crate): locating them, and reading the femur and tibia modules' samples.

use std::io::Read;
use std::path::{Path, PathBuf};

use imu_core::ImuSample;
use imu_core::calib::hinge::GyroPair;

/// The two knee logs.
pub const KNEE_LOGS: [&str; 2] = ["movella_dot_knee1.csv.gz", "movella_dot_knee2.csv.gz"];

/// `<workspace>/../shared/data`, or `None` (printing that the test is skipped) when absent.
pub fn data_dir() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if d.is_dir() {
        Some(d)
    } else {
        println!("skipping: ../shared/data not found");
        None
    }
}

/// `(name, path)` of each of `names` in the data directory; a missing one is skipped with a
/// message (and all of them without the directory).
pub fn logs(names: &[&'static str]) -> Vec<(&'static str, PathBuf)> {
    let Some(dir) = data_dir() else {
        return Vec::new();
    };
    names
        .iter()
        .filter_map(|&name| {
            let path = dir.join(name);
            if path.is_file() {
                Some((name, path))
            } else {
                println!("skipping {name}: not found");
                None
            }
        })
        .collect()
}

/// Rows of `(t_us, [femur, tibia])` of an imu-csv.gz knee log: every row with a time stamp
/// after the previous row's and every acc and gyro value present (m/s², rad/s; the
/// magnetometer, µT, as far as present, NaN otherwise).
pub fn knee_rows(path: &Path) -> Vec<(u64, [ImuSample; 2])> {
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap())
        .read_to_string(&mut text)
        .unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let t_col = col("t").unwrap();
    let cols: Vec<[Option<usize>; 9]> = ["femur", "tibia"]
        .iter()
        .map(|s| {
            let mut c = [None; 9];
            for (q, quantity) in ["acc", "gyr", "mag"].iter().enumerate() {
                for (a, axis) in ["x", "y", "z"].iter().enumerate() {
                    c[3 * q + a] = col(&format!("{s}.{quantity}_{axis}"));
                }
            }
            c
        })
        .collect();
    let mut out = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let Some(t) = f
            .get(t_col)
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|t| t.is_finite())
        else {
            continue;
        };
        let t_us = (t * 1e6).round() as u64;
        let mut pair = [ImuSample::empty(t_us); 2];
        let mut complete = true;
        for (s, c) in pair.iter_mut().zip(&cols) {
            let v = |i: usize| {
                c[i].and_then(|k| f.get(k))
                    .and_then(|x| x.parse::<f32>().ok())
                    .unwrap_or(f32::NAN)
            };
            s.acc_m_s2 = [v(0), v(1), v(2)];
            s.gyr_rad_s = [v(3), v(4), v(5)];
            s.mag = [v(6), v(7), v(8)];
            complete &= s.acc_m_s2.iter().chain(&s.gyr_rad_s).all(|x| x.is_finite());
        }
        if complete && out.last().is_none_or(|(t0, _)| t_us > *t0) {
            out.push((t_us, pair));
        }
    }
    out
}

/// The femur (parent) and tibia (child) gyro pairs of `rows`.
pub fn gyro_pairs(rows: &[(u64, [ImuSample; 2])]) -> Vec<GyroPair> {
    rows.iter()
        .map(|(_, s)| GyroPair::from_samples(&s[0], &s[1]))
        .collect()
}
