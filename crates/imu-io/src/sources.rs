//! Where data comes from: files (imu-csv, MCAP, serial capture `.bin`, candump `.log`) and live
//! sources (serial port, SocketCAN, the simulator). Every source is pulled with
//! [`Source::next_event`], which never blocks longer than its `timeout`, so a GUI worker thread
//! or the CLI's record loop can interleave it with other work (Ctrl-C, stats, stop buttons).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use imu_core::ImuSample;

use crate::candump::{CanFrame, CandumpReader};
use crate::error::{Error, PortErrorKind, Result, io_err};
use crate::imu_csv::{CsvLayout, CsvRow, FileProgress, ImuCsvReader, open_counted};
use crate::mcap_io::{ENCODING_CAN, ENCODING_SERIAL, McapItem, McapReader, decode_can};

/// One unit of input.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    /// Serial bytes exactly as read. `t_ns`: receive time on the recording's timeline, when the
    /// source knows it (live ports, MCAP); `None` for `.bin` captures (no timing).
    SerialBytes {
        /// Receive time, ns, if known.
        t_ns: Option<u64>,
        /// The bytes.
        bytes: Vec<u8>,
    },
    /// One CAN frame (`frame.t_us` = receive time, µs).
    Can(CanFrame),
    /// One imu-csv row (SI samples and ground truth).
    CsvRow(CsvRow),
    /// One SI sample of a named sensor (MCAP files without raw channels).
    Sample {
        /// Sensor name.
        sensor: String,
        /// The sample.
        sample: ImuSample,
    },
    /// Ground truth recorded beside the samples (MCAP files written by `imu-cli simulate`).
    GroundTruth(GroundTruth),
    /// Nothing arrived within the timeout (live sources only).
    Idle,
}

/// Ground truth of an MCAP recording, on the samples' timeline (`t_us`: the time of the sample
/// it belongs to, µs, as the session's samples are timed).
#[derive(Debug, Clone, PartialEq)]
pub enum GroundTruth {
    /// `/orientation/ground_truth/<sensor>`: the true sensor → world orientation
    /// (`[w, x, y, z]`, Hamilton) of `sensor` at `t_us`.
    Orientation {
        /// Sensor name.
        sensor: String,
        /// Sample time, µs.
        t_us: u64,
        /// Unit quaternion `[w, x, y, z]`.
        quat_wxyz: [f32; 4],
        /// Whether the trajectory is in a movement phase (imu-csv's `gt.movement`), if said.
        movement: Option<bool>,
    },
    /// `/joints/ground_truth`: true joint angles at `t_us`, by name, as imu-csv's
    /// `gt.<name>.angle` columns name them (a hinge, or `<joint>_x`/`_y`/`_z` for a spherical
    /// joint's roll, pitch and yaw), rad.
    Joints {
        /// Sample time, µs.
        t_us: u64,
        /// `(name, angle_rad)` per joint.
        angles_rad: Vec<(String, f32)>,
        /// As in `Orientation`.
        movement: Option<bool>,
    },
}

/// The [`GroundTruth`] of one message `v` on `topic`, or what is wrong with it. A joint entry
/// gives its `angle_rad` (a hinge; `null` = no value), or its `roll_rad`, `pitch_rad` and
/// `yaw_rad` (a spherical joint), which become `<name>_x`, `_y` and `_z` as imu-csv names a
/// spherical joint's components.
fn parse_ground_truth(
    topic: &str,
    log_time_ns: u64,
    v: &serde_json::Value,
) -> std::result::Result<GroundTruth, String> {
    let t_us = v["t_us"].as_u64().unwrap_or(log_time_ns / 1000);
    let movement = v["movement"].as_bool();
    if let Some(sensor) = topic.strip_prefix(TOPIC_GT_ORIENTATION_PREFIX) {
        let not_quat = || "`quat_wxyz` is not an array of 4 numbers".to_string();
        let q = v["quat_wxyz"]
            .as_array()
            .filter(|a| a.len() == 4)
            .ok_or_else(not_quat)?;
        let mut quat_wxyz = [0.0f32; 4];
        for (dst, x) in quat_wxyz.iter_mut().zip(q) {
            *dst = x.as_f64().ok_or_else(not_quat)? as f32;
        }
        return Ok(GroundTruth::Orientation {
            sensor: sensor.to_string(),
            t_us,
            quat_wxyz,
            movement,
        });
    }
    let joints = v["joints"]
        .as_array()
        .ok_or_else(|| "`joints` is not an array".to_string())?;
    let mut angles_rad = Vec::with_capacity(joints.len());
    for (k, j) in joints.iter().enumerate() {
        let name = j["name"]
            .as_str()
            .ok_or_else(|| format!("joint {k} has no `name`"))?;
        let value = |key: &str| -> std::result::Result<Option<f32>, String> {
            match &j[key] {
                serde_json::Value::Null => Ok(None),
                x => x
                    .as_f64()
                    .map(|f| Some(f as f32))
                    .ok_or_else(|| format!("joint {name}: `{key}` is not a number")),
            }
        };
        if j["kind"].as_str() == Some("spherical") {
            for (suffix, key) in [("x", "roll_rad"), ("y", "pitch_rad"), ("z", "yaw_rad")] {
                if let Some(a) = value(key)? {
                    angles_rad.push((format!("{name}_{suffix}"), a));
                }
            }
        } else if let Some(a) = value("angle_rad")? {
            angles_rad.push((name.to_string(), a));
        }
    }
    Ok(GroundTruth::Joints {
        t_us,
        angles_rad,
        movement,
    })
}

/// Topic prefix of the orientation ground truth in MCAP files.
pub const TOPIC_GT_ORIENTATION_PREFIX: &str = "/orientation/ground_truth/";
/// Topic of the joint-angle ground truth in MCAP files.
pub const TOPIC_GT_JOINTS: &str = "/joints/ground_truth";

/// What a source is, for metadata and messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceInfo {
    /// `serial`, `can`, `sim`, `imu-csv`, `mcap`, `serial-capture`, `candump`.
    pub kind: &'static str,
    /// Path, port, interface or scenario name.
    pub name: String,
    /// Settings worth recording (baud rate, seed, ...).
    pub settings: BTreeMap<String, String>,
}

/// A pull-based source of [`SourceEvent`]s. `Ok(None)` = end of stream.
pub trait Source: Send {
    /// What this source is.
    fn info(&self) -> SourceInfo;
    /// The next event, waiting at most `timeout` (files never wait).
    fn next_event(&mut self, timeout: Duration) -> Result<Option<SourceEvent>>;
    /// imu-csv only: the header layout (sensor names, ground truth columns).
    fn csv_layout(&self) -> Option<&CsvLayout> {
        None
    }
    /// Metadata records seen so far (MCAP: `chain`, `calibration`, `imu-chain`).
    fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &[]
    }
    /// Bytes of the file read so far and its length, when known (for progress bars; the
    /// file's own bytes, compressed ones for gzip). Live sources: `(0, None)`.
    fn progress(&self) -> (u64, Option<u64>) {
        (0, None)
    }
}

impl std::fmt::Debug for dyn Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Source")
            .field("info", &self.info())
            .finish()
    }
}

/// Input file kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// imu-csv (`.csv`, `.csv.gz`).
    ImuCsv,
    /// MCAP (`.mcap`).
    Mcap,
    /// Raw serial capture (`.bin`).
    SerialCapture,
    /// candump log (`.log`, `.log.gz`).
    Candump,
}

/// Guesses the kind from the name, then from the content (MCAP magic, gzip, candump `(`).
pub fn detect_kind(path: &Path) -> Result<FileKind> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let stem = name.strip_suffix(".gz").unwrap_or(&name);
    if stem.ends_with(".csv") {
        return Ok(FileKind::ImuCsv);
    }
    if stem.ends_with(".mcap") {
        return Ok(FileKind::Mcap);
    }
    if stem.ends_with(".bin") {
        return Ok(FileKind::SerialCapture);
    }
    if stem.ends_with(".log") || stem.ends_with(".candump") {
        return Ok(FileKind::Candump);
    }
    let mut head = [0u8; 8];
    let mut f = std::fs::File::open(path).map_err(|e| io_err(path, "open", e))?;
    let n = f.read(&mut head).map_err(|e| io_err(path, "read", e))?;
    if n >= 5 && &head[..5] == b"\x89MCAP" {
        return Ok(FileKind::Mcap);
    }
    if n >= 1 && head[0] == b'(' {
        return Ok(FileKind::Candump);
    }
    if n >= 1 && (head[0] == b'#' || head[0] == b't' || head[..2] == [0x1f, 0x8b]) {
        return Ok(FileKind::ImuCsv);
    }
    Err(Error::Input {
        path: path.to_path_buf(),
        message: "unknown file type (expected .csv, .csv.gz, .mcap, .bin or .log)".into(),
    })
}

/// Opens any supported file as a source.
pub fn open_file(path: &Path) -> Result<Box<dyn Source>> {
    Ok(match detect_kind(path)? {
        FileKind::ImuCsv => Box::new(CsvSource::open(path)?),
        FileKind::Mcap => Box::new(McapSource::open(path)?),
        FileKind::SerialCapture => Box::new(CaptureSource::open(path)?),
        FileKind::Candump => Box::new(CandumpSource::open(path)?),
    })
}

/// Whether `a` and `b` name one existing file (the same path, or links to it): an output that
/// is the recording being read would destroy it.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => {
            #[cfg(unix)]
            {
                use std::os::unix::fs::MetadataExt;
                x.dev() == y.dev() && x.ino() == y.ino()
            }
            #[cfg(not(unix))]
            {
                let _ = (x, y);
                std::fs::canonicalize(a).ok() == std::fs::canonicalize(b).ok()
            }
        }
        _ => false,
    }
}

fn file_len(path: &Path) -> Option<u64> {
    std::fs::metadata(path).ok().map(|m| m.len())
}

/// imu-csv file.
#[derive(Debug)]
pub struct CsvSource {
    reader: ImuCsvReader,
    layout: CsvLayout,
    file: FileProgress,
}

impl CsvSource {
    /// Opens `path` (plain or gzip) and reads its header.
    pub fn open(path: &Path) -> Result<Self> {
        let (input, file) = open_counted(path)?;
        let reader = ImuCsvReader::from_reader(path, input)?;
        let layout = reader.layout().clone();
        Ok(Self {
            reader,
            layout,
            file,
        })
    }

    /// The `# key: value` metadata.
    pub fn csv_metadata(&self) -> &crate::imu_csv::CsvMetadata {
        self.reader.metadata()
    }
}

impl Source for CsvSource {
    fn info(&self) -> SourceInfo {
        let mut settings = BTreeMap::new();
        if let Some(r) = self.reader.metadata().rate_hz {
            settings.insert("rate_hz".into(), r.to_string());
        }
        SourceInfo {
            kind: "imu-csv",
            name: self.reader.path().display().to_string(),
            settings,
        }
    }

    fn next_event(&mut self, _timeout: Duration) -> Result<Option<SourceEvent>> {
        let mut row = self.reader.new_row();
        Ok(if self.reader.read_row(&mut row)? {
            Some(SourceEvent::CsvRow(row))
        } else {
            None
        })
    }

    fn csv_layout(&self) -> Option<&CsvLayout> {
        Some(&self.layout)
    }

    fn progress(&self) -> (u64, Option<u64>) {
        self.file.get()
    }
}

/// Raw serial capture: the bytes a port delivered, nothing else.
pub struct CaptureSource {
    path: PathBuf,
    input: Box<dyn std::io::BufRead + Send>,
    consumed: u64,
    file: FileProgress,
}

impl std::fmt::Debug for CaptureSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureSource")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl CaptureSource {
    /// Opens a capture (plain or gzip).
    pub fn open(path: &Path) -> Result<Self> {
        let (input, file) = open_counted(path)?;
        Ok(Self {
            path: path.to_path_buf(),
            input,
            consumed: 0,
            file,
        })
    }
}

impl Source for CaptureSource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            kind: "serial-capture",
            name: self.path.display().to_string(),
            settings: BTreeMap::new(),
        }
    }

    fn next_event(&mut self, _timeout: Duration) -> Result<Option<SourceEvent>> {
        let mut buf = vec![0u8; 4096];
        let n = loop {
            match self.input.read(&mut buf) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(Error::ReadAt {
                        path: self.path.clone(),
                        line: None,
                        byte_offset: Some(self.consumed),
                        source,
                    });
                }
            }
        };
        if n == 0 {
            return Ok(None);
        }
        buf.truncate(n);
        self.consumed += n as u64;
        Ok(Some(SourceEvent::SerialBytes {
            t_ns: None,
            bytes: buf,
        }))
    }

    fn progress(&self) -> (u64, Option<u64>) {
        self.file.get()
    }
}

/// candump log.
#[derive(Debug)]
pub struct CandumpSource {
    path: PathBuf,
    reader: CandumpReader,
    iface: Option<String>,
    file: FileProgress,
}

impl CandumpSource {
    /// Opens a log.
    pub fn open(path: &Path) -> Result<Self> {
        let (input, file) = open_counted(path)?;
        Ok(Self {
            path: path.to_path_buf(),
            reader: CandumpReader::from_reader(path, input),
            iface: None,
            file,
        })
    }
}

impl Source for CandumpSource {
    fn info(&self) -> SourceInfo {
        let mut settings = BTreeMap::new();
        if let Some(i) = &self.iface {
            settings.insert("interface".into(), i.clone());
        }
        SourceInfo {
            kind: "candump",
            name: self.path.display().to_string(),
            settings,
        }
    }

    fn next_event(&mut self, _timeout: Duration) -> Result<Option<SourceEvent>> {
        Ok(self.reader.next_frame()?.map(|(iface, f)| {
            self.iface.get_or_insert(iface);
            SourceEvent::Can(f)
        }))
    }

    fn progress(&self) -> (u64, Option<u64>) {
        self.file.get()
    }
}

/// MCAP recording: replays the raw channels (serial bytes, CAN frames) when present, so the
/// whole pipeline runs again exactly as on the live data; otherwise the `/imu/<sensor>/raw`
/// SI samples.
#[derive(Debug)]
pub struct McapSource {
    reader: McapReader,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    pending: std::collections::VecDeque<McapItem>,
    has_raw: bool,
    total: Option<u64>,
}

impl McapSource {
    /// Opens `path` and reads ahead to the first message (collecting metadata) and then far
    /// enough to know whether raw channels exist.
    pub fn open(path: &Path) -> Result<Self> {
        let mut reader = McapReader::open(path)?;
        let mut metadata = Vec::new();
        let mut pending = std::collections::VecDeque::new();
        let mut has_raw = false;
        let mut messages = 0;
        // Raw channels, when present, carry the first messages of a recording; look at up to 2000.
        while messages < 2000 {
            match reader.next_item()? {
                Some(McapItem::Metadata { name, entries }) => metadata.push((name, entries)),
                Some(item @ McapItem::Message { channel, .. }) => {
                    messages += 1;
                    let enc = reader
                        .channel(channel)
                        .map(|c| c.message_encoding.clone())
                        .unwrap_or_default();
                    if enc == ENCODING_SERIAL || enc == ENCODING_CAN {
                        has_raw = true;
                    }
                    pending.push_back(item);
                    if has_raw {
                        break;
                    }
                }
                None => break,
            }
        }
        Ok(Self {
            reader,
            metadata,
            pending,
            has_raw,
            total: file_len(path),
        })
    }

    /// Whether the file had raw channels (then only those are replayed).
    pub fn has_raw(&self) -> bool {
        self.has_raw
    }

    /// A ground-truth message `v` of `topic` (see [`GroundTruth`]). A field that is missing or
    /// not a number is an error naming the topic and the byte offset.
    fn ground_truth(
        &self,
        topic: &str,
        log_time_ns: u64,
        v: &serde_json::Value,
    ) -> Result<SourceEvent> {
        parse_ground_truth(topic, log_time_ns, v)
            .map(SourceEvent::GroundTruth)
            .map_err(|what| Error::Mcap {
                path: self.reader.path().to_path_buf(),
                byte_offset: self.reader.byte_offset(),
                message: format!("{topic}: {what}"),
            })
    }

    /// Whether the file was cut short (known once the end was reached).
    pub fn truncated(&self) -> bool {
        self.reader.truncated()
    }

    fn to_event(&self, item: McapItem) -> Result<Option<SourceEvent>> {
        let McapItem::Message {
            channel,
            log_time_ns,
            data,
        } = item
        else {
            return Ok(None);
        };
        let Some(ch) = self.reader.channel(channel) else {
            return Ok(None);
        };
        if ch.message_encoding == ENCODING_SERIAL {
            return Ok(Some(SourceEvent::SerialBytes {
                t_ns: Some(log_time_ns),
                bytes: data,
            }));
        }
        if ch.message_encoding == ENCODING_CAN {
            let f = decode_can(log_time_ns / 1000, &data).ok_or_else(|| Error::Mcap {
                path: self.reader.path().to_path_buf(),
                byte_offset: self.reader.byte_offset(),
                message: format!(
                    "CAN message of {} bytes on {} is not a 16-byte frame",
                    data.len(),
                    ch.topic
                ),
            })?;
            return Ok(Some(SourceEvent::Can(f)));
        }
        let ground_truth = (ch.schema_name == "imu_chain.Orientation"
            && ch.topic.starts_with(TOPIC_GT_ORIENTATION_PREFIX))
            || (ch.schema_name == "imu_chain.JointAngles" && ch.topic == TOPIC_GT_JOINTS);
        if !ground_truth
            && (self.has_raw
                || ch.schema_name != "imu_chain.ImuSample"
                || !ch.topic.ends_with("/raw"))
        {
            return Ok(None);
        }
        let v: serde_json::Value = serde_json::from_slice(&data).map_err(|e| Error::Mcap {
            path: self.reader.path().to_path_buf(),
            byte_offset: self.reader.byte_offset(),
            message: format!("{}: bad JSON: {e}", ch.topic),
        })?;
        if ground_truth {
            return self.ground_truth(&ch.topic, log_time_ns, &v).map(Some);
        }
        let arr = |k: &str| -> [f32; 3] {
            let mut out = [f32::NAN; 3];
            if let Some(a) = v[k].as_array() {
                for (i, x) in a.iter().take(3).enumerate() {
                    out[i] = x.as_f64().map_or(f32::NAN, |f| f as f32);
                }
            }
            out
        };
        let sensor = v["sensor"].as_str().unwrap_or_default().to_string();
        let mut s = ImuSample::empty(v["t_us"].as_u64().unwrap_or(log_time_ns / 1000));
        s.acc_m_s2 = arr("acc_m_s2");
        s.gyr_rad_s = arr("gyr_rad_s");
        s.mag = arr("mag");
        s.flags = imu_core::SampleFlags(v["flags"].as_u64().unwrap_or(0) as u16);
        Ok(Some(SourceEvent::Sample { sensor, sample: s }))
    }
}

impl Source for McapSource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            kind: "mcap",
            name: self.reader.path().display().to_string(),
            settings: BTreeMap::new(),
        }
    }

    fn next_event(&mut self, _timeout: Duration) -> Result<Option<SourceEvent>> {
        loop {
            let item = match self.pending.pop_front() {
                Some(i) => i,
                None => match self.reader.next_item()? {
                    Some(McapItem::Metadata { name, entries }) => {
                        self.metadata.push((name, entries));
                        continue;
                    }
                    Some(i) => i,
                    None => return Ok(None),
                },
            };
            if let Some(ev) = self.to_event(item)? {
                return Ok(Some(ev));
            }
        }
    }

    fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    fn progress(&self) -> (u64, Option<u64>) {
        (self.reader.byte_offset(), self.total)
    }
}

/// Serial port settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialSettings {
    /// Port path (`/dev/ttyUSB0`, `COM3`).
    pub path: String,
    /// Baud rate.
    pub baud: u32,
}

/// Live serial port (8N1, no flow control).
pub struct SerialSource {
    settings: SerialSettings,
    port: Box<dyn serialport::SerialPort>,
    start: Instant,
    buf: Vec<u8>,
}

impl std::fmt::Debug for SerialSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialSource")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

/// Lists serial ports (name and type) as the OS reports them.
pub fn list_serial_ports() -> Result<Vec<(String, String)>> {
    let ports = serialport::available_ports().map_err(|e| Error::Port {
        port: "*".into(),
        kind: PortErrorKind::Other,
        message: e.to_string(),
    })?;
    Ok(ports
        .into_iter()
        .map(|p| {
            let kind = match p.port_type {
                serialport::SerialPortType::UsbPort(u) => {
                    format!(
                        "USB {:04x}:{:04x} {}",
                        u.vid,
                        u.pid,
                        u.product.unwrap_or_default()
                    )
                }
                serialport::SerialPortType::PciPort => "PCI".into(),
                serialport::SerialPortType::BluetoothPort => "Bluetooth".into(),
                serialport::SerialPortType::Unknown => "unknown".into(),
            };
            (p.port_name, kind)
        })
        .collect())
}

fn port_error(path: &str, e: &serialport::Error) -> Error {
    let kind = match e.kind {
        serialport::ErrorKind::NoDevice => PortErrorKind::Busy,
        serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => PortErrorKind::Missing,
        serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => PortErrorKind::Forbidden,
        serialport::ErrorKind::Io(std::io::ErrorKind::ResourceBusy) => PortErrorKind::Busy,
        _ => {
            if !Path::new(path).exists() {
                PortErrorKind::Missing
            } else {
                PortErrorKind::Other
            }
        }
    };
    Error::Port {
        port: path.to_string(),
        kind,
        message: e.description.clone(),
    }
}

impl SerialSource {
    /// Opens the port exclusively (a second opener gets "busy").
    pub fn open(settings: SerialSettings) -> Result<Self> {
        if !Path::new(&settings.path).exists() && settings.path.starts_with('/') {
            return Err(Error::Port {
                port: settings.path.clone(),
                kind: PortErrorKind::Missing,
                message: "the device file does not exist".into(),
            });
        }
        let port = serialport::new(&settings.path, settings.baud)
            .timeout(Duration::from_millis(50))
            .open()
            .map_err(|e| port_error(&settings.path, &e))?;
        Ok(Self {
            settings,
            port,
            start: Instant::now(),
            buf: vec![0u8; 8192],
        })
    }
}

impl Source for SerialSource {
    fn info(&self) -> SourceInfo {
        let settings = BTreeMap::from([
            ("port".to_string(), self.settings.path.clone()),
            ("baud".to_string(), self.settings.baud.to_string()),
            ("framing".to_string(), "8N1, no flow control".to_string()),
        ]);
        SourceInfo {
            kind: "serial",
            name: self.settings.path.clone(),
            settings,
        }
    }

    fn next_event(&mut self, timeout: Duration) -> Result<Option<SourceEvent>> {
        let _ = self.port.set_timeout(timeout.max(Duration::from_millis(1)));
        match self.port.read(&mut self.buf) {
            Ok(0) => Ok(Some(SourceEvent::Idle)),
            Ok(n) => Ok(Some(SourceEvent::SerialBytes {
                t_ns: Some(self.start.elapsed().as_nanos() as u64),
                bytes: self.buf[..n].to_vec(),
            })),
            Err(e) if no_data_yet(&e) => Ok(Some(SourceEvent::Idle)),
            Err(e) => Err(Error::Port {
                port: self.settings.path.clone(),
                kind: PortErrorKind::Other,
                message: format!("read failed (device unplugged?): {e}"),
            }),
        }
    }
}

/// A read error that only means "nothing arrived in time" (the port or socket stays usable).
fn no_data_yet(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::Interrupted
    )
}

/// Live SocketCAN interface (Linux).
#[cfg(target_os = "linux")]
pub struct CanSource {
    iface: String,
    socket: socketcan::CanSocket,
    start: Instant,
}

#[cfg(target_os = "linux")]
impl std::fmt::Debug for CanSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanSource")
            .field("iface", &self.iface)
            .finish_non_exhaustive()
    }
}

#[cfg(target_os = "linux")]
impl CanSource {
    /// Opens a raw CAN socket on `iface` (e.g. `can0`, `vcan0`).
    pub fn open(iface: &str) -> Result<Self> {
        use socketcan::Socket;
        let socket = socketcan::CanSocket::open(iface).map_err(|e| Error::Can {
            iface: iface.to_string(),
            message: format!("cannot open: {e} (is the interface up? `ip link set {iface} up`)"),
        })?;
        Ok(Self {
            iface: iface.to_string(),
            socket,
            start: Instant::now(),
        })
    }
}

#[cfg(target_os = "linux")]
impl Source for CanSource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            kind: "can",
            name: self.iface.clone(),
            settings: BTreeMap::from([("interface".to_string(), self.iface.clone())]),
        }
    }

    fn next_event(&mut self, timeout: Duration) -> Result<Option<SourceEvent>> {
        use socketcan::{EmbeddedFrame, Frame, Socket};
        let _ = self
            .socket
            .set_read_timeout(timeout.max(Duration::from_millis(1)));
        match self.socket.read_frame() {
            Ok(f) => {
                let word = f.id_word();
                let t_us = self.start.elapsed().as_micros() as u64;
                let mut wire = [0u8; 16];
                wire[..4].copy_from_slice(&word.to_le_bytes());
                let data = f.data();
                wire[4] = data.len().min(8) as u8;
                wire[8..8 + data.len().min(8)].copy_from_slice(&data[..data.len().min(8)]);
                match decode_can(t_us, &wire) {
                    Some(frame) => Ok(Some(SourceEvent::Can(frame))),
                    None => Ok(Some(SourceEvent::Idle)),
                }
            }
            Err(e) if no_data_yet(&e) => Ok(Some(SourceEvent::Idle)),
            Err(e) => Err(Error::Can {
                iface: self.iface.clone(),
                message: format!("read failed: {e}"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Joint ground truth: a hinge's angle, a spherical joint's components under imu-csv's
    /// names, `null` as no value; a non-number is an error naming the joint and the field.
    #[test]
    fn joint_ground_truth_reads_hinges_and_spherical_joints() {
        let v = serde_json::json!({"t_us": 7, "movement": true, "joints": [
            {"name": "elbow", "kind": "hinge", "angle_rad": 0.5, "flags": 0},
            {"name": "wrist", "kind": "hinge", "angle_rad": null, "flags": 0},
            {"name": "shoulder", "kind": "spherical", "roll_rad": 0.1, "pitch_rad": 0.2,
             "yaw_rad": 0.3, "flags": 0}]});
        let gt = parse_ground_truth(TOPIC_GT_JOINTS, 0, &v).unwrap();
        assert_eq!(
            gt,
            GroundTruth::Joints {
                t_us: 7,
                angles_rad: vec![
                    ("elbow".into(), 0.5),
                    ("shoulder_x".into(), 0.1),
                    ("shoulder_y".into(), 0.2),
                    ("shoulder_z".into(), 0.3),
                ],
                movement: Some(true),
            }
        );
        let bad = serde_json::json!({"t_us": 7, "joints": [
            {"name": "elbow", "kind": "hinge", "angle_rad": "x", "flags": 0}]});
        let e = parse_ground_truth(TOPIC_GT_JOINTS, 0, &bad).unwrap_err();
        assert!(e.contains("elbow") && e.contains("angle_rad"), "{e}");
    }

    /// Every file source reports the bytes of the file it has read against the file's length,
    /// gzip or not, so a progress bar runs from the start to exactly its end.
    #[test]
    fn file_progress_counts_the_files_own_bytes_up_to_its_length() {
        use std::io::Write;
        let dir = std::env::temp_dir().join(format!("imu-io-progress-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Digits that do not repeat, so even the gzip files span several 64 KiB reads.
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut csv =
            String::from("# rate_hz: 100\nt,a.acc_x,a.acc_y,a.acc_z,a.gyr_x,a.gyr_y,a.gyr_z\n");
        let mut log = String::new();
        for k in 0..20_000u64 {
            let v: Vec<String> = (0..6)
                .map(|_| format!("{:.6}", (next() % 1_000_000) as f64 * 1e-5))
                .collect();
            csv.push_str(&format!("{:.3},{}\n", k as f64 * 0.01, v.join(",")));
            log.push_str(&format!(
                "({:.6}) can0 1{:02X}#{:016X}\n",
                k as f64 * 0.001,
                k % 32,
                next()
            ));
        }
        let capture: Vec<u8> = (0..400_000).map(|_| next() as u8).collect();
        let mut files = Vec::new();
        for (name, bytes) in [
            ("r.csv", csv.as_bytes()),
            ("c.bin", &capture[..]),
            ("d.log", log.as_bytes()),
        ] {
            let plain = dir.join(name);
            std::fs::write(&plain, bytes).unwrap();
            let gz_path = dir.join(format!("{name}.gz"));
            let mut gz = flate2::write::GzEncoder::new(
                std::fs::File::create(&gz_path).unwrap(),
                flate2::Compression::fast(),
            );
            gz.write_all(bytes).unwrap();
            gz.finish().unwrap();
            files.push(plain);
            files.push(gz_path);
        }
        for path in &files {
            let len = std::fs::metadata(path).unwrap().len();
            let mut src = open_file(path).unwrap();
            let (mut last, total) = src.progress();
            assert_eq!(total, Some(len), "{}", path.display());
            let mut part_way = false;
            while src.next_event(Duration::ZERO).unwrap().is_some() {
                let (read, _) = src.progress();
                assert!(
                    read >= last && read <= len,
                    "{}: {read} after {last} of {len}",
                    path.display()
                );
                part_way |= read > 0 && read < len;
                last = read;
            }
            assert_eq!(src.progress(), (len, Some(len)), "{}", path.display());
            assert!(
                part_way,
                "{}: the count never stood between 0 and the end",
                path.display()
            );
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}
