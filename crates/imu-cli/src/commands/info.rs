//! `imu-cli info` and `imu-cli ports`.

use std::collections::BTreeMap;
use std::io::Write;

use anyhow::Result;
use imu_core::calib::magnetic::{MagCriteria, MagModel, fit_trimmed};
use imu_io::mcap_io::{McapItem, McapReader};
use imu_io::session::{Session, SessionConfig};
use imu_io::sources::{FileKind, detect_kind, list_serial_ports, open_file};

use crate::cli::InfoArgs;

#[derive(Default)]
struct ChannelCount {
    topic: String,
    encoding: String,
    schema: String,
    messages: u64,
    first_ns: Option<u64>,
    last_ns: u64,
}

fn mcap_channels(out: &mut dyn Write, path: &std::path::Path) -> Result<()> {
    let mut r = McapReader::open(path)?;
    let mut counts: BTreeMap<u16, ChannelCount> = BTreeMap::new();
    let mut meta = Vec::new();
    while let Some(item) = r.next_item()? {
        match item {
            McapItem::Message {
                channel,
                log_time_ns,
                ..
            } => {
                let c = counts.entry(channel).or_default();
                if c.topic.is_empty() {
                    if let Some(ch) = r.channel(channel) {
                        c.topic = ch.topic.clone();
                        c.encoding = ch.message_encoding.clone();
                        c.schema = ch.schema_name.clone();
                    }
                }
                c.messages += 1;
                c.first_ns.get_or_insert(log_time_ns);
                c.last_ns = c.last_ns.max(log_time_ns);
            }
            McapItem::Metadata { name, entries } => meta.push((name, entries)),
        }
    }
    writeln!(
        out,
        "MCAP {}{}",
        path.display(),
        if r.truncated() {
            " (TRUNCATED: no footer; read up to the cut)"
        } else {
            ""
        }
    )?;
    for (name, entries) in &meta {
        let keys: Vec<String> = entries
            .iter()
            .map(|(k, v)| {
                if v.len() > 40 || v.contains('\n') {
                    format!("{k}=<{} bytes>", v.len())
                } else {
                    format!("{k}={v}")
                }
            })
            .collect();
        writeln!(out, "  metadata {name}: {}", keys.join(", "))?;
    }
    writeln!(
        out,
        "  {:<32} {:<24} {:<26} {:>9} {:>10}",
        "channel", "encoding", "schema", "messages", "span_s"
    )?;
    for c in counts.values() {
        let span = c.first_ns.map_or(0.0, |f| (c.last_ns - f) as f64 * 1e-9);
        writeln!(
            out,
            "  {:<32} {:<24} {:<26} {:>9} {:>10.3}",
            c.topic, c.encoding, c.schema, c.messages, span
        )?;
    }
    Ok(())
}

/// Entry point of `info`.
pub fn run(a: &InfoArgs) -> Result<()> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let kind = detect_kind(&a.file)?;
    if kind == FileKind::Mcap {
        mcap_channels(&mut out, &a.file)?;
    }
    let mut source = open_file(&a.file)?;
    if let Some(layout) = source.csv_layout() {
        writeln!(out, "imu-csv {}", a.file.display())?;
        for s in &layout.sensors {
            let axes = |cols: &[Option<usize>; 3]| cols.iter().filter(|c| c.is_some()).count();
            writeln!(
                out,
                "  sensor {}: acc {} axes, gyr {} axes, mag {} axes",
                s.name,
                axes(&s.acc),
                axes(&s.gyr),
                axes(&s.mag)
            )?;
        }
        for (g, _) in &layout.gt_quats {
            writeln!(out, "  ground truth: orientation of {g}")?;
        }
        for (g, _) in &layout.gt_joints {
            writeln!(out, "  ground truth: angle of joint {g}")?;
        }
        if layout.movement.is_some() {
            writeln!(out, "  ground truth: gt.movement mask")?;
        }
    }
    let info = source.info();
    let cfg = match crate::common::session_config(
        &crate::cli::ProcessingArgs::default(),
        source.as_ref(),
    ) {
        Ok(c) => SessionConfig {
            mcap_samples: false,
            collect_mag: true,
            ..c
        },
        Err(e) => {
            eprintln!("note: ignoring the recorded chain/calibration: {e:#}");
            SessionConfig {
                mcap_samples: false,
                collect_mag: true,
                ..SessionConfig::default()
            }
        }
    };
    let had_chain = cfg.chain.is_some();
    let mut session = Session::new(cfg.clone(), info.clone(), source.csv_layout())?;
    let bar = super::replay::PassBar::new("reading", false);
    let mut read = super::replay::drive(source.as_mut(), &mut session, |p| bar.show(p));
    bar.finish();
    // A recorded chain that names a sensor the recording lacks (recorded with a wrong chain):
    // the recording itself is still described, without it.
    if let Err(e) = &read
        && had_chain
        && matches!(
            e.downcast_ref::<imu_io::Error>(),
            Some(imu_io::Error::MissingSensor { .. })
        )
    {
        eprintln!("note: ignoring the recorded chain: {e:#}");
        source = open_file(&a.file)?;
        session = Session::new(
            SessionConfig { chain: None, ..cfg },
            info.clone(),
            source.csv_layout(),
        )?;
        let bar = super::replay::PassBar::new("reading", false);
        read = super::replay::drive(source.as_mut(), &mut session, |p| bar.show(p));
        bar.finish();
    }
    read?;
    writeln!(out, "source: {} {}", info.kind, info.name)?;
    for (k, v) in &info.settings {
        writeln!(out, "  {k}: {v}")?;
    }
    let link = session.link_stats();
    if link.bytes > 0 {
        writeln!(
            out,
            "serial: {} bytes, {} frames, {} decode errors ({} CRC){}",
            link.bytes,
            link.frames,
            link.decode_errors,
            link.crc_errors,
            link.last_error
                .as_ref()
                .map(|e| format!("; last: {e}"))
                .unwrap_or_default()
        )?;
    }
    if link.can_frames > 0 {
        writeln!(
            out,
            "CAN: {} frames, {} not ours or malformed",
            link.can_frames, link.can_errors
        )?;
    }
    writeln!(
        out,
        "{:<12} {:>6} {:>9} {:>11} {:>10} {:>6} {:>11} {:>7} {:>8}",
        "sensor",
        "module",
        "samples",
        "duration_s",
        "rate_hz",
        "gaps",
        "max_gap_ms",
        "drops",
        "rejected"
    )?;
    for (i, (name, st)) in session.sensor_stats().iter().enumerate() {
        let dur = match (st.t_first_us, st.t_last_us) {
            (Some(a), Some(b)) => (b - a) as f64 * 1e-6,
            _ => 0.0,
        };
        let rate = if dur > 0.0 {
            (st.samples.saturating_sub(1)) as f64 / dur
        } else {
            0.0
        };
        let module = session
            .sensor_module(i)
            .map_or("-".to_string(), |m| m.to_string());
        writeln!(
            out,
            "{name:<12} {module:>6} {:>9} {dur:>11.3} {rate:>10.3} {:>6} {:>11.3} {:>7} {:>8}",
            st.samples,
            st.gaps,
            st.max_gap_us as f64 * 1e-3,
            st.drops,
            st.rejected
        )?;
    }
    magnetometers(&mut out, &session)?;
    Ok(())
}

/// Per sensor with magnetometer readings: their magnitude and spread, and what a calibration
/// from this recording's motion gives (what `replay` does by default, and `calibrate --mag`).
fn magnetometers(out: &mut dyn Write, session: &Session) -> Result<()> {
    for (name, readings) in session.mag_readings() {
        let norms: Vec<f64> = readings
            .iter()
            .map(|m| m.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>().sqrt())
            .collect();
        let mean = norms.iter().sum::<f64>() / norms.len() as f64;
        let sd =
            (norms.iter().map(|n| (n - mean).powi(2)).sum::<f64>() / norms.len() as f64).sqrt();
        let fit = match fit_trimmed(readings, MagModel::Auto, &MagCriteria::default()) {
            Ok(f) => format!(
                "calibrates from this motion: {} (offset [{:.4}, {:.4}, {:.4}] ± {:.2} % of the field, magnitude spread → {:.2} %)",
                match f.model {
                    MagModel::HardAndSoftIron => "hard and soft iron",
                    _ => "hard iron",
                },
                no_minus_zero(f.hard_iron[0]),
                no_minus_zero(f.hard_iron[1]),
                no_minus_zero(f.hard_iron[2]),
                100.0 * f.offset_sd_rel,
                100.0 * f.residual_rel
            ),
            Err(e) => format!(
                "does not calibrate from this motion: {e}{}",
                crate::common::mag_refusal_hint(&e)
            ),
        };
        writeln!(
            out,
            "magnetometer {name}: {} readings, magnitude {mean:.4} ± {:.2} %; {fit}",
            readings.len(),
            100.0 * sd / mean.max(f64::MIN_POSITIVE)
        )?;
    }
    Ok(())
}

/// `x`, or 0 when it prints as zero at 4 decimals (not "-0.0000").
fn no_minus_zero(x: f32) -> f32 {
    if x.abs() < 5e-5 { 0.0 } else { x }
}

/// Entry point of `ports`.
pub fn ports() -> Result<()> {
    let ports = list_serial_ports()?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if ports.is_empty() {
        writeln!(out, "no serial ports found")?;
    }
    for (name, kind) in ports {
        writeln!(out, "{name}\t{kind}")?;
    }
    Ok(())
}
