//! `imu-cli replay`: the processing over a recording, estimates out, error table when the
//! recording has ground truth.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use anyhow::{Result, bail};
use imu_io::hinge_first_pass::{NoteLevel, estimate_hinge_axes_first};
use imu_io::mag_self_calibration::calibrate_magnetometers;
use imu_io::mcap_io::{McapOptions, McapSink};
use imu_io::session::{ErrorTable, MagOnline, PassProgress, Session, SessionConfig};
use imu_io::sources::{Source, open_file};

use crate::cli::{MagSelfCalibration, ReplayArgs};
use crate::common::{
    OutputFile, check_output_dir, describe_chain, refuse_overwriting_input, session_config,
    stderr_is_terminal,
};

/// Where estimates go.
enum Out {
    Csv,
    Mcap,
}

fn out_kind(path: &Path) -> Result<Out> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if name.ends_with(".csv") || path.as_os_str() == "-" {
        Ok(Out::Csv)
    } else if name.ends_with(".mcap") {
        Ok(Out::Mcap)
    } else {
        bail!(
            "{}: output must end in .csv or .mcap (or be - for CSV on stdout)",
            path.display()
        )
    }
}

/// Runs the session over `source` to the end. On an error the outputs are closed so what was
/// written stays readable, then the error is returned.
pub fn drive(
    source: &mut dyn Source,
    session: &mut Session,
    mut progress: impl FnMut(PassProgress),
) -> Result<()> {
    let r = session
        .feed_all(source, &mut |p| {
            progress(p);
            std::ops::ControlFlow::Continue(())
        })
        .map(|_| ())
        .map_err(anyhow::Error::from);
    match r {
        Ok(()) => {
            if let Some(m) = session.finish()? {
                m.finish()?;
            }
            Ok(())
        }
        Err(e) => {
            if let Some(m) = session.take_mcap_output() {
                let _ = m.finish();
            }
            let _ = session.finish();
            Err(e)
        }
    }
}

/// The progress bar of one pass over the input on stderr, named by what the pass does (a
/// replay can read the file up to three times: hinge axes, magnetometer calibration, the
/// replay itself). Files of known size get a bar over the bytes read, compressed ones a spinner
/// with the recording time reached. Nothing is drawn when quiet or when stderr is no terminal.
pub(crate) struct PassBar {
    bar: Option<indicatif::ProgressBar>,
    /// Whether the style (bar or spinner) has been chosen, at the first report.
    styled: std::cell::Cell<bool>,
}

impl PassBar {
    pub(crate) fn new(what: &str, quiet: bool) -> Self {
        let bar = (!quiet && stderr_is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new_spinner();
            bar.set_prefix(what.to_string());
            bar
        });
        Self {
            bar,
            styled: std::cell::Cell::new(false),
        }
    }

    pub(crate) fn show(&self, p: PassProgress) {
        let Some(bar) = &self.bar else { return };
        let total = p.total_bytes.filter(|t| *t > 0);
        if !self.styled.replace(true) {
            let style = match total {
                Some(total) => {
                    bar.set_length(total);
                    "{spinner} {prefix}: {bytes}/{total_bytes} {wide_bar} {msg} ETA {eta}"
                }
                None => "{spinner} {prefix}: {msg}",
            };
            bar.set_style(
                indicatif::ProgressStyle::with_template(style)
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
        }
        if total.is_some() {
            bar.set_position(p.bytes_read);
        }
        bar.set_message(format!("{:.1} s", p.stream_s));
        if total.is_none() {
            bar.tick();
        }
    }

    pub(crate) fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Prints the error table (degrees) to `out`.
pub fn print_error_table(out: &mut dyn Write, t: &ErrorTable) -> std::io::Result<()> {
    if t.rows().iter().all(|r| r.1 == 0) {
        // A table of NaN says less than why nothing was scored.
        return writeln!(
            out,
            "error table: nothing to score ({})",
            if t.movement_mask {
                "no row has gt.movement == 1 and an estimate"
            } else {
                "no row has both ground truth and an estimate"
            }
        );
    }
    writeln!(
        out,
        "error table (RMSE, degrees{})",
        if t.movement_mask {
            ", over gt.movement == 1"
        } else {
            ""
        }
    )?;
    writeln!(
        out,
        "{:<32} {:>10} {:>12}",
        "quantity", "samples", "rmse_deg"
    )?;
    for (q, n, rmse) in t.rows() {
        writeln!(out, "{q:<32} {n:>10} {rmse:>12.3}")?;
    }
    let six_d = t.six_d_names();
    if !six_d.is_empty() {
        writeln!(
            out,
            "(no magnetometer readings, so no heading reference: the total and heading of {} are after \
             removing one constant heading offset, BROAD's 6D definition)",
            six_d.join(", ")
        )?;
    }
    Ok(())
}

/// The hinge-axis pass ([`imu_io::hinge_first_pass`]: axes of hinges the chain leaves without
/// one, parent sides of axes given on the child side only, fitted to the whole file and preset
/// in `cfg` for the real pass) with its progress bar; what it decided is printed per hinge
/// (warnings always, the rest unless quiet).
fn estimate_axes_first(a: &ReplayArgs, cfg: &mut SessionConfig, quiet: bool) -> Result<()> {
    let bar = PassBar::new("hinge axes", quiet);
    let notes = estimate_hinge_axes_first(&a.input, cfg, &mut |p| {
        bar.show(p);
        std::ops::ControlFlow::Continue(())
    });
    bar.finish();
    for note in notes?.unwrap_or_default() {
        match note.level {
            NoteLevel::Warning => eprintln!("warning: {}", note.text),
            NoteLevel::Info if !quiet => eprintln!("{}", note.text),
            NoteLevel::Info => {}
        }
    }
    Ok(())
}

/// Entry point.
pub fn run(a: &ReplayArgs) -> Result<()> {
    let started = Instant::now();
    if let Some(out) = &a.out {
        // Everything that can be said about the output before the (possibly long) passes.
        out_kind(out)?;
        check_output_dir(out)?;
        refuse_overwriting_input(&a.input, out)?;
    }
    let mut source = open_file(&a.input)?;
    let mut cfg = session_config(&a.processing, source.as_ref())?;
    estimate_axes_first(a, &mut cfg, a.quiet)?;
    if a.mag_calibration == MagSelfCalibration::Auto {
        // What the recording's own motion says about magnetometers the calibration leaves
        // uncorrected (imu_io::mag_self_calibration; the GUI's playback does the same).
        let bar = PassBar::new("magnetometer calibration", a.quiet);
        let results = calibrate_magnetometers(&a.input, &mut cfg, &mut |p| {
            bar.show(p);
            std::ops::ControlFlow::Continue(())
        });
        bar.finish();
        // The callback never stops the pass, so there is always a result.
        for r in results?.unwrap_or_default() {
            if !a.quiet {
                let off = if r.fit.is_ok() {
                    "; --mag-calibration off keeps the readings as they are"
                } else {
                    ""
                };
                eprintln!("{}{off}", r.describe());
            }
        }
    }
    if a.mag_calibration == MagSelfCalibration::Online {
        cfg.mag_online = Some(MagOnline::default());
    }
    let mut session = Session::new(cfg, source.info(), source.csv_layout())?;
    let to_stdout = a.out.as_ref().is_some_and(|o| o.as_os_str() == "-");
    // A failed replay never destroys what was at the output's path (`OutputFile`).
    let out_file = a
        .out
        .as_ref()
        .filter(|_| !to_stdout)
        .map(|o| OutputFile::new(o));
    if let Some(out) = &a.out {
        match out_kind(out)? {
            Out::Csv => {
                let w: Box<dyn Write + Send> = match &out_file {
                    None => Box::new(BufWriter::with_capacity(1 << 16, std::io::stdout())),
                    Some(of) => {
                        let f = File::create(of.path()).map_err(|e| {
                            anyhow::anyhow!("{}: cannot create: {e}", of.path().display())
                        })?;
                        Box::new(BufWriter::with_capacity(
                            1 << 16,
                            NamedWriter {
                                inner: f,
                                path: of.path().to_path_buf(),
                            },
                        ))
                    }
                };
                session.set_csv_output(w)?;
            }
            Out::Mcap => {
                let path = out_file.as_ref().map_or(out.as_path(), |o| o.path());
                let sink = McapSink::create(
                    path,
                    McapOptions {
                        flush_interval: None,
                        ..McapOptions::default()
                    },
                )?;
                session.set_mcap_output(sink)?;
            }
        }
    }
    let bar = PassBar::new("replay", a.quiet);
    let result = drive(source.as_mut(), &mut session, |p| bar.show(p));
    bar.finish();
    if let Err(e) = result {
        return Err(match &out_file {
            Some(of) => anyhow::anyhow!("{e:#}; {}", of.after_failure()),
            None => e,
        });
    }
    if let Some(of) = &out_file {
        of.commit()?;
    }
    if !a.quiet {
        for note in session.drain_notes() {
            eprintln!("{note}");
        }
    }
    if session.rows() == 0 {
        // One line per distinct reason, naming the sensors it hit.
        let mut why: Vec<(String, Vec<String>)> = Vec::new();
        for (name, st) in session.sensor_stats() {
            if let Some(r) = st.last_rejection {
                match why.iter_mut().find(|(reason, _)| *reason == r) {
                    Some((_, names)) => names.push(name),
                    None => why.push((r, vec![name])),
                }
            }
        }
        let why: Vec<String> = why
            .into_iter()
            .map(|(r, names)| format!("{}: {r}", names.join(", ")))
            .collect();
        if !why.is_empty() {
            bail!(
                "{}: every sample was refused ({}); for captures made by `imu-cli simulate`, pass --scenario NAME so the module hardware is known",
                a.input.display(),
                why.join("; ")
            );
        }
        if session.sensor_stats().iter().all(|(_, st)| st.samples == 0) {
            bail!(
                "{}: no samples in the recording (nothing to replay)",
                a.input.display()
            );
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    if !a.quiet {
        let rec_s = session.elapsed_s();
        let link = session.link_stats();
        eprintln!(
            "replayed {:.3} s of recording in {:.3} s ({:.0}x real time): {} rows, {} sensor(s) [{}], chain: {}",
            rec_s,
            wall_s,
            if wall_s > 0.0 {
                rec_s / wall_s
            } else {
                f64::INFINITY
            },
            session.rows(),
            session.sensor_names().len(),
            session.sensor_names().join(", "),
            describe_chain(session.chain()),
        );
        if link.bytes > 0 || link.can_frames > 0 {
            eprintln!(
                "link: {} bytes, {} frames, {} CRC errors, {} decode errors, {} CAN frames ({} not ours)",
                link.bytes,
                link.frames,
                link.crc_errors,
                link.decode_errors,
                link.can_frames,
                link.can_errors
            );
        }
        for (name, st) in session.sensor_stats() {
            if st.drops > 0 || st.rejected > 0 {
                eprintln!(
                    "{name}: {} samples, {} dropped, {} rejected{}",
                    st.samples,
                    st.drops,
                    st.rejected,
                    st.last_rejection
                        .as_ref()
                        .map(|r| format!(" (last: {r})"))
                        .unwrap_or_default()
                );
            }
        }
    }
    if let Some(t) = session.error_table() {
        if to_stdout {
            // The estimates are on stdout: the table must not end up in them.
            print_error_table(&mut std::io::stderr().lock(), t)?;
        } else {
            print_error_table(&mut std::io::stdout().lock(), t)?;
        }
    }
    Ok(())
}

/// A file whose write errors name it (the session reports them as the estimates output's).
struct NamedWriter {
    inner: File,
    path: std::path::PathBuf,
}

impl NamedWriter {
    fn named(&self, e: std::io::Error) -> std::io::Error {
        std::io::Error::new(e.kind(), format!("{}: {e}", self.path.display()))
    }
}

impl Write for NamedWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf).map_err(|e| self.named(e))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush().map_err(|e| self.named(e))
    }
}
