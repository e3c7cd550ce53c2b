//! candump log files (`candump -l` / `can-utils` / python-can `CanutilsLogWriter`):
//! one frame per line, `(1700000000.123456) can0 123#DEADBEEF`.
//!
//! - 3 hex digits = 11-bit standard id, 8 hex digits = 29-bit extended id;
//! - `123#R` is a remote frame; data is 0 to 8 bytes as hex pairs (`.` separators are accepted);
//! - an 8-digit id with bit 29 (`0x20000000`) set is an error frame (kept, flagged);
//! - CAN FD lines (`123##<flags><data>`) are rejected: the sensor network is classic CAN.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// One classic CAN frame with its receive time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// Receive time in microseconds (candump: since the Unix epoch; live: host clock).
    pub t_us: u64,
    /// Identifier (11 or 29 bits).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Remote transmission request (no data).
    pub rtr: bool,
    /// Error frame (the id holds the error class bits).
    pub error: bool,
    /// Data length 0..=8.
    pub len: u8,
    /// Data bytes; only the first `len` are meaningful.
    pub data: [u8; 8],
}

impl CanFrame {
    /// A data frame.
    pub fn new(t_us: u64, id: u32, extended: bool, data: &[u8]) -> Self {
        let len = data.len().min(8);
        let mut d = [0u8; 8];
        d[..len].copy_from_slice(&data[..len]);
        Self {
            t_us,
            id,
            extended,
            rtr: false,
            error: false,
            len: len as u8,
            data: d,
        }
    }

    /// The meaningful data bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// Parses one candump line. Returns the interface name and the frame; `Ok(None)` for blank lines.
pub fn parse_line(line: &str) -> std::result::Result<Option<(String, CanFrame)>, String> {
    let line = line.trim();
    if line.is_empty() {
        return Ok(None);
    }
    let rest = line
        .strip_prefix('(')
        .ok_or("expected '(' timestamp ')' at the start")?;
    let (ts, rest) = rest
        .split_once(')')
        .ok_or("missing ')' after the timestamp")?;
    let t_us = parse_timestamp_us(ts).ok_or_else(|| format!("bad timestamp '{ts}'"))?;
    let mut parts = rest.split_whitespace();
    let iface = parts.next().ok_or("missing interface name")?;
    let frame = parts.next().ok_or("missing frame 'ID#DATA'")?;
    let (id_hex, data_hex) = frame
        .split_once('#')
        .ok_or_else(|| format!("frame '{frame}' has no '#'"))?;
    if data_hex.starts_with('#') {
        return Err("CAN FD frames are not supported (classic CAN only)".into());
    }
    let id = u32::from_str_radix(id_hex, 16).map_err(|_| format!("bad CAN id '{id_hex}'"))?;
    let extended = match id_hex.len() {
        3 => false,
        8 => true,
        n => {
            return Err(format!(
                "CAN id '{id_hex}' has {n} hex digits (3 = standard, 8 = extended)"
            ));
        }
    };
    if !extended && id > 0x7FF {
        return Err(format!("standard CAN id '{id_hex}' exceeds 0x7FF"));
    }
    let error = extended && id & 0x2000_0000 != 0;
    if extended && !error && id > 0x1FFF_FFFF {
        return Err(format!("extended CAN id '{id_hex}' exceeds 0x1FFFFFFF"));
    }
    let mut f = CanFrame::new(t_us, id, extended, &[]);
    f.error = error;
    if data_hex.starts_with('R') || data_hex.starts_with('r') {
        f.rtr = true;
        if let Some(dlc) = data_hex.get(1..).filter(|s| !s.is_empty()) {
            f.len = dlc
                .parse::<u8>()
                .ok()
                .filter(|d| *d <= 8)
                .ok_or_else(|| format!("bad remote DLC '{dlc}'"))?;
        }
        return Ok(Some((iface.to_string(), f)));
    }
    let hex: Vec<u8> = data_hex.bytes().filter(|b| *b != b'.').collect();
    if hex.len() % 2 != 0 {
        return Err(format!("data '{data_hex}' has an odd number of hex digits"));
    }
    if hex.len() > 16 {
        return Err(format!("data '{data_hex}' is longer than 8 bytes"));
    }
    for (i, pair) in hex.chunks(2).enumerate() {
        let s = std::str::from_utf8(pair).map_err(|_| "data is not hex".to_string())?;
        f.data[i] = u8::from_str_radix(s, 16).map_err(|_| format!("bad data byte '{s}'"))?;
    }
    f.len = (hex.len() / 2) as u8;
    // Ignore trailing fields (some tools append flags such as ' T' / ' R').
    Ok(Some((iface.to_string(), f)))
}

fn parse_timestamp_us(ts: &str) -> Option<u64> {
    let (secs, frac) = ts.split_once('.').unwrap_or((ts, ""));
    let secs: u64 = secs.parse().ok()?;
    if !frac.bytes().all(|b| b.is_ascii_digit()) || frac.len() > 9 {
        return None;
    }
    let mut us = 0u64;
    for i in 0..6 {
        us = us * 10 + frac.as_bytes().get(i).map_or(0, |d| u64::from(d - b'0'));
    }
    secs.checked_mul(1_000_000)?.checked_add(us)
}

/// Formats one frame as a candump line (no newline).
pub fn format_line(iface: &str, f: &CanFrame) -> String {
    let mut s = format!(
        "({}.{:06}) {iface} ",
        f.t_us / 1_000_000,
        f.t_us % 1_000_000
    );
    if f.extended || f.error {
        s.push_str(&format!("{:08X}#", f.id));
    } else {
        s.push_str(&format!("{:03X}#", f.id));
    }
    if f.rtr {
        s.push('R');
    } else {
        for b in f.payload() {
            s.push_str(&format!("{b:02X}"));
        }
    }
    s
}

/// Streaming candump log reader.
pub struct CandumpReader {
    path: PathBuf,
    input: Box<dyn BufRead + Send>,
    line_no: u64,
    buf: String,
}

impl std::fmt::Debug for CandumpReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CandumpReader")
            .field("path", &self.path)
            .field("line", &self.line_no)
            .finish()
    }
}

impl CandumpReader {
    /// Opens a log (plain or gzip).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Ok(Self::from_reader(
            path,
            crate::imu_csv::open_maybe_gz(path)?,
        ))
    }

    /// Reads from a stream; `path` is used in messages.
    pub fn from_reader(path: &Path, input: Box<dyn BufRead + Send>) -> Self {
        Self {
            path: path.to_path_buf(),
            input,
            line_no: 0,
            buf: String::new(),
        }
    }

    /// The next frame with its interface name; `Ok(None)` at end of file.
    pub fn next_frame(&mut self) -> Result<Option<(String, CanFrame)>> {
        loop {
            self.buf.clear();
            let n = self
                .input
                .read_line(&mut self.buf)
                .map_err(|e| match e.kind() {
                    std::io::ErrorKind::InvalidData => Error::Candump {
                        path: self.path.clone(),
                        line: self.line_no + 1,
                        message: "not UTF-8 text".into(),
                    },
                    _ => Error::ReadAt {
                        path: self.path.clone(),
                        line: Some(self.line_no + 1),
                        byte_offset: None,
                        source: e,
                    },
                })?;
            if n == 0 {
                return Ok(None);
            }
            self.line_no += 1;
            match parse_line(&self.buf) {
                Ok(Some(x)) => return Ok(Some(x)),
                Ok(None) => continue,
                Err(message) => {
                    return Err(Error::Candump {
                        path: self.path.clone(),
                        line: self.line_no,
                        message,
                    });
                }
            }
        }
    }

    /// Line number of the last line read (1-based).
    pub fn line(&self) -> u64 {
        self.line_no
    }
}

/// Writes candump lines.
#[derive(Debug)]
pub struct CandumpWriter<W: Write> {
    out: W,
    iface: String,
}

impl<W: Write> CandumpWriter<W> {
    /// Every line names `iface`.
    pub fn new(out: W, iface: &str) -> Self {
        Self {
            out,
            iface: iface.to_string(),
        }
    }

    /// Writes one frame.
    pub fn write_frame(&mut self, f: &CanFrame) -> std::io::Result<()> {
        writeln!(self.out, "{}", format_line(&self.iface, f))
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_format_round_trip() {
        let lines = [
            "(1700000000.123456) can0 123#DEADBEEF",
            "(1700000000.000001) vcan0 1ABCDEF0#0102",
            "(0.100000) can0 7FF#",
            "(5.000000) can1 010#R",
        ];
        for l in lines {
            let (iface, f) = parse_line(l).unwrap().unwrap();
            assert_eq!(format_line(&iface, &f), l);
        }
        let (_, f) = parse_line("(1700000000.123456) can0 123#DE.AD.BE.EF")
            .unwrap()
            .unwrap();
        assert_eq!(f.t_us, 1_700_000_000_123_456);
        assert_eq!(
            (f.id, f.extended, f.payload()),
            (0x123, false, &[0xDE, 0xAD, 0xBE, 0xEF][..])
        );
        let (_, f) = parse_line("(1.5) can0 20000080#0000000000000000")
            .unwrap()
            .unwrap();
        assert!(f.error && f.t_us == 1_500_000);
    }

    #[test]
    fn bad_lines() {
        for (l, want) in [
            ("1.0 can0 123#00", "'('"),
            ("(x) can0 123#00", "timestamp"),
            ("(1.0) can0 12#00", "hex digits"),
            ("(1.0) can0 123#0", "odd"),
            ("(1.0) can0 123#001122334455667788", "longer than 8"),
            ("(1.0) can0 123##1DEAD", "FD"),
            ("(1.0) can0 923#00", "0x7FF"),
            ("(1.0) can0", "missing frame"),
        ] {
            let e = parse_line(l).unwrap_err();
            assert!(e.contains(want), "{l}: {e}");
        }
        let mut r = CandumpReader::from_reader(
            Path::new("x.log"),
            Box::new(std::io::Cursor::new(
                b"(1.0) can0 123#00\n\n(2.0) can0 1#00\n".to_vec(),
            )),
        );
        assert!(r.next_frame().unwrap().is_some());
        let e = r.next_frame().unwrap_err().to_string();
        assert!(e.starts_with("x.log:3: bad candump line"), "{e}");
    }

    /// A gzip log cut short: its complete lines are read, then an error names the next line.
    #[test]
    fn a_truncated_gzip_log_names_the_line() {
        use std::io::Write;
        let mut text = String::new();
        for k in 0..3000 {
            text.push_str(&format!(
                "({}.{:06}) can0 1{:02X}#0102{:04X}\n",
                k / 1000,
                k % 1000 * 1000,
                k % 32,
                k
            ));
        }
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(text.as_bytes()).unwrap();
        let full = gz.finish().unwrap();
        let cut = full[..full.len() / 2].to_vec();
        let mut recovered = Vec::new();
        let _ = std::io::Read::read_to_end(
            &mut flate2::read::MultiGzDecoder::new(&cut[..]),
            &mut recovered,
        );
        let complete = recovered.iter().filter(|&&b| b == b'\n').count() as u64;
        let mut r = CandumpReader::from_reader(
            Path::new("cut.log.gz"),
            Box::new(std::io::BufReader::new(flate2::read::MultiGzDecoder::new(
                std::io::Cursor::new(cut),
            ))),
        );
        let mut frames = 0u64;
        let e = loop {
            match r.next_frame() {
                Ok(Some(_)) => frames += 1,
                Ok(None) => panic!("a truncated stream is an error, not a silent end"),
                Err(e) => break e.to_string(),
            }
        };
        assert_eq!(frames, complete);
        assert!(
            e.starts_with(&format!("cut.log.gz:{}: read failed", complete + 1))
                && e.contains("truncated or corrupt"),
            "{e}"
        );
    }
}
