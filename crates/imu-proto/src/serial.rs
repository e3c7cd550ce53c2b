//! Master → PC serial frames: encoder and streaming decoder.
//!
//! The byte layout is specified in `docs/protocol.md` (§ Serial); this module is its
//! implementation. In short: a frame body (version, master sequence number, master timestamp,
//! records, CRC-32) is COBS-encoded and terminated by one `0x00` byte.

use crate::error::Error;
use crate::record::{GyroRaw, ModuleId, ModuleRecord, RecordFlags, StatusRaw};
use crc::{CRC_32_ISO_HDLC, Crc};

/// The format version this crate writes and reads (frame byte 0).
pub const FORMAT_VERSION: u8 = 1;

/// Most records one frame carries.
pub const MAX_RECORDS: usize = 32;

/// The serial link's default baud rate (bit/s, 8N1; docs/protocol.md §1.1): what a master
/// runs at unless configured otherwise, and what `imu-cli record` and the GUI open with.
pub const DEFAULT_BAUD: u32 = 115_200;

/// Frame header length in bytes: version (1), sequence (2), timestamp (4), record count (1).
pub const HEADER_LEN: usize = 8;

/// CRC trailer length in bytes.
pub const CRC_LEN: usize = 4;

/// Smallest valid frame body (no records): header + CRC.
pub const MIN_BODY_LEN: usize = HEADER_LEN + CRC_LEN;

/// Largest record on the wire: header (3) + 5-byte age + acc (6) + digital gyro (6) + mag (6) +
/// status (3).
pub const MAX_RECORD_LEN: usize = 3 + 5 + 6 + 6 + 6 + 3;

/// Largest frame body (before COBS): a full frame of largest records.
pub const MAX_BODY_LEN: usize = HEADER_LEN + MAX_RECORDS * MAX_RECORD_LEN + CRC_LEN;

/// Largest COBS-encoded frame, without the `0x00` delimiter. A [`FrameDecoder`] with at least
/// this capacity decodes every valid frame.
pub const MAX_ENCODED_LEN: usize = cobs::max_encoding_length(MAX_BODY_LEN);

/// Largest frame on the wire including its delimiter: an encoder output buffer of this size
/// always suffices.
pub const MAX_WIRE_LEN: usize = MAX_ENCODED_LEN + 1;

/// The frame CRC: CRC-32/ISO-HDLC (the zlib / Ethernet CRC-32: poly `0x04C11DB7`, init and
/// xorout `0xFFFFFFFF`, reflected in and out, check value `0xCBF43926` for `"123456789"`).
///
/// With the `std` feature the slice-by-16 implementation is used (16 KiB of tables); without it
/// one 1 KiB table keeps microcontroller flash small. Both compute the same CRC. Frames are
/// checked and sealed with [`crc32`], which computes this CRC faster on hosts.
pub const CRC: Crc<u32, CrcTable> = Crc::<u32, CrcTable>::new(&CRC_32_ISO_HDLC);

/// The frame CRC ([`CRC`]) of `bytes`, as the encoder writes it and the decoder checks it.
///
/// With the `std` feature it is computed by `crc32fast`: carry-less multiplication where the
/// CPU has it (detected at run time), its own slice-by-16 tables otherwise; on x86-64 a sixth of
/// the table lookups' instructions for a 32-module frame. Without `std` it is [`CRC`]. Both
/// give the same value (tested on every length up to 600 bytes).
#[inline]
pub fn crc32(bytes: &[u8]) -> u32 {
    #[cfg(feature = "std")]
    {
        crc32fast::hash(bytes)
    }
    #[cfg(not(feature = "std"))]
    {
        CRC.checksum(bytes)
    }
}

/// Lookup-table layout of [`CRC`].
#[cfg(feature = "std")]
pub type CrcTable = crc::Table<16>;
/// Lookup-table layout of [`CRC`].
#[cfg(not(feature = "std"))]
pub type CrcTable = crc::Table<1>;

/// Record content byte, bits 0–1: gyroscope kind.
const GYRO_MASK: u8 = 0b11;
const GYRO_NONE: u8 = 0;
const GYRO_ADC2: u8 = 1;
const GYRO_DIGITAL3: u8 = 2;
/// Content byte bit 2: accelerometer present.
const HAS_ACC: u8 = 1 << 2;
/// Content byte bit 3: magnetometer present.
const HAS_MAG: u8 = 1 << 3;
/// Content byte bit 4: status present.
const HAS_STATUS: u8 = 1 << 4;
/// Content byte bit 5: [`RecordFlags::STALE`].
const WIRE_STALE: u8 = 1 << 5;
/// Content byte bit 6: [`RecordFlags::OVERRUN`].
const WIRE_OVERRUN: u8 = 1 << 6;
/// Content byte bit 7 is reserved (0).
const CONTENT_RESERVED: u8 = 1 << 7;
/// Module byte bits 5–7 are reserved (0).
const MODULE_RESERVED: u8 = !0x1F;

/// The [`RecordFlags`] bits a content byte carries: its STALE and OVERRUN bits are the flags'
/// bits 0 and 1 moved up by five, so they are one shift and mask away.
#[inline(always)]
const fn record_flags(content: u8) -> u8 {
    const _: () =
        assert!(WIRE_STALE >> 5 == RecordFlags::STALE && WIRE_OVERRUN >> 5 == RecordFlags::OVERRUN);
    (content >> 5) & (RecordFlags::STALE | RecordFlags::OVERRUN)
}

/// One decoded (or to-be-encoded) master frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Format version (frame byte 0); [`FORMAT_VERSION`] for every frame this crate decodes.
    pub version: u8,
    /// Master frame sequence number, incremented by one per frame sent (wrapping), so a
    /// receiver sees dropped frames.
    pub seq: u16,
    /// Master clock when the frame was assembled, in microseconds (wraps at 2³² µs).
    pub t_us: u32,
    /// The module records, at most [`MAX_RECORDS`].
    pub records: heapless::Vec<ModuleRecord, MAX_RECORDS>,
}

impl Frame {
    /// An empty frame of the current [`FORMAT_VERSION`].
    pub const fn new(seq: u16, t_us: u32) -> Self {
        Self {
            version: FORMAT_VERSION,
            seq,
            t_us,
            records: heapless::Vec::new(),
        }
    }

    /// Encodes this frame into `out` (COBS + trailing `0x00`); see [`encode_frame`].
    ///
    /// # Errors
    /// [`Error::UnsupportedVersion`] when `version` is not [`FORMAT_VERSION`], otherwise as
    /// [`encode_frame`].
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, Error> {
        if self.version != FORMAT_VERSION {
            return Err(Error::UnsupportedVersion {
                version: self.version,
            });
        }
        encode_frame(self.seq, self.t_us, &self.records, out)
    }
}

/// Bytes one record takes in the frame body (before COBS), given the frame's timestamp.
pub fn record_len(record: &ModuleRecord, frame_t_us: u32) -> usize {
    let age = frame_t_us.wrapping_sub(record.t_us);
    3 + varint_len(age)
        + if record.acc.is_some() { 6 } else { 0 }
        + match record.gyro {
            None => 0,
            Some(GyroRaw::Adc2(_)) => 4,
            Some(GyroRaw::Digital3(_)) => 6,
        }
        + if record.mag.is_some() { 6 } else { 0 }
        + if record.status.is_some() { 3 } else { 0 }
}

const fn varint_len(v: u32) -> usize {
    match v {
        0..0x80 => 1,
        0x80..0x4000 => 2,
        0x4000..0x20_0000 => 3,
        0x20_0000..0x1000_0000 => 4,
        _ => 5,
    }
}

/// Writes sequentially into a fixed slice; every write is bounds-checked.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) -> Option<()> {
        let end = self.pos.checked_add(bytes.len())?;
        self.buf.get_mut(self.pos..end)?.copy_from_slice(bytes);
        self.pos = end;
        Some(())
    }

    fn put_i16s(&mut self, v: &[i16]) -> Option<()> {
        for x in v {
            self.put(&x.to_le_bytes())?;
        }
        Some(())
    }
}

/// Encodes one master frame into `out`: the frame body (header, `records`, CRC-32) COBS-encoded,
/// followed by the `0x00` delimiter. Returns the number of bytes written.
///
/// `seq` is the master frame counter, `t_us` the master clock in µs when the frame was
/// assembled; each record's own `t_us` is sent as its age relative to `t_us` (wrapping), so any
/// value round-trips.
///
/// # Errors
/// - [`Error::TooManyRecords`] for more than [`MAX_RECORDS`] records,
/// - [`Error::UnencodableFlags`] when a record has flag bits other than STALE and OVERRUN,
/// - [`Error::BufferTooSmall`] when `out` is shorter than the worst-case encoded length of this
///   frame ([`MAX_WIRE_LEN`] always suffices).
///
/// Never panics.
pub fn encode_frame(
    seq: u16,
    t_us: u32,
    records: &[ModuleRecord],
    out: &mut [u8],
) -> Result<usize, Error> {
    if records.len() > MAX_RECORDS {
        return Err(Error::TooManyRecords {
            count: records.len(),
            max: MAX_RECORDS,
        });
    }
    let mut body = [0u8; MAX_BODY_LEN];
    let body_len = write_body(seq, t_us, records, &mut body)?;
    let needed = cobs::max_encoding_length(body_len) + 1;
    if out.len() < needed {
        return Err(Error::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    let too_small = Error::BufferTooSmall {
        needed,
        available: out.len(),
    };
    let encoded =
        cobs::try_encode(body.get(..body_len).ok_or(too_small)?, out).map_err(|_| too_small)?;
    *out.get_mut(encoded).ok_or(too_small)? = 0;
    Ok(encoded + 1)
}

/// Writes the unencoded frame body (header, records, CRC) into `body`; returns its length.
fn write_body(
    seq: u16,
    t_us: u32,
    records: &[ModuleRecord],
    body: &mut [u8; MAX_BODY_LEN],
) -> Result<usize, Error> {
    let mut w = Writer { buf: body, pos: 0 };
    // Lengths were bounded above (≤ MAX_RECORDS records of ≤ MAX_RECORD_LEN bytes), so a
    // failed write here would be a bug; it is still reported, never a panic.
    let overflow = Error::BufferTooSmall {
        needed: MAX_BODY_LEN + 1,
        available: MAX_BODY_LEN,
    };
    // `records.len() <= MAX_RECORDS` (32) was checked by the caller.
    let count = u8::try_from(records.len()).map_err(|_| Error::TooManyRecords {
        count: records.len(),
        max: MAX_RECORDS,
    })?;
    w.put(&[FORMAT_VERSION]).ok_or(overflow)?;
    w.put(&seq.to_le_bytes()).ok_or(overflow)?;
    w.put(&t_us.to_le_bytes()).ok_or(overflow)?;
    w.put(&[count]).ok_or(overflow)?;
    for (index, r) in records.iter().enumerate() {
        write_record(&mut w, index, r, t_us)?.ok_or(overflow)?;
    }
    let len = w.pos;
    let crc = crc32(w.buf.get(..len).ok_or(overflow)?);
    w.put(&crc.to_le_bytes()).ok_or(overflow)?;
    Ok(w.pos)
}

fn write_record(
    w: &mut Writer<'_>,
    index: usize,
    r: &ModuleRecord,
    frame_t_us: u32,
) -> Result<Option<()>, Error> {
    let known = RecordFlags::STALE | RecordFlags::OVERRUN;
    if r.flags.0 & !known != 0 {
        return Err(Error::UnencodableFlags {
            index,
            flags: r.flags.0,
        });
    }
    let mut content = match r.gyro {
        None => GYRO_NONE,
        Some(GyroRaw::Adc2(_)) => GYRO_ADC2,
        Some(GyroRaw::Digital3(_)) => GYRO_DIGITAL3,
    };
    if r.acc.is_some() {
        content |= HAS_ACC;
    }
    if r.mag.is_some() {
        content |= HAS_MAG;
    }
    if r.status.is_some() {
        content |= HAS_STATUS;
    }
    if r.flags.contains(RecordFlags::STALE) {
        content |= WIRE_STALE;
    }
    if r.flags.contains(RecordFlags::OVERRUN) {
        content |= WIRE_OVERRUN;
    }
    Ok((|| {
        w.put(&[content, r.module.get(), r.sample_seq])?;
        // Age of the record relative to the frame, unsigned LEB128 (7 bits per byte, low first).
        let mut age = frame_t_us.wrapping_sub(r.t_us);
        loop {
            // Masked to 7 bits, so the cast is lossless.
            let low = (age & 0x7F) as u8;
            age >>= 7;
            if age == 0 {
                w.put(&[low])?;
                break;
            }
            w.put(&[low | 0x80])?;
        }
        if let Some(acc) = &r.acc {
            w.put_i16s(acc)?;
        }
        match &r.gyro {
            None => {}
            Some(GyroRaw::Adc2(ch)) => {
                for c in ch {
                    w.put(&c.to_le_bytes())?;
                }
            }
            Some(GyroRaw::Digital3(g)) => w.put_i16s(g)?,
        }
        if let Some(mag) = &r.mag {
            w.put_i16s(mag)?;
        }
        if let Some(s) = &r.status {
            w.put(&[s.status])?;
            w.put(&s.temperature_cdeg_c.to_le_bytes())?;
        }
        Some(())
    })())
}

/// Reads sequentially from a frame body; every read is bounds-checked.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take<const K: usize>(&mut self) -> Option<[u8; K]> {
        let end = self.pos.checked_add(K)?;
        let bytes = self.buf.get(self.pos..end)?;
        self.pos = end;
        let mut out = [0u8; K];
        out.copy_from_slice(bytes);
        Some(out)
    }

    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }

    fn i16x3(&mut self) -> Option<[i16; 3]> {
        let b = self.take::<6>()?;
        Some([
            i16::from_le_bytes([b[0], b[1]]),
            i16::from_le_bytes([b[2], b[3]]),
            i16::from_le_bytes([b[4], b[5]]),
        ])
    }
}

/// The record at `payload[pos..]` and its length, when it is well formed with a one-byte age
/// and [`MAX_RECORD_LEN`] bytes of payload remain (every record but the last few of a frame):
/// all its fields are then read from one fixed window, without a length check per field.
/// `None` otherwise, and then the general loop of [`decode_body`] decodes it (or reports the
/// error), so errors are the same whichever path would have run.
#[inline(always)]
fn decode_record_fast(
    payload: &[u8],
    pos: usize,
    frame_t_us: u32,
) -> Option<(ModuleRecord, usize)> {
    let w = payload.get(pos..)?.first_chunk::<MAX_RECORD_LEN>()?;
    let [content, module_byte, sample_seq, age] = [w[0], w[1], w[2], w[3]];
    let gyro_kind = content & GYRO_MASK;
    if content & CONTENT_RESERVED != 0
        || module_byte & MODULE_RESERVED != 0
        || gyro_kind == GYRO_MASK
        || age & 0x80 != 0
    {
        return None;
    }
    let module = ModuleId::new(module_byte)?;
    let i16x3 = |at: usize| -> Option<[i16; 3]> {
        let b = w.get(at..at + 6)?;
        Some([
            i16::from_le_bytes([b[0], b[1]]),
            i16::from_le_bytes([b[2], b[3]]),
            i16::from_le_bytes([b[4], b[5]]),
        ])
    };
    // 4 + 6 + 6 + 6 + 3 = 25 bytes at most, inside the window.
    let mut at = 4;
    let acc = if content & HAS_ACC != 0 {
        at += 6;
        Some(i16x3(at - 6)?)
    } else {
        None
    };
    let gyro = match gyro_kind {
        GYRO_ADC2 => {
            let b = w.get(at..at + 4)?;
            at += 4;
            Some(GyroRaw::Adc2([
                u16::from_le_bytes([b[0], b[1]]),
                u16::from_le_bytes([b[2], b[3]]),
            ]))
        }
        GYRO_DIGITAL3 => {
            at += 6;
            Some(GyroRaw::Digital3(i16x3(at - 6)?))
        }
        _ => None,
    };
    let mag = if content & HAS_MAG != 0 {
        at += 6;
        Some(i16x3(at - 6)?)
    } else {
        None
    };
    let status = if content & HAS_STATUS != 0 {
        let b = w.get(at..at + 3)?;
        at += 3;
        Some(StatusRaw {
            status: b[0],
            temperature_cdeg_c: i16::from_le_bytes([b[1], b[2]]),
        })
    } else {
        None
    };
    let flags = record_flags(content);
    let rec = ModuleRecord {
        module,
        t_us: frame_t_us.wrapping_sub(u32::from(age)),
        sample_seq,
        flags: RecordFlags(flags),
        acc,
        gyro,
        mag,
        status,
    };
    Some((rec, at))
}

/// Decodes one unencoded frame body (after COBS decoding) into `frame`.
///
/// `offset` is the stream offset reported in errors.
pub(crate) fn decode_body(body: &[u8], offset: u64, frame: &mut Frame) -> Result<(), Error> {
    let len = body.len();
    if len < MIN_BODY_LEN {
        return Err(Error::BadLength {
            offset,
            len,
            expected: MIN_BODY_LEN,
        });
    }
    let (payload, crc_bytes) = body.split_at(len - CRC_LEN);
    let mut stored = [0u8; 4];
    stored.copy_from_slice(crc_bytes);
    let stored = u32::from_le_bytes(stored);
    let computed = crc32(payload);
    if stored != computed {
        return Err(Error::BadCrc {
            offset,
            stored,
            computed,
        });
    }
    let mut r = Reader {
        buf: payload,
        pos: 0,
    };
    let short = |r: &Reader<'_>, need: usize| Error::BadLength {
        offset,
        len,
        expected: r.pos + need + CRC_LEN,
    };
    let header: [u8; HEADER_LEN] = r.take().ok_or(short(&r, HEADER_LEN))?;
    let version = header[0];
    if version != FORMAT_VERSION {
        return Err(Error::UnknownVersion { offset, version });
    }
    let count = header[7];
    if usize::from(count) > MAX_RECORDS {
        return Err(Error::BadRecordCount { offset, count });
    }
    frame.version = version;
    frame.seq = u16::from_le_bytes([header[1], header[2]]);
    frame.t_us = u32::from_le_bytes([header[3], header[4], header[5], header[6]]);
    frame.records.clear();
    for index in 0..count {
        if let Some((rec, rec_len)) = decode_record_fast(payload, r.pos, frame.t_us) {
            if frame.records.push(rec).is_ok() {
                r.pos += rec_len;
                continue;
            }
        }
        let [content, module_byte, sample_seq] = r.take::<3>().ok_or(short(&r, 3))?;
        let gyro_kind = content & GYRO_MASK;
        let module = ModuleId::new(module_byte);
        let module = match module {
            Some(m)
                if content & CONTENT_RESERVED == 0
                    && module_byte & MODULE_RESERVED == 0
                    && gyro_kind != GYRO_MASK =>
            {
                m
            }
            _ => {
                return Err(Error::UnknownRecordType {
                    offset,
                    index,
                    header: [content, module_byte],
                });
            }
        };
        let mut age: u32 = 0;
        let mut shift = 0u32;
        loop {
            let b = r.u8().ok_or(short(&r, 1))?;
            // The fifth byte may only carry the top 4 bits of a u32.
            if shift == 28 && b > 0x0F {
                return Err(Error::BadRecordTime { offset, index });
            }
            age |= u32::from(b & 0x7F) << shift;
            if b & 0x80 == 0 {
                break;
            }
            shift += 7;
        }
        let mut rec = ModuleRecord::empty(module, frame.t_us.wrapping_sub(age));
        rec.sample_seq = sample_seq;
        rec.flags = RecordFlags(record_flags(content));
        if content & HAS_ACC != 0 {
            rec.acc = Some(r.i16x3().ok_or(short(&r, 6))?);
        }
        rec.gyro = match gyro_kind {
            GYRO_ADC2 => {
                let b = r.take::<4>().ok_or(short(&r, 4))?;
                Some(GyroRaw::Adc2([
                    u16::from_le_bytes([b[0], b[1]]),
                    u16::from_le_bytes([b[2], b[3]]),
                ]))
            }
            GYRO_DIGITAL3 => Some(GyroRaw::Digital3(r.i16x3().ok_or(short(&r, 6))?)),
            _ => None,
        };
        if content & HAS_MAG != 0 {
            rec.mag = Some(r.i16x3().ok_or(short(&r, 6))?);
        }
        if content & HAS_STATUS != 0 {
            let b = r.take::<3>().ok_or(short(&r, 3))?;
            rec.status = Some(StatusRaw {
                status: b[0],
                temperature_cdeg_c: i16::from_le_bytes([b[1], b[2]]),
            });
        }
        // At most MAX_RECORDS iterations (checked above), so this cannot fail; a failure would
        // still be reported, never a panic.
        frame
            .records
            .push(rec)
            .map_err(|_| Error::BadRecordCount { offset, count })?;
    }
    if r.pos != payload.len() {
        return Err(Error::BadLength {
            offset,
            len,
            expected: r.pos + CRC_LEN,
        });
    }
    Ok(())
}

/// Index of the first `0x00` in `bytes`: eight bytes per step (a word has a zero byte where
/// `(w - 0x01…01) & !w & 0x80…80` is non-zero, and its lowest set bit is the first zero byte).
#[inline]
fn find_zero(bytes: &[u8]) -> Option<usize> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGHS: u64 = 0x8080_8080_8080_8080;
    let mut words = bytes.chunks_exact(8);
    let mut base = 0;
    for w in &mut words {
        let mut le = [0u8; 8];
        le.copy_from_slice(w);
        let w = u64::from_le_bytes(le);
        let zeros = w.wrapping_sub(ONES) & !w & HIGHS;
        if zeros != 0 {
            return Some(base + (zeros.trailing_zeros() / 8) as usize);
        }
        base += 8;
    }
    words
        .remainder()
        .iter()
        .position(|&b| b == 0)
        .map(|i| base + i)
}

/// Copy window of [`cobs_decode`]: a block's bytes go in fixed 16-byte moves.
const COBS_WINDOW: usize = 16;

/// COBS-decodes one encoded frame `enc` (without its delimiter, so without any `0x00`) into
/// `out`, which must hold `enc.len()` bytes; returns the decoded length, or `None` for a
/// malformed frame (a block running past the end), exactly where `cobs::decode_in_place`
/// fails and with the same output where it succeeds (tested against it).
///
/// The crate copies byte by byte; here a block goes in 16-byte windows where both slices have
/// room (bytes past the block's end are overwritten by the next block or lie past the
/// decoded length), with an exact copy near the ends.
fn cobs_decode(enc: &[u8], out: &mut [u8]) -> Option<usize> {
    let len = enc.len();
    let (mut si, mut di) = (0usize, 0usize);
    while si < len {
        let code = usize::from(enc[si]);
        // The common block (at most 15 data bytes, then a zero) away from the ends: one 16-byte
        // window and the zero written into it, without the general loop's bookkeeping. The
        // source window ends at least a byte before `enc` does, so the block is not the last
        // one and does stand for a zero. Any other block takes the general path below.
        if (1..=COBS_WINDOW).contains(&code) {
            if let (Some(src), Some(dst)) = (
                enc.get(si + 1..)
                    .and_then(|s| s.first_chunk::<COBS_WINDOW>()),
                out.get_mut(di..)
                    .and_then(|d| d.first_chunk_mut::<COBS_WINDOW>()),
            ) {
                *dst = *src;
                dst[code - 1] = 0;
                si += code;
                di += code;
                continue;
            }
        }
        let end = si + code;
        if code == 0 || end > len {
            return None;
        }
        let k = code - 1;
        let mut off = 0;
        while off < k {
            let (from, to) = (si + 1 + off, di + off);
            match (
                enc.get(from..from + COBS_WINDOW),
                out.get_mut(to..to + COBS_WINDOW),
            ) {
                (Some(src), Some(dst)) => dst.copy_from_slice(src),
                _ => {
                    out.get_mut(to..di + k)?
                        .copy_from_slice(enc.get(from..end)?);
                    break;
                }
            }
            off += COBS_WINDOW;
        }
        di += k;
        si = end;
        // A block shorter than 254 data bytes stood for a zero, except at the very end.
        if code != 0xFF && si < len {
            *out.get_mut(di)? = 0;
            di += 1;
        }
    }
    Some(di)
}

/// Counts of decoder events since construction (fixed memory; counters saturate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Bytes fed so far (the next byte's stream offset).
    pub bytes: u64,
    /// Frames decoded successfully.
    pub frames: u64,
    /// [`Error::Framing`] events.
    pub framing: u32,
    /// [`Error::BadCrc`] events.
    pub bad_crc: u32,
    /// [`Error::BadLength`] events.
    pub bad_length: u32,
    /// [`Error::UnknownVersion`] events.
    pub unknown_version: u32,
    /// [`Error::BadRecordCount`] events.
    pub bad_record_count: u32,
    /// [`Error::UnknownRecordType`] events.
    pub unknown_record_type: u32,
    /// [`Error::BadRecordTime`] events.
    pub bad_record_time: u32,
    /// [`Error::Oversize`] events.
    pub oversize: u32,
    /// The most recent error, with its stream offset.
    pub last_error: Option<Error>,
}

impl DecoderStats {
    /// Total error events of all kinds.
    pub fn errors(&self) -> u64 {
        [
            self.framing,
            self.bad_crc,
            self.bad_length,
            self.unknown_version,
            self.bad_record_count,
            self.unknown_record_type,
            self.bad_record_time,
            self.oversize,
        ]
        .iter()
        .map(|&c| u64::from(c))
        .sum()
    }

    fn record(&mut self, e: Error) {
        let counter = match e {
            Error::Framing { .. } => &mut self.framing,
            Error::BadCrc { .. } => &mut self.bad_crc,
            Error::BadLength { .. } => &mut self.bad_length,
            Error::UnknownVersion { .. } => &mut self.unknown_version,
            Error::BadRecordCount { .. } => &mut self.bad_record_count,
            Error::UnknownRecordType { .. } => &mut self.unknown_record_type,
            Error::BadRecordTime { .. } => &mut self.bad_record_time,
            Error::Oversize { .. } => &mut self.oversize,
            // Encoder and CAN errors never come out of the decoder.
            _ => &mut self.bad_length,
        };
        *counter = counter.saturating_add(1);
        self.last_error = Some(e);
    }
}

/// What one [`FrameDecoder::feed`] call produced. Every variant except `NeedMore` hands back
/// the input bytes not yet consumed; feed them again.
#[derive(Debug)]
pub enum Feed<'a, 'f> {
    /// All input was consumed and no frame is complete yet: feed more bytes. Not an error.
    NeedMore,
    /// A frame was decoded; `rest` is the input after its delimiter.
    Frame {
        /// The decoded frame (owned by the decoder until the next `feed`; clone to keep it).
        frame: &'f Frame,
        /// Stream offset of the frame's first byte.
        offset: u64,
        /// Input not yet consumed.
        rest: &'a [u8],
    },
    /// A bad frame was skipped (already counted in [`FrameDecoder::stats`]); `rest` is the
    /// input not yet consumed.
    Error {
        /// What was wrong and where.
        error: Error,
        /// Input not yet consumed.
        rest: &'a [u8],
    },
}

/// Streaming decoder for master serial frames, with a fixed `N`-byte buffer for one encoded
/// frame (default [`MAX_ENCODED_LEN`], enough for every valid frame).
///
/// Feed it arbitrary chunks of the byte stream; it never panics, never allocates, and
/// resynchronises at the next `0x00` delimiter after any corruption. A frame longer than `N`
/// is reported as [`Error::Oversize`] and skipped.
///
/// ```
/// use imu_proto::{encode_frame, Error, Feed, FrameDecoder, MAX_WIRE_LEN};
///
/// // Garbage, then a good frame: the garbage is one counted error, the frame decodes.
/// let mut stream = vec![0x13, 0x37, 0x00];
/// let mut buf = [0u8; MAX_WIRE_LEN];
/// let n = encode_frame(1, 500, &[], &mut buf)?;
/// stream.extend_from_slice(&buf[..n]);
///
/// let mut dec: FrameDecoder = FrameDecoder::new();
/// let mut rest = &stream[..];
/// let mut frames = 0;
/// loop {
///     match dec.feed(rest) {
///         Feed::NeedMore => break,
///         Feed::Frame { frame, rest: r, .. } => { assert_eq!(frame.seq, 1); frames += 1; rest = r }
///         Feed::Error { error, rest: r } => { assert!(matches!(error, Error::Framing { offset: 0, .. })); rest = r }
///     }
/// }
/// assert_eq!((frames, dec.stats().framing, dec.stats().bytes), (1, 1, stream.len() as u64));
/// # Ok::<(), Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct FrameDecoder<const N: usize = MAX_ENCODED_LEN> {
    buf: [u8; N],
    len: usize,
    /// Skipping an oversize frame up to the next delimiter.
    discarding: bool,
    /// Stream offset of the current frame's first byte.
    frame_start: u64,
    frame: Frame,
    stats: DecoderStats,
}

impl<const N: usize> Default for FrameDecoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameDecoder<N> {
    /// A decoder at stream offset 0.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            discarding: false,
            frame_start: 0,
            frame: Frame::new(0, 0),
            stats: DecoderStats {
                bytes: 0,
                frames: 0,
                framing: 0,
                bad_crc: 0,
                bad_length: 0,
                unknown_version: 0,
                bad_record_count: 0,
                unknown_record_type: 0,
                bad_record_time: 0,
                oversize: 0,
                last_error: None,
            },
        }
    }

    /// Event counters and the last error.
    pub const fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes of a partial frame currently buffered.
    pub const fn buffered(&self) -> usize {
        self.len
    }

    /// Forgets any partial frame (e.g. after reopening a port). Counters and the stream offset
    /// are kept; the next byte starts a new frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = false;
        self.frame_start = self.stats.bytes;
    }

    /// Consumes bytes from `input` until one frame completes, one error is found, or the input
    /// is exhausted. Call again with the returned `rest` until it is [`Feed::NeedMore`].
    pub fn feed<'a>(&mut self, input: &'a [u8]) -> Feed<'a, '_> {
        let mut input = input;
        loop {
            let delim = find_zero(input);
            let chunk_len = delim.unwrap_or(input.len());
            let (chunk, after) = input.split_at(chunk_len);
            if self.discarding {
                match delim {
                    None => {
                        self.stats.bytes += chunk_len as u64;
                        return Feed::NeedMore;
                    }
                    Some(_) => {
                        self.stats.bytes += chunk_len as u64 + 1;
                        input = after.get(1..).unwrap_or(&[]);
                        self.discarding = false;
                        self.len = 0;
                        self.frame_start = self.stats.bytes;
                        continue;
                    }
                }
            }
            let room = N - self.len;
            if chunk_len > room {
                // The frame does not fit: report once, skip to the next delimiter.
                let error = Error::Oversize {
                    offset: self.frame_start,
                    capacity: N,
                };
                self.stats.record(error);
                self.discarding = true;
                self.len = 0;
                // Consume what would have filled the buffer, plus one byte; the rest is
                // skipped by the discarding state on the next call.
                let used = room + 1;
                self.stats.bytes += used as u64;
                return Feed::Error {
                    error,
                    rest: input.get(used..).unwrap_or(&[]),
                };
            }
            let buffered = self.len;
            self.stats.bytes += chunk_len as u64;
            if delim.is_none() {
                if let Some(dst) = self.buf.get_mut(buffered..buffered + chunk_len) {
                    dst.copy_from_slice(chunk);
                }
                self.len += chunk_len;
                return Feed::NeedMore;
            }
            // Consume the delimiter.
            self.stats.bytes += 1;
            let rest = after.get(1..).unwrap_or(&[]);
            let offset = self.frame_start;
            let encoded_len = buffered + chunk_len;
            self.len = 0;
            self.frame_start = self.stats.bytes;
            if encoded_len == 0 {
                // Empty frame (repeated delimiters): idle fill, ignored.
                input = rest;
                continue;
            }
            let framing = Error::Framing {
                offset,
                encoded_len,
            };
            let result = if buffered == 0 {
                // The whole frame is in `input`: decoded from there into the buffer.
                match cobs_decode(chunk, &mut self.buf).and_then(|n| self.buf.get(..n)) {
                    Some(body) => decode_body(body, offset, &mut self.frame),
                    None => Err(framing),
                }
            } else {
                // The frame's start is buffered: complete it there, decode into a scratch body.
                if let Some(dst) = self.buf.get_mut(buffered..encoded_len) {
                    dst.copy_from_slice(chunk);
                }
                let mut body = [0u8; N];
                match self
                    .buf
                    .get(..encoded_len)
                    .and_then(|enc| cobs_decode(enc, &mut body))
                    .and_then(|n| body.get(..n))
                {
                    Some(body) => decode_body(body, offset, &mut self.frame),
                    None => Err(framing),
                }
            };
            return match result {
                Ok(()) => {
                    self.stats.frames += 1;
                    Feed::Frame {
                        frame: &self.frame,
                        offset,
                        rest,
                    }
                }
                Err(error) => {
                    self.stats.record(error);
                    Feed::Error { error, rest }
                }
            };
        }
    }

    /// Feeds all of `input`, calling `on_frame` for every decoded frame. Errors are counted in
    /// [`stats`](Self::stats) (and `on_error` is called with each); a partial frame at the end
    /// stays buffered for the next call.
    pub fn feed_all(
        &mut self,
        input: &[u8],
        mut on_frame: impl FnMut(&Frame),
        mut on_error: impl FnMut(Error),
    ) {
        let mut rest = input;
        loop {
            match self.feed(rest) {
                Feed::NeedMore => return,
                Feed::Frame { frame, rest: r, .. } => {
                    on_frame(frame);
                    rest = r;
                }
                Feed::Error { error, rest: r } => {
                    on_error(error);
                    rest = r;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The crate's in-place decoder, the reference for [`cobs_decode`].
    fn crate_decode(enc: &[u8]) -> Option<std::vec::Vec<u8>> {
        let mut buf = enc.to_vec();
        let n = cobs::decode_in_place(&mut buf).ok()?;
        buf.truncate(n);
        Some(buf)
    }

    fn our_decode(enc: &[u8]) -> Option<std::vec::Vec<u8>> {
        // Exactly `enc.len()` bytes of room, as little as the contract allows, so the exact
        // copy near the end is exercised.
        let mut out = std::vec![0xA5u8; enc.len()];
        let n = cobs_decode(enc, &mut out)?;
        out.truncate(n);
        Some(out)
    }

    fn encoded(body: &[u8]) -> std::vec::Vec<u8> {
        let mut enc = std::vec![0u8; cobs::max_encoding_length(body.len())];
        let n = cobs::encode(body, &mut enc);
        enc.truncate(n);
        enc
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 4_000, ..ProptestConfig::default() })]

        #[test]
        fn cobs_decode_round_trips_the_crate_encoder(
            body in proptest::collection::vec(
                prop_oneof![3 => Just(0u8), 10 => any::<u8>()],
                0..1200,
            ),
        ) {
            let enc = encoded(&body);
            prop_assert!(!enc.contains(&0));
            if !enc.is_empty() {
                prop_assert_eq!(our_decode(&enc), Some(body.clone()));
                prop_assert_eq!(crate_decode(&enc), Some(body));
            }
        }

        #[test]
        fn cobs_decode_agrees_with_the_crate_on_any_zero_free_input(
            enc in proptest::collection::vec(
                prop_oneof![
                    6 => 1u8..=255,
                    3 => 1u8..=20,
                    1 => Just(0xFFu8),
                    1 => 200u8..=255,
                ],
                1..700,
            ),
        ) {
            prop_assert_eq!(our_decode(&enc), crate_decode(&enc));
        }

        #[test]
        fn cobs_decode_agrees_with_the_crate_on_corrupted_frames(
            body in proptest::collection::vec(any::<u8>(), 0..600),
            hits in proptest::collection::vec((any::<usize>(), 1u8..=255), 1..4),
            cut in any::<usize>(),
        ) {
            let mut enc = encoded(&body);
            if enc.is_empty() {
                return Ok(());
            }
            for (at, b) in hits {
                let i = at % enc.len();
                enc[i] = b;
            }
            enc.truncate(1 + cut % enc.len());
            prop_assert_eq!(our_decode(&enc), crate_decode(&enc));
        }

        #[test]
        fn find_zero_is_the_first_zero(
            bytes in proptest::collection::vec(prop_oneof![1 => Just(0u8), 30 => any::<u8>()], 0..100),
        ) {
            prop_assert_eq!(find_zero(&bytes), bytes.iter().position(|&b| b == 0));
        }
    }

    fn any_record() -> impl Strategy<Value = ModuleRecord> {
        (
            0u8..32,
            any::<u32>(),
            any::<u8>(),
            0u8..4,
            proptest::option::of(any::<[i16; 3]>()),
            prop_oneof![
                Just(None),
                any::<[u16; 2]>().prop_map(|a| Some(GyroRaw::Adc2(a))),
                any::<[i16; 3]>().prop_map(|g| Some(GyroRaw::Digital3(g))),
            ],
            proptest::option::of(any::<[i16; 3]>()),
            proptest::option::of((any::<u8>(), any::<i16>())),
        )
            .prop_map(
                |(m, t_us, seq, flags, acc, gyro, mag, status)| ModuleRecord {
                    module: ModuleId::new(m).expect("< 32"),
                    t_us,
                    sample_seq: seq,
                    flags: RecordFlags(flags),
                    acc,
                    gyro,
                    mag,
                    status: status.map(|(status, temperature_cdeg_c)| StatusRaw {
                        status,
                        temperature_cdeg_c,
                    }),
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 4_000, ..ProptestConfig::default() })]

        #[test]
        fn fast_record_path_decodes_what_write_record_wrote(
            rec in any_record(),
            frame_t_us in any::<u32>(),
            near in any::<bool>(),
            junk in any::<[u8; MAX_RECORD_LEN]>(),
        ) {
            // Records a few µs old (one-byte age) or of any age.
            let rec = if near {
                ModuleRecord { t_us: frame_t_us.wrapping_sub(u32::from(junk[0] & 0x7F)), ..rec }
            } else {
                rec
            };
            let mut buf = [0u8; 2 * MAX_RECORD_LEN];
            let mut w = Writer { buf: &mut buf, pos: 0 };
            prop_assert!(write_record(&mut w, 0, &rec, frame_t_us).unwrap().is_some());
            let len = w.pos;
            prop_assert_eq!(len, record_len(&rec, frame_t_us));
            buf[len..len + MAX_RECORD_LEN].copy_from_slice(&junk);
            let one_byte_age = frame_t_us.wrapping_sub(rec.t_us) < 0x80;
            match decode_record_fast(&buf, 0, frame_t_us) {
                Some((got, got_len)) => {
                    prop_assert!(one_byte_age);
                    prop_assert_eq!(got, rec);
                    prop_assert_eq!(got_len, len);
                }
                None => prop_assert!(!one_byte_age),
            }
            // Less than a full window left: always the general path.
            prop_assert!(decode_record_fast(&buf[..MAX_RECORD_LEN - 1], 0, frame_t_us).is_none());
        }

        #[test]
        fn fast_record_path_leaves_bad_headers_to_the_general_path(
            header in any::<[u8; 4]>(),
            rest in any::<[u8; MAX_RECORD_LEN]>(),
        ) {
            let mut buf = [0u8; MAX_RECORD_LEN + 4];
            buf[..4].copy_from_slice(&header);
            buf[4..].copy_from_slice(&rest);
            let [content, module, _, age] = header;
            let bad = content & CONTENT_RESERVED != 0
                || module & MODULE_RESERVED != 0
                || content & GYRO_MASK == GYRO_MASK
                || age & 0x80 != 0;
            if bad {
                prop_assert!(decode_record_fast(&buf, 0, 0).is_none());
            } else {
                prop_assert!(decode_record_fast(&buf, 0, 0).is_some());
            }
        }
    }

    #[test]
    fn find_zero_every_position_and_length() {
        for len in 0..40 {
            let ones = std::vec![0x80u8; len];
            assert_eq!(find_zero(&ones), None);
            for z in 0..len {
                let mut b = std::vec![0x01u8; len];
                b[z] = 0;
                // A zero later in the same word must not hide the first one.
                if z + 1 < len {
                    b[len - 1] = 0;
                }
                assert_eq!(find_zero(&b), Some(z), "len {len}, zero at {z}");
            }
        }
    }

    #[test]
    fn cobs_decode_long_blocks_and_the_end_of_the_buffer() {
        // Runs of 253, 254, 255 non-zero bytes (0xFF blocks), with and without a zero after.
        for run in [0usize, 1, 15, 16, 17, 31, 253, 254, 255, 508, 600] {
            for tail_zero in [false, true] {
                let mut body: std::vec::Vec<u8> = (0..run).map(|i| (i % 255 + 1) as u8).collect();
                if tail_zero {
                    body.push(0);
                    body.push(7);
                }
                let enc = encoded(&body);
                assert_eq!(
                    our_decode(&enc),
                    Some(body.clone()),
                    "run {run}, zero {tail_zero}"
                );
                assert_eq!(
                    crate_decode(&enc),
                    Some(body),
                    "run {run}, zero {tail_zero}"
                );
            }
        }
        // A block that claims more bytes than there are fails, even by one.
        assert_eq!(our_decode(&[5, 1, 2, 3]), None);
        assert_eq!(crate_decode(&[5, 1, 2, 3]), None);
        assert_eq!(our_decode(&[4, 1, 2, 3]), Some(std::vec![1, 2, 3]));
    }

    #[test]
    fn crc_layout_computes_the_standard_crc32() {
        assert_eq!(CRC.checksum(b"123456789"), 0xCBF4_3926);
        // Whichever table layout the features chose, it agrees with the one-table CRC on
        // every length (the slice-by-16 path splits at 16-byte blocks).
        let one = Crc::<u32, crc::Table<1>>::new(&CRC_32_ISO_HDLC);
        let data: [u8; 600] = core::array::from_fn(|i| (i * 7919 % 251) as u8);
        for len in 0..data.len() {
            assert_eq!(
                CRC.checksum(&data[..len]),
                one.checksum(&data[..len]),
                "len {len}"
            );
            // The frames' CRC, whichever implementation the features chose (short inputs,
            // one 16-byte fold, 64-byte folds and their tails).
            assert_eq!(crc32(&data[..len]), one.checksum(&data[..len]), "len {len}");
        }
    }
}
