//! Command-line arguments.

use std::path::PathBuf;

use clap::Parser;

use crate::backend::{ConnectRequest, SourceSpec, Speed};

/// Live dashboard for an IMU chain: plots, chain pose, link health, MCAP recording and
/// calibration. Without a source option it starts disconnected; choose a source in the window.
#[derive(Debug, Clone, Parser, PartialEq)]
#[command(name = "imu-gui", version, about)]
pub struct Args {
    /// Read the master's serial link at this device path (e.g. /dev/ttyUSB0).
    #[arg(long, value_name = "PATH", group = "source")]
    pub serial: Option<String>,
    /// Serial baud rate in bit/s (the master's default, docs/protocol.md §1.1).
    #[arg(long, default_value_t = imu_proto::serial::DEFAULT_BAUD)]
    pub baud: u32,
    /// Read a SocketCAN interface (Linux), e.g. can0.
    #[arg(long, value_name = "IFACE", group = "source")]
    pub can: Option<String>,
    /// Run a simulator scenario (see `imu-cli simulate --list`).
    #[arg(long, value_name = "SCENARIO", group = "source", value_parser = parse_scenario)]
    pub sim: Option<String>,
    /// Seed for the simulator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Play back a recording (MCAP, raw serial capture .bin, candump .log, imu-csv .csv/.csv.gz).
    #[arg(long, value_name = "FILE", group = "source")]
    pub replay: Option<PathBuf>,
    /// Playback speed of a simulator or recording: a real-time factor from 0.01 to 1000 (1 = real
    /// time) or `max`.
    #[arg(long, default_value = "1", value_parser = parse_speed)]
    pub speed: Speed,
    /// Chain description (TOML); without it modules are shown as independent sensors.
    #[arg(long, value_name = "FILE")]
    pub chain: Option<PathBuf>,
    /// Calibration file written by `imu-cli calibrate`.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Spherical joints: the rotation about the vertical from the two sensors' magnetometers
    /// too (as `imu-cli replay --mag-heading`; calibrated magnetometers, undisturbed field).
    #[arg(long)]
    pub mag_heading: bool,
    /// Start recording MCAP to this file as soon as the source is open.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Show this module's detail plots at start (default: the overview of all modules).
    #[arg(long, value_name = "ID", value_parser = clap::value_parser!(u8).range(0..=31))]
    pub module: Option<u8>,
    /// Save a PNG screenshot of the window after this many seconds, then quit (for docs and
    /// smoke tests).
    #[arg(long, value_name = "FILE.png")]
    pub screenshot: Option<PathBuf>,
    /// Seconds to wait before the screenshot (or before quitting with --quit), from 0 to
    /// 86400 (a day).
    #[arg(long, value_name = "SECONDS", default_value_t = 4.0, value_parser = parse_after_s)]
    pub after_s: f64,
    /// Quit after `--after-s` seconds (smoke tests).
    #[arg(long)]
    pub quit: bool,
    /// Window width and height in points, each from 100 to 16384.
    #[arg(long, num_args = 2, value_names = ["W", "H"], default_values_t = [1600.0, 900.0],
          value_parser = parse_size)]
    pub size: Vec<f32>,
}

/// Real-time factors `--speed` accepts (faster: `max`).
pub const SPEED_RANGE: std::ops::RangeInclusive<f64> = 0.01..=1000.0;
/// Longest `--after-s`, s (a day).
pub const MAX_AFTER_S: f64 = 86_400.0;
/// Window sizes `--size` accepts, points.
pub const SIZE_RANGE: std::ops::RangeInclusive<f32> = 100.0..=16_384.0;

fn parse_speed(s: &str) -> Result<Speed, String> {
    if s.eq_ignore_ascii_case("max") {
        return Ok(Speed::Max);
    }
    match s.parse::<f64>() {
        Ok(f) if SPEED_RANGE.contains(&f) => Ok(Speed::Factor(f)),
        _ => Err(format!(
            "`{s}` is not a speed: give a real-time factor from {} to {} such as 1 or 10, or `max`",
            SPEED_RANGE.start(),
            SPEED_RANGE.end()
        )),
    }
}

fn parse_scenario(s: &str) -> Result<String, String> {
    if imu_sim::scenario_names().any(|n| n == s) {
        Ok(s.to_string())
    } else {
        Err(format!(
            "unknown scenario `{s}` (known: {})",
            imu_sim::scenario_names().collect::<Vec<_>>().join(", ")
        ))
    }
}

fn parse_after_s(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        // `contains` is false for NaN.
        Ok(v) if (0.0..=MAX_AFTER_S).contains(&v) => Ok(v),
        _ => Err(format!(
            "`{s}` is not a wait: give a number of seconds from 0 to {MAX_AFTER_S}"
        )),
    }
}

fn parse_size(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if SIZE_RANGE.contains(&v) => Ok(v),
        _ => Err(format!(
            "`{s}` is not a window size: give points from {} to {}",
            SIZE_RANGE.start(),
            SIZE_RANGE.end()
        )),
    }
}

impl Args {
    /// The source the options name, if any.
    pub fn request(&self) -> Option<ConnectRequest> {
        let source = if let Some(path) = &self.serial {
            SourceSpec::Serial {
                path: path.clone(),
                baud: self.baud,
            }
        } else if let Some(iface) = &self.can {
            SourceSpec::Can {
                iface: iface.clone(),
            }
        } else if let Some(scenario) = &self.sim {
            SourceSpec::Sim {
                scenario: scenario.clone(),
                seed: self.seed,
            }
        } else if let Some(path) = &self.replay {
            SourceSpec::Replay { path: path.clone() }
        } else {
            return None;
        };
        Some(ConnectRequest {
            source,
            chain: self.chain.clone(),
            calibration: self.calibration.clone(),
            mag_heading: self.mag_heading,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn clap_definition_is_consistent() {
        Args::command().debug_assert();
    }

    #[test]
    fn sources_are_exclusive_and_speed_parses() {
        assert!(Args::try_parse_from(["imu-gui", "--sim", "human-arm", "--can", "can0"]).is_err());
        let a = Args::try_parse_from([
            "imu-gui",
            "--sim",
            "human-arm",
            "--seed",
            "7",
            "--speed",
            "max",
        ])
        .unwrap();
        assert_eq!(a.speed, Speed::Max);
        assert_eq!(
            a.request().unwrap().source,
            SourceSpec::Sim {
                scenario: "human-arm".into(),
                seed: 7
            }
        );
        let e = Args::try_parse_from(["imu-gui", "--sim", "no-such"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown scenario `no-such`") && e.contains("fanuc-exp2"),
            "{e}"
        );
        let e = Args::try_parse_from(["imu-gui", "--speed", "0"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a speed"), "{e}");
        for bad in ["1e9", "inf", "NaN", "-1", "0.001"] {
            assert!(
                Args::try_parse_from(["imu-gui".to_string(), format!("--speed={bad}")]).is_err(),
                "--speed {bad}"
            );
        }
        assert!(
            Args::try_parse_from(["imu-gui"])
                .unwrap()
                .request()
                .is_none()
        );
    }

    #[test]
    fn waits_and_sizes_are_checked() {
        for bad in ["1e20", "inf", "NaN", "-1", "86401"] {
            let e = Args::try_parse_from(["imu-gui".to_string(), format!("--after-s={bad}")])
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("not a wait") && e.contains("--after-s"),
                "{bad}: {e}"
            );
        }
        let a = Args::try_parse_from(["imu-gui", "--after-s", "0"]).unwrap();
        assert_eq!(a.after_s, 0.0);
        for bad in [["0", "0"], ["1600", "NaN"], ["50", "900"], ["1e6", "900"]] {
            let e = Args::try_parse_from(["imu-gui", "--size", bad[0], bad[1]])
                .unwrap_err()
                .to_string();
            assert!(e.contains("not a window size"), "{bad:?}: {e}");
        }
        let a = Args::try_parse_from(["imu-gui", "--size", "800", "600"]).unwrap();
        assert_eq!(a.size, [800.0, 600.0]);
    }
}
