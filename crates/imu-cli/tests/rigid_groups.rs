//! Two 2-axis modules on one link (the thesis's experiments 6–7) through the user-facing path:
//! the simulator writes the pair as `rigid_with` in the chain file, and `replay` fuses the two
//! gyros into one 3-D body rate. Without the relation each module lacks its third rate axis.

mod common;

use common::*;

/// Inclination RMSE (degrees) of `sensor` from replay's error table on stdout.
fn inclination(table: &str, sensor: &str) -> f64 {
    table
        .lines()
        .find(|l| l.starts_with(&format!("{sensor} inclination")))
        .and_then(|l| l.split_whitespace().last())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {sensor} inclination row in:\n{table}"))
}

/// Measured when written (fanuc-exp6, seed 1, 19.4 s): with the pair fused, inclination RMSE
/// 4.0° / 6.1° (s2 / s3; the rest is the modules' uncalibrated axis misalignment); as two
/// independent 2-axis sensors 31.8° / 39.1°.
#[test]
fn rigid_with_fuses_two_2axis_modules_into_one_body() {
    let d = tmp("rigid");
    let csv = d.join("exp6.csv");
    let chain = simulate("fanuc-exp6", 19.0, &csv);
    let text = std::fs::read_to_string(&chain).unwrap();
    assert!(text.contains("rigid_with = \"wrist\""), "{text}");
    let fused = replay_to(
        &csv,
        &d.join("fused.csv"),
        &["--chain", chain.to_str().unwrap()],
    );
    let apart_chain = d.join("apart.toml");
    let apart: String = text
        .lines()
        .filter(|l| !l.starts_with("rigid_with"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&apart_chain, apart).unwrap();
    let apart = replay_to(
        &csv,
        &d.join("apart.csv"),
        &["--chain", apart_chain.to_str().unwrap()],
    );
    for s in ["s2", "s3"] {
        let (f, a) = (inclination(&fused, s), inclination(&apart, s));
        eprintln!("{s}: inclination {f:.2}° fused, {a:.2}° apart");
        assert!(f < 10.0 && a > 2.0 * f, "{s}: fused {f:.2}°, apart {a:.2}°");
    }
    let _ = std::fs::remove_dir_all(&d);
}
