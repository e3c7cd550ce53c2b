//! Streaming reader for imu-csv recordings (`docs/FORMATS.md` §1), plain or gzip.
//!
//! The reader keeps one record in memory at a time, so a recording of any length streams
//! through in constant memory. Each row becomes one [`ImuSample`] per sensor that has a value
//! in that row, plus the ground truth found in the row.
//!
//! Time: the `t` column (seconds) is kept as read in [`CsvRow::t_s`]; the samples' `t_us` is
//! microseconds since the first row, so recordings with large epoch times keep µs resolution.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Cursor, Read};
use std::path::{Path, PathBuf};

use imu_core::ImuSample;

use crate::error::{Error, Result, io_err};

/// Metadata from `# key: value` lines before the header.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CsvMetadata {
    /// Every `key: value` pair in file order (unknown keys included).
    pub entries: Vec<(String, String)>,
    /// The `rate_hz` entry, when present and numeric (nominal sample rate in Hz).
    pub rate_hz: Option<f64>,
}

impl CsvMetadata {
    /// The value of the first entry named `key`.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.entries
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Column indices of one sensor's axes (`None` = no such column).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CsvSensorColumns {
    /// Sensor name (the column prefix).
    pub name: String,
    /// `acc_x`, `acc_y`, `acc_z` columns.
    pub acc: [Option<usize>; 3],
    /// `gyr_x`, `gyr_y`, `gyr_z` columns (a 2-axis gyro lacks `gyr_z`).
    pub gyr: [Option<usize>; 3],
    /// `mag_x`, `mag_y`, `mag_z` columns.
    pub mag: [Option<usize>; 3],
}

impl CsvSensorColumns {
    /// Whether the sensor has a magnetometer column.
    pub fn has_mag(&self) -> bool {
        self.mag.iter().any(Option::is_some)
    }
}

/// What the header says is in the file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CsvLayout {
    /// Column names in file order.
    pub columns: Vec<String>,
    /// Index of `t`.
    pub t: usize,
    /// Sensors in order of first appearance.
    pub sensors: Vec<CsvSensorColumns>,
    /// Ground-truth orientations: name and the `quat_w, x, y, z` columns.
    pub gt_quats: Vec<(String, [usize; 4])>,
    /// Ground-truth hinge angles: joint name and the `gt.<joint>.angle` column.
    pub gt_joints: Vec<(String, usize)>,
    /// The `gt.movement` column.
    pub movement: Option<usize>,
}

impl CsvLayout {
    /// Sensor names in order.
    pub fn sensor_names(&self) -> Vec<String> {
        self.sensors.iter().map(|s| s.name.clone()).collect()
    }

    /// Whether the file has any ground truth.
    pub fn has_ground_truth(&self) -> bool {
        !self.gt_quats.is_empty() || !self.gt_joints.is_empty()
    }
}

/// One data row.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvRow {
    /// Line number in the file (1-based, comment lines included).
    pub line: u64,
    /// The `t` value as written, seconds.
    pub t_s: f64,
    /// Per sensor (same order as [`CsvLayout::sensors`]): the sample, or `None` when the row has
    /// no value for that sensor. Axes without a value are `NAN`.
    pub samples: Vec<Option<ImuSample>>,
    /// Per [`CsvLayout::gt_quats`] entry: `[w, x, y, z]` or `None` when absent in this row.
    pub gt_quats: Vec<Option<[f32; 4]>>,
    /// Per [`CsvLayout::gt_joints`] entry: angle in rad, or `None`.
    pub gt_joint_rad: Vec<Option<f32>>,
    /// `gt.movement == 1`, when the column exists and has a value.
    pub movement: Option<bool>,
}

/// Streaming imu-csv reader.
pub struct ImuCsvReader {
    path: PathBuf,
    reader: csv::Reader<Box<dyn Read + Send>>,
    metadata: CsvMetadata,
    layout: CsvLayout,
    lines_before_header: u64,
    /// Bytes of the comment and blank lines before the header (the CSV parser counts from it).
    bytes_before_header: u64,
    record: csv::ByteRecord,
    t0_s: Option<f64>,
    prev_t_s: f64,
}

impl std::fmt::Debug for ImuCsvReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImuCsvReader")
            .field("path", &self.path)
            .field("layout", &self.layout)
            .finish_non_exhaustive()
    }
}

/// Whether a file starts with the gzip magic bytes.
pub fn is_gzip(path: &Path) -> Result<bool> {
    let mut f = File::open(path).map_err(|e| io_err(path, "open", e))?;
    let mut magic = [0u8; 2];
    let mut got = 0;
    while got < 2 {
        match f.read(&mut magic[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io_err(path, "read", e)),
        }
    }
    Ok(got == 2 && magic == [0x1f, 0x8b])
}

/// Opens a file for streaming, transparently decompressing gzip (detected by content).
pub fn open_maybe_gz(path: &Path) -> Result<Box<dyn BufRead + Send>> {
    Ok(open_counted(path)?.0)
}

/// How much of a file its reader has taken from the disk, for progress bars: the file's own
/// bytes (compressed ones for gzip), so `read` counts up to `len` whatever the content. Reads
/// run ahead of what has been parsed by at most the readers' buffers (64 KiB each).
#[derive(Debug, Clone)]
pub struct FileProgress {
    read: std::sync::Arc<std::sync::atomic::AtomicU64>,
    len: Option<u64>,
}

impl FileProgress {
    /// Bytes of the file read so far and its length (when the file system gives one).
    pub fn get(&self) -> (u64, Option<u64>) {
        (
            self.read.load(std::sync::atomic::Ordering::Relaxed),
            self.len,
        )
    }
}

/// A reader that counts the bytes it passes on.
struct Counted<R> {
    inner: R,
    read: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read
            .fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
}

/// [`open_maybe_gz`] with the [`FileProgress`] of the file under it.
pub fn open_counted(path: &Path) -> Result<(Box<dyn BufRead + Send>, FileProgress)> {
    let gz = is_gzip(path)?;
    let f = File::open(path).map_err(|e| io_err(path, "open", e))?;
    let progress = FileProgress {
        read: Default::default(),
        len: f.metadata().ok().map(|m| m.len()),
    };
    let f = Counted {
        inner: f,
        read: progress.read.clone(),
    };
    let reader: Box<dyn BufRead + Send> = if gz {
        Box::new(BufReader::with_capacity(
            1 << 16,
            flate2::read::MultiGzDecoder::new(BufReader::new(f)),
        ))
    } else {
        Box::new(BufReader::with_capacity(1 << 16, f))
    };
    Ok((reader, progress))
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

fn axis_index(axis: &str) -> Option<usize> {
    match axis {
        "x" => Some(0),
        "y" => Some(1),
        "z" => Some(2),
        _ => None,
    }
}

/// Parses a header line into a layout. `line` is used for error messages.
pub fn parse_header(path: &Path, line: u64, columns: Vec<String>) -> Result<CsvLayout> {
    let header_err = |column: &str, message: String| Error::CsvHeader {
        path: path.to_path_buf(),
        line,
        column: column.to_string(),
        message,
    };
    let mut layout = CsvLayout {
        columns: columns.clone(),
        ..CsvLayout::default()
    };
    let mut t = None;
    let mut seen = BTreeMap::new();
    let mut gt_quats: Vec<(String, [Option<usize>; 4])> = Vec::new();
    for (i, col) in columns.iter().enumerate() {
        let col = col.trim();
        if let Some(first) = seen.insert(col.to_string(), i) {
            return Err(header_err(
                col,
                format!("duplicate column (also column {})", first + 1),
            ));
        }
        if col == "t" {
            t = Some(i);
            continue;
        }
        if col == "gt.movement" {
            layout.movement = Some(i);
            continue;
        }
        if let Some(rest) = col.strip_prefix("gt.") {
            if let Some((name, q)) = rest.rsplit_once('.') {
                let comp = match q {
                    "quat_w" => Some(0),
                    "quat_x" => Some(1),
                    "quat_y" => Some(2),
                    "quat_z" => Some(3),
                    _ => None,
                };
                if let Some(comp) = comp {
                    if !valid_name(name) {
                        return Err(header_err(
                            col,
                            "sensor name must be letters, digits, '_' or '-'".into(),
                        ));
                    }
                    let pos = match gt_quats.iter().position(|(n, _)| n == name) {
                        Some(p) => p,
                        None => {
                            gt_quats.push((name.to_string(), [None; 4]));
                            gt_quats.len() - 1
                        }
                    };
                    gt_quats[pos].1[comp] = Some(i);
                } else if q == "angle" && valid_name(name) {
                    layout.gt_joints.push((name.to_string(), i));
                }
            }
            // Other gt.* columns are ground truth we do not score: ignored.
            continue;
        }
        let Some((name, q)) = col.split_once('.') else {
            continue;
        };
        let Some((quantity, axis)) = q.split_once('_') else {
            continue;
        };
        if !matches!(quantity, "acc" | "gyr" | "mag") {
            continue; // an extra column, e.g. "imu.temp"
        }
        let Some(axis) = axis_index(axis) else {
            return Err(header_err(
                col,
                format!("axis must be x, y or z, not '{axis}'"),
            ));
        };
        if !valid_name(name) {
            return Err(header_err(
                col,
                "sensor name must be letters, digits, '_' or '-'".into(),
            ));
        }
        let pos = match layout.sensors.iter().position(|s| s.name == name) {
            Some(p) => p,
            None => {
                layout.sensors.push(CsvSensorColumns {
                    name: name.to_string(),
                    acc: [None; 3],
                    gyr: [None; 3],
                    mag: [None; 3],
                });
                layout.sensors.len() - 1
            }
        };
        let s = &mut layout.sensors[pos];
        match quantity {
            "acc" => s.acc[axis] = Some(i),
            "gyr" => s.gyr[axis] = Some(i),
            _ => s.mag[axis] = Some(i),
        }
    }
    layout.t = t.ok_or_else(|| header_err("", "no 't' column (time in seconds)".into()))?;
    for s in &layout.sensors {
        if s.acc.iter().any(Option::is_none) && s.acc.iter().any(Option::is_some) {
            let col = format!("{}.acc_*", s.name);
            return Err(header_err(
                &col,
                "accelerometer needs all of acc_x, acc_y, acc_z".into(),
            ));
        }
    }
    for (name, cols) in gt_quats {
        let mut out = [0usize; 4];
        for (k, c) in cols.iter().enumerate() {
            match c {
                Some(c) => out[k] = *c,
                None => {
                    let missing = format!("gt.{name}.quat_{}", ["w", "x", "y", "z"][k]);
                    return Err(header_err(
                        &missing,
                        "missing (ground truth needs quat_w, quat_x, quat_y, quat_z)".into(),
                    ));
                }
            }
        }
        layout.gt_quats.push((name, out));
    }
    if layout.sensors.is_empty() {
        return Err(header_err(
            "",
            "no sensor columns ('<sensor>.acc_x', '<sensor>.gyr_x', ...)".into(),
        ));
    }
    Ok(layout)
}

impl ImuCsvReader {
    /// Opens `path` (plain or gzip), reads the metadata and the header.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let input = open_maybe_gz(path)?;
        Self::from_reader(path, input)
    }

    /// Reads from any buffered stream; `path` is only used in messages.
    pub fn from_reader(path: &Path, mut input: Box<dyn BufRead + Send>) -> Result<Self> {
        let mut metadata = CsvMetadata::default();
        let mut lines_before_header = 0u64;
        let mut bytes_before_header = 0u64;
        let mut header = Vec::new();
        loop {
            header.clear();
            let n = input
                .read_until(b'\n', &mut header)
                .map_err(|source| Error::ReadAt {
                    path: path.to_path_buf(),
                    line: Some(lines_before_header + 1),
                    byte_offset: Some(bytes_before_header),
                    source,
                })?;
            if n == 0 {
                return Err(Error::CsvHeader {
                    path: path.to_path_buf(),
                    line: lines_before_header + 1,
                    column: String::new(),
                    message: "file ends before the header line".into(),
                });
            }
            let text = String::from_utf8_lossy(&header);
            let trimmed = text.trim();
            if let Some(comment) = trimmed.strip_prefix('#') {
                lines_before_header += 1;
                bytes_before_header += n as u64;
                if let Some((k, v)) = comment.split_once(':') {
                    let (k, v) = (k.trim().to_string(), v.trim().to_string());
                    if k == "rate_hz" {
                        metadata.rate_hz =
                            v.parse().ok().filter(|r: &f64| r.is_finite() && *r > 0.0);
                    }
                    metadata.entries.push((k, v));
                }
                continue;
            }
            if trimmed.is_empty() {
                lines_before_header += 1;
                bytes_before_header += n as u64;
                continue;
            }
            break;
        }
        let stream: Box<dyn Read + Send> = Box::new(Cursor::new(header).chain(input));
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(stream);
        let line = lines_before_header + 1;
        let columns: Vec<String> = reader
            .headers()
            .map_err(|e| Error::CsvHeader {
                path: path.to_path_buf(),
                line,
                column: String::new(),
                message: e.to_string(),
            })?
            .iter()
            .map(str::to_string)
            .collect();
        let layout = parse_header(path, line, columns)?;
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            metadata,
            layout,
            lines_before_header,
            bytes_before_header,
            record: csv::ByteRecord::new(),
            t0_s: None,
            prev_t_s: f64::NEG_INFINITY,
        })
    }

    /// The `# key: value` metadata.
    pub fn metadata(&self) -> &CsvMetadata {
        &self.metadata
    }

    /// The header's layout.
    pub fn layout(&self) -> &CsvLayout {
        &self.layout
    }

    /// The file name used in messages.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// An empty row shaped for this file, to pass to [`Self::read_row`].
    pub fn new_row(&self) -> CsvRow {
        CsvRow {
            line: 0,
            t_s: 0.0,
            samples: vec![None; self.layout.sensors.len()],
            gt_quats: vec![None; self.layout.gt_quats.len()],
            gt_joint_rad: vec![None; self.layout.gt_joints.len()],
            movement: None,
        }
    }

    /// Reads the next data row into `row` (reusing its buffers). `Ok(false)` at end of file.
    pub fn read_row(&mut self, row: &mut CsvRow) -> Result<bool> {
        let more = self
            .reader
            .read_byte_record(&mut self.record)
            .map_err(|e| {
                let message = match e.kind() {
                    csv::ErrorKind::UnequalLengths {
                        expected_len, len, ..
                    } => {
                        format!("{len} fields, the header has {expected_len}")
                    }
                    _ => e.to_string(),
                };
                let (line, byte_offset) = e
                    .position()
                    .map(|p| {
                        (
                            p.line() + self.lines_before_header,
                            p.byte() + self.bytes_before_header,
                        )
                    })
                    .unwrap_or((0, 0));
                match e.into_kind() {
                    // No position in the error: the parser's own is how far the text was read
                    // (inside the record that could not be completed).
                    csv::ErrorKind::Io(source) => {
                        let at = self.reader.position();
                        Error::ReadAt {
                            path: self.path.clone(),
                            line: Some(at.line() + self.lines_before_header),
                            byte_offset: Some(at.byte() + self.bytes_before_header),
                            source,
                        }
                    }
                    _ => Error::CsvRecord {
                        path: self.path.clone(),
                        line,
                        byte_offset,
                        message,
                    },
                }
            })?;
        if !more {
            return Ok(false);
        }
        let line = self.record.position().map_or(0, |p| p.line()) + self.lines_before_header;
        row.line = line;
        let t_s = self.field(line, self.layout.t)?;
        if !t_s.is_finite() {
            return Err(self.field_err(line, self.layout.t, "t must have a value"));
        }
        if t_s <= self.prev_t_s {
            return Err(self.field_err(
                line,
                self.layout.t,
                &format!("t must increase strictly (previous row: {})", self.prev_t_s),
            ));
        }
        self.prev_t_s = t_s;
        let t0 = *self.t0_s.get_or_insert(t_s);
        let t_us = ((t_s - t0) * 1e6).round() as u64;
        row.t_s = t_s;
        row.samples.resize(self.layout.sensors.len(), None);
        for si in 0..self.layout.sensors.len() {
            let mut s = ImuSample::empty(t_us);
            let mut any = false;
            for axis in 0..3 {
                let cols = &self.layout.sensors[si];
                let (a, g, m) = (cols.acc[axis], cols.gyr[axis], cols.mag[axis]);
                if let Some(c) = a {
                    s.acc_m_s2[axis] = self.field(line, c)? as f32;
                    any |= !s.acc_m_s2[axis].is_nan();
                }
                if let Some(c) = g {
                    s.gyr_rad_s[axis] = self.field(line, c)? as f32;
                    any |= !s.gyr_rad_s[axis].is_nan();
                }
                if let Some(c) = m {
                    s.mag[axis] = self.field(line, c)? as f32;
                    any |= !s.mag[axis].is_nan();
                }
            }
            row.samples[si] = any.then_some(s);
        }
        row.gt_quats.resize(self.layout.gt_quats.len(), None);
        for gi in 0..self.layout.gt_quats.len() {
            let cols = self.layout.gt_quats[gi].1;
            let mut q = [0f32; 4];
            for k in 0..4 {
                q[k] = self.field(line, cols[k])? as f32;
            }
            row.gt_quats[gi] = q.iter().all(|v| v.is_finite()).then_some(q);
        }
        row.gt_joint_rad.resize(self.layout.gt_joints.len(), None);
        for ji in 0..self.layout.gt_joints.len() {
            let v = self.field(line, self.layout.gt_joints[ji].1)? as f32;
            row.gt_joint_rad[ji] = v.is_finite().then_some(v);
        }
        row.movement = match self.layout.movement {
            Some(c) => {
                let v = self.field(line, c)?;
                if v.is_nan() { None } else { Some(v >= 0.5) }
            }
            None => None,
        };
        Ok(true)
    }

    fn field_err(&self, line: u64, col: usize, message: &str) -> Error {
        Error::CsvField {
            path: self.path.clone(),
            line,
            column: self.layout.columns[col].clone(),
            value: String::from_utf8_lossy(self.record.get(col).unwrap_or_default()).into_owned(),
            message: message.to_string(),
        }
    }

    /// Field `col` as a number; empty or `nan` = NAN.
    fn field(&self, line: u64, col: usize) -> Result<f64> {
        let raw = self.record.get(col).unwrap_or_default();
        if raw.is_empty() {
            return Ok(f64::NAN);
        }
        let parsed = std::str::from_utf8(raw)
            .ok()
            .and_then(|s| s.parse::<f64>().ok());
        match parsed {
            Some(v) if v.is_nan() || v.is_finite() => Ok(v),
            Some(_) => Err(self.field_err(line, col, "infinite value")),
            None => Err(self.field_err(line, col, "not a number")),
        }
    }
}

impl Iterator for ImuCsvReader {
    type Item = Result<CsvRow>;

    fn next(&mut self) -> Option<Self::Item> {
        let mut row = self.new_row();
        match self.read_row(&mut row) {
            Ok(true) => Some(Ok(row)),
            Ok(false) => None,
            Err(e) => Some(Err(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(text: &str) -> Result<ImuCsvReader> {
        ImuCsvReader::from_reader(
            Path::new("test.csv"),
            Box::new(Cursor::new(text.as_bytes().to_vec())),
        )
    }

    #[test]
    fn reads_metadata_any_order_and_missing_values() {
        let text = "# rate_hz: 100\n# source: test\nimu.gyr_y,t,imu.acc_x,imu.acc_y,imu.acc_z,imu.gyr_x,gt.imu.quat_w,gt.imu.quat_x,gt.imu.quat_y,gt.imu.quat_z,gt.movement,gt.elbow.angle\n\
                    0.2,10.0,1,2,3,0.1,1,0,0,0,1,0.5\n\
                    ,10.01,nan,,,,,,,,0,\n";
        let mut r = reader(text).unwrap();
        assert_eq!(r.metadata().rate_hz, Some(100.0));
        assert_eq!(r.metadata().get("source"), Some("test"));
        let l = r.layout().clone();
        assert_eq!(l.t, 1);
        assert_eq!(l.sensors.len(), 1);
        assert_eq!(l.sensors[0].gyr, [Some(5), Some(0), None]);
        let rows: Vec<CsvRow> = r.by_ref().collect::<Result<_>>().unwrap();
        assert_eq!(rows.len(), 2);
        let s = rows[0].samples[0].unwrap();
        assert_eq!(s.t_us, 0);
        assert_eq!(s.acc_m_s2, [1.0, 2.0, 3.0]);
        assert_eq!(s.gyr_rad_s[0], 0.1);
        assert_eq!(s.gyr_rad_s[1], 0.2);
        assert!(s.gyr_rad_s[2].is_nan());
        assert_eq!(rows[0].gt_quats[0], Some([1.0, 0.0, 0.0, 0.0]));
        assert_eq!(rows[0].movement, Some(true));
        assert_eq!(rows[0].gt_joint_rad[0], Some(0.5));
        assert_eq!(rows[0].line, 4);
        assert_eq!(rows[1].samples[0], None);
        assert_eq!(rows[1].gt_quats[0], None);
        assert_eq!(rows[1].movement, Some(false));
        assert_eq!(rows[1].line, 5);
    }

    #[test]
    fn non_numeric_field_names_line_and_column() {
        let mut r = reader("# a: b\nt,s.gyr_x\n0,1\n1,abc\n").unwrap();
        r.next().unwrap().unwrap();
        let e = r.next().unwrap().unwrap_err().to_string();
        assert_eq!(e, "test.csv:4: column 's.gyr_x': value 'abc': not a number");
    }

    #[test]
    fn header_errors() {
        let e = reader("x,s.gyr_x\n").unwrap_err().to_string();
        assert!(
            e.contains("test.csv:1: bad header") && e.contains("no 't' column"),
            "{e}"
        );
        let e = reader("#c\nt,s.gyr_x,s.gyr_x\n").unwrap_err().to_string();
        assert!(
            e.contains("test.csv:2: bad header column 's.gyr_x': duplicate"),
            "{e}"
        );
        let e = reader("t,s.gyr_q\n").unwrap_err().to_string();
        assert!(e.contains("'s.gyr_q'"), "{e}");
        let e = reader("t,s.gyr_x,gt.s.quat_w\n").unwrap_err().to_string();
        assert!(e.contains("gt.s.quat_x"), "{e}");
        let e = reader("t,a\n").unwrap_err().to_string();
        assert!(e.contains("no sensor columns"), "{e}");
    }

    #[test]
    fn record_errors_and_time_order() {
        let mut r = reader("t,s.gyr_x\n0,1\n1\n").unwrap();
        r.next().unwrap().unwrap();
        let e = r.next().unwrap().unwrap_err().to_string();
        assert!(e.starts_with("test.csv:3 (byte "), "{e}");
        assert!(e.contains("1 fields, the header has 2"), "{e}");
        let mut r = reader("t,s.gyr_x\n1,1\n1,2\n").unwrap();
        r.next().unwrap().unwrap();
        let e = r.next().unwrap().unwrap_err().to_string();
        assert!(
            e.contains("test.csv:3: column 't'") && e.contains("increase"),
            "{e}"
        );
    }

    #[test]
    fn reads_gzip() {
        use std::io::Write;
        let dir = std::env::temp_dir().join(format!("imu-io-gz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.csv.gz");
        let mut gz =
            flate2::write::GzEncoder::new(File::create(&p).unwrap(), flate2::Compression::fast());
        gz.write_all(b"# rate_hz: 50\nt,a.gyr_x,a.gyr_y\n0,1,2\n0.02,3,4\n")
            .unwrap();
        gz.finish().unwrap();
        let r = ImuCsvReader::open(&p).unwrap();
        assert_eq!(r.metadata().rate_hz, Some(50.0));
        let rows: Vec<_> = r.collect::<Result<Vec<_>>>().unwrap();
        assert_eq!(rows[1].samples[0].unwrap().gyr_rad_s[1], 4.0);
        assert_eq!(rows[1].samples[0].unwrap().t_us, 20_000);
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// A gzip file cut short: the rows before the cut are read, then one error naming the line
    /// and the byte (of the decompressed text, comment lines included) where the text ended.
    #[test]
    fn a_truncated_gzip_names_the_line_and_byte_it_ended_at() {
        use std::io::Write;
        let mut text = String::from("# rate_hz: 100\n# source: cut\nt,a.gyr_x,a.gyr_y\n");
        for k in 0..4000 {
            text.push_str(&format!(
                "{:.2},{}.25,{}.5\n",
                k as f64 * 0.01,
                k % 7,
                k % 11
            ));
        }
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(text.as_bytes()).unwrap();
        let full = gz.finish().unwrap();
        let cut = &full[..full.len() / 2];
        // What a streaming decoder recovers from the cut file: the lines the reader must deliver.
        let mut recovered = Vec::new();
        let _ =
            std::io::Read::read_to_end(&mut flate2::read::MultiGzDecoder::new(cut), &mut recovered);
        assert!(recovered.len() > 1000 && recovered.len() < text.len());
        let complete_lines = recovered.iter().filter(|&&b| b == b'\n').count() as u64;
        let r = ImuCsvReader::from_reader(
            Path::new("cut.csv.gz"),
            Box::new(std::io::BufReader::new(flate2::read::MultiGzDecoder::new(
                Cursor::new(cut.to_vec()),
            ))),
        )
        .unwrap();
        let mut rows = 0u64;
        let mut err = None;
        for row in r {
            match row {
                Ok(_) => rows += 1,
                Err(e) => {
                    err = Some(e);
                    break;
                }
            }
        }
        let err = err.expect("a truncated stream is an error, not a silent end");
        // Three lines before the data; a partial last line is not a row.
        assert_eq!(rows, complete_lines - 3);
        match &err {
            Error::ReadAt {
                line, byte_offset, ..
            } => {
                assert_eq!(*line, Some(complete_lines + 1));
                assert_eq!(*byte_offset, Some(recovered.len() as u64));
            }
            other => panic!("wrong error: {other}"),
        }
        let msg = err.to_string();
        assert!(
            msg.starts_with(&format!("cut.csv.gz:{} (byte ", complete_lines + 1))
                && msg.contains("truncated or corrupt"),
            "{msg}"
        );
    }
}
