//! Compares tracker configurations on the evaluation scenarios (a study for the core's
//! maintainers; `imu-cli eval` uses the tracker's own `thesis()` and `best()`).
//!
//! `cargo run -p imu-sim --example tracker_study [SEED]`

use imu_core::chain::JointMethod;
use imu_core::tracker::{RootSource, StartPose, TrackerConfig};
use imu_sim::eval::{Method, evaluate_configured};
use imu_sim::{Scenario, scenario_names};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seed: u64 = std::env::args().nth(1).map_or(Ok(1), |s| s.parse())?;
    let variants: Vec<(&str, TrackerConfig)> = vec![
        ("thesis()", TrackerConfig::thesis()),
        ("best()", TrackerConfig::best()),
        (
            "best, gyro roots",
            TrackerConfig {
                root_source: RootSource::Gyro,
                ..TrackerConfig::best()
            },
        ),
        (
            "best, gravity start",
            TrackerConfig {
                start: StartPose::Gravity { gate: 0.05 },
                ..TrackerConfig::best()
            },
        ),
        (
            "best, gravity start, mag heading",
            TrackerConfig {
                start: StartPose::Gravity { gate: 0.05 },
                fusion_mag_heading: true,
                ..TrackerConfig::best()
            },
        ),
        (
            "thesis joints, Heun",
            TrackerConfig {
                default_method: JointMethod::Thesis,
                root_source: RootSource::Gyro,
                ..TrackerConfig::best()
            },
        ),
        (
            "orientation joints",
            TrackerConfig {
                default_method: JointMethod::Orientation,
                ..TrackerConfig::best()
            },
        ),
    ];
    for name in scenario_names() {
        let sc = Scenario::by_name(name, seed)?;
        if sc.quantities.is_empty() {
            continue;
        }
        let mut line = format!("{name:<12}");
        for (label, cfg) in &variants {
            match evaluate_configured(&sc, seed, Method::Best, &|_| {}, cfg) {
                Ok(r) => line += &format!(" | {label}: {:.3}/{:.2}", r.rmse_deg, r.max_deg),
                Err(e) => line += &format!(" | {label}: error {e}"),
            }
        }
        println!("{line}");
    }
    Ok(())
}
