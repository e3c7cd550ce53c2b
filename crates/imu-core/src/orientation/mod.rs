//! Per-sensor orientation estimation (6D gyro + accelerometer, 9D + magnetometer).
//!
//! [`OriFilter`] turns a stream of [`ImuSample`](crate::ImuSample)s into a sensor → world
//! quaternion (Hamilton, `[w, x, y, z]`, world z up; with a magnetometer world y points to
//! magnetic north, i.e. ENU), a heading-free 6D quaternion, a gyro-bias estimate and rest /
//! disturbance states. Configuration is an immutable [`OriParams`]; the filter state is a small
//! `Copy` struct without heap. See [`OriFilter`] for the design.
//!
//! ```
//! use imu_core::orientation::{OriFilter, OriParams};
//! use imu_core::ImuSample;
//!
//! let mut f = OriFilter::new(OriParams::six_d());
//! for k in 0..200u64 {
//!     let mut s = ImuSample::empty(k * 10_000); // 100 Hz
//!     s.acc_m_s2 = [0.0, 0.0, 9.81];
//!     s.gyr_rad_s = [0.0, 0.0, 0.0];
//!     let out = f.update(&s);
//!     if k == 199 {
//!         assert!((out.quat_6d[0] - 1.0).abs() < 1e-4);
//!     }
//! }
//! ```

mod filter;
mod params;
pub mod quat;

pub use filter::{MagReference, OriFilter, OriOutput};
pub use params::OriParams;
