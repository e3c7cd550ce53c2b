//! Opening sources: the bridge from a [`ConnectRequest`] to imu-io's sources and [`Session`].
//!
//! Every processing step — decoding (imu-proto), the module pipeline (imu-core), the tracker
//! and forward kinematics (imu-core), MCAP writing (imu-io) — runs inside imu-io's
//! [`Session`]; this module only pulls events from an imu-io [`Source`], feeds them to the
//! session and turns its [`imu_io::session::Tick`]s into display samples, decimated to
//! [`DISPLAY_RATE_HZ`]. Calibrations call H2's static calibrator (through the session's
//! pipelines) and H3's single-axis correction, plus imu-io's principal-axis fit.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::time::{Duration, Instant};

use imu_core::SampleFlags;
use imu_core::calib::magnetic::{MagCriteria, MagModel, fit_trimmed};
use imu_core::calib::single_axis::PeakIntegrator;
use imu_core::chain::Kind;
use imu_core::pipeline::TimeUnwrapper;
use imu_core::rest::CalibrationCriteria;
use imu_core::tracker::JointAngles;
use imu_io::calibration::{CalibrationFile, SensorCalibration, principal_axis};
use imu_io::chain_toml::{LoadedChain, parse_chain};
use imu_io::hinge_first_pass::{HingeNote, NoteLevel, estimate_hinge_axes_first};
use imu_io::mag_self_calibration::calibrate_magnetometers;
use imu_io::mcap_io::{McapOptions, McapSink};
use imu_io::session::{AxisEstimation, HingeAxisEstimate, Session, Tick};
use imu_io::setup::ProcessingOptions;
use imu_io::sim_source::SimSource;
use imu_io::sources::{Source, SourceEvent};

use crate::backend::{
    Batch, CalibrationKind, ConnectRequest, Feed, FeedError, FeedInfo, JointFrame, JointInfo,
    JointKind, LinkHealth, ModuleFrame, ModuleHealth, OpenProgress, Opening, PollStatus, PoseFrame,
    RecordingSummary, SegmentLine, SourceSpec,
};

/// Rate at which display samples are taken from the stream, per module, Hz.
pub const DISPLAY_RATE_HZ: f64 = 200.0;
/// Most rate vectors kept for an axis calibration (about 3 min at 1 kHz).
const MAX_AXIS_RATES: usize = 200_000;

/// Opens the source a request names, with its chain and calibration. A recording's first pass
/// (its magnetometers' calibration) reports to `progress` and stops when it returns `false`.
pub fn open(req: &ConnectRequest, progress: OpenProgress<'_>) -> Result<Box<dyn Feed>, FeedError> {
    Ok(Box::new(ImuIoFeed::open(req, progress)?))
}

/// Names of the simulator's scenarios.
pub fn scenarios() -> Vec<String> {
    imu_sim::scenario_names().map(str::to_string).collect()
}

/// Serial ports found on this machine (path and a short description).
pub fn serial_ports() -> Result<Vec<String>, String> {
    imu_io::sources::list_serial_ports()
        .map(|ports| ports.into_iter().map(|(name, _kind)| name).collect())
        .map_err(|e| format!("Cannot list serial ports: {e}"))
}

/// Length of a recording in seconds: from its earliest to its latest timestamp, found by
/// reading the file without processing it — the master time of each record in a raw serial
/// capture (frames decoded by imu-proto, the 32-bit clock unwrapped), the log time of each raw
/// serial message in MCAP, the time of each CAN frame of a candump log, the `t` column of
/// imu-csv (also gzip) and the sample time of MCAP files without raw channels. A file that is
/// corrupt part-way gives the length of its readable part; one without any timestamp is an
/// error naming the file.
pub fn recording_duration_s(path: &Path) -> Result<f64, FeedError> {
    scan_length(path, &AtomicBool::new(false))
}

/// [`recording_duration_s`], giving up as soon as `stop` is set.
fn scan_length(path: &Path, stop: &AtomicBool) -> Result<f64, FeedError> {
    let what = |e: &dyn std::fmt::Display| {
        FeedError::recoverable(format!(
            "Cannot find the length of {}: {e}. Seeking by slider is unavailable.",
            path.display()
        ))
    };
    let mut source = imu_io::sources::open_file(path).map_err(|e| what(&e))?;
    let mut decoder: imu_proto::FrameDecoder = imu_proto::FrameDecoder::new();
    let mut clock = TimeUnwrapper::new();
    let mut span: Option<(f64, f64)> = None;
    let mut see = |t_s: f64| {
        if t_s.is_finite() {
            span = Some(span.map_or((t_s, t_s), |(a, b)| (a.min(t_s), b.max(t_s))));
        }
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(what(&"the recording was closed before its end was read"));
        }
        match source.next_event(Duration::ZERO) {
            Ok(Some(event)) => match event {
                SourceEvent::SerialBytes { t_ns: Some(t), .. } => see(t as f64 * 1e-9),
                SourceEvent::SerialBytes { t_ns: None, bytes } => decoder.feed_all(
                    &bytes,
                    |frame| {
                        for r in &frame.records {
                            see(clock.unwrap(r.t_us) as f64 * 1e-6);
                        }
                    },
                    |_| {},
                ),
                SourceEvent::Can(f) => see(f.t_us as f64 * 1e-6),
                SourceEvent::CsvRow(row) => see(row.t_s),
                SourceEvent::Sample { sample, .. } => see(sample.t_us as f64 * 1e-6),
                SourceEvent::GroundTruth(_) | SourceEvent::Idle => {}
            },
            Ok(None) => break,
            // The readable part still has a length; playback reports the corruption itself.
            Err(_) if span.is_some() => break,
            Err(e) => return Err(what(&e)),
        }
    }
    match span {
        Some((first, last)) => Ok(last - first),
        None => Err(what(&"it holds no timestamp")),
    }
}

/// A recording's length being found in a background thread.
struct LengthScan {
    answer: Receiver<Result<f64, FeedError>>,
    /// Set when the feed closes first: the thread stops reading.
    stop: Arc<AtomicBool>,
}

impl LengthScan {
    fn start(path: &Path) -> Option<Self> {
        let (tx, answer) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let (path, thread_stop) = (path.to_path_buf(), Arc::clone(&stop));
        std::thread::Builder::new()
            .name("imu-gui-scan".into())
            .spawn(move || {
                // Nobody needs the answer once the feed is gone.
                let _ = tx.send(scan_length(&path, &thread_stop));
            })
            .ok()
            .map(|_| Self { answer, stop })
    }
}

impl Drop for LengthScan {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn fatal(context: &str, e: impl std::fmt::Display) -> FeedError {
    FeedError::fatal(format!("{context}: {e}."))
}

/// A source with its session: what opening a request produces.
struct Opened {
    source: Box<dyn Source>,
    session: Session,
    info: FeedInfo,
    /// Magnetometers a recording's own motion calibrated (`open_parts`'s `mag_pass`): each
    /// sensor's whole calibration entry with the fit, and a line for the panel.
    mag_calibrated: Vec<(String, SensorCalibration, String)>,
    /// The hinge axes a recording's own motion gave (`open_parts`'s first pass, or the ones it
    /// was handed for a re-open); `None` when no pass ran (live sources estimate online).
    hinge_pass: Option<HingePass>,
    /// What the hinge pass decided, per hinge.
    hinge_notes: Vec<HingeNote>,
}

/// A pass's progress callback that reports to the opening's `progress` as `what`, and stops
/// the pass when that says stop.
fn pass_progress<'a>(
    progress: &'a mut dyn FnMut(Opening) -> bool,
    what: &'a str,
) -> impl FnMut(imu_io::session::PassProgress) -> ControlFlow<()> + 'a {
    move |p| {
        let go_on = progress(Opening {
            what: what.to_string(),
            fraction: p.fraction().map(|f| f as f32),
            stream_s: p.stream_s,
        });
        if go_on {
            ControlFlow::Continue(())
        } else {
            ControlFlow::Break(())
        }
    }
}

/// `text` with its first letter upper case (a note as a sentence of its own).
fn capitalised(text: &str) -> String {
    let mut c = text.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// What a hinge pass over a recording left in the session configuration, kept so that a
/// re-open (backward seek) sets the same up without reading the file again.
#[derive(Debug, Clone)]
struct HingePass {
    /// [`imu_io::session::SessionConfig::hinge_axes`] after the pass.
    axes: std::collections::BTreeMap<String, HingeAxisEstimate>,
    /// [`imu_io::session::SessionConfig::axis_estimation`] after the pass.
    axis_estimation: AxisEstimation,
}

/// Opens the request's source and a session for it, configured as `imu-cli` does
/// (`imu_io::setup::session_config`): the request's chain and calibration, else those recorded
/// in the file, and the module hardware of the simulator scenario a recording names. `live`
/// holds sensor calibrations made in the app so far, which override both calibrations (a
/// session re-opened by a backward seek keeps them). With `passes`, a recording first gets the
/// passes `imu-cli replay` makes over it, reporting their progress there (when that says stop,
/// the opening fails with a message saying so): the hinge axes its chain leaves open are fitted
/// to its whole motion (`imu_io::hinge_first_pass`), and its magnetometers that no calibration
/// corrects are calibrated from it (`imu_io::mag_self_calibration`).
/// `hinge_pass` is an earlier hinge pass over the same recording (a re-open), used instead of a
/// new one.
fn open_parts(
    req: &ConnectRequest,
    live: &CalibrationFile,
    hinge_pass: Option<&HingePass>,
    mut passes: Option<OpenProgress<'_>>,
) -> Result<Opened, FeedError> {
    let mut mag_calibrated = Vec::new();
    let mut hinge_notes = Vec::new();
    let label = req.source.label();
    let mut duration_s = None;
    // The simulator's own hardware and chain (a recording's come from its metadata below).
    let mut sim_setup = None;
    let (source, paced, seekable): (Box<dyn Source>, bool, bool) = match &req.source {
        SourceSpec::Sim { scenario, seed } => {
            let sim = SimSource::new(scenario, *seed, None, false)
                .map_err(|e| fatal(&format!("Cannot start the simulator `{scenario}`"), e))?;
            duration_s = Some(sim.scenario().duration_s);
            sim_setup = Some((scenario.clone(), sim.module_pipelines(), sim.chain_toml()));
            (Box::new(sim), true, true)
        }
        SourceSpec::Replay { path } => {
            let src = imu_io::sources::open_file(path)
                .map_err(|e| fatal("Cannot open the recording", e))?;
            (src, true, true)
        }
        SourceSpec::Serial { path, baud } => {
            let src = imu_io::sources::SerialSource::open(imu_io::sources::SerialSettings {
                path: path.clone(),
                baud: *baud,
            })
            .map_err(|e| fatal("Cannot open the serial port", e))?;
            (Box::new(src), false, false)
        }
        SourceSpec::Can { iface } => {
            #[cfg(target_os = "linux")]
            let src: Box<dyn Source> = Box::new(
                imu_io::sources::CanSource::open(iface)
                    .map_err(|e| fatal("Cannot open the CAN interface", e))?,
            );
            #[cfg(not(target_os = "linux"))]
            let src: Box<dyn Source> = {
                return Err(FeedError::fatal(format!(
                    "CAN interface {iface}: SocketCAN exists only on Linux."
                )));
            };
            (src, false, false)
        }
    };
    // The set-up `imu-cli` uses too: the request's chain and calibration, else the ones a
    // recording carries, and the module hardware of the simulator scenario it names.
    let options = ProcessingOptions {
        chain: req.chain.clone(),
        calibration: req.calibration.clone(),
        mag_heading: req.mag_heading,
        // As `imu-cli replay` under its default (best) method.
        ..ProcessingOptions::default()
    };
    let mut cfg = imu_io::setup::session_config(&options, source.metadata()).map_err(|e| {
        fatal(
            &format!("Cannot set up the processing of {label}"),
            format!("{e:#}"),
        )
    })?;
    cfg.collect_ticks = true;
    cfg.tool = "imu-gui".to_string();
    if let Some((scenario, pipelines, chain_toml)) = sim_setup {
        cfg.module_pipelines = pipelines;
        if cfg.chain.is_none() {
            cfg.chain = Some(
                parse_chain(Path::new(&format!("<scenario {scenario}>")), &chain_toml)
                    .map_err(|e| fatal("The simulator's chain is invalid", e))?,
            );
        }
    }
    if !live.sensor.is_empty() {
        let mut cal = cfg.calibration.take().unwrap_or_default();
        cal.sensor
            .extend(live.sensor.iter().map(|(k, v)| (k.clone(), *v)));
        cfg.calibration = Some(cal);
    }
    // A recording's hinge axes from its whole motion, before the real pass (as `imu-cli
    // replay` does); a live source's are estimated online, as `imu-cli record` does.
    let mut found_hinge_pass = hinge_pass.cloned();
    if let Some(pass) = hinge_pass {
        cfg.hinge_axes = pass.axes.clone();
        cfg.axis_estimation = pass.axis_estimation;
    } else if let (SourceSpec::Replay { path }, Some(progress)) = (&req.source, passes.as_mut()) {
        let what = format!("estimating the hinge axes of {label}");
        hinge_notes =
            estimate_hinge_axes_first(path, &mut cfg, &mut pass_progress(progress, &what))
                .map_err(|e| fatal("Cannot read the recording", e))?
                .ok_or_else(|| FeedError::fatal(format!("Opening {label} was stopped.")))?;
        found_hinge_pass = Some(HingePass {
            axes: cfg.hinge_axes.clone(),
            axis_estimation: cfg.axis_estimation,
        });
    }
    // A live source's magnetometers calibrate from the motion so far (as `imu-cli record`
    // does); a recording's from the whole file, by the pass below.
    if let SourceSpec::Replay { path } = &req.source {
        if let Some(progress) = passes {
            let what = format!("calibrating the magnetometers of {label}");
            let results =
                calibrate_magnetometers(path, &mut cfg, &mut pass_progress(progress, &what))
                    .map_err(|e| fatal("Cannot read the recording", e))?
                    .ok_or_else(|| FeedError::fatal(format!("Opening {label} was stopped.")))?;
            for r in results.iter().filter(|r| r.fit.is_ok()) {
                if let Some(entry) = cfg
                    .calibration
                    .as_ref()
                    .and_then(|c| c.sensor.get(&r.sensor))
                {
                    mag_calibrated.push((r.sensor.clone(), *entry, r.describe()));
                }
            }
        }
    } else {
        cfg.mag_online = Some(imu_io::session::MagOnline::default());
    }
    let joints = cfg
        .chain
        .as_ref()
        .map(|c: &LoadedChain| {
            c.spec
                .joints()
                .iter()
                .map(|j| JointInfo {
                    name: j.name.to_string(),
                    kind: match j.kind {
                        Kind::Hinge { .. } => JointKind::Hinge,
                        Kind::Spherical => JointKind::Spherical,
                    },
                })
                .collect()
        })
        .unwrap_or_default();
    let session = Session::new(cfg, source.info(), source.csv_layout())
        .map_err(|e| fatal(&format!("The chain does not fit {label}"), e))?;
    let info = FeedInfo {
        label,
        modules: Vec::new(),
        module_names: Vec::new(),
        joints,
        duration_s,
        seekable,
        paced,
    };
    Ok(Opened {
        source,
        session,
        info,
        mag_calibrated,
        hinge_pass: found_hinge_pass,
        hinge_notes,
    })
}

/// Events read from the source but not yet processed, each with its stream time, so that a
/// paced playback processes no event before its time: the poll holds the next one until the
/// wall clock reaches it (across a gap in a recording the stream time then waits too, instead of
/// jumping to the far side of the gap at once).
///
/// The stream time of an event is its own timestamp — an imu-csv row's `t`, a sample's time, a
/// CAN frame's or an MCAP message's receive time — less that of the first timed event. A raw
/// serial capture (`.bin`) has no timestamps outside its frames: its byte chunks are cut at the
/// frame ends by a decoder of their own and each piece is timed by the master clock of the
/// frame it ends (unwrapped as the session does); bytes after the last complete frame of a
/// chunk have no time and go at once (they complete no sample).
#[derive(Default)]
struct Pacer {
    /// Read, not yet processed: stream time (s since the first timed event) and event.
    pending: VecDeque<(Option<f64>, SourceEvent)>,
    /// Timestamp of the first timed event, s on the event's own clock.
    t0_s: Option<f64>,
    /// Frames of a raw serial capture.
    decoder: imu_proto::FrameDecoder,
    /// The capture's master clock.
    clock: TimeUnwrapper,
}

impl Pacer {
    /// Queues `event` (a raw capture's chunk as one piece per frame) with its stream time.
    fn push(&mut self, event: SourceEvent) {
        let t_s = match &event {
            SourceEvent::SerialBytes { t_ns: None, .. } => {
                if let SourceEvent::SerialBytes { bytes, .. } = event {
                    self.push_capture(&bytes);
                }
                return;
            }
            SourceEvent::SerialBytes { t_ns: Some(t), .. } => Some(*t as f64 * 1e-9),
            SourceEvent::Can(f) => Some(f.t_us as f64 * 1e-6),
            SourceEvent::CsvRow(row) => Some(row.t_s),
            SourceEvent::Sample { sample, .. } => Some(sample.t_us as f64 * 1e-6),
            // (Ground truth goes with the samples it belongs to: it waits for nothing.)
            SourceEvent::GroundTruth(_) | SourceEvent::Idle => None,
        };
        let t = self.relative(t_s);
        self.pending.push_back((t, event));
    }

    fn relative(&mut self, t_s: Option<f64>) -> Option<f64> {
        let t_s = t_s.filter(|t| t.is_finite())?;
        Some(t_s - *self.t0_s.get_or_insert(t_s))
    }

    fn push_capture(&mut self, bytes: &[u8]) {
        let mut rest = bytes;
        let mut start = 0;
        loop {
            let (end, t_us) = match self.decoder.feed(rest) {
                imu_proto::serial::Feed::NeedMore => break,
                imu_proto::serial::Feed::Error { rest: r, .. } => {
                    rest = r;
                    continue;
                }
                imu_proto::serial::Feed::Frame { frame, rest: r, .. } => {
                    rest = r;
                    let clock = &mut self.clock;
                    let t_us = frame.records.iter().map(|rec| clock.unwrap(rec.t_us)).max();
                    (bytes.len() - r.len(), t_us)
                }
            };
            let t = self.relative(t_us.map(|t| t as f64 * 1e-6));
            self.pending.push_back((
                t,
                SourceEvent::SerialBytes {
                    t_ns: None,
                    bytes: bytes[start..end].to_vec(),
                },
            ));
            start = end;
        }
        if start < bytes.len() {
            self.pending.push_back((
                None,
                SourceEvent::SerialBytes {
                    t_ns: None,
                    bytes: bytes[start..].to_vec(),
                },
            ));
        }
    }
}

/// Calibration in progress.
enum CalibRun {
    Bias {
        start_s: f64,
    },
    Axis {
        start_s: f64,
        module: u8,
        true_angle_deg: f64,
        rates: Vec<[f32; 3]>,
        peaks: PeakIntegrator,
        last_t_us: Option<u64>,
    },
    Mag {
        start_s: f64,
        /// Per sensor index: raw magnetometer readings (before any correction).
        readings: Vec<Vec<[f32; 3]>>,
    },
}

/// An imu-io source and session driven by the GUI worker.
pub struct ImuIoFeed {
    req: ConnectRequest,
    source: Box<dyn Source>,
    session: Session,
    info: FeedInfo,
    /// Recording clock of the first tick, s.
    t0_s: Option<f64>,
    /// Newest tick, s since `t0_s`.
    now_s: f64,
    last_display_s: f64,
    /// Seek in progress: process without display until this time.
    skip_until_s: Option<f64>,
    /// Events read and waiting for their time.
    pacer: Pacer,
    /// Stream ended; the MCAP sink the session handed back, if it was recording.
    ended: bool,
    ended_sink: Option<McapSink>,
    recording: Option<PathBuf>,
    health_wall: Instant,
    /// Per sensor: (stream time, samples) at the last rate update, and the rate.
    rates: Vec<(f64, u64, f64)>,
    calib: Option<CalibRun>,
    calib_save_to: PathBuf,
    /// A recording's length being found in the background.
    duration_scan: Option<LengthScan>,
    /// Sensor calibrations (gyro bias at rest) made in the app, by sensor name.
    live_cal: CalibrationFile,
    /// Gyro corrections from axis calibrations (the thesis's `k·M`, rows), by sensor name, with
    /// the line describing each; handed to the tracker live and again after a re-open.
    gyro_corrections: std::collections::BTreeMap<String, ([[f32; 3]; 3], String)>,
    /// Corrections not yet on the tracker (it exists once the sensor set is known).
    corrections_pending: bool,
    /// Lines describing the live bias calibrations, by sensor name.
    bias_lines: std::collections::BTreeMap<String, String>,
    /// Sensors whose refused samples were already reported (once per source, also across a
    /// re-open for a backward seek).
    refusals_reported: std::collections::BTreeSet<String>,
    /// Live magnetometer calibrations of this session already taken into `live_cal`.
    online_fits_seen: usize,
    /// `bias_lines` changed since the UI was last told.
    active_changed: bool,
    /// The recording's hinge pass, for a re-open.
    hinge_pass: Option<HingePass>,
    /// Warnings not yet handed to the UI (`take_warnings`).
    pending_warnings: Vec<String>,
}

impl std::fmt::Debug for ImuIoFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImuIoFeed")
            .field("info", &self.info)
            .field("now_s", &self.now_s)
            .finish_non_exhaustive()
    }
}

impl ImuIoFeed {
    /// Opens the request's source, chain and calibration.
    pub fn open(req: &ConnectRequest, progress: OpenProgress<'_>) -> Result<Self, FeedError> {
        let Opened {
            source,
            session,
            info,
            mag_calibrated,
            hinge_pass,
            hinge_notes,
        } = open_parts(req, &CalibrationFile::default(), None, Some(progress))?;
        // Each hinge the pass looked at gets a line with the calibrations; the ones whose angle
        // may be wrong or missing are warnings too.
        let pending_warnings = hinge_notes
            .iter()
            .filter(|n| n.level == NoteLevel::Warning)
            .map(|n| capitalised(&n.text))
            .collect();
        let mut bias_lines: std::collections::BTreeMap<String, String> = mag_calibrated
            .iter()
            .map(|(name, _, line)| (format!("{name} magnetometer"), line.clone()))
            .collect();
        for n in &hinge_notes {
            bias_lines.insert(format!("hinge {}", n.joint), n.text.clone());
        }
        let duration_scan = match &req.source {
            SourceSpec::Replay { path } => LengthScan::start(path),
            _ => None,
        };
        Ok(Self {
            req: req.clone(),
            source,
            session,
            info,
            t0_s: None,
            now_s: 0.0,
            last_display_s: f64::NEG_INFINITY,
            skip_until_s: None,
            pacer: Pacer::default(),
            ended: false,
            ended_sink: None,
            recording: None,
            health_wall: Instant::now(),
            rates: Vec::new(),
            calib: None,
            calib_save_to: PathBuf::new(),
            duration_scan,
            refusals_reported: std::collections::BTreeSet::new(),
            online_fits_seen: 0,
            active_changed: false,
            // The recording's magnetometer calibration is kept like one made in the app, so a
            // backward seek re-opens without another pass over the file.
            live_cal: CalibrationFile {
                sensor: mag_calibrated
                    .iter()
                    .map(|(name, entry, _)| (name.clone(), *entry))
                    .collect(),
                ..CalibrationFile::default()
            },
            gyro_corrections: std::collections::BTreeMap::new(),
            corrections_pending: false,
            bias_lines,
            hinge_pass,
            pending_warnings,
        })
    }

    /// Keeps the magnetometer calibrations the session made live (`MagOnline`) like one made
    /// in the app: listed with the calibrations, saved with them, and applied again when a
    /// backward seek re-opens the source.
    fn take_online_mag_fits(&mut self) {
        let fits = self.session.mag_online_fits();
        if fits.len() <= self.online_fits_seen {
            return;
        }
        let new: Vec<_> = fits[self.online_fits_seen..].to_vec();
        self.online_fits_seen = fits.len();
        self.active_changed = true;
        for f in new {
            // Only the magnetometer part: the bias keeps being learnt as it was.
            self.live_cal
                .sensor
                .entry(f.sensor.clone())
                .or_insert_with(|| {
                    SensorCalibration::from_pipeline(&imu_core::pipeline::Calibration::NONE)
                })
                .set_mag_fit(&f.fit);
            self.bias_lines
                .insert(format!("{} magnetometer", f.sensor), f.describe());
        }
    }

    /// Hands the axis calibrations' gyro corrections to the tracker once it exists.
    fn apply_corrections(&mut self) -> Result<(), FeedError> {
        if !self.corrections_pending {
            return Ok(());
        }
        let names = self.session.sensor_names();
        // Until the sensor set is known there is no tracker and the chain cannot be matched.
        let Ok(segment_sensor) = self.session.chain().match_sensors(&names) else {
            return Ok(());
        };
        let Some(tracker) = self.session.tracker_mut() else {
            return Ok(());
        };
        for (name, (rows, _)) in &self.gyro_corrections {
            let segment = names
                .iter()
                .position(|n| n == name)
                .and_then(|sensor| segment_sensor.iter().position(|&s| s == sensor));
            if let Some(segment) = segment {
                tracker
                    .set_gyro_correction(segment, Some(*rows))
                    .map_err(|e| {
                        FeedError::recoverable(format!(
                            "Cannot apply the gyro correction of {name}: {e}."
                        ))
                    })?;
            }
        }
        self.corrections_pending = false;
        Ok(())
    }

    fn module_of(&self, sensor: usize) -> u8 {
        // Raw sources have module addresses; imu-csv sensors are numbered by column order.
        self.session
            .sensor_module(sensor)
            .unwrap_or_else(|| u8::try_from(sensor.min(31)).unwrap_or(31))
    }

    fn take_ticks(&mut self, out: &mut Batch) {
        let ticks: Vec<Tick> = self.session.drain_ticks().collect();
        for tick in ticks {
            let t0 = *self.t0_s.get_or_insert(tick.t_s);
            let t = tick.t_s - t0;
            self.now_s = self.now_s.max(t);
            self.calibration_tick(&tick);
            if let Some(target) = self.skip_until_s {
                if t < target {
                    continue;
                }
                self.skip_until_s = None;
                self.last_display_s = f64::NEG_INFINITY;
            }
            if t - self.last_display_s < 1.0 / DISPLAY_RATE_HZ {
                continue;
            }
            self.last_display_s = t;
            for s in &tick.sensors {
                let module = self.module_of(s.sensor);
                out.modules.push(ModuleFrame {
                    module,
                    t_s: t,
                    raw_acc_m_s2: s.raw.acc_m_s2,
                    raw_gyr_rad_s: s.raw.gyr_rad_s,
                    acc_m_s2: s.clean.acc_m_s2,
                    gyr_rad_s: s.clean.gyr_rad_s,
                    gyr_bias_rad_s: s.gyr_bias_rad_s,
                    at_rest: s.clean.flags.contains(SampleFlags::AT_REST),
                    flags: s.clean.flags.0,
                });
            }
            for j in &tick.joints {
                let angles_rad = match j.angles {
                    JointAngles::Hinge { angle_rad } => [angle_rad, f32::NAN, f32::NAN],
                    JointAngles::Spherical {
                        roll_rad,
                        pitch_rad,
                        yaw_rad,
                    } => [roll_rad, pitch_rad, yaw_rad],
                };
                out.joints.push(JointFrame {
                    joint: j.joint,
                    t_s: t,
                    angles_rad,
                });
            }
            if !tick.poses.is_empty() {
                out.pose = Some(self.pose_frame(t, &tick));
            }
        }
    }

    fn pose_frame(&self, t_s: f64, tick: &Tick) -> PoseFrame {
        let spec = &self.session.chain().spec;
        let segments = tick
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let o = p.translation_m;
                let end = imu_core::fk::end_point(spec, i, p).unwrap_or(o);
                let q = p.rotation;
                SegmentLine {
                    name: spec
                        .segment(i)
                        .map(|s| s.name.to_string())
                        .unwrap_or_default(),
                    origin_m: [o.x, o.y, o.z],
                    end_m: [end.x, end.y, end.z],
                    quat: [q.w, q.i, q.j, q.k],
                }
            })
            .collect();
        PoseFrame { t_s, segments }
    }

    fn health(&mut self) -> LinkHealth {
        let stats = self.session.sensor_stats();
        if self.rates.len() < stats.len() {
            self.rates.resize(stats.len(), (self.now_s, 0, 0.0));
        }
        let mut modules = Vec::with_capacity(stats.len());
        for (i, (name, s)) in stats.iter().enumerate() {
            let (t_prev, n_prev, rate) = self.rates[i];
            let dt = self.now_s - t_prev;
            if dt >= 0.5 {
                let r = (s.samples.saturating_sub(n_prev)) as f64 / dt;
                self.rates[i] = (self.now_s, s.samples, r);
            } else if dt < 0.0 {
                self.rates[i] = (self.now_s, s.samples, rate);
            }
            modules.push(ModuleHealth {
                module: self.module_of(i),
                name: name.clone(),
                frames_per_s: self.rates[i].2,
                frames: s.samples,
                drops: s.drops,
            });
        }
        let link = self.session.link_stats();
        LinkHealth {
            modules,
            crc_errors: link.crc_errors,
            decode_errors: link.decode_errors + link.can_errors,
            bytes: link.bytes + link.can_frames,
        }
    }

    fn calibration_tick(&mut self, tick: &Tick) {
        if let Some(CalibRun::Mag { readings, .. }) = &mut self.calib {
            for st in tick.sensors.iter().filter(|s| s.updated) {
                let m = st.raw.mag;
                if !m.iter().all(|v| v.is_finite()) {
                    continue;
                }
                if readings.len() <= st.sensor {
                    readings.resize_with(st.sensor + 1, Vec::new);
                }
                if readings[st.sensor].len() < MAX_AXIS_RATES {
                    readings[st.sensor].push(m);
                }
            }
            return;
        }
        let Some(CalibRun::Axis {
            module,
            rates,
            peaks,
            last_t_us,
            ..
        }) = &mut self.calib
        else {
            return;
        };
        let module = *module;
        let sensor = (0..tick.sensors.len()).find(|i| {
            let s = tick.sensors[*i].sensor;
            self.session
                .sensor_module(s)
                .unwrap_or_else(|| u8::try_from(s.min(31)).unwrap_or(31))
                == module
        });
        let Some(st) = sensor.map(|i| &tick.sensors[i]) else {
            return;
        };
        if !st.updated {
            return;
        }
        let g = st.clean.gyr_rad_s;
        if let Some(prev) = *last_t_us {
            if st.clean.t_us > prev {
                let dt_s = (st.clean.t_us - prev) as f32 * 1e-6;
                let fin = |v: f32| if v.is_finite() { v } else { 0.0 };
                peaks.update(fin(g[0]), fin(g[1]), dt_s);
            }
        }
        *last_t_us = Some(st.clean.t_us);
        if rates.len() < MAX_AXIS_RATES {
            rates.push(g);
        }
    }

    fn end_stream(&mut self) -> Result<(), FeedError> {
        self.ended = true;
        let sink = self
            .session
            .finish()
            .map_err(|e| fatal("The recording could not be finished", e))?;
        self.ended_sink = sink;
        Ok(())
    }

    fn sensor_name(&self, sensor: usize) -> String {
        self.session
            .sensor_names()
            .get(sensor)
            .cloned()
            .unwrap_or_else(|| format!("sensor {sensor}"))
    }
}

impl Feed for ImuIoFeed {
    fn take_warnings(&mut self) -> Vec<String> {
        let mut out = std::mem::take(&mut self.pending_warnings);
        for (name, st) in self.session.sensor_stats() {
            if st.rejected == 0 || self.refusals_reported.contains(&name) {
                continue;
            }
            let why = st.last_rejection.as_deref().unwrap_or("no reason given");
            let mut text = format!(
                "Module {name}: the pipeline refuses its samples ({} so far): {why}.",
                st.rejected
            );
            if why.contains("model mismatch") {
                text.push_str(
                    " A raw capture is decoded with the thesis module's hardware model; for a capture of other modules (e.g. one written by `imu-cli simulate`), open its .mcap or .csv instead, or use `imu-cli replay --scenario NAME`.",
                );
            }
            out.push(text);
            self.refusals_reported.insert(name);
        }
        out
    }

    fn info(&self) -> FeedInfo {
        self.info.clone()
    }

    fn poll(
        &mut self,
        until_t_s: f64,
        max_records: usize,
        timeout: Duration,
        out: &mut Batch,
    ) -> Result<PollStatus, FeedError> {
        if self.ended {
            return Ok(PollStatus::End);
        }
        let start = Instant::now();
        let mut status = PollStatus::Running;
        let mut n = 0;
        loop {
            let skipping = self.skip_until_s.is_some();
            if !skipping && self.now_s >= until_t_s {
                status = PollStatus::Waiting;
                break;
            }
            let elapsed = start.elapsed();
            if n >= max_records || elapsed >= timeout {
                break;
            }
            if let Some((t, _)) = self.pacer.pending.front() {
                // Paced playback: the next event waits for its time (not while seeking).
                if !skipping && self.info.paced && t.is_some_and(|t| t > until_t_s) {
                    status = PollStatus::Waiting;
                    break;
                }
                let Some((_, event)) = self.pacer.pending.pop_front() else {
                    break;
                };
                n += 1;
                self.session
                    .feed(event)
                    .map_err(|e| fatal(&format!("Processing {} failed", self.info.label), e))?;
                self.apply_corrections()?;
                self.take_online_mag_fits();
                self.take_ticks(out);
                continue;
            }
            match self.source.next_event(timeout - elapsed) {
                Ok(Some(SourceEvent::Idle)) => break,
                Ok(Some(event)) => self.pacer.push(event),
                Ok(None) => {
                    self.end_stream()?;
                    self.take_ticks(out);
                    status = PollStatus::End;
                    break;
                }
                Err(e) => {
                    // The port vanished or the file is corrupt: finish what the session holds.
                    let err = fatal(&format!("Reading {} failed", self.info.label), e);
                    if let Ok(sink) = self.session.finish() {
                        self.ended_sink = sink;
                    }
                    self.ended = true;
                    return Err(err);
                }
            }
        }
        if self.health_wall.elapsed() >= Duration::from_millis(250) || status == PollStatus::End {
            self.health_wall = Instant::now();
            out.health = Some(self.health());
        }
        Ok(status)
    }

    fn now_s(&self) -> f64 {
        self.skip_until_s.unwrap_or(self.now_s)
    }

    fn start_recording(&mut self, path: &Path) -> Result<(), FeedError> {
        if self.recording.is_some() {
            return Err(FeedError::recoverable(
                "A recording is already running; stop it first.",
            ));
        }
        if self.ended {
            return Err(FeedError::recoverable(
                "The stream has ended: there is nothing left to record.",
            ));
        }
        if let SourceSpec::Replay { path: input } = &self.req.source {
            if imu_io::sources::same_file(input, path) {
                return Err(FeedError::recoverable(format!(
                    "Cannot record to {}: it is the recording being played, which would be destroyed. Choose another file.",
                    path.display()
                )));
            }
        }
        if path.exists() {
            return Err(FeedError::recoverable(format!(
                "Cannot record to {}: the file exists, and a recording is not replaced. Choose another name (or delete it first).",
                path.display()
            )));
        }
        let sink = McapSink::create(path, McapOptions::default())
            .map_err(|e| FeedError::recoverable(format!("Cannot start recording: {e}.")))?;
        let previous = self.session.set_mcap_output(sink).map_err(|e| {
            FeedError::recoverable(format!(
                "Cannot start recording to {}: {e}.",
                path.display()
            ))
        })?;
        if let Some(old) = previous {
            let _ = old.finish();
        }
        self.recording = Some(path.to_path_buf());
        Ok(())
    }

    fn stop_recording(&mut self) -> Result<Option<RecordingSummary>, FeedError> {
        let Some(path) = self.recording.take() else {
            return Ok(None);
        };
        let sink = self
            .session
            .take_mcap_output()
            .or_else(|| self.ended_sink.take());
        if let Some(sink) = sink {
            sink.finish().map_err(|e| {
                FeedError::recoverable(format!("Finishing {} failed: {e}.", path.display()))
            })?;
        }
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        Ok(Some(RecordingSummary { path, bytes }))
    }

    fn is_recording(&self) -> bool {
        self.recording.is_some()
    }

    fn seeking(&self) -> bool {
        self.skip_until_s.is_some()
    }

    fn take_duration(&mut self) -> Option<Result<f64, FeedError>> {
        let answer = match self.duration_scan.as_ref()?.answer.try_recv() {
            Ok(answer) => answer,
            Err(TryRecvError::Empty) => return None,
            Err(TryRecvError::Disconnected) => Err(FeedError::recoverable(format!(
                "The length of {} could not be found (the scan stopped). Seeking by slider is unavailable.",
                self.info.label
            ))),
        };
        self.duration_scan = None;
        if let Ok(d) = &answer {
            self.info.duration_s = Some(*d);
        }
        Some(answer)
    }

    fn seek(&mut self, t_s: f64) -> Result<(), FeedError> {
        if !self.info.seekable {
            return Err(FeedError::recoverable(
                "Seeking works only in recordings and the simulator.",
            ));
        }
        if self.recording.is_some() {
            return Err(FeedError::recoverable("Stop the recording before seeking."));
        }
        let t_s = t_s.max(0.0);
        if t_s < self.now_s || self.ended {
            if self.calib.is_some() {
                return Err(FeedError::recoverable(
                    "Finish or cancel the calibration before seeking back.",
                ));
            }
            // Processing is stateful (orientations integrate): start over and run up to t_s.
            let Opened {
                source, session, ..
            } = open_parts(&self.req, &self.live_cal, self.hinge_pass.as_ref(), None)?;
            self.corrections_pending = !self.gyro_corrections.is_empty();
            self.source = source;
            self.session = session;
            self.pacer = Pacer::default();
            self.online_fits_seen = 0;
            self.t0_s = None;
            self.now_s = 0.0;
            self.ended = false;
            self.ended_sink = None;
            self.rates.clear();
        }
        self.skip_until_s = Some(t_s);
        self.last_display_s = f64::NEG_INFINITY;
        Ok(())
    }

    fn calibration_start(
        &mut self,
        kind: &CalibrationKind,
        save_to: &Path,
    ) -> Result<(), FeedError> {
        self.calib_save_to = save_to.to_path_buf();
        let sensors = self.session.sensor_names().len();
        if sensors == 0 {
            return Err(FeedError::recoverable(
                "No sensor has been seen yet; wait for data, then start again.",
            ));
        }
        self.calib = Some(match kind {
            CalibrationKind::BiasAtRest { .. } => {
                for i in 0..sensors {
                    if let Some(p) = self.session.pipeline_mut(i) {
                        p.start_calibration();
                    }
                }
                CalibRun::Bias {
                    start_s: self.now_s,
                }
            }
            CalibrationKind::AxisFromMove {
                module,
                true_angle_deg,
            } => {
                if !(0..sensors).any(|i| self.module_of(i) == *module) {
                    return Err(FeedError::recoverable(format!(
                        "Module {module} is not in this stream."
                    )));
                }
                CalibRun::Axis {
                    start_s: self.now_s,
                    module: *module,
                    true_angle_deg: *true_angle_deg,
                    rates: Vec::new(),
                    peaks: PeakIntegrator::new(),
                    last_t_us: None,
                }
            }
            CalibrationKind::Magnetometer => CalibRun::Mag {
                start_s: self.now_s,
                readings: Vec::new(),
            },
        });
        Ok(())
    }

    fn calibration_collected_s(&self) -> f64 {
        match &self.calib {
            Some(
                CalibRun::Bias { start_s }
                | CalibRun::Axis { start_s, .. }
                | CalibRun::Mag { start_s, .. },
            ) => (self.now_s - start_s).max(0.0),
            None => 0.0,
        }
    }

    fn calibration_finish(&mut self) -> Result<Vec<String>, FeedError> {
        let Some(run) = self.calib.take() else {
            return Err(FeedError::recoverable("No calibration is running."));
        };
        let mut file = CalibrationFile::default();
        let mut lines = Vec::new();
        match run {
            CalibRun::Bias { .. } => {
                let criteria = CalibrationCriteria::default();
                let sensors = self.session.sensor_names().len();
                let mut accepted = 0;
                for i in 0..sensors {
                    let name = self.sensor_name(i);
                    let Some(p) = self.session.pipeline_mut(i) else {
                        continue;
                    };
                    match p.finish_calibration(&criteria) {
                        Some(Ok(c)) => {
                            accepted += 1;
                            let b = c.gyr_bias_rad_s.map(f32::to_degrees);
                            lines.push(rest_summary_line(&name, &c));
                            let mut sc = SensorCalibration::from_pipeline(&p.calibration());
                            sc.rest_samples = Some(c.samples);
                            self.bias_lines.insert(
                                name.clone(),
                                format!(
                                    "{name}: gyro bias [{:+.3}, {:+.3}, {:+.3}] °/s from rest, since {:.1} s",
                                    b[0], b[1], b[2], self.now_s
                                ),
                            );
                            self.live_cal.sensor.insert(name.clone(), sc);
                            file.sensor.insert(name, sc);
                        }
                        Some(Err(e)) => lines.push(format!("{name}: refused — {e}")),
                        None => {}
                    }
                }
                if accepted == 0 {
                    return Err(FeedError::recoverable(format!(
                        "No module was still enough: {}",
                        lines.join("; ")
                    )));
                }
            }
            CalibRun::Axis {
                module,
                true_angle_deg,
                rates,
                peaks,
                ..
            } => {
                let sensor =
                    (0..self.session.sensor_names().len()).find(|i| self.module_of(*i) == module);
                let name = sensor
                    .map(|i| self.sensor_name(i))
                    .unwrap_or_else(|| format!("m{module}"));
                let axis = principal_axis(&rates).ok_or_else(|| {
                    FeedError::recoverable(format!(
                        "Module {module} did not rotate enough ({} samples): turn it by the full angle, then Finish.",
                        rates.len()
                    ))
                })?;
                lines.push(format!(
                    "{name}: rotation axis [{:+.3}, {:+.3}, {:+.3}] (sensor frame)",
                    axis[0], axis[1], axis[2]
                ));
                match peaks.finish((true_angle_deg as f32).to_radians()) {
                    Ok(c) => {
                        lines.push(format!(
                            "{name}: thesis x/y correction β = {:.2}°, s = {:+.0}, k = {:.4} (peaks {:.1}°, {:.1}°)",
                            c.beta_rad.to_degrees(),
                            c.s,
                            c.k,
                            peaks.peak_rad[0].to_degrees(),
                            peaks.peak_rad[1].to_degrees()
                        ));
                        // Applied to the running tracker: its estimates use the corrected
                        // rates from now on (and after a re-open by a backward seek).
                        let line = format!(
                            "{name}: gyro x/y corrected by k·M (β = {:.2}°, k = {:.4}), since {:.1} s",
                            c.beta_rad.to_degrees(),
                            c.k,
                            self.now_s
                        );
                        self.gyro_corrections
                            .insert(name.clone(), (c.matrix3(), line));
                        self.corrections_pending = true;
                        self.apply_corrections()?;
                        lines.push(format!(
                            "{name}: correction applied to the running session (not stored in the file, which keeps the axis)"
                        ));
                    }
                    Err(e) => {
                        lines.push(format!("{name}: thesis x/y correction not possible — {e}"))
                    }
                }
                let mut sc = sensor
                    .and_then(|i| self.session.pipeline(i))
                    .map(|p| SensorCalibration::from_pipeline(&p.calibration()))
                    .unwrap_or_else(|| {
                        SensorCalibration::from_pipeline(&imu_core::pipeline::Calibration::NONE)
                    });
                sc.move_axis = Some(axis);
                file.sensor.insert(name, sc);
            }
            CalibRun::Mag { readings, .. } => {
                let mut accepted = 0;
                for (i, r) in readings.iter().enumerate().filter(|(_, r)| !r.is_empty()) {
                    let name = self.sensor_name(i);
                    let fit = match fit_trimmed(r, MagModel::Auto, &MagCriteria::default()) {
                        Ok(f) => f,
                        Err(e) => {
                            lines.push(format!(
                                "{name}: magnetometer refused — {e}{}",
                                imu_io::mag_self_calibration::refusal_hint(&e)
                            ));
                            continue;
                        }
                    };
                    // The rest of the module's calibration (bias as tracked now) stays; the
                    // heading restarts from the corrected field.
                    self.session.apply_mag_fit(i, &fit);
                    let Some(p) = self.session.pipeline(i) else {
                        continue;
                    };
                    let mut sc = SensorCalibration::from_pipeline(&p.calibration());
                    sc.set_mag_fit(&fit);
                    let what = match fit.model {
                        MagModel::HardAndSoftIron => "hard and soft iron",
                        _ => "hard iron",
                    };
                    let b = fit.hard_iron;
                    lines.push(format!(
                        "{name}: magnetometer {what} from {} of {} readings: offset [{:+.3}, {:+.3}, {:+.3}], magnitude spread {:.1} % → {:.1} %",
                        fit.samples,
                        r.len(),
                        b[0],
                        b[1],
                        b[2],
                        100.0 * fit.residual_rel_before,
                        100.0 * fit.residual_rel
                    ));
                    self.bias_lines.insert(
                        format!("{name} magnetometer"),
                        format!(
                            "{name}: magnetometer {what} (offset [{:+.3}, {:+.3}, {:+.3}]), since {:.1} s",
                            b[0], b[1], b[2], self.now_s
                        ),
                    );
                    self.live_cal.sensor.insert(name.clone(), sc);
                    file.sensor.insert(name, sc);
                    accepted += 1;
                }
                if accepted == 0 {
                    return Err(FeedError::recoverable(if lines.is_empty() {
                        "No module delivered magnetometer readings.".to_string()
                    } else {
                        format!(
                            "No magnetometer could be calibrated: {}. Turn the modules through more orientations, away from iron.",
                            lines.join("; ")
                        )
                    }));
                }
            }
        }
        let path = self.calib_save_to.clone();
        match std::fs::write(&path, file.to_toml()) {
            Ok(()) => lines.push(format!(
                "saved to {} (use it with --calibration)",
                path.display()
            )),
            Err(e) => lines.push(format!("could not save {}: {e}", path.display())),
        }
        Ok(lines)
    }

    fn take_active_calibration_changed(&mut self) -> bool {
        std::mem::take(&mut self.active_changed)
    }

    fn active_calibration(&self) -> Vec<String> {
        let mut lines = Vec::new();
        if let Some(path) = &self.req.calibration {
            lines.push(format!("calibration file {}", path.display()));
        }
        lines.extend(self.bias_lines.values().cloned());
        lines.extend(self.gyro_corrections.values().map(|(_, l)| l.clone()));
        lines
    }

    fn calibration_cancel(&mut self) {
        if let Some(CalibRun::Bias { .. }) = self.calib.take() {
            let sensors = self.session.sensor_names().len();
            // Finishing with impossible criteria would install nothing; dropping the collector
            // is what a cancel means: start_calibration again only restarts, so reset it by
            // finishing and restoring the previous calibration.
            for i in 0..sensors {
                if let Some(p) = self.session.pipeline_mut(i) {
                    let before = p.calibration();
                    let _ = p.finish_calibration(&CalibrationCriteria::default());
                    p.set_calibration(&before);
                }
            }
        }
    }
}

/// The calibration result's line for a sensor's accepted rest calibration: its bias, from how
/// many samples, and the isolated outliers the calibrator left out (if any).
fn rest_summary_line(name: &str, c: &imu_core::rest::StaticCalibration) -> String {
    let b = c.gyr_bias_rad_s.map(f32::to_degrees);
    let outliers = c.outliers();
    let left_out = if outliers > 0 {
        format!(" ({outliers} isolated outlier reading(s) left out)")
    } else {
        String::new()
    };
    format!(
        "{name}: bias [{:+.3}, {:+.3}, {:+.3}] °/s from {} samples{left_out}",
        b[0], b[1], b[2], c.samples
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A raw capture's chunk is cut at its frame ends, each piece timed by its frame's master
    /// clock from the first frame on, and no byte is lost.
    #[test]
    fn a_raw_capture_is_paced_frame_by_frame() {
        use imu_proto::{GyroRaw, ModuleId, ModuleRecord};
        let mut bytes = Vec::new();
        let mut buf = [0u8; imu_proto::serial::MAX_WIRE_LEN];
        let times: Vec<u32> = (0..3).chain(3000..3002).map(|k| 10_000 * k + 500).collect();
        for (k, &t_us) in times.iter().enumerate() {
            let mut rec = ModuleRecord::empty(ModuleId::new(1).unwrap(), t_us);
            rec.sample_seq = k as u8;
            rec.acc = Some([0, 0, 16_000]);
            rec.gyro = Some(GyroRaw::Digital3([3, -2, 1]));
            let n = imu_proto::serial::encode_frame(k as u16, t_us, &[rec], &mut buf).unwrap();
            bytes.extend_from_slice(&buf[..n]);
        }
        // Half a frame more: it has no time yet.
        bytes.extend_from_slice(&buf[..3]);
        let mut pacer = Pacer::default();
        pacer.push(SourceEvent::SerialBytes {
            t_ns: None,
            bytes: bytes.clone(),
        });
        let got: Vec<Option<f64>> = pacer.pending.iter().map(|(t, _)| *t).collect();
        let want: Vec<Option<f64>> = times
            .iter()
            .map(|t| Some(f64::from(t - times[0]) * 1e-6))
            .chain([None])
            .collect();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            match (g, w) {
                (Some(g), Some(w)) => assert!((g - w).abs() < 1e-9, "{got:?}"),
                (None, None) => {}
                _ => panic!("{got:?} against {want:?}"),
            }
        }
        let joined: Vec<u8> = pacer
            .pending
            .iter()
            .flat_map(|(_, e)| match e {
                SourceEvent::SerialBytes { bytes, .. } => bytes.clone(),
                _ => Vec::new(),
            })
            .collect();
        assert_eq!(joined, bytes);
    }

    /// The form's "mag heading" box reaches the tracker's configuration, and is off unless set.
    #[test]
    fn mag_heading_request_reaches_the_tracker() {
        for on in [false, true] {
            let req = ConnectRequest {
                source: SourceSpec::Sim {
                    scenario: "human-arm".into(),
                    seed: 1,
                },
                chain: None,
                calibration: None,
                mag_heading: on,
            };
            let Opened {
                mut source,
                mut session,
                ..
            } = open_parts(&req, &CalibrationFile::default(), None, None).unwrap();
            while session.tracker().is_none() {
                let ev = source
                    .next_event(Duration::ZERO)
                    .unwrap()
                    .expect("the simulator runs past discovery");
                session.feed(ev).unwrap();
            }
            let cfg = session.tracker().unwrap().config();
            assert_eq!(cfg.fusion_mag_heading, on);
        }
    }

    #[test]
    fn rest_summary_names_the_outliers_left_out() {
        let deg = std::f32::consts::PI / 180.0;
        let mut c = imu_core::rest::StaticCalibration {
            gyr_bias_rad_s: [0.5 * deg, -0.25 * deg, f32::NAN],
            gyr_var_rad2_s2: [1e-6; 3],
            gyr_spread_rad_s: [1e-3; 3],
            gyr_drift_rad_s: [0.0; 3],
            acc_mean_m_s2: [0.0, 0.0, 9.81],
            acc_var_m2_s4: [1e-4; 3],
            acc_spread_m_s2: [0.01; 3],
            acc_drift_m_s2: [0.0; 3],
            samples: 200,
            gyr_outliers: [0; 3],
            acc_outliers: [0; 3],
            duration_s: 2.0,
        };
        assert_eq!(
            rest_summary_line("s1", &c),
            "s1: bias [+0.500, -0.250, NaN] °/s from 200 samples"
        );
        c.gyr_outliers = [2, 0, 0];
        c.acc_outliers = [0, 0, 1];
        assert_eq!(
            rest_summary_line("s1", &c),
            "s1: bias [+0.500, -0.250, NaN] °/s from 200 samples (3 isolated outlier reading(s) left out)"
        );
    }
}
