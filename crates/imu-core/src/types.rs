//! Types every stage of the pipeline shares.
//!
//! Conventions (the whole crate):
//! - SI units: specific force in m/s², angular rate in rad/s, time in seconds or microseconds
//!   (the name says which), magnetic field in any unit (only its direction is used).
//! - Vectors are in the frame named by the field; a sensor's readings are in the sensor frame.
//! - Quaternions are Hamilton, scalar first `[w, x, y, z]`, and rotate vectors from the sensor
//!   (or child) frame into the world (or parent) frame. World z points up.
//! - Euler angles are Z-Y-X: `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
//! - A missing axis or value is `f32::NAN` (a 2-axis gyro has `gyr_rad_s[2] = NAN`).

/// A 3-vector of `f32`; the frame and unit are given by the name of the field holding it.
pub type Vec3 = [f32; 3];

/// Per-sample flags: what happened to this sample on its way through the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct SampleFlags(pub u16);

impl SampleFlags {
    /// An accelerometer axis was at the end of its range: the value is not trustworthy.
    pub const ACC_SATURATED: u16 = 1 << 0;
    /// A gyroscope axis was at the end of its range.
    pub const GYR_SATURATED: u16 = 1 << 1;
    /// A magnetometer axis was at the end of its range.
    pub const MAG_SATURATED: u16 = 1 << 2;
    /// The median filter replaced an outlier on at least one gyro axis.
    pub const SPIKE_REMOVED: u16 = 1 << 3;
    /// The rest detector considers the sensor at rest.
    pub const AT_REST: u16 = 1 << 4;
    /// The reading repeats the previous one (the master had nothing new).
    pub const STALE: u16 = 1 << 5;
    /// Samples were lost before this one (master overrun or sequence gap).
    pub const GAP_BEFORE: u16 = 1 << 6;
    /// A value was NaN or infinite and was ignored.
    pub const INVALID_VALUE: u16 = 1 << 7;
    /// The bias estimate was updated on this sample.
    pub const BIAS_UPDATED: u16 = 1 << 8;
    /// An external (non-gravity) acceleration was detected and the accelerometer was not trusted.
    pub const ACC_DISTURBED: u16 = 1 << 9;
    /// A magnetic disturbance was detected and the magnetometer was not trusted.
    pub const MAG_DISTURBED: u16 = 1 << 10;

    /// Whether every bit of `mask` is set.
    pub const fn contains(self, mask: u16) -> bool {
        self.0 & mask == mask
    }

    /// Sets the bits of `mask`.
    pub fn insert(&mut self, mask: u16) {
        self.0 |= mask;
    }
}

/// One sensor's reading in SI units, in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time in microseconds on the recording's clock (monotonic, not necessarily uniform).
    pub t_us: u64,
    /// Specific force in m/s² (at rest, about +9.81 on the axis pointing up). `NAN` = absent.
    pub acc_m_s2: Vec3,
    /// Angular rate in rad/s. `NAN` = absent (a 2-axis gyro has no z).
    pub gyr_rad_s: Vec3,
    /// Magnetic field, any unit (direction only). `NAN` = absent.
    pub mag: Vec3,
    /// Flags collected so far.
    pub flags: SampleFlags,
}

impl ImuSample {
    /// A sample at `t_us` with every value absent.
    pub const fn empty(t_us: u64) -> Self {
        Self {
            t_us,
            acc_m_s2: [f32::NAN; 3],
            gyr_rad_s: [f32::NAN; 3],
            mag: [f32::NAN; 3],
            flags: SampleFlags(0),
        }
    }
}

/// Standard gravity in m/s².
pub const STANDARD_GRAVITY_M_S2: f32 = 9.806_65;

/// Whether `x` is positive and finite (`false` for NaN and ±∞): a valid time step or time
/// constant.
///
/// Written as two ordered comparisons: LLVM turns `x > 0.0 && x.is_finite()` (and `x < ∞`) into
/// a floating-point class test, lowered to a dozen integer instructions on the bits (and to a
/// chain of branches where the test guards a value) on x86-64 and on the Cortex-M4F alike, in
/// every per-sample update that checks its step or time constant. With this form the replay
/// runs 32 instructions per module-sample fewer (callgrind), the Cortex-M4F pipeline 71 and the
/// 6D filter 67 per sample fewer (`scripts/mcu-bench.sh`: 1 632 → 1 561, 1 121 → 1 054).
#[inline(always)]
pub(crate) fn positive_finite(x: f32) -> bool {
    x > 0.0 && x <= f32::MAX
}
