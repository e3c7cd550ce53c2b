//! Set-up shared by the commands: chain, calibration and session configuration.

use std::path::Path;

use anyhow::Result;
use imu_io::chain_toml::LoadedChain;
use imu_io::session::SessionConfig;
use imu_io::setup::ProcessingOptions;
use imu_io::sources::Source;

use crate::cli::ProcessingArgs;

/// Builds the session configuration from the options and what the source says about itself
/// (MCAP metadata: the recorded chain, calibration and simulator scenario), by the set-up every
/// front end shares (`imu_io::setup::session_config`); recordings name `imu-cli` as their tool.
pub fn session_config(p: &ProcessingArgs, source: &dyn Source) -> Result<SessionConfig> {
    let options = ProcessingOptions {
        chain: p.chain.clone(),
        calibration: p.calibration.clone(),
        scenario: p.scenario.clone(),
        method: if p.method == "thesis" {
            imu_sim::eval::Method::Thesis
        } else {
            imu_sim::eval::Method::Best
        },
        mag_heading: p.mag_heading,
    };
    let mut cfg = imu_io::setup::session_config(&options, source.metadata())?;
    cfg.tool = "imu-cli".to_string();
    Ok(cfg)
}

/// The chain, for messages.
pub fn describe_chain(c: &LoadedChain) -> String {
    format!(
        "{} segment(s), {} joint(s)",
        c.spec.segment_count(),
        c.spec.joint_count()
    )
}

/// Refuses an output path whose directory does not exist, before any work is done (a replay's
/// first passes can take as long as the replay itself). `-` (stdout) passes.
pub fn check_output_dir(out: &Path) -> Result<()> {
    if out.as_os_str() == "-" {
        return Ok(());
    }
    match out.parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => anyhow::bail!(
            "{}: cannot create: the directory {} does not exist",
            out.display(),
            dir.display()
        ),
        _ => Ok(()),
    }
}

/// Refuses an output `out` that is the input file `input` itself (the same path, a link to it):
/// writing it would destroy the recording being read.
pub fn refuse_overwriting_input(input: &Path, out: &Path) -> Result<()> {
    let same = imu_io::sources::same_file(input, out);
    if same {
        anyhow::bail!(
            "{}: --out is the input recording itself; writing it would destroy the recording (choose another output path)",
            out.display()
        );
    }
    Ok(())
}

/// Whether stderr is a terminal (progress bars, live stats).
pub fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}

pub use imu_io::mag_self_calibration::refusal_hint as mag_refusal_hint;
