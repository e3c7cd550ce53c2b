//! The background worker: owns the source, the processing pipeline and the recorder, and talks
//! to the UI thread through channels only.
//!
//! The UI sends [`Command`]s; the worker answers with [`Event`]s. Live data goes through a
//! bounded channel (when the UI falls behind, display batches are dropped and counted — the
//! pipeline and the recorder never wait for the UI); control events (errors, recording state)
//! go through an unbounded channel of low volume, so none is lost.
//!
//! The worker never touches a source type directly: it drives a [`Feed`], which
//! [`crate::sources`] builds from a [`ConnectRequest`] with imu-io and imu-sim.

use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TryRecvError, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where data comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// A serial port (the master's RS-232 link).
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        path: String,
        /// Baud rate in bit/s.
        baud: u32,
    },
    /// A SocketCAN interface (Linux), e.g. `can0`.
    Can {
        /// Interface name.
        iface: String,
    },
    /// A named simulator scenario.
    Sim {
        /// Scenario name as listed by imu-sim.
        scenario: String,
        /// Random seed (same seed, same data).
        seed: u64,
    },
    /// A recording played back (MCAP, raw serial capture, candump log or imu-csv).
    Replay {
        /// The file.
        path: PathBuf,
    },
}

impl SourceSpec {
    /// Whether the stream's pace is set by the app (simulator, replay) rather than by hardware.
    pub fn is_paced(&self) -> bool {
        matches!(self, Self::Sim { .. } | Self::Replay { .. })
    }

    /// The source in words ("recording x.csv", "serial /dev/ttyUSB0 at 115200 baud").
    pub fn label(&self) -> String {
        match self {
            Self::Serial { path, baud } => format!("serial {path} at {baud} baud"),
            Self::Can { iface } => format!("CAN {iface}"),
            Self::Sim { scenario, seed } => format!("simulator `{scenario}` (seed {seed})"),
            Self::Replay { path } => format!("recording {}", path.display()),
        }
    }
}

/// Everything needed to open a source.
#[derive(Debug, Clone, PartialEq)]
pub struct ConnectRequest {
    /// The source.
    pub source: SourceSpec,
    /// Optional chain description (TOML, FORMATS.md §3); without it modules are independent.
    pub chain: Option<PathBuf>,
    /// Optional calibration file (as written by `imu-cli calibrate`).
    pub calibration: Option<PathBuf>,
    /// Spherical joints take the rotation about the vertical from the two sensors'
    /// magnetometers too (`imu_core::tracker::TrackerConfig::fusion_mag_heading`, as
    /// `imu-cli replay --mag-heading`): for calibrated magnetometers in an undisturbed field.
    pub mag_heading: bool,
}

/// Playback speed of a paced source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Stream time advances `factor` times as fast as wall time (`1.0` = real time).
    Factor(f64),
    /// As fast as the pipeline can process.
    Max,
}

/// Which calibration to run.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationKind {
    /// Gyroscope bias of every module from a rest segment of `duration_s` seconds.
    BiasAtRest {
        /// How long the modules must be held still, in seconds.
        duration_s: f64,
    },
    /// Sensor-axis correction of one module from a rotation about a single axis by a known angle.
    AxisFromMove {
        /// Module id of the sensor being calibrated.
        module: u8,
        /// The true rotation angle of the move, in degrees (e.g. 90).
        true_angle_deg: f64,
    },
    /// Hard and soft iron of every module with a magnetometer, from readings taken while the
    /// modules are turned through as many orientations as possible
    /// (`imu_core::calib::magnetic`, as `imu-cli calibrate --mag`).
    Magnetometer,
}

/// A request from the UI to the worker.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Close any open source and open this one.
    Connect(ConnectRequest),
    /// Close the source (a running recording is finished first).
    Disconnect,
    /// Start writing MCAP to the path.
    StartRecording(PathBuf),
    /// Finish the MCAP file.
    StopRecording,
    /// Set the pace of a simulator or replay.
    SetSpeed(Speed),
    /// Pause or resume a simulator or replay.
    SetPaused(bool),
    /// Jump to this stream time (seconds from the start) of a replay.
    Seek(f64),
    /// Start collecting data for a calibration; the result is saved to the path (calibration
    /// TOML, as `imu-cli calibrate` writes).
    CalibrationStart(CalibrationKind, PathBuf),
    /// End collection and compute the calibration.
    CalibrationFinish,
    /// Abandon a calibration in progress.
    CalibrationCancel,
    /// Stop the worker thread.
    Shutdown,
}

/// Hinge or spherical joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// One angle (radians) about the joint axis.
    Hinge,
    /// Roll, pitch, yaw (radians, Z-Y-X).
    Spherical,
}

/// A joint of the loaded chain.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    /// Name from the chain file.
    pub name: String,
    /// Its kind.
    pub kind: JointKind,
}

/// Description of an opened stream.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedInfo {
    /// Human-readable description of the source (port and baud, file name, scenario).
    pub label: String,
    /// Module ids expected (may grow as modules appear on a live link).
    pub modules: Vec<u8>,
    /// Sensor name per module, when the source knows it (index as in `modules`).
    pub module_names: Vec<String>,
    /// Joints of the chain, in chain order (empty without a chain).
    pub joints: Vec<JointInfo>,
    /// Length of a replay in seconds (`None` for live and simulated sources without an end).
    pub duration_s: Option<f64>,
    /// Whether [`Command::Seek`] works.
    pub seekable: bool,
    /// Whether the app sets the pace (simulator, replay).
    pub paced: bool,
}

/// One module's display sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleFrame {
    /// Module id `0..=31`.
    pub module: u8,
    /// Stream time in seconds from the start of the stream.
    pub t_s: f64,
    /// Specific force after the sensor model, before filtering, m/s², sensor frame.
    pub raw_acc_m_s2: [f32; 3],
    /// Angular rate after the sensor model, before filtering, rad/s, sensor frame.
    pub raw_gyr_rad_s: [f32; 3],
    /// Specific force after the pipeline (median, bias), m/s², sensor frame.
    pub acc_m_s2: [f32; 3],
    /// Angular rate after the pipeline (median, bias removed), rad/s, sensor frame.
    pub gyr_rad_s: [f32; 3],
    /// The pipeline's current gyroscope bias estimate, rad/s, sensor frame.
    pub gyr_bias_rad_s: [f32; 3],
    /// The rest detector's verdict.
    pub at_rest: bool,
    /// `imu_core::SampleFlags` bits of this sample.
    pub flags: u16,
}

/// One joint's angles at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointFrame {
    /// Joint index in [`FeedInfo::joints`].
    pub joint: usize,
    /// Stream time in seconds.
    pub t_s: f64,
    /// Hinge: `[angle, NAN, NAN]`; spherical: `[roll, pitch, yaw]`; radians.
    pub angles_rad: [f32; 3],
}

/// One segment of the chain as drawn: from its origin to its distal end, world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentLine {
    /// Segment name from the chain.
    pub name: String,
    /// Segment origin (its joint with the parent), metres, world frame (z up).
    pub origin_m: [f32; 3],
    /// Distal end point, metres, world frame.
    pub end_m: [f32; 3],
    /// Segment orientation, Hamilton `[w, x, y, z]`, segment → world.
    pub quat: [f32; 4],
}

/// The chain's pose from forward kinematics.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseFrame {
    /// Stream time in seconds.
    pub t_s: f64,
    /// Every segment, in chain order.
    pub segments: Vec<SegmentLine>,
}

impl PoseFrame {
    /// Every origin and end point (for fitting the view).
    pub fn points_m(&self) -> Vec<[f32; 3]> {
        self.segments
            .iter()
            .flat_map(|s| [s.origin_m, s.end_m])
            .collect()
    }
}

/// Health of one module's link.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModuleHealth {
    /// Module id.
    pub module: u8,
    /// Sensor name (chain sensor, column prefix or `m<N>`).
    pub name: String,
    /// Records received per second (recent average).
    pub frames_per_s: f64,
    /// Records received in total.
    pub frames: u64,
    /// Samples lost (sequence gaps, master overruns) in total.
    pub drops: u64,
}

/// Health of the whole link.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkHealth {
    /// Per module that has been seen.
    pub modules: Vec<ModuleHealth>,
    /// Frames rejected for a bad CRC (not attributable to a module).
    pub crc_errors: u64,
    /// Other decode errors (bad framing, unknown message).
    pub decode_errors: u64,
    /// Bytes (serial) or frames (CAN) received in total.
    pub bytes: u64,
}

/// Data for the UI from one worker poll.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// Module samples, decimated to the display rate.
    pub modules: Vec<ModuleFrame>,
    /// Joint angles, decimated to the display rate.
    pub joints: Vec<JointFrame>,
    /// Latest pose, when it changed.
    pub pose: Option<PoseFrame>,
    /// Latest link health, when it changed.
    pub health: Option<LinkHealth>,
    /// Seeks the stream had when this batch was sent ([`Event::Seeked::epoch`]): a batch
    /// from before the latest seek shows the old position, and the UI drops it.
    pub seek_epoch: u64,
}

impl Batch {
    /// Whether the batch carries nothing.
    pub fn is_empty(&self) -> bool {
        self.modules.is_empty()
            && self.joints.is_empty()
            && self.pose.is_none()
            && self.health.is_none()
    }
}

/// What a [`Feed::poll`] achieved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PollStatus {
    /// Data was processed (or the source is live and will have more).
    Running,
    /// The stream has reached the requested time and waits.
    Waiting,
    /// A recording has no more data.
    End,
}

/// State of the MCAP recorder.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordingState {
    /// Not recording.
    Idle,
    /// Writing to `path`.
    Recording {
        /// The MCAP file.
        path: PathBuf,
    },
    /// The last recording was finished.
    Finished {
        /// The MCAP file.
        path: PathBuf,
        /// File size in bytes.
        bytes: u64,
    },
}

/// Progress of a calibration.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationState {
    /// None running.
    Idle,
    /// Collecting data.
    Collecting {
        /// What is being calibrated.
        kind: CalibrationKind,
        /// Stream seconds collected so far.
        collected_s: f64,
    },
    /// Finished: a summary of the result (per module) and where it was saved.
    Done {
        /// What was calibrated.
        kind: CalibrationKind,
        /// Human-readable result lines.
        summary: Vec<String>,
    },
    /// Failed with a reason.
    Failed {
        /// Why.
        reason: String,
    },
}

/// How serious a notice is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Informational.
    Info,
    /// Something is off but the stream goes on.
    Warning,
    /// An operation failed.
    Error,
}

/// A message for the user.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    /// Severity.
    pub level: Level,
    /// Complete sentence naming what and where.
    pub text: String,
}

/// A control event from the worker.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A source was opened.
    Connected(FeedInfo),
    /// The source was closed; `reason` says why when it was not asked for.
    Disconnected {
        /// Why the source went away (`None` when the user disconnected).
        reason: Option<String>,
    },
    /// The stream jumped (seek): old history no longer applies.
    Seeked {
        /// New stream time, seconds.
        t_s: f64,
        /// Seeks so far on this worker (each one counts up; see [`Batch::seek_epoch`]).
        epoch: u64,
    },
    /// The stream's length became known after it was opened (a recording's length is found by
    /// a scan of its timestamps in the background; until then it cannot be seeked by slider).
    Duration {
        /// Length in seconds from the start of the stream.
        duration_s: f64,
    },
    /// A recording reached its end.
    EndOfStream,
    /// Recorder state changed.
    Recording(RecordingState),
    /// Calibration progress.
    Calibration(CalibrationState),
    /// What the running session uses beyond the defaults (a calibration file, results of the
    /// guided calibrations applied live), one line each; sent on connecting and after each
    /// calibration.
    ActiveCalibration(Vec<String>),
    /// A message for the user.
    Notice(Notice),
    /// The source asked for could not be opened: why, as a sentence naming it (an error for
    /// the user, and the reason a `--quit` / `--screenshot` run fails).
    OpenFailed(String),
    /// Opening a source takes a pass over the recording first (its magnetometers' calibration
    /// from its own motion): how far it has got, about ten times a second; `None` once the
    /// opening is over, whether it connected, failed or was stopped.
    Opening(Option<Opening>),
}

/// How far the opening of a source has got.
#[derive(Debug, Clone, PartialEq)]
pub struct Opening {
    /// What is being done, as a phrase ("calibrating the magnetometers of recording x.csv").
    pub what: String,
    /// Fraction of the file done, in [0, 1].
    pub fraction: Option<f32>,
    /// Stream time reached, seconds.
    pub stream_s: f64,
}

/// An opener's report of its progress: returns `false` when the opening is to stop (the user
/// disconnected or asked for another source meanwhile).
pub type OpenProgress<'a> = &'a mut dyn FnMut(Opening) -> bool;

/// An error from a feed: what failed, in a sentence that names the thing and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeedError {
    /// Full message.
    pub message: String,
    /// Whether the source is gone (port vanished, file unreadable) and must be closed.
    pub fatal: bool,
}

impl FeedError {
    /// A fatal error: the source cannot go on.
    pub fn fatal(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            fatal: true,
        }
    }

    /// A recoverable error: the operation failed, the stream goes on.
    pub fn recoverable(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            fatal: false,
        }
    }
}

impl core::fmt::Display for FeedError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.message)
    }
}

impl core::error::Error for FeedError {}

/// Result of a finished recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingSummary {
    /// The MCAP file.
    pub path: PathBuf,
    /// File size in bytes.
    pub bytes: u64,
}

/// An opened source with its processing and recording: what the worker drives.
///
/// Implementations live in [`crate::sources`] and delegate every processing step to imu-io.
pub trait Feed: Send {
    /// Description of the stream.
    fn info(&self) -> FeedInfo;

    /// Reads and processes data. A paced source processes samples with stream time up to
    /// `until_t_s` (or at most about `max_records` records when `until_t_s` is infinite) and
    /// returns [`PollStatus::Waiting`] once there; a live source returns what arrived within
    /// about `timeout`. Display samples go to `out`.
    fn poll(
        &mut self,
        until_t_s: f64,
        max_records: usize,
        timeout: Duration,
        out: &mut Batch,
    ) -> Result<PollStatus, FeedError>;

    /// Stream time of the newest processed sample, seconds.
    fn now_s(&self) -> f64;

    /// Starts recording MCAP to `path`.
    fn start_recording(&mut self, path: &std::path::Path) -> Result<(), FeedError>;

    /// Finishes the MCAP file (`Ok(None)` when not recording).
    fn stop_recording(&mut self) -> Result<Option<RecordingSummary>, FeedError>;

    /// Whether a recording is running.
    fn is_recording(&self) -> bool;

    /// Jumps to `t_s` seconds from the start of a replay.
    fn seek(&mut self, t_s: f64) -> Result<(), FeedError>;

    /// Whether a seek is still running (processing without display up to its target); the
    /// worker keeps stepping a paused stream until it is done.
    fn seeking(&self) -> bool {
        false
    }

    /// The stream's length once it has become known after opening, handed out once
    /// (`Ok(seconds)`), or why it could not be found. `None`: nothing new (also for sources
    /// whose length is in [`FeedInfo::duration_s`] from the start).
    fn take_duration(&mut self) -> Option<Result<f64, FeedError>> {
        None
    }

    /// Warnings that arose while processing since the last call, each once per source: a
    /// module whose samples the pipeline refuses, for example.
    fn take_warnings(&mut self) -> Vec<String> {
        Vec::new()
    }

    /// Starts collecting data for a calibration.
    fn calibration_start(
        &mut self,
        kind: &CalibrationKind,
        save_to: &std::path::Path,
    ) -> Result<(), FeedError>;

    /// Stream seconds collected for the running calibration.
    fn calibration_collected_s(&self) -> f64;

    /// Computes and applies the calibration; returns human-readable result lines.
    fn calibration_finish(&mut self) -> Result<Vec<String>, FeedError>;

    /// What the running session uses beyond the defaults, one line each (see
    /// [`Event::ActiveCalibration`]).
    fn active_calibration(&self) -> Vec<String> {
        Vec::new()
    }

    /// Whether [`active_calibration`](Self::active_calibration) changed by itself since the
    /// last call (e.g. a magnetometer the session calibrated live); clears the mark.
    fn take_active_calibration_changed(&mut self) -> bool {
        false
    }

    /// Abandons the running calibration.
    fn calibration_cancel(&mut self);
}

/// Builds a [`Feed`] from a request, reporting a long opening's progress (and stopping when
/// the progress callback says so). The default one is [`crate::sources::open`].
pub type Opener =
    Box<dyn Fn(&ConnectRequest, OpenProgress<'_>) -> Result<Box<dyn Feed>, FeedError> + Send>;

/// Least time between two [`Event::Opening`] reports.
const OPENING_REPORT_EVERY: Duration = Duration::from_millis(100);

/// Capacity of the data channel in batches (the worker sends one every ~16 ms while data flows).
pub const DATA_CHANNEL_BATCHES: usize = 64;

/// Runs `f`, turning a panic inside a library (a decoder meeting bytes it did not expect) into
/// a fatal [`FeedError`], so a bad input closes the source instead of killing the worker.
fn guard<T>(what: &str, f: impl FnOnce() -> Result<T, FeedError>) -> Result<T, FeedError> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(FeedError::fatal(format!(
                "Internal error while {what}: {msg}. The source was closed."
            )))
        }
    }
}

/// The UI's handle on the worker thread.
#[derive(Debug)]
pub struct Backend {
    commands: Sender<Command>,
    events: Receiver<Event>,
    data: Receiver<Batch>,
    thread: Option<JoinHandle<()>>,
}

/// Something the worker asks the UI to repaint with.
pub type Repaint = Box<dyn Fn() + Send>;

impl Backend {
    /// Starts the worker thread with the given opener; `repaint` is called after each send.
    pub fn spawn(opener: Opener, repaint: Repaint) -> Self {
        let (cmd_tx, cmd_rx) = mpsc::channel();
        let (evt_tx, evt_rx) = mpsc::channel();
        let (data_tx, data_rx) = mpsc::sync_channel(DATA_CHANNEL_BATCHES);
        let thread = std::thread::Builder::new()
            .name("imu-gui-worker".into())
            .spawn(move || {
                Worker::new(opener, cmd_rx, evt_tx, data_tx, repaint).run();
            })
            .ok();
        Self {
            commands: cmd_tx,
            events: evt_rx,
            data: data_rx,
            thread,
        }
    }

    /// Sends a command (ignored when the worker has stopped).
    pub fn send(&self, command: Command) {
        // A send fails only after the worker has exited; there is nobody left to obey.
        let _ = self.commands.send(command);
    }

    /// Next pending control event.
    pub fn try_event(&self) -> Option<Event> {
        self.events.try_recv().ok()
    }

    /// Next pending data batch.
    pub fn try_batch(&self) -> Option<Batch> {
        self.data.try_recv().ok()
    }

    /// Whether the worker thread is still running.
    pub fn is_alive(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Drop for Backend {
    fn drop(&mut self) {
        let _ = self.commands.send(Command::Shutdown);
        if let Some(t) = self.thread.take() {
            // The worker finishes any recording before it exits.
            let _ = t.join();
        }
    }
}

/// How often the worker sends a data batch while data flows.
const BATCH_PERIOD: Duration = Duration::from_millis(16);
/// Records processed per poll at maximum speed.
const MAX_RECORDS_PER_POLL: usize = 4096;

struct Pace {
    speed: Speed,
    paused: bool,
    /// Wall clock and stream time at the last change of speed, pause or seek.
    anchor_wall: Instant,
    anchor_stream_s: f64,
}

impl Pace {
    fn new(stream_s: f64) -> Self {
        Self {
            speed: Speed::Factor(1.0),
            paused: false,
            anchor_wall: Instant::now(),
            anchor_stream_s: stream_s,
        }
    }

    fn reanchor(&mut self, stream_s: f64) {
        self.anchor_wall = Instant::now();
        self.anchor_stream_s = stream_s;
    }

    fn target_s(&self) -> f64 {
        if self.paused {
            return self.anchor_stream_s;
        }
        match self.speed {
            Speed::Max => f64::INFINITY,
            Speed::Factor(f) => self.anchor_stream_s + self.anchor_wall.elapsed().as_secs_f64() * f,
        }
    }
}

struct Worker {
    opener: Opener,
    commands: Receiver<Command>,
    events: Sender<Event>,
    data: SyncSender<Batch>,
    repaint: Repaint,
    feed: Option<Box<dyn Feed>>,
    pace: Pace,
    pending: Batch,
    last_sent: Instant,
    dropped_batches: u64,
    calibrating: Option<CalibrationKind>,
    ended: bool,
    paced: bool,
    seek_epoch: u64,
    /// Commands that arrived while a source was being opened, to be handled next.
    deferred: std::collections::VecDeque<Command>,
}

impl Worker {
    fn new(
        opener: Opener,
        commands: Receiver<Command>,
        events: Sender<Event>,
        data: SyncSender<Batch>,
        repaint: Repaint,
    ) -> Self {
        Self {
            opener,
            commands,
            events,
            data,
            repaint,
            feed: None,
            pace: Pace::new(0.0),
            pending: Batch::default(),
            last_sent: Instant::now(),
            dropped_batches: 0,
            calibrating: None,
            ended: false,
            paced: false,
            seek_epoch: 0,
            deferred: std::collections::VecDeque::new(),
        }
    }

    fn emit(&self, event: Event) {
        let _ = self.events.send(event);
        (self.repaint)();
    }

    fn notice(&self, level: Level, text: impl Into<String>) {
        self.emit(Event::Notice(Notice {
            level,
            text: text.into(),
        }));
    }

    fn run(mut self) {
        loop {
            self.check_duration();
            // Commands first; block briefly only when there is nothing to stream (a seek in
            // progress runs on while paused, so the new position shows at once).
            let seeking = self.feed.as_ref().is_some_and(|f| f.seeking());
            let idle = self.feed.is_none() || self.ended || (self.pace.paused && !seeking);
            let next = if let Some(c) = self.deferred.pop_front() {
                Some(c)
            } else if idle {
                match self.commands.recv_timeout(Duration::from_millis(50)) {
                    Ok(c) => Some(c),
                    Err(mpsc::RecvTimeoutError::Timeout) => None,
                    Err(mpsc::RecvTimeoutError::Disconnected) => Some(Command::Shutdown),
                }
            } else {
                match self.commands.try_recv() {
                    Ok(c) => Some(c),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => Some(Command::Shutdown),
                }
            };
            if let Some(command) = next {
                if !self.handle(command) {
                    break;
                }
                continue;
            }
            if !idle {
                self.step();
            }
        }
        self.close(None);
    }

    /// Handles one command; `false` = shut down.
    fn handle(&mut self, command: Command) -> bool {
        match command {
            Command::Shutdown => return false,
            Command::Connect(req) => {
                self.close(None);
                let mut stopped = false;
                let mut reported = false;
                let mut last_report: Option<Instant> = None;
                let opened = {
                    let (commands, deferred, events, repaint) = (
                        &self.commands,
                        &mut self.deferred,
                        &self.events,
                        &self.repaint,
                    );
                    let mut progress = |o: Opening| {
                        // The user may give up meanwhile: disconnecting stops the opening, so
                        // does another source (opened next); other commands wait.
                        while let Ok(c) = commands.try_recv() {
                            match c {
                                Command::Disconnect => stopped = true,
                                Command::Connect(_) | Command::Shutdown => {
                                    stopped = true;
                                    deferred.push_back(c);
                                }
                                other => deferred.push_back(other),
                            }
                        }
                        if stopped {
                            return false;
                        }
                        if last_report.is_none_or(|t| t.elapsed() >= OPENING_REPORT_EVERY) {
                            last_report = Some(Instant::now());
                            reported = true;
                            let _ = events.send(Event::Opening(Some(o)));
                            repaint();
                        }
                        true
                    };
                    guard(&format!("opening {:?}", req.source), || {
                        (self.opener)(&req, &mut progress)
                    })
                };
                if reported {
                    self.emit(Event::Opening(None));
                }
                match opened {
                    Ok(_) | Err(_) if stopped => {
                        self.notice(
                            Level::Info,
                            format!("Stopped opening {}.", req.source.label()),
                        );
                    }
                    Ok(feed) => {
                        let info = feed.info();
                        // A new source starts running (not paused) at the chosen speed.
                        let speed = self.pace.speed;
                        self.pace = Pace::new(feed.now_s());
                        self.pace.speed = speed;
                        self.paced = info.paced;
                        self.feed = Some(feed);
                        self.ended = false;
                        self.emit(Event::Connected(info));
                        self.emit_active_calibration();
                    }
                    Err(e) => self.emit(Event::OpenFailed(e.message)),
                }
            }
            Command::Disconnect => self.close(None),
            Command::StartRecording(path) => match self.feed.as_mut() {
                None => self.notice(Level::Error, "Cannot record: no source is connected."),
                Some(feed) => match feed.start_recording(&path) {
                    Ok(()) => self.emit(Event::Recording(RecordingState::Recording { path })),
                    Err(e) => self.notice(Level::Error, e.message),
                },
            },
            Command::StopRecording => self.stop_recording(),
            Command::SetSpeed(speed) => {
                let now = self.current_target();
                self.pace.speed = speed;
                self.pace.reanchor(now);
            }
            Command::SetPaused(paused) => {
                let now = self.current_target();
                self.pace.paused = paused;
                self.pace.reanchor(now);
            }
            Command::Seek(t_s) => {
                if let Some(feed) = self.feed.as_mut() {
                    match feed.seek(t_s) {
                        Ok(()) => {
                            let now = feed.now_s();
                            self.pace.reanchor(now);
                            self.pending = Batch::default();
                            self.ended = false;
                            self.seek_epoch += 1;
                            self.emit(Event::Seeked {
                                t_s: now,
                                epoch: self.seek_epoch,
                            });
                        }
                        Err(e) => self.fail(e),
                    }
                }
            }
            Command::CalibrationStart(kind, save_to) => match self.feed.as_mut() {
                None => self.notice(Level::Error, "Cannot calibrate: no source is connected."),
                Some(feed) => match feed.calibration_start(&kind, &save_to) {
                    Ok(()) => {
                        self.calibrating = Some(kind.clone());
                        self.emit(Event::Calibration(CalibrationState::Collecting {
                            kind,
                            collected_s: 0.0,
                        }));
                    }
                    Err(e) => self.emit(Event::Calibration(CalibrationState::Failed {
                        reason: e.message,
                    })),
                },
            },
            Command::CalibrationFinish => self.finish_calibration(),
            Command::CalibrationCancel => {
                if let Some(feed) = self.feed.as_mut() {
                    feed.calibration_cancel();
                }
                self.calibrating = None;
                self.emit(Event::Calibration(CalibrationState::Idle));
            }
        }
        true
    }

    /// Passes a newly found stream length and new processing warnings on to the UI.
    fn check_duration(&mut self) {
        let Some(feed) = self.feed.as_mut() else {
            return;
        };
        let warnings = feed.take_warnings();
        match feed.take_duration() {
            None => {}
            Some(Ok(duration_s)) => self.emit(Event::Duration { duration_s }),
            Some(Err(e)) => self.notice(Level::Warning, e.message),
        }
        for w in warnings {
            self.notice(Level::Warning, w);
        }
    }

    /// Where the pace restarts after a change: the stream time the feed has reached.
    fn current_target(&self) -> f64 {
        self.feed.as_ref().map_or(0.0, |f| f.now_s())
    }

    fn finish_calibration(&mut self) {
        let Some(kind) = self.calibrating.take() else {
            return;
        };
        let Some(feed) = self.feed.as_mut() else {
            return;
        };
        let state = match feed.calibration_finish() {
            Ok(summary) => CalibrationState::Done { kind, summary },
            Err(e) => CalibrationState::Failed { reason: e.message },
        };
        self.emit(Event::Calibration(state));
        self.emit_active_calibration();
    }

    fn emit_active_calibration(&self) {
        if let Some(feed) = &self.feed {
            self.emit(Event::ActiveCalibration(feed.active_calibration()));
        }
    }

    fn stop_recording(&mut self) {
        let Some(feed) = self.feed.as_mut() else {
            return;
        };
        match feed.stop_recording() {
            Ok(Some(s)) => self.emit(Event::Recording(RecordingState::Finished {
                path: s.path,
                bytes: s.bytes,
            })),
            Ok(None) => {}
            Err(e) => {
                self.notice(Level::Error, e.message);
                self.emit(Event::Recording(RecordingState::Idle));
            }
        }
    }

    /// Closes the feed, finishing any recording so the file stays readable.
    fn close(&mut self, reason: Option<String>) {
        if self.feed.is_none() {
            return;
        }
        self.flush();
        if self.feed.as_ref().is_some_and(|f| f.is_recording()) {
            self.stop_recording();
        }
        self.calibrating = None;
        self.feed = None;
        self.emit(Event::Disconnected { reason });
    }

    fn fail(&mut self, e: FeedError) {
        if e.fatal {
            let recording = self.feed.as_ref().is_some_and(|f| f.is_recording());
            let mut reason = e.message;
            if recording {
                reason.push_str(" The recording so far was closed and kept.");
            }
            self.close(Some(reason));
        } else {
            self.notice(Level::Warning, e.message);
        }
    }

    fn step(&mut self) {
        let target = if self.pace_applies() {
            self.pace.target_s()
        } else {
            f64::INFINITY
        };
        let Some(feed) = self.feed.as_mut() else {
            return;
        };
        let pending = &mut self.pending;
        let was_seeking = feed.seeking();
        let result = guard("reading the source", || {
            feed.poll(
                target,
                MAX_RECORDS_PER_POLL,
                Duration::from_millis(10),
                pending,
            )
        });
        let collected = feed.calibration_collected_s();
        let seek_done = was_seeking && !feed.seeking();
        if feed.take_active_calibration_changed() {
            self.emit_active_calibration();
        }
        if seek_done {
            // The seek arrived: show the new position at once (a paused stream idles next).
            self.flush();
        }
        match result {
            Ok(PollStatus::Running) => {}
            Ok(PollStatus::Waiting) => std::thread::sleep(Duration::from_millis(2)),
            Ok(PollStatus::End) => {
                self.ended = true;
                self.flush();
                // The file is complete: close the recording so it is readable at once.
                if self.feed.as_ref().is_some_and(|f| f.is_recording()) {
                    self.stop_recording();
                }
                self.emit(Event::EndOfStream);
            }
            Err(e) => {
                self.fail(e);
                return;
            }
        }
        if let Some(kind) = self.calibrating.clone() {
            if let CalibrationKind::BiasAtRest { duration_s } = kind {
                if collected >= duration_s {
                    self.finish_calibration();
                    return;
                }
            }
            if self.last_sent.elapsed() >= BATCH_PERIOD {
                self.emit(Event::Calibration(CalibrationState::Collecting {
                    kind,
                    collected_s: collected,
                }));
            }
        }
        if self.last_sent.elapsed() >= BATCH_PERIOD {
            self.flush();
        }
    }

    fn pace_applies(&self) -> bool {
        self.paced
    }

    fn flush(&mut self) {
        self.last_sent = Instant::now();
        if self.pending.is_empty() {
            return;
        }
        let mut batch = std::mem::take(&mut self.pending);
        batch.seek_epoch = self.seek_epoch;
        match self.data.try_send(batch) {
            Ok(()) => (self.repaint)(),
            Err(TrySendError::Full(_)) => {
                self.dropped_batches += 1;
                if self.dropped_batches.is_power_of_two() {
                    self.notice(
                        Level::Warning,
                        format!(
                            "The display is falling behind: {} display batches skipped so far (processing and recording are unaffected).",
                            self.dropped_batches
                        ),
                    );
                }
            }
            Err(TrySendError::Disconnected(_)) => {}
        }
    }
}
