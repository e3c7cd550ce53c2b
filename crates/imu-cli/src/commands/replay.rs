//! `imu-cli replay`: the processing over a recording, estimates out, error table when the
//! recording has ground truth.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use anyhow::{Result, bail};
use imu_core::calib::hinge::HingeVerdict;
use imu_io::mag_self_calibration::calibrate_magnetometers;
use imu_io::mcap_io::{McapOptions, McapSink};
use imu_io::session::{
    AxisEstimation, ErrorTable, HingeAxisEstimate, MagOnline, PassProgress, Session, SessionConfig,
};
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

/// Hinges the chain gives no `axis`: a first pass over the file (the same session pipeline,
/// [`AxisEstimation::CollectOnly`]: clean gyro and acc pairs, no tracker) estimates the axes
/// with `imu_core::calib::hinge`; they are then preset in `cfg` for the real pass, which sets
/// them on the tracker before the first sample. A verdict other than `Reliable` is used
/// anyway, with a warning. Hinges whose child axis alone is known (declared, or a calibration
/// file without `axis_parent`) get the fit's parent side with the known child axis, only with a
/// `Reliable` verdict and a fitted child axis within [`MAX_KNOWN_CHILD_DEVIATION_DEG`] of the
/// known one (else the tracker derives it from the start relation, as before). Prints the axes and the quality figures to stderr (unless `quiet`;
/// warnings always).
fn estimate_axes_first(a: &ReplayArgs, cfg: &mut SessionConfig, quiet: bool) -> Result<()> {
    let bar = PassBar::new("hinge axes", quiet);
    let estimates = hinge_axes_over_file(&a.input, cfg, &mut |p| bar.show(p));
    bar.finish();
    let Some(estimates) = estimates? else {
        return Ok(());
    };
    for HingeFit {
        name,
        child_axis_known,
        fit: r,
    } in estimates
    {
        // A hinge with a known child axis had only its parent side fitted: used when reliable,
        // else that side follows from the start relation, as without the first pass.
        match r {
            Ok(est) if est.fit_axis_child.is_some() => {
                let deviation_deg = est.known_child_deviation_deg().unwrap_or(0.0);
                if deviation_deg > MAX_KNOWN_CHILD_DEVIATION_DEG {
                    if !quiet {
                        eprintln!(
                            "hinge {name}: the motion's fit does not confirm the given axis (its child axis is {deviation_deg:.1} deg from it, more than {MAX_KNOWN_CHILD_DEVIATION_DEG} deg), so its parent side is not used; it follows from the start relation: {}",
                            est.describe()
                        );
                    }
                } else if est.fit.verdict == HingeVerdict::Reliable {
                    if !quiet {
                        eprintln!(
                            "hinge {name}: parent side of the given axis estimated from the motion: {}",
                            est.describe()
                        );
                    }
                    cfg.hinge_axes.insert(name, est);
                } else if !quiet {
                    eprintln!(
                        "hinge {name}: the motion does not determine the parent side of the given axis ({:?}); it follows from the start relation: {}",
                        est.fit.verdict,
                        est.describe()
                    );
                }
            }
            Ok(est) => {
                if est.fit.verdict == HingeVerdict::Reliable {
                    if !quiet {
                        eprintln!("hinge {name}: estimated {}", est.describe());
                    }
                } else {
                    eprintln!(
                        "warning: hinge {name}: the estimated axis is NOT reliable ({:?}) but is used; its angle may be wrong (declare `axis` in the chain file, or record more varied motion): {}",
                        est.fit.verdict,
                        est.describe()
                    );
                }
                cfg.hinge_axes.insert(name, est);
            }
            Err(e) if child_axis_known => {
                if !quiet {
                    eprintln!(
                        "hinge {name}: no parent side of the given axis could be estimated ({e}); it follows from the start relation"
                    );
                }
            }
            Err(e) => eprintln!(
                "warning: hinge {name}: no axis could be estimated ({e}); its angle stays NaN"
            ),
        }
    }
    // Everything estimable was estimated from the whole file.
    cfg.axis_estimation = AxisEstimation::Off;
    Ok(())
}

/// Largest angle (degrees) between a hinge's given child axis and the child axis of the fit
/// whose parent side replay would use with it. Beyond it the fit is not of the hinge as given
/// (a mount or a declaration that far off, or a fit of too little motion: the simulated arm's
/// 2 s start rest gave a `Reliable` elbow fit 31° off its axis), and the pair would make
/// no sense. The simulated chains' 2°-misaligned modules put the fits 0.2–2° off.
const MAX_KNOWN_CHILD_DEVIATION_DEG: f32 = 10.0;

/// One hinge's fit from the first pass (or why there is none).
pub struct HingeFit {
    /// The joint.
    pub name: String,
    /// Whether its child axis was known before the pass (declared in the chain, or from the
    /// calibration file): only its parent side was fitted.
    pub child_axis_known: bool,
    /// The fit.
    pub fit: std::result::Result<HingeAxisEstimate, String>,
}

/// Hinge-axis fits over the whole of `input` for the hinges `cfg`'s chain gives no axis, and
/// parent-side fits for those whose child axis alone is known
/// ([`HingeAxisEstimate::fit_axis_child`] is `Some`): one pass of the session
/// pipeline in [`AxisEstimation::CollectOnly`] (clean gyro and acc pairs, no tracker, no rows),
/// then `imu_core::calib::hinge` per hinge. `None` when axis estimation is off or every hinge
/// has both sides of its axis. `progress` is told how far the pass has got.
pub fn hinge_axes_over_file(
    input: &Path,
    cfg: &SessionConfig,
    progress: &mut dyn FnMut(PassProgress),
) -> Result<Option<Vec<HingeFit>>> {
    if cfg.axis_estimation == AxisEstimation::Off {
        return Ok(None);
    }
    let mut source = open_file(input)?;
    let mut first = cfg.clone();
    first.axis_estimation = AxisEstimation::CollectOnly;
    first.collect_ticks = false;
    let mut session = Session::new(first, source.info(), source.csv_layout())?;
    let child_only = session.hinges_without_parent_axis();
    if session.hinges_without_axis().is_empty() && child_only.is_empty() {
        return Ok(None);
    }
    drive(source.as_mut(), &mut session, progress)?;
    Ok(Some(
        session
            .estimate_hinge_axes()
            .into_iter()
            .map(|(name, fit)| HingeFit {
                child_axis_known: child_only.contains(&name),
                name,
                fit,
            })
            .collect(),
    ))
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
