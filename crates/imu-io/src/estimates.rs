//! Writer for estimates CSV files (`docs/FORMATS.md` §2).
//!
//! Columns: `t`, then per sensor `<sensor>.quat_w, quat_x, quat_y, quat_z` (sensor → world,
//! Hamilton, scalar first), then per joint `<joint>.angle` (hinge, rad) or `<joint>.roll,
//! <joint>.pitch, <joint>.yaw` (3-DOF, Z-Y-X, rad), then the extra columns
//! `<sensor>.quat6d_w, quat6d_x, quat6d_y, quat6d_z` (the orientation filter's heading-free 6D
//! estimate, sensor → world; NaN without a filter), `<sensor>.flags` (the
//! [`imu_core::SampleFlags`] bits of the sensor's latest sample, decimal) and `<joint>.flags`
//! (the [`imu_core::tracker::JointFlags`] bits of the joint's latest angle, decimal: axis
//! unknown, yaw assumed, fusion-corrected, gap, …).
//!
//! Numbers are written in fixed point (quaternions and angles with 7 decimals, `t` with 6), with
//! a hand-written formatter: the writer must keep up with replays of 32 modules at 200× real time.

use std::io::Write;

/// What kind of joint a column group describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointColumns {
    /// One column `<joint>.angle`, radians.
    Hinge,
    /// Three columns `<joint>.roll`, `.pitch`, `.yaw`, radians (Z-Y-X).
    Spherical,
}

/// One output row.
#[derive(Debug, Clone, Copy)]
pub struct EstimateRow<'a> {
    /// Time in seconds (as in the input recording).
    pub t_s: f64,
    /// Per sensor: orientation `[w, x, y, z]`, sensor → world (NaN = not yet known).
    pub quats: &'a [[f32; 4]],
    /// Per joint: `[angle, _, _]` for a hinge, `[roll, pitch, yaw]` for a 3-DOF joint, rad.
    pub joints: &'a [[f32; 3]],
    /// Per sensor: the orientation filter's heading-free (6D) orientation `[w, x, y, z]`,
    /// sensor → world (NaN when the sensor has no filter, e.g. the thesis method).
    pub quats_6d: &'a [[f32; 4]],
    /// Per sensor: flag bits of its latest sample.
    pub flags: &'a [u16],
    /// Per joint: flag bits of its latest angle ([`imu_core::tracker::JointFlags`]).
    pub joint_flags: &'a [u16],
}

/// Streams estimate rows to any writer. Call [`EstimatesWriter::finish`] to flush.
#[derive(Debug)]
pub struct EstimatesWriter<W: Write> {
    out: W,
    joints: Vec<JointColumns>,
    n_sensors: usize,
    buf: Vec<u8>,
    /// Per sensor, where this row's `quat` columns (separators included) start and end in
    /// `buf`: a 6D quaternion bitwise equal to the sensor's quaternion (no magnetometer) has the
    /// same text, copied instead of formatted again.
    quat_spans: Vec<(usize, usize)>,
}

impl<W: Write> EstimatesWriter<W> {
    /// Writes the header. `joints` pairs each joint name with its column kind.
    pub fn new(
        mut out: W,
        sensors: &[String],
        joints: &[(String, JointColumns)],
    ) -> std::io::Result<Self> {
        let mut h = String::from("t");
        for s in sensors {
            for c in ["w", "x", "y", "z"] {
                h.push_str(&format!(",{s}.quat_{c}"));
            }
        }
        for (j, kind) in joints {
            match kind {
                JointColumns::Hinge => h.push_str(&format!(",{j}.angle")),
                JointColumns::Spherical => h.push_str(&format!(",{j}.roll,{j}.pitch,{j}.yaw")),
            }
        }
        for s in sensors {
            for c in ["w", "x", "y", "z"] {
                h.push_str(&format!(",{s}.quat6d_{c}"));
            }
        }
        for s in sensors {
            h.push_str(&format!(",{s}.flags"));
        }
        for (j, _) in joints {
            h.push_str(&format!(",{j}.flags"));
        }
        h.push('\n');
        out.write_all(h.as_bytes())?;
        Ok(Self {
            out,
            joints: joints.iter().map(|(_, k)| *k).collect(),
            n_sensors: sensors.len(),
            buf: Vec::new(),
            quat_spans: vec![(0, 0); sensors.len()],
        })
    }

    /// Writes one row. Slices shorter than the header's sensor/joint counts are padded with NaN.
    pub fn write_row(&mut self, row: &EstimateRow<'_>) -> std::io::Result<()> {
        let n_joint_values: usize = self
            .joints
            .iter()
            .map(|k| match k {
                JointColumns::Hinge => 1,
                JointColumns::Spherical => 3,
            })
            .sum();
        // Every value takes at most `MAX_VALUE_BYTES` (separator included), so a buffer of that
        // size per value holds any row; writing through a cursor into it avoids a bounds-checked
        // push and a `memcpy` call per value.
        let values = 1 + 9 * self.n_sensors + n_joint_values + self.joints.len();
        let need = values * MAX_VALUE_BYTES + 1;
        if self.buf.len() < need {
            self.buf.resize(need, 0);
        }
        let mut c = Cursor {
            buf: &mut self.buf,
            pos: 0,
        };
        c.fixed::<6>(row.t_s);
        // The per-value paths below take and return the position (kept in a register), the
        // general formatter behind them is out of line.
        let buf = &mut *c.buf;
        let mut pos = c.pos;
        // Sensors with a quaternion in the row, then the NaN padding of the others.
        let nan4 = [f32::NAN; 4];
        let have = row.quats.len().min(self.quat_spans.len());
        let (spans_have, spans_pad) = self.quat_spans.split_at_mut(have);
        for (span, q) in spans_have.iter_mut().zip(row.quats) {
            let start = pos;
            pos = comma_quat7(buf, pos, *q);
            *span = (start, pos);
        }
        for span in spans_pad {
            let start = pos;
            pos = comma_quat7(buf, pos, nan4);
            *span = (start, pos);
        }
        for (j, kind) in self.joints.iter().enumerate() {
            let v = row.joints.get(j).copied().unwrap_or([f32::NAN; 3]);
            let n = match kind {
                JointColumns::Hinge => 1,
                JointColumns::Spherical => 3,
            };
            for a in &v[..n] {
                pos = comma_fixed7(buf, pos, *a);
            }
        }
        let have_6d = row.quats_6d.len().min(self.quat_spans.len());
        let (spans_have, spans_pad) = self.quat_spans.split_at(have_6d);
        // Same bits, same text: the leading sensors whose 6D quaternion is their quaternion (all
        // of them without magnetometers) take a copy of their `quat` columns, one contiguous
        // span, in one move.
        let mut same = spans_have
            .iter()
            .zip(row.quats_6d.iter().zip(row.quats))
            .take_while(|(_, (q6, q))| q6.map(f32::to_bits) == q.map(f32::to_bits))
            .count();
        if let (Some(&(from, _)), Some(&(_, to))) = (
            spans_have.first(),
            same.checked_sub(1).and_then(|k| spans_have.get(k)),
        ) {
            match buf.get(pos..).map(<[u8]>::len) {
                Some(room) if to >= from && to - from <= room => {
                    buf.copy_within(from..to, pos);
                    pos += to - from;
                }
                _ => same = 0,
            }
        }
        for (i, (&(start, end), q6)) in spans_have.iter().zip(row.quats_6d).enumerate().skip(same) {
            // Same bits, same text: copy the quaternion's columns (`w` compared first, the
            // cheap test that fails when a magnetometer or the tracker makes them differ).
            if let Some(q) = row.quats.get(i) {
                if q6[0].to_bits() == q[0].to_bits() && q6.map(f32::to_bits) == q.map(f32::to_bits)
                {
                    if let Some(p) = repeat(buf, pos, start, end) {
                        pos = p;
                        continue;
                    }
                }
            }
            pos = comma_quat7(buf, pos, *q6);
        }
        for _ in spans_pad {
            pos = comma_quat7(buf, pos, nan4);
        }
        let have_flags = row.flags.len().min(self.n_sensors);
        pos = comma_uints(buf, pos, &row.flags[..have_flags]);
        for _ in have_flags..self.n_sensors {
            pos = comma_uint(buf, pos, 0);
        }
        let n_joints = self.joints.len();
        let have_joint_flags = row.joint_flags.len().min(n_joints);
        pos = comma_uints(buf, pos, &row.joint_flags[..have_joint_flags]);
        for _ in have_joint_flags..n_joints {
            pos = comma_uint(buf, pos, 0);
        }
        let mut c = Cursor { buf, pos };
        c.byte(b'\n');
        let len = c.pos;
        self.out.write_all(&self.buf[..len])
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Upper bound on the bytes one value takes, its separator included: a sign, 20 integer digits,
/// the point and up to 9 decimals fit; larger magnitudes are written in exponent form, which is
/// shorter.
const MAX_VALUE_BYTES: usize = 40;

/// Longest span [`repeat`] copies: four fast-path values (`,-d.ddddddd`, 11 bytes each).
const REPEAT_MAX: usize = 48;

/// `"0.0"`, `"0.1"` … `"9.9"`: the first two of eight digits around the point, as the low three
/// bytes of a little-endian `u32` (the fourth is 0).
const POINT_PAIRS: [u32; 100] = {
    let mut t = [0u32; 100];
    let mut i = 0;
    while i < 100 {
        t[i] = (b'0' as u32 + i as u32 / 10)
            | (b'.' as u32) << 8
            | (b'0' as u32 + i as u32 % 10) << 16;
        i += 1;
    }
    t
};

/// `"000"` … `"999"` as the low three bytes of a little-endian `u32` (the fourth is 0): 4 KiB,
/// so the lookups stay in the L1 cache.
const TRIPLES: [u32; 1000] = {
    let mut t = [0u32; 1000];
    let mut i = 0;
    while i < 1000 {
        let (h, d, o) = (i as u32 / 100, i as u32 / 10 % 10, i as u32 % 10);
        t[i] = (b'0' as u32 + h) | (b'0' as u32 + d) << 8 | (b'0' as u32 + o) << 16;
        i += 1;
    }
    t
};

/// Writes `n` (< 10⁸) as `d.ddddddd` (its eight decimal digits, leading zeros kept, a point after
/// the first) at `dst[at..at + 9]`, three table lookups and three 4-byte stores; `dst[at + 9]`
/// is overwritten with 0.
#[inline(always)]
fn point_digits(dst: &mut [u8; 12], at: usize, n: u32) {
    let pair = (n / 1_000_000) as usize;
    let rest = n % 1_000_000;
    let (mid, low) = ((rest / 1000) as usize, (rest % 1000) as usize);
    // In order: each store's fourth byte is overwritten by the next one.
    if let (Some(d), Some(&p)) = (dst.get_mut(at..at + 4), POINT_PAIRS.get(pair)) {
        d.copy_from_slice(&p.to_le_bytes());
    }
    if let (Some(d), Some(&m)) = (dst.get_mut(at + 3..at + 7), TRIPLES.get(mid)) {
        d.copy_from_slice(&m.to_le_bytes());
    }
    if let (Some(d), Some(&l)) = (dst.get_mut(at + 6..at + 10), TRIPLES.get(low)) {
        d.copy_from_slice(&l.to_le_bytes());
    }
}

/// `,` then `v` with 7 digits after the point at `buf[pos..]`, exactly as `Cursor::byte(b',')`
/// and `Cursor::fixed::<7>` write them; returns the position after them. Values below 10 in
/// magnitude (quaternions, angles) take a short path: `|v|·10⁷` rounded is below 10⁸, so its
/// eight digits (the integer digit and the seven decimals) are written by [`point_digits`].
#[inline(always)]
fn comma_fixed7(buf: &mut [u8], pos: usize, v: f32) -> usize {
    let n = scaled7(v);
    if fast7(n) {
        if let Some(dst) = buf.get_mut(pos..).and_then(|b| b.first_chunk_mut::<12>()) {
            return pos + put_fast7(dst, v, n);
        }
    }
    comma_fixed7_general(buf, pos, v)
}

/// The four values of `q` as [`comma_fixed7`] writes them, with one range and one bounds check
/// for the four when all take the fast path (the case of every quaternion).
#[inline(always)]
fn comma_quat7(buf: &mut [u8], pos: usize, q: [f32; 4]) -> usize {
    let n = q.map(scaled7);
    if n.iter().all(|&n| fast7(n)) {
        if let Some(dst) = buf
            .get_mut(pos..)
            .and_then(|b| b.first_chunk_mut::<{ 4 * 11 + 1 }>())
        {
            // Each value takes 10 or 11 bytes, so the `k`-th starts before `11 k`.
            let mut at = 0;
            for (v, n) in q.into_iter().zip(n) {
                let Some(d) = dst.get_mut(at..).and_then(|d| d.first_chunk_mut::<12>()) else {
                    break;
                };
                at += put_fast7(d, v, n);
            }
            return pos + at;
        }
    }
    let mut pos = pos;
    for v in q {
        pos = comma_fixed7(buf, pos, v);
    }
    pos
}

/// `|v|·10⁷` rounded half up, as `fixed::<7>` rounds. The cast saturates (NaN gives 0, huge
/// values `u32::MAX`).
#[inline(always)]
fn scaled7(v: f32) -> u32 {
    (f64::from(v).abs() * 1e7 + 0.5) as u32
}

/// Whether `n = scaled7(v)` is in the fast path's range `1 ≤ n < 10⁸`: no NaN, no infinity, and
/// no value rounding to zero (`-0.0000000` is written `0.0000000`, by the general path).
#[inline(always)]
fn fast7(n: u32) -> bool {
    n.wrapping_sub(1) < 99_999_999
}

/// `,` and `v` (with `n = scaled7(v)`, [`fast7`]) at `dst`; returns the bytes written (10 or 11;
/// `dst[11]` may be overwritten).
#[inline(always)]
fn put_fast7(dst: &mut [u8; 12], v: f32, n: u32) -> usize {
    let neg = (v.to_bits() >> 31) as usize;
    dst[0] = b',';
    // Overwritten by the first digit when `v` is positive.
    dst[1] = b'-';
    point_digits(dst, 1 + neg, n);
    10 + neg
}

#[inline(never)]
fn comma_fixed7_general(buf: &mut [u8], pos: usize, v: f32) -> usize {
    let mut c = Cursor { buf, pos };
    c.byte(b',');
    c.fixed::<7>(f64::from(v));
    c.pos
}

/// `,` then `v` in decimal at `buf[pos..]`, as `Cursor::byte(b',')` and `Cursor::uint` write
/// them; returns the position after them. Below 1000 (flag words in practice), one lookup in
/// [`COMMA_UINT3`] and one 4-byte store.
#[inline(always)]
fn comma_uint(buf: &mut [u8], pos: usize, v: u16) -> usize {
    if let (Some(&text), Some(dst)) = (
        COMMA_UINT3.get(usize::from(v)),
        buf.get_mut(pos..).and_then(|b| b.first_chunk_mut::<4>()),
    ) {
        *dst = text.to_le_bytes();
        return pos + 2 + usize::from(v >= 10) + usize::from(v >= 100);
    }
    comma_uint_general(buf, pos, v)
}

/// `,` and each of `values` in decimal at `buf[pos..]`, as [`comma_uint`] writes them one by
/// one; returns the position after them. When all are single digits (flag words while nothing is
/// flagged), two bytes each without a lookup or a length.
#[inline(always)]
fn comma_uints(buf: &mut [u8], pos: usize, values: &[u16]) -> usize {
    // Every value is at most the OR of all of them.
    if values.iter().fold(0, |a, &v| a | v) < 10 {
        if let Some(dst) = buf.get_mut(pos..pos + 2 * values.len()) {
            for (d, &v) in dst.chunks_exact_mut(2).zip(values) {
                // `v < 10`, so the cast is lossless.
                d.copy_from_slice(&[b',', b'0' + v as u8]);
            }
            return pos + 2 * values.len();
        }
    }
    let mut pos = pos;
    for &v in values {
        pos = comma_uint(buf, pos, v);
    }
    pos
}

/// `",0"` … `",999"`, left-aligned in a little-endian `u32` (zero bytes after the text).
const COMMA_UINT3: [u32; 1000] = {
    let mut t = [0u32; 1000];
    let mut i = 0;
    while i < 1000 {
        let (h, d, o) = (i as u32 / 100, i as u32 / 10 % 10, i as u32 % 10);
        t[i] = if i < 10 {
            b',' as u32 | (b'0' as u32 + o) << 8
        } else if i < 100 {
            b',' as u32 | (b'0' as u32 + d) << 8 | (b'0' as u32 + o) << 16
        } else {
            b',' as u32 | (b'0' as u32 + h) << 8 | (b'0' as u32 + d) << 16 | (b'0' as u32 + o) << 24
        };
        i += 1;
    }
    t
};

#[inline(never)]
fn comma_uint_general(buf: &mut [u8], pos: usize, v: u16) -> usize {
    let mut c = Cursor { buf, pos };
    c.byte(b',');
    c.uint(u64::from(v));
    c.pos
}

/// Appends at `buf[pos..]` a copy of the bytes this row already holds at `start..end`; returns
/// the position after them, `None` (nothing written) when the span is longer than
/// [`REPEAT_MAX`] or a window does not fit.
#[inline(always)]
fn repeat(buf: &mut [u8], pos: usize, start: usize, end: usize) -> Option<usize> {
    let len = end.checked_sub(start).filter(|&l| l <= REPEAT_MAX)?;
    // A fixed-size window is copied (a few vector moves, no `memmove` call); only `len` bytes
    // of it count.
    let window: [u8; REPEAT_MAX] = *buf.get(start..)?.first_chunk::<REPEAT_MAX>()?;
    *buf.get_mut(pos..)?.first_chunk_mut::<REPEAT_MAX>()? = window;
    Some(pos + len)
}

/// `"00" "01" … "99"`: two decimal digits per lookup.
const DIGIT_PAIRS: &[u8; 200] = b"\
0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Writes into a buffer the caller sized for the values it will write
/// (`MAX_VALUE_BYTES` per value).
struct Cursor<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Cursor<'_> {
    #[inline(always)]
    fn byte(&mut self, b: u8) {
        self.buf[self.pos] = b;
        self.pos += 1;
    }

    #[inline]
    fn bytes(&mut self, s: &[u8]) {
        self.buf[self.pos..self.pos + s.len()].copy_from_slice(s);
        self.pos += s.len();
    }

    /// `v` in decimal, no leading zeros.
    #[inline]
    fn uint(&mut self, v: u64) {
        let mut tmp = [0u8; 20];
        let i = digits_right_aligned(&mut tmp, v);
        self.bytes(&tmp[i..]);
    }

    /// `v` with `D` (≤ 9) digits after the point, rounded half away from zero; `nan` for
    /// non-finite values. `D` is a constant so the scaling divisions compile to multiplications.
    #[inline(always)]
    fn fixed<const D: u32>(&mut self, v: f64) {
        if !v.is_finite() {
            self.bytes(b"nan");
            return;
        }
        let scale = 10u64.pow(D.min(9));
        let x = v.abs() * scale as f64 + 0.5;
        if x >= 1.8e19 {
            let s = format!("{v:e}");
            self.bytes(s.as_bytes());
            return;
        }
        if x < 4.0e9 {
            // The common case (quaternions, angles): 32-bit arithmetic throughout.
            let n = x as u32;
            if v < 0.0 && n != 0 {
                self.byte(b'-');
            }
            let scale32 = scale as u32;
            let int = n / scale32;
            if int < 10 {
                self.byte(b'0' + int as u8);
            } else {
                self.uint(u64::from(int));
            }
            self.fraction::<D>(n % scale32);
            return;
        }
        // `x ≥ 0.5`, so truncation is the floor: `n` is `|v|·10^D` rounded half up.
        let n = x as u64;
        if v < 0.0 && n != 0 {
            self.byte(b'-');
        }
        let int = n / scale;
        if int < 10 {
            self.byte(b'0' + int as u8);
        } else {
            self.uint(int);
        }
        self.fraction::<D>((n % scale) as u32);
    }

    /// `.` and `frac` as exactly `D` digits (leading zeros kept); nothing for `D = 0`.
    #[inline]
    fn fraction<const D: u32>(&mut self, mut frac: u32) {
        if D > 0 {
            self.byte(b'.');
            // Written right to left, two digits per step.
            let d = D.min(9) as usize;
            let end = self.pos + d;
            let digits = &mut self.buf[self.pos..end];
            let mut i = d;
            while i >= 2 {
                i -= 2;
                put_pair(digits, i, frac % 100);
                frac /= 100;
            }
            if i == 1 {
                digits[0] = b'0' + (frac % 10) as u8;
            }
            self.pos = end;
        }
    }
}

/// Writes the two decimal digits of `pair` (< 100) at `dst[at..at + 2]`: two stores, not a
/// two-byte `copy_from_slice` (a `memcpy` call on this path).
#[inline(always)]
fn put_pair(dst: &mut [u8], at: usize, pair: u32) {
    let p = pair as usize * 2;
    dst[at] = DIGIT_PAIRS[p];
    dst[at + 1] = DIGIT_PAIRS[p + 1];
}

/// Writes the decimal digits of `v` at the end of `tmp`; returns the index of the first digit
/// (`v = 0` writes one `0`). Positions before it are left as they were.
#[inline]
fn digits_right_aligned(tmp: &mut [u8; 20], mut v: u64) -> usize {
    let mut i = tmp.len();
    while v >= 100 {
        i -= 2;
        put_pair(tmp, i, (v % 100) as u32);
        v /= 100;
    }
    if v >= 10 {
        i -= 2;
        put_pair(tmp, i, v as u32);
    } else {
        i -= 1;
        tmp[i] = b'0' + v as u8;
    }
    i
}

/// Appends `v` with `decimals` (≤ 9) digits after the point, rounded half away from zero
/// (`nan` for non-finite values).
pub fn push_fixed(b: &mut Vec<u8>, v: f64, decimals: u32) {
    let mut tmp = [0u8; MAX_VALUE_BYTES];
    let mut c = Cursor {
        buf: &mut tmp,
        pos: 0,
    };
    match decimals {
        0 => c.fixed::<0>(v),
        1 => c.fixed::<1>(v),
        2 => c.fixed::<2>(v),
        3 => c.fixed::<3>(v),
        4 => c.fixed::<4>(v),
        5 => c.fixed::<5>(v),
        6 => c.fixed::<6>(v),
        7 => c.fixed::<7>(v),
        8 => c.fixed::<8>(v),
        _ => c.fixed::<9>(v),
    }
    let len = c.pos;
    b.extend_from_slice(&tmp[..len]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_point() {
        let f = |v, d| {
            let mut b = Vec::new();
            push_fixed(&mut b, v, d);
            String::from_utf8(b).unwrap()
        };
        assert_eq!(f(0.0, 3), "0.000");
        assert_eq!(f(-0.5, 2), "-0.50");
        assert_eq!(f(1.0000004, 6), "1.000000");
        assert_eq!(f(-0.0000001, 6), "0.000000");
        assert_eq!(f(12.0625, 4), "12.0625");
        assert_eq!(f(0.001234, 7), "0.0012340");
        assert_eq!(f(f64::NAN, 3), "nan");
        assert_eq!(f(1700000000.123456, 6), "1700000000.123456");
        for v in [-3.2, 0.6180339, 2.5e-7, 123.456] {
            let parsed: f64 = f(v, 7).parse().unwrap();
            assert!((parsed - v).abs() <= 0.5e-7 + 1e-12, "{v}");
        }
    }

    #[test]
    fn fixed_point_matches_std_formatting() {
        // A deterministic spread of magnitudes and signs (xorshift), including values near the
        // digit-pair boundaries of the formatter.
        let mut x = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..20_000 {
            let r = next();
            let mant = (r >> 11) as f64 / (1u64 << 53) as f64;
            let exp = (r % 23) as i32 - 8;
            let sign = if r & 1 == 0 { 1.0 } else { -1.0 };
            let v = sign * mant * 10f64.powi(exp);
            for d in [0u32, 3, 6, 7, 9] {
                let mut b = Vec::new();
                push_fixed(&mut b, v, d);
                let ours = String::from_utf8(b).unwrap();
                let std = format!("{:.*}", d as usize, v);
                let std = if std.trim_start_matches(['-', '0', '.']).is_empty() {
                    std.trim_start_matches('-').to_string()
                } else {
                    std
                };
                if ours != std {
                    // Only a tie decided differently may differ, by one unit in the last place.
                    let (a, b): (f64, f64) = (ours.parse().unwrap(), std.parse().unwrap());
                    assert!(
                        (a - b).abs() <= 1.000_001 * 10f64.powi(-(d as i32)) * a.abs().max(1.0),
                        "{v:e} with {d} decimals: ours {ours}, std {std}"
                    );
                }
            }
        }
    }

    /// `xorshift64`, for deterministic spreads of test values.
    fn xorshift(mut x: u64) -> impl FnMut() -> u64 {
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        }
    }

    #[test]
    fn point_digits_gives_the_eight_digits() {
        let check = |n: u32| {
            let mut dst = [0xAAu8; 12];
            point_digits(&mut dst, 2, n);
            let digits = format!("{n:08}");
            let want = format!("{}.{}", &digits[..1], &digits[1..]);
            assert_eq!(&dst[2..11], want.as_bytes(), "{n}");
            assert_eq!(dst[11], 0, "{n}");
            assert_eq!(dst[..2], [0xAA; 2], "{n}");
        };
        // Every value of each table index, the others at their extremes, then a random spread.
        for k in 0..1000 {
            for other in [0, 1, 999] {
                check(other * 1000 + k);
                check(k * 1000 + other);
                check((k % 100) * 1_000_000 + other * 1000 + other);
            }
        }
        let mut next = xorshift(0x2545_F491_4F6C_DD1D);
        for _ in 0..200_000 {
            check((next() % 100_000_000) as u32);
        }
        check(99_999_999);
        check(10_000_000);
    }

    /// `,` and `fixed::<7>`, the general path, for comparison with `comma_fixed7`.
    fn reference7(v: f32) -> Vec<u8> {
        let mut b = vec![b','];
        push_fixed(&mut b, f64::from(v), 7);
        b
    }

    fn formatted7(v: f32) -> Vec<u8> {
        let mut buf = [0u8; 64];
        let len = comma_fixed7(&mut buf, 0, v);
        buf[..len].to_vec()
    }

    fn formatted_quat7(q: [f32; 4]) -> Vec<u8> {
        let mut buf = [0u8; 256];
        let len = comma_quat7(&mut buf, 0, q);
        buf[..len].to_vec()
    }

    #[test]
    fn comma_fixed7_matches_the_general_formatter() {
        let check = |v: f32| {
            assert_eq!(formatted7(v), reference7(v), "{v:e} ({:#x})", v.to_bits());
        };
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            -0.5,
            5e-8,
            -5e-8,
            4.9e-8,
            -4.9e-8,
            9.99999995,
            -9.99999995,
            9.9999999,
            10.0,
            -10.0,
            1e9,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ] {
            check(v);
        }
        // Random bit patterns (every exponent), and random values in the fast path's range.
        let mut next = xorshift(0x9E37_79B9_7F4A_7C15);
        for _ in 0..300_000 {
            let r = next();
            check(f32::from_bits(r as u32));
            check(((r >> 32) as u32 as f32 / u32::MAX as f32 - 0.5) * 2.0);
            check(((r >> 32) as u32 as f32 / u32::MAX as f32 - 0.5) * 20.0);
        }
        // Quaternions: the four values at once, fast or not.
        for _ in 0..100_000 {
            let mut q = [0f32; 4];
            for v in &mut q {
                let r = next();
                *v = match r % 8 {
                    0 => f32::from_bits((r >> 32) as u32),
                    1 => 0.0,
                    _ => ((r >> 32) as u32 as f32 / u32::MAX as f32 - 0.5) * 2.0,
                };
            }
            let want: Vec<u8> = q.iter().flat_map(|&v| reference7(v)).collect();
            assert_eq!(formatted_quat7(q), want, "{q:?}");
        }
        // Around rounding ties of the 7th decimal (k·10⁻⁷ + 0.5·10⁻⁷), a few ulps either side.
        for _ in 0..20_000 {
            let k = (next() % 100_000_000) as f64;
            let tie = ((k + 0.5) * 1e-7) as f32;
            let b = tie.to_bits();
            for d in 0..5 {
                check(f32::from_bits(b + d - 2));
                check(-f32::from_bits(b + d - 2));
            }
        }
    }

    /// Every `f32` below 10 in magnitude (about 2·10⁹ values; minutes in release:
    /// `cargo test -p imu-io --release -- --ignored comma_fixed7_every`).
    #[test]
    #[ignore]
    fn comma_fixed7_every_fast_path_value() {
        let limit = 10.0f32.to_bits();
        for bits in 0..=limit {
            for v in [f32::from_bits(bits), -f32::from_bits(bits)] {
                assert_eq!(formatted7(v), reference7(v), "{v:e}");
            }
        }
    }

    #[test]
    fn rows_equal_per_value_formatting() {
        // Random rows with 6D quaternions equal (in some rows all, in others the first one or
        // two, or none), one bit off, NaN or unrelated, and values on both sides of the fast
        // path's range: every row must be what formatting each value with `push_fixed` gives.
        let sensors: Vec<String> = (0..5).map(|i| format!("s{i}")).collect();
        let joints = vec![
            ("h".to_string(), JointColumns::Hinge),
            ("b".to_string(), JointColumns::Spherical),
        ];
        let mut next = xorshift(0xD1B5_4A32_D192_ED03);
        let mut value = move || {
            let r = next();
            match r % 16 {
                0 => f32::NAN,
                1 => f32::from_bits((r >> 32) as u32),
                2 => ((r >> 32) as u32 as f32 - 2e9) * 1e-3,
                3 => -0.0,
                _ => ((r >> 32) as u32 as f32 / u32::MAX as f32 - 0.5) * 2.0,
            }
        };
        let mut w = EstimatesWriter::new(Vec::new(), &sensors, &joints).unwrap();
        let mut expected = String::from_utf8(w.out.clone()).unwrap();
        for row in 0..2_000 {
            let quats: Vec<[f32; 4]> = (0..5)
                .map(|_| [value(), value(), value(), value()])
                .collect();
            let quats_6d: Vec<[f32; 4]> = quats
                .iter()
                .enumerate()
                .map(|(i, q)| match (row + i) % 4 {
                    // Every eighth row all equal: the whole 6D block is one copy.
                    _ if row % 8 == 5 => *q,
                    0 | 1 => *q,
                    2 => [q[0], f32::from_bits(q[1].to_bits() ^ 1), q[2], q[3]],
                    _ => [value(), value(), value(), value()],
                })
                .collect();
            let joint_vals = [[value(), value(), value()], [value(), value(), value()]];
            // Every third row single digits only (the two-byte path), the others mixed.
            let flags: Vec<u16> = (0..5)
                .map(|i| match row % 3 {
                    0 => [0, 7, 1, 9, 8][(row + i) % 5],
                    _ => [0, 7, 16, 1234, u16::MAX][(row + i) % 5],
                })
                .collect();
            // Short slices are padded with NaN (and flags with 0), each on its own; entries past
            // the sensor count are ignored.
            let len = |k: usize| match (row / k) % 4 {
                0 => 3,
                1 => 6,
                _ => 5,
            };
            let (nq, n6, nf) = (len(1), len(3), len(7));
            let ext = |q: &[[f32; 4]]| {
                let mut v = q.to_vec();
                v.push([0.25; 4]);
                v
            };
            let (quats, quats_6d) = (ext(&quats), ext(&quats_6d));
            let mut flags = flags;
            flags.push(99);
            // Joint flags: none, one of the two, both, and one past the joint count.
            let joint_flags = [3u16, 65_535, 7];
            let nj = row % 4;
            let t_s = row as f64 * 1e-3;
            w.write_row(&EstimateRow {
                t_s,
                quats: &quats[..nq],
                joints: &joint_vals,
                quats_6d: &quats_6d[..n6],
                flags: &flags[..nf],
                joint_flags: &joint_flags[..nj],
            })
            .unwrap();
            let mut b = Vec::new();
            push_fixed(&mut b, t_s, 6);
            let pad = |v: &[[f32; 4]], i: usize| v.get(i).copied().unwrap_or([f32::NAN; 4]);
            let mut vals: Vec<f32> = Vec::new();
            (0..5).for_each(|i| vals.extend(pad(&quats[..nq], i)));
            vals.push(joint_vals[0][0]);
            vals.extend(joint_vals[1]);
            (0..5).for_each(|i| vals.extend(pad(&quats_6d[..n6], i)));
            for v in vals {
                b.push(b',');
                push_fixed(&mut b, f64::from(v), 7);
            }
            for i in 0..5 {
                b.extend_from_slice(
                    format!(",{}", flags[..nf].get(i).copied().unwrap_or(0)).as_bytes(),
                );
            }
            for j in 0..2 {
                b.extend_from_slice(
                    format!(",{}", joint_flags[..nj].get(j).copied().unwrap_or(0)).as_bytes(),
                );
            }
            b.push(b'\n');
            expected.push_str(std::str::from_utf8(&b).unwrap());
        }
        assert_eq!(String::from_utf8(w.finish().unwrap()).unwrap(), expected);
    }

    #[test]
    fn six_d_columns_equal_their_own_formatting() {
        // Near-identical, identical and different 6D quaternions: the 6D text must always be
        // what formatting the 6D values gives, whether it was copied or formatted.
        let sensors = vec!["a".to_string(), "b".to_string(), "c".to_string()];
        let q = [
            [0.70710677_f32, 0.0, -0.70710677, 1e-9],
            [1.0, 0.0, 0.0, 0.0],
            [0.5; 4],
        ];
        let q6 = [
            [
                f32::from_bits(0.70710677_f32.to_bits() + 1),
                0.0,
                -0.70710677,
                -1e-9,
            ],
            [1.0, 0.0, 0.0, 0.0],
            [0.5, 0.5, 0.5, -0.5],
        ];
        let mut w = EstimatesWriter::new(Vec::new(), &sensors, &[]).unwrap();
        w.write_row(&EstimateRow {
            t_s: 1.0,
            quats: &q,
            joints: &[],
            quats_6d: &q6,
            flags: &[0, 0, 0],
            joint_flags: &[],
        })
        .unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let row: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
        for (i, q6) in q6.iter().enumerate() {
            for (k, v) in q6.iter().enumerate() {
                let mut b = Vec::new();
                push_fixed(&mut b, f64::from(*v), 7);
                assert_eq!(
                    row[1 + 12 + 4 * i + k],
                    String::from_utf8(b).unwrap(),
                    "6D {i}.{k}"
                );
            }
        }
    }

    #[test]
    fn header_and_row() {
        let sensors = vec!["a".to_string(), "b".to_string()];
        let joints = vec![
            ("elbow".to_string(), JointColumns::Hinge),
            ("hip".to_string(), JointColumns::Spherical),
        ];
        let mut w = EstimatesWriter::new(Vec::new(), &sensors, &joints).unwrap();
        w.write_row(&EstimateRow {
            t_s: 0.5,
            quats: &[[1.0, 0.0, 0.0, 0.0], [0.5, 0.5, -0.5, 0.5]],
            joints: &[[0.25, 0.0, 0.0], [0.1, -0.2, 0.3]],
            quats_6d: &[[1.0, 0.0, 0.0, 0.0]],
            flags: &[16, 0],
            joint_flags: &[264],
        })
        .unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "t,a.quat_w,a.quat_x,a.quat_y,a.quat_z,b.quat_w,b.quat_x,b.quat_y,b.quat_z,elbow.angle,hip.roll,hip.pitch,hip.yaw,\
             a.quat6d_w,a.quat6d_x,a.quat6d_y,a.quat6d_z,b.quat6d_w,b.quat6d_x,b.quat6d_y,b.quat6d_z,a.flags,b.flags,\
             elbow.flags,hip.flags"
        );
        assert_eq!(
            lines.next().unwrap(),
            "0.500000,1.0000000,0.0000000,0.0000000,0.0000000,0.5000000,0.5000000,-0.5000000,0.5000000,0.2500000,0.1000000,-0.2000000,0.3000000,\
             1.0000000,0.0000000,0.0000000,0.0000000,nan,nan,nan,nan,16,0,264,0"
        );
    }
}
