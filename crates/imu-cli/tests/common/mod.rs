//! Helpers for the end-to-end tests: the real binary, temporary folders, outside tools.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_imu-cli")
}

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh temporary folder for one test.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imu-cli-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary with `args` (`&str`, `&OsStr`, paths…).
pub fn run<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("run imu-cli")
}

/// Runs the binary and asserts success without a panic; returns stdout and stderr.
pub fn ok_output<S: AsRef<OsStr> + Debug>(args: &[S]) -> (String, String) {
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "imu-cli {args:?} failed: {err}");
    assert!(!err.contains("panicked"), "{err}");
    (String::from_utf8_lossy(&o.stdout).into_owned(), err)
}

/// Runs the binary and asserts success without a panic; returns stdout.
pub fn ok<S: AsRef<OsStr> + Debug>(args: &[S]) -> String {
    ok_output(args).0
}

/// Runs the binary, asserts failure without a panic and with exactly one `imu-cli: error:`
/// line; returns stderr.
pub fn fails<S: AsRef<OsStr> + Debug>(args: &[S]) -> String {
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        !o.status.success(),
        "imu-cli {args:?} should fail; stderr: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        err.lines()
            .filter(|l| l.starts_with("imu-cli: error:"))
            .count(),
        1,
        "{err}"
    );
    err
}

/// `imu-cli replay INPUT --out OUT EXTRA...`, asserted to succeed; returns stdout.
pub fn replay_to(input: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "replay",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&args)
}

/// The lines of a text file (a CSV: header first).
pub fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(str::to_string)
        .collect()
}

/// Whether CI demands the outside tools (`IMU_REQUIRE_EXTERNAL=1`).
pub fn require_external() -> bool {
    std::env::var("IMU_REQUIRE_EXTERNAL").is_ok_and(|v| v == "1")
}

/// Skips (prints why) or, under `IMU_REQUIRE_EXTERNAL=1`, fails.
pub fn skip(reason: &str) {
    if require_external() {
        panic!("IMU_REQUIRE_EXTERNAL=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
}

/// The Python interpreter: `IMU_PYTHON`, else `<root>/.venv/bin/python`, else `python3`.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("IMU_PYTHON") {
        return p.into();
    }
    let venv = root().join(".venv/bin/python");
    if venv.exists() {
        return venv;
    }
    "python3".into()
}

/// The Python interpreter if it can import every module in `modules`.
pub fn python_with(modules: &[&str]) -> Option<PathBuf> {
    let py = python();
    let code = modules
        .iter()
        .map(|m| format!("import {m}"))
        .collect::<Vec<_>>()
        .join("; ");
    match Command::new(&py).args(["-c", &code]).output() {
        Ok(o) if o.status.success() => Some(py),
        _ => {
            skip(&format!(
                "python {} cannot import {} (pip install -r scripts/requirements-test.txt)",
                py.display(),
                modules.join(", ")
            ));
            None
        }
    }
}

/// A node_modules folder with @foxglove/schemas: `IMU_NODE_MODULES`, else
/// `<root>/.venv/npm/node_modules`.
pub fn foxglove_node_modules() -> Option<PathBuf> {
    let dir = std::env::var("IMU_NODE_MODULES")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root().join(".venv/npm/node_modules"));
    let has_node = Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if has_node && dir.join("@foxglove/schemas/package.json").exists() {
        Some(dir)
    } else {
        skip(&format!(
            "node or @foxglove/schemas missing (npm install --prefix {} @foxglove/schemas)",
            dir.parent().unwrap_or(&dir).display()
        ));
        None
    }
}

/// `../shared/data`, if present.
pub fn shared_data() -> Option<PathBuf> {
    let d = root().join("../shared/data");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("skipping: ../shared/data not found");
        None
    }
}

/// Runs scripts/validate_mcap.py on `file` and returns its JSON report.
pub fn validate_mcap(file: &Path, truncated: bool) -> Option<serde_json::Value> {
    let py = python_with(&["mcap", "jsonschema"])?;
    let mut cmd = Command::new(py);
    cmd.arg(root().join("scripts/validate_mcap.py")).arg(file);
    if truncated {
        cmd.arg("--truncated");
    } else if let Some(nm) = foxglove_node_modules() {
        cmd.arg("--foxglove-node-modules").arg(nm);
    }
    let o = cmd.output().expect("run validate_mcap.py");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "validate_mcap.py failed: {out} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Some(serde_json::from_str(out.trim()).expect("JSON report"))
}

/// Simulates `scenario` for `seconds` into `out` (extension chooses the format) and writes its
/// chain next to it; returns the chain path.
pub fn simulate(scenario: &str, seconds: f64, out: &Path) -> PathBuf {
    let chain = out.with_extension("chain.toml");
    ok(&[
        "simulate",
        "--scenario",
        scenario,
        "--seconds",
        &seconds.to_string(),
        "--out",
        out.to_str().unwrap(),
        "--chain-out",
        chain.to_str().unwrap(),
    ]);
    chain
}

/// Asserts two CSV texts (as lines) are equal, showing the first difference only.
pub fn assert_same(a: &[String], b: &[String], what: &str) {
    if let Some(i) = (0..a.len().min(b.len())).find(|&i| a[i] != b[i]) {
        panic!("{what}: line {} differs:\n  {}\n  {}", i + 1, a[i], b[i]);
    }
    assert_eq!(a.len(), b.len(), "{what}: different number of lines");
}
