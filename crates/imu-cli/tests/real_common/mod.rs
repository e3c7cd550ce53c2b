//! Helpers for the real-recording tests (`real_*.rs`): reading imu-csv tables (plain or gzip),
//! running `imu-cli replay` on a fixture, and quaternion errors.
//!
//! The fixtures are excerpts of public recordings, see `fixtures/REAL-DATA.md`.
#![allow(dead_code)]

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

// The process helpers (the binary, temporary folders, running it) are the end-to-end tests'.
#[path = "../common/mod.rs"]
mod common;
#[allow(unused_imports)] // each test file uses some of them
pub use common::{bin, fails, ok, ok_output, replay_to, shared_data, simulate, tmp, validate_mcap};

/// A file in `<workspace>/fixtures`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(name)
}

/// An imu-csv table: metadata lines, header, rows as f64 (empty field or `nan` → NaN).
pub struct Table {
    pub path: PathBuf,
    pub comments: Vec<String>,
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    /// Reads `path` (`.gz` by name).
    pub fn read(path: &Path) -> Table {
        let f = File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let r: Box<dyn Read> = if path.extension().is_some_and(|e| e == "gz") {
            Box::new(flate2::read::MultiGzDecoder::new(f))
        } else {
            Box::new(f)
        };
        let mut comments = Vec::new();
        let mut header = Vec::new();
        let mut rows = Vec::new();
        for (i, line) in BufReader::new(r).lines().enumerate() {
            let line = line.unwrap_or_else(|e| panic!("{}: line {}: {e}", path.display(), i + 1));
            if line.starts_with('#') && header.is_empty() {
                comments.push(line);
            } else if header.is_empty() {
                header = line.split(',').map(str::to_string).collect();
            } else if !line.is_empty() {
                let row: Vec<f64> = line
                    .split(',')
                    .map(|v| {
                        if v.is_empty() {
                            f64::NAN
                        } else {
                            v.parse().unwrap_or_else(|e| {
                                panic!("{}: line {}: {v:?}: {e}", path.display(), i + 1)
                            })
                        }
                    })
                    .collect();
                assert_eq!(
                    row.len(),
                    header.len(),
                    "{}: line {}: field count",
                    path.display(),
                    i + 1
                );
                rows.push(row);
            }
        }
        assert!(!rows.is_empty(), "{}: no rows", path.display());
        Table {
            path: path.to_path_buf(),
            comments,
            header,
            rows,
        }
    }

    /// Index of column `name`.
    pub fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("{}: no column {name}", self.path.display()))
    }

    /// Whether column `name` exists.
    pub fn has(&self, name: &str) -> bool {
        self.header.iter().any(|h| h == name)
    }

    /// Column `name` as a vector.
    pub fn column(&self, name: &str) -> Vec<f64> {
        let c = self.col(name);
        self.rows.iter().map(|r| r[c]).collect()
    }

    /// `prefix.quat_{w,x,y,z}` of row `i` (None when any component is NaN).
    pub fn quat(&self, prefix: &str, i: usize) -> Option<UnitQuaternion<f64>> {
        let c: Vec<usize> = ["w", "x", "y", "z"]
            .iter()
            .map(|a| self.col(&format!("{prefix}.quat_{a}")))
            .collect();
        let r = &self.rows[i];
        let q = Quaternion::new(r[c[0]], r[c[1]], r[c[2]], r[c[3]]);
        q.coords
            .iter()
            .all(|v| v.is_finite())
            .then(|| UnitQuaternion::new_normalize(q))
    }

    /// `prefix.quat_*` of row `i` as the raw 4 numbers (not normalised).
    pub fn quat_raw(&self, prefix: &str, i: usize) -> [f64; 4] {
        let r = &self.rows[i];
        ["w", "x", "y", "z"].map(|a| r[self.col(&format!("{prefix}.quat_{a}"))])
    }

    /// `sensor.<q>_{x,y,z}` of row `i`.
    pub fn vec3(&self, sensor: &str, q: &str, i: usize) -> Vector3<f64> {
        let r = &self.rows[i];
        let v = ["x", "y", "z"].map(|a| r[self.col(&format!("{sensor}.{q}_{a}"))]);
        Vector3::new(v[0], v[1], v[2])
    }
}

/// Writes `src` without its `*.mag_*` columns (comments kept) to `dst`: the same recording for
/// the 6D (magnetometer-free) filters.
/// `imu-cli replay INPUT --chain CHAIN --out OUT EXTRA…`: the estimates and stderr.
pub fn replay_with_chain(
    input: &Path,
    chain: &Path,
    out: &Path,
    extra: &[&str],
) -> (Table, String) {
    let mut args = vec![
        "replay".as_ref(),
        input.as_os_str(),
        "--chain".as_ref(),
        chain.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    let (_, err) = ok_output(&args);
    (Table::read(out), err)
}

/// Simulates `scenario` (seed 1) into `dir/NAME.csv`, for `seconds` or its whole run; returns
/// the recording, its chain and the chain with every `axis =` line removed.
pub fn simulate_without_axes(
    dir: &Path,
    scenario: &str,
    seconds: Option<f64>,
) -> (PathBuf, PathBuf, PathBuf) {
    let csv = dir.join(format!("{scenario}.csv"));
    let chain = dir.join(format!("{scenario}.toml"));
    let mut args: Vec<std::ffi::OsString> = ["simulate", "--scenario", scenario, "--seed", "1"]
        .iter()
        .map(|a| a.into())
        .collect();
    if let Some(s) = seconds {
        args.extend(["--seconds".into(), s.to_string().into()]);
    }
    args.extend([
        "--out".into(),
        csv.clone().into(),
        "--chain-out".into(),
        chain.clone().into(),
    ]);
    ok_output(&args);
    let text = std::fs::read_to_string(&chain).unwrap();
    assert!(text.contains("axis ="), "the scenario chain declares axes");
    let stripped: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("axis"))
        .map(|l| format!("{l}\n"))
        .collect();
    let no_axis = dir.join(format!("{scenario}.noaxis.toml"));
    std::fs::write(&no_axis, stripped).unwrap();
    (csv, chain, no_axis)
}

pub fn strip_mag(src: &Path, dst: &Path) {
    let mut keep: Vec<bool> = Vec::new();
    map_csv(src, dst, |header, fields| {
        if keep.is_empty() {
            keep = header.iter().map(|h| !h.contains(".mag_")).collect();
        }
        fields
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(f, _)| f.clone())
            .collect()
    });
}

/// Writes `src` (comments kept) to `dst` with every row's fields, the header included, passed
/// through `row(header, fields)`.
pub fn map_csv(src: &Path, dst: &Path, mut row: impl FnMut(&[String], &[String]) -> Vec<String>) {
    let f = File::open(src).unwrap();
    let r: Box<dyn Read> = if src.extension().is_some_and(|e| e == "gz") {
        Box::new(flate2::read::MultiGzDecoder::new(f))
    } else {
        Box::new(f)
    };
    let mut out = std::io::BufWriter::new(File::create(dst).unwrap());
    let mut header: Option<Vec<String>> = None;
    for line in BufReader::new(r).lines() {
        let line = line.unwrap();
        if line.starts_with('#') && header.is_none() {
            writeln!(out, "{line}").unwrap();
            continue;
        }
        let fields: Vec<String> = line.split(',').map(str::to_string).collect();
        let h = header.get_or_insert_with(|| fields.clone());
        writeln!(out, "{}", row(h, &fields).join(",")).unwrap();
    }
    out.flush().unwrap();
}

/// Runs `imu-cli replay INPUT --out DIR/NAME.csv EXTRA...`, asserts success without a panic,
/// returns the estimates and the printed stdout (the error table, if any).
pub fn replay(input: &Path, dir: &Path, name: &str, extra: &[&str]) -> (Table, String) {
    let out = dir.join(format!("{name}.csv"));
    let stdout = common::replay_to(input, &out, extra);
    (Table::read(&out), stdout)
}

/// Asserts that both tables have the same time stamps row by row (replay writes one estimate
/// row per input row).
pub fn assert_same_rows(input: &Table, est: &Table) {
    assert_eq!(
        input.rows.len(),
        est.rows.len(),
        "{} vs {}: row count",
        input.path.display(),
        est.path.display()
    );
    let (ti, te) = (input.col("t"), est.col("t"));
    for (i, (a, b)) in input.rows.iter().zip(&est.rows).enumerate() {
        assert!(
            (a[ti] - b[te]).abs() < 2e-6,
            "row {i}: t {} vs {}",
            a[ti],
            b[te]
        );
    }
}

/// Root mean square of angles in radians, in degrees.
pub fn rms_deg(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64)
        .sqrt()
        .to_degrees()
}

/// Percentile `p` (0–100) of `v` (nearest rank on a sorted copy).
pub fn percentile(v: &[f64], p: f64) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    let k = ((p / 100.0) * (s.len() - 1) as f64).round() as usize;
    s[k]
}
