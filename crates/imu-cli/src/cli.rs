//! Command-line interface (clap derive). The doc comments are the help text.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::commands::eval::EvalArgs;
use crate::commands::simulate::SimulateArgs;

/// Record, replay, inspect and calibrate IMU chain recordings (serial, CAN, MCAP, imu-csv).
#[derive(Parser, Debug)]
#[command(name = "imu-cli", version, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Record from a serial port, a CAN interface or the simulator into an MCAP file.
    Record(RecordArgs),
    /// Run the processing over a recording (MCAP, .bin, candump .log, imu-csv) and write estimates.
    Replay(ReplayArgs),
    /// Show what a recording holds: channels, modules, durations, rates, gaps, decode errors.
    Info(InfoArgs),
    /// Compute a calibration file: bias and noise from a rest segment, axes from a single-axis
    /// move, magnetometer hard and soft iron from turning the sensors every way.
    Calibrate(CalibrateArgs),
    /// List the serial ports of this machine.
    Ports,
    /// Simulate a scenario and write what the sensor network would deliver.
    Simulate(SimulateArgs),
    /// Evaluate the processing on simulated scenarios against ground truth.
    Eval(EvalArgs),
}

/// Options shared by commands that run the processing.
#[derive(Args, Debug, Clone, Default)]
pub struct ProcessingArgs {
    /// Chain description (TOML, FORMATS §3). Without it every sensor is tracked on its own.
    #[arg(long, value_name = "C.toml")]
    pub chain: Option<PathBuf>,
    /// Calibration file written by `imu-cli calibrate`.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Take the module hardware (and, without --chain, the chain) from a simulator scenario, for
    /// raw captures written by `imu-cli simulate`.
    #[arg(long, value_name = "NAME")]
    pub scenario: Option<String>,
    /// Processing: `best` (default: orientation filters, best joint methods) or `thesis` (the
    /// thesis's procedure: fixed calibration bias, differential method, gyro integration).
    #[arg(long, default_value = "best", value_parser = ["best", "thesis"])]
    pub method: String,
    /// Spherical joints (best method): take the rotation about the vertical, and the start's
    /// relative yaw, from the two sensors' magnetometers too. Only for calibrated magnetometers
    /// in an undisturbed field (`TrackerConfig::fusion_mag_heading`).
    #[arg(long)]
    pub mag_heading: bool,
}

/// `imu-cli record`.
#[derive(Args, Debug, Clone)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["serial", "can", "sim"])))]
pub struct RecordArgs {
    /// Serial port of the master (e.g. /dev/ttyUSB0).
    #[arg(long, value_name = "PATH")]
    pub serial: Option<String>,
    /// Baud rate of the serial port (the master's default, docs/protocol.md §1.1; 460 800 is
    /// recommended there for more than 8 modules at 100 Hz).
    #[arg(long, default_value_t = imu_proto::serial::DEFAULT_BAUD, requires = "serial")]
    pub baud: u32,
    /// SocketCAN interface (e.g. can0, vcan0; Linux only).
    #[arg(long, value_name = "IFACE")]
    pub can: Option<String>,
    /// Simulator scenario (see `imu-cli simulate --list`), paced in real time.
    #[arg(long, value_name = "SCENARIO")]
    pub sim: Option<String>,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 1, requires = "sim")]
    pub seed: u64,
    /// Run the simulation as fast as possible instead of in real time.
    #[arg(long, requires = "sim")]
    pub fast: bool,
    /// Output MCAP file. An existing file is kept (an error) unless `--overwrite` is given.
    #[arg(long, short, value_name = "OUT.mcap")]
    pub out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// Stop after this many seconds (default: until Ctrl-C or the end of the source).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// No live statistics.
    #[arg(long, short)]
    pub quiet: bool,
    /// Magnetometers the calibration file does not calibrate: `auto` (= `online`) fits their
    /// hard iron (and soft iron, when the motion allows) to the readings so far, retried every
    /// 5 s from 10 s of readings on, and corrects them, and the estimates written, from the
    /// moment a fit is accepted (the raw data are recorded as received either way); `off`
    /// uses the readings as they are.
    #[arg(long, value_enum, default_value_t = MagSelfCalibration::Auto)]
    pub mag_calibration: MagSelfCalibration,
    /// Processing options.
    #[command(flatten)]
    pub processing: ProcessingArgs,
}

/// `imu-cli replay`.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// Recording: .mcap, .bin (raw serial capture), .log (candump), .csv or .csv.gz (imu-csv).
    pub input: PathBuf,
    /// Write estimates: .csv (FORMATS §2) or .mcap (recording with the pipeline outputs).
    #[arg(long, short, value_name = "OUT.csv|OUT.mcap")]
    pub out: Option<PathBuf>,
    /// No progress bar and no summary.
    #[arg(long, short)]
    pub quiet: bool,
    /// Magnetometers the calibration file does not calibrate: `auto` fits their hard iron (and
    /// soft iron, when the motion allows) over the whole recording first, as `calibrate --mag`
    /// does, and uses the fit when it is accepted; `online` fits them from the readings so far,
    /// as `record` does live, and corrects from the moment a fit is accepted; `off` uses the
    /// readings as they are.
    #[arg(long, value_enum, default_value_t = MagSelfCalibration::Auto)]
    pub mag_calibration: MagSelfCalibration,
    /// Processing options.
    #[command(flatten)]
    pub processing: ProcessingArgs,
}

/// `replay --mag-calibration`, `record --mag-calibration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MagSelfCalibration {
    /// Calibrate from the recording's own motion where the fit is accepted (replay: over the
    /// whole file first; record: as `online`).
    Auto,
    /// Calibrate from the readings so far, retried every 5 s from 10 s on until a fit is
    /// accepted, and correct from then on.
    Online,
    /// No calibration beyond the calibration file's.
    Off,
}

/// `imu-cli info`.
#[derive(Args, Debug, Clone)]
pub struct InfoArgs {
    /// Recording: .mcap, .bin, .log, .csv or .csv.gz.
    pub file: PathBuf,
}

/// `imu-cli calibrate`.
#[derive(Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// Recording that starts at rest (and, for axes, contains a single-axis move).
    pub input: PathBuf,
    /// Rest segment, seconds from the start of the recording: START:END, or `none` (no gyro
    /// bias or noise is measured; e.g. with --mag on a recording that never rests).
    #[arg(long, default_value = "0:2", value_name = "START:END|none")]
    pub rest: String,
    /// Single-axis move segment (one joint or one sensor turning about one axis): START:END.
    #[arg(long = "move", value_name = "START:END")]
    pub move_segment: Option<String>,
    /// Magnetometer segment: each sensor with a magnetometer turned through as many
    /// orientations as possible (e.g. figure eights), away from iron: START:END. Fits the
    /// hard-iron offset and, when the motion is rich enough, the soft-iron matrix.
    #[arg(long = "mag", value_name = "START:END")]
    pub mag_segment: Option<String>,
    /// Magnetometer model fitted on the --mag segment.
    #[arg(long, value_enum, default_value_t = MagFitArg::Auto, requires = "mag_segment")]
    pub mag_model: MagFitArg,
    /// Output calibration file (TOML; `-` for stdout).
    #[arg(long, short, value_name = "CAL.toml")]
    pub out: PathBuf,
    /// Processing options (the chain gives the joints whose axes are calibrated).
    #[command(flatten)]
    pub processing: ProcessingArgs,
}

/// `calibrate --mag-model`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MagFitArg {
    /// Hard and soft iron when the motion covers enough orientations, else hard iron only.
    Auto,
    /// Hard-iron offset only (sphere fit).
    Hard,
    /// Hard-iron offset and soft-iron matrix (ellipsoid fit); refused without rich motion.
    Soft,
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    #[test]
    fn cli_is_consistent() {
        super::Cli::command().debug_assert();
    }
}
