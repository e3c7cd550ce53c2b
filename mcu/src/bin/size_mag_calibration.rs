//! Footprint probe: see `imu_mcu::probe::mag_calibration`.
#![no_std]
#![no_main]

imu_mcu::probe_main!(imu_mcu::probe::mag_calibration());
