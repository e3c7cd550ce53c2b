//! Set-up shared by the commands: chain, calibration and session configuration.

use std::path::{Path, PathBuf};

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
    if c.spec.joint_count() == 0 {
        return format!("none ({} independent sensor(s))", c.spec.segment_count());
    }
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
    refuse_overwriting(&[("the input recording", input)], out)
}

/// Refuses an output `out` that is one of the files the command reads (`inputs`: what each is,
/// for the message, and its path; the same path or a link to it): writing it would destroy it.
pub fn refuse_overwriting(inputs: &[(&str, &Path)], out: &Path) -> Result<()> {
    for (what, input) in inputs {
        if imu_io::sources::same_file(input, out) {
            anyhow::bail!(
                "{}: --out is {what} itself; writing it would destroy it (choose another output path)",
                out.display()
            );
        }
    }
    Ok(())
}

/// An output file that a failed or interrupted run never destroys: a path that does not exist
/// yet is written in place (what was written before a failure stays readable there); an existing
/// file is kept until the run succeeds, the new content going to a sibling
/// `<stem>.partial.<ext>` that [`commit`](Self::commit) renames over it.
#[derive(Debug, Clone)]
pub struct OutputFile {
    target: PathBuf,
    write_to: PathBuf,
}

impl OutputFile {
    /// The output `target` (not `-`).
    pub fn new(target: &Path) -> Self {
        let write_to = if target.exists() {
            partial_path(target)
        } else {
            target.to_path_buf()
        };
        Self {
            target: target.to_path_buf(),
            write_to,
        }
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.write_to
    }

    /// The run succeeded: the written file takes the output's name.
    pub fn commit(&self) -> Result<()> {
        if self.write_to != self.target {
            std::fs::rename(&self.write_to, &self.target).map_err(|e| {
                anyhow::anyhow!(
                    "{}: cannot replace with {}: {e}",
                    self.target.display(),
                    self.write_to.display()
                )
            })?;
        }
        Ok(())
    }

    /// What a failed run left, for its error message.
    pub fn after_failure(&self) -> String {
        if self.write_to == self.target {
            format!(
                "the output so far stays readable in {}",
                self.target.display()
            )
        } else if self.write_to.exists() {
            format!(
                "{} is left as it was; the output so far is in {}",
                self.target.display(),
                self.write_to.display()
            )
        } else {
            format!("{} is left as it was", self.target.display())
        }
    }
}

/// `dir/name.partial.ext` for `dir/name.ext` (`.csv.gz` counts as one extension), so that the
/// partial file keeps a name its readers recognise.
fn partial_path(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let lower = name.to_ascii_lowercase();
    let split = if lower.ends_with(".csv.gz") {
        name.len() - ".csv.gz".len()
    } else {
        name.rfind('.').filter(|&i| i > 0).unwrap_or(name.len())
    };
    let (stem, ext) = name.split_at(split);
    target.with_file_name(format!("{stem}.partial{ext}"))
}

/// Whether stderr is a terminal (progress bars, live stats).
pub fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}

pub use imu_io::mag_self_calibration::refusal_hint as mag_refusal_hint;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_files_keep_their_extension() {
        let p = |s: &str| partial_path(Path::new(s)).display().to_string();
        assert_eq!(p("out/est.csv"), "out/est.partial.csv");
        assert_eq!(p("est.CSV.GZ"), "est.partial.CSV.GZ");
        assert_eq!(p("run.mcap"), "run.partial.mcap");
        assert_eq!(p("cal"), "cal.partial");
        assert_eq!(p(".hidden"), ".hidden.partial");
    }
}
