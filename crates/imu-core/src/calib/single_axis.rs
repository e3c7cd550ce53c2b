//! The thesis's single-axis misalignment correction (SEED §6).
//!
//! Rotate the sensor about one joint axis by a known angle `α_r`, integrate both gyro axes
//! (x, y) to angles and take each axis's signed peak (largest absolute value). With `α_s` the
//! smaller peak, `α_l` the larger and `s = sign(α_s·α_l)`:
//!
//! - `β = atan(|α_s| / |α_l|)`
//! - `M = [[cos β, −s·sin β], [−s·sin β, cos β]]`
//! - `k = |α_r| / (|α_l|·cos β − |α_s|·sin β)`
//!
//! and the corrected rates are `ω_c = k·M·ω_s` (x and y only). Up to scale `k·M` inverts a
//! *symmetric* cross-coupling `[[cos β, sin β], [sin β, cos β]]` (two axes leaning towards each
//! other), not a rigid rotation; it helps only when one axis rotates, and it ignores the sensor
//! z axis. [`super::alignment`] solves the full 3-D problem. Angles may be in any unit as long
//! as `α_r` and the peaks share it.
//!
//! ```
//! use imu_core::calib::single_axis::SingleAxisCorrection;
//! // The digest's worked example (degrees): peaks 89° and 1.5° for a true 90° rotation.
//! let c = SingleAxisCorrection::from_peaks(90.0, 89.0, 1.5)?;
//! let [x, y] = c.apply_unscaled([89.0, 1.5]);
//! assert!((x - 88.96).abs() < 0.01 && y.abs() < 0.01);
//! assert!((c.k - 1.0117).abs() < 1e-4);
//! # Ok::<(), imu_core::calib::CalibError>(())
//! ```

use super::CalibError;

/// The correction `ω_c = k·M·ω_s` on the x and y gyro axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingleAxisCorrection {
    /// `β` in rad.
    pub beta_rad: f32,
    /// `s = sign(α_s·α_l)`: +1 or −1.
    pub s: f32,
    /// Scale factor `k` (dimensionless).
    pub k: f32,
    /// `M` as rows `[[m11, m12], [m21, m22]]`.
    pub m: [[f32; 2]; 2],
}

impl SingleAxisCorrection {
    /// From the known angle `true_angle` and the signed peaks of the integrated x and y rates
    /// (same unit). Errors: non-finite input, zero true angle or both peaks zero, or a
    /// denominator of `k` that is not positive (the smaller peak is too large).
    pub fn from_peaks(true_angle: f32, peak_x: f32, peak_y: f32) -> Result<Self, CalibError> {
        for (i, v) in [true_angle, peak_x, peak_y].into_iter().enumerate() {
            if !v.is_finite() {
                return Err(CalibError::NonFinite { index: i });
            }
        }
        let (ax, ay) = (f32::abs(peak_x), f32::abs(peak_y));
        let (small, large) = if ax <= ay { (ax, ay) } else { (ay, ax) };
        if large == 0.0 || true_angle == 0.0 {
            return Err(CalibError::Degenerate);
        }
        let s = if peak_x * peak_y < 0.0 { -1.0 } else { 1.0 };
        let beta = libm::atanf(small / large);
        let (sb, cb) = (libm::sinf(beta), libm::cosf(beta));
        let denom = large * cb - small * sb;
        if denom <= 0.0 {
            return Err(CalibError::Degenerate);
        }
        Ok(Self {
            beta_rad: beta,
            s,
            k: f32::abs(true_angle) / denom,
            m: [[cb, -s * sb], [-s * sb, cb]],
        })
    }

    /// `M·v` (without the scale `k`).
    pub fn apply_unscaled(&self, v: [f32; 2]) -> [f32; 2] {
        [
            self.m[0][0] * v[0] + self.m[0][1] * v[1],
            self.m[1][0] * v[0] + self.m[1][1] * v[1],
        ]
    }

    /// `k·M·v`: the corrected x, y rates (or angles).
    pub fn apply(&self, v: [f32; 2]) -> [f32; 2] {
        let [x, y] = self.apply_unscaled(v);
        [self.k * x, self.k * y]
    }

    /// `k·M` embedded in a 3×3 matrix (rows; z untouched), e.g. for
    /// [`crate::tracker::Tracker::set_gyro_correction`].
    pub fn matrix3(&self) -> [[f32; 3]; 3] {
        let k = self.k;
        [
            [k * self.m[0][0], k * self.m[0][1], 0.0],
            [k * self.m[1][0], k * self.m[1][1], 0.0],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Corrects a 3-axis rate in place (x and y; z untouched, as in the thesis).
    pub fn apply_rate(&self, gyr_rad_s: &mut [f32; 3]) {
        let [x, y] = self.apply([gyr_rad_s[0], gyr_rad_s[1]]);
        gyr_rad_s[0] = x;
        gyr_rad_s[1] = y;
    }
}

/// Streaming step 2 of the calibration: integrates the x and y rates of a calibration rotation
/// (rectangular rule, as the thesis) and keeps each axis's signed peak.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PeakIntegrator {
    /// Integrated x, y angles so far (rad).
    pub angle_rad: [f32; 2],
    /// Signed peaks (largest absolute value) of the integrated angles (rad).
    pub peak_rad: [f32; 2],
    samples: usize,
}

impl PeakIntegrator {
    /// Empty integrator.
    pub const fn new() -> Self {
        Self {
            angle_rad: [0.0; 2],
            peak_rad: [0.0; 2],
            samples: 0,
        }
    }

    /// Adds one sample: rates in rad/s over `dt_s` seconds. Non-finite values are skipped.
    pub fn update(&mut self, gyr_x_rad_s: f32, gyr_y_rad_s: f32, dt_s: f32) {
        if !(gyr_x_rad_s.is_finite() && gyr_y_rad_s.is_finite() && dt_s.is_finite()) {
            return;
        }
        for (i, w) in [gyr_x_rad_s, gyr_y_rad_s].into_iter().enumerate() {
            self.angle_rad[i] += w * dt_s;
            if f32::abs(self.angle_rad[i]) > f32::abs(self.peak_rad[i]) {
                self.peak_rad[i] = self.angle_rad[i];
            }
        }
        self.samples += 1;
    }

    /// The correction for a rotation of `true_angle_rad`.
    pub fn finish(&self, true_angle_rad: f32) -> Result<SingleAxisCorrection, CalibError> {
        if self.samples == 0 {
            return Err(CalibError::TooFewSamples { got: 0, needed: 1 });
        }
        SingleAxisCorrection::from_peaks(true_angle_rad, self.peak_rad[0], self.peak_rad[1])
    }
}
