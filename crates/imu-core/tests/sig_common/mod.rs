//! Shared set-up of the signal-chain tests (`sig_*.rs`): a seeded noise source and SI samples.
#![allow(dead_code)]

use imu_core::ImuSample;

/// Small deterministic generator (xorshift, f32), so the tests need no extra dependency and
/// their data never changes with a crate update.
pub struct Rng(pub u64);

impl Rng {
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Approximately normal (sum of 12 uniforms − 6), unit variance.
    pub fn normal(&mut self) -> f32 {
        (0..12).map(|_| self.uniform()).sum::<f32>() - 6.0
    }

    /// `mean + std·n` per axis, `n` drawn for x, y, z in turn.
    pub fn noisy(&mut self, mean: [f32; 3], std: f32) -> [f32; 3] {
        core::array::from_fn(|i| mean[i] + std * self.normal())
    }
}

/// An SI sample with gyro `gyr` (rad/s) and accelerometer `acc` (m/s²), no magnetometer, no
/// flags.
pub fn sample(t_us: u64, gyr: [f32; 3], acc: [f32; 3]) -> ImuSample {
    let mut s = ImuSample::empty(t_us);
    s.gyr_rad_s = gyr;
    s.acc_m_s2 = acc;
    s
}
