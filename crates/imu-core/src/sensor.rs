//! Sensor models: raw output words / ADC counts → SI units, and back (for the simulator).
//!
//! Every model works in the sensor's own frame (the axes printed on the part, after the
//! optional [`AxisRemap`] of the generic model). Forward conversions return a [`Decoded`]: the
//! value in SI units plus the flags it earned (`*_SATURATED` when an axis sat at the end of its
//! range, [`SampleFlags::INVALID_VALUE`] when a word is impossible for the configured part).
//! A saturated axis keeps its (clipped) value but is never passed on unflagged.
//!
//! Inverse conversions (`*_to_raw`) round to the nearest count and clip to the range, exactly as
//! the part would; `raw → SI → raw` is the identity and `SI → raw → SI` is within one LSB for
//! in-range values.
//!
//! Parts:
//! - [`Lis331dlh`]: ST 3-axis digital accelerometer, ±2 / ±4 / ±8 g, 12 significant bits
//!   left-justified in a 16-bit two's-complement word, 1 / 2 / 3.9 mg per digit (datasheet typ.).
//! - [`Lpr503al`]: ST 2-axis (x, y) analog gyroscope read by an ADC; 1x output (8.3 mV per °/s,
//!   ±120 °/s) or 4x output (33.3 mV per °/s, ±30 °/s), zero-rate level ≈ 1.23 V.
//! - [`Digital3`]: any 3-axis digital accelerometer, gyroscope or magnetometer given its scale,
//!   offset, range and axis remap.

// Per-axis arithmetic over several parallel arrays reads best with an index.
#![allow(clippy::needless_range_loop)]

use crate::types::{STANDARD_GRAVITY_M_S2, SampleFlags, Vec3};

/// Degrees to radians.
const DEG_TO_RAD: f32 = core::f32::consts::PI / 180.0;

/// A converted 3-axis reading: the value in SI units (sensor frame) and the flags it earned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// The reading in SI units (m/s², rad/s, or the magnetometer's unit), sensor frame.
    /// `NAN` marks an axis the part does not have.
    pub value: Vec3,
    /// `ACC_SATURATED` / `GYR_SATURATED` / `MAG_SATURATED` and/or `INVALID_VALUE`.
    pub flags: SampleFlags,
    /// Per-axis saturation (`true` = that axis sat at the end of its range).
    pub saturated: [bool; 3],
}

/// Round half away from zero without `std` (`f32::round` is not in `core`).
fn round_f32(x: f32) -> f32 {
    libm::roundf(x)
}

// ---------------------------------------------------------------------------------------------
// LIS331DLH
// ---------------------------------------------------------------------------------------------

/// Full-scale range of the LIS331DLH.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lis331dlhRange {
    /// ±2 g, 1 mg per digit.
    #[default]
    G2,
    /// ±4 g, 2 mg per digit.
    G4,
    /// ±8 g, 3.9 mg per digit.
    G8,
}

impl Lis331dlhRange {
    /// Typical sensitivity in mg per digit (of the 12-bit count).
    pub const fn mg_per_digit(self) -> f32 {
        match self {
            Self::G2 => 1.0,
            Self::G4 => 2.0,
            Self::G8 => 3.9,
        }
    }
}

/// The LIS331DLH 3-axis digital accelerometer (sensor frame = the part's x, y, z).
///
/// Output words are 16-bit little-endian two's complement with 12 significant bits
/// left-justified: `counts = word >> 4` (arithmetic), `a[g] = counts · S / 1000` with `S` in mg
/// per digit. A count of −2048 or +2047 is the end of the range and is flagged
/// [`SampleFlags::ACC_SATURATED`]. Non-zero low nibbles are accepted (some drivers fill them)
/// and ignored.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Lis331dlh {
    /// Configured full-scale range.
    pub range: Lis331dlhRange,
}

impl Lis331dlh {
    /// Smallest 12-bit count.
    pub const MIN_COUNT: i16 = -2048;
    /// Largest 12-bit count.
    pub const MAX_COUNT: i16 = 2047;

    /// A model for the given range.
    pub const fn new(range: Lis331dlhRange) -> Self {
        Self { range }
    }

    /// Size of one count (one LSB) in m/s².
    pub fn lsb_m_s2(&self) -> f32 {
        self.range.mg_per_digit() * 1.0e-3 * STANDARD_GRAVITY_M_S2
    }

    /// Output words (x, y, z) → specific force in m/s², sensor frame.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn to_si(&self, words: [i16; 3]) -> Decoded {
        let lsb = self.lsb_m_s2();
        let mut value = [0.0; 3];
        let mut saturated = [false; 3];
        let mut flags = SampleFlags(0);
        for i in 0..3 {
            let counts = words[i] >> 4;
            value[i] = f32::from(counts) * lsb;
            if counts <= Self::MIN_COUNT || counts >= Self::MAX_COUNT {
                saturated[i] = true;
                flags.insert(SampleFlags::ACC_SATURATED);
            }
        }
        Decoded {
            value,
            flags,
            saturated,
        }
    }

    /// Specific force in m/s² (sensor frame) → the output words the part would produce
    /// (rounded to the nearest count, clipped to the range, left-justified). Non-finite input
    /// gives 0 on that axis.
    pub fn to_raw(&self, acc_m_s2: Vec3) -> [i16; 3] {
        let lsb = self.lsb_m_s2();
        let mut out = [0i16; 3];
        for i in 0..3 {
            let c = counts_from_f32(
                acc_m_s2[i] / lsb,
                f32::from(Self::MIN_COUNT),
                f32::from(Self::MAX_COUNT),
            );
            // c is within -2048..=2047, so c * 16 fits in i16.
            out[i] = (c as i16).wrapping_mul(16);
        }
        out
    }
}

/// Round and clip a count; non-finite gives 0. Never panics, even if `min > max` (a
/// misconfigured range; `max` wins).
fn counts_from_f32(x: f32, min: f32, max: f32) -> i32 {
    if !x.is_finite() {
        return 0;
    }
    round_f32(x).max(min).min(max) as i32
}

// ---------------------------------------------------------------------------------------------
// LPR503AL
// ---------------------------------------------------------------------------------------------

/// Which analog output of the LPR503AL the ADC reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lpr503Output {
    /// 1x output: 8.3 mV per °/s, ±120 °/s (very probably what the thesis used, SEED §1).
    #[default]
    X1,
    /// 4x amplified output: 33.3 mV per °/s, ±30 °/s.
    X4,
}

/// The LPR503AL 2-axis (x, y) analog gyroscope read by an ADC; there is no z axis
/// (the z value is always `NAN`).
///
/// `ω[°/s] = (adc · V_ref / 2^bits − V_0) / S`, then converted to rad/s. The zero-rate level
/// `V_0` is nominal; the at-rest bias (calibration) removes the actual offset. A reading at
/// ADC count 0 or `2^bits − 1`, or beyond `full_scale_dps`, is flagged
/// [`SampleFlags::GYR_SATURATED`]; a count above `2^bits − 1` is impossible and flagged
/// [`SampleFlags::INVALID_VALUE`] (its axis becomes `NAN`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lpr503al {
    /// Which output is wired to the ADC.
    pub output: Lpr503Output,
    /// Zero-rate output level in volts (datasheet typ. 1.23 V).
    pub zero_rate_v: f32,
    /// Sensitivity in volts per °/s (8.3e-3 for 1x, 33.3e-3 for 4x).
    pub sensitivity_v_per_dps: f32,
    /// ADC reference voltage in volts (3.3 V on the thesis module).
    pub adc_ref_v: f32,
    /// ADC resolution in bits (10 on the PIC18LF2580), 1..=16.
    pub adc_bits: u8,
    /// Rated full scale in °/s (120 for 1x, 30 for 4x); beyond it the reading is flagged.
    pub full_scale_dps: f32,
}

impl Default for Lpr503al {
    fn default() -> Self {
        Self::new(Lpr503Output::X1)
    }
}

impl Lpr503al {
    /// The datasheet defaults for `output` on a 10-bit ADC at 3.3 V.
    pub const fn new(output: Lpr503Output) -> Self {
        let (sensitivity_v_per_dps, full_scale_dps) = match output {
            Lpr503Output::X1 => (8.3e-3, 120.0),
            Lpr503Output::X4 => (33.3e-3, 30.0),
        };
        Self {
            output,
            zero_rate_v: 1.23,
            sensitivity_v_per_dps,
            adc_ref_v: 3.3,
            adc_bits: 10,
            full_scale_dps,
        }
    }

    /// Largest ADC count, `2^bits − 1` (bits clamped to 1..=16).
    pub fn max_count(&self) -> u16 {
        let bits = u32::from(self.adc_bits.clamp(1, 16));
        (u32::MAX >> (32 - bits)) as u16
    }

    /// Volts per ADC count, `V_ref / 2^bits`.
    pub fn volts_per_count(&self) -> f32 {
        self.adc_ref_v / (f32::from(self.max_count()) + 1.0)
    }

    /// Size of one ADC count (one LSB) in rad/s.
    pub fn lsb_rad_s(&self) -> f32 {
        self.volts_per_count() / self.sensitivity_v_per_dps * DEG_TO_RAD
    }

    /// ADC counts (x, y) → angular rate in rad/s, sensor frame; z is `NAN`.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn to_si(&self, adc: [u16; 2]) -> Decoded {
        let max = self.max_count();
        let vpc = self.volts_per_count();
        let mut value = [f32::NAN; 3];
        let mut saturated = [false; 3];
        let mut flags = SampleFlags(0);
        for i in 0..2 {
            if adc[i] > max {
                flags.insert(SampleFlags::INVALID_VALUE);
                continue;
            }
            let dps = (f32::from(adc[i]) * vpc - self.zero_rate_v) / self.sensitivity_v_per_dps;
            value[i] = dps * DEG_TO_RAD;
            if adc[i] == 0 || adc[i] == max || f32::abs(dps) > self.full_scale_dps {
                saturated[i] = true;
                flags.insert(SampleFlags::GYR_SATURATED);
            }
        }
        Decoded {
            value,
            flags,
            saturated,
        }
    }

    /// Angular rate in rad/s (x, y; z ignored) → the ADC counts this part and ADC would give
    /// (rounded, clipped to `0..=2^bits − 1`). Non-finite input gives the zero-rate count.
    pub fn to_raw(&self, gyr_rad_s: Vec3) -> [u16; 2] {
        let vpc = self.volts_per_count();
        let max = f32::from(self.max_count());
        let mut out = [0u16; 2];
        for i in 0..2 {
            let w = if gyr_rad_s[i].is_finite() {
                gyr_rad_s[i]
            } else {
                0.0
            };
            let volts = w / DEG_TO_RAD * self.sensitivity_v_per_dps + self.zero_rate_v;
            out[i] = counts_from_f32(volts / vpc, 0.0, max) as u16;
        }
        out
    }
}

// ---------------------------------------------------------------------------------------------
// Generic digital 3-axis sensor
// ---------------------------------------------------------------------------------------------

/// Axis remap and sign: output axis `i` (sensor frame) = `sign_i · input[src[i]]` (part frame).
///
/// Built with [`AxisRemap::new`], which checks that `src` is a permutation of 0, 1, 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisRemap {
    src: [u8; 3],
    negate: [bool; 3],
}

impl Default for AxisRemap {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl AxisRemap {
    /// No remap: sensor frame = part frame.
    pub const IDENTITY: Self = Self {
        src: [0, 1, 2],
        negate: [false; 3],
    };

    /// `Some` when `src` is a permutation of `[0, 1, 2]`. `negate[i]` flips output axis `i`.
    pub const fn new(src: [u8; 3], negate: [bool; 3]) -> Option<Self> {
        let mut seen = [false; 3];
        let mut i = 0;
        while i < 3 {
            let s = src[i] as usize;
            if s > 2 || seen[s] {
                return None;
            }
            seen[s] = true;
            i += 1;
        }
        Some(Self { src, negate })
    }

    /// Source axis (part frame) of each output axis.
    pub const fn src(&self) -> [u8; 3] {
        self.src
    }

    /// Whether each output axis is negated.
    pub const fn negate(&self) -> [bool; 3] {
        self.negate
    }

    /// Part frame → sensor frame.
    pub fn apply(&self, v: Vec3) -> Vec3 {
        let mut out = [0.0; 3];
        for i in 0..3 {
            let x = v[usize::from(self.src[i])];
            out[i] = if self.negate[i] { -x } else { x };
        }
        out
    }

    /// Sensor frame → part frame (the inverse of [`apply`](Self::apply)).
    pub fn invert(&self, v: Vec3) -> Vec3 {
        let mut out = [0.0; 3];
        for i in 0..3 {
            let x = if self.negate[i] { -v[i] } else { v[i] };
            out[usize::from(self.src[i])] = x;
        }
        out
    }

    /// Same as `apply` for flags per axis.
    fn apply_bool(&self, v: [bool; 3]) -> [bool; 3] {
        [
            v[usize::from(self.src[0])],
            v[usize::from(self.src[1])],
            v[usize::from(self.src[2])],
        ]
    }
}

/// What a [`Digital3`] measures; selects the saturation flag it raises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SensorKind {
    /// Accelerometer (value in m/s²): [`SampleFlags::ACC_SATURATED`].
    #[default]
    Accelerometer,
    /// Gyroscope (value in rad/s): [`SampleFlags::GYR_SATURATED`].
    Gyroscope,
    /// Magnetometer (value in the unit of `scale`): [`SampleFlags::MAG_SATURATED`].
    Magnetometer,
}

impl SensorKind {
    /// The saturation flag bit of this kind of sensor.
    pub const fn saturation_flag(self) -> u16 {
        match self {
            Self::Accelerometer => SampleFlags::ACC_SATURATED,
            Self::Gyroscope => SampleFlags::GYR_SATURATED,
            Self::Magnetometer => SampleFlags::MAG_SATURATED,
        }
    }
}

/// A generic 3-axis digital sensor (accelerometer, gyroscope or magnetometer).
///
/// `counts = word >> right_shift` (arithmetic; use 4 for 12-bit left-justified parts),
/// `part[i] = (counts_i − offset_counts_i) · scale`, `value = remap(part)`.
/// `scale` is in SI units per count: m/s² per count for an accelerometer, rad/s per count for a
/// gyroscope, any unit per count for a magnetometer (only its direction is used downstream).
/// A count at or beyond `min_count` / `max_count` is flagged saturated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Digital3 {
    /// What it measures (selects the saturation flag).
    pub kind: SensorKind,
    /// SI units per count (see the type doc).
    pub scale: f32,
    /// Zero offset in counts, per part axis, subtracted before scaling.
    pub offset_counts: Vec3,
    /// Right shift applied to the word before use (0..=15).
    pub right_shift: u8,
    /// Smallest count the part produces (after the shift); readings at or below are saturated.
    pub min_count: i16,
    /// Largest count the part produces (after the shift); readings at or above are saturated.
    pub max_count: i16,
    /// Part frame → sensor frame.
    pub remap: AxisRemap,
}

impl Digital3 {
    /// A 16-bit part (full `i16` range, no shift, no offset, no remap) with `scale` SI units
    /// per count.
    pub const fn new(kind: SensorKind, scale: f32) -> Self {
        Self {
            kind,
            scale,
            offset_counts: [0.0; 3],
            right_shift: 0,
            min_count: i16::MIN,
            max_count: i16::MAX,
            remap: AxisRemap::IDENTITY,
        }
    }

    /// Output words → SI value in the sensor frame.
    #[cfg_attr(not(target_os = "none"), inline(always))]
    pub fn to_si(&self, words: [i16; 3]) -> Decoded {
        let shift = u32::from(self.right_shift.min(15));
        let mut part = [0.0; 3];
        let mut sat_part = [false; 3];
        for i in 0..3 {
            let c = words[i] >> shift;
            part[i] = (f32::from(c) - self.offset_counts[i]) * self.scale;
            sat_part[i] = c <= self.min_count || c >= self.max_count;
        }
        let saturated = self.remap.apply_bool(sat_part);
        let mut flags = SampleFlags(0);
        if saturated.iter().any(|&s| s) {
            flags.insert(self.kind.saturation_flag());
        }
        let mut value = self.remap.apply(part);
        if !self.scale.is_finite() {
            value = [f32::NAN; 3];
            flags.insert(SampleFlags::INVALID_VALUE);
        }
        Decoded {
            value,
            flags,
            saturated,
        }
    }

    /// SI value (sensor frame) → output words (rounded, clipped to the count range, shifted
    /// back). Non-finite input or a zero scale gives the offset count.
    pub fn to_raw(&self, value: Vec3) -> [i16; 3] {
        let shift = u32::from(self.right_shift.min(15));
        let part = self.remap.invert(value);
        let mut out = [0i16; 3];
        for i in 0..3 {
            let c = counts_from_f32(
                part[i] / self.scale + self.offset_counts[i],
                f32::from(self.min_count),
                f32::from(self.max_count),
            );
            let c = if part[i].is_finite() && self.scale != 0.0 {
                c
            } else {
                counts_from_f32(
                    self.offset_counts[i],
                    f32::from(self.min_count),
                    f32::from(self.max_count),
                )
            };
            out[i] = (c << shift).clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lis_decodes_one_g() {
        let m = Lis331dlh::new(Lis331dlhRange::G2);
        // 1000 counts at 1 mg/digit = 1 g.
        let d = m.to_si([1000 << 4, 0, -1000 << 4]);
        assert!((d.value[0] - STANDARD_GRAVITY_M_S2).abs() < 1e-4);
        assert!((d.value[2] + STANDARD_GRAVITY_M_S2).abs() < 1e-4);
        assert_eq!(d.flags, SampleFlags(0));
    }

    #[test]
    fn lis_flags_saturation() {
        let m = Lis331dlh::new(Lis331dlhRange::G8);
        let d = m.to_si([i16::MAX, 0, i16::MIN]);
        assert!(d.flags.contains(SampleFlags::ACC_SATURATED));
        assert_eq!(d.saturated, [true, false, true]);
        let raw = m.to_raw([200.0, 0.0, -200.0]);
        assert_eq!(raw, [2047 << 4, 0, -2048 << 4]);
    }

    #[test]
    fn lpr_zero_rate_and_scale() {
        let m = Lpr503al::new(Lpr503Output::X1);
        let zero = m.to_raw([0.0; 3]);
        // 1.23 V / (3.3 V / 1024) = 381.7 → 382.
        assert_eq!(zero, [382, 382]);
        let d = m.to_si(zero);
        assert!(d.value[0].abs() < m.lsb_rad_s());
        assert!(d.value[2].is_nan());
        let d = m.to_si([1023, 0]);
        assert!(d.flags.contains(SampleFlags::GYR_SATURATED));
        let d = m.to_si([1024, 500]);
        assert!(d.flags.contains(SampleFlags::INVALID_VALUE));
        assert!(d.value[0].is_nan());
        assert!(d.value[1].is_finite());
    }

    #[test]
    fn misconfigured_range_does_not_panic() {
        let mut m = Digital3::new(SensorKind::Accelerometer, 0.01);
        m.min_count = 100;
        m.max_count = -100;
        m.right_shift = 200;
        let raw = m.to_raw([1.0, -1.0, f32::NAN]);
        let d = m.to_si(raw);
        assert!(d.value.iter().all(|v| v.is_finite()));
        let z = Digital3::new(SensorKind::Gyroscope, 0.0);
        assert_eq!(z.to_raw([1.0, 2.0, 3.0]), [0, 0, 0]);
    }

    #[test]
    fn remap_rejects_non_permutation() {
        assert!(AxisRemap::new([0, 0, 1], [false; 3]).is_none());
        assert!(AxisRemap::new([0, 1, 3], [false; 3]).is_none());
        let r = AxisRemap::new([2, 0, 1], [true, false, false]).unwrap();
        let v = r.apply([1.0, 2.0, 3.0]);
        assert_eq!(v, [-3.0, 1.0, 2.0]);
        assert_eq!(r.invert(v), [1.0, 2.0, 3.0]);
    }
}
