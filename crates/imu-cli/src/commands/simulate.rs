//! `imu-cli simulate`: run a built-in scenario and write what the sensor network would deliver.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use imu_io::candump::{CanFrame, CandumpWriter};
use imu_io::mcap_io::{JointMsg, McapOptions, McapSink};
use imu_sim::wire::{MasterFramer, can_frames};
use imu_sim::{Day, Scenario, SimOptions, SimSample, Simulation};

/// Simulate a scenario (a moving chain carrying IMU modules) and write the recording.
///
/// The output format follows the file extension: `.bin` raw serial capture (master frames),
/// `.log` candump log of the CAN bus, `.mcap` (raw serial bytes + decoded samples + ground truth),
/// `.csv` / `.csv.gz` imu-csv with `gt.*` ground-truth columns.
#[derive(clap::Args, Debug, Clone)]
pub struct SimulateArgs {
    /// Scenario to run (see `--list`; `chain32` is the load test: 32 modules at 1 kHz).
    #[arg(long, required_unless_present = "list")]
    pub scenario: Option<String>,
    /// List the scenarios and exit.
    #[arg(long)]
    pub list: bool,
    /// Seed of the sensor errors, noise, timing and random motion (same seed, same file).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Duration in seconds (default: the scenario's own length).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Output file: .bin, .log, .mcap, .csv or .csv.gz.
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Also write the scenario's chain description (TOML, FORMATS §3) to this file.
    #[arg(long)]
    pub chain_out: Option<PathBuf>,
    /// Simulate the calibration day (gyro bias without the day-to-day offset).
    #[arg(long)]
    pub calibration_day: bool,
    /// Period of the master's forwarding timer for .bin and .mcap, in milliseconds.
    #[arg(long, default_value_t = 10.0)]
    pub frame_period_ms: f64,
}

/// Output formats, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Bin,
    Candump,
    Mcap,
    Csv,
}

fn format_of(path: &Path) -> Result<Format> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    Ok(if name.ends_with(".bin") {
        Format::Bin
    } else if name.ends_with(".log") {
        Format::Candump
    } else if name.ends_with(".mcap") {
        Format::Mcap
    } else if name.ends_with(".csv") || name.ends_with(".csv.gz") {
        Format::Csv
    } else {
        bail!(
            "{}: unknown output format (use .bin, .log, .mcap, .csv or .csv.gz)",
            path.display()
        )
    })
}

/// Runs the command.
pub fn run(args: &SimulateArgs) -> Result<()> {
    if args.list {
        let mut out = std::io::stdout().lock();
        for (name, description) in imu_sim::scenario::SCENARIOS {
            if writeln!(out, "{name:<14} {description}").is_err() {
                return Ok(()); // closed pipe
            }
        }
        return Ok(());
    }
    let (Some(name), Some(out)) = (&args.scenario, &args.out) else {
        bail!("--scenario and --out are required (or --list)");
    };
    let format = format_of(out)?;
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds {s}: must be a positive number of seconds");
    }
    if !(args.frame_period_ms.is_finite() && args.frame_period_ms > 0.0) {
        bail!(
            "--frame-period-ms {}: must be positive",
            args.frame_period_ms
        );
    }
    let scenario = Scenario::by_name(name, args.seed)?;
    let options = SimOptions {
        seed: args.seed,
        duration_s: args.seconds,
        day: if args.calibration_day {
            Day::Calibration
        } else {
            Day::Experiment
        },
    };
    let sim = Simulation::new(&scenario, options)?;
    if let Some(path) = &args.chain_out
        && (path == out || imu_io::sources::same_file(path, out))
    {
        bail!(
            "{}: --chain-out and --out name the same file",
            path.display()
        );
    }
    if let Some(path) = &args.chain_out {
        std::fs::write(path, scenario.chain_toml())
            .with_context(|| format!("{}: cannot write the chain file", path.display()))?;
    }
    let period_us = (args.frame_period_ms * 1000.0).round() as u64;
    // A failed run never destroys what was at `out` (`OutputFile`).
    let out_file = crate::common::OutputFile::new(out);
    let path = out_file.path();
    let written = match format {
        Format::Bin => write_bin(path, sim, period_us),
        Format::Candump => write_candump(path, sim),
        Format::Mcap => write_mcap(path, sim, &scenario, &options, period_us),
        Format::Csv => write_csv(path, sim, &scenario, &options),
    };
    let n = written.map_err(|e| anyhow::anyhow!("{e:#}; {}", out_file.after_failure()))?;
    out_file.commit()?;
    eprintln!(
        "simulate: {name} (seed {}) → {}: {n} module-samples from {} modules",
        args.seed,
        out.display(),
        scenario.sensors.len()
    );
    Ok(())
}

fn create(path: &Path) -> Result<BufWriter<File>> {
    let f = File::create(path)
        .with_context(|| format!("{}: cannot create the output file", path.display()))?;
    Ok(BufWriter::new(f))
}

fn write_bin(path: &Path, sim: Simulation, period_us: u64) -> Result<usize> {
    let mut w = create(path)?;
    let mut framer = MasterFramer::new(period_us);
    let mut n = 0;
    let ctx = || format!("{}: write failed", path.display());
    for s in sim {
        for f in framer
            .push(&s.record, s.t_master_us)
            .context("encoding a master frame")?
        {
            w.write_all(&f.bytes).with_context(ctx)?;
        }
        n += 1;
    }
    if let Some(f) = framer.finish().context("encoding a master frame")? {
        w.write_all(&f.bytes).with_context(ctx)?;
    }
    w.flush().with_context(ctx)?;
    Ok(n)
}

fn write_candump(path: &Path, sim: Simulation) -> Result<usize> {
    let mut w = CandumpWriter::new(create(path)?, "can0");
    let mut n = 0;
    let ctx = || format!("{}: write failed", path.display());
    for s in sim {
        for f in can_frames(&s.record, s.t_master_us) {
            w.write_frame(&CanFrame::new(
                f.t_us,
                u32::from(f.id),
                false,
                &f.data[..usize::from(f.len)],
            ))
            .with_context(ctx)?;
        }
        n += 1;
    }
    w.finish().with_context(ctx)?.flush().with_context(ctx)?;
    Ok(n)
}

/// Metadata every output carries.
fn metadata(scenario: &Scenario, options: &SimOptions) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert(
        "source".into(),
        format!("imu-sim {} scenario {}", imu_sim::VERSION, scenario.name),
    );
    m.insert("scenario".into(), scenario.name.clone());
    m.insert("description".into(), scenario.description.clone());
    m.insert("seed".into(), options.seed.to_string());
    m.insert("rate_hz".into(), format!("{}", scenario.timing.odr_hz));
    m.insert(
        "day".into(),
        match options.day {
            Day::Calibration => "calibration".into(),
            Day::Experiment => "experiment".into(),
        },
    );
    m.insert("rest_s".into(), format!("{}", scenario.rest_s));
    m
}

fn write_mcap(
    path: &Path,
    sim: Simulation,
    scenario: &Scenario,
    options: &SimOptions,
    period_us: u64,
) -> Result<usize> {
    let mut sink = McapSink::create(path, McapOptions::default())?;
    sink.write_metadata("simulation", metadata(scenario, options))?;
    let mut chain = BTreeMap::new();
    chain.insert("toml".to_string(), scenario.chain_toml());
    sink.write_metadata("chain", chain)?;
    let mut settings = BTreeMap::new();
    settings.insert("port".to_string(), format!("simulated:{}", scenario.name));
    settings.insert("frame_period_us".to_string(), period_us.to_string());
    sink.declare_serial(settings)?;
    let mut framer = MasterFramer::new(period_us);
    // Per joint of the serial chain (joint i joins link i to link i + 1) that the tracker's
    // chain scores (a hinge of that name, or a component `<joint>_x/_y/_z` of a spherical
    // joint, as replay maps `gt.*` columns): the sensor on the nearest link beyond it.
    let scored = |name: &str| {
        scenario.joints.iter().any(|tj| {
            tj.name == name
                || (tj.hinge_axis.is_none()
                    && name
                        .rsplit_once('_')
                        .is_some_and(|(b, a)| b == tj.name && matches!(a, "x" | "y" | "z")))
        })
    };
    let joint_owner: Vec<Option<usize>> = (0..scenario.chain.joints.len())
        .map(|i| {
            if !scored(&scenario.chain.joints[i].name) {
                return None;
            }
            (0..scenario.sensors.len())
                .filter(|&k| scenario.sensors[k].placement.link > i)
                .min_by_key(|&k| scenario.sensors[k].placement.link)
        })
        .collect();
    let mut n = 0;
    for s in sim {
        for f in framer
            .push(&s.record, s.t_master_us)
            .context("encoding a master frame")?
        {
            sink.write_serial_bytes(f.t_us * 1000, &f.bytes)?;
        }
        let name = &scenario.sensors[s.sensor].name;
        sink.write_sample(name, false, s.t_master_us * 1000, &s.si)?;
        write_truth(&mut sink, name, &s)?;
        // Each scored joint's truth at the samples of the first sensor beyond it, the one whose
        // samples move its angle (every joint at every sample would multiply the file: a
        // 32-module chain has 31 joints).
        if joint_owner.contains(&Some(s.sensor)) {
            let joints: Vec<JointMsg> = scenario
                .chain
                .joints
                .iter()
                .zip(&s.truth.joint_angles_rad)
                .zip(&joint_owner)
                .filter(|(_, owner)| **owner == Some(s.sensor))
                .map(|((j, a), _)| JointMsg {
                    name: j.name.clone(),
                    kind: "hinge",
                    angle_rad: Some(*a as f32),
                    roll_rad: None,
                    pitch_rad: None,
                    yaw_rad: None,
                    flags: 0,
                })
                .collect();
            sink.write_ground_truth_joints(
                s.t_master_us * 1000,
                s.t_master_us,
                &joints,
                s.truth.moving,
            )?;
        }
        n += 1;
    }
    if let Some(f) = framer.finish().context("encoding a master frame")? {
        sink.write_serial_bytes(f.t_us * 1000, &f.bytes)?;
    }
    sink.finish()?;
    Ok(n)
}

/// Ground truth of one sample: the true sensor → world orientation on topic
/// `/orientation/ground_truth/<sensor>`.
fn write_truth(sink: &mut McapSink, sensor: &str, s: &SimSample) -> Result<()> {
    let q = s.truth.q_world_sensor.map(|v| v as f32);
    sink.write_ground_truth_orientation(
        sensor,
        s.t_master_us * 1000,
        s.t_master_us,
        q,
        s.truth.moving,
    )?;
    Ok(())
}

/// The imu-csv columns of a scenario (FORMATS §1) and, per sensor, the index of its first column.
fn csv_columns(scenario: &Scenario) -> (Vec<String>, Vec<usize>) {
    let mut cols = Vec::new();
    let mut first = Vec::new();
    for s in &scenario.sensors {
        first.push(cols.len());
        for a in ["x", "y", "z"] {
            cols.push(format!("{}.acc_{a}", s.name));
        }
        for a in &["x", "y", "z"][..s.hardware.gyro_axes()] {
            cols.push(format!("{}.gyr_{a}", s.name));
        }
        if s.hardware.mag_lsb_ut.is_some() {
            for a in ["x", "y", "z"] {
                cols.push(format!("{}.mag_{a}", s.name));
            }
        }
        for c in ["w", "x", "y", "z"] {
            cols.push(format!("gt.{}.quat_{c}", s.name));
        }
    }
    for j in &scenario.chain.joints {
        cols.push(format!("gt.{}.angle", j.name));
    }
    cols.push("gt.movement".into());
    (cols, first)
}

fn write_csv(
    path: &Path,
    sim: Simulation,
    scenario: &Scenario,
    options: &SimOptions,
) -> Result<usize> {
    let (cols, first) = csv_columns(scenario);
    let meta: Vec<(String, String)> = metadata(scenario, options).into_iter().collect();
    let mut w = CsvOut::create(path, &cols, &meta)?;
    let t0_us = u64::from(scenario.timing.master_start_us);
    let n_joints = scenario.chain.joints.len();
    let mut values = vec![f64::NAN; cols.len()];
    // Rows are one module-sample each; two modules whose samples arrive in the same microsecond
    // share a row (`t` must be strictly increasing).
    let mut pending_us: Option<u64> = None;
    let mut n = 0;
    for s in sim {
        if pending_us.is_some_and(|t| t != s.t_master_us) {
            let t_s = pending_us.unwrap_or(0).saturating_sub(t0_us) as f64 * 1e-6;
            w.write_row(t_s, &values)?;
            values.fill(f64::NAN);
        }
        pending_us = Some(s.t_master_us);
        let sensor = &scenario.sensors[s.sensor];
        let mut c = first[s.sensor];
        for v in s.si.acc_m_s2 {
            values[c] = f64::from(v);
            c += 1;
        }
        for v in &s.si.gyr_rad_s[..sensor.hardware.gyro_axes()] {
            values[c] = f64::from(*v);
            c += 1;
        }
        if sensor.hardware.mag_lsb_ut.is_some() {
            for v in s.si.mag {
                values[c] = f64::from(v);
                c += 1;
            }
        }
        for v in s.truth.q_world_sensor {
            values[c] = v;
            c += 1;
        }
        let jc = cols.len() - 1 - n_joints;
        for (k, q) in s.truth.joint_angles_rad.iter().enumerate() {
            values[jc + k] = *q;
        }
        values[cols.len() - 1] = if s.truth.moving { 1.0 } else { 0.0 };
        n += 1;
    }
    if let Some(t) = pending_us {
        w.write_row(t.saturating_sub(t0_us) as f64 * 1e-6, &values)?;
    }
    w.finish()?;
    Ok(n)
}

/// imu-csv writer (FORMATS §1): metadata lines, header, one row per call; NaN → empty field;
/// gzip-compressed when the path ends in `.gz`.
struct CsvOut {
    path: PathBuf,
    w: CsvSink,
    line: String,
}

/// Where the CSV text goes.
enum CsvSink {
    Plain(BufWriter<File>),
    Gzip(flate2::write::GzEncoder<BufWriter<File>>),
}

impl CsvSink {
    fn write_all(&mut self, b: &[u8]) -> std::io::Result<()> {
        match self {
            Self::Plain(w) => w.write_all(b),
            Self::Gzip(w) => w.write_all(b),
        }
    }
}

impl CsvOut {
    fn create(path: &Path, cols: &[String], meta: &[(String, String)]) -> Result<Self> {
        let file = create(path)?;
        let gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
        let mut w = if gz {
            CsvSink::Gzip(flate2::write::GzEncoder::new(
                file,
                flate2::Compression::default(),
            ))
        } else {
            CsvSink::Plain(file)
        };
        let mut head = String::new();
        for (k, v) in meta {
            head += &format!("# {k}: {v}\n");
        }
        head += "t";
        for c in cols {
            head.push(',');
            head += c;
        }
        head.push('\n');
        w.write_all(head.as_bytes())
            .with_context(|| format!("{}: write failed", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            w,
            line: String::new(),
        })
    }

    fn write_row(&mut self, t_s: f64, values: &[f64]) -> Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = write!(self.line, "{t_s:.6}");
        for v in values {
            self.line.push(',');
            if v.is_finite() {
                // Shortest representation that round-trips at f32 precision (the sensor values
                // are f32; 7 digits is ~1e-7 for the quaternions).
                let _ = write!(self.line, "{}", *v as f32);
            }
        }
        self.line.push('\n');
        self.w
            .write_all(self.line.as_bytes())
            .with_context(|| format!("{}: write failed", self.path.display()))
    }

    fn finish(self) -> Result<()> {
        let ctx = || format!("{}: write failed", self.path.display());
        let mut file = match self.w {
            CsvSink::Plain(w) => w,
            CsvSink::Gzip(gz) => gz.finish().with_context(ctx)?,
        };
        file.flush().with_context(ctx)
    }
}
