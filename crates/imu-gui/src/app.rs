//! The application state and its panels.
//!
//! [`GuiApp`] holds the UI state (forms, view settings, the bounded [`Store`]) and a
//! [`Backend`] handle on the worker thread. Each frame it drains the worker's channels, then
//! draws: controls in the top and left panels (`*_ui` methods), plots and the chain view in
//! the central and right panels. Nothing here blocks on I/O.

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use egui::{Color32, RichText, Ui};
use egui_plot::{Legend, Line, Plot, PlotPoint, PlotPoints};

use crate::backend::{
    Backend, CalibrationKind, CalibrationState, Command, ConnectRequest, Event, FeedInfo,
    JointKind, Level, ModuleFrame, Notice, Opener, Opening, RecordingState, SourceSpec, Speed,
};
use crate::store::Store;
use crate::view3d::{self, Camera};

/// Which kind of source the connect form edits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceKind {
    /// Serial port.
    Serial,
    /// SocketCAN interface.
    Can,
    /// Simulator scenario.
    Sim,
    /// Recorded file.
    Replay,
}

impl SourceKind {
    /// Label shown in the selector.
    pub fn label(self) -> &'static str {
        match self {
            Self::Serial => "Serial port",
            Self::Can => "CAN interface",
            Self::Sim => "Simulator",
            Self::Replay => "Recording",
        }
    }
}

/// The connect form.
#[derive(Debug, Clone, PartialEq)]
pub struct ConnectForm {
    /// Selected kind.
    pub kind: SourceKind,
    /// Serial device path.
    pub serial_path: String,
    /// Serial baud rate, bit/s.
    pub baud: u32,
    /// Ports found by the last refresh.
    pub ports: Vec<String>,
    /// CAN interface name.
    pub can_iface: String,
    /// Simulator scenario name.
    pub scenario: String,
    /// Scenarios the simulator offers.
    pub scenarios: Vec<String>,
    /// Simulator seed.
    pub seed: u64,
    /// Recording to play back.
    pub replay_path: String,
    /// Chain TOML (empty = none).
    pub chain_path: String,
    /// Calibration file (empty = none).
    pub calibration_path: String,
    /// [`ConnectRequest::mag_heading`].
    pub mag_heading: bool,
}

impl Default for ConnectForm {
    fn default() -> Self {
        let scenarios = crate::sources::scenarios();
        Self {
            kind: SourceKind::Sim,
            serial_path: String::new(),
            baud: imu_proto::serial::DEFAULT_BAUD,
            ports: Vec::new(),
            can_iface: "can0".into(),
            scenario: scenarios.first().cloned().unwrap_or_default(),
            scenarios,
            seed: 1,
            replay_path: String::new(),
            chain_path: String::new(),
            calibration_path: String::new(),
            mag_heading: false,
        }
    }
}

impl ConnectForm {
    /// The request this form describes.
    pub fn request(&self) -> ConnectRequest {
        let source = match self.kind {
            SourceKind::Serial => SourceSpec::Serial {
                path: self.serial_path.trim().into(),
                baud: self.baud,
            },
            SourceKind::Can => SourceSpec::Can {
                iface: self.can_iface.trim().into(),
            },
            SourceKind::Sim => SourceSpec::Sim {
                scenario: self.scenario.clone(),
                seed: self.seed,
            },
            SourceKind::Replay => SourceSpec::Replay {
                path: PathBuf::from(self.replay_path.trim()),
            },
        };
        let opt = |s: &str| (!s.trim().is_empty()).then(|| PathBuf::from(s.trim()));
        ConnectRequest {
            source,
            chain: opt(&self.chain_path),
            calibration: opt(&self.calibration_path),
            mag_heading: self.mag_heading,
        }
    }

    /// Fills the form from a request (used for the command line).
    pub fn set_request(&mut self, req: &ConnectRequest) {
        match &req.source {
            SourceSpec::Serial { path, baud } => {
                self.kind = SourceKind::Serial;
                self.serial_path.clone_from(path);
                self.baud = *baud;
            }
            SourceSpec::Can { iface } => {
                self.kind = SourceKind::Can;
                self.can_iface.clone_from(iface);
            }
            SourceSpec::Sim { scenario, seed } => {
                self.kind = SourceKind::Sim;
                self.scenario.clone_from(scenario);
                self.seed = *seed;
            }
            SourceSpec::Replay { path } => {
                self.kind = SourceKind::Replay;
                self.replay_path = path.display().to_string();
            }
        }
        self.chain_path = req
            .chain
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        self.calibration_path = req
            .calibration
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        self.mag_heading = req.mag_heading;
    }
}

/// Which module the plots show.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModuleSelection {
    /// Overview: filtered rate magnitude of every module in one plot.
    All,
    /// One module's detailed plots.
    One(u8),
}

/// Playback controls for paced sources.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Playback {
    /// Real-time factor (1 = real time).
    pub factor: f64,
    /// Run as fast as possible instead.
    pub max: bool,
    /// Paused.
    pub paused: bool,
    /// Seek slider position, seconds.
    pub seek_s: f64,
}

impl Default for Playback {
    fn default() -> Self {
        Self {
            factor: 1.0,
            max: false,
            paused: false,
            seek_s: 0.0,
        }
    }
}

/// Which calibration the form starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationChoice {
    /// Gyro bias of every module at rest.
    Bias,
    /// One module's axis from a single-axis move.
    Axis,
    /// Every magnetometer's hard and soft iron from turning the modules every way.
    Magnetometer,
}

/// Calibration form.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationForm {
    /// Which calibration.
    pub choice: CalibrationChoice,
    /// Rest duration for the bias, seconds.
    pub rest_s: f64,
    /// Module for the axis calibration.
    pub module: u8,
    /// True angle of the single-axis move, degrees.
    pub angle_deg: f64,
    /// Where the result is saved (calibration TOML).
    pub save_path: String,
    /// Progress reported by the worker.
    pub state: CalibrationState,
    /// What the running session uses beyond the defaults, one line each (from the worker).
    pub active: Vec<String>,
}

impl Default for CalibrationForm {
    fn default() -> Self {
        Self {
            choice: CalibrationChoice::Bias,
            rest_s: 5.0,
            module: 0,
            angle_deg: 90.0,
            save_path: format!("imu-gui-calibration-{}.toml", unix_secs()),
            state: CalibrationState::Idle,
            active: Vec::new(),
        }
    }
}

/// Frame-time statistics shown in the UI.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameStats {
    /// Exponential average of the time spent building the UI, milliseconds.
    pub build_ms: f64,
    /// Worst build time of the last second, milliseconds.
    pub worst_ms: f64,
    /// Average frame interval, milliseconds (1000 / fps).
    pub interval_ms: f64,
    /// CPU time of the previous frame as eframe reports it (build + tessellation), milliseconds.
    pub cpu_ms: Option<f64>,
    frames_in_second: u32,
    worst_in_second: f64,
    second_start: Option<Instant>,
}

impl FrameStats {
    fn record(&mut self, build_ms: f64, dt_s: f64) {
        let a = 0.1;
        self.build_ms = if self.build_ms == 0.0 {
            build_ms
        } else {
            (1.0 - a) * self.build_ms + a * build_ms
        };
        if dt_s > 0.0 {
            let ms = dt_s * 1000.0;
            self.interval_ms = if self.interval_ms == 0.0 {
                ms
            } else {
                (1.0 - a) * self.interval_ms + a * ms
            };
        }
        self.worst_in_second = self.worst_in_second.max(build_ms);
        self.frames_in_second += 1;
        let start = *self.second_start.get_or_insert_with(Instant::now);
        if start.elapsed().as_secs_f64() >= 1.0 {
            self.worst_ms = self.worst_in_second;
            self.worst_in_second = 0.0;
            self.frames_in_second = 0;
            self.second_start = Some(Instant::now());
        }
    }
}

/// The dashboard.
pub struct GuiApp {
    /// Connect form.
    pub form: ConnectForm,
    /// The stream being shown, if connected.
    pub connected: Option<FeedInfo>,
    /// How far the source being opened has got, while its first pass runs.
    pub opening: Option<Opening>,
    /// Bounded history for the plots.
    pub store: Store,
    /// Which module the plots show.
    pub selection: ModuleSelection,
    /// Plot window, seconds.
    pub window_s: f64,
    /// Playback controls.
    pub playback: Playback,
    /// MCAP output path for the next recording.
    pub record_path: String,
    /// Recorder state.
    pub recording: RecordingState,
    /// Calibration form and progress.
    pub calibration: CalibrationForm,
    /// Messages for the user (newest last, at most [`MAX_NOTICES`]).
    pub notices: Vec<Notice>,
    /// Why the source last asked for could not be opened, or closed by itself (an error);
    /// `None` once a source is connected. A `--quit` / `--screenshot` run exits non-zero
    /// with it.
    pub source_error: Option<String>,
    /// 3-D view camera.
    pub camera: Camera,
    /// Whether the camera follows the chain's size automatically.
    pub auto_fit: bool,
    /// Frame timing.
    pub frame_stats: FrameStats,
    /// Whether the last replay reached its end.
    pub ended: bool,
    backend: Backend,
    ctx_slot: Arc<OnceLock<egui::Context>>,
    /// The latest [`Event::Seeked`]'s epoch.
    seek_epoch: u64,
}

impl std::fmt::Debug for GuiApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GuiApp")
            .field("connected", &self.connected)
            .field("recording", &self.recording)
            .field("notices", &self.notices)
            .finish_non_exhaustive()
    }
}

/// Most points drawn per line in a module's detail plots (about one per screen pixel).
const DETAIL_POINTS: usize = 700;
/// Most points drawn per joint-angle line.
const JOINT_POINTS: usize = 400;

/// Largest number of notices kept.
pub const MAX_NOTICES: usize = 8;

impl Default for GuiApp {
    fn default() -> Self {
        Self::with_opener(Box::new(crate::sources::open))
    }
}

impl GuiApp {
    /// An app whose worker opens sources with `opener` (tests inject failing sources here).
    pub fn with_opener(opener: Opener) -> Self {
        let ctx_slot: Arc<OnceLock<egui::Context>> = Arc::new(OnceLock::new());
        let slot = Arc::clone(&ctx_slot);
        let backend = Backend::spawn(
            opener,
            Box::new(move || {
                if let Some(ctx) = slot.get() {
                    ctx.request_repaint();
                }
            }),
        );
        Self {
            form: ConnectForm::default(),
            connected: None,
            store: Store::default(),
            selection: ModuleSelection::All,
            window_s: 10.0,
            playback: Playback::default(),
            record_path: default_record_path(),
            recording: RecordingState::Idle,
            calibration: CalibrationForm::default(),
            notices: Vec::new(),
            source_error: None,
            opening: None,
            camera: Camera::default(),
            auto_fit: true,
            frame_stats: FrameStats::default(),
            ended: false,
            backend,
            ctx_slot,
            seek_epoch: 0,
        }
    }

    /// Asks the worker to open `req` (and shows it in the form).
    pub fn connect(&mut self, req: ConnectRequest) {
        self.form.set_request(&req);
        self.backend.send(Command::Connect(req));
    }

    /// Asks the worker to start recording to `path`.
    pub fn start_recording(&mut self, path: PathBuf) {
        self.record_path = path.display().to_string();
        self.backend.send(Command::StartRecording(path));
    }

    /// Sets the playback speed of a paced source.
    pub fn set_speed(&mut self, speed: Speed) {
        match speed {
            Speed::Max => self.playback.max = true,
            Speed::Factor(f) => {
                self.playback.max = false;
                self.playback.factor = f;
            }
        }
        self.backend.send(Command::SetSpeed(speed));
    }

    /// Asks the worker to jump to `t_s` seconds from the start of a replay or simulation.
    pub fn send_seek(&mut self, t_s: f64) {
        self.playback.seek_s = t_s;
        self.backend.send(Command::Seek(t_s));
    }

    /// Sends a command to the worker.
    pub fn send(&self, command: Command) {
        self.backend.send(command);
    }

    /// Whether the worker thread is running.
    pub fn worker_alive(&self) -> bool {
        self.backend.is_alive()
    }

    fn push_notice(&mut self, level: Level, text: impl Into<String>) {
        self.notices.push(Notice {
            level,
            text: text.into(),
        });
        if self.notices.len() > MAX_NOTICES {
            self.notices.remove(0);
        }
    }

    /// Takes in everything the worker sent since the last frame.
    pub fn drain(&mut self) {
        while let Some(event) = self.backend.try_event() {
            match event {
                Event::Connected(info) => {
                    self.push_notice(Level::Info, format!("Connected to {}.", info.label));
                    self.store.reset(info.clone());
                    self.calibration.module = info.modules.first().copied().unwrap_or(0);
                    self.connected = Some(info);
                    self.source_error = None;
                    // The worker keeps the speed across sources; a new source is not paused.
                    self.playback.paused = false;
                    self.playback.seek_s = 0.0;
                    self.ended = false;
                }
                Event::Disconnected { reason } => {
                    if let Some(reason) = reason {
                        self.push_notice(Level::Error, format!("Source closed: {reason}"));
                        self.source_error = Some(format!("Source closed: {reason}"));
                    } else if let Some(info) = &self.connected {
                        let label = info.label.clone();
                        self.push_notice(Level::Info, format!("Disconnected from {label}."));
                    }
                    self.connected = None;
                    self.calibration.active.clear();
                    if matches!(self.recording, RecordingState::Recording { .. }) {
                        self.recording = RecordingState::Idle;
                    }
                }
                Event::Seeked { t_s, epoch } => {
                    self.seek_epoch = epoch;
                    self.store.clear_history();
                    self.store.latest_t_s = t_s;
                    self.ended = false;
                }
                Event::Duration { duration_s } => {
                    if let Some(info) = &mut self.connected {
                        info.duration_s = Some(duration_s);
                    }
                }
                Event::EndOfStream => {
                    self.ended = true;
                    self.push_notice(Level::Info, "End of the recording reached.");
                }
                Event::Recording(state) => {
                    if let RecordingState::Finished { path, bytes } = &state {
                        let text = format!("Recording saved: {} ({bytes} bytes).", path.display());
                        self.push_notice(Level::Info, text);
                        self.record_path = default_record_path();
                    }
                    self.recording = state;
                }
                Event::Calibration(state) => self.calibration.state = state,
                Event::ActiveCalibration(lines) => self.calibration.active = lines,
                Event::Notice(n) => self.push_notice(n.level, n.text),
                Event::OpenFailed(text) => {
                    self.source_error = Some(text.clone());
                    self.push_notice(Level::Error, text);
                }
                Event::Opening(o) => self.opening = o,
            }
        }
        while let Some(batch) = self.backend.try_batch() {
            if batch.seek_epoch < self.seek_epoch {
                // Sent before the latest seek: the old position.
                continue;
            }
            self.store.ingest(batch);
        }
    }

    /// Draws one frame into `ui` (the root ui of the window); also what the tests drive.
    pub fn ui(&mut self, ui: &mut Ui, cpu_ms: Option<f64>) {
        let started = Instant::now();
        let _ = self.ctx_slot.set(ui.ctx().clone());
        self.drain();
        let dt_s = f64::from(ui.input(|i| i.unstable_dt));
        self.frame_stats.cpu_ms = cpu_ms;

        egui::Panel::top("connect").show(ui, |ui| self.connect_ui(ui));
        egui::Panel::bottom("status").show(ui, |ui| self.status_ui(ui));
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.controls_ui(ui));
            });
        egui::Panel::right("chain")
            .resizable(true)
            .default_size(380.0)
            .show(ui, |ui| self.chain_ui(ui));
        egui::CentralPanel::default().show(ui, |ui| {
            self.notices_ui(ui);
            self.plots_ui(ui);
        });

        if self.connected.is_some() && !self.playback.paused && !self.ended {
            // Live data: keep drawing at the display rate.
            ui.ctx().request_repaint();
        } else {
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(250));
        }
        self.frame_stats
            .record(started.elapsed().as_secs_f64() * 1000.0, dt_s);
    }

    fn connect_ui(&mut self, ui: &mut Ui) {
        ui.horizontal_wrapped(|ui| {
            ui.strong("Source");
            let label = ui.label("kind");
            egui::ComboBox::from_id_salt("source kind")
                .selected_text(self.form.kind.label())
                .show_ui(ui, |ui| {
                    for k in [
                        SourceKind::Serial,
                        SourceKind::Can,
                        SourceKind::Sim,
                        SourceKind::Replay,
                    ] {
                        ui.selectable_value(&mut self.form.kind, k, k.label());
                    }
                })
                .response
                .labelled_by(label.id);
            match self.form.kind {
                SourceKind::Serial => {
                    let label = ui.label("port");
                    egui::ComboBox::from_id_salt("serial port")
                        .selected_text(if self.form.serial_path.is_empty() {
                            "choose…".to_string()
                        } else {
                            self.form.serial_path.clone()
                        })
                        .show_ui(ui, |ui| {
                            if self.form.ports.is_empty() {
                                ui.label("no ports found");
                            }
                            for p in self.form.ports.clone() {
                                ui.selectable_value(&mut self.form.serial_path, p.clone(), p);
                            }
                        })
                        .response
                        .labelled_by(label.id);
                    if ui.button("Refresh ports").clicked() {
                        match crate::sources::serial_ports() {
                            Ok(ports) => self.form.ports = ports,
                            Err(e) => self.push_notice(Level::Error, e),
                        }
                    }
                    let label = ui.label("path");
                    ui.add(
                        egui::TextEdit::singleline(&mut self.form.serial_path).desired_width(140.0),
                    )
                    .labelled_by(label.id);
                    let label = ui.label("baud");
                    ui.add(egui::DragValue::new(&mut self.form.baud).range(1200..=4_000_000))
                        .labelled_by(label.id);
                }
                SourceKind::Can => {
                    let label = ui.label("interface");
                    ui.add(
                        egui::TextEdit::singleline(&mut self.form.can_iface).desired_width(80.0),
                    )
                    .labelled_by(label.id);
                }
                SourceKind::Sim => {
                    let label = ui.label("scenario");
                    egui::ComboBox::from_id_salt("sim scenario")
                        .selected_text(self.form.scenario.clone())
                        .show_ui(ui, |ui| {
                            for s in self.form.scenarios.clone() {
                                ui.selectable_value(&mut self.form.scenario, s.clone(), s);
                            }
                        })
                        .response
                        .labelled_by(label.id);
                    let label = ui.label("seed");
                    ui.add(egui::DragValue::new(&mut self.form.seed))
                        .labelled_by(label.id);
                }
                SourceKind::Replay => {
                    let label = ui.label("file");
                    ui.add(
                        egui::TextEdit::singleline(&mut self.form.replay_path).desired_width(260.0),
                    )
                    .labelled_by(label.id);
                }
            }
            ui.separator();
            let label = ui.label("chain");
            ui.add(
                egui::TextEdit::singleline(&mut self.form.chain_path)
                    .hint_text("chain.toml (optional)")
                    .desired_width(150.0),
            )
            .labelled_by(label.id);
            let label = ui.label("calibration");
            ui.add(
                egui::TextEdit::singleline(&mut self.form.calibration_path)
                    .hint_text("optional")
                    .desired_width(100.0),
            )
            .labelled_by(label.id);
            ui.checkbox(&mut self.form.mag_heading, "mag heading")
                .on_hover_text(
                    "Spherical joints: the rotation about the vertical from the two sensors' \
                     magnetometers too. Only for calibrated magnetometers in an undisturbed \
                     field (applies at the next connect).",
                );
            ui.separator();
            if self.connected.is_some() {
                if ui.button("Disconnect").clicked() {
                    self.backend.send(Command::Disconnect);
                }
            } else if self.opening.is_some() {
                if ui
                    .button("Stop")
                    .on_hover_text("Stop opening this source.")
                    .clicked()
                {
                    self.backend.send(Command::Disconnect);
                }
            } else if ui.button("Connect").clicked() {
                let req = self.form.request();
                self.backend.send(Command::Connect(req));
            }
        });
    }

    fn status_ui(&mut self, ui: &mut Ui) {
        ui.horizontal(|ui| {
            match (&self.connected, &self.opening) {
                (Some(info), _) => {
                    ui.label(format!("connected: {}", info.label));
                }
                (None, Some(o)) => {
                    let text = format!("{}: {:.1} s of the recording read", o.what, o.stream_s);
                    match o.fraction {
                        Some(f) => ui.add(
                            egui::ProgressBar::new(f)
                                .desired_width(260.0)
                                .show_percentage(),
                        ),
                        None => ui.spinner(),
                    };
                    ui.label(text);
                }
                (None, None) => {
                    ui.label("not connected");
                }
            }
            ui.separator();
            ui.label(format!("t = {:.2} s", self.store.latest_t_s));
            ui.separator();
            ui.label(format!("samples: {}", self.store.samples_received));
            ui.separator();
            let s = &self.frame_stats;
            let fps = if s.interval_ms > 0.0 {
                1000.0 / s.interval_ms
            } else {
                0.0
            };
            let cpu = s
                .cpu_ms
                .map(|c| format!(", cpu {c:.1} ms"))
                .unwrap_or_default();
            ui.label(format!(
                "frame: build {:.1} ms (worst {:.1}){cpu} · {fps:.0} fps",
                s.build_ms, s.worst_ms
            ));
            ui.separator();
            ui.label(format!(
                "history {}/{}",
                self.store.total_len(),
                self.store.total_capacity()
            ));
        });
    }

    fn controls_ui(&mut self, ui: &mut Ui) {
        self.playback_ui(ui);
        ui.separator();
        self.recording_ui(ui);
        ui.separator();
        self.calibration_ui(ui);
        ui.separator();
        self.health_ui(ui);
    }

    fn playback_ui(&mut self, ui: &mut Ui) {
        ui.heading("Playback");
        let Some(info) = self.connected.clone() else {
            ui.label("Connect a source first.");
            return;
        };
        if !info.paced {
            ui.label("Live source: runs at the hardware's pace.");
            return;
        }
        ui.horizontal(|ui| {
            let label = if self.playback.paused {
                "Resume"
            } else {
                "Pause"
            };
            if ui.button(label).clicked() {
                self.playback.paused = !self.playback.paused;
                self.backend.send(Command::SetPaused(self.playback.paused));
            }
            if ui.checkbox(&mut self.playback.max, "full speed").changed() {
                let speed = if self.playback.max {
                    Speed::Max
                } else {
                    Speed::Factor(self.playback.factor)
                };
                self.backend.send(Command::SetSpeed(speed));
            }
        });
        let slider = egui::Slider::new(&mut self.playback.factor, 1.0..=100.0)
            .logarithmic(true)
            .text("× real time");
        if ui.add_enabled(!self.playback.max, slider).changed() {
            self.backend
                .send(Command::SetSpeed(Speed::Factor(self.playback.factor)));
        }
        if !info.seekable {
            return;
        }
        let Some(duration_s) = info.duration_s else {
            ui.label("position: finding the length of the recording…");
            return;
        };
        if !ui.input(|i| i.pointer.any_down()) {
            self.playback.seek_s = self.store.latest_t_s.clamp(0.0, duration_s);
        }
        let r = ui
            .add(egui::Slider::new(&mut self.playback.seek_s, 0.0..=duration_s).text("position s"));
        if r.drag_stopped() || (r.changed() && !r.dragged()) {
            self.backend.send(Command::Seek(self.playback.seek_s));
        }
        ui.label(
            RichText::new(
                "Seeking back re-runs the stream from its start at full speed (orientations are \
                 integrated), so it takes a moment in a long recording.",
            )
            .small()
            .weak(),
        );
    }

    fn recording_ui(&mut self, ui: &mut Ui) {
        ui.heading("Recording (MCAP)");
        match self.recording.clone() {
            RecordingState::Recording { path } => {
                ui.colored_label(
                    Color32::from_rgb(230, 70, 70),
                    format!("REC  recording to {}", path.display()),
                );
                if ui.button("Stop recording").clicked() {
                    self.backend.send(Command::StopRecording);
                }
            }
            state => {
                ui.horizontal(|ui| {
                    let label = ui.label("file");
                    ui.add(egui::TextEdit::singleline(&mut self.record_path).desired_width(180.0))
                        .labelled_by(label.id);
                });
                let can = self.connected.is_some() && !self.record_path.trim().is_empty();
                if ui
                    .add_enabled(can, egui::Button::new("Start recording"))
                    .clicked()
                {
                    self.backend.send(Command::StartRecording(PathBuf::from(
                        self.record_path.trim(),
                    )));
                }
                if let RecordingState::Finished { path, bytes } = state {
                    ui.label(format!("last: {} — {bytes} bytes", path.display()));
                }
            }
        }
    }

    fn calibration_ui(&mut self, ui: &mut Ui) {
        ui.heading("Calibration");
        let connected = self.connected.clone();
        if connected.is_some() {
            if self.calibration.active.is_empty() {
                ui.label(RichText::new("Active in this session: none (defaults)").small());
            } else {
                ui.label(
                    RichText::new("Active in this session:")
                        .small()
                        .color(Color32::from_rgb(90, 200, 90)),
                );
                for line in &self.calibration.active {
                    ui.label(RichText::new(line).small().monospace());
                }
            }
        }
        let state = self.calibration.state.clone();
        match state {
            CalibrationState::Collecting { kind, collected_s } => {
                match kind {
                    CalibrationKind::BiasAtRest { duration_s } => {
                        ui.label(RichText::new("Keep every module perfectly still.").strong());
                        ui.add(
                            egui::ProgressBar::new(
                                (collected_s / duration_s).clamp(0.0, 1.0) as f32
                            )
                            .text(format!("{collected_s:.1} / {duration_s:.1} s at rest")),
                        );
                    }
                    CalibrationKind::AxisFromMove {
                        module,
                        true_angle_deg,
                    } => {
                        ui.label(
                            RichText::new(format!(
                                "Rotate module {module} about ONE axis by exactly {true_angle_deg:.0}°, \
                                 hold it there, then press Finish."
                            ))
                            .strong(),
                        );
                        ui.label(format!("collected {collected_s:.1} s"));
                        if ui.button("Finish").clicked() {
                            self.backend.send(Command::CalibrationFinish);
                        }
                    }
                    CalibrationKind::Magnetometer => {
                        ui.label(
                            RichText::new(
                                "Turn every module through as many orientations as you can \
                                 (slow figure eights, upside down too), away from iron and \
                                 magnets, then press Finish.",
                            )
                            .strong(),
                        );
                        ui.label(format!("collected {collected_s:.1} s"));
                        if ui.button("Finish").clicked() {
                            self.backend.send(Command::CalibrationFinish);
                        }
                    }
                }
                if ui.button("Cancel calibration").clicked() {
                    self.backend.send(Command::CalibrationCancel);
                }
                return;
            }
            CalibrationState::Done { summary, .. } => {
                ui.label(
                    RichText::new("Calibration applied:").color(Color32::from_rgb(90, 200, 90)),
                );
                for line in summary {
                    ui.monospace(line);
                }
            }
            CalibrationState::Failed { reason } => {
                ui.colored_label(
                    Color32::from_rgb(230, 90, 90),
                    format!("Calibration failed: {reason}"),
                );
            }
            CalibrationState::Idle => {}
        }
        ui.horizontal(|ui| {
            let c = &mut self.calibration.choice;
            ui.selectable_value(c, CalibrationChoice::Bias, "Bias at rest");
            ui.selectable_value(c, CalibrationChoice::Axis, "Axis from a move");
            ui.selectable_value(c, CalibrationChoice::Magnetometer, "Magnetometer");
        });
        if self.calibration.choice == CalibrationChoice::Magnetometer {
            ui.label(
                "Press Start, turn every module every way for half a minute or more, then press \
                 Finish. Hard iron needs the field seen over a wide cap of directions, soft iron \
                 about a hemisphere; a fit the readings do not support is refused.",
            );
        } else if self.calibration.choice == CalibrationChoice::Axis {
            ui.label(
                "1. Hold the module still. 2. Press Start. 3. Turn it about a single axis by the \
                 angle below (e.g. against a square). 4. Press Finish.",
            );
            let modules = connected
                .as_ref()
                .map(|i| i.modules.clone())
                .unwrap_or_default();
            ui.horizontal(|ui| {
                let label = ui.label("module");
                egui::ComboBox::from_id_salt("axis calibration module")
                    .selected_text(format!("{}", self.calibration.module))
                    .show_ui(ui, |ui| {
                        for m in modules {
                            ui.selectable_value(&mut self.calibration.module, m, format!("{m}"));
                        }
                    })
                    .response
                    .labelled_by(label.id);
            });
            ui.add(
                egui::Slider::new(&mut self.calibration.angle_deg, 10.0..=180.0)
                    .text("true angle °"),
            );
        } else {
            ui.label("Put every module down so nothing moves, then press Start.");
            ui.add(egui::Slider::new(&mut self.calibration.rest_s, 1.0..=30.0).text("rest s"));
        }
        ui.horizontal(|ui| {
            let label = ui.label("save to");
            ui.add(
                egui::TextEdit::singleline(&mut self.calibration.save_path).desired_width(200.0),
            )
            .labelled_by(label.id);
        });
        if ui
            .add_enabled(connected.is_some(), egui::Button::new("Start calibration"))
            .clicked()
        {
            let kind = match self.calibration.choice {
                CalibrationChoice::Axis => CalibrationKind::AxisFromMove {
                    module: self.calibration.module,
                    true_angle_deg: self.calibration.angle_deg,
                },
                CalibrationChoice::Bias => CalibrationKind::BiasAtRest {
                    duration_s: self.calibration.rest_s,
                },
                CalibrationChoice::Magnetometer => CalibrationKind::Magnetometer,
            };
            let save_to = PathBuf::from(self.calibration.save_path.trim());
            self.backend.send(Command::CalibrationStart(kind, save_to));
        }
    }

    fn health_ui(&mut self, ui: &mut Ui) {
        ui.heading("Link health");
        let h = &self.store.health;
        ui.label(format!(
            "CRC errors {} · decode errors {} · received {}",
            h.crc_errors, h.decode_errors, h.bytes
        ));
        egui::Grid::new("health")
            .striped(true)
            .num_columns(4)
            .show(ui, |ui| {
                ui.strong("module");
                ui.strong("frames/s");
                ui.strong("frames");
                ui.strong("drops");
                ui.end_row();
                for m in &h.modules {
                    ui.label(format!("{} {}", m.module, m.name));
                    ui.label(format!("{:.0}", m.frames_per_s));
                    ui.label(m.frames.to_string());
                    let drops = RichText::new(m.drops.to_string());
                    ui.label(if m.drops > 0 {
                        drops.color(Color32::from_rgb(230, 160, 60))
                    } else {
                        drops
                    });
                    ui.end_row();
                }
            });
    }

    fn notices_ui(&mut self, ui: &mut Ui) {
        let mut dismiss = None;
        for (i, n) in self.notices.iter().enumerate().rev().take(4) {
            let (color, tag) = match n.level {
                Level::Info => (Color32::from_rgb(120, 170, 230), "info"),
                Level::Warning => (Color32::from_rgb(230, 170, 60), "warning"),
                Level::Error => (Color32::from_rgb(235, 80, 80), "error"),
            };
            // Wrapped within the panel: a long message is read whole and never widens it.
            ui.horizontal_top(|ui| {
                if ui.small_button("x").on_hover_text("dismiss").clicked() {
                    dismiss = Some(i);
                }
                ui.add(
                    egui::Label::new(RichText::new(format!("{tag}: {}", n.text)).color(color))
                        .wrap(),
                );
            });
        }
        if let Some(i) = dismiss {
            self.notices.remove(i);
        }
    }

    fn plots_ui(&mut self, ui: &mut Ui) {
        let active = self.store.active_modules();
        ui.horizontal(|ui| {
            ui.strong("Module");
            ui.selectable_value(&mut self.selection, ModuleSelection::All, "all");
            for m in &active {
                ui.selectable_value(
                    &mut self.selection,
                    ModuleSelection::One(*m),
                    format!("{m}"),
                );
            }
            ui.separator();
            ui.add(egui::Slider::new(&mut self.window_s, 1.0..=20.0).text("window s"));
        });
        if active.is_empty() {
            ui.label("No data yet.");
            return;
        }
        let t_end = self.store.latest_t_s;
        let t_start = t_end - self.window_s;
        match self.selection {
            ModuleSelection::All => {
                let h = ui.available_height().max(200.0);
                let lines: Vec<(String, Vec<PlotPoint>)> = active
                    .iter()
                    .map(|m| {
                        let pts = series(&self.store.modules[usize::from(*m)], t_start, 300, |f| {
                            let g = f.gyr_rad_s;
                            (g.iter()
                                .filter(|v| v.is_finite())
                                .map(|v| v * v)
                                .sum::<f32>())
                            .sqrt()
                            .to_degrees()
                        });
                        (format!("module {m}"), pts)
                    })
                    .collect();
                time_plot(
                    ui,
                    "overview",
                    "|rate| °/s (filtered), every module",
                    h,
                    t_start,
                    t_end,
                    lines,
                );
            }
            ModuleSelection::One(m) => {
                let ring = &self.store.modules[usize::from(m)];
                let h = ((ui.available_height() - 40.0) / 4.0).max(90.0);
                let axes = ["x", "y", "z"];
                let mut acc = Vec::new();
                let mut gyr = Vec::new();
                let mut bias = Vec::new();
                for (i, a) in axes.iter().enumerate() {
                    acc.push((
                        format!("raw {a}"),
                        series(ring, t_start, DETAIL_POINTS, |f| f.raw_acc_m_s2[i]),
                    ));
                    acc.push((
                        format!("filtered {a}"),
                        series(ring, t_start, DETAIL_POINTS, |f| f.acc_m_s2[i]),
                    ));
                    gyr.push((
                        format!("raw {a}"),
                        series(ring, t_start, DETAIL_POINTS, |f| {
                            f.raw_gyr_rad_s[i].to_degrees()
                        }),
                    ));
                    gyr.push((
                        format!("filtered {a}"),
                        series(ring, t_start, DETAIL_POINTS, |f| {
                            f.gyr_rad_s[i].to_degrees()
                        }),
                    ));
                    bias.push((
                        format!("bias {a}"),
                        series(ring, t_start, DETAIL_POINTS, |f| {
                            f.gyr_bias_rad_s[i].to_degrees()
                        }),
                    ));
                }
                let rest = vec![(
                    "at rest".to_string(),
                    series(ring, t_start, DETAIL_POINTS, |f| {
                        if f.at_rest { 1.0 } else { 0.0 }
                    }),
                )];
                time_plot(ui, "acc", "acceleration m/s²", h, t_start, t_end, acc);
                time_plot(ui, "gyr", "rate °/s", h, t_start, t_end, gyr);
                time_plot(ui, "bias", "gyro bias °/s", h, t_start, t_end, bias);
                time_plot(ui, "rest", "rest flag", h * 0.6, t_start, t_end, rest);
            }
        }
    }

    fn chain_ui(&mut self, ui: &mut Ui) {
        ui.horizontal(|ui| {
            ui.heading("Chain pose");
            ui.checkbox(&mut self.auto_fit, "auto fit");
        });
        let w = ui.available_width();
        let size = egui::vec2(w, (w * 0.9).min(ui.available_height() * 0.55));
        if self.auto_fit {
            if let Some(p) = &self.store.pose {
                let rect = egui::Rect::from_min_size(egui::Pos2::ZERO, size);
                let (segments, triad_m, _) = view3d::layout(p);
                let mut pts: Vec<[f32; 3]> = segments.iter().flat_map(|s| [s.0, s.1]).collect();
                // Leave room for the triads.
                if let Some(first) = pts.first().copied() {
                    pts.push([first[0] - triad_m, first[1] - triad_m, first[2] + triad_m]);
                }
                self.camera.fit(rect, &pts);
            }
        }
        if view3d::chain_view_ui(ui, &mut self.camera, self.store.pose.as_ref(), size) {
            self.auto_fit = false;
        }
        ui.separator();
        ui.heading("Joint angles");
        if self.store.joints.is_empty() {
            ui.label("No chain loaded: load a chain file to see joint angles.");
            return;
        }
        let t_end = self.store.latest_t_s;
        let t_start = t_end - self.window_s;
        let mut lines = Vec::new();
        for j in &self.store.joints {
            let names: &[&str] = match j.kind {
                JointKind::Hinge => &["angle"],
                JointKind::Spherical => &["roll", "pitch", "yaw"],
            };
            for (k, n) in names.iter().enumerate() {
                let label = if names.len() == 1 {
                    j.name.clone()
                } else {
                    format!("{}.{n}", j.name)
                };
                let pts = ring_series(
                    &j.samples,
                    t_start,
                    JOINT_POINTS,
                    |(t, _)| *t,
                    |(_, a)| f64::from(a[k].to_degrees()),
                );
                lines.push((label, pts));
            }
        }
        // Latest values under the plot; a joint without a value says why.
        let latest: Vec<String> = self
            .store
            .joints
            .iter()
            .map(|j| match (j.samples.last(), j.kind) {
                (Some((_, a)), JointKind::Hinge) if a[0].is_finite() => {
                    format!("{}: {:.1}°", j.name, a[0].to_degrees())
                }
                (Some((_, a)), JointKind::Spherical) if a.iter().all(|v| v.is_finite()) => format!(
                    "{}: roll {:.1}° pitch {:.1}° yaw {:.1}°",
                    j.name,
                    a[0].to_degrees(),
                    a[1].to_degrees(),
                    a[2].to_degrees()
                ),
                (Some(_), JointKind::Hinge) => {
                    format!(
                        "{}: no angle (hinge axis unknown: declare it or calibrate it)",
                        j.name
                    )
                }
                (Some(_), JointKind::Spherical) => format!("{}: no angle yet", j.name),
                (None, _) => format!("{}: no data yet", j.name),
            })
            .collect();
        let h = (ui.available_height() - 16.0 * latest.len() as f32 - 24.0).max(120.0);
        time_plot(ui, "joints", "joint angle °", h, t_start, t_end, lines);
        for line in latest {
            ui.label(RichText::new(line).small());
        }
    }
}

/// Points of one quantity from a module ring, from `t_start` on, thinned to at most `max_points`.
fn series(
    ring: &crate::store::Ring<ModuleFrame>,
    t_start: f64,
    max_points: usize,
    value: impl Fn(&ModuleFrame) -> f32,
) -> Vec<PlotPoint> {
    ring_series(
        ring,
        t_start,
        max_points,
        |f| f.t_s,
        |f| f64::from(value(f)),
    )
}

/// Points from a time-ordered ring, from `t_start` on, evenly thinned to at most `max_points`;
/// non-finite values are left out.
fn ring_series<T>(
    ring: &crate::store::Ring<T>,
    t_start: f64,
    max_points: usize,
    time_s: impl Fn(&T) -> f64,
    value: impl Fn(&T) -> f64,
) -> Vec<PlotPoint> {
    let first = ring.partition_point(|it| time_s(it) < t_start);
    let n = ring.len() - first;
    let stride = n.div_ceil(max_points.max(1)).max(1);
    ring.iter_from(first)
        .step_by(stride)
        .map(|it| PlotPoint::new(time_s(it), value(it)))
        .filter(|p| p.y.is_finite())
        .collect()
}

fn time_plot(
    ui: &mut Ui,
    id: &str,
    title: &str,
    height: f32,
    t_start: f64,
    t_end: f64,
    lines: Vec<(String, Vec<PlotPoint>)>,
) {
    ui.label(RichText::new(title).small());
    Plot::new(id)
        .height(height)
        .legend(Legend::default())
        .allow_scroll(false)
        .auto_bounds([false, true])
        .x_axis_label("t s")
        .show(ui, |plot_ui| {
            plot_ui.set_plot_bounds_x(t_start..=t_end.max(t_start + 1e-3));
            for (name, pts) in lines {
                plot_ui.line(Line::new(name, PlotPoints::Owned(pts)));
            }
        });
}

fn unix_secs() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// A file name for a new recording in the current directory, unique by time.
pub fn default_record_path() -> String {
    format!("imu-gui-{}.mcap", unix_secs())
}

impl eframe::App for GuiApp {
    /// Runs before every frame and also while the window is hidden (the worker requests
    /// repaints), so the worker's channels are drained even when nothing is drawn.
    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        let _ = self.ctx_slot.set(ctx.clone());
        self.drain();
    }

    fn ui(&mut self, ui: &mut Ui, frame: &mut eframe::Frame) {
        let cpu_ms = frame.info().cpu_usage.map(|s| f64::from(s) * 1000.0);
        GuiApp::ui(self, ui, cpu_ms);
    }
}
