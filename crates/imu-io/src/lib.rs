#![doc = include_str!("../README.md")]

pub mod calibration;
pub mod candump;
pub mod chain_toml;
pub mod error;
pub mod estimates;
pub mod hinge_first_pass;
pub mod imu_csv;
pub mod mag_self_calibration;
pub mod mcap_io;
pub mod session;
pub mod setup;
pub mod sim_source;
pub mod sources;

pub use error::{Error, PortErrorKind, Result};
