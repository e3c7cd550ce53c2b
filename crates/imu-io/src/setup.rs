//! The session configuration a front end starts from: its processing options combined with what
//! a recording says about itself (MCAP metadata, docs/mcap.md) — the recorded chain, the recorded
//! calibration and the simulator scenario whose module hardware made it.
//!
//! `imu-cli` (record, replay, calibrate, info) and the GUI both call [`session_config`], so a
//! file opens with the same chain, calibration and module hardware in each. Options given by the
//! user win over what is recorded.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use imu_sim::eval::Method;

use crate::calibration::CalibrationFile;
use crate::chain_toml::{load_chain, parse_chain};
use crate::session::SessionConfig;

/// What the user chose about the processing (`imu-cli`'s processing options, the GUI's
/// connect form). Every field's default means "not given".
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessingOptions {
    /// Chain description file; wins over a chain recorded in the file.
    pub chain: Option<PathBuf>,
    /// Calibration file; wins over a calibration recorded in the file.
    pub calibration: Option<PathBuf>,
    /// Simulator scenario whose module hardware (and, without `chain`, whose chain) to use; wins
    /// over the scenario the file names.
    pub scenario: Option<String>,
    /// The processing: [`Method::Best`] (default) or the thesis's procedure.
    pub method: Method,
    /// Spherical joints: heading from the magnetometers too
    /// (`TrackerConfig::fusion_mag_heading`).
    pub mag_heading: bool,
}

impl Default for ProcessingOptions {
    fn default() -> Self {
        Self {
            chain: None,
            calibration: None,
            scenario: None,
            method: Method::Best,
            mag_heading: false,
        }
    }
}

/// Builds the session configuration from `p` and a source's `metadata`
/// ([`Source::metadata`](crate::sources::Source::metadata); empty for live sources):
///
/// - module hardware: from `p.scenario`, else from the scenario the file names (`simulation`'s
///   `scenario`, `imu-chain`'s `scenario` or `source.scenario`), as the simulator's pipeline
///   configuration of each module;
/// - chain: `p.chain`, else the recorded `chain`'s `toml`, else (only when `p.scenario` is
///   given) the scenario's chain; none means independent sensors;
/// - calibration: `p.calibration`, else the recorded `calibration`'s `toml`;
/// - `method`, `mag_heading`, `lone_bias_from_filter` and the metadata entries (`scenario`,
///   `method`, `mag_heading`) that a recording of the session carries.
///
/// Errors name the file or the recorded record that is wrong, or list the known scenarios.
pub fn session_config(
    p: &ProcessingOptions,
    metadata: &[(String, BTreeMap<String, String>)],
) -> Result<SessionConfig> {
    let mut cfg = SessionConfig::default();
    let method = p.method;
    if method == Method::Thesis {
        cfg.tracker = imu_core::tracker::TrackerConfig::thesis();
        // The thesis's module pipeline: plain median(3), fixed calibration bias.
        cfg.pipeline = imu_core::pipeline::PipelineConfig::thesis();
    }
    let meta: BTreeMap<&str, &BTreeMap<String, String>> =
        metadata.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let scenario_name = p.scenario.clone().or_else(|| {
        meta.get("simulation")
            .and_then(|m| m.get("scenario").cloned())
            .or_else(|| {
                meta.get("imu-chain")
                    .and_then(|m| m.get("scenario").cloned())
            })
            .or_else(|| {
                meta.get("imu-chain")
                    .and_then(|m| m.get("source.scenario").cloned())
            })
    });
    let mut scenario_chain = None;
    if let Some(name) = &scenario_name {
        let sc = imu_sim::Scenario::by_name(name, 1).map_err(|e| anyhow::anyhow!("{e}"))?;
        for s in &sc.sensors {
            cfg.module_pipelines.insert(
                s.module_id,
                imu_sim::eval::pipeline_config(&s.hardware, method),
            );
        }
        scenario_chain = Some(sc.chain_toml());
        cfg.metadata.insert("scenario".into(), name.clone());
    }
    let method_name = if method == Method::Thesis {
        "thesis"
    } else {
        "best"
    };
    cfg.metadata.insert("method".into(), method_name.into());
    if p.mag_heading {
        cfg.tracker.fusion_mag_heading = true;
        cfg.metadata.insert("mag_heading".into(), "true".into());
    }
    cfg.chain = match &p.chain {
        Some(path) => Some(load_chain(path)?),
        None => match meta.get("chain").and_then(|m| m.get("toml")) {
            Some(text) if !text.trim().is_empty() => Some(parse_chain(
                Path::new("<chain recorded in the MCAP file>"),
                text,
            )?),
            _ => match &scenario_chain {
                Some(text) if p.scenario.is_some() => {
                    Some(parse_chain(Path::new("<scenario chain>"), text)?)
                }
                _ => None,
            },
        },
    };
    // Independent 3-axis sensors under the best method: each sensor's orientation filter tracks
    // its own gyro bias (see `SessionConfig::lone_bias_from_filter`).
    cfg.lone_bias_from_filter = method == Method::Best;
    cfg.calibration = match &p.calibration {
        Some(path) => Some(
            CalibrationFile::load(path)
                .with_context(|| format!("loading {}", path.display()))?
                .0,
        ),
        None => match meta.get("calibration").and_then(|m| m.get("toml")) {
            Some(text) => Some(CalibrationFile::parse(
                Path::new("<calibration recorded in the MCAP file>"),
                text,
            )?),
            None => None,
        },
    };
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(name: &str, entries: &[(&str, &str)]) -> (String, BTreeMap<String, String>) {
        (
            name.to_string(),
            entries
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        )
    }

    #[test]
    fn recorded_scenario_gives_hardware_and_recorded_chain_wins_over_none() {
        let sc = imu_sim::Scenario::by_name("human-arm", 1).unwrap();
        let chain = sc.chain_toml();
        let meta = [
            record(
                "imu-chain",
                &[("tool", "imu-gui"), ("source.scenario", "human-arm")],
            ),
            record("chain", &[("toml", &chain)]),
        ];
        let cfg = session_config(&ProcessingOptions::default(), &meta).unwrap();
        assert_eq!(cfg.module_pipelines.len(), sc.sensors.len());
        assert_eq!(
            cfg.chain.as_ref().map(|c| c.spec.joint_count()),
            Some(sc.chain_spec().unwrap().joint_count())
        );
        assert_eq!(
            cfg.metadata.get("scenario").map(String::as_str),
            Some("human-arm")
        );
        assert!(cfg.lone_bias_from_filter);
    }

    #[test]
    fn nothing_recorded_means_independent_sensors() {
        let cfg = session_config(&ProcessingOptions::default(), &[]).unwrap();
        assert!(cfg.chain.is_none() && cfg.calibration.is_none());
        assert!(cfg.module_pipelines.is_empty());
    }

    #[test]
    fn unknown_recorded_scenario_lists_the_known_ones() {
        let meta = [record("simulation", &[("scenario", "no-such")])];
        let e = session_config(&ProcessingOptions::default(), &meta)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no-such") && e.contains("human-arm"), "{e}");
    }
}
