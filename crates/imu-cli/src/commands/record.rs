//! `imu-cli record`: serial port, SocketCAN or simulator → MCAP, with live link statistics.
//! Ctrl-C (or `--duration`, or the end of the source) closes the file cleanly.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use imu_io::chain_toml::parse_chain;
use imu_io::mcap_io::{McapOptions, McapSink};
use imu_io::session::{MagOnline, Session};
use imu_io::sim_source::SimSource;
use imu_io::sources::{SerialSettings, SerialSource, Source};

use crate::cli::{MagSelfCalibration, RecordArgs};
use crate::common::{session_config, stderr_is_terminal};

/// What the simulator tells about its network: the chain TOML and per-module pipelines.
type SimInfo = (
    String,
    String,
    std::collections::BTreeMap<u8, imu_core::pipeline::PipelineConfig>,
);

fn open_source(a: &RecordArgs) -> Result<(Box<dyn Source>, Option<SimInfo>)> {
    if let Some(path) = &a.serial {
        return Ok((
            Box::new(SerialSource::open(SerialSettings {
                path: path.clone(),
                baud: a.baud,
            })?),
            None,
        ));
    }
    if let Some(iface) = &a.can {
        #[cfg(target_os = "linux")]
        {
            return Ok((Box::new(imu_io::sources::CanSource::open(iface)?), None));
        }
        #[cfg(not(target_os = "linux"))]
        bail!("--can {iface}: SocketCAN is only available on Linux");
    }
    if let Some(name) = &a.sim {
        let sim = SimSource::new(name, a.seed, a.duration, !a.fast)?;
        let info = (
            sim.scenario().name.clone(),
            sim.chain_toml(),
            sim.module_pipelines(),
        );
        return Ok((Box::new(sim), Some(info)));
    }
    bail!("give one of --serial, --can or --sim")
}

struct Rates {
    at: Instant,
    bytes: u64,
    frames: u64,
    samples: Vec<u64>,
}

fn stats_line(session: &Session, prev: &mut Rates) -> String {
    let dt = prev.at.elapsed().as_secs_f64().max(1e-9);
    let link = session.link_stats();
    let stats = session.sensor_stats();
    let mut s = format!(
        "t {:7.1} s | {:7.1} kB/s | {:6.0} frames/s | CRC errors {} | decode errors {}",
        session.elapsed_s(),
        (link.bytes - prev.bytes) as f64 / dt / 1000.0,
        (link.frames.max(link.can_frames) - prev.frames) as f64 / dt,
        link.crc_errors,
        link.decode_errors,
    );
    prev.samples.resize(stats.len(), 0);
    for (i, (name, st)) in stats.iter().enumerate() {
        let rate = (st.samples - prev.samples[i]) as f64 / dt;
        s.push_str(&format!(" | {name} {rate:.0} Hz drops {}", st.drops));
        prev.samples[i] = st.samples;
    }
    prev.at = Instant::now();
    prev.bytes = link.bytes;
    prev.frames = link.frames.max(link.can_frames);
    s
}

/// Entry point.
pub fn run(a: &RecordArgs) -> Result<()> {
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    if !a
        .out
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    {
        bail!(
            "{}: record writes MCAP; the output must end in .mcap",
            a.out.display()
        );
    }
    crate::common::check_output_dir(&a.out)?;
    if !a.overwrite && a.out.exists() {
        bail!(
            "{}: exists; a recording is not replaced unless asked (--overwrite, or choose another name)",
            a.out.display()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        // A second handler (tests calling run twice) is refused; the first one still works.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let (mut source, sim) = open_source(a)?;
    let mut cfg = session_config(&a.processing, source.as_ref())?;
    if let Some((name, chain_toml, pipelines)) = &sim {
        cfg.module_pipelines = pipelines.clone();
        if cfg.chain.is_none() {
            let origin = format!("<chain of scenario {name}>");
            cfg.chain = Some(parse_chain(Path::new(&origin), chain_toml)?);
        }
    }
    if let (Some((_, _, pipelines)), Some(chain)) = (&sim, &cfg.chain) {
        // The simulator's modules are known before the first sample: a chain naming a sensor
        // they lack is refused before the output is created (live sources can only tell once
        // their modules have been heard).
        let names: Vec<String> = pipelines
            .keys()
            .map(|&id| chain.module_sensor_name(id))
            .collect();
        chain.match_sensors(&names)?;
    }
    if a.mag_calibration != MagSelfCalibration::Off {
        cfg.mag_online = Some(MagOnline::default());
    }
    let mut session = Session::new(cfg, source.info(), None)?;
    session.set_mcap_output(McapSink::create(&a.out, McapOptions::default())?)?;
    let started = Instant::now();
    let live = !a.quiet;
    let tty = stderr_is_terminal();
    let mut prev = Rates {
        at: Instant::now(),
        bytes: 0,
        frames: 0,
        samples: Vec::new(),
    };
    let mut last_print = Instant::now();
    let result = (|| -> Result<()> {
        loop {
            if stop.load(Ordering::SeqCst) {
                if live {
                    eprintln!("\ninterrupted: closing {}", a.out.display());
                }
                return Ok(());
            }
            if a.duration
                .is_some_and(|d| sim.is_none() && started.elapsed().as_secs_f64() >= d)
            {
                return Ok(());
            }
            match source.next_event(Duration::from_millis(100))? {
                Some(ev) => session.feed(ev)?,
                None => return Ok(()),
            }
            // Axis estimation of hinges without `axis` (online, in the session).
            for note in session.drain_notes() {
                if live {
                    eprintln!("{}{note}", if tty { "\r\x1b[K" } else { "" });
                }
            }
            if live && last_print.elapsed() >= Duration::from_secs(1) {
                let line = stats_line(&session, &mut prev);
                if tty {
                    eprint!("\r{line}\x1b[K");
                } else {
                    eprintln!("{line}");
                }
                last_print = Instant::now();
            }
        }
    })();
    // Close the file whatever happened, so it stays readable.
    let closed = match session.finish() {
        Ok(Some(m)) => m.finish().map_err(anyhow::Error::from),
        Ok(None) => Ok(()),
        Err(e) => {
            if let Some(m) = session.take_mcap_output() {
                let _ = m.finish();
            }
            Err(e.into())
        }
    };
    if live && tty {
        eprintln!();
    }
    if let Err(e) = result {
        return Err(anyhow::anyhow!(
            "{e:#}; what was recorded until then stays readable in {}",
            a.out.display()
        ));
    }
    closed?;
    if live {
        let link = session.link_stats();
        eprintln!(
            "recorded {:.1} s to {}: {} bytes, {} frames, {} CRC errors, {} decode errors, {} sensor(s)",
            session.elapsed_s(),
            a.out.display(),
            link.bytes,
            link.frames.max(link.can_frames),
            link.crc_errors,
            link.decode_errors,
            session.sensor_names().len()
        );
    }
    Ok(())
}
