#![doc = include_str!("../README.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]

// The heap, where a feature allows it: only for speed (the hinge-axis fit prepares its pairs
// once); every algorithm also runs without it.
#[cfg(any(test, feature = "alloc"))]
extern crate alloc;

pub mod calib;
pub mod chain;
pub mod differential;
pub mod fk;
pub mod gravity;
pub mod joint;
pub mod kalman;
pub mod median;
pub mod orientation;
pub mod pipeline;
pub mod rest;
pub mod sensor;
pub mod tracker;
pub mod types;

pub use types::{ImuSample, SampleFlags, Vec3};
