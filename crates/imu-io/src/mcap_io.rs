//! MCAP recordings: a writer ([`McapSink`]) with the channels and schemas of `docs/mcap.md`,
//! and a streaming reader ([`McapReader`]) that also reads files cut short by a killed recorder.
//!
//! Layout (see `docs/mcap.md` for the schemas):
//! - [`TOPIC_RAW_SERIAL`]: the serial bytes exactly as read (encoding [`ENCODING_SERIAL`]);
//! - [`TOPIC_RAW_CAN`]: one CAN frame per message (encoding [`ENCODING_CAN`], SocketCAN layout);
//! - `/imu/<sensor>/raw`: decoded samples in SI before filtering (`imu_chain.ImuSample`, JSON);
//! - `/imu/<sensor>/filtered`: the pipeline's clean samples (median, bias removed; same schema);
//! - `/orientation/<sensor>`: estimated orientation (`imu_chain.Orientation`);
//! - [`TOPIC_JOINTS`]: joint angles (`imu_chain.JointAngles`);
//! - [`TOPIC_TF`]: segment poses as `foxglove.FrameTransforms`;
//! - [`TOPIC_STATS`]: link statistics once per second (`imu_chain.LinkStats`);
//! - metadata records `imu-chain` (tool version, source, port settings), `chain` and
//!   `calibration` (the TOML texts).
//!
//! Log times are nanoseconds on the recording's timeline (0 = first byte or sample).
//! Chunks are flushed to disk at least every [`McapOptions::flush_interval`] (1 s by default),
//! so a recorder that is killed loses at most that much.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use imu_core::ImuSample;
use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Serialize;

use crate::candump::CanFrame;
use crate::error::{Error, Result, io_err};

/// Raw serial bytes.
pub const TOPIC_RAW_SERIAL: &str = "/raw/serial";
/// Raw CAN frames.
pub const TOPIC_RAW_CAN: &str = "/raw/can";
/// Joint angles.
pub const TOPIC_JOINTS: &str = "/joints";
/// Segment poses (foxglove.FrameTransforms).
pub const TOPIC_TF: &str = "/tf";
/// Link statistics.
pub const TOPIC_STATS: &str = "/stats";
/// Message encoding of [`TOPIC_RAW_SERIAL`]: the bytes as read from the port, unchanged.
pub const ENCODING_SERIAL: &str = "imu-chain.serial-bytes";
/// Message encoding of [`TOPIC_RAW_CAN`]: 16 bytes, SocketCAN `struct can_frame` in
/// little-endian order: `can_id: u32` (bit 31 extended, bit 30 remote, bit 29 error), `len: u8`,
/// 3 padding bytes, `data: [u8; 8]`.
pub const ENCODING_CAN: &str = "imu-chain.can-frame";

/// Topic of a sensor's decoded SI samples.
pub fn topic_imu_raw(sensor: &str) -> String {
    format!("/imu/{sensor}/raw")
}
/// Topic of a sensor's filtered samples.
pub fn topic_imu_filtered(sensor: &str) -> String {
    format!("/imu/{sensor}/filtered")
}
/// Topic of a sensor's orientation.
pub fn topic_orientation(sensor: &str) -> String {
    format!("/orientation/{sensor}")
}

/// JSON schema texts, by schema name.
pub const SCHEMAS: [(&str, &str); 5] = [
    (
        "imu_chain.ImuSample",
        include_str!("../schemas/imu_chain.ImuSample.json"),
    ),
    (
        "imu_chain.Orientation",
        include_str!("../schemas/imu_chain.Orientation.json"),
    ),
    (
        "imu_chain.JointAngles",
        include_str!("../schemas/imu_chain.JointAngles.json"),
    ),
    (
        "imu_chain.LinkStats",
        include_str!("../schemas/imu_chain.LinkStats.json"),
    ),
    (
        "foxglove.FrameTransforms",
        include_str!("../schemas/foxglove.FrameTransforms.json"),
    ),
];

/// Writer settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct McapOptions {
    /// Finish the current chunk and flush to the OS at least this often (wall clock);
    /// `None` = only when a chunk is full.
    pub flush_interval: Option<Duration>,
    /// Target uncompressed chunk size in bytes.
    pub chunk_size: u64,
}

impl Default for McapOptions {
    fn default() -> Self {
        Self {
            flush_interval: Some(Duration::from_secs(1)),
            chunk_size: 1 << 20,
        }
    }
}

/// MCAP timestamp as the foxglove `time` object.
#[derive(Debug, Clone, Copy, Serialize)]
struct Time {
    sec: u64,
    nsec: u32,
}

fn time(t_ns: u64) -> Time {
    Time {
        sec: t_ns / 1_000_000_000,
        nsec: (t_ns % 1_000_000_000) as u32,
    }
}

fn opt(v: f32) -> Option<f32> {
    v.is_finite().then_some(v)
}

#[derive(Serialize)]
struct SampleMsg<'a> {
    timestamp: Time,
    sensor: &'a str,
    t_us: u64,
    acc_m_s2: [Option<f32>; 3],
    gyr_rad_s: [Option<f32>; 3],
    mag: [Option<f32>; 3],
    flags: u16,
}

#[derive(Serialize)]
struct OrientationMsg<'a> {
    timestamp: Time,
    sensor: &'a str,
    t_us: u64,
    quat_wxyz: [Option<f32>; 4],
    flags: u16,
    /// Ground truth only: whether the trajectory is in a movement phase (imu-csv's
    /// `gt.movement`).
    #[serde(skip_serializing_if = "Option::is_none")]
    movement: Option<bool>,
}

/// One joint's entry in a `/joints` message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointMsg {
    /// Joint name.
    pub name: String,
    /// `"hinge"` or `"spherical"`.
    pub kind: &'static str,
    /// Hinge angle, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_rad: Option<f32>,
    /// Spherical: roll, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roll_rad: Option<f32>,
    /// Spherical: pitch, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pitch_rad: Option<f32>,
    /// Spherical: yaw, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw_rad: Option<f32>,
    /// Joint flag bits.
    pub flags: u16,
}

#[derive(Serialize)]
struct JointsMsg<'a> {
    timestamp: Time,
    t_us: u64,
    joints: &'a [JointMsg],
    /// Ground truth only, as [`OrientationMsg::movement`].
    #[serde(skip_serializing_if = "Option::is_none")]
    movement: Option<bool>,
}

#[derive(Serialize)]
struct Vec3Msg {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct QuatMsg {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct TransformMsg<'a> {
    timestamp: Time,
    parent_frame_id: &'a str,
    child_frame_id: &'a str,
    translation: Vec3Msg,
    rotation: QuatMsg,
}

#[derive(Serialize)]
struct TransformsMsg<'a> {
    transforms: Vec<TransformMsg<'a>>,
}

/// One frame-to-frame transform for [`McapSink::write_transforms`].
#[derive(Debug, Clone, PartialEq)]
pub struct Transform {
    /// Parent frame (e.g. `world`).
    pub parent: String,
    /// Child frame (segment name).
    pub child: String,
    /// Child origin in the parent frame, metres.
    pub translation_m: [f32; 3],
    /// Child → parent rotation `[w, x, y, z]`.
    pub rotation_wxyz: [f32; 4],
}

/// Per-module entry of a `/stats` message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModuleStatsMsg {
    /// Sensor name.
    pub sensor: String,
    /// Samples so far.
    pub samples: u64,
    /// Samples lost so far (sequence gaps, overruns).
    pub drops: u64,
    /// Sample rate over the last second, Hz.
    pub rate_hz: f64,
}

/// A `/stats` message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkStatsMsg {
    /// Bytes received so far.
    pub bytes: u64,
    /// Frames decoded so far.
    pub frames: u64,
    /// Frames dropped for a bad CRC so far.
    pub crc_errors: u64,
    /// All decode errors so far.
    pub decode_errors: u64,
    /// Per module.
    pub modules: Vec<ModuleStatsMsg>,
}

#[derive(Serialize)]
struct StatsWire<'a> {
    timestamp: Time,
    #[serde(flatten)]
    stats: &'a LinkStatsMsg,
}

/// Writes a recording. Call [`McapSink::finish`] to write the summary and index; a file whose
/// writer was never finished (killed process) is still readable up to its last flushed chunk.
pub struct McapSink {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    schema_ids: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    seq: u32,
    last_flush: Instant,
    opts: McapOptions,
    buf: Vec<u8>,
    finished: bool,
}

impl std::fmt::Debug for McapSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink")
            .field("path", &self.path)
            .field("opts", &self.opts)
            .finish_non_exhaustive()
    }
}

impl McapSink {
    /// Creates (truncates) `path`.
    pub fn create(path: impl AsRef<Path>, opts: McapOptions) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|e| io_err(&path, "create", e))?;
        let w = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(opts.chunk_size))
            .profile("")
            .library(format!("imu-io {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 16, file))
            .map_err(|e| Self::map_err(&path, e))?;
        Ok(Self {
            path,
            w,
            schema_ids: HashMap::new(),
            channels: HashMap::new(),
            seq: 0,
            last_flush: Instant::now(),
            opts,
            buf: Vec::with_capacity(512),
            finished: false,
        })
    }

    fn map_err(path: &Path, e: mcap::McapError) -> Error {
        match e {
            mcap::McapError::Io(source) => io_err(path, "write", source),
            other => Error::Mcap {
                path: path.to_path_buf(),
                byte_offset: 0,
                message: other.to_string(),
            },
        }
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn schema(&mut self, name: &'static str) -> Result<u16> {
        if let Some(id) = self.schema_ids.get(name) {
            return Ok(*id);
        }
        let text = SCHEMAS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .unwrap_or("{}");
        let id = self
            .w
            .add_schema(name, "jsonschema", text.as_bytes())
            .map_err(|e| Self::map_err(&self.path, e))?;
        self.schema_ids.insert(name, id);
        Ok(id)
    }

    /// Channel id for `topic`, creating it on first use.
    fn channel(
        &mut self,
        topic: &str,
        schema: Option<&'static str>,
        encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let schema_id = match schema {
            Some(s) => self.schema(s)?,
            None => 0,
        };
        let id = self
            .w
            .add_channel(schema_id, topic, encoding, metadata)
            .map_err(|e| Self::map_err(&self.path, e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_raw(&mut self, channel_id: u16, t_ns: u64, data: &[u8]) -> Result<()> {
        let header = MessageHeader {
            channel_id,
            sequence: self.seq,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.seq = self.seq.wrapping_add(1);
        self.w
            .write_to_known_channel(&header, data)
            .map_err(|e| Self::map_err(&self.path, e))?;
        self.maybe_flush()
    }

    fn write_json<T: Serialize>(
        &mut self,
        topic: &str,
        schema: &'static str,
        t_ns: u64,
        msg: &T,
    ) -> Result<()> {
        let id = self.channel(topic, Some(schema), "json", &BTreeMap::new())?;
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        serde_json::to_writer(&mut buf, msg).map_err(|e| Error::Mcap {
            path: self.path.clone(),
            byte_offset: 0,
            message: format!("cannot encode JSON: {e}"),
        })?;
        let r = self.write_raw(id, t_ns, &buf);
        self.buf = buf;
        r
    }

    /// Finishes the chunk and flushes when the flush interval has passed.
    fn maybe_flush(&mut self) -> Result<()> {
        if let Some(iv) = self.opts.flush_interval {
            if self.last_flush.elapsed() >= iv {
                self.flush()?;
            }
        }
        Ok(())
    }

    /// Finishes the current chunk and flushes it to the operating system now.
    pub fn flush(&mut self) -> Result<()> {
        self.last_flush = Instant::now();
        self.w.flush().map_err(|e| Self::map_err(&self.path, e))
    }

    /// Writes a metadata record (finishes the current chunk first).
    pub fn write_metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<()> {
        self.w
            .write_metadata(&Metadata {
                name: name.to_string(),
                metadata: entries,
            })
            .map_err(|e| Self::map_err(&self.path, e))
    }

    /// Declares the raw serial channel with its port settings (call before the first bytes).
    pub fn declare_serial(&mut self, settings: BTreeMap<String, String>) -> Result<()> {
        self.channel(TOPIC_RAW_SERIAL, None, ENCODING_SERIAL, &settings)
            .map(|_| ())
    }

    /// Declares the raw CAN channel with its settings (interface name, bitrate if known).
    pub fn declare_can(&mut self, settings: BTreeMap<String, String>) -> Result<()> {
        self.channel(TOPIC_RAW_CAN, None, ENCODING_CAN, &settings)
            .map(|_| ())
    }

    /// Raw serial bytes received at `t_ns`.
    pub fn write_serial_bytes(&mut self, t_ns: u64, bytes: &[u8]) -> Result<()> {
        let id = self.channel(TOPIC_RAW_SERIAL, None, ENCODING_SERIAL, &BTreeMap::new())?;
        self.write_raw(id, t_ns, bytes)
    }

    /// One raw CAN frame received at `t_ns`.
    pub fn write_can_frame(&mut self, t_ns: u64, f: &CanFrame) -> Result<()> {
        let id = self.channel(TOPIC_RAW_CAN, None, ENCODING_CAN, &BTreeMap::new())?;
        let wire = encode_can(f);
        self.write_raw(id, t_ns, &wire)
    }

    /// A sensor's decoded SI sample (`filtered = false`) or clean pipeline output (`true`).
    pub fn write_sample(
        &mut self,
        sensor: &str,
        filtered: bool,
        t_ns: u64,
        s: &ImuSample,
    ) -> Result<()> {
        let topic = if filtered {
            topic_imu_filtered(sensor)
        } else {
            topic_imu_raw(sensor)
        };
        let msg = SampleMsg {
            timestamp: time(t_ns),
            sensor,
            t_us: s.t_us,
            acc_m_s2: s.acc_m_s2.map(opt),
            gyr_rad_s: s.gyr_rad_s.map(opt),
            mag: s.mag.map(opt),
            flags: s.flags.0,
        };
        self.write_json(&topic, "imu_chain.ImuSample", t_ns, &msg)
    }

    /// A sensor's orientation `[w, x, y, z]` (sensor → world).
    pub fn write_orientation(
        &mut self,
        sensor: &str,
        t_ns: u64,
        t_us: u64,
        q: [f32; 4],
        flags: u16,
    ) -> Result<()> {
        let topic = topic_orientation(sensor);
        self.orientation_msg(&topic, sensor, t_ns, t_us, q, flags, None)
    }

    /// An `imu_chain.Orientation` message on `topic`.
    #[allow(clippy::too_many_arguments)]
    fn orientation_msg(
        &mut self,
        topic: &str,
        sensor: &str,
        t_ns: u64,
        t_us: u64,
        q: [f32; 4],
        flags: u16,
        movement: Option<bool>,
    ) -> Result<()> {
        let msg = OrientationMsg {
            timestamp: time(t_ns),
            sensor,
            t_us,
            quat_wxyz: q.map(opt),
            flags,
            movement,
        };
        self.write_json(topic, "imu_chain.Orientation", t_ns, &msg)
    }

    /// All joints' angles.
    pub fn write_joints(&mut self, t_ns: u64, t_us: u64, joints: &[JointMsg]) -> Result<()> {
        self.joints_msg(TOPIC_JOINTS, t_ns, t_us, joints, None)
    }

    /// An `imu_chain.JointAngles` message on `topic`.
    fn joints_msg(
        &mut self,
        topic: &str,
        t_ns: u64,
        t_us: u64,
        joints: &[JointMsg],
        movement: Option<bool>,
    ) -> Result<()> {
        let msg = JointsMsg {
            timestamp: time(t_ns),
            t_us,
            joints,
            movement,
        };
        self.write_json(topic, "imu_chain.JointAngles", t_ns, &msg)
    }

    /// Ground truth of one sample (the simulator's): the true sensor → world orientation `q`
    /// of `sensor` on `/orientation/ground_truth/<sensor>`, and whether the trajectory is in a
    /// movement phase. `replay` scores it ([`crate::sources::GroundTruth`]).
    pub fn write_ground_truth_orientation(
        &mut self,
        sensor: &str,
        t_ns: u64,
        t_us: u64,
        q: [f32; 4],
        movement: bool,
    ) -> Result<()> {
        let topic = format!("{}{sensor}", crate::sources::TOPIC_GT_ORIENTATION_PREFIX);
        self.orientation_msg(&topic, sensor, t_ns, t_us, q, 0, Some(movement))
    }

    /// Ground-truth joint angles (the simulator's) on [`crate::sources::TOPIC_GT_JOINTS`],
    /// named as imu-csv's `gt.<name>.angle` columns, with the movement phase.
    pub fn write_ground_truth_joints(
        &mut self,
        t_ns: u64,
        t_us: u64,
        joints: &[JointMsg],
        movement: bool,
    ) -> Result<()> {
        self.joints_msg(
            crate::sources::TOPIC_GT_JOINTS,
            t_ns,
            t_us,
            joints,
            Some(movement),
        )
    }

    /// Segment poses as `foxglove.FrameTransforms`.
    pub fn write_transforms(&mut self, t_ns: u64, transforms: &[Transform]) -> Result<()> {
        let msg = TransformsMsg {
            transforms: transforms
                .iter()
                .map(|t| TransformMsg {
                    timestamp: time(t_ns),
                    parent_frame_id: &t.parent,
                    child_frame_id: &t.child,
                    translation: Vec3Msg {
                        x: finite(t.translation_m[0]),
                        y: finite(t.translation_m[1]),
                        z: finite(t.translation_m[2]),
                    },
                    rotation: QuatMsg {
                        w: finite(t.rotation_wxyz[0]),
                        x: finite(t.rotation_wxyz[1]),
                        y: finite(t.rotation_wxyz[2]),
                        z: finite(t.rotation_wxyz[3]),
                    },
                })
                .collect(),
        };
        self.write_json(TOPIC_TF, "foxglove.FrameTransforms", t_ns, &msg)
    }

    /// Link statistics.
    pub fn write_stats(&mut self, t_ns: u64, stats: &LinkStatsMsg) -> Result<()> {
        self.write_json(
            TOPIC_STATS,
            "imu_chain.LinkStats",
            t_ns,
            &StatsWire {
                timestamp: time(t_ns),
                stats,
            },
        )
    }

    /// Writes the summary, the indexes and the footer, and flushes.
    pub fn finish(mut self) -> Result<()> {
        self.finished = true;
        self.w.finish().map_err(|e| Self::map_err(&self.path, e))?;
        Ok(())
    }
}

/// The FrameTransforms schema requires numbers; a NaN component (unknown) is written as 0.
fn finite(v: f32) -> f64 {
    if v.is_finite() { f64::from(v) } else { 0.0 }
}

/// SocketCAN `can_frame` flags.
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// Encodes a frame as [`ENCODING_CAN`].
pub fn encode_can(f: &CanFrame) -> [u8; 16] {
    let mut id = f.id & if f.extended { 0x1FFF_FFFF } else { 0x7FF };
    if f.extended {
        id |= CAN_EFF_FLAG;
    }
    if f.rtr {
        id |= CAN_RTR_FLAG;
    }
    if f.error {
        id = CAN_ERR_FLAG | (f.id & 0x1FFF_FFFF);
    }
    let mut out = [0u8; 16];
    out[..4].copy_from_slice(&id.to_le_bytes());
    out[4] = f.len;
    out[8..].copy_from_slice(&f.data);
    out
}

/// Decodes [`ENCODING_CAN`]; `None` when `data` is not 16 bytes or the length exceeds 8.
pub fn decode_can(t_us: u64, data: &[u8]) -> Option<CanFrame> {
    if data.len() != 16 || data[4] > 8 {
        return None;
    }
    let raw = u32::from_le_bytes([data[0], data[1], data[2], data[3]]);
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(&data[8..16]);
    let error = raw & CAN_ERR_FLAG != 0;
    let extended = raw & CAN_EFF_FLAG != 0;
    Some(CanFrame {
        t_us,
        id: raw
            & if extended || error {
                0x1FFF_FFFF
            } else {
                0x7FF
            },
        extended,
        rtr: raw & CAN_RTR_FLAG != 0,
        error,
        len: data[4],
        data: bytes,
    })
}

fn ends_with_mcap_magic(path: &Path) -> bool {
    use std::io::{Seek, SeekFrom};
    let Ok(mut f) = File::open(path) else {
        return false;
    };
    let mut tail = [0u8; 8];
    f.seek(SeekFrom::End(-8)).is_ok()
        && f.read_exact(&mut tail).is_ok()
        && tail == *b"\x89MCAP0\r\n"
}

/// A channel as seen by the reader.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Schema name (empty when none).
    pub schema_name: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// What the reader yields.
#[derive(Debug, Clone, PartialEq)]
pub enum McapItem {
    /// A message.
    Message {
        /// Channel id (look it up with [`McapReader::channel`]).
        channel: u16,
        /// Log time, ns.
        log_time_ns: u64,
        /// Payload.
        data: Vec<u8>,
    },
    /// A metadata record.
    Metadata {
        /// Record name.
        name: String,
        /// Its entries.
        entries: BTreeMap<String, String>,
    },
}

/// Streaming MCAP reader. Reads chunked or unchunked files front to back, one record at a time,
/// without the summary section — so a file cut short (killed recorder) reads up to the last
/// complete chunk, and [`McapReader::truncated`] tells so afterwards.
pub struct McapReader {
    path: PathBuf,
    input: BufReader<File>,
    reader: LinearReader,
    offset: u64,
    channels: HashMap<u16, ChannelInfo>,
    schemas: HashMap<u16, String>,
    truncated: bool,
    done: bool,
    /// Whether the file ends with the MCAP magic (a finished writer).
    ends_with_magic: bool,
    /// Records parsed so far.
    records: u64,
}

impl std::fmt::Debug for McapReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapReader")
            .field("path", &self.path)
            .field("offset", &self.offset)
            .finish_non_exhaustive()
    }
}

impl McapReader {
    /// Opens `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|e| io_err(&path, "open", e))?;
        // No record can be longer than the file: a corrupt length field must not make the
        // reader try to allocate it.
        let ends_with_magic = ends_with_mcap_magic(&path);
        let len = file.metadata().map(|m| m.len()).ok();
        if len == Some(0) {
            return Err(Error::Mcap {
                path,
                byte_offset: 0,
                message: "empty file (0 bytes): not an MCAP recording".into(),
            });
        }
        let limit = len.map_or(usize::MAX, |n| usize::try_from(n).unwrap_or(usize::MAX));
        Ok(Self {
            path,
            input: BufReader::with_capacity(1 << 16, file),
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_validate_chunk_crcs(true)
                    .with_record_length_limit(limit.max(64)),
            ),
            offset: 0,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            truncated: false,
            done: false,
            ends_with_magic,
            records: 0,
        })
    }

    /// The channel with this id (known once its Channel record has been read).
    pub fn channel(&self, id: u16) -> Option<&ChannelInfo> {
        self.channels.get(&id)
    }

    /// Every channel seen so far.
    pub fn channels(&self) -> impl Iterator<Item = &ChannelInfo> {
        self.channels.values()
    }

    /// Whether the file ended in the middle (no footer): everything before the cut was read.
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    /// Bytes read so far.
    pub fn byte_offset(&self) -> u64 {
        self.offset
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn corrupt(&self, message: String) -> Error {
        Error::Mcap {
            path: self.path.clone(),
            byte_offset: self.offset,
            message,
        }
    }

    /// The next message or metadata record; `Ok(None)` at the end (or at the cut of a truncated
    /// file).
    pub fn next_item(&mut self) -> Result<Option<McapItem>> {
        if self.done {
            return Ok(None);
        }
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(Err(mcap::McapError::UnexpectedEof)) => {
                    self.done = true;
                    self.truncated = true;
                    return Ok(None);
                }
                Some(Err(e)) => {
                    self.done = true;
                    // A writer that was killed leaves no end magic and, with a seekable
                    // writer, a last chunk whose lengths were never filled in: everything up
                    // to that chunk is good. With the end magic present, this is corruption.
                    if !self.ends_with_magic && self.records > 0 {
                        self.truncated = true;
                        return Ok(None);
                    }
                    let msg = e.to_string();
                    return Err(self.corrupt(msg));
                }
                Some(Ok(ev)) => ev,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.reader.insert(n);
                    let got = loop {
                        match self.input.read(buf) {
                            Ok(g) => break g,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                            Err(e) => return Err(io_err(&self.path, "read", e)),
                        }
                    };
                    self.offset += got as u64;
                    self.reader.notify_read(got);
                }
                LinearReadEvent::Record { data, opcode } => {
                    self.records += 1;
                    let rec = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            let msg = format!("record opcode 0x{opcode:02x}: {e}");
                            self.done = true;
                            return Err(Error::Mcap {
                                path: self.path.clone(),
                                byte_offset: self.offset,
                                message: msg,
                            });
                        }
                    };
                    match rec {
                        Record::Schema { header, .. } => {
                            self.schemas.insert(header.id, header.name);
                        }
                        Record::Channel(c) => {
                            let schema_name =
                                self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                            self.channels.insert(
                                c.id,
                                ChannelInfo {
                                    id: c.id,
                                    topic: c.topic,
                                    message_encoding: c.message_encoding,
                                    schema_name,
                                    metadata: c.metadata,
                                },
                            );
                        }
                        Record::Message { header, data } => {
                            if !self.channels.contains_key(&header.channel_id) {
                                let msg =
                                    format!("message on unknown channel {}", header.channel_id);
                                self.done = true;
                                return Err(self.corrupt(msg));
                            }
                            return Ok(Some(McapItem::Message {
                                channel: header.channel_id,
                                log_time_ns: header.log_time,
                                data: data.into_owned(),
                            }));
                        }
                        Record::Metadata(m) => {
                            return Ok(Some(McapItem::Metadata {
                                name: m.name,
                                entries: m.metadata,
                            }));
                        }
                        Record::DataEnd(_) => {
                            // The summary section follows; everything we need was read.
                            self.done = true;
                            return Ok(None);
                        }
                        _ => {}
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("imu-io-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn write_sample_file(path: &Path, n: u64, finish: bool) {
        let mut s = McapSink::create(
            path,
            McapOptions {
                flush_interval: None,
                chunk_size: 4096,
            },
        )
        .unwrap();
        s.write_metadata(
            "imu-chain",
            BTreeMap::from([("tool_version".into(), "test".into())]),
        )
        .unwrap();
        s.declare_serial(BTreeMap::from([("baud".into(), "921600".into())]))
            .unwrap();
        for k in 0..n {
            s.write_serial_bytes(k * 1_000_000, &[k as u8, 0, 1, 2])
                .unwrap();
            let mut smp = ImuSample::empty(k * 1000);
            smp.gyr_rad_s = [0.1, 0.2, f32::NAN];
            s.write_sample("m3", false, k * 1_000_000, &smp).unwrap();
            s.write_can_frame(k * 1_000_000, &CanFrame::new(k, 0x123, false, &[1, 2, 3]))
                .unwrap();
        }
        if finish {
            s.finish().unwrap();
        } else {
            s.flush().unwrap();
            std::mem::forget(s); // as if killed: no summary, no footer
        }
    }

    type Messages = Vec<(String, u64, Vec<u8>)>;

    fn read_all(path: &Path) -> (Messages, Vec<String>, bool) {
        let mut r = McapReader::open(path).unwrap();
        let mut msgs = Vec::new();
        let mut meta = Vec::new();
        while let Some(item) = r.next_item().unwrap() {
            match item {
                McapItem::Message {
                    channel,
                    log_time_ns,
                    data,
                } => msgs.push((r.channel(channel).unwrap().topic.clone(), log_time_ns, data)),
                McapItem::Metadata { name, .. } => meta.push(name),
            }
        }
        (msgs, meta, r.truncated())
    }

    #[test]
    fn round_trip_and_can_encoding() {
        let p = tmp("rt.mcap");
        write_sample_file(&p, 50, true);
        let (msgs, meta, truncated) = read_all(&p);
        assert!(!truncated);
        assert_eq!(meta, vec!["imu-chain".to_string()]);
        assert_eq!(msgs.len(), 150);
        assert_eq!(msgs[0], ("/raw/serial".into(), 0, vec![0, 0, 1, 2]));
        let json: serde_json::Value = serde_json::from_slice(&msgs[1].2).unwrap();
        assert_eq!(json["gyr_rad_s"][2], serde_json::Value::Null);
        assert_eq!(json["sensor"], "m3");
        let f = decode_can(0, &msgs[2].2).unwrap();
        assert_eq!(
            (f.id, f.extended, f.payload()),
            (0x123, false, &[1u8, 2, 3][..])
        );
        let mut ext = CanFrame::new(5, 0x1ABC_DEF0, true, &[9]);
        ext.rtr = true;
        assert_eq!(decode_can(5, &encode_can(&ext)), Some(ext));
    }

    #[test]
    fn truncated_file_reads_up_to_the_cut() {
        let p = tmp("cut.mcap");
        write_sample_file(&p, 200, false);
        let (msgs, _, truncated) = read_all(&p);
        assert_eq!(msgs.len(), 600, "every flushed message is readable");
        assert!(truncated);
        // Cut a finished file in the middle of a chunk: the earlier chunks survive.
        let full = tmp("full.mcap");
        write_sample_file(&full, 200, true);
        let bytes = std::fs::read(&full).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let (msgs, _, truncated) = read_all(&p);
        assert!(truncated);
        assert!(msgs.len() > 100 && msgs.len() < 600, "{}", msgs.len());
    }

    #[test]
    fn garbage_is_an_error_with_offset() {
        let p = tmp("bad.mcap");
        std::fs::write(&p, b"this is not an mcap file at all").unwrap();
        let mut r = McapReader::open(&p).unwrap();
        let e = r.next_item().unwrap_err().to_string();
        assert!(e.contains("bad.mcap: corrupt MCAP near byte"), "{e}");
        // A flipped byte inside a chunk fails its CRC.
        let full = tmp("flip.mcap");
        write_sample_file(&full, 20, true);
        let mut bytes = std::fs::read(&full).unwrap();
        let at = bytes.windows(4).position(|w| w == [5, 0, 1, 2]).unwrap();
        bytes[at] ^= 0xFF;
        std::fs::write(&full, &bytes).unwrap();
        let mut r = McapReader::open(&full).unwrap();
        let e = loop {
            match r.next_item() {
                Ok(Some(_)) => continue,
                Ok(None) => panic!("corruption not detected"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(e.contains("corrupt MCAP near byte"), "{e}");
    }
}
