//! Shared helpers for the criterion benchmarks in `benches/benches/`: deterministic motion data
//! (no files needed) and the hinge chain the chain benchmarks run.
//!
//! The data are smooth rotations with noise and occasional gyro spikes, so every filter branch
//! that runs in real use (median replacing a spike, bias Kalman updates in motion, rest
//! detection) also runs in the benchmarks.

use imu_core::chain::{ChainBuilder, ChainSpec, JointDef, JointKind, SegmentDef};
use imu_core::{ImuSample, SampleFlags};
use imu_proto::{ModuleId, ModuleRecord};

/// Deterministic pseudo-random numbers (xorshift64*), uniform in [-1, 1).
#[derive(Debug, Clone)]
pub struct Noise(u64);

impl Noise {
    /// A generator from a non-zero seed.
    pub fn new(seed: u64) -> Self {
        Self(seed | 1)
    }

    /// The next value, uniform in [-1, 1).
    pub fn next_f32(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40;
        r as f32 / (1u64 << 23) as f32 - 1.0
    }
}

/// `n` samples of one moving sensor at `rate_hz` (sensor frame, SI units): the rate is a sum of
/// sinusoids about all three axes (≈ 1 rad/s), the specific force is gravity seen from a frame
/// tilting with it plus noise, the magnetic field a fixed world field in the sensor frame.
/// Every 97th sample has a +3 rad/s spike on gyro x. `phase` shifts the motion (one per sensor).
pub fn moving_samples(n: usize, rate_hz: f32, phase: f32) -> Vec<ImuSample> {
    let mut noise = Noise::new(0x9E37_79B9_7F4A_7C15 ^ phase.to_bits() as u64);
    let dt_s = 1.0 / rate_hz;
    (0..n)
        .map(|k| {
            let t_s = k as f32 * dt_s;
            let (roll, pitch) = (
                0.4 * (0.7 * t_s + phase).sin(),
                0.3 * (0.5 * t_s + 2.0 * phase).sin(),
            );
            let yaw = 0.8 * (0.3 * t_s + phase).sin();
            let gyr = [
                0.28 * (0.7 * t_s + phase).cos() + 0.004 * noise.next_f32(),
                0.15 * (0.5 * t_s + 2.0 * phase).cos() + 0.004 * noise.next_f32(),
                0.24 * (0.3 * t_s + phase).cos() + 0.004 * noise.next_f32(),
            ];
            let g = imu_core::types::STANDARD_GRAVITY_M_S2;
            let acc = [
                -g * pitch.sin() + 0.05 * noise.next_f32(),
                g * roll.sin() * pitch.cos() + 0.05 * noise.next_f32(),
                g * roll.cos() * pitch.cos() + 0.05 * noise.next_f32(),
            ];
            let mag = [0.22 * yaw.cos(), -0.22 * yaw.sin(), -0.42];
            let mut s = ImuSample {
                t_us: 1_000 + (k as f64 * 1e6 / rate_hz as f64).round() as u64,
                acc_m_s2: acc,
                gyr_rad_s: gyr,
                mag,
                flags: SampleFlags(0),
            };
            if k % 97 == 0 {
                s.gyr_rad_s[0] += 3.0;
            }
            s
        })
        .collect()
}

/// The samples of [`moving_samples`] as raw records of the thesis module (the pipeline's
/// default sensor models: LIS331DLH ±2 g, LPR503AL on a 10-bit ADC), module `module`.
pub fn raw_records(samples: &[ImuSample], module: u8) -> Vec<ModuleRecord> {
    let cfg = imu_core::pipeline::PipelineConfig::default();
    let id = ModuleId::new(module).unwrap_or(ModuleId::new(0).expect("module id 0 is valid"));
    samples
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let mut r = ModuleRecord::empty(id, s.t_us as u32);
            r.sample_seq = k as u8;
            r.acc = Some(cfg.acc_model.to_raw(s.acc_m_s2));
            r.gyro = Some(cfg.gyro_model.to_raw(s.gyr_rad_s));
            r
        })
        .collect()
}

/// A serial chain of `links` segments (one sensor each, 0.3 m along x) joined by `links − 1`
/// hinges about z, y, x in turn (declared axes: the thesis differential method runs).
pub fn hinge_chain(links: usize) -> anyhow::Result<ChainSpec> {
    const AXES: [[f32; 3]; 3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]];
    let names: Vec<(String, String, String)> = (0..links)
        .map(|i| (format!("seg{i}"), format!("s{i}"), format!("j{i}")))
        .collect();
    let mut b = ChainBuilder::new();
    for (seg, sensor, _) in &names {
        b.add_segment(&SegmentDef::new(seg, sensor).offset_m([0.3, 0.0, 0.0]))?;
    }
    for i in 1..links {
        b.add_joint(&JointDef::new(
            &names[i].2,
            &names[i - 1].0,
            &names[i].0,
            JointKind::Hinge {
                axis: Some(AXES[i % 3]),
            },
        ))?;
    }
    Ok(b.build()?)
}

/// A master serial capture (`.bin` content): `seconds` of `modules` modules at `rate_hz`, one
/// frame per time step carrying every module's record (H1's encoder), from
/// [`moving_samples`] / [`raw_records`].
pub fn serial_capture(modules: u8, rate_hz: f32, seconds: f32) -> Vec<u8> {
    let steps = (rate_hz * seconds) as usize;
    let per_module: Vec<Vec<ModuleRecord>> = (0..modules)
        .map(|m| raw_records(&moving_samples(steps, rate_hz, f32::from(m) * 0.37), m))
        .collect();
    let mut out = Vec::new();
    let mut buf = [0u8; imu_proto::serial::MAX_WIRE_LEN];
    for k in 0..steps {
        let records: Vec<ModuleRecord> = per_module.iter().map(|r| r[k]).collect();
        let t_us = records[0].t_us;
        let n = imu_proto::serial::encode_frame(k as u16, t_us, &records, &mut buf)
            .expect("32 thesis records fit one frame");
        out.extend_from_slice(&buf[..n]);
    }
    out
}

/// The session `io/replay` measures: a serial capture replayed with CSV estimates into
/// `io::sink` (32 independent sensors when no chain is given), no MCAP output.
pub fn replay_session() -> anyhow::Result<imu_io::session::Session> {
    session_with_chain(None)
}

/// [`replay_session`] with `chain` (`None`: independent sensors).
fn session_with_chain(
    chain: Option<imu_io::chain_toml::LoadedChain>,
) -> anyhow::Result<imu_io::session::Session> {
    use imu_io::session::{Session, SessionConfig};
    use imu_io::sources::SourceInfo;
    let cfg = SessionConfig {
        discovery_s: 0.01,
        mcap_samples: false,
        chain,
        ..SessionConfig::default()
    };
    let info = SourceInfo {
        kind: "serial-capture",
        name: "bench".into(),
        settings: Default::default(),
    };
    let mut s = Session::new(cfg, info, None)?;
    s.set_csv_output(Box::new(std::io::sink()))?;
    Ok(s)
}

/// The chain TOML (FORMATS §3) of [`hinge_chain`]'s shape for the modules of
/// [`serial_capture`]: segment `seg{i}` carries module `i`, hinge `j{i}` joins `seg{i-1}` and
/// `seg{i}` with its axis (child side) declared.
pub fn hinge_chain_toml(links: usize) -> String {
    const AXES: [&str; 3] = ["[0.0, 0.0, 1.0]", "[0.0, 1.0, 0.0]", "[1.0, 0.0, 0.0]"];
    let mut text = String::new();
    for i in 0..links {
        text += &format!("[[segment]]\nname = \"seg{i}\"\nsensor = \"s{i}\"\nmodule = {i}\n\n");
    }
    for i in 1..links {
        text += &format!(
            "[[joint]]\nname = \"j{i}\"\nparent = \"seg{}\"\nchild = \"seg{i}\"\nkind = \"hinge\"\naxis = {}\n\n",
            i - 1,
            AXES[i % 3]
        );
    }
    text
}

/// [`replay_session`] with the chain of [`hinge_chain_toml`]: the tracker runs the chain's
/// hinges (the default method) and every row carries the joint angles too.
pub fn replay_session_with_chain(links: usize) -> anyhow::Result<imu_io::session::Session> {
    let chain = imu_io::chain_toml::parse_chain(
        std::path::Path::new("bench-chain.toml"),
        &hinge_chain_toml(links),
    )?;
    session_with_chain(Some(chain))
}

/// Bytes per read the replay benchmarks feed a capture in (as a file delivers it).
pub const CAPTURE_CHUNK: usize = 4096;

/// `capture` cut into the reads [`run_replay`] takes ([`CAPTURE_CHUNK`] bytes each).
pub fn capture_chunks(capture: &[u8]) -> Vec<Vec<u8>> {
    capture.chunks(CAPTURE_CHUNK).map(<[u8]>::to_vec).collect()
}

/// Replays `chunks` of a serial capture through `s` and finishes it; returns the rows written.
pub fn run_replay(mut s: imu_io::session::Session, chunks: Vec<Vec<u8>>) -> anyhow::Result<u64> {
    use imu_io::sources::SourceEvent;
    for bytes in chunks {
        s.feed(SourceEvent::SerialBytes { t_ns: None, bytes })?;
    }
    s.finish()?;
    Ok(s.rows())
}
