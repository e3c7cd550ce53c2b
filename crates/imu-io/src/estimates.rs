//! Writer for estimates CSV files (`docs/FORMATS.md` §2).
//!
//! Columns: `t`, then per sensor `<sensor>.quat_w, quat_x, quat_y, quat_z` (sensor → world,
//! Hamilton, scalar first), then per joint `<joint>.angle` (hinge, rad) or `<joint>.roll,
//! <joint>.pitch, <joint>.yaw` (3-DOF, Z-Y-X, rad), then the extra columns
//! `<sensor>.quat6d_w, quat6d_x, quat6d_y, quat6d_z` (the orientation filter's heading-free 6D
//! estimate, sensor → world; NaN without a filter) and `<sensor>.flags` (the
//! [`imu_core::SampleFlags`] bits of the sensor's latest sample, decimal).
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
}

/// Streams estimate rows to any writer. Call [`EstimatesWriter::finish`] to flush.
#[derive(Debug)]
pub struct EstimatesWriter<W: Write> {
    out: W,
    joints: Vec<JointColumns>,
    n_sensors: usize,
    buf: Vec<u8>,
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
        h.push('\n');
        out.write_all(h.as_bytes())?;
        Ok(Self {
            out,
            joints: joints.iter().map(|(_, k)| *k).collect(),
            n_sensors: sensors.len(),
            buf: Vec::new(),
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
        let values = 1 + 9 * self.n_sensors + n_joint_values;
        let need = values * MAX_VALUE_BYTES + 1;
        if self.buf.len() < need {
            self.buf.resize(need, 0);
        }
        let mut c = Cursor {
            buf: &mut self.buf,
            pos: 0,
        };
        c.fixed::<6>(row.t_s);
        for i in 0..self.n_sensors {
            let q = row.quats.get(i).copied().unwrap_or([f32::NAN; 4]);
            for v in q {
                c.byte(b',');
                c.fixed::<7>(f64::from(v));
            }
        }
        for (j, kind) in self.joints.iter().enumerate() {
            let v = row.joints.get(j).copied().unwrap_or([f32::NAN; 3]);
            let n = match kind {
                JointColumns::Hinge => 1,
                JointColumns::Spherical => 3,
            };
            for a in &v[..n] {
                c.byte(b',');
                c.fixed::<7>(f64::from(*a));
            }
        }
        for i in 0..self.n_sensors {
            let q6 = row.quats_6d.get(i).copied().unwrap_or([f32::NAN; 4]);
            for v in q6 {
                c.byte(b',');
                c.fixed::<7>(f64::from(v));
            }
        }
        for i in 0..self.n_sensors {
            c.byte(b',');
            c.uint(u64::from(row.flags.get(i).copied().unwrap_or(0)));
        }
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
        })
        .unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "t,a.quat_w,a.quat_x,a.quat_y,a.quat_z,b.quat_w,b.quat_x,b.quat_y,b.quat_z,elbow.angle,hip.roll,hip.pitch,hip.yaw,\
             a.quat6d_w,a.quat6d_x,a.quat6d_y,a.quat6d_z,b.quat6d_w,b.quat6d_x,b.quat6d_y,b.quat6d_z,a.flags,b.flags"
        );
        assert_eq!(
            lines.next().unwrap(),
            "0.500000,1.0000000,0.0000000,0.0000000,0.0000000,0.5000000,0.5000000,-0.5000000,0.5000000,0.2500000,0.1000000,-0.2000000,0.3000000,\
             1.0000000,0.0000000,0.0000000,0.0000000,nan,nan,nan,nan,16,0"
        );
    }
}
